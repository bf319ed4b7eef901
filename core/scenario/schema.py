"""Scenario files: TOML in file units, frozen dataclasses in SI units.

A scenario file (see ``scenarios/paper_eds1.toml``) has the tables ``[scenario]``,
``[region]``, ``[terrain]``, ``[time]``, ``[noise]``, ``[bias]``, ``[detection]``,
``[fiducials]``, ``[tracker]`` and the arrays of tables ``[[sensors]]``,
``[[static_movers]]`` and ``[[targets]]`` (each target with an array of inline-table
``legs``). Units are in the key names; angles in the file are in degrees (or mrad where
named), distances often in km.

Each table maps to one frozen dataclass whose fields hold *internal* units (m, rad, s) and
are named with their unit: file key ``bearing_deg`` becomes field ``bearing_rad``. The map
is declared once per field, in ``dataclasses.field(metadata={"toml": KeySpec(...)})``:
the TOML key, the file unit and its factor to SI, the allowed range in file units, the kind
of value, allowed choices, and a one-line doc. Everything below -- parsing, validation,
writing back, overrides, error messages, the class docstrings -- is driven by that
metadata; there is no per-field code.

Public face::

    load_scenario(path) -> Scenario
    parse_scenario(data, source="<dict>") -> Scenario
    scenario_to_dict(scn) -> dict           # file units, what parse_scenario accepts
    scenario_to_toml(scn) -> str            # file units; load(to_toml(s)) == s
    with_overrides(scn, **{"bias.range_sigma_m": 3.0, "sensors[1].speed_mps": 150.0})
    key_spec("sensors[0].speed_mps") -> KeySpec   # range / unit / doc, e.g. for a slider
    ScenarioError                           # one-line ValueError naming source, key, value

Every dataclass also validates itself on construction (``__post_init__``), so a
``dataclasses.replace`` with an out-of-range SI value fails too.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import math
import os
import re
import tomllib
from collections.abc import Iterator
from dataclasses import MISSING, dataclass, fields
from typing import Any

from core.errors import ScenarioError, cut
from core.errors import show_value as _show

__all__ = [
    "ASSOCIATIONS",
    "DIRECTIONS",
    "TERRAIN_SOURCES",
    "BiasSpec",
    "DetectionSpec",
    "FiducialSpec",
    "KeySpec",
    "LegSpec",
    "NoiseSpec",
    "Region",
    "Scenario",
    "ScenarioError",
    "ScenarioInfo",
    "SensorSpec",
    "StaticMoverSpec",
    "TargetSpec",
    "TerrainSpec",
    "TimeSpec",
    "TrackerSpec",
    "key_spec",
    "load_scenario",
    "loads_scenario",
    "parse_scenario",
    "read_toml",
    "scenario_to_dict",
    "scenario_to_toml",
    "with_overrides",
]

#: How static-mover tracks (the non-surveyed fiducials) are predicted: see
#: core/tracking/oracle.py (OracleAssociation.predict).
STATIC_FIDUCIAL_TRACKS = ("uncorrected", "bias_corrected")
TARGET_MOTIONS = ("scripted", "model")

#: Data-association methods: truth labels ("oracle"), global nearest neighbour ("gnn") and the
#: track-oriented multiple-hypothesis tracker ("mht"); see core/tracking/tracker.py.
ASSOCIATIONS: tuple[str, ...] = ("oracle", "gnn", "mht")
#: Where the terrain comes from: seeded synthetic hills, or a DTED/GeoTIFF/SRTM file.
TERRAIN_SOURCES: tuple[str, ...] = ("synthetic", "file")
#: Sense in which a sensor platform flies its racetrack, seen from above.
DIRECTIONS: tuple[str, ...] = ("clockwise", "counterclockwise")

#: Longest run, from time.track_start_s to time.end_s (s): 10 h.
MAX_RUN_S = 36000.0

#: Largest scenario file (bytes): the largest shipped one, scenarios/dense_grid.toml, is 100 KB.
MAX_SCENARIO_BYTES = 4 * 2**20
#: Deepest nesting of tables and arrays in a file (a target's legs are 4 deep).
MAX_NESTING_DEPTH = 8
#: Most characters of a string value (names, choices) unless its key says otherwise.
MAX_STRING_CHARS = 200
#: Most characters of a key name.
MAX_KEY_CHARS = 100

# File unit -> (internal unit, factor such that value_si = value_file * factor).
_UNIT_TO_SI: dict[str, tuple[str, float]] = {
    "deg": ("rad", math.pi / 180.0),
    "mrad": ("rad", 1e-3),
    "arcsec": ("rad", math.pi / (180.0 * 3600.0)),
    "km": ("m", 1e3),
}


# --------------------------------------------------------------------------------------
# Field metadata
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KeySpec:
    """How one dataclass field is written in a scenario file and what it may hold."""

    key: str
    """The TOML key, e.g. ``"bearing_deg"``."""
    kind: str
    """``"float"``, ``"int"``, ``"str"``, ``"path"``, ``"table"`` or ``"array"``."""
    doc: str
    """One line saying what the value is."""
    unit: str = ""
    """Unit in the file, e.g. ``"deg"`` ("" when dimensionless or not a number)."""
    si_unit: str = ""
    """Unit of the dataclass field, e.g. ``"rad"``."""
    factor: float = 1.0
    """``value_si = value_file * factor``."""
    lo: float | None = None
    """Lower bound in file units (None: unbounded)."""
    hi: float | None = None
    """Upper bound in file units (None: unbounded)."""
    lo_open: bool = False
    """True when the lower bound itself is excluded."""
    hi_open: bool = False
    """True when the upper bound itself is excluded."""
    choices: tuple[str, ...] = ()
    """Allowed strings (empty: any string)."""
    nonempty: bool = False
    """A string that must not be empty."""
    cls: type | None = None
    """Dataclass of a table, or of each element of an array."""
    min_len: int = 0
    """Fewest elements of an array."""
    max_len: int = 0
    """Most characters of a string (0: ``MAX_STRING_CHARS``)."""

    def range_text(self) -> str:
        """What is allowed, e.g. ``"must be > 0 and <= 1000000 (s)"``."""
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {_fmt_bound(self.lo)}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {_fmt_bound(self.hi)}")
        text = "must be " + " and ".join(parts) if parts else "any value"
        return text + (f" ({self.unit})" if self.unit else "")

    def interval_text(self) -> str:
        """The range in interval notation, e.g. ``"(0, 1000000] s"``."""
        lo = "-inf" if self.lo is None else _fmt_bound(self.lo)
        hi = "inf" if self.hi is None else _fmt_bound(self.hi)
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}" + (f" {self.unit}" if self.unit else "")

    def problem(self, value: Any) -> str | None:
        """What is wrong with a file-unit leaf value, or None when it is allowed."""
        if self.kind in ("float", "int"):
            if self.kind == "float":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    return "must be a number"
                if isinstance(value, int) and not _fits_float(value):
                    return "must be finite (this integer is beyond the float range)"
                if not math.isfinite(value):
                    return "must be finite"
            elif isinstance(value, bool) or not isinstance(value, int):
                return "must be an integer"
            elif abs(value) >= 2**63:
                return "must be an integer of magnitude below 2**63"
            too_low = self.lo is not None and (
                value <= self.lo if self.lo_open else value < self.lo
            )
            too_high = self.hi is not None and (
                value >= self.hi if self.hi_open else value > self.hi
            )
            return self.range_text() if (too_low or too_high) else None
        if self.kind in ("str", "path"):
            if not isinstance(value, str):
                return "must be a string"
            limit = self.max_len or MAX_STRING_CHARS
            if len(value) > limit:
                return f"{len(value)} characters: must be at most {limit} characters"
            if self.choices and value not in self.choices:
                return "must be one of " + ", ".join(repr(c) for c in self.choices)
            if self.nonempty and not value:
                return "must not be empty"
            return None
        raise AssertionError(f"not a leaf kind: {self.kind}")

    def missing_text(self) -> str:
        """Suffix of a 'missing key' message, e.g. ``" (s)"``."""
        if self.kind == "table":
            return " (table)"
        if self.kind == "array":
            return " (array of tables)"
        if self.choices:
            return " (one of " + ", ".join(repr(c) for c in self.choices) + ")"
        return f" ({self.unit})" if self.unit else ""


def _fits_float(value: int) -> bool:
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _fmt_bound(x: float) -> str:
    """Bounds as people write them: 1000000 rather than 1000000.0 or 1e+06."""
    if float(x).is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(float(x))




_INTERVAL = re.compile(r"^\s*([\[(])\s*([^,\s]+)\s*,\s*([^,\s]+)\s*([\])])\s*$")


def _interval(text: str) -> dict[str, Any]:
    """``"(0, 1000]"`` -> lo/hi/open flags; ``inf`` / ``-inf`` mean unbounded."""
    m = _INTERVAL.match(text)
    if m is None:
        raise ValueError(f"bad interval {text!r}")
    left, lo, hi, right = m.groups()
    lo_v = None if lo == "-inf" else float(lo)
    hi_v = None if hi == "inf" else float(hi)
    return dict(lo=lo_v, hi=hi_v, lo_open=left == "(", hi_open=right == ")")


def _field(spec: KeySpec, default: Any = MISSING) -> Any:
    return dataclasses.field(default=default, metadata={"toml": spec})


def _float(key: str, unit: str, interval: str, doc: str, default: Any = MISSING) -> Any:
    """A real number, ``unit`` in the file, converted to SI."""
    si_unit, factor = _UNIT_TO_SI.get(unit, (unit, 1.0))
    spec = KeySpec(key, "float", doc, unit, si_unit, factor, **_interval(interval))
    return _field(spec, default)


def _int(key: str, interval: str, doc: str, default: Any = MISSING) -> Any:
    """An integer (a count, a seed), kept as it is."""
    return _field(KeySpec(key, "int", doc, **_interval(interval)), default)


def _str(
    key: str,
    doc: str,
    *,
    choices: tuple[str, ...] = (),
    nonempty: bool = False,
    default: Any = MISSING,
    max_len: int = 0,
) -> Any:
    """A string, optionally one of ``choices``."""
    return _field(KeySpec(key, "str", doc, choices=choices, nonempty=nonempty, max_len=max_len), default)


def _path(key: str, doc: str, default: Any = MISSING) -> Any:
    """A file path, relative to the scenario file's folder; stored absolute."""
    return _field(KeySpec(key, "path", doc, max_len=4096), default)


