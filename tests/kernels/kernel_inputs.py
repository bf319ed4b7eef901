"""Inputs shared by the kernel tests (test_kernels, test_threaded_steps): the measurement noise and
bias sigmas of the default scenario's sensors, and random SPD covariances."""
import numpy as np

R_MEAS = np.diag([6.0**2, 2e-3**2, 2.0**2])
"""Range (m), azimuth (rad) and range-rate (m/s) noise variances."""
SIG_B = np.array([2.5, 2.5, 2.5, 6.0, 2e-3])
"""Bias sigmas: platform e, n, u (m), range (m), azimuth (rad)."""


def spd(rng, shape, n, scale):
    """Random symmetric positive definite (shape + (n, n)) matrices, eigenvalues >= n * scale."""
    A = rng.standard_normal(shape + (n, n))
    return (A @ np.swapaxes(A, -1, -2) + n * np.eye(n)) * scale
