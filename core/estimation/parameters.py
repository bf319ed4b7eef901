"""The filter settings of one estimation: what every strategy's filters take from the scenario
and the world, built once (``filter_settings``, called by the facade, ``core.api.estimate``)
and handed to each strategy's constructor (the associations and the bias estimators)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.filters.target_filter import switching_matrix
from core.geometry.roads import RoadTable, tabulate_roads
from core.kernels.bundles import MotionModel, NoiseModel
from core.models.bias_dynamics import bias_prior
from core.models.map_error import map_error_variances
from core.simulation import World


@dataclass(frozen=True, eq=False)
class FilterSettings:
    """The settings every strategy's filters share (``filter_settings`` builds them).

    The arrays are the ones the kernels take as they are: a strategy passes ``motion`` and
    ``noise`` straight to ``kernels.road_predict`` / ``static_predict``.
    """

    motion: MotionModel
    """The road IMM: the models' switching matrix Pi (2, 2) and acceleration PSDs q (2,)
    (m^2/s^3), quiet model first, then manoeuvre (``[tracker]``)."""
    meas_cov: np.ndarray
    """(3, 3) the reports' noise covariance diag(range m^2, azimuth rad^2, range rate (m/s)^2)."""
    bias_sigma: np.ndarray
    """(5,) the bias prior's 1-sigma per component (m, m, m, m, rad; ``bias_dynamics.bias_prior``)."""
    bias_tau_s: np.ndarray
    """(5,) the bias components' correlation times (s)."""
    map_var_m2: np.ndarray
    """(Tm,) each mover's road-map lateral variance (m^2; ``map_error.map_error_variances``)."""
    noise: NoiseModel
    """(meas_cov, bias_sigma^2, map_var_m2): the kernels add the bias prior's share to R only in
    the problems flagged to inflate it (bias_comp) and the map's share on roads with one."""
    fiducial_gate: float
    """The chi-square (2 dof) gate of a fiducial's innovation in the bias update (inf: none)."""
    road_table: RoadTable
    """The movers' roads, tabulated (``road_table``)."""
    initial_speed_sigma_mps: float
    """A new road track's prior 1-sigma of its speed along the road (m/s)."""
    survey_cov_m2: np.ndarray
    """(2, 2) a surveyed location's covariance in (east, north) (m^2)."""
    coast: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """The road tracks' coasting noise (``filters.target_filter.coast_psd``): the ramps' rate
    (1/s), acceleration (m/s^2) and duration (s) (``tracker.coast_*``; a 0: off), and the time
    after a track's last report from which a step takes it, the longest revisit of one sensor
    plus the ramps' duration (s; ``coast_after_s``)."""


def filter_settings(scn, world: World) -> FilterSettings:
    """The filter settings of a scenario and its world (see ``FilterSettings``)."""
    trk, noise = scn.tracker, scn.noise
    sigma_b, tau_b = bias_prior(scn.bias)
    sig_noise = np.array([noise.range_sigma_m, noise.azimuth_sigma_rad, noise.range_rate_sigma_mps])
    meas_cov = np.diag(sig_noise**2)
    map_var = map_error_variances(scn)
    return FilterSettings(
        motion=MotionModel(switching_matrix(trk.quiet_to_manoeuvre_prob, trk.manoeuvre_to_quiet_prob),
                           np.array([trk.quiet_q_m2ps3, trk.manoeuvre_q_m2ps3])),
        meas_cov=meas_cov, bias_sigma=sigma_b, bias_tau_s=tau_b, map_var_m2=map_var,
        noise=NoiseModel(meas_cov, sigma_b**2, map_var), fiducial_gate=fiducial_gate(trk.fiducial_gate_probability),
        road_table=road_table(world), initial_speed_sigma_mps=trk.initial_speed_sigma_mps,
        survey_cov_m2=np.eye(2) * scn.fiducials.survey_sigma_m**2,
        coast=(trk.coast_ramp_rate_per_s, trk.coast_accel_mps2, trk.coast_ramp_s, coast_after_s(scn)))


def coast_after_s(scn) -> float:
    """How long after a road track's last report its steps start to take the coasting noise
    (s; ``filters.target_filter.coast_psd``'s after_s): the longest revisit of one sensor plus
    the ramps' mean duration (``tracker.coast_ramp_s``; 3 + 7.3 s on the paper file). Up to a
    revisit a track may just be in the other sensor's turn or below its MDV; a ramp that starts
    in a shorter gap is still running when the reports return, and the IMM's manoeuvre model
    answers it as it answers any ramp with reports. The noise covers what the IMM cannot: a
    whole speed change unseen. Measured (`gmti-bias reproduce --runs 30 --seed 1 --scenario
    scenarios/paper_eds1_clutter.toml`, Pd 0.9, gaps up to 15 s): from the revisit alone (3 s)
    the all-movers RMS HTLE rose no_bias 2.10 -> 2.33 m, surveyed 2.34 -> 2.59 m (the returning
    reports follow the added speed variance), with it 2.11 and 2.35 m; on the dense grid
    (`python -m core.commands.bench dense`) the ratio x1.58 and x1.59 alike."""
    return max((s.revisit_s for s in scn.sensors), default=0.0) + scn.tracker.coast_ramp_s


def fiducial_gate(probability: float) -> float:
    """The chi-square (2 dof) gate of a fiducial's innovation in the bias update (inf: none)."""
    return np.inf if probability >= 1.0 else float(-2.0 * np.log1p(-probability))


def road_table(world: World) -> RoadTable:
    """The road table of a world's moving targets (built once per world)."""
    return world.derived("road_table", lambda: tabulate_roads(world.paths, world.frame))
