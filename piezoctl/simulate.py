"""Closed-loop step responses with the plant's input delay simulated exactly.

Loop: e = r - y, u = C(s) e, y = R(s) u(t - T) for a batch of plants (R_b, T_b) and one
controller C (state space). Plant and controller together form one LTI system whose only
sampled input is the delayed control v(t) = u(t - T); it is discretized exactly (matrix
exponential) for v linear between samples (first-order hold), so stiff controllers (poles at
-1e6) stay stable and accurate at any step: the controller's own fast dynamics are integrated
exactly, not sampled. The delay is exact: v is u at t - T, interpolated linearly between stored
samples when T is not a whole number of steps; T >= dt makes each step explicit. No Pade
approximation is involved (its non-minimum-phase zeros would add a fake undershoot, and at the
crossover of a fast loop even order 10 is wrong; methods notes section 4).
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


def cubic_discretize(A, Bv, h: float):
    """Gamma_j = int_0^1 e^{hA(1-tau)} h Bv tau^j dtau, j = 0..3 (exact for cubic inputs).

    One matrix exponential of the system augmented with the chain w0' = 0, w1' = w0,
    w2' = 2 w1, w3' = 3 w2 (tau^j generators) feeding the input through w3.
    """
    n = A.shape[0]
    M = np.zeros((n + 4, n + 4))
    M[:n, :n] = A * h
    M[:n, n] = Bv[:, 0] * h          # input = w3
    M[n, n + 1] = 3.0                 # w3' = 3 w2
    M[n + 1, n + 2] = 2.0             # w2' = 2 w1
    M[n + 2, n + 3] = 1.0             # w1' = w0
    E = expm(M)
    g3 = E[:n, n + 3]                 # w0(0) = 1 -> w3 = tau^3
    g2 = E[:n, n + 2] / 3.0           # w1(0) = 1 -> w3 = 3 tau^2
    g1 = E[:n, n + 1] / 3.0           # w2(0) = 1 -> w3 = 3 tau
    g0 = E[:n, n]                     # w3(0) = 1 -> w3 = 1
    return E[:n, :n], np.column_stack([g0, g1, g2, g3])


def companion(num: np.ndarray, den: np.ndarray):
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
    Ak, Bk, Ck, Dk = (np.asarray(controller.A, float), np.asarray(controller.B, float),
                      np.asarray(controller.C, float), np.asarray(controller.D, float))
    nk = Ak.shape[0]
    dc = float(Dk[0, 0]) if Dk.size else 0.0
    mats = [companion(n, d) for n, d in zip(plant_nums, plant_dens)]
    npx = mats[0][0].shape[0]
    nx = npx + nk
    # The loop as one LTI system with state X = [x_plant; x_controller], constant input r and
    # the delayed control v(t) = u(t - T) as its only sampled input:
    #   X' = A X + Bv v + Br r,  y = Cy X + Dp v,  u = Cu X + dc r - dc Dp v
    Phi = np.empty((Bn, nx, nx))
    G0 = np.empty((Bn, nx))
    G1 = np.empty((Bn, nx))
    Gr = np.empty((Bn, nx))
    Cy = np.zeros((Bn, nx))
    Cu = np.zeros((Bn, nx))
    Dp = np.empty(Bn)
    steps = delays / dt
    whole = np.abs(steps - np.rint(steps)) <= 1e-9 * np.maximum(1.0, steps)
    steps = np.where(whole, np.rint(steps), steps)  # 2e-4/1e-6 = 200.00000000000003 -> 200
    m = np.floor(steps).astype(int)
    frac = steps - m
    cubic = bool(delay_exact and np.all(frac == 0))  # which scheme: build only its matrices
    Afull = np.empty((Bn, nx, nx))
    Bvfull = np.empty((Bn, nx))
    Brfull = np.empty((Bn, nx))
    Gc = np.empty((Bn, nx, 4))
    for i, (Ap, Bp, Cp, Dpi) in enumerate(mats):
        d = float(Dpi[0, 0])
        A = np.zeros((nx, nx))
        A[:npx, :npx] = Ap
        Bv = np.zeros((nx, 1))
        Bv[:npx] = Bp
        Br = np.zeros((nx, 1))
        if nk:
            A[npx:, :npx] = -Bk @ Cp
            A[npx:, npx:] = Ak
            Bv[npx:] = -Bk * d
            Br[npx:] = Bk
        if cubic:
            Phi[i], Gc[i] = cubic_discretize(A, Bv, dt)
            _, g0r, _ = foh_discretize(A, Br, dt)
            Gr[i] = g0r[:, 0] * r
            Afull[i], Bvfull[i], Brfull[i] = A, Bv[:, 0], Br[:, 0] * r
        else:
            P_, g0, g1 = foh_discretize(A, np.hstack([Bv, Br]), dt)
            Phi[i], G0[i], G1[i], Gr[i] = P_, g0[:, 0], g1[:, 0], g0[:, 1] * r
        Cy[i, :npx] = Cp[0]
        Cu[i, :npx] = -dc * Cp[0]
        if nk:
            Cu[i, npx:] = Ck[0]
        Dp[i] = d
    X = np.zeros((Bn, nx))
    y = np.zeros((Bn, nt))
    u = np.zeros((Bn, nt))
    u[:, 0] = dc * r  # right limit u(0+): the reference step passes the feedthrough at once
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

    if cubic:
        return _run_cubic(Phi, Gc, Gr, Afull, Bvfull, Brfull, Cy, Cu, Dp, dc, r, m, nt, t, dt)
    v_prev = delayed(0, end=False)
    for k in range(nt - 1):
        v_next = delayed(k + 1, end=True)
        X = (np.einsum("bij,bj->bi", Phi, X) + G0 * v_prev[:, None]
             + G1 * (v_next - v_prev)[:, None] + Gr)
        y[:, k + 1] = np.einsum("bi,bi->b", Cy, X) + Dp * v_next
        u[:, k + 1] = np.einsum("bi,bi->b", Cu, X) + dc * r - dc * Dp * v_next
        v_prev = delayed(k + 1, end=False)  # equals v_next except at the jump
    return StepResponse(t, y, u, delay_exact)


def _run_cubic(Phi, Gc, Gr, A, Bv, Br, Cy, Cu, Dp, dc, r, m, nt, t, dt) -> StepResponse:
    """Fourth-order scheme for delays of whole steps: the delayed control is interpolated by a
    cubic Hermite polynomial from stored values and exact derivatives (u' = Cu X' - dc Dp v'),
    with left and right limits kept apart at the jumps (t = 0 and multiples of T).

    Per step: one batched product [Phi | Gamma] [X; c] and one batched product of the output
    rows [Cy; Cu; Cu A] with X; the terms in v are precomputed scalars.
    """
    Bn, nx = Cy.shape
    M = np.concatenate([Phi, Gc], axis=2)                    # (B, nx, nx + 4)
    O = np.stack([Cy, Cu, np.einsum("bi,bij->bj", Cu, A)], axis=1)  # (B, 3, nx)
    cub = np.einsum("bi,bi->b", Cu, Bv)                      # Cu Bv
    cubr = np.einsum("bi,bi->b", Cu, Br)                     # Cu Br r
    uL = np.zeros((Bn, nt))
    uR = np.zeros((Bn, nt))
    duL = np.zeros((Bn, nt))
    duR = np.zeros((Bn, nt))
    y = np.zeros((Bn, nt))
    uR[:, 0] = dc * r
    duR[:, 0] = cubr  # X(0) = 0, v(0) = 0
    Z = np.zeros((Bn, nx + 4, 1))
    same = bool(np.all(m == m[0]))
    rows = np.arange(Bn)
    zero = np.zeros(Bn)
    dcr = dc * r

    def hist(arr, idx):
        if same:
            j = int(idx[0]) if not np.isscalar(idx) else int(idx)
            return arr[:, j] if j >= 0 else zero
        return np.where(idx >= 0, arr[rows, np.clip(idx, 0, nt - 1)], 0.0)

    mm = m if not same else np.full(1, m[0])
    for k in range(nt - 1):
        i0, i1 = k - mm, k + 1 - mm
        v0, dv0 = hist(uR, i0), hist(duR, i0)
        v1, dv1 = hist(uL, i1), hist(duL, i1)
        Z[:, nx, 0] = v0
        Z[:, nx + 1, 0] = dt * dv0
        Z[:, nx + 2, 0] = 3 * (v1 - v0) - dt * (2 * dv0 + dv1)
        Z[:, nx + 3, 0] = 2 * (v0 - v1) + dt * (dv0 + dv1)
        X = np.matmul(M, Z)[:, :, 0] + Gr
        Z[:, :nx, 0] = X
        o = np.matmul(O, X[:, :, None])[:, :, 0]              # Cy X, Cu X, Cu A X
        vR, dvR = hist(uR, i1), hist(duR, i1)
        y[:, k + 1] = o[:, 0] + Dp * v1
        uL[:, k + 1] = o[:, 1] + dcr - dc * Dp * v1
        uR[:, k + 1] = o[:, 1] + dcr - dc * Dp * vR
        duL[:, k + 1] = o[:, 2] + cub * v1 + cubr - dc * Dp * dv1
        duR[:, k + 1] = o[:, 2] + cub * vR + cubr - dc * Dp * dvR
    return StepResponse(t, y, uR, True)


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


def simulate_step_converged(plant_nums, plant_dens, delays, controller, t_final: float,
                            dt: float, tol: float = 5e-4, max_halvings: int = 6,
                            r: float = 1.0) -> tuple[StepResponse, dict]:
    """:func:`simulate_step` with the step halved until two step sizes agree within ``tol``.

    The difference between the outputs at steps h and h/2 (compared on the grid of h) bounds
    the error of the h/2 solution with a wide margin for these high-order schemes. Returns the
    finest response and {"dt", "difference", "converged", "halvings"}.
    """
    d = np.asarray(delays, float)
    if d.size and np.all(d == d[0]) and d[0] > 0:
        dt = d[0] / np.ceil(d[0] / dt - 1e-9)  # a whole number of steps per delay: 4th order
    prev = simulate_step(plant_nums, plant_dens, delays, controller, t_final, dt, r)
    h, diff, cur = dt, np.inf, prev
    for k in range(1, max_halvings + 1):
        h = dt / 2 ** k
        cur = simulate_step(plant_nums, plant_dens, delays, controller, t_final, h, r)
        diff = float(np.max(np.abs(cur.y[:, ::2] - prev.y)))
        if diff <= tol:
            return cur, {"dt": h, "difference": diff, "converged": True, "halvings": k}
        prev = cur
    return cur, {"dt": h, "difference": diff, "converged": False, "halvings": max_halvings}


def coarsen(resp: StepResponse, dt_out: float) -> StepResponse:
    """Every n-th sample so the stored response has step ``dt_out`` (for CSV files, plots)."""
    factor = max(1, int(round(dt_out / (resp.t[1] - resp.t[0]))))
    return StepResponse(resp.t[::factor], resp.y[:, ::factor], resp.u[:, ::factor],
                        resp.delay_exact)
