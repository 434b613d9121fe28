"""Output-error identification of ``(b1 s + b0) e^{-t0 s} / (s^2 + a1 s + a0)`` (Section 3.1).

The model's response to the *measured* input is simulated and the output error minimized with
``scipy.optimize.least_squares``. The simulation is exact for an input that is linear between
samples, with the delay t0 a continuous value: the delayed input has its breakpoints between
samples, so each sample interval is integrated in two sub-steps (matrix exponentials), which gives
a discrete transfer function applied with ``scipy.signal.lfilter``.

Starting points: a grid of natural frequencies and damping ratios (and delays) for the
denominator, the numerator then solved by linear least squares (the output is linear in it);
the best few starts are refined. Standard errors come from the Jacobian at the optimum,
``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance (as MATLAB's tfest reports).

A parameter the data cannot determine is flagged in words: a relative standard error above 10 %,
model poles far above the band the input excites, or a dynamic model that fits no better than a
static gain with delay (a 1 Hz sine does not excite a 700 Hz resonance).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter, ss2tf

from piezoctl.data import Experiment
from piezoctl.errors import InputError
from piezoctl.simulate import companion, foh_discretize

REL_SE_DETERMINED = 0.10


# --- model structure ------------------------------------------------------------------------
@dataclass(frozen=True)
class Structure:
    """``num(s) e^{-t0 s} / den(s)`` with a monic denominator.

    ``num = free(s) * prod(s + z)`` over the fixed ``zeros`` (e.g. ``(39850,)`` for eq. 10); the
    free polynomial has coefficients ``b{j}`` (or ``k`` when it is a constant), the denominator
    ``a{j}``; ``fixed`` pins any parameter (including ``t0``) to a value.
    """

    num_order: int = 1
    den_order: int = 2
    zeros: tuple = ()
    fixed: dict = field(default_factory=dict)
    delay: bool = True
    offset: bool = True

    def __post_init__(self):
        if self.den_order < 1 or self.num_order < 0 or self.num_order > self.den_order:
            raise InputError("identify: need 0 <= num_order <= den_order and den_order >= 1")
        if len(self.zeros) > self.num_order:
            raise InputError("identify: more fixed zeros than the numerator order")
        unknown = [k for k in self.fixed if k not in self.all_names]
        if unknown:
            raise InputError(f"identify: cannot fix {', '.join(unknown)}: parameters are "
                             f"{', '.join(self.all_names)}")

    @property
    def free_degree(self) -> int:
        return self.num_order - len(self.zeros)

    @property
    def num_names(self) -> list[str]:
        d = self.free_degree
        return ["k"] if d == 0 and self.zeros else [f"b{j}" for j in range(d, -1, -1)]

    @property
    def den_names(self) -> list[str]:
        return [f"a{j}" for j in range(self.den_order - 1, -1, -1)]

    @property
    def all_names(self) -> list[str]:
        return self.num_names + self.den_names + ["t0", "y0"]

    @property
    def names(self) -> list[str]:
        """The free (estimated) parameters; ``y0`` is a constant output offset (the residual
        operating-point offset of the measurement)."""
        return [n for n in self.all_names if n not in self.fixed
                and (n != "t0" or self.delay) and (n != "y0" or self.offset)]

    def full(self, theta: np.ndarray) -> dict:
        vals = dict(zip(self.names, map(float, theta)))
        for n in self.all_names:
            if n not in vals:
                vals[n] = float(self.fixed.get(n, 0.0))
        return vals

    def polys(self, vals: dict) -> tuple[np.ndarray, np.ndarray, float]:
        free = np.array([vals[n] for n in self.num_names])
        num = free
        for z in self.zeros:
            num = np.polymul(num, [1.0, float(z)])
        den = np.concatenate([[1.0], [vals[n] for n in self.den_names]])
        return num, den, vals["t0"]

    def expression(self, vals: dict) -> str:
        from piezoctl.system import DelayTF

        num, den, t0 = self.polys(vals)
        return str(DelayTF(num, den, max(t0, 0.0)))

    def describe(self) -> str:
        nz = "".join(f"(s+{z:g})" for z in self.zeros)
        free = " + ".join(f"{n} s^{j}" if j > 1 else (f"{n} s" if j == 1 else n)
                          for n, j in zip(self.num_names, range(self.free_degree, -1, -1)))
        den = " + ".join(["s^%d" % self.den_order] + [
            (f"{n} s^{j}" if j > 1 else (f"{n} s" if j == 1 else n))
            for n, j in zip(self.den_names, range(self.den_order - 1, -1, -1))])
        return f"({free}){nz} e^(-t0 s) / ({den})"


# --- exact simulation for piecewise-linear inputs with a continuous delay -----------------------
def discrete_filter(num, den, t0: float, dt: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(b, a, m) such that y = lfilter(b, a, u shifted by m samples) is the exact response of
    num/den e^{-t0 s} to the input that is linear between samples."""
    A, B, C, D = companion(np.asarray(num, float), np.asarray(den, float))
    D = float(D[0, 0])
    n = A.shape[0]
    steps = t0 / dt
    m = int(np.floor(steps + 1e-12))
    f = steps - m
    if f < 1e-12:
        f = 0.0
    if f == 0.0:
        Phi, G0, G1 = foh_discretize(A, B, dt)
        P, Q, R = G1, G0 - G1, np.zeros_like(G0)
    else:
        Pa, G0a, G1a = foh_discretize(A, B, f * dt)
        Pb, G0b, G1b = foh_discretize(A, B, (1 - f) * dt)
        Phi = Pb @ Pa
        P = G1b * (1 - f)
        Q = Pb @ ((G0a - G1a) * (1 - f) + G1a) + (G0b - G1b) + G1b * f
        R = Pb @ (G0a - G1a) * f
    nums = []
    for Bj in (P, Q, R):
        nb, den_z = ss2tf(Phi, Bj, C, np.zeros((1, 1)))
        nums.append(np.concatenate([np.zeros(n + 1 - nb.shape[1]), nb[0]]))
    den_z = np.asarray(den_z, float)
    # H(z) = [numP z^2 + numQ z + numR] / (den z) + D ((1-f) z + f) / z
    top = (np.concatenate([nums[0], [0.0, 0.0]]) + np.concatenate([[0.0], nums[1], [0.0]])
           + np.concatenate([[0.0, 0.0], nums[2]]))
    bottom = np.concatenate([den_z, [0.0]])
    if D != 0:
        top = top + np.concatenate([[0.0], np.polymul(den_z, [D * (1 - f), D * f])])
    k = len(top) - len(bottom)  # top has degree n + 1 at most
    bottom = np.concatenate([np.zeros(max(k, 0)), bottom])
    top = np.concatenate([np.zeros(max(-k, 0)), top])
    lead = np.flatnonzero(bottom)[0]
    return top[lead:] / bottom[lead], bottom[lead:] / bottom[lead], m


