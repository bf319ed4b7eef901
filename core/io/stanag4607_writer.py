"""STANAG 4607 writer: platforms (the types ``core.io.stanag4607`` reads) to valid packets.

``write_4607(path, platforms)`` writes, per platform, one packet with its mission segment and
its job definitions (P10 = 0, as the standard wants for a packet without radar data), then one
packet per dwell (P10 = the dwell's job ID) holding a dwell segment. Dwell packets of all
platforms are merged in time order. P1 is "30" (``stanag4607_fields.WRITTEN_VERSION_ID``).

What is written, and its quantisation (round to nearest; the field table of ``core.io.stanag4607``):

* mandatory D2-D9, D24-D27: sensor position at 2**-32 half-turns (SA32/BA32, <= 0.47 cm on the
  ground at the equator), altitude at 1 cm, time at 1 ms. A NaN dwell-area centre (D24/D25) is
  written as the mean of the dwell's report locations (the sensor position with no reports),
  NaN half extents (D26/D27) as 0.
* D12-D14 (sensor position sigmas, 1 cm) when all three are finite; D15-D17 (track BA16,
  0.0055 deg; ground speed 1 mm/s; vertical velocity 0.1 m/s, written 0 when NaN) when track and
  speed are finite; D18-D20 (track sigma in whole degrees, speed sigma 1 mm/s, vertical velocity
  sigma 1 cm/s, 0 when NaN) when the track and speed sigmas are finite.
* per report: D32.1 (the report's index in the dwell when not given), D32.2/D32.3 high-resolution
  location (SA32/BA32), D32.6 height (1 m) and D32.7/D32.8 radial velocity (1 cm/s; the wrap
  velocity 0 when NaN) when finite for every report of the dwell, D32.9 SNR, D32.10/D32.11, the
  sigma group D32.12-D32.15 (slant 1 cm, cross range 1 dm, height 1 m (0 when NaN), radial
  velocity 1 cm/s) when the slant, cross-range and radial-velocity sigmas are finite, and the
  truth tag D32.16/D32.17 when every report has an entity >= 0. Sigmas beyond their field
  saturate at its largest value; a value beyond its field (a height outside -1000..32767 m, a
  radial velocity beyond +-327.67 m/s) raises ``ValueError``.
"""
from __future__ import annotations

import os
import struct

import numpy as np

import core.io.stanag4607_fields as F
from core.io.stanag4607_types import JobDefinition, Mission, Platform

__all__ = ["write_4607", "encode_4607"]

_PACKET_HEADER = struct.Struct(">2sI2sB2sHB10sII")
_MISSION = struct.Struct(">12s12sB10sHBB")
_JOB = struct.Struct(">IB6sBB" + "iIiIiIiI" + "BHHHHBHHHHBBBBB")
_EPOCH_ORDINAL = 719163  # date(1970, 1, 1).toordinal()


def write_4607(path, platforms, *, exercise_indicator: int = 129, nationality: bytes = b"XN",
               classification: int = 5) -> int:
    """Write ``platforms`` (a sequence of :class:`Platform`) to ``path``; returns the bytes written.

    ``exercise_indicator`` is P7 (129: exercise, simulated data), ``nationality`` P3 and P5,
    ``classification`` P4 (5: unclassified).
    """
    data = encode_4607(platforms, exercise_indicator=exercise_indicator, nationality=nationality,
                       classification=classification)
    with open(os.fspath(path), "wb") as fh:
        fh.write(data)
    return len(data)


