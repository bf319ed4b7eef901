"""STANAG 4607 (NATO GMTI format) reader: packets to per-platform dwells and target reports.

``read_4607(path)`` decodes a file of concatenated packets into a :class:`DwellFile` (see
``core.io.stanag4607_types``); ``core.io.stanag4607_writer.write_4607`` writes one.
``core.io.measurements`` turns the reports into (range, azimuth, range rate) with their sigmas.

Field mapping, units and frames
-------------------------------
Wording from the standard's field definitions (AEDP-4607 Ed. A / AEDP-7 Ed. 2, as quoted by the
public implementations found with the search tool):

================  ==========================  ===============================  =====================
field             wire type, unit             here                             step (quantisation)
================  ==========================  ===============================  =====================
D6  dwell time    I32 ms from midnight of M5-7 ``time_s`` UTC s since 1970      1 ms
D7/D8 sensor      SA32 / BA32                 ``sensor_lat_rad/lon_rad``        4.2e-8 / 8.4e-8 deg
D9 sensor alt.    S32 cm, above WGS-84 ellips.  ``sensor_height_m``               1 cm
D12/D13/D14       I32/I32/I16 cm              ``sigma_sensor_*_m``              1 cm
D15 track         BA16, clockwise from north  ``sensor_track_rad``              0.0055 deg
D16 speed         I32 mm/s (ground speed)     ``sensor_speed_mps``              1 mm/s
D17 vert. vel.    S8 dm/s                     ``sensor_vertical_velocity_mps``  0.1 m/s
D32.2/D32.3       SA32 / BA32                 ``lat_rad/lon_rad``               4.2e-8 / 8.4e-8 deg
D32.4/D32.5       S16 x D10/D11 + D24/D25     ``lat_rad/lon_rad`` (reduced)     the scale D10/D11
D32.6 height      S16 m, above WGS-84 ellips.  ``height_m``                      1 m
D32.7 radial v.   S16 cm/s                    ``radial_velocity_mps``           1 cm/s
D32.12 slant sig  I16 cm                      ``sigma_slant_range_m``           1 cm
D32.13 cross sig  I16 dm                      ``sigma_cross_range_m``           1 dm
D32.15 rad.v sig  I16 cm/s                    ``sigma_radial_velocity_mps``     1 cm/s
D32.16/D32.17     I8 / I32 truth tag          ``truth_tag_application/entity``  exact
J21/J22/J23       I16 cm / BA16 / I16 cm/s    job ``sigma_slant_range_m`` ...   1 cm, 0.0055 deg
================  ==========================  ===============================  =====================

* D9 and D32.6: "referenced to its position above the WGS 84 ellipsoid" -- the heights are
  ellipsoidal, the frame of ``core.geometry.geodesy.lla2ecef``; no geoid is applied.
* D32.7: "the component of velocity for the reported detection, expressed in centimetres per
  second, corrected for platform motion, along the line of sight between the sensor and the
  reported detection, where the positive direction is away from the sensor". The platform's own
  motion is removed, so the project's range rate (which includes it) is D32.7 minus the sensor
  velocity (D15-D17) along the line of sight (``core.io.measurements``).
* D32.13 is a distance across the line of sight (m), J22 an angle (the azimuth sigma).
* On the ground the SA32 latitude step is 4.7 mm and the BA32 longitude step 9.3 mm x cos(lat):
  rounding to the nearest step moves a point by at most 5.2 mm.

Untrusted input
---------------
The whole file is read into memory after its size is checked (``MAX_FILE_BYTES``). Every size
a packet or segment declares is checked against the bytes that hold it before anything is
allocated; a dwell's reports are allocated only when D5 times the report width its mask D1
implies equals the bytes that are there. The totals of reports and dwells are bounded
(``MAX_TOTAL_REPORTS``, ``MAX_TOTAL_DWELLS``). Every loop steps at least 5 bytes. Whatever is
wrong -- a truncated file, garbage, a size that lies, an existence mask that disagrees with the
bytes, time running backwards on a platform, a segment type the standard does not define, a
platform inside the Earth -- raises :class:`DwellFileError` (a ``ValueError``) with one line naming
the packet, the segment, the field, its value and what is allowed.
"""
from __future__ import annotations

import datetime as dt
import functools
import os
import struct
from dataclasses import dataclass, field

import numpy as np

import core.io.stanag4607_columns as columns
import core.io.stanag4607_fields as F
from core.io.stanag4607_fields import DwellFileError
from core.io.stanag4607_types import (
    LOCATION_DTYPE,
    DwellFile,
    Dwells,
    JobDefinition,
    Mission,
    Platform,
    PlatformLocations,
    Reports,
)