def simulate(num, den, t0: float, u: np.ndarray, dt: float) -> np.ndarray:
    """Response of num/den e^{-t0 s} to u, exact for u linear between samples.

    The system is at rest with u = 0 before the first sample; if u[0] != 0 the input ramps from
    0 to u[0] over the interval before t = 0 (deviation data with u[0] = 0 are unaffected).
    """
    if len(den) == 1:  # a pure gain: the delayed input itself (exact for linear pieces)
        k = np.arange(len(u)) * dt
        return (num[-1] / den[0]) * np.interp(k - max(t0, 0.0), k, u, left=0.0)
    b, a, m = discrete_filter(num, den, max(t0, 0.0), dt)
    w = np.concatenate([np.zeros(m), u[:len(u) - m]]) if m > 0 else u
    if m >= len(u):
        return np.zeros_like(u)
    return lfilter(b, a, w)


# --- fit ---------------------------------------------------------------------------------------
@dataclass
class ParameterEstimate:
    value: float
    se: float
    rel_se: float
    determined: bool
    note: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class ExperimentFit:
    name: str
    source: str
    n_samples: int
    sample_time: float
    structure: str
    params: dict
    static_gain: ParameterEstimate
    fit_percent: float
    residual_rms: float
    static_fit_percent: float
    static_delay: float
    dynamics_determined: bool
    excitation_bandwidth: float
    model: str
    notes: list
    offsets: dict
    y_hat: np.ndarray = field(repr=False, default=None)
    experiment: Experiment = field(repr=False, default=None)

    def to_dict(self) -> dict:
        return {"name": self.name, "source": self.source, "n_samples": self.n_samples,
                "sample_time": self.sample_time, "structure": self.structure,
                "params": {k: v.to_dict() for k, v in self.params.items()},
                "static_gain": self.static_gain.to_dict(), "fit_percent": self.fit_percent,
                "residual_rms": self.residual_rms, "static_fit_percent": self.static_fit_percent,
                "static_delay": self.static_delay,
                "dynamics_determined": self.dynamics_determined,
                "excitation_bandwidth": self.excitation_bandwidth, "model": self.model,
                "notes": self.notes, "offsets": self.offsets,
                "units": dict(self.experiment.units) if self.experiment is not None else {}}


