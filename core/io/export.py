"""One Monte-Carlo run of a simulated scenario as STANAG 4607 platforms, and its survey file.

``export_platforms(world, meas, scn)`` turns run 0 (or ``run``) into one :class:`Platform` per
sensor, for ``core.io.write_4607``; ``survey_toml(world, meas, scn)`` is the ``FILE.survey.toml``
that goes beside it (the static movers' surveyed positions as that run drew them), read back by
``core.io.mission.read_survey``.

What each platform holds
------------------------
* a mission segment (M1 the scenario's name, M2 ``seed N``, reference date
  ``EXPORT_REFERENCE_DATE``: the dwell times D6 are the scenario's seconds after its midnight);
* a job definition (J1 = sensor index + 1) with the scenario's nominal sigmas: J21-J23 the
  ``[noise]`` range, azimuth and range-rate sigmas, J16-J18 the platform bias sigma, J24 the MDV,
  J25 the detection probability, J15 the sensor's revisit interval, J5-J12 the terrain square;
* per dwell (``world.dwell_sensor == s``): the sensor's *reported* position D7-D9 (``world.sensor_lla``:
  the position the estimator uses; the platform-location bias is the difference between it and
  the truth, so a reader of the file sees what the estimator sees in the simulation), its
  uncertainty D12-D14 (the platform bias sigma), its ground track, ground speed and vertical
  velocity D15-D17 (``world.sensor_vel_ecef`` in the sensor's ENU frame);
* per detected report of that dwell (``meas.z_biased[k, run]`` where ``meas.detected``) and per
  false report (``meas.false_z``): the biased measurement located on the terrain from the reported
  sensor position with no bias correction (``measurements.geolocate_reports``: D32.2/D32.3, the
  height D32.6, D32.7 the radial velocity with the platform's motion removed), the sigmas D32.12
  (range), D32.13 (azimuth sigma times the range), D32.15 (range rate), and the truth tag D32.16 =
  1, D32.17 = target index + 1 (static movers first, then targets, as ``World`` orders them).

A truth tag is sent for every report of a dwell or for none (the dwell's existence mask is
shared by its reports), so false reports carry entity 0, which names no target.
"""
from __future__ import annotations

import datetime as dt

import numpy as np

from core.geometry import geodesy
from core.io.measurements import geolocate_reports
from core.io.stanag4607_types import Dwells, JobDefinition, Mission, Platform, PlatformLocations, Reports

__all__ = ["EXPORT_REFERENCE_DATE", "TRUTH_TAG_APPLICATION", "export_platforms", "platform_id_of", "survey_toml"]

EXPORT_REFERENCE_DATE = dt.date(2026, 1, 1)
"""M5-M7 of exported files: the simulation's t = 0 s is this day's midnight (UTC)."""
TRUTH_TAG_APPLICATION = 1
"""D32.16 of exported reports."""
_EPOCH = dt.date(1970, 1, 1)


def platform_id_of(names) -> tuple[str, ...]:
    """P8 platform IDs of the sensors: the sensor's name where it is ASCII, at most 10 characters
    and unique, else ``SENSOR<i>`` (1-based)."""
    out = []
    for i, name in enumerate(names):
        ok = name.isascii() and 0 < len(name) <= 10 and name.strip() == name and list(names).count(name) == 1
        out.append(name if ok else f"SENSOR{i + 1}")
    return tuple(out)


def export_platforms(world, meas, scn, run: int = 0, seed: int | None = None) -> list[Platform]:
    """One :class:`Platform` per sensor holding Monte-Carlo run ``run`` (module docstring)."""
    if not 0 <= run < meas.n_runs:
        raise ValueError(f"run {run}: the measurements hold runs 0 to {meas.n_runs - 1}")
    day_s = float((EXPORT_REFERENCE_DATE - _EPOCH).days) * 86400.0
    flight = "" if seed is None else f"seed {seed}"[:12]
    mission = Mission(scn.info.name[:12], flight, 0, "gmti-bias", EXPORT_REFERENCE_DATE)
    ids = platform_id_of(world.sensor_names)
    return [Platform(ids[s], (mission,), {s + 1: _job(scn, s)}, *_dwells_and_reports(world, meas, scn, run, s, day_s),
                     PlatformLocations.empty()) for s in range(world.n_sensors)]


def _job(scn, s: int) -> JobDefinition:
    """The job definition of sensor s: the scenario's nominal sigmas and the terrain square."""
    reg, half = scn.region, scn.terrain.extent_m / 2
    dlat = half / geodesy.meridian_radius_m(reg.center_lat_rad)
    dlon = half / (geodesy.prime_vertical_radius_m(reg.center_lat_rad) * np.cos(reg.center_lat_rad))
    lat0, lon0 = reg.center_lat_rad, reg.center_lon_rad
    sigma_p = scn.bias.platform_sigma_m
    return JobDefinition(
        job_id=s + 1, sensor_type=255, sensor_model="SIM", target_filtering=0, priority=1,
        bounding_lat_rad=(lat0 - dlat, lat0 - dlat, lat0 + dlat, lat0 + dlat),
        bounding_lon_rad=(lon0 - dlon, lon0 + dlon, lon0 + dlon, lon0 - dlon),
        radar_mode=0, revisit_interval_s=scn.sensors[s].revisit_s, sigma_sensor_along_track_m=sigma_p,
        sigma_sensor_cross_track_m=sigma_p, sigma_sensor_altitude_m=sigma_p, sigma_sensor_track_rad=np.nan,
        sigma_sensor_speed_mps=np.nan, sigma_slant_range_m=scn.noise.range_sigma_m,
        sigma_cross_range_rad=scn.noise.azimuth_sigma_rad, sigma_radial_velocity_mps=scn.noise.range_rate_sigma_mps,
        min_detectable_velocity_mps=scn.detection.mdv_mps, detection_probability=scn.detection.probability,
        false_alarm_density_db=np.nan, terrain_elevation_model=0, geoid_model=0,
    )


