"""Tests for core.models.bias_dynamics (Ornstein-Uhlenbeck bias model, paper Sec. 3).

Where the expected numbers come from:
- ou_transition: filterpy.common.van_loan_discretization of the scalar Ito equation
  db = -b/tau dt + dbeta, E[dbeta^2] = q dt with q = 2 sigma^2 / tau (paper Eq. 8-10),
  i.e. F_c = [[-1/tau]], G = [[sqrt(q)]]; plus the closed-form stationarity F^2 s^2 + Q = s^2.
- sample_ou_paths: Monte Carlo against the stationary law, mean 0, variance sigma^2 and
  lag covariance sigma^2 exp(-|t_i - t_j| / tau).

Tolerances: van Loan 1e-12 relative (expm of a 2x2 matrix). Monte Carlo 5 standard errors of
the estimator, computed from the number of paths N: for the sample mean sigma / sqrt(N); for
the sample second moment E[b_i b_j] (zero mean known) with correlation rho,
sigma^2 sqrt((1 + rho^2) / N) (Isserlis: Var(XY) = 1 + rho^2 for unit normals).
"""

import numpy as np
import pytest
from filterpy.common import van_loan_discretization

from checks import assert_close
from core.models.bias_dynamics import BIAS_COMPONENTS, N_BIAS, ou_transition, sample_ou_paths

BATCH_SHAPES = [(), (3,), (2, 5)]
# paper EDS1-like parameters: platform 2.5 m / 120 s, range 6 m / 500 s, azimuth 2 mrad / 300 s
TAU = np.array([120.0, 120.0, 120.0, 500.0, 300.0])
SIGMA = np.array([2.5, 2.5, 2.5, 6.0, 2e-3])


def test_component_names():
    assert N_BIAS == 5 and len(BIAS_COMPONENTS) == 5


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_ou_transition_against_van_loan(shape):
    """F = exp(-dt/tau), Q = sigma^2 (1 - exp(-2 dt/tau)) equal van Loan's discretisation
    with q = 2 sigma^2 / tau (paper Eq. 10), to 1e-12 relative."""
    rng = np.random.default_rng(1)
    dt = rng.uniform(0.0, 400.0, shape)
    F, Q = ou_transition(dt, TAU, SIGMA)
    assert F.shape == shape + (N_BIAS,) and Q.shape == shape + (N_BIAS,)
    for idx in np.ndindex(*shape):
        for c in range(N_BIAS):
            q = 2.0 * SIGMA[c] ** 2 / TAU[c]
            Phi, Qd = van_loan_discretization(np.array([[-1.0 / TAU[c]]]), np.array([[np.sqrt(q)]]), dt[idx])
            assert_close(F[idx + (c,)], Phi[0, 0], rtol=1e-12)
            assert_close(Q[idx + (c,)], Qd[0, 0], rtol=1e-12, atol=1e-14 * SIGMA[c] ** 2)
    # closed form: the stationary variance is kept whatever the step
    assert_close(F**2 * SIGMA**2 + Q, np.broadcast_to(SIGMA**2, F.shape), rtol=1e-13)


def test_ou_transition_zero_sigma_and_zero_step():
    """sigma = 0 -> Q = 0 exactly, F = exp(-dt/tau); dt = 0 -> F = 1, Q = 0 exactly."""
    sigma = SIGMA.copy()
    sigma[[2, 4]] = 0.0
    dt = np.array([0.0, 1.0, 250.0])
    F, Q = ou_transition(dt, TAU, sigma)
    assert not np.any(np.isnan(F)) and not np.any(np.isnan(Q))
    assert np.all(Q[:, [2, 4]] == 0.0)
    assert_close(F, np.exp(-dt[:, None] / TAU), rtol=1e-15)
    assert np.all(F[0] == 1.0) and np.all(Q[0] == 0.0)
    # a small step: Q ~ q dt = 2 sigma^2 dt / tau (first order; expm1 keeps it accurate)
    Fs, Qs = ou_transition(1e-9, TAU, SIGMA)
    assert_close(Qs, 2.0 * SIGMA**2 * 1e-9 / TAU, rtol=1e-8)


@pytest.mark.parametrize("leading", [(20000,), (100, 200)])
def test_sample_ou_paths_stationary_moments(leading):
    """Monte Carlo (N = 20000 paths): mean 0, variance sigma^2, lag covariance
    sigma^2 exp(-|dt|/tau) at every pair of irregular sample times; 5 standard errors."""
    times = np.array([0.0, 7.0, 30.0, 95.0, 180.0, 400.0])
    sigma = SIGMA.copy()
    sigma[2] = 0.0  # "no such bias": stays exactly zero
    paths = sample_ou_paths(times, TAU, sigma, np.random.default_rng(2024), leading_shape=leading)
    assert paths.shape == (times.size,) + leading + (N_BIAS,)
    assert not np.any(np.isnan(paths))
    assert np.all(paths[..., 2] == 0.0)
    b = paths.reshape(times.size, -1, N_BIAS)  # (K, N, n)
    N = b.shape[1]
    live = sigma > 0
    # mean
    mean = b.mean(axis=1)
    assert np.all(np.abs(mean[:, live]) <= 5.0 * sigma[live] / np.sqrt(N))
    # second moments E[b(t_i) b(t_j)] for every pair (i, j), per component
    M = np.einsum("inc,jnc->ijc", b, b) / N
    rho = np.exp(-np.abs(times[:, None, None] - times[None, :, None]) / TAU)
    expected = sigma**2 * rho
    tol = 5.0 * sigma**2 * np.sqrt((1.0 + rho**2) / N)
    err = np.abs(M - expected)
    assert np.all(err[..., live] <= tol[..., live]), np.max(err[..., live] / tol[..., live])


def test_sample_ou_paths_reproducible():
    """Same seed -> identical paths; another seed -> different paths."""
    times = np.linspace(0.0, 60.0, 7)
    a = sample_ou_paths(times, TAU, SIGMA, np.random.default_rng(5), leading_shape=(3, 2))
    b = sample_ou_paths(times, TAU, SIGMA, np.random.default_rng(5), leading_shape=(3, 2))
    c = sample_ou_paths(times, TAU, SIGMA, np.random.default_rng(6), leading_shape=(3, 2))
    assert not np.any(np.isnan(a))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_sample_ou_paths_follow_the_transition():
    """Each step is b_k = F b_{k-1} + sqrt(Q) w: the one-step residual divided by sqrt(Q)
    is standard normal (Monte Carlo over 20000 paths; mean within 5/sqrt(N), variance within
    5 sqrt(2/N) relative), and uncorrelated with b_{k-1}."""
    times = np.array([0.0, 3.0, 50.0])
    N = 20000
    paths = sample_ou_paths(times, TAU, SIGMA, np.random.default_rng(8), leading_shape=(N,))
    F, Q = ou_transition(np.diff(times), TAU, SIGMA)
    w = (paths[1:] - F[:, None] * paths[:-1]) / np.sqrt(Q)[:, None]
    assert not np.any(np.isnan(w))
    assert np.all(np.abs(w.mean(axis=1)) <= 5.0 / np.sqrt(N))
    assert np.all(np.abs(w.var(axis=1) - 1.0) <= 5.0 * np.sqrt(2.0 / N))
    corr = (w * paths[:-1] / SIGMA).mean(axis=1)
    assert np.all(np.abs(corr) <= 5.0 / np.sqrt(N))
