"""Vinnicombe nu-gap metric, eq. (4) of the paper, and its worst case over a parameter box (7).

``d(P1, P2) = sup_w k(P1(jw), P2(jw))`` if the winding condition holds, else 1, with the chordal
distance ``k(p1, p2) = |p1 - p2| / (sqrt(1+|p1|^2) sqrt(1+|p2|^2))`` and the winding condition

    g = 1 + P2~ P1 has no zero on the imaginary axis, and wno(g) + eta(P1) - eta(P2) - eta0(P2) = 0

(methods notes section 1). Chordal distances are computed from homogeneous pairs (n, d), so they
are exact at poles, at w = 0 and at w = inf.

Guarantee: a controller K with b(P1, K) > d(P1, P2) stabilizes P2, and
arcsin b(P2, K) >= arcsin b(P1, K) - arcsin d(P1, P2) (Vinnicombe 2001, Theorem 3.8).

References
----------
G. Vinnicombe, *Uncertainty and Feedback: H-infinity loop-shaping and the nu-gap metric*,
Imperial College Press, 2001, chapters 3 and 4.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from piezoctl.errors import InputError
from piezoctl.expr import RationalBatch, poly_add, poly_mul
from piezoctl.family import Box, Family, batch_pairs
from piezoctl.hka import hka
from piezoctl.grids import band_grid, dedupe, refine_max, seeded_grid
from piezoctl.roots import batch_roots, mirror, rhp_count
from piezoctl.system import DelayTF, as_system

SAME_DELAY_TOL = 1e-15


def chordal(p1, p2) -> np.ndarray:
    """Pointwise chordal distance of complex gains (inf allowed)."""
    p1 = np.asarray(p1, complex)
    p2 = np.asarray(p2, complex)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.abs(p1 - p2) / np.sqrt((1 + np.abs(p1) ** 2) * (1 + np.abs(p2) ** 2))
        inf1, inf2 = np.isinf(p1), np.isinf(p2)
        k = np.where(inf1 & ~inf2, 1 / np.sqrt(1 + np.abs(p2) ** 2), k)
        k = np.where(inf2 & ~inf1, 1 / np.sqrt(1 + np.abs(p1) ** 2), k)
        k = np.where(inf1 & inf2, 0.0, k)
    return k


def chordal_pairs(n1, d1, n2, d2) -> np.ndarray:
    """Chordal distance from homogeneous pairs p = n/d (exact where d = 0)."""
    num = np.abs(n1 * d2 - n2 * d1)
    den = np.sqrt((np.abs(n1) ** 2 + np.abs(d1) ** 2) * (np.abs(n2) ** 2 + np.abs(d2) ** 2))
    return np.minimum(num / den, 1.0)  # <= 1 mathematically; rounding can give 1 + 2e-16


@dataclass(frozen=True)
class NugapResult:
    """nu-gap of a pair of systems.

    ``value`` is d(P1, P2); ``chordal_sup`` the supremum of the chordal distance (equal to
    ``value`` when ``winding_ok``, otherwise ``value`` is 1); ``peak_frequency`` the frequency of
    that supremum in rad/s (``inf`` for w -> inf).
    """

    value: float
    winding_ok: bool
    peak_frequency: float
    chordal_sup: float
    method: str
    winding: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"nugap": self.value, "winding_ok": self.winding_ok,
                "peak_frequency": self.peak_frequency, "chordal_sup": self.chordal_sup,
                "method": self.method, "winding": self.winding}


# --- winding condition -----------------------------------------------------------------
def _winding_rational(n1, d1, n2, d2, p1inf, p2inf) -> tuple[np.ndarray, dict]:
    """Algebraic winding test for batches (rows) of rational P1 = n1/d1 and P2 = n2/d2.

    Polynomials are arrays of shape (B, k). Returns (ok (B,), detail of the first row).
    """
    A = poly_mul(mirror(d2), d1)
    num_g = poly_add(A, poly_mul(mirror(n2), n1))
    z_rhp, z_axis = rhp_count(num_g)
    eta1, eta01 = rhp_count(d1)
    if d2.shape[0] > 1 and np.all(d2 == d2[:1]):  # one reference for the whole batch
        e2, e02 = rhp_count(d2[:1])
        eta2, eta02 = np.repeat(e2, d2.shape[0]), np.repeat(e02, d2.shape[0])
    else:
        eta2, eta02 = rhp_count(d2)
    # RHP roots of d2(-s) d1(s): the LHP roots of d2 plus the RHP roots of d1 (no root finding)
    p_rhp = (d2.shape[1] - 1 - eta2 - eta02) + eta1
    wno = z_rhp - p_rhp
    ginf = 1 + np.conj(p2inf) * p1inf
    ok = (z_axis == 0) & (wno + eta1 - eta2 - eta02 == 0) & (np.abs(ginf) > 1e-12)
    detail = {"wno": int(wno[0]), "eta_P1": int(eta1[0]), "eta_P2": int(eta2[0]),
              "eta0_P2": int(eta02[0]), "g_zeros_on_axis": int(z_axis[0])}
    return ok, detail


def _pinf(r: RationalBatch) -> np.ndarray:
    if r.num.shape[1] == r.den.shape[1]:
        return r.num[:, 0] / r.den[:, 0]
    return np.zeros(r.num.shape[0])


def _continuous_phase(x: np.ndarray) -> np.ndarray:
    return np.unwrap(np.angle(x), axis=-1)


def _winding_grid(n1, d1, n2, d2, w, r1: RationalBatch, r2: RationalBatch) -> tuple[np.ndarray,
                                                                                       dict]:
    """Winding test from a frequency sweep (used when the delays differ).

    g = (conj(d2) d1 + conj(n2) n1) / (conj(d2) d1) on the grid w > 0 (pairs include delays).
    wno = -(2 * dphase(0+ -> inf) - l*pi) / (2 pi), l = order of the pole of g at s = 0
    (indentation into the right half plane).
    """
    N = np.conj(d2) * d1 + np.conj(n2) * n1
    D = np.conj(d2) * d1
    dphase = (_continuous_phase(N)[:, -1] - _continuous_phase(N)[:, 0]
              - (_continuous_phase(D)[:, -1] - _continuous_phase(D)[:, 0]))
    # pole order of g at s = 0: zeros at s = 0 of d1(s) d2(-s)
    l0 = _zero_roots(r1.den) + _zero_roots(r2.den)
    l0 = l0 - np.minimum(l0, _zero_roots(r1.num) + _zero_roots(r2.num))
    wno_f = -(2 * dphase - l0 * np.pi) / (2 * np.pi)
    wno = np.rint(wno_f).astype(int)
    eta1, _ = rhp_count(r1.den)
    eta2, eta02 = rhp_count(r2.den)
    gmin = np.min(np.abs(N) / np.maximum(np.abs(D), 1e-300), axis=1)
    ok = (np.abs(wno_f - wno) < 0.25) & (wno + eta1 - eta2 - eta02 == 0) & (gmin > 1e-9)
    detail = {"wno": int(wno[0]), "eta_P1": int(eta1[0]), "eta_P2": int(eta2[0]),
              "eta0_P2": int(eta02[0]), "wno_float": float(wno_f[0])}
    return ok, detail


def _zero_roots(c: np.ndarray) -> np.ndarray:
    """Multiplicity of the root s = 0 of each row (trailing exact zeros)."""
    c = np.atleast_2d(c)
    nz = c != 0
    out = np.zeros(c.shape[0], int)
    for k in range(c.shape[1] - 1, 0, -1):
        mask = ~nz[:, k] & (out == c.shape[1] - 1 - k)
        out = out + mask
    return out


def _batch_of(G: DelayTF) -> RationalBatch:
    return RationalBatch(G.num[None, :], G.den[None, :], np.array([G.delay]))


# --- the pair nu-gap -------------------------------------------------------------------
def nugap(P1, P2, *, method: str = "auto", per_decade: int = 60) -> NugapResult:
    """Vinnicombe nu-gap d(P1, P2) of two SISO systems (eq. 4).

    Parameters
    ----------
    P1, P2 : DelayTF, control.TransferFunction or expression string
    method : {"auto", "grid", "ncf"}
        ``auto``: exact winding test and a seeded, refined frequency grid for the supremum;
        with equal delays the delay drops out exactly; with different delays the winding number
        comes from the frequency sweep (phase of g unwrapped on an adaptively refined grid).
        ``ncf``: for rational systems (or equal delays), the supremum as the exact H-infinity
        norm of (n1 d2 - n2 d1)/(m1 m2) with normalized coprime factors (python-control
        ``linfnorm``, SLICOT AB13DD); an independent check of the grid method.

    Examples
    --------
    >>> round(nugap("100/(2s+1)", "100/(2s-1)").value, 6)   # 200/10001
    0.019998
    """
    G1 = as_system(P1, "P1").minreal()
    G2 = as_system(P2, "P2").minreal()
    same = abs(G1.delay - G2.delay) <= SAME_DELAY_TOL * max(1.0, G1.delay)
    if method not in ("auto", "grid", "ncf"):
        raise InputError(f"nugap method must be auto, grid or ncf, got {method!r}")
    if method == "ncf":
        if not same:
            raise InputError("nugap method 'ncf' needs equal delays (the delay then drops out)")
        return _nugap_ncf(G1, G2)
    if same and method == "auto":
        R1, R2 = G1.rational(), G2.rational()
        ok, detail = _winding_rational(R1.num[None], R1.den[None], R2.num[None], R2.den[None],
                                       _pinf(_batch_of(R1)), _pinf(_batch_of(R2)))
        sup, wpk = _chordal_sup(R1, R2, per_decade)
        ok = bool(ok[0])
        return NugapResult(sup if ok else 1.0, ok, wpk, sup,
                           "exact winding test; supremum on a seeded, refined frequency grid",
                           detail)
    # different delays (or forced grid method): frequency sweep
    w = _sweep_grid(G1, G2, per_decade)
    r1, r2 = _batch_of(G1), _batch_of(G2)
    n1, d1 = batch_pairs(r1, w)
    n2, d2 = batch_pairs(r2, w)
    ok, detail = _winding_grid(n1, d1, n2, d2, w, r1, r2)
    sup, wpk = _chordal_sup(G1, G2, per_decade, grid=w)
    ok = bool(ok[0])
    return NugapResult(sup if ok else 1.0, ok, wpk, sup,
                       "winding number from a frequency sweep (delays differ); supremum on a "
                       "seeded, refined frequency grid", detail)


def _roots_of(*systems: DelayTF) -> np.ndarray:
    parts = [np.concatenate([S.poles(), S.zeros()]) for S in systems]
    return np.concatenate(parts) if parts else np.zeros(0)


def _chordal_sup(G1: DelayTF, G2: DelayTF, per_decade: int, grid=None) -> tuple[float, float]:
    if grid is None:
        dmax = max(G1.delay, G2.delay) if G1.delay != G2.delay else 0.0
        grid = seeded_grid(_roots_of(G1, G2), delay=dmax, per_decade=per_decade)

    def k_of(w):
        n1, d1 = G1.pair(w)
        n2, d2 = G2.pair(w)
        return chordal_pairs(n1, d1, n2, d2)

    vals = k_of(grid)
    sup, wpk = refine_max(k_of, grid, vals, n_peaks=6)
    k0 = float(k_of(np.array([0.0]))[0])
    if k0 >= sup:
        sup, wpk = k0, 0.0
    if G1.delay == G2.delay:
        (a1, b1), (a2, b2) = G1.pair_at_infinity(), G2.pair_at_infinity()
        kinf = float(chordal_pairs(a1, b1, a2, b2))
        if kinf > sup:
            sup, wpk = kinf, np.inf
    return float(sup), float(wpk)


def _sweep_grid(G1: DelayTF, G2: DelayTF, per_decade: int) -> np.ndarray:
    """Grid for the winding sweep: seeded, then refined until phase steps of g are < pi/8."""
    T = max(G1.delay, G2.delay)
    w = seeded_grid(_roots_of(G1, G2), delay=T, per_decade=per_decade, span=4)
    for _ in range(12):
        n1, d1 = G1.pair(w)
        n2, d2 = G2.pair(w)
        N = np.conj(d2) * d1 + np.conj(n2) * n1
        D = np.conj(d2) * d1
        jump = (np.abs(np.diff(np.unwrap(np.angle(N)))) > np.pi / 8) | (
            np.abs(np.diff(np.unwrap(np.angle(D)))) > np.pi / 8)
        if not jump.any():
            break
        mids = np.sqrt(w[:-1][jump] * w[1:][jump])
        w = np.unique(np.concatenate([w, mids]))
    return w


def spectral_factor(n: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Hurwitz polynomial m with |m(jw)|^2 = |n(jw)|^2 + |d(jw)|^2 (normalized coprime factors)."""
    q = np.polyadd(np.polymul(n, mirror(n)), np.polymul(d, mirror(d)))
    r = np.roots(q)
    lhp = r[r.real < 0]
    if 2 * len(lhp) != len(q) - 1:
        raise InputError("spectral factorization failed (roots on the imaginary axis)")
    m = np.atleast_1d(np.real(np.poly(lhp)))
    w0 = 1.0 + float(np.max(np.abs(r))) if r.size else 1.0
    target = np.polyval(q, 1j * w0).real
    return m * np.sqrt(target / abs(np.polyval(m, 1j * w0)) ** 2)