__all__ = ["DwellFileError", "ReadLimits", "read_4607", "decode_4607"]

_PACKET_HEADER = struct.Struct(">2sI2sB2sHB10sII")
_MISSION = struct.Struct(">12s12sB10sHBB")
_JOB_PREFIX = struct.Struct(">IB6sBB")
_JOB_AREA = struct.Struct(">iIiIiIiI")
_JOB_TAIL = struct.Struct(">BHHHHBHHHHBBBBB")
_LOCATION = struct.Struct(">IiIiHIb")
_EPOCH = dt.date(1970, 1, 1)


@dataclass(frozen=True)
class ReadLimits:
    """Resource bounds of one read (defaults: the constants of ``core.io.stanag4607_fields``)."""

    max_file_bytes: int = F.MAX_FILE_BYTES
    max_packet_bytes: int = F.MAX_PACKET_BYTES
    max_total_reports: int = F.MAX_TOTAL_REPORTS
    max_total_dwells: int = F.MAX_TOTAL_DWELLS


@dataclass
class _Where:
    """Position in the file while reading, for the error message."""

    source: str
    packet: int = 0
    segment: int | None = None
    segment_type: int | None = None

    def fail(self, field_name: str, value, allowed: str) -> DwellFileError:
        return DwellFileError(self.source, field_name, value, allowed, packet=self.packet,
                              segment=self.segment, segment_type=self.segment_type)


@dataclass
class _PlatformState:
    """What has been read of one platform so far: checked dwells kept as raw bytes, grouped by
    the fields their mask selects, and decoded together at the end (``stanag4607_columns``)."""

    platform_id: str
    missions: list = field(default_factory=list)
    jobs: dict = field(default_factory=dict)
    dwell_meta: list = field(default_factory=list)
    dwell_groups: dict = field(default_factory=dict)
    report_groups: dict = field(default_factory=dict)
    location_rows: list = field(default_factory=list)
    last_time_s: float = -np.inf
    last_where: str = ""

    def reference_day_s(self, where: _Where, field_name: str) -> float:
        if not self.missions:
            raise where.fail(field_name, "a time", f"needs a mission segment (M5-M7, the reference date) of platform "
                             f"{self.platform_id!r} before it; none was sent")
        return float((self.missions[-1].reference_date - _EPOCH).days) * 86400.0

    def build(self, source: str) -> Platform:
        dwells, geo = columns.dwell_columns(self.dwell_meta, self.dwell_groups)
        reports = columns.report_columns(dwells, geo, self.report_groups, source)
        locations = np.array(self.location_rows, dtype=LOCATION_DTYPE) if self.location_rows \
            else np.zeros(0, LOCATION_DTYPE)
        return Platform(self.platform_id, tuple(self.missions), dict(self.jobs), Dwells(**dwells),
                        Reports(**reports), PlatformLocations.from_table(locations))


@dataclass
class _State:
    limits: ReadLimits
    platforms: dict = field(default_factory=dict)
    n_reports: int = 0
    n_dwells: int = 0


def read_4607(path, *, limits: ReadLimits = ReadLimits()) -> DwellFile:
    """Read a STANAG 4607 file (concatenated packets). Raises :class:`DwellFileError`."""
    source = os.fspath(path)
    try:
        size = os.stat(source).st_size
        if size > limits.max_file_bytes:
            raise DwellFileError(source, "file size", size, f"at most {limits.max_file_bytes} bytes are read "
                                 "(core.io.stanag4607_fields.MAX_FILE_BYTES)")
        with open(source, "rb") as fh:
            data = fh.read(limits.max_file_bytes + 1)
    except OSError as exc:
        raise DwellFileError(source, "file", "unreadable", exc.strerror or type(exc).__name__) from None
    return decode_4607(data, source=source, limits=limits)


def decode_4607(data: bytes, *, source: str = "<bytes>", limits: ReadLimits = ReadLimits()) -> DwellFile:
    """Decode the bytes of a STANAG 4607 file. Raises :class:`DwellFileError`."""
    data = bytes(data)
    if len(data) > limits.max_file_bytes:
        raise DwellFileError(source, "file size", len(data), f"at most {limits.max_file_bytes} bytes are read "
                             "(core.io.stanag4607_fields.MAX_FILE_BYTES)")
    if not data:
        raise DwellFileError(source, "file size", 0, "a STANAG 4607 file holds at least one 32-byte packet header")
    state = _State(limits)
    offset, packet = 0, 0
    while offset < len(data):
        where = _Where(source, packet)
        end, header = _packet_header(data, offset, where, limits)
        _packet_segments(data, offset + F.PACKET_HEADER_BYTES, end, header, where, state)
        offset, packet = end, packet + 1
    return DwellFile(source, {pid: st.build(source) for pid, st in state.platforms.items()}, packet)


