"""Tests for core.io.measurements: (range, azimuth, range rate) recomputed from 4607 reports.

Where the expected values come from: the project's own measurement function
``core.models.measurement.measure`` (zero bias) on a simulated geometry -- a sensor at 8-10 km
moving with a known ENU velocity and ground targets moving on the ground (50-150 km). The
4607 fields are filled as the standard defines them (D32.7 the target's own velocity along the
line of sight, positive away from the sensor; D15/D16/D17 the sensor's ground track, ground speed
and vertical velocity; heights above the WGS-84 ellipsoid), so the two must agree to float64
rounding; through the writer and the reader they agree to within the format's quantisation.
"""
from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from core.geometry import geodesy
from core.geometry.ground_frame import GroundFrame
from core.geometry.terrain import synthetic_terrain
from core.io import Dwells, JobDefinition, Mission, Platform, PlatformLocations, Reports, decode_4607
from core.io.measurements import geolocate_reports, platform_measurements
from core.io.stanag4607_writer import encode_4607
from core.models import measurement

DAY = dt.date(2026, 4, 29)
DAY_S = (DAY - dt.date(1970, 1, 1)).days * 86400.0
LAT0, LON0 = np.radians(35.6), np.radians(-117.6)


def simulated_geometry(rng, n_dwells=6, per_dwell=5):
    """Sensor states (K,) and target states (N,) in ECEF, with the dwell of each target."""
    sensor_lla = np.stack([LAT0 - np.radians(0.8) + rng.normal(0, 1e-3, n_dwells),
                           LON0 + rng.uniform(-0.01, 0.01, n_dwells), rng.uniform(8000, 10000, n_dwells)], axis=-1)
    sensor_v_enu = np.stack([rng.uniform(-200, 200, n_dwells), rng.uniform(-200, 200, n_dwells),
                             rng.uniform(-3, 3, n_dwells)], axis=-1)
    dwell = np.repeat(np.arange(n_dwells), per_dwell)
    N = dwell.size
    target_lla = np.stack([LAT0 + rng.uniform(-0.2, 0.2, N) * np.pi / 180,
                           LON0 + rng.uniform(-0.6, 0.6, N) * np.pi / 180, rng.uniform(300, 1500, N)], axis=-1)
    target_v_enu = np.stack([rng.uniform(-25, 25, N), rng.uniform(-25, 25, N), np.zeros(N)], axis=-1)
    X_s = geodesy.lla2ecef(sensor_lla)
    V_s = geodesy.enu2ecefv(sensor_v_enu, sensor_lla[:, 0], sensor_lla[:, 1])
    X_t = geodesy.lla2ecef(target_lla)
    V_t = geodesy.enu2ecefv(target_v_enu, target_lla[:, 0], target_lla[:, 1])
    return sensor_lla, sensor_v_enu, X_s, V_s, dwell, target_lla, X_t, V_t


def platform_from_geometry(rng, sigma_slant_m=None, n_dwells=6, per_dwell=5):
    sensor_lla, v_enu, X_s, V_s, dwell, target_lla, X_t, V_t = simulated_geometry(rng, n_dwells, per_dwell)
    los = X_t - X_s[dwell]
    los /= np.linalg.norm(los, axis=-1, keepdims=True)
    radial_mps = np.einsum("ni,ni->n", los, V_t)  # D32.7: the target's own motion, away from the sensor
    K, N = len(sensor_lla), len(dwell)
    dwells = Dwells.build(
        K, time_s=DAY_S + 30_000.0 + 10.0 * np.arange(K), job_id=5, mission_id=1, revisit_index=0,
        dwell_index=np.arange(K), last_dwell=False, sensor_lat_rad=sensor_lla[:, 0], sensor_lon_rad=sensor_lla[:, 1],
        sensor_height_m=sensor_lla[:, 2], sigma_sensor_along_track_m=3.0, sigma_sensor_cross_track_m=3.0,
        sigma_sensor_altitude_m=5.0, sensor_track_rad=np.arctan2(v_enu[:, 0], v_enu[:, 1]) % (2 * np.pi),
        sensor_speed_mps=np.hypot(v_enu[:, 0], v_enu[:, 1]), sensor_vertical_velocity_mps=v_enu[:, 2],
        n_reports=np.bincount(dwell, minlength=K),
    )
    slant = rng.uniform(5, 20, N) if sigma_slant_m is None else sigma_slant_m
    reports = Reports.build(
        N, dwell=dwell, lat_rad=target_lla[:, 0], lon_rad=target_lla[:, 1], height_m=target_lla[:, 2],
        radial_velocity_mps=radial_mps, sigma_slant_range_m=slant, sigma_cross_range_m=rng.uniform(20, 200, N),
        sigma_height_m=5.0, sigma_radial_velocity_mps=rng.uniform(0.5, 2.0, N), truth_tag_application=1,
        truth_tag_entity=np.arange(N),
    )
    job = JobDefinition(5, 5, "SIM", 0, 1, (0.6, 0.6, 0.63, 0.63), (-2.06, -2.04, -2.04, -2.06), 1, 10.0,
                        3.0, 3.0, 5.0, np.nan, np.nan, 12.5, 1.5e-3, 0.75, np.nan, np.nan, np.nan, 1, 1)
    platform = Platform("SIM", (Mission("M", "F", 0, "C", DAY),), {5: job}, dwells, reports, PlatformLocations.empty())
    return platform, (X_s, V_s, dwell, X_t, V_t)


