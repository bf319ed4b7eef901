"""Ornstein-Uhlenbeck (first-order Gauss-Markov) bias dynamics, paper Sec. 3.

Each bias component b of each sensor obeys the Ito equation (paper Eq. 8-10)

.. math::

    db = -\\frac{1}{\\tau} b\\,dt + d\\beta, \\qquad E[d\\beta^2] = q\\,dt,
    \\qquad \\sigma^2 = q\\tau/2 .

Its exact discretisation over a step ``dt`` is

.. math::

    b_{k+1} = F b_k + w_k, \\quad F = e^{-dt/\\tau}, \\quad
    Q = E[w_k^2] = \\sigma^2 (1 - e^{-2 dt/\\tau}),

so the stationary variance stays :math:`\\sigma^2` whatever the step. A component with
``sigma = 0`` is "no such bias": F = exp(-dt/tau), Q = 0, and it stays at zero.

The bias state of one sensor is ``(x_b, y_b, z_b, r_b, theta_b)``: platform location offset
in the sensor's ENU frame at its reported location (m), range offset (m), azimuth offset (rad).
"""
from __future__ import annotations

import numpy as np

BIAS_COMPONENTS = ("x_m", "y_m", "z_m", "range_m", "azimuth_rad")
"""Names of the bias state components, in state order."""
N_BIAS = len(BIAS_COMPONENTS)


def ou_transition(dt_s, tau_s, sigma):
    """Exact OU transition for a step.

    Parameters
    ----------
    dt_s : array_like, (...)
        Step length (s), >= 0.
    tau_s, sigma : array_like, (n,)
        Time constant (s, > 0) and stationary standard deviation of each component.

    Returns
    -------
    F, Q : ndarray, (..., n)
        Diagonals of the transition and the process-noise covariance.
    """
    dt_s = np.asarray(dt_s, dtype=float)[..., None]
    tau_s = np.asarray(tau_s, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    F = np.exp(-dt_s / tau_s)
    Q = sigma**2 * (-np.expm1(-2.0 * dt_s / tau_s))
    return F, Q


def sample_ou_paths(times_s, tau_s, sigma, rng, leading_shape=()):
    """Sample OU processes started from their stationary law.

    Parameters
    ----------
    times_s : array_like, (K,)
        Increasing sample times (s).
    tau_s, sigma : array_like, (n,)
        Per-component time constants (s) and stationary sigmas.
    rng : numpy.random.Generator
    leading_shape : tuple
        Independent copies, e.g. ``(runs, sensors)``.

    Returns
    -------
    ndarray, (K, *leading_shape, n)
    """
    times_s = np.asarray(times_s, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    n = sigma.shape[-1]
    out = np.empty((times_s.size, *leading_shape, n))
    b = rng.standard_normal((*leading_shape, n)) * sigma
    out[0] = b
    F, Q = ou_transition(np.diff(times_s), tau_s, sigma)
    w = rng.standard_normal((times_s.size - 1, *leading_shape, n))
    for k in range(1, times_s.size):  # loop over time only
        b = F[k - 1] * b + np.sqrt(Q[k - 1]) * w[k - 1]
        out[k] = b
    return out


def bias_sigmas(bias) -> tuple[np.ndarray, np.ndarray]:
    """The stationary sigma (5,) and time constant tau (5,) (s) of each component of a
    scenario's ``[bias]`` table, in state order: what the simulation draws the true biases from."""
    sigma = np.array([bias.platform_sigma_m] * 3 + [bias.range_sigma_m, bias.azimuth_sigma_rad])
    tau = np.array([bias.platform_tau_s] * 3 + [bias.range_tau_s, bias.azimuth_tau_s])
    return sigma, tau


def bias_prior(bias) -> tuple[np.ndarray, np.ndarray]:
    """The bias filters' prior 1-sigma (5,) and correlation times (5,) (s) from ``[bias]``.

    A bias switched off (sigma 0) keeps a tiny prior (1 um, 1 nrad) so that the bias
    covariance stays invertible for the information-form update. Lanes that estimate
    nothing carry this stationary prior as their bias covariance.
    """
    sigma_b, tau_b = bias_sigmas(bias)
    return np.maximum(sigma_b, np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-9])), np.maximum(tau_b, 1e-9)
