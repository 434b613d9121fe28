"""Batched dense linear algebra for stacks of small matrices: the matrix exponential.

``expm_batch(A)`` computes e^{A_b} for a stack A of shape (B, n, n) by the scaling-and-squaring
algorithm with the degree-13 Pade approximant (Higham 2005, the algorithm behind
``scipy.linalg.expm``):

    e^A = (r13(A / 2^s))^(2^s),   r13 = [13/13] Pade approximant,   ||A / 2^s||_1 <= theta13

Why by hand: ``scipy.linalg.expm`` accepts a stack but runs its algorithm matrix by matrix, so for
the (candidates x plants) loops of a time-domain design (hundreds of 6x6 to 12x12 matrices per
evaluation) its per-call overhead dominates. Here every step is one batched ``matmul`` or
``solve`` over the stack; the stack shares the number of squarings (the largest any member needs,
which only costs a little rounding for the others). Checked against ``scipy.linalg.expm`` in
``tests/test_loopsim.py``.

References
----------
N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
SIAM J. Matrix Anal. Appl. 26(4), 2005 (Algorithm 2.3, coefficients b_0..b_13, theta_13).
"""

from __future__ import annotations

import numpy as np

_B13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
        129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
        40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm_batch(A: np.ndarray) -> np.ndarray:
    """e^{A_b} for every matrix of the stack ``A`` (shape (..., n, n))."""
    A = np.asarray(A, float)
    shape = A.shape
    n = shape[-1]
    A = A.reshape(-1, n, n)
    norm = np.abs(A).sum(axis=1).max(axis=1).max() if A.size else 0.0  # largest 1-norm
    s = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    A = A / 2.0 ** s
    b = _B13
    eye = np.broadcast_to(np.eye(n), A.shape)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A2 @ A4
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
             + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = (A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2)
         + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye)
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E.reshape(shape)