def encode_4607(platforms, *, exercise_indicator: int = 129, nationality: bytes = b"XN",
                classification: int = 5) -> bytes:
    """The bytes :func:`write_4607` writes."""
    head = (nationality, classification, nationality, 0, exercise_indicator)
    setup, dwell_packets = [], []
    for order, platform in enumerate(platforms):
        if not platform.missions:
            raise ValueError(f"platform {platform.platform_id!r}: needs a mission (its reference date)")
        pid = platform.platform_id.encode("ascii")
        if len(pid) > 10:
            raise ValueError(f"platform {platform.platform_id!r}: P8 platform ID is at most 10 characters")
        pid = pid.ljust(10)
        mission = platform.missions[0]
        mission_ids = platform.dwells.mission_id
        mission_id = int(mission_ids[0]) if len(mission_ids) and mission_ids[0] >= 0 else 1
        body = _segment(F.MISSION_SEGMENT, _mission_payload(mission))
        for job in platform.jobs.values():
            body += _segment(F.JOB_DEFINITION_SEGMENT, _job_payload(job))
        setup.append(_packet(head, pid, mission_id, 0, body))
        day_s = float(mission.reference_date.toordinal() - _EPOCH_ORDINAL) * 86400.0
        start = platform.dwells.report_start
        for k in range(len(platform.dwells)):
            job_id = int(platform.dwells.job_id[k])
            if job_id not in platform.jobs or job_id == 0:
                raise ValueError(f"platform {platform.platform_id!r}, dwell {k}: job_id = {job_id}: needs a nonzero "
                                 "job ID with a job definition in platform.jobs")
            payload = _dwell_payload(platform, k, slice(int(start[k]), int(start[k + 1])), day_s)
            mid = int(platform.dwells.mission_id[k])
            packet = _packet(head, pid, mid if mid >= 0 else mission_id, job_id, _segment(F.DWELL_SEGMENT, payload))
            dwell_packets.append((float(platform.dwells.time_s[k]), order, k, packet))
    dwell_packets.sort(key=lambda item: item[:3])
    return b"".join(setup) + b"".join(item[3] for item in dwell_packets)


def _packet(head: tuple, platform_id: bytes, mission_id: int, job_id: int, body: bytes) -> bytes:
    nat, cls, system, codes, exercise = head
    size = F.PACKET_HEADER_BYTES + len(body)
    return _PACKET_HEADER.pack(F.WRITTEN_VERSION_ID, size, nat, cls, system, codes, exercise, platform_id,
                               mission_id, job_id) + body


def _segment(seg_type: int, payload: bytes) -> bytes:
    return struct.pack(">BI", seg_type, F.SEGMENT_HEADER_BYTES + len(payload)) + payload


def _chars(text: str, width: int) -> bytes:
    return text.encode("ascii", errors="replace")[:width].ljust(width)


def _mission_payload(m: Mission) -> bytes:
    d = m.reference_date
    return _MISSION.pack(_chars(m.mission_plan, 12), _chars(m.flight_plan, 12), m.platform_type,
                         _chars(m.platform_configuration, 10), d.year, d.month, d.day)


def _sentinel(value: float, scale: float, sentinel: int) -> int:
    """round(value / scale), saturated below the field's 'no statement' sentinel; the sentinel for NaN."""
    if not np.isfinite(value):
        return sentinel
    return int(min(max(round(value / scale), 0), sentinel - 1))


def _lat_raw(lat_rad) -> np.ndarray:
    return np.clip(np.rint(np.asarray(lat_rad) / F.SA32_RAD), -2**31, 2**31 - 1).astype(np.int64)


def _lon_raw(lon_rad) -> np.ndarray:
    return np.mod(np.rint(np.asarray(lon_rad) / F.BA32_RAD).astype(np.int64), 2**32)


def _job_payload(j: JobDefinition) -> bytes:
    lat = _lat_raw(j.bounding_lat_rad)
    lon = _lon_raw(j.bounding_lon_rad)
    area = [int(v) for pair in zip(lat, lon, strict=True) for v in pair]
    cross = 0x8000 if not np.isfinite(j.sigma_cross_range_rad) else \
        int(min(max(round(j.sigma_cross_range_rad / F.BA16_RAD), 0), 0x7FFF))
    return _JOB.pack(
        j.job_id, j.sensor_type, _chars(j.sensor_model, 6), j.target_filtering, j.priority, *area,
        j.radar_mode, int(min(max(round(j.revisit_interval_s * 10), 0), 0xFFFF)),
        _sentinel(j.sigma_sensor_along_track_m, 0.1, 0xFFFF), _sentinel(j.sigma_sensor_cross_track_m, 0.1, 0xFFFF),
        _sentinel(j.sigma_sensor_altitude_m, 0.1, 0xFFFF), _sentinel(j.sigma_sensor_track_rad, F.DEG_RAD, 0xFF),
        _sentinel(j.sigma_sensor_speed_mps, 1e-3, 0xFFFF), _sentinel(j.sigma_slant_range_m, 0.01, 0xFFFF),
        cross, _sentinel(j.sigma_radial_velocity_mps, 0.01, 0xFFFF),
        _sentinel(j.min_detectable_velocity_mps, 0.1, 0xFF), _sentinel(j.detection_probability, 0.01, 0xFF),
        _sentinel(j.false_alarm_density_db, 1.0, 0xFF), j.terrain_elevation_model, j.geoid_model,
    )


