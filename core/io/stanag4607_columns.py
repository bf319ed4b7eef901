"""Wire integers to SI columns, many dwells at a time: the reader's last step.

While reading, ``core.io.stanag4607`` checks every dwell and keeps its raw bytes, grouped by the
fields its existence mask selects; here each group is decoded by one ``np.frombuffer`` and
scaled column by column, so the cost per dwell is a few microseconds (a Python loop over
dwells was 1.6 ms each). Scales: the field table of ``core.io.stanag4607``.
"""
from __future__ import annotations

import numpy as np

import core.io.stanag4607_fields as F
from core.io.stanag4607_fields import DwellFileError
from core.io.stanag4607_types import DWELL_DTYPE, REPORT_DTYPE

BA32 = "ba32"
"""Scale marker: an unsigned BA32 longitude, wrapped to [-pi, pi)."""

DWELL_COLUMNS = (
    ("revisit_index", 2, None), ("dwell_index", 3, None), ("last_dwell", 4, None),
    ("sensor_lat_rad", 7, F.SA32_RAD), ("sensor_lon_rad", 8, BA32), ("sensor_height_m", 9, 0.01),
    ("sigma_sensor_along_track_m", 12, 0.01), ("sigma_sensor_cross_track_m", 13, 0.01),
    ("sigma_sensor_altitude_m", 14, 0.01), ("sensor_track_rad", 15, F.BA16_RAD), ("sensor_speed_mps", 16, 1e-3),
    ("sensor_vertical_velocity_mps", 17, 0.1), ("sigma_sensor_track_rad", 18, F.DEG_RAD),
    ("sigma_sensor_speed_mps", 19, 1e-3), ("sigma_sensor_vertical_velocity_mps", 20, 0.01),
    ("platform_heading_rad", 21, F.BA16_RAD), ("platform_pitch_rad", 22, F.SA16_RAD),
    ("platform_roll_rad", 23, F.SA16_RAD), ("center_lat_rad", 24, F.SA32_RAD), ("center_lon_rad", 25, BA32),
    ("range_half_extent_m", 26, 1000.0 / 128.0), ("angle_half_extent_rad", 27, F.BA16_RAD),
    ("sensor_heading_rad", 28, F.BA16_RAD), ("sensor_pitch_rad", 29, F.SA16_RAD), ("sensor_roll_rad", 30, F.SA16_RAD),
    ("min_detectable_velocity_mps", 31, 0.1),
)
"""(column of DWELL_DTYPE, field D<n>, scale to SI; None: the integer as it is)."""

REPORT_COLUMNS = (
    ("report_index", 1, None), ("height_m", 6, 1.0), ("radial_velocity_mps", 7, 0.01),
    ("wrap_velocity_mps", 8, 0.01), ("snr_db", 9, 1.0), ("classification", 10, None),
    ("class_probability", 11, 0.01), ("sigma_slant_range_m", 12, 0.01), ("sigma_cross_range_m", 13, 0.1),
    ("sigma_height_m", 14, 1.0), ("sigma_radial_velocity_mps", 15, 0.01), ("truth_tag_application", 16, None),
    ("truth_tag_entity", 17, None), ("rcs_dbsm", 18, 0.5),
)
"""(column of REPORT_DTYPE, field D32.<n>, scale to SI; None: the integer as it is)."""


def blank(dtype: np.dtype, n: int) -> dict[str, np.ndarray]:
    """Columns (name -> (n,) array, one per field of ``dtype``) all 'not sent': NaN, -1 or False."""
    out = {}
    for name in dtype.names:
        kind = dtype[name].kind
        out[name] = np.full(n, np.nan if kind == "f" else (-1 if kind == "i" else False), dtype=dtype[name])
    return out


def scaled(raw: np.ndarray, scale) -> np.ndarray:
    """SI values of wire integers. A decimal unit (0.1, 0.01, 1e-3) by division, so that 190 cm
    is 1.9 m exactly; BA32 wrapped to [-pi, pi)."""
    if scale is BA32:
        return signed_ba32(raw) * F.BA32_RAD
    raw = raw.astype(np.float64)
    div = round(1.0 / scale)
    return raw / float(div) if scale < 1.0 and abs(div * scale - 1.0) < 1e-12 else raw * scale