def _nugap_ncf(G1: DelayTF, G2: DelayTF) -> NugapResult:
    import control

    R1, R2 = G1.rational(), G2.rational()
    ok, detail = _winding_rational(R1.num[None], R1.den[None], R2.num[None], R2.den[None],
                                   _pinf(_batch_of(R1)), _pinf(_batch_of(R2)))
    m1 = spectral_factor(R1.num, R1.den)
    m2 = spectral_factor(R2.num, R2.den)
    num = np.polysub(np.polymul(R1.num, R2.den), np.polymul(R2.num, R1.den))
    den = np.polymul(m1, m2)
    # leading terms that cancel to rounding level (equal high-frequency gains) are zeros
    while len(num) > 1 and abs(num[0]) <= 1e-13 * np.max(np.abs(num)):
        num = num[1:]
    if np.all(num == 0):
        sup, wpk = 0.0, 0.0
    else:
        H = control.tf(num, den)
        # tol=1e-12 is a trap: AB13DD then sometimes returns |D| instead of the peak (seen on
        # a biproper H with a zero at s=0); 1e-9 is the relative accuracy actually reached.
        sup, wpk = control.linfnorm(H, tol=1e-9)
        sup, wpk = float(sup), float(wpk)
    ok = bool(ok[0])
    return NugapResult(sup if ok else 1.0, ok, wpk, sup,
                       "exact winding test; supremum as the H-infinity norm of the normalized "
                       "coprime factor product (SLICOT AB13DD)", detail)


