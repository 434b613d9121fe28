"""Figures of a design run (matplotlib, headless, PNG and SVG).

Step responses of the nominal and the family for the PID and H-infinity designs (the paper's
figures 4 and 5), Bode magnitude of the shaped family against the nominal, the chordal distance
of the worst plant against frequency, and HKA convergence per stage.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from pathlib import Path

import numpy as np


def _plt():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg", force=True)
    # SVG text as text (not glyph outlines): smaller files, written about twice as fast
    matplotlib.rcParams["svg.fonttype"] = "none"
    # the same figure gives the same SVG bytes (fixed element ids, no date): runs can be diffed
    matplotlib.rcParams["svg.hashsalt"] = "piezoctl"
    import matplotlib.pyplot as plt

    return plt


FORMATS = ("png", "svg")


def _write(fig, out: Path, stem: str, layout: bool = True) -> list[Path]:
    """PNG and SVG, each written atomically (:func:`piezoctl.io.output.atomic_path`: a failed
    write leaves no temporary file and is reported with the file's name). The layout is fixed
    once (tight_layout; ``layout=False`` for a figure with its own layout engine) instead of per
    file (bbox_inches="tight" draws every figure twice)."""
    from piezoctl.io.output import atomic_path

    files = []
    if layout:
        fig.tight_layout()
    for ext in FORMATS:
        path = out / f"{stem}.{ext}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format=ext,
                        metadata={"Date": None} if ext == "svg" else None)
        files.append(path)
    return files


def _save(fig, out: Path, stem: str, layout: bool = True) -> list[Path]:
    """Write ``fig`` as ``stem``.png and .svg in ``out``: in the run's figure process when one
    is open (:func:`figure_writer`), here otherwise. Returns the paths."""
    writer = _WRITER.get()
    if writer is None:
        return _write(fig, Path(out), stem, layout)
    return writer.submit(fig, Path(out), stem, layout)


# --- figures drawn in a second process ---------------------------------------------------------
# Drawing and encoding the figures of the quick start takes about a third of its time on one
# core (matplotlib's text layout and Agg/SVG rendering are Python-bound); the machine the tool
# is built for has two. A run therefore pickles each finished figure (cheap: the line data are
# numpy arrays) to one worker process, which lays it out and writes it while the run goes on
# computing. The run waits for every figure before it writes its final result (results.json
# names them), a failed write in the worker comes back as the same OutputError naming the file,
# and an interrupted run lets the figure being written finish (atomically) and drops the rest.
_WRITER: contextvars.ContextVar = contextvars.ContextVar("piezoctl_figure_writer", default=None)


def _worker_init():
    """The figure process: SIGINT/SIGTERM are the parent's to handle (it stops this process),
    nothing on stdout (a ``--json`` document is there), no warnings printed."""
    import signal
    import sys
    import warnings

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    try:
        os.dup2(2, 1)
    except OSError:  # pragma: no cover
        pass
    sys.stdout = sys.stderr
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    _plt()


def _render(data: bytes, out: str, stem: str, layout: bool) -> list[str]:
    import pickle

    plt = _plt()
    fig = pickle.loads(data)
    try:
        return [str(p) for p in _write(fig, Path(out), stem, layout)]
    finally:
        plt.close(fig)


class FigureWriter:
    """The figure process of one run (started at its first figure; see the comment above)."""

    def __init__(self):
        self._pool = None
        self._jobs: list = []  # (future, pickled figure, out, stem, layout)
        self._disabled = os.environ.get("PIEZOCTL_FIGURE_PROCESS", "1") == "0"

    def submit(self, fig, out: Path, stem: str, layout: bool) -> list[Path]:
        import pickle

        from piezoctl.io.output import _check_confined

        paths = [out / f"{stem}.{ext}" for ext in FORMATS]
        for p in paths:
            _check_confined(p)  # the worker writes where the run may write, nowhere else
        self._raise_failed()
        try:
            data = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # a figure that does not pickle is written here
            return _write(fig, out, stem, layout)
        fut = self._submit(data, out, stem, layout)
        if fut is None:
            return _write(fig, out, stem, layout)
        self._jobs.append((fut, data, out, stem, layout))
        return paths

    def _submit(self, data, out, stem, layout):
        if self._disabled:
            return None
        if self._pool is not None:
            return self._pool.submit(_render, data, str(out), stem, layout)
        import multiprocessing
        import signal
        from concurrent.futures import ProcessPoolExecutor

        # The worker is started inside the first submit. It must never see a Ctrl-C itself (a
        # KeyboardInterrupt there would print a traceback): an ignored signal stays ignored
        # across exec, and Python then installs no handler of its own. Signals are blocked
        # meanwhile, so one that arrives is delivered to this process just after, not lost.
        sigs = {signal.SIGINT, signal.SIGTERM}
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
        old = {s: signal.getsignal(s) for s in sigs}
        try:
            for s in sigs:
                signal.signal(s, signal.SIG_IGN)
            self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_worker_init)
            return self._pool.submit(_render, data, str(out), stem, layout)
        except (OSError, RuntimeError, ValueError):  # no second process here: draw in this one
            self._disabled = True
            self._pool = None
            return None
        finally:
            for s, h in old.items():
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)

    def _raise_failed(self):
        """A figure that already failed stops the run at once (disk full: OutputError)."""
        for fut, *_ in self._jobs:
            if fut.done() and not fut.cancelled() and fut.exception() is not None:
                self.wait()

    def wait(self):
        """Every submitted figure written; the first failure raised. Figures the worker could
        not write because it died (killed, out of memory) are written here."""
        from concurrent.futures.process import BrokenProcessPool

        jobs, self._jobs = self._jobs, []
        try:
            for i, (fut, data, out, stem, layout) in enumerate(jobs):
                try:
                    fut.result()
                except BrokenProcessPool:
                    self._disabled = True
                    _render(data, str(out), stem, layout)
        except BaseException:
            self._jobs = jobs[i + 1:]
            self.abort()
            raise

    def abort(self):
        """Drop the figures not yet started; the one being written finishes (atomically)."""
        for fut, *_ in self._jobs:
            fut.cancel()
        self._jobs = []
        self.close()

    def close(self):
        if self._pool is not None:
            pool, self._pool = self._pool, None
            pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def figure_writer():
    """Figures saved in this block are written by a second process; at the block's end every
    one is written (or the first failure raised); an exception leaving the block drops those
    not yet started."""
    writer = FigureWriter()
    token = _WRITER.set(writer)
    try:
        yield writer
        writer.wait()
    except BaseException:
        writer.abort()
        raise
    finally:
        _WRITER.reset(token)
        writer.close()


def wait_figures():
    """Block until every figure of the current run is written (before its final result)."""
    writer = _WRITER.get()
    if writer is not None:
        writer.wait()


def write_plots(ctx, docs: dict) -> list[Path]:
    plt = _plt()
    out = ctx.out
    files: list[Path] = []
    perf = ctx.spec.performance
    for name, v in (ctx.verify_objects or {}).items():
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        t_ms = v.t * 1e3
        axes[0].plot(t_ms, v.y_nominal, color="k")
        axes[0].set_title(f"{name}: nominal")
        # the family as one collection (one artist for all plants: drawn much faster)
        from matplotlib.collections import LineCollection

        axes[1].add_collection(LineCollection([np.column_stack([t_ms, yi]) for yi in v.y],
                                              colors=[f"C{i % 10}" for i in range(len(v.y))],
                                              linewidths=0.8, alpha=0.7))
        axes[1].autoscale_view()
        axes[1].set_title(f"{name}: family ({len(v.y)} plants), worst settling "
                          f"{v.worst_settling_time * 1e3:.2f} ms")
        for ax in axes:
            ax.axhspan(1 - perf.settling_band, 1 + perf.settling_band, color="0.9")
            ax.axvline(perf.settling_time * 1e3, color="r", ls="--", lw=0.8)
            ax.set_xlabel("time [ms]")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("output (unit step)")
        files += _save(fig, out, f"step_{name}")
        plt.close(fig)
    files += _plot_step_all(plt, out, ctx.verify_objects or {}, perf)
    p = ctx.problem
    w = np.logspace(1, 6, 3000)
    fig, ax = plt.subplots(figsize=(7, 4))
    F = p.filter(docs["shape"]["params"]) if "shape" in docs else None
    for th in p.box.vertices():
        G = p.family.member(th)
        ax.loglog(w, np.abs((G * F if F is not None else G).freqresp(w)), lw=0.7, alpha=0.7)
    ax.loglog(w, np.abs(p.nominal.freqresp(w)), "k", lw=2, label="nominal")
    ax.set_title("shaped family (vertices) vs nominal" if F is not None else
                 "family (vertices) vs nominal")
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("|G(jw)|")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    files += _save(fig, out, "bode_shaped")
    plt.close(fig)
    data = np.loadtxt(out / "chordal_worst.csv", delimiter=",", skiprows=1)
    data = data[data[:, 0] > 0]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogx(data[:, 0], data[:, 1])
    i = int(np.argmax(data[:, 1]))
    ax.plot(data[i, 0], data[i, 1], "o", color="r",
            label=f"worst {data[i, 1]:.6f} at {data[i, 0]:.6g} rad/s")
    ax.legend()
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("chordal distance")
    ax.set_title("chordal distance, worst plant vs nominal")
    ax.grid(alpha=0.3, which="both")
    files += _save(fig, out, "chordal_worst")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for stage in ("nugap", "shape", "pid"):
        h = docs.get(stage, {}).get("history")
        if h:
            ax.plot(np.arange(1, len(h) + 1), h, label=stage)
    ax.set_xlabel("HKA iteration")
    ax.set_ylabel("best cost")
    ax.legend()
    ax.grid(alpha=0.3)
    files += _save(fig, out, "hka_convergence")
    plt.close(fig)
    return files


def _plot_step_all(plt, out: Path, designs: dict, perf) -> list[Path]:
    """The worst-case step response (the plant of the worst settling time) of every design side
    by side, with the nominal response, the band and the required settling time."""
    if not designs:
        return []
    n = len(designs)
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 5.5), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1.4]})
    for j, (name, v) in enumerate(designs.items()):
        i = v.labels.index(v.worst_plants["settling_time"]["plant"])
        t_ms = v.t * 1e3
        ax = axes[0, j]
        ax.axhspan(1 - perf.settling_band, 1 + perf.settling_band, color="0.9")
        ax.axvline(perf.settling_time * 1e3, color="r", ls="--", lw=0.8)
        ax.plot(t_ms, v.y_nominal, color="0.5", lw=0.8, label="nominal")
        ax.plot(t_ms, v.y[i], color="C0", lw=1.0, label=f"worst: {v.labels[i]}")
        ax.set_title(f"{name}\nworst settling {v.worst_settling_time * 1e3:.2f} ms, "
                     f"overshoot {v.worst_overshoot:.2f} %", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(alpha=0.3)
        axes[1, j].plot(t_ms, v.u[i], color="C1", lw=0.8)
        axes[1, j].set_xlabel("time [ms]")
        axes[1, j].grid(alpha=0.3)
    axes[0, 0].set_ylabel("output (unit step)")
    axes[1, 0].set_ylabel("control u")
    files = _save(fig, out, "step_worst_all")
    plt.close(fig)
    return files


def plot_identify(out: Path, res) -> list[Path]:
    """Measured against simulated output and the residual, one figure per experiment."""
    plt = _plt()
    files = []
    for f in res.experiments:
        e = f.experiment
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1]})
        axes[0].plot(e.t, e.y, lw=0.8, label="measured")
        axes[0].plot(e.t, f.y_hat, lw=0.8, label=f"model (fit {f.fit_percent:.2f} %)")
        axes[0].legend()
        axes[0].set_title(f"{f.name}: {f.model}", fontsize=8)
        axes[1].plot(e.t, e.y - f.y_hat, lw=0.6, color="k")
        axes[1].set_ylabel("residual")
        axes[1].set_xlabel("time [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
        files += _save(fig, out, f"identify_{f.name}")
        plt.close(fig)
    return files


def plot_implementation(ctx, res, designs) -> list[Path]:
    """Per design: the continuous and the sampled worst-case step responses (output and control
    voltage), and the worst settling time against the sampling rate."""
    from piezoctl.stages.implement import continuous_responses
    from piezoctl.io.pipeline import read_artifact

    plt = _plt()
    out = ctx.out
    files: list[Path] = []
    perf = ctx.spec.performance
    impl = ctx.spec.implementation
    ref = impl.reference
    ver = read_artifact(ctx, "verify")
    thetas = np.array(res.thetas)
    by_name = {d.name: d for d in designs}
    for name, fig in res.figures.items():
        r = fig.response
        i_s = int(np.argmax(fig.settling_time))
        cont_ts = ver.get(name, {}).get("settling_time")
        i_c = int(np.argmax([float(x) for x in cont_ts])) if cont_ts else i_s
        idx = sorted({i_c, i_s})
        v = (ctx.verify_objects or {}).get(name)
        if v is not None and list(v.labels) == list(res.labels):  # same run: reuse
            cr = type("R", (), {"t": v.t, "y": v.y[idx], "u": v.u[idx]})
        else:
            t_, y_, u_ = continuous_responses(by_name[name], ctx.problem, thetas[idx],
                                              ctx.spec.verify.t_final, ctx.spec.verify.dt)
            cr = type("R", (), {"t": t_, "y": y_, "u": u_})
        f, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 2]})
        for j, i in enumerate(idx):
            lab = res.labels[i]
            tag = "continuous worst" if i == i_c else "continuous"
            ax1.plot(cr.t * 1e3, cr.y[j] * ref, lw=1.0, ls="-" if i == i_c else ":",
                     color="C0", label=f"{tag} ({lab})")
            ax2.plot(cr.t * 1e3, cr.u[j] * ref, lw=1.0, ls="-" if i == i_c else ":",
                     color="C0")
        ax1.plot(r.t_dense * 1e3, r.y_dense[i_s], lw=1.0, color="C3",
                 label=f"sampled worst ({res.labels[i_s]}), {fig.rate:g} Hz")
        ax2.step(r.t * 1e3 + impl.computation_delay / fig.rate * 1e3, r.u[i_s], where="post",
                 lw=0.9, color="C3")
        ax1.axhspan(ref * (1 - perf.settling_band), ref * (1 + perf.settling_band), color="0.9")
        ax1.axvline(perf.settling_time * 1e3, color="k", ls="--", lw=0.8)
        if impl.u_limits:
            for lim in impl.u_limits:
                ax2.axhline(lim, color="0.5", ls="--", lw=0.8)
        ts = (f"settling {fig.worst_settling_time * 1e3:.3f} ms"
              if np.isfinite(fig.worst_settling_time) else "not settled")
        ax1.set_title(f"{name}: sampled {ts} ({impl.method}, {impl.precision}, computation "
                      f"delay {impl.computation_delay:g})", fontsize=10)
        ax1.set_ylabel("output (plant units)")
        ax2.set_ylabel("DAC voltage")
        ax2.set_xlabel("time [ms]")
        ax1.legend(fontsize=8)
        for ax in (ax1, ax2):
            ax.grid(alpha=0.3)
        files += _save(f, out, f"implementation_{name}")
        plt.close(f)
    rates = np.array(res.sweep["rates"])
    if rates.size:
        f, ax = plt.subplots(figsize=(7, 4))
        top = None
        for name, sw in res.sweep["designs"].items():
            ts = np.array([float(row["worst_settling_time"]) for row in sw["figures"]]) * 1e3
            ax.semilogx(rates, np.where(np.isfinite(ts), ts, np.nan), "o-", label=name)
            bad = ~np.isfinite(ts)
            if bad.any():
                top = top or ctx.spec.verify.t_final * 1e3
                ax.plot(rates[bad], np.full(bad.sum(), top), "x", color="k")
        ax.axhline(perf.settling_time * 1e3, color="r", ls="--", lw=0.8, label="required")
        ax.set_xticks(rates)
        ax.set_xticklabels([f"{r:g}" for r in rates])
        ax.minorticks_off()
        ax.set_xlabel("sampling rate [Hz]")
        ax.set_ylabel("worst settling time [ms]")
        ax.set_title("sampled loop against the rate (x: not settled / unstable)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
        files += _save(f, out, "rate_sweep")
        plt.close(f)
    return files