def model_z(X_s, V_s, dwell, X_t, V_t):
    """The project's measurement function with zero bias, at the reported sensor positions."""
    lla_s = geodesy.ecef2lla(X_s)
    R_s = geodesy.R_enu_ecef(lla_s[:, 0], lla_s[:, 1])
    return measurement.measure(X_t, V_t, X_s[dwell], R_s[dwell], V_s[dwell], np.zeros(5))


def test_measurements_match_the_project_measurement_function():
    platform, geometry = platform_from_geometry(np.random.default_rng(11))
    got = platform_measurements(platform)
    want = model_z(*geometry)
    assert np.all(np.isfinite(got.z))
    assert np.max(np.abs(got.z[:, 0] - want[:, 0])) < 1e-6  # m
    assert np.max(np.abs(np.angle(np.exp(1j * (got.z[:, 1] - want[:, 1]))))) < 1e-11  # rad
    assert np.max(np.abs(got.z[:, 2] - want[:, 2])) < 1e-9  # m/s
    assert np.all((got.z[:, 1] >= -np.pi) & (got.z[:, 1] < np.pi))
    assert 50e3 < got.z[:, 0].min() and got.z[:, 0].max() < 150e3
    np.testing.assert_array_equal(got.truth_entity, platform.reports.truth_tag_entity)
    np.testing.assert_allclose(got.sensor_ecef, geometry[0], atol=1e-6)
    np.testing.assert_allclose(got.sensor_vel_ecef, geometry[1], atol=1e-9)


def test_sigmas_per_report_then_the_job_nominal():
    rng = np.random.default_rng(12)
    slant = rng.uniform(5, 20, 30)
    slant[::3] = np.nan  # not sent for these reports -> the job definition's J21
    platform, _ = platform_from_geometry(rng, sigma_slant_m=slant)
    got = platform_measurements(platform)
    r = platform.reports
    np.testing.assert_array_equal(got.sigma[:, 0], np.where(np.isnan(slant), 12.5, slant))
    np.testing.assert_allclose(got.sigma[:, 1], r.sigma_cross_range_m / got.z[:, 0], rtol=1e-15)
    np.testing.assert_array_equal(got.sigma[:, 2], r.sigma_radial_velocity_mps)
    jobless = Platform("X", platform.missions, {}, platform.dwells, Reports.from_table(_without_sigmas(r)),
                       platform.locations)
    assert np.all(np.isnan(platform_measurements(jobless).sigma))


def _without_sigmas(reports):
    table = reports.to_table()
    for name in ("sigma_slant_range_m", "sigma_cross_range_m", "sigma_radial_velocity_mps"):
        table[name] = np.nan
    return table


