"""Small dense linear algebra of the compiled kernels (numba): closed-form 2 x 2 and 3 x 3
inverses and quadratic forms, and the two general solvers the bias steps use.

Each function is one fixed sequence of floating-point operations, shared by every kernel that
needs it, so that two kernels computing the same quantity round it alike (the estimation digest
is bit-for-bit). Where two call sites need different operation orders, both forms are here under
their own names (``inv3`` against ``inv3_spd``, ``quad2`` against ``quad2_sym``); say which one a
new caller takes by the rounding it must reproduce.

* ``inv2``: 2 x 2 inverse by its adjugate, each entry divided by det;
* ``inv3``: 3 x 3 inverse by cofactors (any matrix), each entry times 1 / det;
* ``inv3_spd``, ``inv3_sym``: symmetric 3 x 3 inverse (upper triangle read) by cofactors, each
  entry divided by det; positive definite only, or any sign of det;
* ``quad2``, ``quad2_sym``: e' P^-1 e of a 2-vector by the closed-form inverse;
* ``quad3``: y' A y of a 3-vector with A given (an inverse already formed);
* ``spd_inverse``: Cholesky inverse of an m x m symmetric positive-definite matrix;
* ``lu_solve``: b <- A^-1 b by LU with partial pivoting (LAPACK's gesv).

Tests: ``tests/kernels/test_linalg.py`` (against ``numpy.linalg.inv`` and explicit x' A^-1 x on
random SPD matrices).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy", nogil=True)
def inv2(a, b, c, d):  # pragma: no cover - compiled
    """The inverse of [[a, b], [c, d]] as (i00, i01, i10, i11): the adjugate divided by
    det = a d - b c (inf / NaN where det is 0: no check)."""
    det = a * d - b * c
    return d / det, -b / det, -c / det, a / det


@njit(cache=True, error_model="numpy", nogil=True)
def quad2(e0, e1, a, b, c, d):  # pragma: no cover - compiled
    """e' P^-1 e of e = (e0, e1), P = [[a, b], [c, d]] by the closed-form inverse:
    (d e0^2 - (b + c) e0 e1 + a e1^2) / det; NaN unless det = a d - b c > 0 (``results.nees2``,
    the same operations in the same order)."""
    det = a * d - b * c
    if not det > 0:
        return np.nan
    return (d * (e0 * e0) - (b + c) * e0 * e1 + a * (e1 * e1)) / det


@njit(cache=True, error_model="numpy", nogil=True)
def quad2_sym(y0, y1, s00, s01, s11):  # pragma: no cover - compiled
    """y' S^-1 y of a 2-vector and a symmetric S = [[s00, s01], [s01, s11]], the products taken
    left to right: (s11 y0 y0 - 2 s01 y0 y1 + s00 y1 y1) / (s00 s11 - s01^2) (no check of the
    sign: the bias step's fiducial gate)."""
    det = s00 * s11 - s01 * s01
    return (s11 * y0 * y0 - 2.0 * s01 * y0 * y1 + s00 * y1 * y1) / det


@njit(cache=True, error_model="numpy", nogil=True)
def quad3(y, A):  # pragma: no cover - compiled
    """y' A y of a 3-vector y and a 3 x 3 A (typically S^-1), summed row by row:
    sum_r sum_c y[r] A[r, c] y[c]."""
    d2 = 0.0
    for r in range(3):
        for c in range(3):
            d2 += y[r] * A[r, c] * y[c]
    return d2


@njit(cache=True, error_model="numpy", nogil=True)
def inv3(S, Si):  # pragma: no cover - compiled
    """The inverse of any 3 x 3 S into Si by cofactors (the transposed cofactor matrix times
    1 / det); returns det S (not checked: inf / NaN entries where it is 0)."""
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    inv = 1.0 / det
    Si[0, 0] = c00 * inv
    Si[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) * inv
    Si[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) * inv
    Si[1, 0] = c01 * inv
    Si[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) * inv
    Si[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) * inv
    Si[2, 0] = c02 * inv
    Si[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) * inv
    Si[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) * inv
    return det


@njit(cache=True, error_model="numpy", nogil=True)
def _sym3_cofactors(S):  # pragma: no cover - compiled
    """The first row's cofactors (A, B, C) of a symmetric 3 x 3 S (its upper triangle) and its
    determinant det = a A + b B + c C."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 1], S[1, 2], S[2, 2]
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    return A, B, C, a * A + b * B + c * C


@njit(cache=True, error_model="numpy", nogil=True)
def _sym3_inverse(S, A, B, C, det, Si):  # pragma: no cover - compiled
    """Si <- S^-1 of a symmetric 3 x 3 S from ``_sym3_cofactors`` (each entry divided by det;
    Si exactly symmetric)."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 1], S[1, 2], S[2, 2]
    Si[0, 0] = A / det
    Si[0, 1] = Si[1, 0] = B / det
    Si[0, 2] = Si[2, 0] = C / det
    Si[1, 1] = (a * f - c * c) / det
    Si[1, 2] = Si[2, 1] = (b * c - a * e) / det
    Si[2, 2] = (a * d - b * b) / det


@njit(cache=True, error_model="numpy", nogil=True)
def inv3_spd(S, Si):  # pragma: no cover - compiled
    """The inverse of a symmetric 3 x 3 S (upper triangle read) into Si; returns ln det S, or
    -inf where det S <= 0 (Si then left as it was)."""
    A, B, C, det = _sym3_cofactors(S)
    if det <= 0.0:
        return -np.inf
    _sym3_inverse(S, A, B, C, det, Si)
    return math.log(det)


@njit(cache=True, error_model="numpy", nogil=True)
def inv3_sym(S, Si):  # pragma: no cover - compiled
    """The inverse of a symmetric 3 x 3 S (upper triangle read; any sign of det) into Si; returns
    (ln |det S|, det S > 0), ln |det S| -inf where S is singular or det not finite (Si then left
    as it was). Equal to ``inv3_spd`` where det S > 0."""
    A, B, C, det = _sym3_cofactors(S)
    if det == 0.0 or not math.isfinite(det):
        return -np.inf, False
    _sym3_inverse(S, A, B, C, det, Si)
    return math.log(abs(det)), det > 0.0


@njit(cache=True, error_model="numpy", nogil=True)
def spd_inverse(S, Lc, col, Sinv):  # pragma: no cover - compiled
    """Inverse of a symmetric positive-definite S (m, m) into Sinv through its Cholesky factor;
    returns ln det S. S is read as (S + S') / 2; a non-positive pivot is taken as 1e-300.
    Scratch Lc (m, m) (its upper triangle unused), col (m,)."""
    m = S.shape[0]
    logdet = 0.0
    for a in range(m):
        for b in range(a + 1):
            acc = 0.5 * (S[a, b] + S[b, a])
            for c in range(b):
                acc -= Lc[a, c] * Lc[b, c]
            if a == b:
                d = math.sqrt(acc) if acc > 0.0 else 1e-300
                Lc[a, a] = d
                logdet += 2.0 * math.log(d)
            else:
                Lc[a, b] = acc / Lc[b, b]
    for c in range(m):  # solve L L' X = I column by column
        for a in range(m):
            acc = 1.0 if a == c else 0.0
            for b in range(a):
                acc -= Lc[a, b] * col[b]
            col[a] = acc / Lc[a, a]
        for a in range(m - 1, -1, -1):
            acc = col[a]
            for b in range(a + 1, m):
                acc -= Lc[b, a] * col[b]
            col[a] = acc / Lc[a, a]
        for a in range(m):
            Sinv[a, c] = col[a]
    return logdet


@njit(cache=True, error_model="numpy", nogil=True)
def lu_solve(A, b, LU, col):  # pragma: no cover - compiled
    """b <- A^-1 b for a square A (m, m) by LU with partial pivoting (LAPACK's gesv, which
    ``np.linalg.solve`` calls; any sign of A; NaN where A is singular).
    Scratch LU (m, m), col (m,)."""
    m = A.shape[0]
    for a in range(m):
        for c in range(m):
            LU[a, c] = A[a, c]
    for k in range(m):
        piv = k
        big = abs(LU[k, k])
        for a in range(k + 1, m):
            if abs(LU[a, k]) > big:
                big = abs(LU[a, k])
                piv = a
        if big == 0.0:
            for q in range(m):
                b[q] = np.nan
            return
        if piv != k:
            for c in range(m):
                LU[k, c], LU[piv, c] = LU[piv, c], LU[k, c]
            b[k], b[piv] = b[piv], b[k]
        for a in range(k + 1, m):
            f = LU[a, k] / LU[k, k]
            LU[a, k] = f
            for c in range(k + 1, m):
                LU[a, c] -= f * LU[k, c]
            b[a] -= f * b[k]
    for a in range(m - 1, -1, -1):
        acc = b[a]
        for c in range(a + 1, m):
            acc -= LU[a, c] * col[c]
        col[a] = acc / LU[a, a]
    for a in range(m):
        b[a] = col[a]
