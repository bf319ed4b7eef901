"""From decoded STANAG 4607 dwells to the measurement model's inputs: per report (range_m,
azimuth_rad, range_rate_mps) with sigmas, recomputed with the project's WGS-84 geometry.

A 4607 report is a geolocated point: the platform made it from its own measured range and
azimuth and its own position, so its biases are baked into the reported location. Recomputing
(r, theta, rdot) from the *reported* sensor position and the *reported* target position gives
back what ``core.models.measurement.measure`` models (with zero bias here, the biases being
what the estimator looks for):

    X_s = lla2ecef(D7, D8, D9)            sensor, heights above the WGS-84 ellipsoid
    X_t = lla2ecef(D32.2, D32.3, D32.6)    reported target
    d   = R_enu_ecef(D7, D8) (X_t - X_s)   target in the sensor's ENU frame
    r = |d|,  theta = atan2(d_n, d_e)      azimuth counter-clockwise from east (paper Eq. 5, 7)
    V_s = (s sin(track), s cos(track), v_up)   sensor ENU velocity from D15, D16, D17
    rdot = D32.7 - (d / r) . V_s

D32.7 is the target's line-of-sight velocity "corrected for platform motion", positive away from
the sensor; the model's range rate is (d / r) . (V_t - V_s), so the sensor's own motion along the
line of sight is put back. The sensor velocity is the ground track and speed D15/D16 in the
sensor's ENU frame with the vertical D17; without D15/D16 the range rate is NaN.

Sigmas, per report where the dwell sends them, else the job definition's nominal ones (J21-J23),
else NaN (the caller's scenario ``[noise]`` then):

    sigma_range_m       = D32.12                 else J21
    sigma_azimuth_rad   = D32.13 / r             else J22 (already an angle)
    sigma_range_rate_mps = D32.15                else J23

The cross-range sigma D32.13 is a distance across the line of sight; it is turned into an angle
with the slant range r, as ``core.models.measurement.horizontal_map_from_measurement`` scales the
azimuth error by r, so a writer that sends r * sigma_theta gets sigma_theta back.

The writer's side, :func:`geolocate_reports`, is the inverse: measured (r, theta, rdot) located on
the terrain from the reported sensor position with no bias correction (as the platform did), and
D32.7 = rdot + (d / r) . V_s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.filters.kalman import wrap_angle
from core.geometry import geodesy
from core.io.stanag4607_types import Platform
from core.models.measurement import ground_from_measurement


@dataclass(frozen=True, eq=False)
class PlatformMeasurements:
    """(range, azimuth, range rate) of every report of one platform, with the geometry behind them.

    K dwells, N reports (in the order of ``platform.reports``).
    """

    dwell: np.ndarray
    """(N,) row of each report's dwell."""
    time_s: np.ndarray
    """(N,) the dwell time of each report (UTC s since 1970)."""
    z: np.ndarray
    """(N, 3) [range_m, azimuth_rad (wrapped to [-pi, pi)), range_rate_mps]."""
    sigma: np.ndarray
    """(N, 3) [sigma_range_m, sigma_azimuth_rad, sigma_range_rate_mps]; NaN where not given."""
    truth_entity: np.ndarray
    """(N,) D32.17 truth tag entity, -1 without one."""
    target_ecef: np.ndarray
    """(N, 3) reported target position, ECEF (m)."""
    sensor_ecef: np.ndarray
    """(K, 3) reported sensor position at each dwell, ECEF (m)."""
    sensor_vel_ecef: np.ndarray
    """(K, 3) sensor velocity from D15-D17, ECEF (m/s); NaN without D15/D16."""
    sensor_R_enu_ecef: np.ndarray
    """(K, 3, 3) R_enu_ecef at the reported sensor position."""


def sensor_state(platform: Platform):
    """Reported sensor position (K, 3), ECEF velocity (K, 3) and R_enu_ecef (K, 3, 3) at every dwell."""
    d = platform.dwells
    lla = np.stack([d.sensor_lat_rad, d.sensor_lon_rad, d.sensor_height_m], axis=-1)
    X_s = geodesy.lla2ecef(lla)
    R_s = geodesy.R_enu_ecef(d.sensor_lat_rad, d.sensor_lon_rad)
    v_up = np.nan_to_num(d.sensor_vertical_velocity_mps)
    v_enu = np.stack([d.sensor_speed_mps * np.sin(d.sensor_track_rad),
                      d.sensor_speed_mps * np.cos(d.sensor_track_rad), v_up], axis=-1)
    V_s = np.einsum("kji,kj->ki", R_s, v_enu)
    return X_s, V_s, R_s