def _dwells_and_reports(world, meas, scn, run: int, s: int, day_s: float) -> tuple[Dwells, Reports]:
    """Sensor s's dwells and their reports (targets first, then false reports, per dwell)."""
    ks = np.flatnonzero(world.dwell_sensor == s)
    R_s, V_s = world.sensor_R_enu_ecef[ks], world.sensor_vel_ecef[ks]
    v_enu = np.einsum("kij,kj->ki", R_s, V_s)
    T, F = world.n_targets, meas.false_z.shape[2]
    z = np.concatenate([meas.z_biased[ks, run], meas.false_z[ks, run]], axis=1)  # (Ks, T + F, 3)
    present = np.concatenate([meas.detected[ks, run], meas.false_valid[ks, run]], axis=1)
    entity = np.concatenate([np.arange(1, T + 1), np.zeros(F, np.int64)])
    kk, jj = np.nonzero(present)  # row-major: dwell by dwell, targets before false reports
    g = geolocate_reports(z[kk, jj], np.full(kk.size, scn.noise.azimuth_sigma_rad), world.sensor_ecef[ks][kk],
                          V_s[kk], R_s[kk], world.frame)
    sigma_p = scn.bias.platform_sigma_m
    n = np.bincount(kk, minlength=ks.size)
    lla = world.sensor_lla[ks]
    dwells = Dwells.build(
        ks.size, time_s=day_s + world.dwell_t_s[ks], job_id=s + 1, mission_id=1,
        revisit_index=np.arange(ks.size) % 65536, dwell_index=0, last_dwell=True, sensor_lat_rad=lla[:, 0],
        sensor_lon_rad=lla[:, 1], sensor_height_m=lla[:, 2], sigma_sensor_along_track_m=sigma_p,
        sigma_sensor_cross_track_m=sigma_p, sigma_sensor_altitude_m=sigma_p,
        sensor_track_rad=np.mod(np.arctan2(v_enu[:, 0], v_enu[:, 1]), 2 * np.pi),
        sensor_speed_mps=np.hypot(v_enu[:, 0], v_enu[:, 1]), sensor_vertical_velocity_mps=v_enu[:, 2],
        center_lat_rad=scn.region.center_lat_rad, center_lon_rad=scn.region.center_lon_rad,
        range_half_extent_m=scn.terrain.extent_m / 2, n_reports=n,
    )
    first = np.concatenate([[0], np.cumsum(n)])[:-1]
    reports = Reports.build(
        kk.size, dwell=kk, report_index=np.arange(kk.size) - first[kk], lat_rad=g.lat_rad, lon_rad=g.lon_rad,
        height_m=g.height_m, radial_velocity_mps=g.radial_velocity_mps, sigma_slant_range_m=scn.noise.range_sigma_m,
        sigma_cross_range_m=g.sigma_cross_range_m, sigma_radial_velocity_mps=scn.noise.range_rate_sigma_mps,
        truth_tag_application=TRUTH_TAG_APPLICATION, truth_tag_entity=entity[jj],
    )
    return dwells, reports


def survey_toml(world, meas, scn, run: int = 0) -> str:
    """``FILE.survey.toml``: every static mover's surveyed position of run ``run``
    (``meas.survey_en_m``, region frame) on the terrain as latitude, longitude (degrees, exact
    float text) and ellipsoidal height, with the survey sigma, its name and its truth tag."""
    si = world.static_index
    _, lla = world.frame.ground(meas.survey_en_m[run, si])
    lines = [f"# Surveyed static movers of run {run} of scenario {scn.info.name!r} (gmti-bias export-4607):",
             "# lat/lon WGS-84 degrees, height_m above the ellipsoid, sigma_m per horizontal axis;",
             "# truth_tag the D32.17 entity of the point's reports in the .4607 file.", ""]
    for i, j in enumerate(si):
        lines += ["[[points]]", f"name = {_toml_string(world.target_names[j])}", f"truth_tag = {int(j) + 1}",
                  f"lat_deg = {float(np.degrees(lla[i, 0]))!r}", f"lon_deg = {float(np.degrees(lla[i, 1]))!r}",
                  f"height_m = {float(lla[i, 2])!r}", f"sigma_m = {float(scn.fiducials.survey_sigma_m)!r}", ""]
    return "\n".join(lines)


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