# --- batches and the worst case over a box -------------------------------------------------
def family_bands(family: Family, box: Box, n_grid: int = 3) -> tuple[list, list]:
    """Lightly damped roots of a family over a box: bands (lo, hi, zeta_min) of magnitudes each
    root takes on a ``n_grid``^n grid of the box, and the other roots (to seed)."""
    r = family.batch(box.grid(n_grid))
    bands, other = [], []
    for c in (r.num, r.den):
        if c.shape[1] <= 1:
            continue
        roots = batch_roots(c)
        if isinstance(roots, list):  # degree changes inside the box: seed every member
            other.append(np.concatenate(roots))
            continue
        srt = np.sort_complex(roots)  # track each root across the box
        mag = np.abs(srt)
        zeta = np.abs(srt.real) / np.maximum(mag, 1e-300)
        for j in range(mag.shape[1]):
            zj = float(np.min(zeta[:, j]))
            if 0 < zj < 0.3 and np.all(mag[:, j] > 0):
                bands.append((float(mag[:, j].min()), float(mag[:, j].max()), zj))
            elif zj == 0 or not np.all(mag[:, j] > 0):
                other.append(srt[:, j])
    return bands, other


def _merge_bands(bands: list) -> list:
    """Merge overlapping (lo, hi, zeta) bands (padding included), keeping the smallest zeta."""
    out = []
    for lo, hi, z in sorted(bands):
        if out and lo * np.exp(-20 * z) <= out[-1][1] * np.exp(20 * out[-1][2]):
            a, b, zz = out[-1]
            out[-1] = (a, max(b, hi), min(zz, z))
        else:
            out.append((lo, hi, z))
    return out


