"""What a STANAG 4607 file decodes to: per platform its missions, job definitions, dwells (in time
order) and target reports, as frozen dataclasses around NumPy arrays in SI units and radians.

A field the file does not send is NaN (floats) or -1 (integers). Latitudes are geodetic
(WGS-84), longitudes wrapped to [-pi, pi), heights above the WGS-84 ellipsoid; tracks and
headings are clockwise from true north. See ``core.io.stanag4607`` for the field mapping.
"""
from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, fields

import numpy as np

DWELL_DTYPE = np.dtype([
    ("time_s", "f8"), ("job_id", "i8"), ("mission_id", "i8"), ("revisit_index", "i8"), ("dwell_index", "i8"),
    ("last_dwell", "?"), ("sensor_lat_rad", "f8"), ("sensor_lon_rad", "f8"), ("sensor_height_m", "f8"),
    ("sigma_sensor_along_track_m", "f8"), ("sigma_sensor_cross_track_m", "f8"), ("sigma_sensor_altitude_m", "f8"),
    ("sensor_track_rad", "f8"), ("sensor_speed_mps", "f8"), ("sensor_vertical_velocity_mps", "f8"),
    ("sigma_sensor_track_rad", "f8"), ("sigma_sensor_speed_mps", "f8"), ("sigma_sensor_vertical_velocity_mps", "f8"),
    ("platform_heading_rad", "f8"), ("platform_pitch_rad", "f8"), ("platform_roll_rad", "f8"),
    ("center_lat_rad", "f8"), ("center_lon_rad", "f8"), ("range_half_extent_m", "f8"),
    ("angle_half_extent_rad", "f8"), ("sensor_heading_rad", "f8"), ("sensor_pitch_rad", "f8"),
    ("sensor_roll_rad", "f8"), ("min_detectable_velocity_mps", "f8"), ("n_reports", "i8"),
    ("packet_index", "i8"), ("segment_index", "i8"),
])
"""One row per dwell while reading; the columns of :class:`Dwells`."""

REPORT_DTYPE = np.dtype([
    ("dwell", "i8"), ("report_index", "i8"), ("lat_rad", "f8"), ("lon_rad", "f8"), ("height_m", "f8"),
    ("radial_velocity_mps", "f8"), ("wrap_velocity_mps", "f8"), ("snr_db", "f8"), ("classification", "i8"),
    ("class_probability", "f8"), ("sigma_slant_range_m", "f8"), ("sigma_cross_range_m", "f8"),
    ("sigma_height_m", "f8"), ("sigma_radial_velocity_mps", "f8"), ("truth_tag_application", "i8"),
    ("truth_tag_entity", "i8"), ("rcs_dbsm", "f8"), ("high_resolution", "?"),
])
"""One row per target report; the columns of :class:`Reports`."""

LOCATION_DTYPE = np.dtype([
    ("time_s", "f8"), ("lat_rad", "f8"), ("lon_rad", "f8"), ("height_m", "f8"), ("track_rad", "f8"),
    ("speed_mps", "f8"), ("vertical_velocity_mps", "f8"),
])