def _text(raw: bytes) -> str:
    return raw.decode("ascii", errors="replace").rstrip(" \x00")


def _packet_header(data: bytes, offset: int, where: _Where, limits: ReadLimits) -> tuple[int, tuple]:
    """Check the packet header at ``offset``; return the packet's end offset and its fields."""
    remaining = len(data) - offset
    if remaining < F.PACKET_HEADER_BYTES:
        raise where.fail("P1-P10 packet header", f"{remaining} bytes", f"the file ends inside a "
                         f"{F.PACKET_HEADER_BYTES}-byte packet header (truncated file)")
    header = _PACKET_HEADER.unpack_from(data, offset)
    version, size = header[0], header[1]
    if len(version) != 2 or version[0] not in F.ACCEPTED_EDITIONS or not 0x30 <= version[1] <= 0x39:
        raise where.fail("P1 version ID", repr(version), "an edition digit 2-5 and a version digit (e.g. b'30', "
                         "b'41'): not a STANAG 4607 packet")
    if size < F.PACKET_HEADER_BYTES:
        raise where.fail("P2 packet size", size, f"at least the {F.PACKET_HEADER_BYTES}-byte header")
    if size > limits.max_packet_bytes:
        raise where.fail("P2 packet size", size, f"at most {limits.max_packet_bytes} bytes "
                         "(core.io.stanag4607_fields.MAX_PACKET_BYTES)")
    if size > remaining:
        raise where.fail("P2 packet size", size, f"only {remaining} bytes remain in the file (truncated file or "
                         "a size that lies)")
    return offset + size, header


def _packet_segments(data: bytes, start: int, end: int, header: tuple, where: _Where, state: _State) -> None:
    """Decode the segments of one packet (bytes start:end)."""
    platform_id = _text(header[7])
    st = state.platforms.get(platform_id)
    if st is None:
        st = state.platforms[platform_id] = _PlatformState(platform_id)
    offset, segment = start, 0
    while offset < end:
        where.segment, where.segment_type = segment, None
        if end - offset < F.SEGMENT_HEADER_BYTES:
            raise where.fail("S1-S2 segment header", f"{end - offset} bytes", f"the packet (P2 = {header[1]}) ends "
                             f"inside a {F.SEGMENT_HEADER_BYTES}-byte segment header")
        seg_type = data[offset]
        seg_size = int.from_bytes(data[offset + 1:offset + 5], "big")
        where.segment_type = seg_type
        if seg_size < F.SEGMENT_HEADER_BYTES:
            raise where.fail("S2 segment size", seg_size, f"at least the {F.SEGMENT_HEADER_BYTES}-byte segment header")
        if seg_size > end - offset:
            raise where.fail("S2 segment size", seg_size, f"only {end - offset} bytes remain in the packet "
                             f"(P2 = {header[1]}): the size lies")
        payload = data[offset + F.SEGMENT_HEADER_BYTES:offset + seg_size]
        if seg_type == F.DWELL_SEGMENT:
            _dwell(payload, header, where, st, state)
        elif seg_type == F.MISSION_SEGMENT:
            st.missions.append(_mission(payload, where))
        elif seg_type == F.JOB_DEFINITION_SEGMENT:
            job = _job_definition(payload, where)
            st.jobs[job.job_id] = job
        elif seg_type == F.PLATFORM_LOCATION_SEGMENT:
            st.location_rows.append(_platform_location(payload, where, st))
        elif seg_type not in F.SKIPPED_SEGMENTS and seg_type < F.EXTENSION_SEGMENT_MIN:
            known = ", ".join(str(t) for t in sorted(F.SEGMENT_NAMES))
            raise where.fail("S1 segment type", seg_type, f"a type the standard defines ({known}) or an "
                             f"extension ({F.EXTENSION_SEGMENT_MIN}-255)")
        offset += seg_size
        segment += 1


def _fixed_size(payload: bytes, expected: int, where: _Where, what: str) -> None:
    if len(payload) != expected:
        raise where.fail("S2 segment size", len(payload) + F.SEGMENT_HEADER_BYTES,
                         f"a {what} segment is exactly {expected + F.SEGMENT_HEADER_BYTES} bytes")


def _mission(payload: bytes, where: _Where) -> Mission:
    _fixed_size(payload, F.MISSION_PAYLOAD_BYTES, where, "mission")
    plan, flight, ptype, config, year, month, day = _MISSION.unpack(payload)
    try:
        date = dt.date(year, month, day)
    except ValueError:
        raise where.fail("M5-M7 reference date", f"{year}-{month}-{day}", "a calendar date") from None
    return Mission(_text(plan), _text(flight), ptype, _text(config), date)


