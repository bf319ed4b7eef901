"""Filter settings derived from a scenario, shared by the associations and the bias estimators."""
from __future__ import annotations

import numpy as np

from core.filters.target_filter import switching_matrix
from core.geometry.roads import RoadTable, tabulate_roads
from core.simulation import World, bias_sigmas


def bias_prior(bias) -> tuple[np.ndarray, np.ndarray]:
    """The bias filter's prior 1-sigma (5,) and correlation times (5,) from ``[bias]``.

    A bias switched off (sigma 0) keeps a tiny prior (1 um, 1 nrad) so that the bias
    covariance stays invertible for the information-form update. Lanes that estimate
    nothing carry this stationary prior as their bias covariance.
    """
    sigma_b, tau_b = bias_sigmas(bias)
    return np.maximum(sigma_b, np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-9])), np.maximum(tau_b, 1e-9)


def filter_parameters(scn) -> tuple:
    """(Pi, q, R_meas, sigma_b, tau_b) of a scenario: the IMM switching matrix (2, 2), the two
    models' PSDs (2,), the measurement covariance (3, 3) and the bias prior (``bias_prior``)."""
    trk = scn.tracker
    Pi = switching_matrix(trk.quiet_to_manoeuvre_prob, trk.manoeuvre_to_quiet_prob)
    q = np.array([trk.quiet_q_m2ps3, trk.manoeuvre_q_m2ps3])
    sig_noise = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    return (Pi, q, np.diag(sig_noise**2)) + bias_prior(scn.bias)


def fiducial_gate(probability: float) -> float:
    """The chi-square (2 dof) gate of a fiducial's innovation in the bias update (inf: none)."""
    return np.inf if probability >= 1.0 else float(-2.0 * np.log1p(-probability))


def road_table(world: World) -> RoadTable:
    """The road table of a world's moving targets (built once per world)."""
    return world.derived("road_table", lambda: tabulate_roads(world.paths, world.frame))