def excitation_bandwidth(u: np.ndarray, dt: float, fraction: float = 0.999) -> float:
    """Angular frequency below which ``fraction`` of the power of the input's increments lies.

    Increments (a discrete derivative) weight the spectrum by w^2, so a step, whose power is
    spread over all frequencies, counts as broadband, and a slow sine as narrow band.
    """
    du = np.diff(u)
    P = np.abs(np.fft.rfft(du)) ** 2
    if P.sum() == 0:
        return 0.0
    c = np.cumsum(P) / P.sum()
    freqs = np.fft.rfftfreq(len(du), dt) * 2 * np.pi
    return float(freqs[min(np.searchsorted(c, fraction), len(freqs) - 1)])


def _fit_percent(y, yhat) -> float:
    d = np.linalg.norm(y - np.mean(y))
    return float(100 * (1 - np.linalg.norm(y - yhat) / d)) if d > 0 else float("nan")


def _static_fit(exp: Experiment, t0_grid) -> tuple[float, float, float]:
    """Best static model y ~ K u(t - t0) + c: (fit %, K, t0), t0 continuous (grid of whole
    samples, then a bounded scalar search around the best one)."""
    from scipy.optimize import minimize_scalar

    def solve(t0):
        x = simulate([1.0], [1.0], t0, exp.u, exp.dt)
        X = np.column_stack([x, np.ones_like(x)])
        (K, c), *_ = np.linalg.lstsq(X, exp.y, rcond=None)
        return _fit_percent(exp.y, X @ [K, c]), float(K)

    fits = [solve(t0)[0] for t0 in t0_grid]
    i = int(np.argmax(fits))
    lo, hi = t0_grid[max(i - 1, 0)], t0_grid[min(i + 1, len(t0_grid) - 1)]
    t0 = float(t0_grid[i])
    if hi > lo:
        r = minimize_scalar(lambda t: -solve(t)[0], bounds=(lo, hi), method="bounded",
                            options={"xatol": 1e-6 * exp.dt})
        if -r.fun > fits[i]:
            t0 = float(r.x)
    fit, K = solve(t0)
    return fit, K, t0