def family_grid(systems: list[DelayTF], families: list[tuple[Family, Box]] | Family,
                box: Box | None = None, per_decade: int = 40, n_grid: int = 3,
                per_zeta: float = 8.0) -> np.ndarray:
    """Frequency grid for one or more families over their boxes.

    Seeded (methods notes section 3) at the poles and zeros of ``systems`` and of each box-centre
    member, plus, for every lightly damped root of a family, a band at spacing
    zeta_min/``per_zeta`` over the range of magnitudes that root takes on a ``n_grid``^n grid of
    the box (a resonance moves with theta; the band follows it; overlapping bands are merged)
    and 200 points per decade within a factor 3 of the band; batch maxima are refined by
    parabolic interpolation (relative errors below 2e-5 in the tests). Starts at w = 0.
    """
    if isinstance(families, Family):
        families = [(families, box)]
    seeds = [_roots_of(*systems, *[f.member(b.center) for f, b in families])]
    bands = []
    delays = [S.delay for S in systems]
    for fam, bx in families:
        bd, other = family_bands(fam, bx, n_grid)
        bands += bd
        seeds += other
        delays += list(fam.batch(bx.vertices()).delay)
    dmax = max(delays) if np.ptp(delays) > 0 else 0.0
    merged = _merge_bands(bands)
    covered = [(lo * np.exp(-3 * z), hi * np.exp(3 * z)) for lo, hi, z in merged]
    parts = [seeded_grid(np.concatenate(seeds), delay=dmax, per_decade=per_decade,
                         covered=covered)]
    for lo, hi, z in merged:
        parts.append(band_grid(lo, hi, z, per_zeta=per_zeta))
        # the shoulders of a resonance (phase differences against the reference) peak
        # within a factor ~3 of it: 200 points per decade there
        parts.append(np.logspace(np.log10(lo / 3), np.log10(hi * 3),
                                 int(200 * np.log10(9 * hi / lo)) + 1))
    return np.concatenate([[0.0], dedupe(np.concatenate(parts))])


