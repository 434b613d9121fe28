"""Closed-loop step responses with the plant's input delay simulated exactly.

Loop: e = r - y, u = C(s) e, y = R(s) u(t - T) for a batch of plants (R_b, T_b) and one
controller C (state space). Both are discretized exactly for inputs that are linear between
samples (first-order hold, matrix exponential), so stiff controllers (a PID filter pole at -1e6)
stay stable at any step. The delay is exact: the plant sees u at t - T, interpolated linearly
between stored samples when T is not a whole number of steps. Because T >= dt breaks the
algebraic loop, each step is explicit: advance the plant with the delayed input, read y, then
advance the controller with e. No Pade approximation is involved (its non-minimum-phase zeros
would add a fake undershoot, methods notes section 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from piezoctl.errors import InputError


def foh_discretize(A, B, h: float):
    """x+ = Phi x + G0 v_k + G1 (v_{k+1} - v_k): exact for v linear on [t_k, t_k + h]."""
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n:n + m] = B * h
    M[n:n + m, n + m:] = np.eye(m)
    E = expm(M)
    return E[:n, :n], E[:n, n:n + m], E[:n, n + m:]


def _companion(num: np.ndarray, den: np.ndarray):
    """Observable canonical realization of num/den (den monic, proper)."""
    lead = float(den[0])
    den = np.asarray(den, float) / lead
    num = np.asarray(num, float) / lead
    n = len(den) - 1
    num = np.concatenate([np.zeros(n + 1 - len(num)), num])
    D = num[0]
    b = num[1:] - D * den[1:]
    A = np.zeros((n, n))
    A[:, 0] = -den[1:]
    if n > 1:
        A[:-1, 1:] = np.eye(n - 1)
    return A, b.reshape(n, 1), np.eye(1, n), np.array([[D]])


@dataclass
class StepResponse:
    t: np.ndarray          # (nt,)
    y: np.ndarray          # (B, nt)
    u: np.ndarray          # (B, nt)
    delay_exact: bool


def simulate_step(plant_nums: list, plant_dens: list, delays, controller, t_final: float,
                  dt: float, r: float = 1.0) -> StepResponse:
    """Unit-step responses of [plant_b, controller] for every plant b (delays exact).

    ``controller`` is a ``control.StateSpace`` (or anything with A, B, C, D). Plants are given by
    numerator/denominator coefficients (all of one order) and delays in seconds.
    """
    delays = np.asarray(delays, float)
    Bn = len(plant_nums)
    if dt <= 0 or t_final <= dt:
        raise InputError("verify: need 0 < dt < t_final")
    dmin = float(delays.min()) if Bn else 0.0
    delay_exact = dmin >= dt
    if 0 < dmin < dt:
        raise InputError(f"verify.dt = {dt:g} must not exceed the smallest delay {dmin:g}")
    nt = int(round(t_final / dt)) + 1
    t = np.arange(nt) * dt
    mats = [_companion(n, d) for n, d in zip(plant_nums, plant_dens)]
    npx = mats[0][0].shape[0]
    Phi = np.empty((Bn, npx, npx))
    G0 = np.empty((Bn, npx))
    G1 = np.empty((Bn, npx))
    Cp = np.empty((Bn, npx))
    Dp = np.empty(Bn)
    for i, (A, B, C, D) in enumerate(mats):
        P_, g0, g1 = foh_discretize(A, B, dt)
        Phi[i], G0[i], G1[i] = P_, g0[:, 0], g1[:, 0]
        Cp[i], Dp[i] = C[0], D[0, 0]
    Ak, Bk, Ck, Dk = (np.asarray(controller.A, float), np.asarray(controller.B, float),
                      np.asarray(controller.C, float), np.asarray(controller.D, float))
    nk = Ak.shape[0]
    if nk:
        Pk, K0, K1 = foh_discretize(Ak, Bk, dt)
        K0, K1 = K0[:, 0], K1[:, 0]
    xk = np.zeros((Bn, nk))
    xp = np.zeros((Bn, npx))
    y = np.zeros((Bn, nt))
    u = np.zeros((Bn, nt))
    e_prev = np.full(Bn, r)  # y(0) = 0: the step is applied at t = 0
    u[:, 0] = Dk[0, 0] * e_prev
    steps = delays / dt
    whole = np.abs(steps - np.rint(steps)) <= 1e-9 * np.maximum(1.0, steps)
    steps = np.where(whole, np.rint(steps), steps)  # 2e-4/1e-6 = 200.00000000000003 -> 200
    m = np.floor(steps).astype(int)
    frac = steps - m
    rows = np.arange(Bn)

    def delayed(k: int, end: bool) -> np.ndarray:
        """u(t_k - T) for every plant (u = 0 before t = 0), linear interpolation.

        u jumps at t = 0 (feedthrough of the reference step); as the *end* of an interval the
        left limit u(0-) = 0 is used, as the *start* the right limit u(0+), so the jump of the
        delayed input at t = T is exact when T is a whole number of steps.
        """
        if not delay_exact:  # no delay: one-step loop lag (reported as not exact)
            i0 = np.full(Bn, k - 1)
            return np.where(i0 >= 0, u[rows, np.maximum(i0, 0)], 0.0)
        i0 = k - m
        ok_a = (i0 > 0) | ((i0 == 0) & ~(end & (frac == 0)))
        a = np.where(ok_a, u[rows, np.clip(i0, 0, nt - 1)], 0.0)
        b = np.where(i0 - 1 >= 0, u[rows, np.clip(i0 - 1, 0, nt - 1)], 0.0)
        return (1 - frac) * a + frac * b

    v_prev = delayed(0, end=False)
    for k in range(nt - 1):
        v_next = delayed(k + 1, end=True)
        xp = (np.einsum("bij,bj->bi", Phi, xp) + G0 * v_prev[:, None]
              + G1 * (v_next - v_prev)[:, None])
        y[:, k + 1] = np.einsum("bi,bi->b", Cp, xp) + Dp * v_next
        e_next = r - y[:, k + 1]
        if nk:
            xk = xk @ Pk.T + np.outer(e_prev, K0) + np.outer(e_next - e_prev, K1)
            u[:, k + 1] = xk @ Ck[0] + Dk[0, 0] * e_next
        else:
            u[:, k + 1] = Dk[0, 0] * e_next
        e_prev = e_next
        v_prev = delayed(k + 1, end=False)  # equals v_next except at the jump
    return StepResponse(t, y, u, delay_exact)


@dataclass(frozen=True)
class StepMetrics:
    settling_time: np.ndarray      # s; inf when not settled within the window
    overshoot: np.ndarray          # percent of the setpoint
    steady_state_error: np.ndarray  # relative, at the end of the window
    peak_control: np.ndarray       # max |u|


def step_metrics(resp: StepResponse, band: float, r: float = 1.0) -> StepMetrics:
    """Settling time (last exit from the band |y - r| <= band*|r|), overshoot, final error.

    The band is taken around the setpoint r (the tracking requirement), not around the last
    sample; a response still outside the band at the end has settling time ``inf``.
    """
    err = np.abs(resp.y - r)
    outside = err > band * abs(r)
    n = resp.t.size
    last_out = np.where(outside.any(axis=1), n - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
    ts = np.where(last_out < 0, 0.0,
                  np.where(last_out >= n - 1, np.inf, resp.t[np.minimum(last_out + 1, n - 1)]))
    over = np.maximum(0.0, (resp.y.max(axis=1) - r) / abs(r) * 100.0)
    sse = err[:, -1] / abs(r)
    return StepMetrics(ts, over, sse, np.abs(resp.u).max(axis=1))