def test_measurements_after_write_and_read_within_the_quantisation():
    """Measured (seed 13, 240 reports at 50-150 km, depression up to 8.4 deg): range error
    0.058 m, azimuth 1.1e-7 rad, range rate 0.012 m/s. The bounds are the LSB sums: the 1 m height
    step and the 1 cm sensor altitude step seen along the line of sight (times sin of the
    depression), the SA32/BA32 half-steps (at most 5.2 mm on the ground) at both ends, and for the range
    rate D32.7's 1 cm/s, D17's 0.1 m/s vertical-velocity step times sin of the depression, D15's
    0.0055 deg track step times the sensor speed and D16's 1 mm/s."""
    platform, geometry = platform_from_geometry(np.random.default_rng(13), n_dwells=24, per_dwell=10)
    back = decode_4607(encode_4607([platform])).platforms["SIM"]
    z0 = platform_measurements(platform).z
    z1 = platform_measurements(back).z
    dz = np.abs(z1 - z0)
    dz[:, 1] = np.abs(np.angle(np.exp(1j * (z1[:, 1] - z0[:, 1]))))
    X_s, _, dwell, X_t, _ = geometry
    lla_s = geodesy.ecef2lla(X_s)
    d = np.einsum("nij,nj->ni", geodesy.R_enu_ecef(lla_s[:, 0], lla_s[:, 1])[dwell], X_t - X_s[dwell])
    sin_dep = np.max(np.abs(d[:, 2]) / np.linalg.norm(d, axis=-1))
    speed = np.max(platform.dwells.sensor_speed_mps)
    horizontal_step_m = 6.4e6 * np.hypot(np.pi / 2**33, np.pi / 2**32)  # half SA32 and BA32 steps: 5.2 mm
    range_bound_m = (0.5 + 0.005) * sin_dep + 2 * horizontal_step_m
    azimuth_bound_rad = 2 * horizontal_step_m / np.min(np.hypot(d[:, 0], d[:, 1]))
    rate_bound_mps = 0.005 + 0.05 * sin_dep + speed * np.pi / 2**16 + 0.0005
    assert dz[:, 0].max() <= range_bound_m and dz[:, 1].max() <= azimuth_bound_rad
    assert dz[:, 2].max() <= rate_bound_mps
    assert dz[:, 0].max() > 0.2 * sin_dep  # the 1 m height step is seen: the test measures something


@pytest.mark.parametrize("missing", ["height_m", "sensor_speed_mps"])
def test_missing_geometry_gives_nan_not_a_guess(missing):
    platform, _ = platform_from_geometry(np.random.default_rng(14))
    if missing == "height_m":
        table = platform.reports.to_table()
        table["height_m"][0] = np.nan
        p = Platform("X", platform.missions, platform.jobs, platform.dwells, Reports.from_table(table),
                     platform.locations)
        z = platform_measurements(p).z
        assert np.all(np.isnan(z[0])) and np.all(np.isfinite(z[1:]))
    else:
        table = platform.dwells.to_table()
        table["sensor_speed_mps"][0] = np.nan
        p = Platform("X", platform.missions, platform.jobs, Dwells.from_table(table), platform.reports,
                     platform.locations)
        z = platform_measurements(p).z
        first = p.dwells.report_start[1]
        assert np.all(np.isnan(z[:first, 2])) and np.all(np.isfinite(z[:first, :2])) and np.all(np.isfinite(z[first:]))


