"""The figure process: a run's figures drawn and written beside its computation.

Drawing and encoding the quick start's figures is about a third of its time on one core
(matplotlib's text layout and its Agg and SVG renderers are Python-bound), and the machine the
tool is built for has two. Inside :func:`figure_writer` (every run of the pipeline opens one), a
finished figure is pickled (cheap: its line data are numpy arrays) and sent to one worker
process, which lays it out and writes its PNG and SVG atomically while the run goes on. The run
waits for every figure before it writes its final result (``results.json`` names them).

Why a plain subprocess and not multiprocessing: a ``spawn`` worker re-imports the caller's main
script (a user script without a ``__main__`` guard would run its design again in the worker),
and a worker in the run's process group receives the terminal's Ctrl-C and prints a
KeyboardInterrupt of its own. This worker runs ``python -c`` in a session of its own (no
terminal signal reaches it), reads length-prefixed pickled jobs on stdin and answers each on
stdout, and ends at the end of its input, so it cannot outlive the run (not even a killed one).

Guarantees: a figure file is complete or absent; a failed write comes back as the same
:class:`~piezoctl.errors.OutputError` naming the file; when the worker cannot start or dies, its
figures are written in the run's own process; an interrupted run stops the worker after the
figure it is writing (SIGTERM between figures, never inside a write) and drops the rest.
``PIEZOCTL_FIGURE_PROCESS=0`` writes every figure in the run's process.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import pickle
import struct
import subprocess
import sys
import threading
from concurrent.futures import Future
from pathlib import Path

_HEADER = struct.Struct("<Q")
_WRITER: contextvars.ContextVar = contextvars.ContextVar("piezoctl_figure_writer", default=None)


class _WorkerGone(Exception):
    """The worker ended before answering (it could not start, crashed or was killed)."""


def _send(fh, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_HEADER.pack(len(data)))
    fh.write(data)
    fh.flush()


def _receive(fh):
    """The next message, or None at the end of the stream."""
    head = fh.read(_HEADER.size)
    if len(head) < _HEADER.size:
        return None
    (n,) = _HEADER.unpack(head)
    data = fh.read(n)
    if len(data) < n:
        return None
    return pickle.loads(data)


def current_writer():
    """The figure writer of the current run, or None (figures are then written in place)."""
    return _WRITER.get()


class FigureWriter:
    """The worker of one run, started at its first figure."""

    def __init__(self):
        self._proc: subprocess.Popen | None = None
        self._jobs: list = []  # (future, pickled figure, out, stem, layout)
        self._futures: dict[int, Future] = {}
        self._guard = threading.Lock()
        self._sender: threading.Thread | None = None
        self._receiver: threading.Thread | None = None
        self._gone = False  # the worker ended: later figures are written in the run's process
        self._outbox: list = []
        self._outbox_ready = threading.Condition(self._guard)
        self._closing = False
        self._disabled = os.environ.get("PIEZOCTL_FIGURE_PROCESS", "1") == "0"

    # --- the run's side ---------------------------------------------------------------------
    def submit(self, fig, out: Path, stem: str, layout: bool) -> list[Path]:
        from piezoctl.io.output import _check_confined
        from piezoctl.io.plots import FORMATS, _write

        paths = [out / f"{stem}.{ext}" for ext in FORMATS]
        for p in paths:
            _check_confined(p)  # the worker writes where the run may write, nowhere else
        self._raise_failed()
        if self._disabled or not self._start():
            return _write(fig, out, stem, layout)
        try:
            data = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # a figure that does not pickle is written here
            return _write(fig, out, stem, layout)
        fut: Future = Future()
        with self._guard:
            if not self._gone:
                job_id = len(self._jobs)
                self._futures[job_id] = fut
                self._jobs.append((fut, data, out, stem, layout))
                self._outbox.append((job_id, data, str(out), stem, layout))
                self._outbox_ready.notify()
                return paths
        return _write(fig, out, stem, layout)

    def _start(self) -> bool:
        if self._proc is not None:
            return True
        import piezoctl

        env = dict(os.environ)
        root = str(Path(piezoctl.__file__).resolve().parents[1])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"]
                                    if env.get("PYTHONPATH") else "")
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", "from piezoctl.io.figureproc import serve; serve()"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                env=env, start_new_session=True, close_fds=True)
        except OSError:  # no second process here: write the figures in this one
            self._disabled = True
            return False
        self._sender = threading.Thread(target=self._send_loop, name="piezoctl-figures-send",
                                        daemon=True)
        self._receiver = threading.Thread(target=self._receive_loop, daemon=True,
                                          name="piezoctl-figures-receive")
        self._sender.start()
        self._receiver.start()
        return True

    def _send_loop(self):
        """Jobs to the worker's stdin in order; its end closes stdin (the worker then ends)."""
        stdin = self._proc.stdin
        try:
            while True:
                with self._guard:
                    while not self._outbox and not self._closing:
                        self._outbox_ready.wait()
                    if not self._outbox:
                        break
                    job = self._outbox.pop(0)
                _send(stdin, job)
        except (OSError, ValueError):  # the worker is gone: the receiver fails its futures
            pass
        finally:
            with contextlib.suppress(OSError, ValueError):
                stdin.close()

    def _receive_loop(self):
        stdout = self._proc.stdout
        try:
            while True:
                msg = _receive(stdout)
                if msg is None:
                    break
                job_id, error = msg
                with self._guard:
                    fut = self._futures.pop(job_id, None)
                if fut is not None and fut.set_running_or_notify_cancel():
                    if error is None:
                        fut.set_result(None)
                    else:
                        fut.set_exception(error)
        except (OSError, ValueError, EOFError, pickle.UnpicklingError):
            pass
        with self._guard:  # whatever is left was not written by the worker
            left, self._futures = list(self._futures.values()), {}
            self._gone = True
        for fut in left:
            if fut.set_running_or_notify_cancel():
                fut.set_exception(_WorkerGone())

    def _raise_failed(self):
        """A figure that already failed stops the run at once (disk full: OutputError)."""
        for fut, *_ in self._jobs:
            if fut.done() and not fut.cancelled():
                exc = fut.exception()
                if exc is not None and not isinstance(exc, _WorkerGone):
                    self.wait()

    def wait(self):
        """Every submitted figure written, the first failure raised. Figures the worker did not
        write because it ended (could not start, crashed, killed) are written here."""
        from piezoctl.io.plots import _render

        jobs, self._jobs = self._jobs, []
        for i, (fut, data, out, stem, layout) in enumerate(jobs):
            try:
                try:
                    fut.result()
                except _WorkerGone:
                    _render(data, out, stem, layout)
            except BaseException:
                self._jobs = jobs[i + 1:]
                self.abort()
                raise

    def abort(self):
        """Drop the figures not yet sent; stop the worker after the figure it is writing."""
        with self._guard:
            self._outbox.clear()
        for fut, *_ in self._jobs:
            fut.cancel()
        self._jobs = []
        if self._proc is not None and self._proc.poll() is None:
            import signal

            with contextlib.suppress(OSError):
                self._proc.send_signal(signal.SIGTERM)  # the worker stops between figures
        self.close()

    def close(self):
        """Close the worker's input and wait for it to end (it ends at the end of its input)."""
        if self._proc is None:
            return
        with self._guard:
            self._closing = True
            self._outbox_ready.notify()
        proc, self._proc = self._proc, None
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:  # pragma: no cover - a figure that never ends
            proc.kill()
            proc.wait()
        for t in (self._sender, self._receiver):
            if t is not None:
                t.join(timeout=5)
        for fh in (proc.stdout,):
            with contextlib.suppress(OSError, ValueError):
                fh.close()