def _ints(values, scale: float, lo: int, hi: int, what: str, where: str, saturate: bool = False) -> np.ndarray:
    raw = np.rint(np.nan_to_num(np.asarray(values, dtype=float), nan=0.0) / scale)
    if saturate:
        return np.clip(raw, lo, hi).astype(np.int64)
    if raw.size and (raw.min() < lo or raw.max() > hi):
        bad = raw[(raw < lo) | (raw > hi)][0] * scale
        raise ValueError(f"{where}: {what} = {bad}: the field holds {lo * scale:g} to {hi * scale:g}")
    return raw.astype(np.int64)


def _dwell_payload(platform: Platform, k: int, rows: slice, day_s: float) -> bytes:
    """D1-D31 of dwell k and its reports (rows of platform.reports)."""
    d = platform.dwells.take(slice(k, k + 1))
    r = platform.reports.take(rows)
    where = f"platform {platform.platform_id!r}, dwell {k}"
    n = len(r)
    fin = lambda a: bool(np.all(np.isfinite(a)))  # noqa: E731
    center_lat, center_lon = float(d.center_lat_rad[0]), float(d.center_lon_rad[0])
    if not (np.isfinite(center_lat) and np.isfinite(center_lon)):
        center_lat = float(np.mean(r.lat_rad)) if n else float(d.sensor_lat_rad[0])
        center_lon = float(np.angle(np.mean(np.exp(1j * r.lon_rad)))) if n else float(d.sensor_lon_rad[0])
    t_ms = _ints(d.time_s - day_s, 1e-3, 0, 2**32 - 1, "D6 dwell time (s after the reference midnight)", where)
    dv = {
        2: d.revisit_index.clip(0), 3: d.dwell_index.clip(0), 4: d.last_dwell.astype(int), 5: [n], 6: t_ms,
        7: _lat_raw(d.sensor_lat_rad), 8: _lon_raw(d.sensor_lon_rad),
        9: _ints(d.sensor_height_m, 0.01, -2**31, 2**31 - 1, "D9 sensor altitude", where),
        24: _lat_raw([center_lat]), 25: _lon_raw([center_lon]),
        26: _ints(np.nan_to_num(d.range_half_extent_m) / 1000.0, 1 / 128, 0, 0xFFFF, "D26", where, True),
        27: np.mod(_ints(np.nan_to_num(d.angle_half_extent_rad), F.BA16_RAD, 0, 0xFFFF, "D27", where, True), 2**16),
    }
    if fin([d.sigma_sensor_along_track_m, d.sigma_sensor_cross_track_m, d.sigma_sensor_altitude_m]):
        dv[12] = _ints(d.sigma_sensor_along_track_m, 0.01, 0, 2**32 - 1, "D12", where, True)
        dv[13] = _ints(d.sigma_sensor_cross_track_m, 0.01, 0, 2**32 - 1, "D13", where, True)
        dv[14] = _ints(d.sigma_sensor_altitude_m, 0.01, 0, 0xFFFF, "D14", where, True)
    if fin([d.sensor_track_rad, d.sensor_speed_mps]):
        dv[15] = np.mod(_ints(d.sensor_track_rad, F.BA16_RAD, -2**40, 2**40, "D15", where), 2**16)
        dv[16] = _ints(d.sensor_speed_mps, 1e-3, 0, 2**32 - 1, "D16 sensor speed", where)
        dv[17] = _ints(d.sensor_vertical_velocity_mps, 0.1, -128, 127, "D17 sensor vertical velocity", where)
    if fin([d.sigma_sensor_track_rad, d.sigma_sensor_speed_mps]):
        dv[18] = _ints(d.sigma_sensor_track_rad, F.DEG_RAD, 0, 0xFF, "D18", where, True)
        dv[19] = _ints(d.sigma_sensor_speed_mps, 1e-3, 0, 0xFFFF, "D19", where, True)
        dv[20] = _ints(d.sigma_sensor_vertical_velocity_mps, 0.01, 0, 0xFFFF, "D20", where, True)
    tv = _report_values(r, where, sensor_sigmas=12 in dv)
    mask = sum(F.dwell_bit(f) for f in dv) + sum(F.target_bit(f) for f in tv)
    d_dtype = F.record_dtype(tuple(sorted(dv)), F.DWELL_FIELDS, "d")
    t_dtype = F.record_dtype(tuple(sorted(tv)), F.TARGET_FIELDS, "t")
    head = np.zeros(1, d_dtype)
    for f, v in dv.items():
        head[f"d{f}"] = v
    body = np.zeros(n, t_dtype)
    for f, v in tv.items():
        body[f"t{f}"] = v
    return mask.to_bytes(8, "big") + head.tobytes() + body.tobytes()