def platform_measurements(platform: Platform) -> PlatformMeasurements:
    """Recompute (range_m, azimuth_rad, range_rate_mps) and their sigmas for every report.

    A report without a height D32.6 gets NaN measurements (its slant geometry is unknown).
    """
    X_s, V_s, R_s = sensor_state(platform)
    r = platform.reports
    k = r.dwell
    X_t = geodesy.lla2ecef(np.stack([r.lat_rad, r.lon_rad, r.height_m], axis=-1))
    d = np.einsum("nij,nj->ni", R_s[k], X_t - X_s[k])  # target in sensor ENU
    range_m = np.linalg.norm(d, axis=-1)
    azimuth_rad = wrap_angle(np.arctan2(d[:, 1], d[:, 0]))
    u = d / range_m[:, None]
    v_s_enu = np.einsum("nij,nj->ni", R_s[k], V_s[k])
    range_rate_mps = r.radial_velocity_mps - np.einsum("ni,ni->n", u, v_s_enu)
    sigma = np.stack([r.sigma_slant_range_m, r.sigma_cross_range_m / range_m, r.sigma_radial_velocity_mps], axis=-1)
    nominal = _nominal_sigmas(platform)[k]
    sigma = np.where(np.isfinite(sigma), sigma, nominal)
    return PlatformMeasurements(
        dwell=k, time_s=platform.dwells.time_s[k], z=np.stack([range_m, azimuth_rad, range_rate_mps], axis=-1),
        sigma=sigma, truth_entity=r.truth_tag_entity, target_ecef=X_t, sensor_ecef=X_s, sensor_vel_ecef=V_s,
        sensor_R_enu_ecef=R_s,
    )


@dataclass(frozen=True, eq=False)
class GeolocatedReports:
    """What a platform would send for measured reports: the inverse of :func:`platform_measurements`
    (shape (...) each, the leading shape of ``z``)."""

    lat_rad: np.ndarray
    lon_rad: np.ndarray
    height_m: np.ndarray
    """Above the WGS-84 ellipsoid: the terrain height where the report lands."""
    radial_velocity_mps: np.ndarray
    """D32.7: the range rate with the sensor's own motion along the line of sight removed."""
    sigma_cross_range_m: np.ndarray
    """D32.13: sigma_azimuth_rad times the slant range."""


def geolocate_reports(z, sigma_azimuth_rad, X_s, V_s, R_s, frame, iterations: int = 8) -> GeolocatedReports:
    """Locate measured (range, azimuth, range rate) on the terrain as the platform would, from its
    reported position and no bias correction: the 4607 report of a simulated measurement.

    z : (..., 3) [range_m, azimuth_rad, range_rate_mps]; sigma_azimuth_rad : (...);
    X_s, V_s : (..., 3) reported sensor position and velocity, ECEF; R_s : (..., 3, 3) its R_enu_ecef;
    frame : core.geometry.ground_frame.GroundFrame (the terrain the reports land on).

    The point is ``core.models.measurement.ground_from_measurement`` with zero bias (``iterations``
    lifts to the terrain), so :func:`platform_measurements` of the written report gives back z to
    the iteration's accuracy and the format's quantisation (tests/io/test_measurements.py).
    """
    z = np.asarray(z, dtype=float)
    en = ground_from_measurement(z, np.zeros(z.shape[:-1] + (5,)), X_s, R_s, frame, iterations=iterations)
    X_t, lla = frame.ground(en)
    d = np.einsum("...ij,...j->...i", np.asarray(R_s), X_t - X_s)
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)
    v_s_enu = np.einsum("...ij,...j->...i", np.asarray(R_s), np.asarray(V_s))
    radial = z[..., 2] + np.einsum("...i,...i->...", u, v_s_enu)
    return GeolocatedReports(lla[..., 0], wrap_angle(lla[..., 1]), lla[..., 2], radial,
                             np.asarray(sigma_azimuth_rad) * z[..., 0])


def _nominal_sigmas(platform: Platform) -> np.ndarray:
    """(K, 3) the job definition's nominal (J21, J22, J23) of each dwell's job; NaN without one."""
    jobs = platform.jobs
    out = np.full((len(platform.dwells), 3), np.nan)
    for i, job_id in enumerate(platform.dwells.job_id):
        job = jobs.get(int(job_id))
        if job is not None:
            out[i] = (job.sigma_slant_range_m, job.sigma_cross_range_rad, job.sigma_radial_velocity_mps)
    return out