@contextlib.contextmanager
def figure_writer():
    """Figures saved in this block (:func:`piezoctl.io.plots._save`) are written by the figure
    process; at the block's end every one is written (or the first failure raised); an
    exception leaving the block drops those not yet started."""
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


# --- the worker's side ---------------------------------------------------------------------------
def serve() -> None:
    """The worker: render each job read on stdin, answer (job id, None or the exception) on
    stdout; end at the end of stdin, or at SIGTERM once the current figure is written."""
    import signal
    import warnings

    import numpy as np

    from piezoctl.io.plots import _plt, _render

    state = {"busy": False, "stop": False}

    def on_term(signum, frame):
        if state["busy"]:
            state["stop"] = True  # finish this figure (atomically), then end
        else:
            os._exit(0)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing else may write to the answer channel
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    _plt()
    while not state["stop"]:
        job = _receive(stdin)
        if job is None:
            break
        job_id, data, out, stem, layout = job
        state["busy"] = True
        try:
            _render(data, out, stem, layout)
            error = None
        except Exception as exc:  # noqa: BLE001 - sent back to the run, which raises it
            error = exc
        state["busy"] = False
        try:
            _send(stdout, (job_id, error))
        except (pickle.PicklingError, TypeError, AttributeError):
            _send(stdout, (job_id, RuntimeError(f"{type(error).__name__}: {error}")))
        except (OSError, ValueError):
            break