def _table(key: str, cls: type, doc: str) -> Any:
    """A TOML table held as one nested dataclass."""
    return _field(KeySpec(key, "table", doc, cls=cls))


def _array(key: str, cls: type, doc: str, *, min_len: int = 0, default: Any = MISSING) -> Any:
    """A TOML array of tables held as a tuple of dataclasses."""
    return _field(KeySpec(key, "array", doc, cls=cls, min_len=min_len), default)


def _specs(cls: type) -> Iterator[tuple[dataclasses.Field, KeySpec]]:
    """(field, KeySpec) of the fields of ``cls`` that come from the file, in order."""
    for f in fields(cls):
        spec = f.metadata.get("toml")
        if spec is not None:
            yield f, spec


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not MISSING or f.default_factory is not MISSING


# --------------------------------------------------------------------------------------
# Exact unit conversion
# --------------------------------------------------------------------------------------


def _to_si(value_file: float, spec: KeySpec) -> float:
    return float(value_file) * spec.factor


def _to_file(value_si: float, spec: KeySpec) -> float:
    """The shortest file-unit number that converts back to exactly ``value_si``.

    ``value_si / factor`` does not always multiply back to the same float (188 deg ->
    rad -> deg gives 188.00000000000003); the search below returns 188.0, which
    ``_to_si`` maps to the very same radians, so files written back read back equal.
    Falls back to ``value_si / factor`` for an SI value no file number maps to.
    """
    if spec.factor == 1.0:
        return float(value_si)
    guess = value_si / spec.factor
    candidates = [guess]
    up = down = guess
    for _ in range(4):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        candidates += [up, down]
    for candidate in candidates:
        for digits in range(1, 18):
            short = float(f"{candidate:.{digits}g}")
            if short * spec.factor == value_si:
                return short
    return guess


# --------------------------------------------------------------------------------------
# Dataclass machinery: validation on construction, generated docstrings
# --------------------------------------------------------------------------------------


