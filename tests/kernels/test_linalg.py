"""core/kernels/linalg.py against numpy.linalg: the inverses against ``numpy.linalg.inv`` and the
quadratic forms against the explicit x' A^-1 x (``numpy.linalg.solve``), on random symmetric
positive-definite matrices (fixed seed), with the checks of each function's edge rule (a
non-positive determinant, a singular matrix)."""
from __future__ import annotations

import numpy as np
import pytest

from core.kernels import linalg

RNG_SEED = 20261224
N_CASES = 200
RTOL = 1e-10
"""Relative to an entry's natural scale: on these matrices (condition of the correlation up to
1e4, units 1e-3 to 1e3 apart) the largest error seen is 4e-12 (3 x 3 cofactors), 1e-13 (5 x 5
Cholesky)."""


def _spd(rng, m, n=N_CASES):
    """n random SPD matrices (m, m): D C D with C = Q diag(10^u) Q', u in [-2, 2] (condition up
    to 1e4), and D diagonal with entries 10^[-3, 3] (mixed units, as the kernels' S on range in
    m, azimuth in rad and range-rate in m/s)."""
    out = np.empty((n, m, m))
    for i in range(n):
        Q, _ = np.linalg.qr(rng.normal(size=(m, m)))
        C = (Q * 10.0 ** rng.uniform(-2.0, 2.0, size=m)) @ Q.T
        D = 10.0 ** rng.uniform(-3.0, 3.0, size=m)
        A = D[:, None] * C * D[None, :]
        out[i] = 0.5 * (A + A.T)
    return out


def _general(rng, m, n=20):
    """n random non-symmetric, well-conditioned matrices (m, m): normal entries plus 4 I."""
    return rng.normal(size=(n, m, m)) + 4.0 * np.eye(m)


def _check(got, want, rtol=RTOL):
    """got equals want, each entry (a, b) to rtol sqrt(|want_aa want_bb|) for a matrix (the scale
    of an SPD matrix's entry), else to rtol |want|; no NaN."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    assert not np.isnan(got).any()
    if want.ndim == 2:
        scale = np.sqrt(np.abs(np.diag(want)))
        tol = rtol * np.outer(scale, scale)
    else:
        tol = rtol * np.abs(want)
    assert (np.abs(got - want) <= tol).all(), (got, want)


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


def test_inv2_equals_numpy_inv(rng):
    for A in _spd(rng, 2):
        got = np.array(linalg.inv2(A[0, 0], A[0, 1], A[1, 0], A[1, 1])).reshape(2, 2)
        _check(got, np.linalg.inv(A), 1e-9)
    for B in _general(rng, 2):  # any matrix, not only a symmetric one
        got = np.array(linalg.inv2(B[0, 0], B[0, 1], B[1, 0], B[1, 1])).reshape(2, 2)
        np.testing.assert_allclose(got, np.linalg.inv(B), rtol=0.0, atol=1e-13)


def test_inv3_equals_numpy_inv_and_returns_det(rng):
    for A in _spd(rng, 3):
        Si = np.empty((3, 3))
        det = linalg.inv3(A, Si)
        _check(Si, np.linalg.inv(A))
        _check(det, np.linalg.det(A))
    for A in _general(rng, 3):  # any matrix, not only a symmetric one
        Si = np.empty((3, 3))
        det = linalg.inv3(A, Si)
        np.testing.assert_allclose(Si, np.linalg.inv(A), rtol=0.0, atol=1e-13)
        np.testing.assert_allclose(det, np.linalg.det(A), rtol=1e-13)


def test_the_symmetric_inverses_equal_numpy_inv_and_give_ln_det(rng):
    for A in _spd(rng, 3):
        Si, Sj = np.empty((3, 3)), np.empty((3, 3))
        ld = linalg.inv3_spd(A, Si)
        ld_any, positive = linalg.inv3_sym(A, Sj)
        _check(Si, np.linalg.inv(A))
        assert np.array_equal(Si, Si.T)
        assert np.array_equal(Si, Sj) and ld == ld_any and positive  # the same arithmetic where det > 0
        sign, logdet = np.linalg.slogdet(A)
        assert sign > 0
        np.testing.assert_allclose(ld, logdet, rtol=0.0, atol=RTOL)  # det to RTOL relative


def test_the_symmetric_inverses_on_an_indefinite_or_singular_matrix():
    A = np.diag([1.0, -2.0, 3.0])  # det -6: inv3_spd refuses it and leaves Si, inv3_sym inverts it
    Si = np.full((3, 3), 7.0)
    assert linalg.inv3_spd(A, Si) == -np.inf
    assert (Si == 7.0).all()
    ld, positive = linalg.inv3_sym(A, Si)
    assert not positive
    np.testing.assert_allclose(ld, np.log(6.0), rtol=1e-15)
    np.testing.assert_allclose(Si, np.linalg.inv(A), rtol=1e-15)
    Z = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]])  # singular
    Si[:] = 7.0
    assert linalg.inv3_sym(Z, Si) == (-np.inf, False)
    assert linalg.inv3_spd(Z, Si) == -np.inf
    assert (Si == 7.0).all()


def test_the_quadratic_forms_equal_the_explicit_x_solve(rng):
    for A in _spd(rng, 2):
        e = rng.normal(size=2) * np.sqrt(np.diag(A))
        want = e @ np.linalg.solve(A, e)
        _check(linalg.quad2(e[0], e[1], A[0, 0], A[0, 1], A[1, 0], A[1, 1]), want)
        _check(linalg.quad2_sym(e[0], e[1], A[0, 0], A[0, 1], A[1, 1]), want)
    for A in _spd(rng, 3):
        y = rng.normal(size=3) * np.sqrt(np.diag(A))
        Si = np.empty((3, 3))
        linalg.inv3_spd(A, Si)
        _check(linalg.quad3(y, Si), y @ np.linalg.solve(A, y))


def test_quad2_is_nan_unless_the_determinant_is_positive():
    assert np.isnan(linalg.quad2(1.0, 1.0, 1.0, 2.0, 2.0, 1.0))  # det -3
    assert np.isnan(linalg.quad2(1.0, 1.0, 0.0, 0.0, 0.0, 0.0))  # det 0
    assert linalg.quad2(3.0, 0.0, 4.0, 0.0, 0.0, 1.0) == 9.0 / 4.0  # diagonal: e0^2 / a


def test_spd_inverse_equals_numpy_inv_and_gives_ln_det(rng):
    for m in (2, 3, 5):
        for A in _spd(rng, m, 50):
            Lc, col, Sinv = np.zeros((m, m)), np.empty(m), np.empty((m, m))
            logdet = linalg.spd_inverse(A, Lc, col, Sinv)
            _check(Sinv, np.linalg.inv(A))
            np.testing.assert_allclose(logdet, np.linalg.slogdet(A)[1], rtol=0.0, atol=RTOL)


def test_lu_solve_equals_numpy_solve_and_is_nan_on_a_singular_matrix(rng):
    for A in list(_spd(rng, 5, 50)) + list(_general(rng, 5)):
        b = rng.normal(size=5) * np.sqrt(np.abs(np.diag(A)))
        x = b.copy()
        linalg.lu_solve(A, x, np.empty((5, 5)), np.empty(5))
        np.testing.assert_allclose(A @ x, b, rtol=0.0, atol=RTOL * np.abs(A).max() * np.abs(x).max())
    x = np.ones(5)
    linalg.lu_solve(np.zeros((5, 5)), x, np.empty((5, 5)), np.empty(5))
    assert np.isnan(x).all()
