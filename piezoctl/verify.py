"""Verification over the uncertain family: step responses (delay exact) and b per plant.

For the PID the loop is u = F K e (the shaping filter in series with the PID, as in the paper);
for the H-infinity design u = K e. Plants: the nominal model, the central plant, every vertex of
the box and ``n_random`` seeded random plants. For every plant: settling time (band from the
spec, around the setpoint), overshoot, steady-state error, peak control, and b(G_theta F, K)
(resp. b(G_theta, K)) with exact closed-loop stability, so the robustness claim is checked plant
by plant instead of only through the nu-gap inequality.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from piezoctl.margins import stability_margin
from piezoctl.problem import Problem
from piezoctl.simulate import coarsen, simulate_step_converged, step_metrics
from piezoctl.system import DelayTF


def to_statespace(G: DelayTF):
    """Rational DelayTF -> control.StateSpace (checked against the transfer function)."""
    import control

    if G.delay:
        raise ValueError("controller with a delay")
    S = control.tf2ss(control.tf(G.num, G.den))
    w = np.logspace(-1, 7, 50)
    ref = G.freqresp(w)
    got = np.squeeze(S(1j * w))
    err = np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1e-300))
    if err > 1e-6:  # pragma: no cover - guards against an ill-conditioned realization
        raise ArithmeticError(f"state-space realization of {G} is inaccurate ({err:.2g})")
    return S


def verification_plants(problem: Problem, n_random: int, seed: int) -> tuple[np.ndarray, list]:
    box = problem.box
    V = box.vertices()
    R = box.sample(n_random, np.random.default_rng(seed)) if n_random else np.zeros((0, len(
        box.names)))
    thetas = np.vstack([problem.central[None, :], V, R])
    labels = (["central"] + [f"vertex{i + 1}" for i in range(len(V))]
              + [f"random{i + 1}" for i in range(len(R))])
    return thetas, labels


@dataclass
class DesignVerification:
    name: str
    labels: list
    thetas: list
    settling_time: list
    overshoot: list
    steady_state_error: list
    peak_control: list
    b: list
    stable: list
    nominal: dict
    worst_settling_time: float
    worst_overshoot: float
    worst_steady_state_error: float
    worst_peak_control: float
    min_b: float
    all_stable: bool
    passes: dict
    meets_spec: bool
    settling_band: float
    delay_exact: bool
    simulation: dict
    t: np.ndarray = field(repr=False, default=None)
    y: np.ndarray = field(repr=False, default=None)
    u: np.ndarray = field(repr=False, default=None)
    y_nominal: np.ndarray = field(repr=False, default=None)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("t", "y", "u",
                                                                     "y_nominal")}


def verify_design(name: str, problem: Problem, K: DelayTF | object, *, F: DelayTF | None,
                  nominal: DelayTF, thetas: np.ndarray, labels: list, perf, t_final: float,
                  dt: float) -> DesignVerification:
    """Simulate and check one controller over the verification plants.

    ``K`` is a rational DelayTF or a control.StateSpace; ``F`` (optional) is applied in series
    (u = F K e). ``nominal`` is simulated with K alone (it already contains the shaping).
    """
    import control

    if isinstance(K, DelayTF):
        K_tf, K_ss = K, to_statespace(K)
    else:
        K_ss = K
        Kt = control.tf(K)
        K_tf = DelayTF(np.asarray(Kt.num[0][0], float), np.asarray(Kt.den[0][0], float))
    C_ss = control.series(to_statespace(F), K_ss) if F is not None else K_ss
    r = problem.family.batch(thetas)
    nums, dens, delays = list(r.num), list(r.den), list(r.delay)
    joint = F is None and len(nominal.den) == r.den.shape[1]  # same loop and order: one batch
    if joint:
        nums, dens, delays = nums + [nominal.num], dens + [nominal.den], delays + [nominal.delay]
    resp, acc = simulate_step_converged(nums, dens, delays, C_ss, t_final, dt)
    if joint:
        from piezoctl.simulate import StepResponse

        nresp = StepResponse(resp.t, resp.y[-1:], resp.u[-1:], resp.delay_exact)
        resp = StepResponse(resp.t, resp.y[:-1], resp.u[:-1], resp.delay_exact)
        nacc = acc
    else:
        nresp, nacc = simulate_step_converged([nominal.num], [nominal.den], [nominal.delay],
                                              K_ss, t_final, dt)
    met = step_metrics(resp, perf.settling_band)
    nmet = step_metrics(nresp, perf.settling_band)
    resp, nresp = coarsen(resp, dt), coarsen(nresp, dt)
    bs, stables = [], []
    for th in thetas:
        G = problem.family.member(th)
        m = stability_margin(G * F if F is not None else G, K_tf)
        bs.append(m.b)
        stables.append(m.stable)
    worst = {"settling": float(np.max(met.settling_time)),
             "overshoot": float(np.max(met.overshoot)),
             "sse": float(np.max(met.steady_state_error)),
             "peak": float(np.max(met.peak_control))}
    all_stable = bool(all(stables))
    passes = {"settling_time": worst["settling"] <= perf.settling_time,
              "overshoot": worst["overshoot"] <= perf.max_overshoot + perf.overshoot_tolerance,
              "steady_state_error": worst["sse"] <= perf.steady_state_error,
              "robust_stability": all_stable}
    nominal_d = {"settling_time": float(nmet.settling_time[0]),
                 "overshoot": float(nmet.overshoot[0]),
                 "steady_state_error": float(nmet.steady_state_error[0]),
                 "peak_control": float(nmet.peak_control[0])}
    return DesignVerification(
        name=name, labels=list(labels), thetas=[list(map(float, t)) for t in thetas],
        settling_time=met.settling_time.tolist(), overshoot=met.overshoot.tolist(),
        steady_state_error=met.steady_state_error.tolist(),
        peak_control=met.peak_control.tolist(), b=bs, stable=stables, nominal=nominal_d,
        worst_settling_time=worst["settling"], worst_overshoot=worst["overshoot"],
        worst_steady_state_error=worst["sse"], worst_peak_control=worst["peak"],
        min_b=float(min(bs)), all_stable=all_stable, passes=passes,
        meets_spec=bool(all(passes.values())), settling_band=perf.settling_band,
        delay_exact=resp.delay_exact,
        simulation={"family": acc, "nominal": nacc, "scheme": "exact discretization of the "
                    "loop, delayed control by cubic Hermite interpolation (whole-step delays) "
                    "or linear interpolation; step halved until two steps agree"},
        t=resp.t, y=resp.y, u=resp.u, y_nominal=nresp.y[0])