def _none_if(raw: int, sentinel: int, scale: float) -> float:
    return float("nan") if raw == sentinel else float(columns.scaled(np.asarray(raw), scale))


def _job_definition(payload: bytes, where: _Where) -> JobDefinition:
    _fixed_size(payload, F.JOB_DEFINITION_PAYLOAD_BYTES, where, "job definition")
    job_id, sensor_type, model, filtering, priority = _JOB_PREFIX.unpack_from(payload, 0)
    area = _JOB_AREA.unpack_from(payload, _JOB_PREFIX.size)
    t = _JOB_TAIL.unpack_from(payload, _JOB_PREFIX.size + _JOB_AREA.size)
    lat = tuple(float(v * F.SA32_RAD) for v in area[0::2])
    lon = tuple(float((v - 2**32 if v >= 2**31 else v) * F.BA32_RAD) for v in area[1::2])
    return JobDefinition(
        job_id=job_id, sensor_type=sensor_type, sensor_model=_text(model), target_filtering=filtering,
        priority=priority, bounding_lat_rad=lat, bounding_lon_rad=lon, radar_mode=t[0],
        revisit_interval_s=t[1] / 10.0,
        sigma_sensor_along_track_m=_none_if(t[2], 0xFFFF, 0.1), sigma_sensor_cross_track_m=_none_if(t[3], 0xFFFF, 0.1),
        sigma_sensor_altitude_m=_none_if(t[4], 0xFFFF, 0.1), sigma_sensor_track_rad=_none_if(t[5], 0xFF, F.DEG_RAD),
        sigma_sensor_speed_mps=_none_if(t[6], 0xFFFF, 1e-3), sigma_slant_range_m=_none_if(t[7], 0xFFFF, 0.01),
        sigma_cross_range_rad=float("nan") if t[8] >= 0x8000 else t[8] * F.BA16_RAD,
        sigma_radial_velocity_mps=_none_if(t[9], 0xFFFF, 0.01), min_detectable_velocity_mps=_none_if(t[10], 0xFF, 0.1),
        detection_probability=_none_if(t[11], 0xFF, 0.01), false_alarm_density_db=_none_if(t[12], 0xFF, 1.0),
        terrain_elevation_model=t[13], geoid_model=t[14],
    )


def _check_altitude(height_m: float, where: _Where, field_name: str) -> None:
    if not F.MIN_SENSOR_ALTITUDE_M <= height_m <= F.MAX_SENSOR_ALTITUDE_M:
        raise where.fail(field_name, f"{height_m:.2f} m", f"between {F.MIN_SENSOR_ALTITUDE_M:.0f} m and "
                         f"{F.MAX_SENSOR_ALTITUDE_M:.0f} m above the WGS-84 ellipsoid (below is inside the Earth)")


def _platform_location(payload: bytes, where: _Where, st: _PlatformState) -> tuple:
    _fixed_size(payload, F.PLATFORM_LOCATION_PAYLOAD_BYTES, where, "platform location")
    t_ms, lat, lon, alt_cm, track, speed, vvel = _LOCATION.unpack(payload)
    height_m = alt_cm / 100.0
    _check_altitude(height_m, where, "L4 platform altitude")
    t_s = st.reference_day_s(where, "L1 platform location time") + t_ms * 1e-3
    return (t_s, lat * F.SA32_RAD, (lon - 2**32 if lon >= 2**31 else lon) * F.BA32_RAD, height_m,
            track * F.BA16_RAD, speed / 1000.0, vvel / 10.0)


@functools.lru_cache(maxsize=256)
def _missing_mandatory(mask: int) -> tuple[int, ...]:
    return tuple(f for f in F.MANDATORY_DWELL_FIELDS if not mask & F.dwell_bit(f))


@functools.lru_cache(maxsize=256)
def _layout(mask: int) -> tuple[tuple[int, ...], int, tuple[int, ...], int]:
    """(present D fields, their bytes, present D32 fields, bytes of one report) of an existence mask."""
    d_fields, t_fields = F.present_dwell_fields(mask), F.present_target_fields(mask)
    return (d_fields, sum(F.DWELL_FIELDS[f][0] for f in d_fields), t_fields,
            sum(F.TARGET_FIELDS[f][0] for f in t_fields))