def _powers(w: np.ndarray, n: int, scale_deg: int) -> tuple[np.ndarray, np.ndarray]:
    """Real and imaginary parts of (jw)^k, k = 0..n-1, scaled by (1+w)^-scale_deg: (n, nw)."""
    sc = (1.0 + w) ** (-float(scale_deg))
    R = np.zeros((n, len(w)))
    I = np.zeros((n, len(w)))
    wk = sc.copy()
    for k in range(n):
        if k % 4 == 0:
            R[k] = wk
        elif k % 4 == 1:
            I[k] = wk
        elif k % 4 == 2:
            R[k] = -wk
        else:
            I[k] = -wk
        wk = wk * w
    return R, I


def chordal_max_rational(ref_num, ref_den, num, den, w, chunk: int = 32):
    """max over the grid of the chordal distance between a reference and a batch, rational parts.

    Real arithmetic only: polynomial values as matrix products (coefficients x powers of w),
    processed in row chunks that stay in cache. Exact with equal delays (the delay cancels).
    Returns (max value (B,), index of the maximizing frequency (B,)).
    """
    deg = max(ref_den.shape[-1], den.shape[1], ref_num.shape[-1], num.shape[1]) - 1
    R, I = _powers(w, deg + 1, deg)

    def re_im(c):
        ca = c[..., ::-1]
        k = ca.shape[-1]
        return ca @ R[:k], ca @ I[:k]

    n1r, n1i = re_im(np.atleast_2d(ref_num))
    d1r, d1i = re_im(np.atleast_2d(ref_den))
    N1 = n1r ** 2 + n1i ** 2 + d1r ** 2 + d1i ** 2
    with np.errstate(divide="ignore"):
        logw = np.log(w)
    B = num.shape[0]
    vmax = np.empty(B)
    imax = np.empty(B, dtype=int)

    def block(a: int):
        b = min(a + chunk, B)
        n2r, n2i = re_im(num[a:b])
        d2r, d2i = re_im(den[a:b])
        xr = n1r * d2r - n1i * d2i - n2r * d1r + n2i * d1i
        xi = n1r * d2i + n1i * d2r - n2r * d1i - n2i * d1r
        k2 = (xr * xr + xi * xi) / ((n2r * n2r + n2i * n2i + d2r * d2r + d2i * d2i) * N1)
        i = np.argmax(k2, axis=1)
        imax[a:b] = i
        vmax[a:b] = np.minimum(np.sqrt(_parabolic_peak(k2, i, logw)), 1.0)

    starts = range(0, B, chunk)
    if B >= 4 * chunk and _THREADS > 1:
        # numpy releases the GIL inside ufunc loops: chunks run in parallel on the cores
        list(_executor().map(block, starts))
    else:
        for a in starts:
            block(a)
    return vmax, imax