class _Spec:
    """Base of the scenario dataclasses: validates every field on construction."""

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f, spec in _specs(type(self)):
            value = getattr(self, f.name)
            where = f"{name}.{f.name}"
            if spec.kind == "table":
                if not isinstance(value, spec.cls):
                    raise ScenarioError(
                        f"{where} = {_show(value)}: must be a {spec.cls.__name__}", key=where
                    )
            elif spec.kind == "array":
                if isinstance(value, list):
                    value = tuple(value)
                    object.__setattr__(self, f.name, value)
                if not isinstance(value, tuple) or not all(
                    isinstance(e, spec.cls) for e in value
                ):
                    raise ScenarioError(
                        f"{where} = {_show(value)}: must be a tuple of {spec.cls.__name__}",
                        key=where,
                    )
                if len(value) < spec.min_len:
                    raise ScenarioError(
                        f"{where}: must have at least {spec.min_len} "
                        f"entr{'y' if spec.min_len == 1 else 'ies'}",
                        key=where,
                    )
            elif spec.kind == "float":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ScenarioError(f"{where} = {_show(value)}: must be a number", key=where)
                value = float(value)
                object.__setattr__(self, f.name, value)
                shown = f"{value!r}" if spec.factor == 1.0 else (
                    f"{value!r} {spec.si_unit} ({_to_file(value, spec)!r} {spec.unit})"
                )
                problem = spec.problem(_to_file(value, spec)) if math.isfinite(value) else (
                    "must be finite"
                )
                if problem:
                    raise ScenarioError(f"{where} = {shown}: {problem}", key=where)
            else:
                problem = spec.problem(value)
                if problem:
                    raise ScenarioError(f"{where} = {_show(value)}: {problem}", key=where)


def _spec(cls: type) -> type:
    """Make ``cls`` a frozen keyword-only dataclass; document its fields from metadata."""
    cls = dataclass(frozen=True, kw_only=True)(cls)
    lines = [inspect.cleandoc(cls.__doc__ or ""), "", "Attributes", "----------"]
    for f in fields(cls):
        spec = f.metadata.get("toml")
        if spec is None:
            lines += [f"{f.name}", f"    {f.metadata.get('doc', '')}"]
            continue
        if spec.kind in ("table", "array"):
            what = "table" if spec.kind == "table" else "array of tables"
            lines += [f"{f.name}", f"    {spec.doc}. File: ``{spec.key}`` ({what})."]
            continue
        unit = f" [{spec.si_unit}]" if spec.si_unit else ""
        file_part = f"File: ``{spec.key}``"
        if spec.kind in ("float", "int"):
            file_part += f" in {spec.interval_text()}"
        if spec.choices:
            file_part += ", one of " + ", ".join(repr(c) for c in spec.choices)
        if _has_default(f):
            file_part += f", optional (default {f.default!r})"
        lines += [f"{f.name}", f"    {spec.doc}{unit}. {file_part}."]
    cls.__doc__ = "\n".join(lines)
    return cls


# --------------------------------------------------------------------------------------
# The scenario tables
# --------------------------------------------------------------------------------------


@_spec
class ScenarioInfo(_Spec):
    """``[scenario]``: what the scenario is called and what it is."""

    name: str = _str("name", "Short name of the scenario", nonempty=True)
    description: str = _str("description", "One or two sentences about it", default="", max_len=4000)


@_spec
class Region(_Spec):
    """``[region]``: the surveillance region centre (origin of the local ENU frame)."""

    center_lat_rad: float = _float("center_lat_deg", "deg", "[-90, 90]", "Geodetic latitude")
    center_lon_rad: float = _float("center_lon_deg", "deg", "[-180, 180]", "Longitude")
    geoid_undulation_m: float = _float(
        "geoid_undulation_m", "m", "[-120, 120]",
        "Geoid undulation N: ellipsoid height = orthometric height + N",
    )


@_spec
class TerrainSpec(_Spec):
    """``[terrain]``: the terrain model under the region."""

    source: str = _str(
        "source", "Seeded synthetic hills, or a DTED/GeoTIFF/SRTM file", choices=TERRAIN_SOURCES
    )
    path: str = _path(
        "path", "Terrain file when source = 'file' (absolute once loaded)", default=""
    )
    extent_m: float = _float(
        "extent_km", "km", "(0, 1000]", "Side of the square grid centred on the region"
    )
    post_spacing_rad: float = _float(
        "post_spacing_arcsec", "arcsec", "(0, 3600]", "Spacing of the height posts"
    )
    relief_m: float = _float(
        "relief_m", "m", "[0, 9000]", "Peak-to-trough height of the synthetic hills"
    )
    base_height_m: float = _float(
        "base_height_m", "m", "[-500, 9000]", "Mean orthometric height of the terrain floor"
    )
    hills: int = _int("hills", "[0, 200]", "Number of synthetic Gaussian hills and hollows")
    seed: int = _int("seed", "[0, inf)", "Seed of the synthetic terrain generator")


@_spec
class TimeSpec(_Spec):
    """``[time]``: the run. Requires track_start_s <= start_s < end_s, run <= 10 h."""

    track_start_s: float = _float(
        "track_start_s", "s", "[0, 1000000]", "When tracks and bias filters start"
    )
    start_s: float = _float("start_s", "s", "[0, 1000000]", "Start of the window shown")
    end_s: float = _float("end_s", "s", "[0, 1000000]", "End of the run")


