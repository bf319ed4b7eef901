"""The scenario tables as frozen dataclasses in SI units: ``_Spec`` (validation on construction,
docstrings generated from the fields' KeySpec), one dataclass per table (``ScenarioInfo`` ...
``TargetSpec``), the whole ``Scenario`` and its cross-field rules (``_cross_check``). Reading and
writing files is core.scenario.io."""

from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass, fields
from typing import Any

from core.errors import ScenarioError
from core.errors import show_value as _show
from core.scenario.keys import _array, _float, _fmt_bound, _has_default, _int, _path, _specs, _str, _table, _to_file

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
    coast_ramp_rate_per_s: float = _float(
        "coast_ramp_rate_per_s", "1/s", "[0, 1]",
        "Coasting noise: speed ramps per second of constant-speed driving, a track without a report "
        "takes (0: off)",
        default=0.0,
    )
    coast_accel_mps2: float = _float(
        "coast_accel_mps2", "m/s^2", "[0, 10]", "Coasting noise: the ramps' acceleration", default=0.0,
    )
    coast_ramp_s: float = _float(
        "coast_ramp_s", "s", "[0, 1000]", "Coasting noise: a ramp's duration |dv| / a", default=0.0,
    )
    coupled_reprocess_dwells: int = _int(
        "coupled_reprocess_dwells", "[0, 63]",
        "Coupled estimator (oracle): dwells kept to run a recognised speed ramp again from its onset (0: off)",
        default=12,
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
