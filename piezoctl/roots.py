"""Batched polynomial roots: counts of right-half-plane roots and spectral abscissae.

Roots of a batch of polynomials (B, n+1) are the eigenvalues of a batch of companion matrices,
computed by one call to ``numpy.linalg.eigvals`` (LAPACK geev with balancing) instead of a
Python loop over ``numpy.roots``.
"""

from __future__ import annotations

import numpy as np


def batch_roots(c: np.ndarray) -> list[np.ndarray] | np.ndarray:
    """Roots of each row of ``c`` (coefficients highest power first).

    Returns an array (B, n) when all rows have the same degree, else a list of arrays.
    """
    c = np.atleast_2d(np.asarray(c, dtype=float))
    B, m = c.shape
    scale = np.max(np.abs(c), axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    cn = c / scale
    lead_ok = np.abs(cn[:, 0]) > 1e-13
    if m == 1:
        return np.zeros((B, 0), complex)
    if np.all(lead_ok):
        comp = np.zeros((B, m - 1, m - 1))
        comp[:, 0, :] = -cn[:, 1:] / cn[:, :1]
        if m > 2:
            idx = np.arange(m - 2)
            comp[:, idx + 1, idx] = 1.0
        return np.linalg.eigvals(comp)
    return [np.roots(row) for row in cn]


def rhp_count(c: np.ndarray, axis_tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Number of open right-half-plane roots and of imaginary-axis roots of each row of ``c``.

    A root counts as on the axis when ``|Re r| <= axis_tol * max(1, |r|)``.
    """
    r = batch_roots(c)
    if isinstance(r, list):
        rhp = np.array([_count(x, axis_tol)[0] for x in r])
        axis = np.array([_count(x, axis_tol)[1] for x in r])
        return rhp, axis
    tol = axis_tol * np.maximum(1.0, np.abs(r))
    re = r.real
    return np.sum(re > tol, axis=1), np.sum(np.abs(re) <= tol, axis=1)


def _count(r: np.ndarray, axis_tol: float) -> tuple[int, int]:
    tol = axis_tol * np.maximum(1.0, np.abs(r))
    return int(np.sum(r.real > tol)), int(np.sum(np.abs(r.real) <= tol))


def spectral_abscissa(c: np.ndarray) -> np.ndarray:
    """max Re(root) of each row of ``c`` (closed-loop characteristic polynomials)."""
    r = batch_roots(c)
    if isinstance(r, list):
        return np.array([np.max(x.real) if x.size else -np.inf for x in r])
    if r.shape[1] == 0:
        return np.full(r.shape[0], -np.inf)
    return np.max(r.real, axis=1)


def mirror(c: np.ndarray) -> np.ndarray:
    """Coefficients of p(-s) from those of p(s) (last axis, highest power first)."""
    c = np.asarray(c)
    deg = c.shape[-1] - 1
    signs = (-1.0) ** (deg - np.arange(deg + 1))
    return c * signs