@_spec
class NoiseSpec(_Spec):
    """``[noise]``: 1-sigma white measurement errors of every sensor.

    Each sigma has a floor (measured: ``python -m tests.test_numerical_safety`` scans them on
    scenarios/paper_eds1.toml, oracle, the other sigmas at the paper's 6 m, 2 mrad, 2 m/s).
    Below ~0.06 m range or ~0.15 mrad azimuth the estimating modes diverge while every number
    stays finite: the target filters take the predicted bias as exact, so a small R against
    the bias's OU drift over one revisit (~0.7 m range, ~0.3 mrad azimuth per 3 s there)
    makes their gains far too large; and the non-surveyed fiducial tracks, whose covariance
    shrinks with R while they carry the bias they absorbed, weigh far too much in the bias
    update (20 runs: range 0.05 m, non_surveyed 21 m RMS HTLE; 0.02 m, tracks 1.3 km;
    azimuth 0.1 mrad, non_surveyed 17 m; 0.07 mrad, surveyed 6.5 m, above bias_comp's 6.2;
    1e-4 mrad, surveyed 5.5 km). Far lower the determinants of the small innovation
    covariances (the targets' 3x3 S = H P H' + R, by cofactors, and the bias update's 2x2
    fiducial blocks; H P H' of lower rank plus a tiny R) cancel in float64, and tracks and
    bias estimates turn NaN (range 1e-6 m; all three 1e-6). The floors stay a factor 2-4
    above the divergence, below real radars' errors (metres; a fraction of a mrad to a few
    mrad; 0.1 to a few m/s). The range-rate alone stays finite and sane down to 1e-12 m/s
    with the oracle; its floor keeps the gnn / mht gates wider than the movers' speed wander
    (confirmed false tracks: ~0.3 per dwell at 0.01 m/s on paper_eds1_clutter.toml, ~1 at
    0.001). How low the noise may go depends on [bias] too (the drift per revisit grows as
    the correlation times shrink), so the floors are a guard, not a guarantee.
    """

    range_sigma_m: float = _float(
        "range_sigma_m", "m", "[0.2, 1000]", "Range error (the estimators diverge below ~0.06 m)"
    )
    azimuth_sigma_rad: float = _float(
        "azimuth_sigma_mrad", "mrad", "[0.3, 100]", "Azimuth error (the estimators diverge below ~0.15 mrad)"
    )
    range_rate_sigma_mps: float = _float(
        "range_rate_sigma_mps", "m/s", "[0.01, 50]",
        "Range-rate error (the trackers' gates get too narrow below ~0.01 m/s)",
    )


@_spec
class BiasSpec(_Spec):
    """``[bias]``: first-order Gauss-Markov (Ornstein-Uhlenbeck) sensor biases.

    Each bias is stationary with the given 1-sigma and correlation time tau; a sigma of 0
    means the sensors have no such bias.
    """

    range_sigma_m: float = _float("range_sigma_m", "m", "[0, 1000]", "Range bias 1-sigma")
    range_tau_s: float = _float("range_tau_s", "s", "(0, 1000000]", "Range bias correlation time")
    azimuth_sigma_rad: float = _float(
        "azimuth_sigma_mrad", "mrad", "[0, 100]", "Azimuth bias 1-sigma"
    )
    azimuth_tau_s: float = _float(
        "azimuth_tau_s", "s", "(0, 1000000]", "Azimuth bias correlation time"
    )
    platform_sigma_m: float = _float(
        "platform_sigma_m", "m", "[0, 1000]", "Platform location bias 1-sigma per ENU axis"
    )
    platform_tau_s: float = _float(
        "platform_tau_s", "s", "(0, 1000000]", "Platform location bias correlation time"
    )


@_spec
class DetectionSpec(_Spec):
    """``[detection]``: what a sensor reports in a dwell: targets and false alarms."""

    probability: float = _float(
        "probability", "", "(0, 1]", "Probability of detection per dwell of a moving target", default=1.0
    )
    mdv_mps: float = _float(
        "mdv_mps", "m/s", "[0, 20]", "Minimum detectable |radial velocity|"
    )
    static_probability: float = _float(
        "static_probability", "", "(0, 1]", "Probability of detection per dwell of a static mover", default=1.0
    )
    false_alarm_density_per_km2: float = _float(
        "false_alarm_density_per_km2", "", "[0, 1]",
        "Mean number of false reports per dwell and km^2 of the terrain square (Poisson)", default=0.0,
    )


@_spec
class FiducialSpec(_Spec):
    """``[fiducials]``: the surveyed static movers the bias filter may use."""

    survey_sigma_m: float = _float(
        "survey_sigma_m", "m", "[0, 100]",
        "Survey accuracy of static-mover locations, 1-sigma per horizontal axis",
        default=0.5,
    )
    static_movers_used: int = _int(
        "static_movers_used", "[0, inf)",
        "How many static movers the bias filter uses (the first N listed)",
    )


@_spec
class TrackerSpec(_Spec):
    """``[tracker]``: association, static-mover tracks and the two-model IMM of the road tracks."""

    association: str = _str(
        "association", "Data-association method", choices=ASSOCIATIONS, default="oracle"
    )
    static_fiducial_tracks: str = _str(
        "static_fiducial_tracks",
        "Static-mover tracks predict 'uncorrected' (without the bias estimate; default) or "
        "'bias_corrected' (with it, as every track in the paper's Fig. 3)",
        choices=STATIC_FIDUCIAL_TRACKS, default="uncorrected",
    )
    fiducial_gate_probability: float = _float(
        "fiducial_gate_probability", "", "(0, 1]",
        "Chi-square gate (2 dof) on each fiducial's innovation in the bias update; 1 = no gate",
        default=1.0,
    )
    gate_probability: float = _float(
        "gate_probability", "", "(0, 1)",
        "gnn / mht: chi-square gate (3 dof) of a report on a track's bias-aware innovation covariance",
        default=0.999,
    )
    confirm_m: int = _int("confirm_m", "[1, 63]",
                          "gnn / mht: a new track is confirmed after M hits within its first N dwells (M of N)",
                          default=3)
    confirm_n: int = _int("confirm_n", "[1, 63]", "gnn / mht: the N of the M-of-N confirmation", default=4)
    delete_misses: int = _int(
        "delete_misses", "[1, 1000]", "gnn / mht: a confirmed track is deleted after this many misses in a row",
        default=8,
    )
    new_target_density_per_km2: float = _float(
        "new_target_density_per_km2", "", "(0, 1]",
        "gnn / mht: expected new targets per dwell and km^2, for the score of a new track", default=0.001,
    )
    max_tracks: int = _int(
        "max_tracks", "[1, 4096]", "gnn / mht: track capacity per mode and run (confirmed and tentative)",
        default=40,
    )
    init_road_candidates: int = _int(
        "init_road_candidates", "[1, 16]",
        "mht: roads a new track is started on (the nearest within the gate); gnn takes the nearest",
        default=3,
    )
    mht_hypotheses: int = _int(
        "mht_hypotheses", "[1, 100]", "mht: global hypotheses kept per cluster (k-best assignment)", default=5,
    )
    mht_max_leaves: int = _int(
        "mht_max_leaves", "[1, 16]", "mht: most branches (hypotheses) kept per track tree", default=3,
    )
    mht_n_scan: int = _int(
        "mht_n_scan", "[1, 20]", "mht: N-scan pruning depth (dwells a report decision may stay open)",
        default=4,
    )
    mht_prune_log_ratio: float = _float(
        "mht_prune_log_ratio", "", "(0, 100]",
        "mht: a branch is pruned unless it is in a global hypothesis within this log-likelihood of the best",
        default=9.2,
    )
    mht_ambiguity_log_ratio: float = _float(
        "mht_ambiguity_log_ratio", "", "(0, 100]",
        "mht: a track is ambiguous (not a fiducial) when a hypothesis within this log-likelihood of the "
        "best gives it another report",
        default=4.6,
    )
    static_window: int = _int(
        "static_window", "[2, 63]",
        "gnn / mht: updates over which a static-mover track's range-rate residual must be consistent with zero",
        default=10,
    )
    quiet_q_m2ps3: float = _float(
        "quiet_q_m2ps3", "m^2/s^3", "(0, 1000]",
        "White-acceleration power spectral density of the quiet model",
    )
    manoeuvre_q_m2ps3: float = _float(
        "manoeuvre_q_m2ps3", "m^2/s^3", "(0, 1000]",
        "White-acceleration power spectral density of the manoeuvre model",
    )
    quiet_to_manoeuvre_prob: float = _float(
        "quiet_to_manoeuvre_prob", "", "(0, 1)", "Quiet -> manoeuvre switch probability per update"
    )
    manoeuvre_to_quiet_prob: float = _float(
        "manoeuvre_to_quiet_prob", "", "(0, 1)", "Manoeuvre -> quiet switch probability per update"
    )
    initial_speed_sigma_mps: float = _float(
        "initial_speed_sigma_mps", "m/s", "(0, 100]", "1-sigma speed of a new track"
    )