def _parabolic_peak(k2: np.ndarray, i: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Peak value of the parabola through the sampled maximum and its two neighbours (in log w).

    Turns the O(h^2) error of a sampled maximum into O(h^4); rows whose maximum sits at an end of
    the grid (or at w = 0) keep the sampled value.
    """
    rows = np.arange(k2.shape[0])
    n = k2.shape[1]
    y1 = k2[rows, i]
    im, ip = np.clip(i - 1, 0, n - 1), np.clip(i + 1, 0, n - 1)
    xm, x0, xp = x[im], x[i], x[ip]
    ok = (i > 0) & (i < n - 1) & np.isfinite(xm) & np.isfinite(x0)
    xm, x0, xp = np.where(ok, xm, -1.0), np.where(ok, x0, 0.0), np.where(ok, xp, 1.0)
    ok &= (xm < x0 - 1e-12) & (xp > x0 + 1e-12)
    d0 = np.where(ok, xm - x0, -1.0)
    d2 = np.where(ok, xp - x0, 1.0)
    s0 = (k2[rows, im] - y1) / d0
    s2 = (k2[rows, ip] - y1) / d2
    c = (s0 - s2) / (d0 - d2)
    bcoef = s0 - c * d0
    good = ok & (c < 0)
    t = np.where(good, -bcoef / (2 * np.where(good, c, -1.0)), 0.0)
    t = np.clip(t, d0, d2)
    peak = y1 + bcoef * t + c * t * t
    good &= np.isfinite(peak)
    return np.where(good, np.maximum(peak, y1), y1)


_THREADS = min(4, os.cpu_count() or 1)
_POOL = None


def _executor():
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=_THREADS, thread_name_prefix="piezoctl")
    return _POOL


@dataclass
class BatchNugap:
    values: np.ndarray
    winding_ok: np.ndarray
    peak_frequency: np.ndarray
    chordal_sup: np.ndarray


def nugap_batch(reference: DelayTF, others: RationalBatch, w: np.ndarray,
                ref_pairs=None) -> BatchNugap:
    """nu-gaps d(reference, others[b]) for a batch, on the fixed grid ``w`` (no refinement).

    Vectorized over (batch x frequency). The winding test is algebraic when every delay in the
    batch equals the reference delay, else from the sweep on ``w``.
    """
    ref = _batch_of(reference)
    same = np.all(np.abs(others.delay - reference.delay) <= SAME_DELAY_TOL * max(1.0,
                                                                                reference.delay))
    if same:
        sup, i = chordal_max_rational(ref.num, ref.den, others.num, others.den, w)
    else:
        n1, d1 = ref_pairs if ref_pairs is not None else batch_pairs(ref, w)
        n2, d2 = batch_pairs(others, w)
        k = chordal_pairs(n1, d1, n2, d2)
        i = np.argmax(k, axis=1)
        sup = k[np.arange(k.shape[0]), i]
    wpk = w[i]
    if same:
        pinf_ref = _pinf(ref)
        pinf_o = _pinf(others)
        kinf = chordal_pairs(pinf_o, 1.0, pinf_ref, 1.0)
        better = kinf > sup
        sup = np.where(better, kinf, sup)
        wpk = np.where(better, np.inf, wpk)
        B = others.num.shape[0]
        ok, _ = _winding_rational(others.num, others.den,
                                  np.broadcast_to(ref.num, (B, ref.num.shape[1])),
                                  np.broadcast_to(ref.den, (B, ref.den.shape[1])),
                                  pinf_o, pinf_ref)
    else:
        wp = w[w > 0]
        a1, b1 = batch_pairs(others, wp)
        a2, b2 = batch_pairs(ref, wp)
        B = others.num.shape[0]
        ok, _ = _winding_grid(a1, b1, np.broadcast_to(a2, a1.shape), np.broadcast_to(b2, b1.shape),
                              wp, others, RationalBatch(np.repeat(ref.num, B, 0),
                                                        np.repeat(ref.den, B, 0),
                                                        np.repeat(ref.delay, B)))
    return BatchNugap(np.where(ok, sup, 1.0), ok, wpk, sup)


@dataclass(frozen=True)
class WorstCaseNugap:
    """Worst case of d(nominal, G(theta)) over a parameter box (problem 7).

    A value found by search (every vertex plus HKA over the interior, refined on the final
    candidates), hence a lower bound on the true maximum, not a proof.
    """

    value: float
    theta: dict
    winding_ok: bool
    peak_frequency: float
    n_evaluations: int
    vertex_max: float
    vertex_theta: dict
    hka_value: float
    method: str = ("search: all box vertices + HKA over the interior, best candidates refined; "
                   "a value found by search, not a certificate")
    history: list = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        return {"worst_nugap": self.value, "theta": self.theta, "winding_ok": self.winding_ok,
                "peak_frequency": self.peak_frequency, "n_evaluations": self.n_evaluations,
                "vertex_max": self.vertex_max, "vertex_theta": self.vertex_theta,
                "hka_value": self.hka_value, "method": self.method, "certified": False}


def worst_case_nugap(nominal, family: Family, box: Box, *, n_samples: int = 50,
                     n_best: int = 3, alpha: float = 0.3, max_iter: int = 60, seed=0,
                     grid: np.ndarray | None = None, transform=None) -> WorstCaseNugap:
    """Maximize d(nominal, G(theta) T) over theta in ``box`` (problem 7 of the paper).

    Parameters
    ----------
    nominal : DelayTF or expression
    family : Family
        Plants G(theta); ``box`` gives the bounds of its parameter vector.
    transform : DelayTF, optional
        A fixed factor applied to every member (the shaping filter F of problem 13:
        ``d(G(theta) F, nominal)``).
    seed : int
        Seed of the HKA search; same seed, same result.

    Returns
    -------
    WorstCaseNugap
        Maximum found, maximizing theta, evaluation count. Every vertex is evaluated, then HKA
        searches the interior; the best vertex and the HKA optimum are refined with the pair
        :func:`nugap` (seeded grid + peak refinement).
    """
    G0 = as_system(nominal, "nominal")
    if tuple(box.names) != tuple(family.names):
        raise InputError("box and family must list the same parameters in the same order")

    def members(theta) -> RationalBatch:
        r = family.batch(theta)
        if transform is not None:
            r = RationalBatch(poly_mul(r.num, transform.num[None]),
                              poly_mul(r.den, transform.den[None]), r.delay + transform.delay)
        return r

    if grid is None:
        extra = [G0] + ([transform] if transform is not None else [])
        grid = family_grid(extra, family, box)

    def batch_values(theta):
        return nugap_batch(G0, members(theta), grid).values

    V = box.vertices()
    vvals = batch_values(V)
    iv = int(np.argmax(vvals))
    nfev = len(V)
    free = box.upper > box.lower
    if np.any(free):
        res = hka(batch_values, np.column_stack([box.lower, box.upper]), n_samples=n_samples,
                  n_best=n_best, alpha=alpha, max_iter=max_iter, seed=seed, maximize=True,
                  x0=V[iv])
        nfev += res.nfev
        top = np.argsort(-vvals)[:3]  # vertices can tie within grid error: refine the top three
        cand = [V[i] for i in top] + [res.x]
        hka_value, history = res.fun, res.history
    else:
        cand, hka_value, history = [V[i] for i in np.argsort(-vvals)[:3]], float(vvals[iv]), []
    best = None
    for th in cand:
        r = members(np.asarray(th)[None])
        member = DelayTF(r.num[0], r.den[0], float(r.delay[0]))
        nr = nugap(G0, member)
        nfev += 1
        if best is None or nr.value > best[0].value:
            best = (nr, th)
    nr, th = best
    return WorstCaseNugap(value=nr.value, theta=box.as_dict(th), winding_ok=nr.winding_ok,
                          peak_frequency=nr.peak_frequency, n_evaluations=int(nfev),
                          vertex_max=float(vvals[iv]), vertex_theta=box.as_dict(V[iv]),
                          hka_value=float(hka_value), history=history)