def _report_values(r, where: str, sensor_sigmas: bool) -> dict:
    """Target report fields D32.n -> wire integers (n,) for the reports r of one dwell."""
    n = len(r)
    fin = lambda a: bool(n) and bool(np.all(np.isfinite(a)))  # noqa: E731
    index = np.where(r.report_index >= 0, r.report_index, np.arange(n))
    tv = {1: np.clip(index, 0, 0xFFFF), 2: _lat_raw(r.lat_rad), 3: _lon_raw(r.lon_rad)}
    if fin(r.height_m):
        tv[6] = _ints(r.height_m, 1.0, -1000, 32767, "D32.6 target height (m)", where)
    if fin(r.radial_velocity_mps):
        tv[7] = _ints(r.radial_velocity_mps, 0.01, -32768, 32767, "D32.7 radial velocity (m/s)", where)
        tv[8] = _ints(r.wrap_velocity_mps, 0.01, 0, 0xFFFF, "D32.8", where, True)
    if fin(r.snr_db):
        tv[9] = _ints(r.snr_db, 1.0, -128, 127, "D32.9", where, True)
    if n and bool(np.all(r.classification >= 0)):
        tv[10] = np.clip(r.classification, 0, 255)
        tv[11] = _ints(r.class_probability, 0.01, 0, 100, "D32.11", where, True)
    sigmas = [r.sigma_slant_range_m, r.sigma_cross_range_m, r.sigma_radial_velocity_mps]
    if fin(sigmas) and 6 in tv and 7 in tv:
        if not sensor_sigmas:
            raise ValueError(f"{where}: report sigmas D32.12-D32.15 need the sensor position sigmas D12-D14 "
                             "(sigma_sensor_*_m) in the same dwell")
        tv[12] = _ints(r.sigma_slant_range_m, 0.01, 0, 0xFFFF, "D32.12", where, True)
        tv[13] = _ints(r.sigma_cross_range_m, 0.1, 0, 0xFFFF, "D32.13", where, True)
        tv[14] = _ints(r.sigma_height_m, 1.0, 0, 0xFF, "D32.14", where, True)
        tv[15] = _ints(r.sigma_radial_velocity_mps, 0.01, 0, 5000, "D32.15", where, True)
    if n and bool(np.all(r.truth_tag_entity >= 0)):
        tv[16] = np.clip(r.truth_tag_application, 0, 255)
        tv[17] = np.clip(r.truth_tag_entity, 0, 2**32 - 1)
    if fin(r.rcs_dbsm):
        tv[18] = _ints(r.rcs_dbsm, 0.5, -128, 127, "D32.18", where, True)
    return tv