@_spec
class SensorSpec(_Spec):
    """``[[sensors]]``: one airborne GMTI sensor flying a racetrack.

    Two straight legs joined by 180-degree turns; the inner leg is perpendicular to the
    bearing from the region centre and lies ``standoff_m`` away, the outer leg
    ``2 * turn_radius_m`` further out. A sensor in a turn reports nothing.
    """

    name: str = _str("name", "Unique name", nonempty=True)
    bearing_rad: float = _float(
        "bearing_deg", "deg", "[-360, 360]",
        "Bearing from the region centre to the middle of the inner leg, clockwise from north",
    )
    standoff_m: float = _float(
        "standoff_km", "km", "[1, 1000]", "Distance from the region centre to the inner leg"
    )
    altitude_m: float = _float("altitude_m", "m", "[100, 30000]", "Platform altitude")
    speed_mps: float = _float("speed_mps", "m/s", "[20, 400]", "Platform ground speed")
    leg_length_m: float = _float(
        "leg_length_km", "km", "(0, 10000]", "Length of each straight leg"
    )
    turn_radius_m: float = _float(
        "turn_radius_km", "km", "[0.1, 100]", "Radius of the 180-degree turns"
    )
    direction: str = _str("direction", "Sense of the racetrack seen from above", choices=DIRECTIONS)
    mid_leg_time_s: float = _float(
        "mid_leg_time_s", "s", "[-1000000, 1000000]",
        "When the platform passes the middle of its inner leg",
    )
    revisit_s: float = _float("revisit_s", "s", "(0, 600]", "Update interval of the sensor")
    first_dwell_s: float = _float(
        "first_dwell_s", "s", "[0, 1000000]", "Time of the first dwell", default=0.0
    )


@_spec
class StaticMoverSpec(_Spec):
    """``[[static_movers]]``: a fixed object with moving parts (a fiducial)."""

    name: str = _str("name", "Unique name", nonempty=True)
    east_m: float = _float("east_km", "km", "[-500, 500]", "East of the region centre")
    north_m: float = _float("north_km", "km", "[-500, 500]", "North of the region centre")


@_spec
class LegSpec(_Spec):
    """One leg of a target's road: drive ``length_m`` at ``speed_mps``, then turn."""

    length_m: float = _float("length_km", "km", "(0, 1000]", "Length of the straight leg")
    speed_mps: float = _float("speed_mps", "m/s", "[0, 60]", "Speed along the leg")
    turn_rad: float = _float(
        "turn_deg", "deg", "[-360, 360]",
        "Heading change at the end of the leg, positive = right (clockwise)",
    )


@_spec
class TargetSpec(_Spec):
    """``[[targets]]``: a moving ground target following straight legs joined by bends.

    The legs are the target's road as the tracker's *map* has it (the road table is tabulated
    from them). With ``map_error_sigma_m > 0`` the road the target really drives lies beside
    that line: offset along the road normal by a stationary Ornstein-Uhlenbeck process in arc
    length (1-sigma ``map_error_sigma_m``, correlation length ``map_error_correlation_m``),
    drawn from ``map_error_seed`` and the target's index; it is part of the world, the same in
    every Monte-Carlo run (``simulation.map_error_offsets``). The trackers keep the mapped line
    and take the map error as known uncertainty: a prediction on this road adds
    sigma^2 (dz/dn)(dz/dn)' to R (n the road normal), and so does the road's fiducial in the
    bias update. The keys are optional; without them the map is exact.

    ``motion = "model"`` replaces the legs' speed profile (the road stays the legs') by one drawn
    from the tracker's own motion model (``targets.model_speed_profile``), so that the target
    filter's consistency can be checked where its model holds; the draw is part of the world
    (``motion_seed`` and the target's index), like the map error.
    """

    name: str = _str("name", "Unique name", nonempty=True)
    start_east_m: float = _float("start_east_km", "km", "[-500, 500]", "Start, east of centre")
    start_north_m: float = _float(
        "start_north_km", "km", "[-500, 500]", "Start, north of centre"
    )
    heading_rad: float = _float(
        "heading_deg", "deg", "[-360, 360]", "Initial heading, clockwise from north"
    )
    turn_radius_m: float = _float(
        "turn_radius_m", "m", "[1, 10000]", "Radius of the road bends"
    )
    accel_mps2: float = _float(
        "accel_mps2", "m/s^2", "(0, 10]", "Acceleration magnitude of speed changes"
    )
    map_error_sigma_m: float = _float(
        "map_error_sigma_m", "m", "[0, 100]",
        "1-sigma lateral offset of the true road from the mapped one, the legs (0: the map is exact)",
        default=0.0,
    )
    map_error_correlation_m: float = _float(
        "map_error_correlation_m", "m", "[100, 1000000]",
        "Correlation length along the road of the lateral map offset (Ornstein-Uhlenbeck in arc length)",
        default=500.0,
    )
    map_error_seed: int = _int(
        "map_error_seed", "[0, inf)",
        "Seed of the map error, with the target's index (part of the world: the same in every run)",
        default=0,
    )
    motion: str = _str(
        "motion",
        "How the target moves along its road: 'scripted' (the legs' speeds, ramps at accel_mps2; default) "
        "or 'model' (the tracker's own IMM: white along-road acceleration at the quiet PSD, Markov "
        "switches to the manoeuvre PSD at the tracker's rates, from the first leg's speed)",
        choices=TARGET_MOTIONS, default="scripted",
    )
    motion_seed: int = _int(
        "motion_seed", "[0, inf)",
        "motion = 'model': seed of the motion, with the target's index (part of the world: the same in every run)",
        default=0,
    )
    legs: tuple[LegSpec, ...] = _array("legs", LegSpec, "The legs, in order", min_len=1)


