"""Tests for core.filters.bias_filter (per-sensor bias EKF, paper Sec. 4, Eq. 11-12).

Where the expected numbers come from:
- compound_update (information form): the stacked EKF update computed directly with NumPy
  on the 2F-dimensional system, S = Hb Pb Hb' + blockdiag(Sf), K = Pb Hb' S^-1,
  x+ = x + K y, Joseph form P+ = (I - K H) Pb (I - K H)' + K B K', nis = y' S^-1 y; and the
  same update with the masked fiducials removed.
- bias_predict: core.models.bias_dynamics.ou_transition (checked against van Loan in
  test_bias_dynamics.py) applied by hand: x = F x, P_ij = F_i P_ij F_j + diag(Q).

Tolerances: 1e-9 relative to the largest entry, after scaling each bias component by its
sigma (Pb spans metres^2 to rad^2, 1e7 apart, like the real filter; without the scaling the
azimuth entries would not be tested at all). The information form's two 5x5 inversions and
the 2F x 2F solve agree to ~2e-13 over 300 random cases, so 1e-9 leaves ample margin.
"""

import numpy as np
import pytest

from checks import assert_close_scaled
from core.filters.bias_filter import bias_predict, compound_update
from core.models.bias_dynamics import ou_transition

BATCH_SHAPES = [(), (3,), (2, 4)]
TAU = np.array([120.0, 120.0, 120.0, 500.0, 300.0])
SIGMA = np.array([2.5, 2.5, 2.5, 6.0, 2e-3])
RTOL = 1e-9


def random_spd(rng, shape, n, scales):
    """SPD matrices with standard deviations of order `scales` (n,) on the diagonal."""
    A = rng.standard_normal(shape + (n, n))
    C = A @ np.swapaxes(A, -1, -2) / n + 0.2 * np.eye(n)
    return C * scales[:, None] * scales[None, :]


def random_problem(rng, shape, F):
    xb = rng.standard_normal(shape + (5,)) * SIGMA
    Pb = random_spd(rng, shape, 5, SIGMA)
    # measurement Jacobian rows like the real ones: range row ~ unit LOS, 1 on r_b;
    # azimuth row ~ 1e-5 /m on position, 1 on theta_b
    Hb = rng.standard_normal(shape + (F, 2, 5))
    Hb[..., 0, :3] /= np.linalg.norm(Hb[..., 0, :3], axis=-1, keepdims=True)
    Hb[..., 1, :3] *= 1e-5
    Hb[..., 0, 3], Hb[..., 0, 4] = 1.0, 0.0
    Hb[..., 1, 3], Hb[..., 1, 4] = 0.0, 1.0
    Sf = random_spd(rng, shape + (F,), 2, np.array([8.0, 3e-3]))
    y = rng.standard_normal(shape + (F, 2)) * np.array([10.0, 4e-3])
    return xb, Pb, y, Hb, Sf


def stacked_update(xb, Pb, y, Hb, Sf, used):
    """The stacked EKF update over the used fiducials, directly (one filter)."""
    idx = np.flatnonzero(used)
    H = Hb[idx].reshape(-1, 5)
    yy = y[idx].reshape(-1)
    B = np.zeros((2 * idx.size, 2 * idx.size))
    for k in range(idx.size):
        B[2 * k:2 * k + 2, 2 * k:2 * k + 2] = Sf[idx[k]]
    S = H @ Pb @ H.T + B
    K = Pb @ H.T @ np.linalg.inv(S)
    x = xb + K @ yy
    A = np.eye(5) - K @ H
    P = A @ Pb @ A.T + K @ B @ K.T
    nis = yy @ np.linalg.solve(S, yy)
    return x, P, nis