def signed_ba32(raw) -> np.ndarray:
    raw = np.asarray(raw, dtype=np.int64)
    return np.where(raw >= 2**31, raw - 2**32, raw)


def dwell_columns(meta: list, groups: dict) -> tuple[dict, np.ndarray]:
    """DWELL_DTYPE columns of K dwells, and their raw (D24, D25, D10, D11) (K, 4) for the reduced locations.

    meta: per dwell (time_s, job_id, mission_id, n_reports, packet_index, segment_index);
    groups: {present D fields: (dwell rows, their D2-D31 bytes)}.
    """
    table = blank(DWELL_DTYPE, len(meta))
    if meta:
        cols = list(zip(*meta, strict=True))
        for name, values in zip(("time_s", "job_id", "mission_id", "n_reports", "packet_index", "segment_index"),
                                cols, strict=True):
            table[name][:] = values
    geo = np.zeros((len(meta), 4), dtype=np.int64)
    for d_fields, (rows, chunks) in groups.items():
        rec = np.frombuffer(b"".join(chunks), dtype=F.record_dtype(d_fields, F.DWELL_FIELDS, "d"))
        rows = np.asarray(rows, dtype=np.int64)
        for name, n, scale in DWELL_COLUMNS:
            if n in d_fields:
                table[name][rows] = rec[f"d{n}"] if scale is None else scaled(rec[f"d{n}"], scale)
        for j, n in enumerate((24, 25, 10, 11)):
            if n in d_fields:
                geo[rows, j] = rec[f"d{n}"]
    return table, geo


def report_columns(dwells: dict, geo: np.ndarray, groups: dict, source: str) -> dict:
    """REPORT_DTYPE columns of all reports, dwell by dwell in the order of ``dwells``.

    groups: {present D32 fields: (dwell rows, report counts, their report bytes)}.
    """
    n_reports = dwells["n_reports"]
    start = np.concatenate([[0], np.cumsum(n_reports)]).astype(np.int64)
    out = blank(REPORT_DTYPE, int(start[-1]))
    for t_fields, (rows, counts, chunks) in groups.items():
        t = np.frombuffer(b"".join(chunks), dtype=F.record_dtype(t_fields, F.TARGET_FIELDS, "t"))
        rows, counts = np.asarray(rows, dtype=np.int64), np.asarray(counts, dtype=np.int64)
        dwell_of = np.repeat(rows, counts)
        idx = np.repeat(start[rows] - (np.cumsum(counts) - counts), counts) + np.arange(len(t))
        out["dwell"][idx] = dwell_of
        for name, n, scale in REPORT_COLUMNS:
            if n in t_fields:
                out[name][idx] = t[f"t{n}"] if scale is None else scaled(t[f"t{n}"], scale)
        high = 2 in t_fields and 3 in t_fields
        if high:
            lat_raw, lon_raw = t["t2"].astype(np.int64), t["t3"].astype(np.int64)
        else:
            g = geo[dwell_of]
            lat_raw = g[:, 0] + t["t4"].astype(np.int64) * g[:, 2]
            lon_raw = (g[:, 1] + t["t5"].astype(np.int64) * g[:, 3]) % 2**32
            bad = (lat_raw < -2**31) | (lat_raw >= 2**31)
            if bad.any():
                i = int(np.argmax(bad))
                k = int(dwell_of[i])
                raise DwellFileError(source, "D32.4 delta latitude", int(t["t4"][i]), "D24 + D32.4 x D10 within "
                                     f"-90 to 90 deg (report {int(idx[i] - start[k])} of the dwell)",
                                     packet=int(dwells["packet_index"][k]), segment=int(dwells["segment_index"][k]),
                                     segment_type=F.DWELL_SEGMENT)
        out["lat_rad"][idx] = lat_raw * F.SA32_RAD
        out["lon_rad"][idx] = signed_ba32(lon_raw) * F.BA32_RAD
        out["high_resolution"][idx] = high
    return out