@_spec
class Scenario(_Spec):
    """A whole scenario, in internal units (m, rad, s).

    Cross-field rules checked on construction: track_start_s <= start_s < end_s and
    end_s - track_start_s <= 36000 s; names unique across sensors, static movers and
    targets; at least one static mover or target; static_movers_used <= number of static
    movers; terrain.path non-empty when terrain.source = 'file'. ``source_path`` is not
    part of equality.
    """

    info: ScenarioInfo = _table("scenario", ScenarioInfo, "Name and description")
    region: Region = _table("region", Region, "Surveillance region centre")
    terrain: TerrainSpec = _table("terrain", TerrainSpec, "Terrain model")
    time: TimeSpec = _table("time", TimeSpec, "Run times")
    noise: NoiseSpec = _table("noise", NoiseSpec, "Random measurement errors")
    bias: BiasSpec = _table("bias", BiasSpec, "Sensor bias processes")
    detection: DetectionSpec = _table("detection", DetectionSpec, "Detection model")
    fiducials: FiducialSpec = _table("fiducials", FiducialSpec, "Static-mover fiducials")
    tracker: TrackerSpec = _table("tracker", TrackerSpec, "Target tracker")
    sensors: tuple[SensorSpec, ...] = _array("sensors", SensorSpec, "The sensors", min_len=1)
    static_movers: tuple[StaticMoverSpec, ...] = _array(
        "static_movers", StaticMoverSpec, "The static movers", default=()
    )
    targets: tuple[TargetSpec, ...] = _array(
        "targets", TargetSpec, "The moving targets", default=()
    )
    source_path: str = dataclasses.field(
        default="",
        compare=False,
        metadata={"doc": "Where the scenario was read from (not part of equality)."},
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        _cross_check(self)


def _cross_check(scn: Scenario) -> None:
    """Rules that involve more than one field; messages use file keys and units."""
    src = scn.source_path or "<Scenario>"

    def fail(key: str, value: Any, problem: str) -> None:
        raise ScenarioError(f"{src}: {key} = {_show(value)}: {problem}", source=src, key=key)

    t = scn.time
    if not t.track_start_s <= t.start_s:
        fail("time.track_start_s", t.track_start_s, f"must be <= time.start_s = {t.start_s!r} (s)")
    if not t.start_s < t.end_s:
        fail("time.start_s", t.start_s, f"must be < time.end_s = {t.end_s!r} (s)")
    if not t.end_s - t.track_start_s <= MAX_RUN_S:
        fail(
            "time.end_s", t.end_s,
            f"must be <= time.track_start_s + {_fmt_bound(MAX_RUN_S)} = "
            f"{t.track_start_s + MAX_RUN_S!r} (s)",
        )

    if scn.terrain.source == "file" and not scn.terrain.path:
        fail("terrain.path", scn.terrain.path, "must not be empty when terrain.source = 'file'")
    if scn.terrain.source == "synthetic" and scn.terrain.relief_m > 0 and scn.terrain.hills == 0:
        fail("terrain.hills", 0, f"must be >= 1 for a non-zero terrain.relief_m = {scn.terrain.relief_m!r} (m) "
             "(or relief_m = 0 for flat terrain)")

    tr = scn.tracker
    if tr.confirm_m > tr.confirm_n:
        fail("tracker.confirm_m", tr.confirm_m, f"must be <= tracker.confirm_n = {tr.confirm_n} (M of N)")

    n_static = len(scn.static_movers)
    if scn.fiducials.static_movers_used > n_static:
        fail(
            "fiducials.static_movers_used", scn.fiducials.static_movers_used,
            f"must be >= 0 and <= {n_static} (the number of static movers)",
        )

    if not scn.static_movers and not scn.targets:
        raise ScenarioError(
            f"{src}: static_movers, targets: both empty (need at least one static mover "
            "or target)",
            source=src, key="targets",
        )

    seen: dict[str, str] = {}
    for array in ("sensors", "static_movers", "targets"):
        for i, item in enumerate(getattr(scn, array)):
            where = f"{array}[{i}].name"
            if item.name in seen:
                fail(where, item.name, f"duplicate name (also {seen[item.name]})")
            seen[item.name] = where


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _parse_table(cls: type, data: Any, where: str, src: str, base_dir: str, **extra: Any):
    """File-unit mapping -> dataclass ``cls``, validating every key on the way."""
    if not isinstance(data, dict):
        raise ScenarioError(
            f"{src}: {where or '<top>'} = {_show(data)}: must be a table", source=src, key=where
        )
    specs = {spec.key: (f, spec) for f, spec in _specs(cls)}
    for key in data:
        if key not in specs:
            if len(str(key)) > MAX_KEY_CHARS:
                path = _join(where, _show(str(key)))
                raise ScenarioError(f"{src}: {path}: unknown key of {len(str(key))} characters (allowed: "
                                    + ", ".join(specs) + ")", source=src, key=path)
            path = _join(where, str(key))
            close = difflib.get_close_matches(str(key), list(specs), n=1, cutoff=0.6)
            hint = (
                f"did you mean {close[0]!r}?" if close else "allowed: " + ", ".join(specs)
            )
            raise ScenarioError(f"{src}: {path}: unknown key ({hint})", source=src, key=path)
    kwargs: dict[str, Any] = dict(extra)
    for key, (f, spec) in specs.items():
        path = _join(where, key)
        if key not in data:
            if _has_default(f):
                continue
            raise ScenarioError(
                f"{src}: missing key {path}{spec.missing_text()}", source=src, key=path
            )
        kwargs[f.name] = _parse_value(spec, data[key], path, src, base_dir)
    return cls(**kwargs)


def _parse_value(spec: KeySpec, value: Any, path: str, src: str, base_dir: str) -> Any:
    if spec.kind == "table":
        return _parse_table(spec.cls, value, path, src, base_dir)
    if spec.kind == "array":
        if not isinstance(value, list):
            raise ScenarioError(
                f"{src}: {path} = {_show(value)}: must be an array of tables",
                source=src, key=path,
            )
        if len(value) < spec.min_len:
            raise ScenarioError(
                f"{src}: {path} = {_show(value)}: must have at least {spec.min_len} "
                f"entr{'y' if spec.min_len == 1 else 'ies'}",
                source=src, key=path,
            )
        return tuple(
            _parse_table(spec.cls, item, f"{path}[{i}]", src, base_dir)
            for i, item in enumerate(value)
        )
    problem = spec.problem(value)
    if problem:
        raise ScenarioError(f"{src}: {path} = {_show(value)}: {problem}", source=src, key=path)
    if spec.kind == "float":
        si = _to_si(value, spec)
        if si == 0.0 and value != 0 and spec.lo is not None and spec.lo_open and spec.lo >= 0:
            raise ScenarioError(f"{src}: {path} = {_show(value)}: too small: it is 0 in {spec.si_unit} "
                                f"({spec.range_text()})", source=src, key=path)
        return si
    if spec.kind == "path" and value:
        return os.path.normpath(os.path.join(base_dir, os.path.expanduser(value)))
    return value


def parse_scenario(
    data: dict, source: str = "<dict>", *, base_dir: str | os.PathLike | None = None
) -> Scenario:
    """A scenario from a mapping in file units (what ``tomllib`` gives for a file).

    Parameters
    ----------
    data
        Tables and arrays as in a scenario file; keys carry file units.
    source
        Name of where ``data`` came from; starts every error message.
    base_dir
        Folder that relative paths (terrain.path) are resolved against; default the
        current directory.

    Raises
    ------
    ScenarioError
        On the first unknown key, missing key, wrong type or value out of range.
    """
    base = os.path.abspath(os.fspath(base_dir) if base_dir is not None else os.getcwd())
    return _parse_table(Scenario, data, "", source, base, source_path=source)


def _nesting_problem(data: Any) -> str | None:
    """The key path of the first value nested deeper than MAX_NESTING_DEPTH, or None
    (walked with an explicit stack: no recursion on hostile input)."""
    stack = [(data, "", 0)]
    while stack:
        node, where, depth = stack.pop()
        if depth > MAX_NESTING_DEPTH:
            return where or "<top>"
        if isinstance(node, dict):
            stack.extend((v, _join(where, _show(str(k)) if len(str(k)) > 60 else str(k)), depth + 1)
                         for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(node))
    return None


def _big_integer_line(text: str) -> int | None:
    m = re.search(r"\d{4000,}", text)
    return None if m is None else text.count("\n", 0, m.start()) + 1


def read_toml(content: str | bytes, source: str) -> dict:
    """The mapping of a scenario file's text, with the loader's limits on size and nesting;
    every failure is a one-line ScenarioError naming ``source`` (and the key or line)."""
    if len(content) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{source}: {len(content)} bytes: a scenario file may have at most "
                            f"{MAX_SCENARIO_BYTES} bytes ({MAX_SCENARIO_BYTES // 2**20} MiB)", source=source)
    if isinstance(content, bytes):
        try:
            content = content.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"{source}: not valid TOML: not UTF-8 ({exc.reason} at byte {exc.start})",
                                source=source) from None
    try:
        data = tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}", source=source) from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML here: tables or arrays nested too deeply "
                            f"(a scenario file nests at most {MAX_NESTING_DEPTH} deep)", source=source) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        line = _big_integer_line(content)
        where = f" (line {line}: an integer of more than 4000 digits)" if line else ""
        raise ScenarioError(f"{source}: not valid TOML{where}: {' '.join(str(exc).split())[:200]}",
                            source=source) from None
    deep = _nesting_problem(data)
    if deep is not None:
        raise ScenarioError(f"{source}: {deep}: nested deeper than {MAX_NESTING_DEPTH} tables or arrays "
                            "(a scenario file has at most 4)", source=source, key=deep)
    return data