def _dwell(payload: bytes, header: tuple, where: _Where, st: _PlatformState, state: _State) -> None:
    """Check one dwell segment, every size before anything is kept; keep its bytes for decoding."""
    if len(payload) < F.DWELL_MASK_BYTES:
        raise where.fail("D1 existence mask", f"{len(payload)} bytes", f"a dwell segment starts with an "
                         f"{F.DWELL_MASK_BYTES}-byte existence mask (S2 too small)")
    mask = int.from_bytes(payload[:F.DWELL_MASK_BYTES], "big")
    missing = _missing_mandatory(mask)
    if missing:
        raise where.fail("D1 existence mask", f"0x{mask:016x}", "must mark the mandatory fields present; "
                         + ", ".join(f"D{f}" for f in missing) + " absent")
    d_fields, d_bytes, t_fields, t_bytes = _layout(mask)
    prefix = F.DWELL_MASK_BYTES + d_bytes
    if len(payload) < prefix:
        raise where.fail("S2 segment size", len(payload) + F.SEGMENT_HEADER_BYTES, f"the mask D1 = 0x{mask:016x} "
                         f"needs {prefix + F.SEGMENT_HEADER_BYTES} bytes before the target reports")
    # D2-D9 are mandatory, so they are the first 23 bytes after the mask in every dwell.
    last_dwell, count = payload[12], int.from_bytes(payload[13:15], "big")
    time_ms, alt_cm = int.from_bytes(payload[15:19], "big"), int.from_bytes(payload[27:31], "big", signed=True)
    _check_report_bytes(len(payload) - prefix, count, t_bytes, mask, where)
    _check_dwell_fields(last_dwell, alt_cm, d_fields, t_fields, count, where)
    if state.n_reports + count > state.limits.max_total_reports:
        raise where.fail("D5 target report count", count, f"the file's reports would pass "
                         f"{state.limits.max_total_reports} (core.io.stanag4607_fields.MAX_TOTAL_REPORTS)")
    if state.n_dwells + 1 > state.limits.max_total_dwells:
        raise where.fail("dwell count", state.n_dwells + 1, f"at most {state.limits.max_total_dwells} dwells a "
                         "file (core.io.stanag4607_fields.MAX_TOTAL_DWELLS)")
    time_s = st.reference_day_s(where, "D6 dwell time") + time_ms / 1000.0
    if time_s < st.last_time_s:
        raise where.fail("D6 dwell time", f"{time_ms} ms", f"not before the platform's previous dwell "
                         f"({st.last_where}, {st.last_time_s - time_s:.3f} s later): time runs backwards")
    st.last_time_s, st.last_where = time_s, f"packet {where.packet}, segment {where.segment}"
    row = len(st.dwell_meta)
    st.dwell_meta.append((time_s, header[9], header[8], count, where.packet, where.segment))
    rows, chunks = st.dwell_groups.setdefault(d_fields, ([], []))
    rows.append(row)
    chunks.append(payload[F.DWELL_MASK_BYTES:prefix])
    if count:
        rows, counts, chunks = st.report_groups.setdefault(t_fields, ([], [], []))
        rows.append(row)
        counts.append(count)
        chunks.append(payload[prefix:])
    state.n_reports += count
    state.n_dwells += 1


def _check_report_bytes(available: int, count: int, width: int, mask: int, where: _Where) -> None:
    """D5 times the report width of the mask must be exactly the bytes left in the segment."""
    if count and width == 0:
        raise where.fail("D5 target report count", count, f"0 when the mask D1 = 0x{mask:016x} selects no "
                         "target report field")
    if count * width != available:
        room = available // width if width else 0
        raise where.fail("D5 target report count", count, f"the mask D1 = 0x{mask:016x} makes a report {width} "
                         f"bytes, and the segment holds {available} bytes of reports (room for {room}): the "
                         "count, the mask or the segment size is wrong")


def _check_dwell_fields(last_dwell: int, alt_cm: int, d_fields: tuple, t_fields: tuple, count: int,
                        where: _Where) -> None:
    if last_dwell not in (0, 1):
        raise where.fail("D4 last dwell of revisit", last_dwell, "0 or 1")
    _check_altitude(alt_cm / 100.0, where, "D9 sensor altitude")
    if count:
        high = 2 in t_fields and 3 in t_fields
        reduced = 4 in t_fields and 5 in t_fields
        if not high and not reduced:
            raise where.fail("D1 existence mask", "no target location", "reports need D32.2 and D32.3 "
                             "(high resolution) or D32.4 and D32.5 (reduced)")
        if not high and not (10 in d_fields and 11 in d_fields):
            raise where.fail("D1 existence mask", "D32.4/D32.5 without D10/D11", "reduced-resolution "
                             "locations need the scale factors D10 and D11")