class _Columns:
    """Shared helpers of the column tables: built from a structured array, sliced by rows."""

    @classmethod
    def from_table(cls, table: np.ndarray):
        return cls(**{f.name: np.ascontiguousarray(table[f.name]) for f in fields(cls)})

    @classmethod
    def empty(cls):
        return cls.from_table(np.zeros(0, dtype=cls.DTYPE))

    @classmethod
    def build(cls, n: int, **columns):
        """n rows from the given columns (broadcast to (n,)); the others are NaN, -1 or False
        (not sent). A name that is not a column raises TypeError."""
        table = np.zeros(n, dtype=cls.DTYPE)
        for name in cls.DTYPE.names:
            kind = cls.DTYPE[name].kind
            table[name] = np.nan if kind == "f" else (-1 if kind == "i" else False)
        for name, value in columns.items():
            if name not in cls.DTYPE.names:
                raise TypeError(f"{cls.__name__} has no column {name!r}")
            table[name] = value
        return cls.from_table(table)

    def __len__(self) -> int:
        return len(getattr(self, fields(self)[0].name))

    def take(self, rows):
        """The rows ``rows`` (a slice, index array or boolean mask) of every column."""
        return type(self)(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    def to_table(self) -> np.ndarray:
        out = np.zeros(len(self), dtype=self.DTYPE)
        for f in fields(self):
            out[f.name] = getattr(self, f.name)
        return out


@dataclass(frozen=True, eq=False)
class Dwells(_Columns):
    """The dwells of one platform in time order, one entry per dwell (shape (K,) each)."""

    DTYPE = DWELL_DTYPE
    time_s: np.ndarray
    """D6 plus the mission's reference date (M5-M7): UTC seconds since 1970-01-01 (float64, 0.2 us)."""
    job_id: np.ndarray
    """P10 of the packet holding the dwell."""
    mission_id: np.ndarray
    """P9."""
    revisit_index: np.ndarray
    """D2."""
    dwell_index: np.ndarray
    """D3."""
    last_dwell: np.ndarray
    """D4 (bool)."""
    sensor_lat_rad: np.ndarray
    """D7, geodetic latitude of the sensor at the dwell's temporal centre."""
    sensor_lon_rad: np.ndarray
    """D8."""
    sensor_height_m: np.ndarray
    """D9, above the WGS-84 ellipsoid."""
    sigma_sensor_along_track_m: np.ndarray
    """D12, horizontal position sigma along the sensor track D15."""
    sigma_sensor_cross_track_m: np.ndarray
    """D13, horizontal position sigma across the track."""
    sigma_sensor_altitude_m: np.ndarray
    """D14."""
    sensor_track_rad: np.ndarray
    """D15, ground track clockwise from true north."""
    sensor_speed_mps: np.ndarray
    """D16, ground speed."""
    sensor_vertical_velocity_mps: np.ndarray
    """D17, positive up."""
    sigma_sensor_track_rad: np.ndarray
    """D18."""
    sigma_sensor_speed_mps: np.ndarray
    """D19."""
    sigma_sensor_vertical_velocity_mps: np.ndarray
    """D20."""
    platform_heading_rad: np.ndarray
    """D21."""
    platform_pitch_rad: np.ndarray
    """D22."""
    platform_roll_rad: np.ndarray
    """D23."""
    center_lat_rad: np.ndarray
    """D24, dwell area centre."""
    center_lon_rad: np.ndarray
    """D25."""
    range_half_extent_m: np.ndarray
    """D26."""
    angle_half_extent_rad: np.ndarray
    """D27."""
    sensor_heading_rad: np.ndarray
    """D28."""
    sensor_pitch_rad: np.ndarray
    """D29."""
    sensor_roll_rad: np.ndarray
    """D30."""
    min_detectable_velocity_mps: np.ndarray
    """D31."""
    n_reports: np.ndarray
    """D5, the dwell's number of target reports."""
    packet_index: np.ndarray
    """Where the dwell is in the file: its packet (0-based) ..."""
    segment_index: np.ndarray
    """... and its segment in that packet (0-based)."""

    @property
    def report_start(self) -> np.ndarray:
        """(K + 1,) offsets: dwell k's reports are rows report_start[k]:report_start[k + 1]."""
        return np.concatenate([[0], np.cumsum(self.n_reports)]).astype(np.int64)


@dataclass(frozen=True, eq=False)
class Reports(_Columns):
    """Target reports (D32) of one platform, dwell by dwell in the order of :class:`Dwells` (shape (N,))."""

    DTYPE = REPORT_DTYPE
    dwell: np.ndarray
    """Row of the report's dwell in the platform's :class:`Dwells`."""
    report_index: np.ndarray
    """D32.1 (-1 absent)."""
    lat_rad: np.ndarray
    """D32.2, or rebuilt from D32.4 with D24 and D10: geodetic latitude."""
    lon_rad: np.ndarray
    """D32.3, or rebuilt from D32.5 with D25 and D11: longitude in [-pi, pi)."""
    height_m: np.ndarray
    """D32.6, geodetic height above the WGS-84 ellipsoid (1 m steps)."""
    radial_velocity_mps: np.ndarray
    """D32.7, line-of-sight velocity corrected for platform motion, positive away from the sensor."""
    wrap_velocity_mps: np.ndarray
    """D32.8."""
    snr_db: np.ndarray
    """D32.9."""
    classification: np.ndarray
    """D32.10 (-1 absent)."""
    class_probability: np.ndarray
    """D32.11 as a fraction."""
    sigma_slant_range_m: np.ndarray
    """D32.12."""
    sigma_cross_range_m: np.ndarray
    """D32.13, position sigma across the line of sight (m)."""
    sigma_height_m: np.ndarray
    """D32.14."""
    sigma_radial_velocity_mps: np.ndarray
    """D32.15."""
    truth_tag_application: np.ndarray
    """D32.16 (-1 absent)."""
    truth_tag_entity: np.ndarray
    """D32.17 (-1 absent): the entity the report came from."""
    rcs_dbsm: np.ndarray
    """D32.18."""
    high_resolution: np.ndarray
    """True where the location came from D32.2/D32.3, False from the reduced D32.4/D32.5."""


@dataclass(frozen=True, eq=False)
class PlatformLocations(_Columns):
    """Platform location segments (type 13, L1-L7), in file order (shape (L,) each)."""

    DTYPE = LOCATION_DTYPE
    time_s: np.ndarray
    """L1 plus the reference date, UTC seconds since 1970-01-01."""
    lat_rad: np.ndarray
    """L2."""
    lon_rad: np.ndarray
    """L3."""
    height_m: np.ndarray
    """L4, above the WGS-84 ellipsoid."""
    track_rad: np.ndarray
    """L5, clockwise from true north."""
    speed_mps: np.ndarray
    """L6."""
    vertical_velocity_mps: np.ndarray
    """L7."""


@dataclass(frozen=True)
class Mission:
    """A mission segment (M1-M7)."""

    mission_plan: str
    flight_plan: str
    platform_type: int
    platform_configuration: str
    reference_date: dt.date
    """M5-M7: the UTC day whose midnight the dwell times D6 count from."""


@dataclass(frozen=True)
class JobDefinition:
    """A job definition segment (J1-J28); a nominal value the file does not state is NaN."""

    job_id: int
    sensor_type: int
    sensor_model: str
    target_filtering: int
    priority: int
    bounding_lat_rad: tuple[float, float, float, float]
    """J5, J7, J9, J11: the bounding area's corners A-D."""
    bounding_lon_rad: tuple[float, float, float, float]
    radar_mode: int
    revisit_interval_s: float
    """J15 (0: the sensor does not revisit)."""
    sigma_sensor_along_track_m: float
    """J16 (dm on the wire)."""
    sigma_sensor_cross_track_m: float
    """J17."""
    sigma_sensor_altitude_m: float
    """J18."""
    sigma_sensor_track_rad: float
    """J19 (whole degrees on the wire)."""
    sigma_sensor_speed_mps: float
    """J20."""
    sigma_slant_range_m: float
    """J21, nominal slant-range sigma of a report."""
    sigma_cross_range_rad: float
    """J22, nominal cross-range sigma as an angle (BA16): the azimuth sigma."""
    sigma_radial_velocity_mps: float
    """J23."""
    min_detectable_velocity_mps: float
    """J24."""
    detection_probability: float
    """J25 as a fraction."""
    false_alarm_density_db: float
    """J26, the negative of the false-alarm density in dB as sent."""
    terrain_elevation_model: int
    geoid_model: int


@dataclass(frozen=True, eq=False)
class Platform:
    """Everything one platform (P8 platform ID) sent: one sensor of the estimator."""

    platform_id: str
    missions: tuple[Mission, ...]
    jobs: dict[int, JobDefinition]
    """Job definitions by job ID (J1); the last one sent wins."""
    dwells: Dwells
    reports: Reports
    locations: PlatformLocations

    def reports_of(self, k: int) -> Reports:
        """The target reports of dwell k."""
        start = self.dwells.report_start
        return self.reports.take(slice(int(start[k]), int(start[k + 1])))


@dataclass(frozen=True, eq=False)
class DwellFile:
    """A decoded STANAG 4607 file."""

    source: str
    platforms: dict[str, Platform]
    """By platform ID, in the order they first appear."""
    n_packets: int

    @property
    def n_reports(self) -> int:
        return sum(len(p.reports) for p in self.platforms.values())

    @property
    def n_dwells(self) -> int:
        return sum(len(p.dwells) for p in self.platforms.values())