def loads_scenario(content: str | bytes, source: str = "<text>", *, base_dir: str | os.PathLike | None = None
                   ) -> Scenario:
    """A validated scenario from a file's text (e.g. an upload); relative paths resolve
    against ``base_dir`` (default the current folder)."""
    source = cut(source) if len(source) > 200 else source
    return _checked(parse_scenario(read_toml(content, source), source, base_dir=base_dir))


def _checked(scn: Scenario) -> Scenario:
    """The scenario, once its resource budget (``core.budget.check_scenario``: terrain posts,
    dwells, targets, roads, false reports, one run's memory) fits."""
    from core.budget import check_scenario

    check_scenario(scn)
    return scn


def read_bounded(path: str | os.PathLike, max_bytes: int, kind: str = "scenario") -> bytes:
    """The bytes of a ``kind`` file (scenario, sweep) of at most ``max_bytes``, refused before it
    is read when larger; every failure a one-line ScenarioError naming the file."""
    src = os.fspath(path)
    try:
        size = os.path.getsize(src)
        if size > max_bytes:
            raise ScenarioError(f"{src}: {size} bytes: a {kind} file may have at most {max_bytes} "
                                f"bytes ({max_bytes // 2**20} MiB)", source=src)
        with open(src, "rb") as fh:
            return fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ScenarioError(f"{src}: no such {kind} file", source=src) from None
    except IsADirectoryError:
        raise ScenarioError(f"{src}: is a directory, not a {kind} file", source=src) from None
    except OSError as exc:
        raise ScenarioError(f"{src}: cannot read ({exc.strerror or exc})", source=src) from None


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario TOML file; see the module docstring."""
    src = os.fspath(path)
    content = read_bounded(src, MAX_SCENARIO_BYTES)
    return _checked(parse_scenario(read_toml(content, src), src, base_dir=os.path.dirname(os.path.abspath(src))))


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------


def _to_dict(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f, spec in _specs(type(obj)):
        value = getattr(obj, f.name)
        if spec.kind == "table":
            out[spec.key] = _to_dict(value)
        elif spec.kind == "array":
            out[spec.key] = [_to_dict(item) for item in value]
        elif spec.kind == "float":
            out[spec.key] = _to_file(value, spec)
        else:
            out[spec.key] = value
    return out


def scenario_to_dict(scn: Scenario) -> dict[str, Any]:
    """The scenario in file units: the mapping ``parse_scenario`` accepts.

    Every key is present, optional ones included; terrain.path is absolute.
    """
    return _to_dict(scn)


def _toml_str(text: str) -> str:
    out = ['"']
    escapes = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r",
               "\b": "\\b", "\f": "\\f"}
    for ch in text:
        if ch in escapes:
            out.append(escapes[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # finite: validated; repr is valid TOML and round-trips
    if isinstance(value, str):
        return _toml_str(value)
    raise TypeError(f"cannot write {value!r} as a TOML value")


def _leaf_lines(obj: Any) -> list[str]:
    """``key = value  # doc (unit)`` lines of a table; nested arrays as inline tables."""
    lines = []
    for f, spec in _specs(type(obj)):
        value = getattr(obj, f.name)
        if spec.kind == "array":
            lines.append(f"{spec.key} = [")
            for item in value:
                cells = ", ".join(f"{k} = {_toml_value(v)}" for k, v in _to_dict(item).items())
                lines.append(f"  {{ {cells} }},")
            lines.append("]")
            continue
        if spec.kind == "table":
            raise AssertionError("tables nested in tables are not part of the format")
        file_value = _to_file(value, spec) if spec.kind == "float" else value
        unit = f" ({spec.unit})" if spec.unit else ""
        lines.append(f"{spec.key} = {_toml_value(file_value)}  # {spec.doc}{unit}")
    return lines