def test_geolocated_measurements_come_back_from_the_reports():
    """The writer's side: biased simulated measurements located on the terrain from the reported
    sensor position (geolocate_reports), sent as 4607 reports and recomputed, give back z. Without
    quantisation to the inversion's convergence (measured: 2.7e-9 m, 2.5e-14 rad, 3.7e-12 m/s with 8
    lifts); through write/read (measured: 0.052 m, 4.6e-8 rad, 0.0093 m/s, the azimuth sigma 4.9e-7 rad)
    within bounds from the LSBs as in the test above (1 m heights, depression below 8 deg here;
    the 1 dm cross-range step over 90 km for the sigma)."""
    rng = np.random.default_rng(15)
    terrain = synthetic_terrain(LAT0, LON0, 18e3, 100.0, 700.0, 12, rng=np.random.default_rng(3),
                                geoid_undulation_m=-32.0)
    frame = GroundFrame(np.array([LAT0, LON0, 0.0]), terrain)
    K, per = 5, 8
    az = rng.uniform(0, 2 * np.pi, K)
    sensor_enu = np.stack([1e5 * np.cos(az), 1e5 * np.sin(az), rng.uniform(8e3, 12e3, K)], axis=-1)
    X_s = geodesy.enu2ecef(sensor_enu, np.array([LAT0, LON0, 0.0]))
    lla_s = geodesy.ecef2lla(X_s)
    R_s = geodesy.R_enu_ecef(lla_s[:, 0], lla_s[:, 1])
    v_enu = np.stack([rng.uniform(-200, 200, K), rng.uniform(-200, 200, K), np.zeros(K)], axis=-1)
    V_s = geodesy.enu2ecefv(v_enu, lla_s[:, 0], lla_s[:, 1])
    dwell = np.repeat(np.arange(K), per)
    X_t, _ = frame.ground(rng.uniform(-6e3, 6e3, (K * per, 2)))
    V_t = geodesy.enu2ecefv(np.stack([rng.uniform(-20, 20, K * per), rng.uniform(-20, 20, K * per),
                                      np.zeros(K * per)], -1), LAT0, LON0)
    bias = np.array([20.0, -15.0, 10.0, 25.0, 2e-3])
    z = measurement.measure(X_t, V_t, X_s[dwell], R_s[dwell], V_s[dwell], bias)
    sigma_az = np.full(K * per, 1.5e-3)
    g = geolocate_reports(z, sigma_az, X_s[dwell], V_s[dwell], R_s[dwell], frame)
    dwells = Dwells.build(K, time_s=DAY_S + 40_000.0 + np.arange(K), job_id=5, mission_id=1, revisit_index=0,
                          dwell_index=np.arange(K), last_dwell=False, sensor_lat_rad=lla_s[:, 0],
                          sensor_lon_rad=lla_s[:, 1], sensor_height_m=lla_s[:, 2], sigma_sensor_along_track_m=3.0,
                          sigma_sensor_cross_track_m=3.0, sigma_sensor_altitude_m=5.0,
                          sensor_track_rad=np.arctan2(v_enu[:, 0], v_enu[:, 1]) % (2 * np.pi),
                          sensor_speed_mps=np.hypot(v_enu[:, 0], v_enu[:, 1]), sensor_vertical_velocity_mps=0.0,
                          n_reports=np.full(K, per))
    reports = Reports.build(K * per, dwell=dwell, lat_rad=g.lat_rad, lon_rad=g.lon_rad, height_m=g.height_m,
                            radial_velocity_mps=g.radial_velocity_mps, sigma_slant_range_m=10.0,
                            sigma_cross_range_m=g.sigma_cross_range_m, sigma_height_m=5.0,
                            sigma_radial_velocity_mps=1.0, truth_tag_application=1, truth_tag_entity=np.arange(K * per))
    job = JobDefinition(5, 5, "SIM", 0, 1, (0.6, 0.6, 0.63, 0.63), (-2.06, -2.04, -2.04, -2.06), 1, 10.0,
                        3.0, 3.0, 5.0, np.nan, np.nan, 12.5, 1.5e-3, 0.75, np.nan, np.nan, np.nan, 1, 1)
    platform = Platform("GEO", (Mission("M", "F", 0, "C", DAY),), {5: job}, dwells, reports, PlatformLocations.empty())
    got = platform_measurements(platform)
    assert np.max(np.abs(got.z[:, 0] - z[:, 0])) < 1e-6
    assert np.max(np.abs(np.angle(np.exp(1j * (got.z[:, 1] - z[:, 1]))))) < 1e-10
    assert np.max(np.abs(got.z[:, 2] - z[:, 2])) < 1e-9
    np.testing.assert_allclose(got.sigma[:, 1], sigma_az, rtol=1e-12)
    back = platform_measurements(decode_4607(encode_4607([platform])).platforms["GEO"])
    assert np.max(np.abs(back.z[:, 0] - z[:, 0])) < 0.5 * np.sin(np.radians(8.0)) + 0.02
    assert np.max(np.abs(np.angle(np.exp(1j * (back.z[:, 1] - z[:, 1]))))) < 2 * 5.2e-3 / 9e4
    assert np.max(np.abs(back.z[:, 2] - z[:, 2])) < 0.005 + 200 * np.hypot(1, 1) * np.pi / 2**16 + 0.0005
    assert np.max(np.abs(back.sigma[:, 1] - sigma_az)) < 0.05 / 9e4 + 1e-9
