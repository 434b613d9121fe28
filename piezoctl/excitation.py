"""The band a record excites, from its spectra (Welch averaged periodograms).

A frequency is *excited* when both hold there:

- the input-output coherence ``C(w) = |P_uy|^2 / (P_uu P_yy)`` is at least ``COHERENCE``: the
  output follows the input linearly there, above the output noise. Measurement noise or
  quantization on the input column, which the actuator never saw, is incoherent with y
  (C = P_true / (P_true + P_noise)), and so is the output noise; hysteresis distortion puts
  output power where the input has none, which lowers C too. Coherence is what decides whether
  the frequency response at w is known from the data (its relative variance is
  ``(1 - C) / (2 n_avg C)``, Bendat and Piersol, Random Data, sec. 9.2.3);
- the input spectrum P_uu stands above its floor, ``FLOOR_RELATIVE`` of its peak (the Hann
  window's leakage and rounding): a noiseless record is coherent at every frequency, so
  coherence alone would count a pure sine as broadband.

A floor taken from the input column alone (its white-noise level, estimated from the median
absolute second difference, reported as ``input_noise_rms``) is not used as a criterion: it
cannot tell a white input (a one-sample PRBS) from white noise; the coherence can.

The record's excitation bandwidth is the highest excited frequency. It does not depend on the
tail of the increments' spectrum, so noise and quantization on a measured input do not send it
to the Nyquist frequency. Welch: Hann window, segments of N/8 samples (at most 4096), half
overlapping, each detrended by its mean (scipy.signal.welch/csd).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import csd, welch

COHERENCE = 0.5
FLOOR_RELATIVE = 1e-10


@dataclass
class Excitation:
    bandwidth: float            # rad/s, highest excited frequency (0: none)
    lowest: float               # rad/s, lowest excited frequency (0 when DC-only/none)
    n_excited: int              # excited Welch bins
    resolution: float           # rad/s, bin spacing
    input_noise_rms: float      # robust estimate of white noise on the input column
    n_segments: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def input_noise_rms(u: np.ndarray) -> float:
    """sigma of white noise on u: 1.4826 median|d2u - median| / sqrt(6) (var(d2 e) = 6 s^2)."""
    d2 = np.diff(u, 2)
    if d2.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def spectra(u: np.ndarray, y: np.ndarray, dt: float):
    N = len(u)
    nper = int(min(N, max(16, min(4096, N // 8))))
    fs = 1.0 / dt
    kw = dict(fs=fs, window="hann", nperseg=nper, noverlap=nper // 2, detrend="constant")
    f, Puu = welch(u, **kw)
    _, Pyy = welch(y, **kw)
    _, Puy = csd(u, y, **kw)
    nseg = max(1, (N - nper) // (nper - nper // 2) + 1)
    return f, Puu, Pyy, Puy, nper, nseg


def excitation(u: np.ndarray, y: np.ndarray, dt: float) -> Excitation:
    """Excited band of the record (u, y) sampled at dt; see the module docstring."""
    f, Puu, Pyy, Puy, nper, nseg = spectra(np.asarray(u, float), np.asarray(y, float), dt)
    w = 2 * np.pi * f
    sig = input_noise_rms(u)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.where((Puu > 0) & (Pyy > 0), np.abs(Puy) ** 2 / (Puu * Pyy), 0.0)
    floor = FLOOR_RELATIVE * float(Puu.max(initial=0.0))
    exc = (coh >= COHERENCE) & (Puu > floor)
    exc[0] = False  # the mean is removed per segment: the DC bin carries no information
    idx = np.flatnonzero(exc)
    return Excitation(bandwidth=float(w[idx[-1]]) if idx.size else 0.0,
                      lowest=float(w[idx[0]]) if idx.size else 0.0,
                      n_excited=int(idx.size), resolution=float(w[1] - w[0]) if len(w) > 1
                      else 0.0, input_noise_rms=sig, n_segments=int(nseg))