@pytest.mark.parametrize("F", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_compound_update_equals_stacked_joseph_update(shape, F):
    """Random SPD inputs, random masks: posterior and nis equal the stacked update."""
    rng = np.random.default_rng(100 * F + len(shape))
    xb, Pb, y, Hb, Sf = random_problem(rng, shape, F)
    mask = rng.random(shape + (F,)) < 0.7
    mask[..., 0] = True  # at least one fiducial used in every filter
    x_post, P_post, nis, n_used = compound_update(xb, Pb, y, Hb, Sf, mask)
    assert x_post.shape == shape + (5,) and P_post.shape == shape + (5, 5)
    np.testing.assert_array_equal(n_used, mask.sum(-1))
    for idx in np.ndindex(*shape):
        xe, Pe, nise = stacked_update(xb[idx], Pb[idx], y[idx], Hb[idx], Sf[idx], mask[idx])
        assert_close_scaled(x_post[idx] / SIGMA, xe / SIGMA, RTOL)  # each component in its sigma
        assert_close_scaled(P_post[idx] / np.outer(SIGMA, SIGMA), Pe / np.outer(SIGMA, SIGMA), RTOL)
        assert_close_scaled(nis[idx], nise, RTOL)
    # posterior symmetric positive definite
    assert np.all(P_post == np.swapaxes(P_post, -1, -2))
    assert np.all(np.linalg.eigvalsh(P_post) > 0.0)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_masked_fiducials_change_nothing(shape):
    """A masked fiducial's y, Hb and Sf are irrelevant: garbage values (huge, or NaN in y and
    Sf, which is how a missed report arrives) give the same result as removing it, bit for
    bit against a call on the filtered arrays up to the summation order (1e-12 relative)."""
    rng = np.random.default_rng(7)
    F = 5
    xb, Pb, y, Hb, Sf = random_problem(rng, shape, F)
    keep = np.array([0, 2, 3])
    mask = np.zeros(shape + (F,), bool)
    mask[..., keep] = True
    ref = compound_update(xb, Pb, y[..., keep, :], Hb[..., keep, :, :], Sf[..., keep, :, :], mask[..., keep])
    y_g, Hb_g, Sf_g = y.copy(), Hb.copy(), Sf.copy()
    y_g[..., [1, 4], :] = 1e9
    Hb_g[..., [1, 4], :, :] = 1e9
    Sf_g[..., [1, 4], :, :] = 1e-9
    y_n, Sf_n = y.copy(), Sf.copy()
    y_n[..., [1, 4], :] = np.nan
    Sf_n[..., [1, 4], :, :] = np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        for args in [(y_g, Hb_g, Sf_g), (y_n, Hb, Sf_n)]:
            got = compound_update(xb, Pb, args[0], args[1], args[2], mask)
            for a, b in zip(got[:3], ref[:3], strict=True):
                assert_close_scaled(a, b, 1e-12)
            np.testing.assert_array_equal(got[3], 3)
    for idx in np.ndindex(*shape):
        xe, Pe, nise = stacked_update(xb[idx], Pb[idx], y[idx], Hb[idx], Sf[idx], mask[idx])
        assert_close_scaled(ref[0][idx] / SIGMA, xe / SIGMA, RTOL)
        assert_close_scaled(ref[2][idx], nise, RTOL)


def test_masked_fiducial_with_nan_jacobian_changes_nothing():
    """A masked slot with Hb = NaN (e.g. a fiducial with no track yet) gives the same result
    as removing it (1e-12 relative)."""
    rng = np.random.default_rng(9)
    xb, Pb, y, Hb, Sf = random_problem(rng, (3,), 3)
    mask = np.array([True, False, True])
    ref = compound_update(xb, Pb, y[:, [0, 2]], Hb[:, [0, 2]], Sf[:, [0, 2]], np.ones((3, 2), bool))
    Hb_n = Hb.copy()
    Hb_n[:, 1] = np.nan
    got = compound_update(xb, Pb, y, Hb_n, Sf, np.broadcast_to(mask, (3, 3)))
    for a, b in zip(got[:3], ref[:3], strict=True):
        assert_close_scaled(a, b, 1e-12)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_all_masked_returns_prior_and_nan_nis(shape):
    """No fiducial used: x, P returned unchanged (exactly), nis NaN, n_used 0; in a batch
    with some filters updated the others are untouched."""
    rng = np.random.default_rng(3)
    F = 4
    xb, Pb, y, Hb, Sf = random_problem(rng, shape, F)
    mask = np.zeros(shape + (F,), bool)
    x_post, P_post, nis, n_used = compound_update(xb, Pb, y, Hb, Sf, mask)
    np.testing.assert_array_equal(x_post, xb)
    np.testing.assert_array_equal(P_post, Pb)
    assert np.all(np.isnan(nis)) and np.all(n_used == 0)
    if shape:
        mask.flat[1] = True  # one fiducial of the first filter
        x_post, P_post, nis, n_used = compound_update(xb, Pb, y, Hb, Sf, mask)
        first = (0,) * len(shape)
        xe, Pe, nise = stacked_update(xb[first], Pb[first], y[first], Hb[first], Sf[first], mask[first])
        assert_close_scaled(x_post[first] / SIGMA, xe / SIGMA, RTOL)
        assert_close_scaled(nis[first], nise, RTOL)
        rest = np.ones(shape, bool)
        rest[first] = False
        np.testing.assert_array_equal(x_post[rest], xb[rest])
        np.testing.assert_array_equal(P_post[rest], Pb[rest])
        assert np.all(np.isnan(nis[rest]))


def test_nis_is_chi2_distributed():
    """Monte Carlo: with y drawn from N(0, S) of the stacked system, the mean nis is the
    number of scalar measurements 2F (chi-square mean); 4000 draws, 5 standard errors
    (sd of chi2_k is sqrt(2k))."""
    rng = np.random.default_rng(17)
    N, F = 4000, 3
    xb, Pb, _, Hb, Sf = random_problem(rng, (), F)
    H = Hb.reshape(-1, 5)
    B = np.zeros((2 * F, 2 * F))
    for k in range(F):
        B[2 * k:2 * k + 2, 2 * k:2 * k + 2] = Sf[k]
    S = H @ Pb @ H.T + B
    y = (np.linalg.cholesky(S) @ rng.standard_normal((N, 2 * F, 1)))[..., 0].reshape(N, F, 2)
    _, _, nis, _ = compound_update(np.broadcast_to(xb, (N, 5)), np.broadcast_to(Pb, (N, 5, 5)), y,
                                   np.broadcast_to(Hb, (N, F, 2, 5)), np.broadcast_to(Sf, (N, F, 2, 2)),
                                   np.ones((N, F), bool))
    assert not np.any(np.isnan(nis))
    assert abs(nis.mean() - 2 * F) <= 5.0 * np.sqrt(2 * 2 * F / N)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_bias_predict_against_ou_transition(shape):
    """x = F x, P_ij = F_i F_j P_ij + diag(Q)_ij with F, Q from ou_transition; 1e-14 relative.
    Repeated over a long horizon the covariance tends to diag(sigma^2) (stationary law)."""
    rng = np.random.default_rng(5)
    xb = rng.standard_normal(shape + (5,)) * SIGMA
    Pb = random_spd(rng, shape, 5, SIGMA)
    dt = 13.0
    x1, P1 = bias_predict(xb, Pb, dt, SIGMA, TAU)
    Fd, Qd = ou_transition(dt, TAU, SIGMA)
    for idx in np.ndindex(*shape):
        Fm = np.diag(Fd)
        assert_close_scaled(x1[idx] / SIGMA, (Fm @ xb[idx]) / SIGMA, 1e-14)
        assert_close_scaled(P1[idx] / np.outer(SIGMA, SIGMA),
                            (Fm @ Pb[idx] @ Fm.T + np.diag(Qd)) / np.outer(SIGMA, SIGMA), 1e-14)
    # the cached transition gives the same numbers, on the first call and from the cache
    cache = {}
    for _ in range(2):
        xc, Pc = bias_predict(xb, Pb, dt, SIGMA, TAU, cache)
        np.testing.assert_array_equal(xc, x1)
        np.testing.assert_array_equal(Pc, P1)
    assert list(cache) == [dt]
    x, P = xb, Pb
    for _ in range(100):
        x, P = bias_predict(x, P, 60.0, SIGMA, TAU)  # 6000 s = 12 tau of the slowest component
    # after 12 tau, exp(-12)^2 ~ 4e-11 of the prior covariance remains (tolerance 1e-9) and
    # exp(-12) ~ 6e-6 of the prior mean (|x0| <= 4 sigma here: tolerance 1e-4 sigma)
    assert_close_scaled(P / np.outer(SIGMA, SIGMA), np.broadcast_to(np.eye(5), P.shape), 1e-9)
    assert not np.any(np.isnan(x))
    assert np.all(np.abs(x / SIGMA) <= 1e-4)