def scenario_to_toml(scn: Scenario) -> str:
    """The scenario as a TOML file in file units; ``load`` of it gives back ``scn``.

    Floats are written as the shortest number that converts back to exactly the same
    internal value, so 188 deg is written ``188.0``. Empty arrays are left out (an
    absent array is empty).
    """
    lines = [f"# Scenario written by core.scenario (read from {scn.source_path or 'memory'})."]
    for f, spec in _specs(Scenario):
        value = getattr(scn, f.name)
        if spec.kind == "table":
            lines += ["", f"[{spec.key}]", *_leaf_lines(value)]
        else:
            for item in value:
                lines += ["", f"[[{spec.key}]]", *_leaf_lines(item)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# Overrides (dashboard sliders, CLI)
# --------------------------------------------------------------------------------------

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")


def _split_key(dotted: str, src: str) -> list[str | int]:
    """``"targets[1].legs[0].speed_mps"`` -> ``["targets", 1, "legs", 0, "speed_mps"]``."""
    steps: list[str | int] = []
    for part in dotted.split("."):
        m = _STEP.fullmatch(part)
        if m is None:
            raise ScenarioError(
                f"{src}: {dotted!r}: not a key path (like 'bias.range_sigma_m' or "
                "'sensors[0].speed_mps')",
                source=src, key=dotted,
            )
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return steps


def _fmt_steps(steps: list[str | int]) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def with_overrides(scn: Scenario, /, **overrides: Any) -> Scenario:
    """A new, validated scenario with some values replaced.

    Keys are dotted key paths with FILE keys and units, values in file units::

        with_overrides(scn, **{"bias.range_sigma_m": 3.0,
                               "noise.azimuth_sigma_mrad": 1.0,
                               "sensors[1].bearing_deg": 170.0,
                               "targets[0].legs[2].speed_mps": 5.0})

    A whole table or array may be replaced too (``"targets": [...]``). Raises
    ``ScenarioError`` (source ``"<source_path> + overrides"``) for an unknown key path or
    a value the loader would refuse, including cross-field rules.
    """
    src = f"{scn.source_path or '<Scenario>'} + overrides"
    data = scenario_to_dict(scn)
    for dotted, value in overrides.items():
        steps = _split_key(dotted, src)
        node: Any = data
        for depth, step in enumerate(steps):
            here = _fmt_steps(steps[: depth + 1])
            last = depth == len(steps) - 1
            if isinstance(step, int):
                if not isinstance(node, list) or not 0 <= step < len(node):
                    n = len(node) if isinstance(node, list) else 0
                    raise ScenarioError(
                        f"{src}: {here}: no such entry ({_fmt_steps(steps[:depth])} has {n})",
                        source=src, key=here,
                    )
            else:
                if not isinstance(node, dict) or step not in node:
                    allowed = list(node) if isinstance(node, dict) else []
                    close = difflib.get_close_matches(step, allowed, n=1, cutoff=0.6)
                    if close:
                        hint = f"did you mean {close[0]!r}?"
                    elif isinstance(node, list):
                        hint = "an array: give an index like [0]"
                    else:
                        hint = "allowed: " + ", ".join(allowed)
                    raise ScenarioError(
                        f"{src}: {here}: unknown key ({hint})", source=src, key=here
                    )
            if last:
                node[step] = value
            else:
                node = node[step]
    # terrain.path is already absolute in ``data``; a relative override resolves against
    # the folder of the scenario file, as in the file itself.
    base = os.path.dirname(os.path.abspath(scn.source_path)) if scn.source_path else None
    new = parse_scenario(data, src, base_dir=base)
    return dataclasses.replace(new, source_path=scn.source_path)


def key_spec(dotted: str) -> KeySpec:
    """The KeySpec of a dotted file key path, e.g. for a slider's range and unit.

    Array indices are optional: ``"sensors[0].speed_mps"`` and ``"sensors.speed_mps"``
    give the same KeySpec.
    """
    cls: type = Scenario
    spec: KeySpec | None = None
    for step in _split_key(dotted, "key_spec"):
        if isinstance(step, int):
            continue
        if cls is None:
            raise KeyError(dotted)
        by_key = {s.key: s for _, s in _specs(cls)}
        if step not in by_key:
            raise KeyError(dotted)
        spec = by_key[step]
        cls = spec.cls
    if spec is None:
        raise KeyError(dotted)
    return spec
