"""Tests for core.filters.kalman (compiled EKF update, time update, CV model, NEES).

Where the expected numbers come from:
- update / predict: filterpy.kalman.ExtendedKalmanFilter run step by step on the same
  nonlinear problem (a 2-D constant-velocity target measured in range, azimuth and
  range-rate from a fixed sensor, 200 steps); filterpy also uses the Joseph form.
- batch broadcasting: a direct NumPy evaluation of the textbook formulas
  (K = P H' S^-1, Joseph form) per element, and one-at-a-time calls of update.
- loglik: scipy.stats.multivariate_normal.logpdf(y, cov=H P H' + R); nis: y' S^-1 y
  with S^-1 from numpy.linalg.solve.
- cv_transition: filterpy.common.Q_continuous_white_noise (closed form, Bar-Shalom) and
  filterpy.common.van_loan_discretization of the continuous model (matrix exponential).
- nees: an explicit per-element loop with numpy.linalg.inv, and the diagonal closed form.

Tolerances: 1e-9 relative for the filterpy comparison over 200 steps (the two codes invert S
differently, Cholesky vs LU, so they agree to rounding amplified by cond(S), ~1e-12 here;
1e-9 leaves room for the accumulation over 200 steps). 1e-10 relative for single-step
comparisons against NumPy (rounding of a few hundred flops on well-conditioned matrices).
"""

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise, van_loan_discretization
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import multivariate_normal

from checks import assert_close, assert_close_scaled
from core.filters import kalman

BATCH_SHAPES = [(), (3,), (2, 5)]
RTOL_STEP = 1e-10  # single update against NumPy, relative to the largest entry


def random_spd(rng, shape, n, cond_floor=0.1):
    A = rng.standard_normal(shape + (n, n))
    return A @ np.swapaxes(A, -1, -2) + cond_floor * n * np.eye(n)


def random_problem(rng, shape, n=4, m=3):
    x = rng.standard_normal(shape + (n,)) * 10.0
    P = random_spd(rng, shape, n)
    y = rng.standard_normal(shape + (m,))
    H = rng.standard_normal(shape + (m, n))
    R = random_spd(rng, shape, m)
    return x, P, y, H, R


def numpy_update(x, P, y, H, R):
    """Textbook EKF update for one filter (no leading axes), Joseph form."""
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T  # = P H' S^-1 (S, P symmetric)
    x_post = x + K @ y
    A = np.eye(x.size) - K @ H
    P_post = A @ P @ A.T + K @ R @ K.T
    nis = y @ np.linalg.solve(S, y)
    loglik = multivariate_normal.logpdf(y, mean=np.zeros(y.size), cov=S)
    return x_post, P_post, loglik, nis


# --------------------------------------------------------------------------- filterpy EKF
SENSOR_EN = np.array([-40e3, -25e3])  # fixed sensor (m) in the plane


def hx(x):
    """range, azimuth (counter-clockwise from east), range-rate of a CV state (e, n, ve, vn)."""
    d = x[:2] - SENSOR_EN
    r = np.hypot(d[0], d[1])
    return np.array([r, np.arctan2(d[1], d[0]), d @ x[2:] / r])


def h_jacobian(x):
    d = x[:2] - SENSOR_EN
    v = x[2:]
    r2 = d @ d
    r = np.sqrt(r2)
    u = d / r
    rdot = d @ v / r
    H = np.zeros((3, 4))
    H[0, :2] = u
    H[1, :2] = [-d[1] / r2, d[0] / r2]
    H[2, :2] = (v - rdot * u) / r
    H[2, 2:] = u
    return H


def residual(a, b):
    y = np.asarray(a, dtype=float) - b
    y[1] = kalman.wrap_angle(y[1])
    return y