def _starts(st: Structure, exp: Experiment, t0_max: float, n_keep: int = 4):
    """Candidate starting points: denominator from a (wn, zeta) grid, delay from a grid, numerator
    by linear least squares (the output is linear in the free numerator coefficients)."""
    dt = exp.dt
    T = exp.t[-1]
    w_lo = max(2 * np.pi / T, 1e-3)
    w_hi = 0.9 * np.pi / dt
    wgrid = np.logspace(np.log10(w_lo), np.log10(w_hi), 18)
    zgrid = [0.005, 0.03, 0.15, 0.5, 1.0]
    if "t0" in st.fixed or not st.delay:
        tgrid = [float(st.fixed.get("t0", 0.0))]
    else:
        tgrid = sorted({min(t0_max, k * dt) for k in (0, 1, 2, 4, 8)})
    nd = st.den_order
    cands = []
    for wn in wgrid:
        for z in (zgrid if nd >= 2 else [1.0]):
            if nd == 1:
                den = np.array([1.0, wn])
            else:
                den = np.real(np.poly(np.concatenate([
                    [-z * wn + 1j * wn * np.sqrt(max(1 - z * z, 0)),
                     -z * wn - 1j * wn * np.sqrt(max(1 - z * z, 0))],
                    -wn * np.ones(nd - 2)])))
            for t0 in tgrid:
                cands.append((den, t0))
    scored = []
    y = exp.y
    for den, t0 in cands:
        vals = {n: float(v) for n, v in zip(st.den_names, den[1:])}
        # basis responses of the free numerator monomials times the fixed zeros
        basis = []
        for j in range(st.free_degree, -1, -1):
            mono = np.zeros(st.free_degree + 1)
            mono[st.free_degree - j] = 1.0
            num = mono
            for zz in st.zeros:
                num = np.polymul(num, [1.0, float(zz)])
            basis.append(simulate(num, den, t0, exp.u, dt))
        if st.offset:
            basis.append(np.ones_like(y))
        X = np.column_stack(basis)
        fixed_part = np.zeros_like(y)
        names = st.num_names + (["y0"] if st.offset else [])
        free_idx = [i for i, n in enumerate(names) if n not in st.fixed]
        for i, n in enumerate(names):
            if n in st.fixed:
                fixed_part += st.fixed[n] * X[:, i]
        if free_idx:
            coef, *_ = np.linalg.lstsq(X[:, free_idx], y - fixed_part, rcond=None)
        else:
            coef = np.zeros(0)
        for i, c in zip(free_idx, coef):
            vals[names[i]] = float(c)
        for n in names:
            vals.setdefault(n, float(st.fixed.get(n, 0.0)))
        vals["t0"] = t0
        vals.setdefault("y0", 0.0)
        for n, v in st.fixed.items():
            vals[n] = float(v)
        yhat = X @ np.array([vals[n] for n in names])
        scored.append((float(np.sum((y - yhat) ** 2)), vals))
    scored.sort(key=lambda s: s[0])
    return [v for _, v in scored[:n_keep]]


def _inv_normal(J: np.ndarray) -> np.ndarray:
    """(J^T J)^-1 by SVD; directions the data do not inform (tiny singular values) get inf."""
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    if sv.size == 0 or sv[0] == 0:
        return np.full((J.shape[1], J.shape[1]), np.inf)
    inv = np.zeros_like(sv)
    ok = sv > sv[0] * 1e-12
    inv[ok] = 1.0 / sv[ok] ** 2
    cov = (Vt.T * inv) @ Vt
    if not np.all(ok):
        bad = np.abs(Vt[~ok]).max(axis=0) > 1e-6
        cov[bad, :] = np.inf
        cov[:, bad] = np.inf
    return cov


