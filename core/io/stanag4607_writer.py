"""STANAG 4607 writer: platforms (the types ``core.io.stanag4607`` reads) to valid packets.

``write_4607(path, platforms)`` writes, per platform, one packet with its mission segment and
its job definitions (P10 = 0, as the standard wants for a packet without radar data), then one
packet per dwell (P10 = the dwell's job ID) holding a dwell segment. Dwell packets of all
platforms are merged in time order. P1 is "30" (``stanag4607_fields.WRITTEN_VERSION_ID``).

What is written, and its quantisation (round to nearest; the field table of ``core.io.stanag4607``):

* mandatory D2-D9, D24-D27: sensor position in SA32/BA32 steps (4.7 mm in latitude, 9.3 mm x
  cos(lat) in longitude: at most 5.2 mm off after rounding), altitude at 1 cm, time at 1 ms. A
  NaN dwell-area centre (D24/D25) is written as the mean of the dwell's report locations (the
  sensor position with no reports), NaN half extents (D26/D27) as 0.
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
        payloads = _dwell_payloads(platform, day_s)
        d = platform.dwells
        for k, payload in enumerate(payloads):
            job_id = int(d.job_id[k])
            if job_id not in platform.jobs or job_id == 0:
                raise ValueError(f"platform {platform.platform_id!r}, dwell {k}: job_id = {job_id}: needs a nonzero "
                                 "job ID with a job definition in platform.jobs")
            mid = int(d.mission_id[k])
            packet = _packet(head, pid, mid if mid >= 0 else mission_id, job_id, _segment(F.DWELL_SEGMENT, payload))
            dwell_packets.append((float(d.time_s[k]), order, k, packet))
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


def _ints(values, scale: float, lo: int, hi: int, what: str, where, saturate: bool = False) -> np.ndarray:
    """Wire integers round(values / scale) (NaN as 0): saturated to [lo, hi], or a ValueError naming
    ``where(i)`` (the dwell of element i) for a value outside."""
    raw = np.rint(np.nan_to_num(np.asarray(values, dtype=float), nan=0.0) / scale)
    if saturate:
        return np.clip(raw, lo, hi).astype(np.int64)
    out = (raw < lo) | (raw > hi)
    if out.any():
        i = int(np.argmax(out))
        raise ValueError(f"{where(i)}: {what} = {raw[i] * scale}: the field holds {lo * scale:g} to {hi * scale:g}")
    return raw.astype(np.int64)


def _all_finite_per_dwell(values: list, start: np.ndarray) -> np.ndarray:
    """(K,) True where a dwell has reports and every one of them has all ``values`` finite."""
    ok = np.ones(int(start[-1]), dtype=bool)
    for v in values:
        ok &= np.isfinite(v)
    bad = np.concatenate([[0], np.cumsum(~ok)])
    return (bad[start[1:]] == bad[start[:-1]]) & (start[1:] > start[:-1])


def _dwell_payloads(platform: Platform, day_s: float) -> list[bytes]:
    """D1-D32 bytes of every dwell of a platform: wire integers for all dwells and reports at once,
    then one structured array per group of dwells with the same fields."""
    d, r = platform.dwells, platform.reports
    K, start = len(d), d.report_start
    name = platform.platform_id
    if len(r) != start[-1] or not np.array_equal(r.dwell, np.repeat(np.arange(K), d.n_reports)):
        raise ValueError(f"platform {name!r}: reports.dwell must list each dwell's n_reports reports, in dwell order")
    dv, dpresent = _dwell_values(d, r, start, day_s, lambda k: f"platform {name!r}, dwell {k}")
    report_where = lambda i: f"platform {name!r}, dwell {int(r.dwell[i])}"  # noqa: E731
    tv, tpresent = _report_values(r, start, report_where, sensor_sigmas=dpresent[12])
    signature = np.stack([dpresent[f] for f in sorted(dpresent)] + [tpresent[f] for f in sorted(tpresent)], axis=-1)
    out: list[bytes] = [b""] * K
    for sig in np.unique(signature, axis=0):
        ks = np.flatnonzero(np.all(signature == sig, axis=-1))
        d_fields = tuple(f for f in sorted(dpresent) if dpresent[f][ks[0]])
        t_fields = tuple(f for f in sorted(tpresent) if tpresent[f][ks[0]])
        head = np.zeros(len(ks), F.record_dtype(d_fields, F.DWELL_FIELDS, "d"))
        for f in d_fields:
            head[f"d{f}"] = dv[f][ks]
        rows = np.concatenate([np.arange(start[k], start[k + 1]) for k in ks]).astype(np.int64)
        body = np.zeros(len(rows), F.record_dtype(t_fields, F.TARGET_FIELDS, "t"))
        for f in t_fields:
            body[f"t{f}"] = tv[f][rows]
        mask = (sum(F.dwell_bit(f) for f in d_fields) + sum(F.target_bit(f) for f in t_fields)).to_bytes(8, "big")
        head_bytes, body_bytes = head.tobytes(), body.tobytes()
        hw, tw = head.dtype.itemsize, body.dtype.itemsize
        at = 0
        for j, k in enumerate(ks):
            n = int(start[k + 1] - start[k])
            out[k] = mask + head_bytes[j * hw:(j + 1) * hw] + body_bytes[at * tw:(at + n) * tw]
            at += n
    return out


def _dwell_values(d, r, start: np.ndarray, day_s: float, where) -> tuple[dict, dict]:
    """Wire integers (K,) of D2-D27 and whether each dwell sends the field."""
    K = len(d)
    n = np.diff(start)
    fin = lambda *a: np.logical_and.reduce([np.isfinite(v) for v in a])  # noqa: E731
    center_lat, center_lon = d.center_lat_rad.copy(), d.center_lon_rad.copy()
    unset = ~(np.isfinite(center_lat) & np.isfinite(center_lon))
    if unset.any():  # the mean of the dwell's reports, or the sensor position without any
        has = n > 0
        count = np.maximum(n, 1)
        lat_mean = np.bincount(r.dwell, weights=r.lat_rad, minlength=K) / count
        lon_mean = np.arctan2(np.bincount(r.dwell, weights=np.sin(r.lon_rad), minlength=K),
                              np.bincount(r.dwell, weights=np.cos(r.lon_rad), minlength=K))
        center_lat[unset] = np.where(has, lat_mean, d.sensor_lat_rad)[unset]
        center_lon[unset] = np.where(has, lon_mean, d.sensor_lon_rad)[unset]
    dv = {
        2: d.revisit_index.clip(0), 3: d.dwell_index.clip(0), 4: d.last_dwell.astype(np.int64), 5: n,
        6: _ints(d.time_s - day_s, 1e-3, 0, 2**32 - 1, "D6 dwell time (s after the reference midnight)", where),
        7: _lat_raw(d.sensor_lat_rad), 8: _lon_raw(d.sensor_lon_rad),
        9: _ints(d.sensor_height_m, 0.01, -2**31, 2**31 - 1, "D9 sensor altitude", where),
        24: _lat_raw(center_lat), 25: _lon_raw(center_lon),
        26: _ints(d.range_half_extent_m / 1000.0, 1 / 128, 0, 0xFFFF, "D26", where, True),
        27: np.mod(_ints(d.angle_half_extent_rad, F.BA16_RAD, 0, 0xFFFF, "D27", where, True), 2**16),
        12: _ints(d.sigma_sensor_along_track_m, 0.01, 0, 2**32 - 1, "D12", where, True),
        13: _ints(d.sigma_sensor_cross_track_m, 0.01, 0, 2**32 - 1, "D13", where, True),
        14: _ints(d.sigma_sensor_altitude_m, 0.01, 0, 0xFFFF, "D14", where, True),
        15: np.mod(_ints(d.sensor_track_rad, F.BA16_RAD, -2**40, 2**40, "D15", where), 2**16),
        16: _ints(d.sensor_speed_mps, 1e-3, 0, 2**32 - 1, "D16 sensor speed", where),
        17: _ints(d.sensor_vertical_velocity_mps, 0.1, -128, 127, "D17 sensor vertical velocity", where),
        18: _ints(d.sigma_sensor_track_rad, F.DEG_RAD, 0, 0xFF, "D18", where, True),
        19: _ints(d.sigma_sensor_speed_mps, 1e-3, 0, 0xFFFF, "D19", where, True),
        20: _ints(d.sigma_sensor_vertical_velocity_mps, 0.01, 0, 0xFFFF, "D20", where, True),
    }
    present = {f: np.ones(K, dtype=bool) for f in (2, 3, 4, 5, 6, 7, 8, 9, 24, 25, 26, 27)}
    sigmas = fin(d.sigma_sensor_along_track_m, d.sigma_sensor_cross_track_m, d.sigma_sensor_altitude_m)
    velocity = fin(d.sensor_track_rad, d.sensor_speed_mps)
    velocity_sigmas = fin(d.sigma_sensor_track_rad, d.sigma_sensor_speed_mps)
    present.update({12: sigmas, 13: sigmas, 14: sigmas, 15: velocity, 16: velocity, 17: velocity,
                    18: velocity_sigmas, 19: velocity_sigmas, 20: velocity_sigmas})
    return dv, present


def _report_values(r, start: np.ndarray, where, sensor_sigmas: np.ndarray) -> tuple[dict, dict]:
    """Wire integers (N,) of D32.n and, per dwell (K,), whether it sends the field."""
    N, K = len(r), len(start) - 1
    per_dwell = lambda *a: _all_finite_per_dwell(list(a), start)  # noqa: E731
    has = np.diff(start) > 0
    first = np.concatenate([[0], np.cumsum(np.diff(start))])[:-1]
    index = np.where(r.report_index >= 0, r.report_index, np.arange(N) - np.repeat(first, np.diff(start)))
    tv = {1: np.clip(index, 0, 0xFFFF), 2: _lat_raw(r.lat_rad), 3: _lon_raw(r.lon_rad)}
    present = {1: np.ones(K, bool), 2: np.ones(K, bool), 3: np.ones(K, bool)}
    height, radial = per_dwell(r.height_m), per_dwell(r.radial_velocity_mps)
    present.update({6: height, 7: radial, 8: radial, 9: per_dwell(r.snr_db)})
    in_sent = lambda ok: np.repeat(ok, np.diff(start))  # noqa: E731  reports of the dwells that send a field
    tv[6] = _ints(np.where(in_sent(height), r.height_m, 0.0), 1.0, -1000, 32767, "D32.6 target height (m)", where)
    tv[7] = _ints(np.where(in_sent(radial), r.radial_velocity_mps, 0.0), 0.01, -32768, 32767,
                  "D32.7 radial velocity (m/s)", where)
    tv[8] = _ints(r.wrap_velocity_mps, 0.01, 0, 0xFFFF, "D32.8", where, True)
    tv[9] = _ints(r.snr_db, 1.0, -128, 127, "D32.9", where, True)
    classified = per_dwell(np.where(r.classification >= 0, 0.0, np.nan))
    present.update({10: classified, 11: classified})
    tv[10] = np.clip(r.classification, 0, 255)
    tv[11] = _ints(r.class_probability, 0.01, 0, 100, "D32.11", where, True)
    sigmas = per_dwell(r.sigma_slant_range_m, r.sigma_cross_range_m, r.sigma_radial_velocity_mps) & height & radial
    if np.any(sigmas & ~sensor_sigmas):
        k = int(np.argmax(sigmas & ~sensor_sigmas))
        raise ValueError(f"{where(int(start[k]))}: report sigmas D32.12-D32.15 need the sensor position sigmas "
                         "D12-D14 (sigma_sensor_*_m) in the same dwell")
    present.update({12: sigmas, 13: sigmas, 14: sigmas, 15: sigmas})
    tv[12] = _ints(r.sigma_slant_range_m, 0.01, 0, 0xFFFF, "D32.12", where, True)
    tv[13] = _ints(r.sigma_cross_range_m, 0.1, 0, 0xFFFF, "D32.13", where, True)
    tv[14] = _ints(r.sigma_height_m, 1.0, 0, 0xFF, "D32.14", where, True)
    tv[15] = _ints(r.sigma_radial_velocity_mps, 0.01, 0, 5000, "D32.15", where, True)
    tagged = per_dwell(np.where(r.truth_tag_entity >= 0, 0.0, np.nan))
    present.update({16: tagged, 17: tagged, 18: per_dwell(r.rcs_dbsm)})
    tv[16] = np.clip(r.truth_tag_application, 0, 255)
    tv[17] = np.clip(r.truth_tag_entity, 0, 2**32 - 1)
    tv[18] = _ints(r.rcs_dbsm, 0.5, -128, 127, "D32.18", where, True)
    for f in present:
        present[f] = present[f] & has if f > 3 else present[f]
    return tv, present