def test_update_matches_filterpy_ekf_step_by_step():
    """200 predict/update steps against filterpy's EKF: x and P each step to 1e-9 relative.

    The target passes the sensor's west side, so the azimuth crosses +-pi (wrapped residual).
    """
    rng = np.random.default_rng(11)
    dt, q = 1.0, 0.5
    F, Q = kalman.cv_transition(dt, q, axes=2)
    R = np.diag([10.0**2, 2e-3**2, 1.0**2])
    # truth: start north-west of the sensor, move south so the azimuth wraps through pi
    SENSOR = SENSOR_EN
    x_true = np.array([SENSOR[0] - 3e3, SENSOR[1] + 4e3, 2.0, -60.0])
    x0 = x_true + np.array([30.0, -20.0, 1.0, -1.0])
    P0 = np.diag([50.0**2, 50.0**2, 5.0**2, 5.0**2])

    ekf = ExtendedKalmanFilter(dim_x=4, dim_z=3)
    ekf.x = x0.copy()
    ekf.P = P0.copy()
    ekf.F = F
    ekf.Q = Q
    ekf.R = R
    x, P = x0.copy(), P0.copy()
    crossed = False
    L = np.linalg.cholesky(Q)
    for _ in range(200):
        x_true = F @ x_true + L @ rng.standard_normal(4)
        z = hx(x_true) + np.sqrt(np.diag(R)) * rng.standard_normal(3)
        z[1] = kalman.wrap_angle(z[1])
        crossed |= abs(z[1]) > 3.0

        ekf.predict()
        ekf.update(z, h_jacobian, hx, residual=residual)

        x, P = kalman.predict(x, P, F, Q)
        assert_close_scaled(x, ekf.x_prior, 1e-9)
        assert_close_scaled(P, ekf.P_prior, 1e-9)
        y = residual(z, hx(x))
        x, P, ll, nis = kalman.update(x, P, y, h_jacobian(x), R)

        # filterpy's state and covariance: 1e-9 relative to the largest entry
        assert_close_scaled(x, ekf.x, 1e-9)
        assert_close_scaled(P, ekf.P, 1e-9)
        # filterpy's log-likelihood (scipy logpdf of y with cov S) and Mahalanobis distance
        assert_close(ll, ekf.log_likelihood, rtol=1e-9, atol=1e-9)
        assert_close(nis, ekf.mahalanobis**2, rtol=1e-9, atol=1e-12)
    assert crossed, "the scenario was meant to cross the azimuth branch cut"


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_update_batch_matches_numpy_and_one_at_a_time(shape):
    """Every element of a batch equals the NumPy textbook update and a single call."""
    rng = np.random.default_rng(len(shape) + 1)
    x, P, y, H, R = random_problem(rng, shape)
    xb, Pb, llb, nisb = kalman.update(x, P, y, H, R)
    assert xb.shape == shape + (4,) and Pb.shape == shape + (4, 4)
    assert llb.shape == shape and nisb.shape == shape
    for idx in np.ndindex(*shape):
        xe, Pe, lle, nise = numpy_update(x[idx], P[idx], y[idx], H[idx], R[idx])
        assert_close_scaled(xb[idx], xe, RTOL_STEP)
        assert_close_scaled(Pb[idx], Pe, RTOL_STEP)
        assert_close(llb[idx], lle, rtol=RTOL_STEP, atol=1e-12)
        assert_close(nisb[idx], nise, rtol=RTOL_STEP, atol=1e-12)
        # one filter at a time through the same function: identical to rounding
        x1, P1, ll1, nis1 = kalman.update(x[idx], P[idx], y[idx], H[idx], R[idx])
        assert_close(xb[idx], x1, rtol=1e-14, atol=1e-14)
        assert_close(Pb[idx], P1, rtol=1e-14, atol=1e-14)
        assert_close(llb[idx], ll1, rtol=1e-14, atol=1e-14)
        assert_close(nisb[idx], nis1, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_update_broadcasts_shared_arguments(shape):
    """H, R shared by all filters (no leading axes) broadcast against batched x, P, y."""
    rng = np.random.default_rng(7)
    x, P, y, _, _ = random_problem(rng, shape)
    H = rng.standard_normal((3, 4))
    R = random_spd(rng, (), 3)
    xb, Pb, llb, nisb = kalman.update(x, P, y, H, R)
    for idx in np.ndindex(*shape):
        xe, Pe, lle, nise = numpy_update(x[idx], P[idx], y[idx], H, R)
        assert_close_scaled(xb[idx], xe, RTOL_STEP)
        assert_close_scaled(Pb[idx], Pe, RTOL_STEP)
        assert_close(llb[idx], lle, rtol=RTOL_STEP, atol=1e-12)
        assert_close(nisb[idx], nise, rtol=RTOL_STEP, atol=1e-12)


@pytest.mark.parametrize("shape", [(3,), (2, 5)])
def test_update_mask_false_leaves_prior_unchanged(shape):
    """mask False: x, P returned bit for bit, loglik = nis = 0 (documented); True: updated."""
    rng = np.random.default_rng(5)
    x, P, y, H, R = random_problem(rng, shape)
    mask = rng.random(shape) < 0.5
    mask.flat[0], mask.flat[-1] = True, False
    xb, Pb, llb, nisb = kalman.update(x, P, y, H, R, mask)
    for idx in np.ndindex(*shape):
        if mask[idx]:
            xe, Pe, lle, nise = numpy_update(x[idx], P[idx], y[idx], H[idx], R[idx])
            assert_close_scaled(xb[idx], xe, RTOL_STEP)
            assert_close_scaled(Pb[idx], Pe, RTOL_STEP)
            assert_close(llb[idx], lle, rtol=RTOL_STEP, atol=1e-12)
        else:
            np.testing.assert_array_equal(xb[idx], x[idx])
            np.testing.assert_array_equal(Pb[idx], P[idx])
            assert llb[idx] == 0.0 and nisb[idx] == 0.0


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_loglik_and_nis_against_scipy(shape):
    """loglik = scipy multivariate_normal.logpdf(y, cov=H P H' + R); nis = y' S^-1 y."""
    rng = np.random.default_rng(21)
    x, P, y, H, R = random_problem(rng, shape, n=5, m=2)
    _, _, ll, nis = kalman.update(x, P, y, H, R)
    for idx in np.ndindex(*shape):
        S = H[idx] @ P[idx] @ H[idx].T + R[idx]
        assert_close(ll[idx], multivariate_normal.logpdf(y[idx], cov=S), rtol=1e-11, atol=1e-12)
        assert_close(nis[idx], y[idx] @ np.linalg.solve(S, y[idx]), rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_posterior_covariance_symmetric_positive_definite(shape):
    """Joseph form: P_post symmetric (to rounding, 1e-13 relative) and positive definite,
    also for a deliberately sub-optimal problem (tiny R, large P: K H close to I)."""
    rng = np.random.default_rng(3)
    x, P, y, H, R = random_problem(rng, shape)
    P = P * 1e6
    R = R * 1e-6
    _, Pp, _, _ = kalman.update(x, P, y, H, R)
    assert not np.any(np.isnan(Pp))
    scale = np.abs(Pp).max(axis=(-1, -2), keepdims=True)
    assert np.all(np.abs(Pp - np.swapaxes(Pp, -1, -2)) <= 1e-13 * scale)
    assert np.all(np.linalg.eigvalsh(kalman.sym(Pp)) > 0.0)
    # posterior never exceeds the prior: P - P_post positive semi-definite (1e-9 relative)
    ev = np.linalg.eigvalsh(kalman.sym(P - Pp))
    assert np.all(ev >= -1e-9 * np.abs(P).max())


# --------------------------------------------------------------------------- predict / CV
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_predict_matches_numpy(shape):
    """x = F x, P = F P F' + Q per element (direct NumPy), with F shared and Q batched."""
    rng = np.random.default_rng(2)
    x = rng.standard_normal(shape + (4,))
    P = random_spd(rng, shape, 4)
    q = rng.uniform(0.1, 2.0, shape)
    F, Q = kalman.cv_transition(2.5, q, axes=2)
    xp, Pp = kalman.predict(x, P, F, Q)
    for idx in np.ndindex(*shape):
        assert_close_scaled(xp[idx], F @ x[idx], 1e-14)
        assert_close_scaled(Pp[idx], F @ P[idx] @ F.T + Q[idx], 1e-14)


@pytest.mark.parametrize("axes", [1, 2])
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_cv_transition_against_filterpy(axes, shape):
    """F and Q against filterpy's closed form (order_by_dim=False: positions then velocities,
    our ordering) and against van Loan's matrix-exponential discretisation of
    dx/dt = A x + G w, A = [[0, I], [0, 0]], G = [[0], [sqrt(q) I]]. Tolerance 1e-12 relative
    (expm is accurate to ~1e-15 relative here)."""
    rng = np.random.default_rng(axes)
    dt = 1.7
    q = rng.uniform(0.01, 3.0, shape)
    F, Q = kalman.cv_transition(dt, q, axes=axes)
    n = 2 * axes
    assert F.shape == (n, n) and Q.shape == shape + (n, n)
    F_ref = np.eye(n)
    F_ref[:axes, axes:] = dt * np.eye(axes)
    assert_close(F, F_ref, atol=0.0)
    A = np.zeros((n, n))
    A[:axes, axes:] = np.eye(axes)
    for idx in np.ndindex(*shape):
        qi = q[idx]
        if axes == 1:
            Q_fp = Q_continuous_white_noise(2, dt, qi)
        else:
            Q_fp = Q_continuous_white_noise(2, dt, qi, block_size=axes, order_by_dim=False)
        assert_close_scaled(Q[idx], Q_fp, 1e-14)
        G = np.zeros((n, axes))
        G[axes:] = np.sqrt(qi) * np.eye(axes)
        Phi, Q_vl = van_loan_discretization(A, G, dt)
        assert_close_scaled(F, Phi, 1e-12)
        assert_close_scaled(Q[idx], Q_vl, 1e-12)


# --------------------------------------------------------------------------- NEES
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_nees_against_hand_computation(shape):
    """(x - x_hat)' P^-1 (x - x_hat): explicit inverse per element (1e-12 relative) and the
    diagonal closed form sum e_i^2 / P_ii."""
    rng = np.random.default_rng(9)
    x = rng.standard_normal(shape + (5,))
    xh = rng.standard_normal(shape + (5,))
    P = random_spd(rng, shape, 5)
    got = kalman.nees(x, xh, P)
    assert got.shape == shape
    for idx in np.ndindex(*shape):
        e = x[idx] - xh[idx]
        assert_close(got[idx], e @ np.linalg.inv(P[idx]) @ e, rtol=1e-12)
    d = rng.uniform(0.5, 4.0, shape + (5,))
    Pd = d[..., None] * np.eye(5)
    assert_close(kalman.nees(x, xh, Pd), (((x - xh) ** 2) / d).sum(-1), rtol=1e-13)


def test_wrap_angle_range():
    """wrap_angle maps to [-pi, pi): pi -> -pi, 3 pi/2 -> -pi/2, and is 2 pi periodic."""
    a = np.array([0.0, np.pi, -np.pi, 1.5 * np.pi, -1.5 * np.pi, 7.0, -7.0])
    w = kalman.wrap_angle(a)
    assert not np.any(np.isnan(w))
    assert np.all((w >= -np.pi) & (w < np.pi))
    assert_close(np.cos(w), np.cos(a), atol=1e-15)
    assert_close(np.sin(w), np.sin(a), atol=1e-15)
    assert_close(w[[1, 3]], [-np.pi, -0.5 * np.pi], atol=1e-15)