def fit_experiment(exp: Experiment, st: Structure | None = None, *, t0_max: float | None = None,
                   n_starts: int = 4) -> ExperimentFit:
    """Output-error fit of one experiment; see the module docstring."""
    st = st or Structure()
    dt = exp.dt
    if t0_max is None:
        t0_max = min(0.1 * exp.t[-1], 50 * dt)
    names = st.names
    lo = np.array([0.0 if (n.startswith("a") or n == "t0") else -np.inf for n in names])
    hi = np.array([t0_max if n == "t0" else np.inf for n in names])

    def model(theta):
        vals_ = st.full(theta)
        num, den, t0 = st.polys(vals_)
        return simulate(num, den, t0, exp.u, dt) + vals_["y0"]

    def resid(theta):
        return model(theta) - exp.y

    best = None
    for vals in _starts(st, exp, t0_max, n_starts):
        x0 = np.array([vals[n] for n in names])
        x0 = np.clip(x0, lo, hi)
        scale = np.where(np.abs(x0) > 0, np.abs(x0), 1.0)
        scale[[i for i, n in enumerate(names) if n == "t0"]] = dt
        scale[[i for i, n in enumerate(names) if n == "y0"]] = max(np.std(exp.y), 1e-12)
        try:
            r = least_squares(lambda z, sc=scale: resid(z * sc), x0 / scale, method="trf",
                              bounds=(lo / scale, hi / scale), x_scale=1.0,
                              xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
        except ValueError:
            continue
        if best is None or r.cost < best[0].cost:
            best = (r, scale)
    if best is None:
        raise InputError(f"{exp.source}: the fit failed from every starting point")
    r, scale = best
    theta = r.x * scale
    N, p = len(exp.y), len(theta)
    s2 = 2 * r.cost / max(N - p, 1)
    inv = _inv_normal(r.jac)  # in the scaled coordinates (well conditioned) ...
    cov = np.where(np.isinf(inv), np.inf, s2 * np.where(np.isinf(inv), 0.0, inv))
    cov = cov * np.outer(scale, scale)  # ... then back to the parameters' units
    se = np.sqrt(np.where(np.isfinite(np.diag(cov)), np.maximum(np.diag(cov), 0), np.inf))
    yhat = model(theta)
    fit = _fit_percent(exp.y, yhat)
    vals = st.full(theta)
    num, den, t0 = st.polys(vals)
    # static gain num(0)/den(0) and its standard error by the delta method
    def gain_of(th):
        n_, d_, _ = st.polys(st.full(th))
        return n_[-1] / d_[-1] if d_[-1] != 0 else np.inf

    K = gain_of(theta)
    g = np.array([(gain_of(theta + e) - gain_of(theta - e)) / (2 * e[i]) for i, e in
                  enumerate(np.diag(np.maximum(np.abs(theta) * 1e-6, 1e-12)))])
    K_se = float(np.sqrt(max(g @ cov @ g, 0))) if np.all(np.isfinite(cov)) else np.inf
    t0grid = np.unique(np.clip(np.arange(0, 51) * dt, 0, t0_max))
    sfit, sK, st0 = _static_fit(exp, t0grid)
    wexc = excitation_bandwidth(exp.u, dt)
    poles = np.roots(den) if len(den) > 1 else np.zeros(0)
    wmodel = float(np.max(np.abs(poles))) if poles.size else 0.0
    notes = []
    improves = fit - sfit >= 0.5
    excited = wmodel <= 10 * wexc
    dyn_ok = bool(improves and excited)
    if not improves:
        notes.append(f"the dynamic model fits {fit:.2f} %, a static gain with delay "
                     f"{sfit:.2f} %: the data support only the static gain")
    if not excited:
        notes.append(f"the input excites frequencies up to about {wexc:.3g} rad/s only; the "
                     f"model's poles are at {wmodel:.3g} rad/s: the dynamics are not determined")
    params = {}
    for i, n in enumerate(names):
        v, e = float(theta[i]), float(se[i])
        rel = abs(e / v) if v != 0 else np.inf
        det, note = True, ""
        if not np.isfinite(rel) or rel > REL_SE_DETERMINED:
            det, note = False, f"relative standard error {100 * rel:.3g} %"
        if n == "y0":
            det, note = True, "output offset"
        elif n != "t0" and not dyn_ok:
            # with the dynamics undetermined no single coefficient is (the static gain, a
            # ratio of coefficients, is reported separately)
            det = False
            note = (note + "; " if note else "") + "dynamics not determined by this input"
        if n == "t0" and not dyn_ok:
            note = (note + "; " if note else "") + (
                "an equivalent lag at the excited frequencies only (quasi-static input; "
                "hysteresis shows up as lag too)")
        params[n] = ParameterEstimate(v, e, rel, det, note)
    for n in st.all_names:
        if n in st.fixed or (n == "t0" and not st.delay) or (n == "y0" and not st.offset):
            params[n] = ParameterEstimate(float(vals[n]), 0.0, 0.0, True, "fixed")
    if not dyn_ok and st.den_order >= 1:
        # the static gain is still determined when the static fit is good
        K, K_se = sK, K_se if np.isfinite(K_se) else 0.0
    Krel = abs(K_se / K) if K not in (0, np.inf) else np.inf
    gain = ParameterEstimate(float(K), K_se, Krel, bool(Krel <= REL_SE_DETERMINED),
                             "num(0)/den(0)" + ("" if dyn_ok else
                                                f"; from the static model y = K u(t - "
                                                f"{st0:.4g} s) + c (dynamics not determined)"))
    undetermined = [n for n, pe in params.items() if not pe.determined]
    if undetermined:
        notes.append("not determined by these data: " + ", ".join(undetermined))
    return ExperimentFit(
        name=exp.name, source=exp.source, n_samples=exp.n, sample_time=dt,
        structure=st.describe(), params=params, static_gain=gain, fit_percent=fit,
        residual_rms=float(np.sqrt(np.mean((exp.y - yhat) ** 2))), static_fit_percent=sfit,
        static_delay=st0,
        dynamics_determined=dyn_ok, excitation_bandwidth=wexc, model=st.expression(vals),
        notes=notes, offsets={"u": exp.u_offset, "y": exp.y_offset}, y_hat=yhat, experiment=exp)


@dataclass
class IdentifyResult:
    experiments: list
    box: dict
    box_parameters: list
    excluded: dict
    margin_percent: float
    structure: str

    def to_dict(self) -> dict:
        return {"experiments": [e.to_dict() for e in self.experiments],
                "box": {k: list(v) for k, v in self.box.items()},
                "box_parameters": self.box_parameters, "excluded": self.excluded,
                "margin_percent": self.margin_percent, "structure": self.structure}


def parameter_box(fits: list[ExperimentFit], names: list[str] | None = None,
                  margin_percent: float = 0.0) -> tuple[dict, dict]:
    """Hull of the identified parameters across experiments (determined values only), widened by
    ``margin_percent`` of each value's magnitude on both sides."""
    names = names or [n for n in fits[0].params if fits[0].params[n].note != "fixed"]
    box, excluded = {}, {}
    for n in names:
        vals = [f.params[n].value for f in fits if n in f.params and f.params[n].determined]
        excluded[n] = [f.name for f in fits if n in f.params and not f.params[n].determined]
        if not vals:
            continue
        lo, hi = min(vals), max(vals)
        m = margin_percent / 100.0
        box[n] = (lo - m * abs(lo), hi + m * abs(hi))
    return box, excluded


def identify(experiments: list[Experiment], st: Structure | None = None, *,
             box_parameters: list[str] | None = None, margin_percent: float = 0.0,
             t0_max: float | None = None) -> IdentifyResult:
    st = st or Structure()
    fits = [fit_experiment(e, st, t0_max=t0_max) for e in experiments]
    if box_parameters:
        unknown = [n for n in box_parameters if n not in st.all_names]
        if unknown:
            raise InputError(f"identify.box_parameters: unknown {', '.join(unknown)} "
                             f"(parameters: {', '.join(st.all_names)})")
    box, excluded = parameter_box(fits, box_parameters, margin_percent)
    return IdentifyResult(fits, box, list(box_parameters or box), excluded, margin_percent,
                          st.describe())
