"""An independent simulator for identification tests: ``scipy.signal.lsim`` on a grid ``M``
times finer than the samples, where the delay is a whole number of fine steps.

No piezoctl code: a held input is constant on the fine grid (``lsim(..., interp=False)``
integrates it exactly), a linear one is interpolated onto it (``interp=True``, exact for
piecewise-linear inputs whose breakpoints are fine-grid points). Before the record the input is
held at u[0] and the system rests there (the response to u - u[0] plus the static output
G(0) u[0]).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lsim


def response(u, fs: float, num, den, delay: float, hold: str = "zoh", M: int = 20) -> np.ndarray:
    u = np.asarray(u, float)
    n = len(u)
    dt = 1.0 / fs
    k = delay * fs * M
    if abs(k - round(k)) > 1e-6:
        raise ValueError("the delay must be a whole number of fine steps")
    k = int(round(k))
    tf = np.arange(n * M) * dt / M
    if hold == "zoh":
        uf = np.repeat(u, M)
    else:
        uf = np.interp(tf, np.arange(n) * dt, u)
    uf = np.concatenate([np.full(k, u[0]), uf[:len(uf) - k]]) - u[0]
    _, yf, _ = lsim((num, den), uf, tf, interp=(hold != "zoh"))
    return yf[::M] + num[-1] / den[-1] * u[0]


def signals(n: int = 2400, seed: int = 0) -> dict[str, np.ndarray]:
    """Held test inputs at 20 kHz: a 20 V step, a PRBS (+-2 V, 8-sample bits), a staircase."""
    rng = np.random.default_rng(seed)
    step = np.zeros(n)
    step[200:] = 20.0
    prbs = 2.0 * np.repeat(rng.choice([-1.0, 1.0], n // 8 + 1), 8)[:n]
    prbs[:40] = 0.0
    stair = np.zeros(n)
    for i, lv in enumerate([0, 5, 12, 3, 18, 9, 15, 1]):
        stair[i * (n // 8):] = lv
    return {"step": step, "prbs": prbs, "staircase": stair}


def play(u: np.ndarray, r: float) -> np.ndarray:
    """Backlash (play) operator of half-width r: a rate-independent hysteresis."""
    out = np.empty_like(u)
    p = u[0]
    for i, x in enumerate(u):
        p = min(max(p, x - r), x + r)
        out[i] = p
    return out
