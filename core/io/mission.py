"""A recorded mission (decoded STANAG 4607 files) as the estimator's input: one ``World`` and
one Monte-Carlo "run" of ``Measurements``.

``recorded_mission(files, scn, scenario_world, survey)`` (the facade's ``api.load_dwells``):

* **Sensors.** Each platform (P8 platform ID, across all files) is one sensor, its dwells in
  time order; the world's dwells are every platform's, ordered by time (then platform), as
  ``simulation.build_world`` orders a scenario's. Sensor position, velocity and ENU rotation
  come from D7-D9 and D15-D17 (``core.io.measurements``): the reported position, as the
  estimator uses it.
* **Times.** t = 0 s is the midnight (UTC) of the earliest mission reference date (M5-M7).
  The scenario's ``[time]`` is kept where it covers every dwell, else set to the data's span.
* **Measurements.** Every report becomes (r, theta, rdot) with its sigmas
  (``measurements.platform_measurements``: per report, else the job definition's nominal
  J21-J23, else the scenario's ``[noise]``). The estimator takes one R for every report: the
  scenario's ``[noise]`` is replaced by the median of the reports' sigmas (a note says so).
* **Labels.** A report whose truth tag D32.17 is 1..T names scenario target D32.17 - 1
  (static movers first, then moving targets, as ``export`` numbers them) and fills that target's
  column of ``z_biased`` / ``detected``; every other report (no tag, entity 0, beyond T, or a
  second report of a target in one dwell) is a false report (``false_z``): unlabelled, as
  clutter, so the gnn / mht trackers see every report. The oracle association uses the tags.
* **Truth.** None: ``z_unbiased``, ``bias_true`` and the world's truth arrays are NaN, so the
  modes that need truth (``no_bias``) are refused and HTLE, NEES and GOSPA against truth are
  NaN (``RecordedResults`` leaves out the bound and says why).
* **Survey.** ``read_survey`` of a ``--survey`` TOML file (``export.survey_toml`` writes one):
  each point names a static mover by its truth tag (or name); its latitude, longitude (and
  height) become ``survey_en_m``; static movers without a point are NaN.
* **Region.** The scenario's terrain and roads: every report must lie on its terrain grid, else
  the mission is refused with the distance from the region centre (a terrain for foreign data
  is not built here).
"""
from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass

import numpy as np

from core.geometry import geodesy
from core.io.measurements import platform_measurements
from core.io.stanag4607_fields import DwellFileError
from core.models.bias_dynamics import N_BIAS
from core.models.world import World
from core.simulation import Measurements

__all__ = ["MAX_SURVEY_BYTES", "MAX_SURVEY_POINTS", "RecordedMission", "Survey", "read_survey", "recorded_mission"]

MAX_SURVEY_BYTES = 1 << 20
"""Largest survey file read (bytes)."""
MAX_SURVEY_POINTS = 10_000
"""Most points a survey file may hold."""
SIGMA_AGREEMENT = 1e-3
"""The scenario's ``[noise]`` sigma is kept where the reports' median is within this fraction of
it: the fields' steps (1 cm, 1 cm/s, and D32.13's 1 dm over a 10-100 km range, 1e-6 to 1e-5 of
a 2 mrad azimuth sigma) move the median by less, so a file the scenario exported gives back its R."""
_EPOCH = 719163  # date(1970, 1, 1).toordinal()
_SURVEY_KEYS = {"name", "truth_tag", "lat_deg", "lon_deg", "height_m", "sigma_m"}


@dataclass(frozen=True, eq=False)
class Survey:
    """Surveyed points matched to the scenario's static movers."""

    source: str
    en_m: np.ndarray
    """(T, 2) region-frame position of each target's point; NaN for a target without one."""
    sigma_m: np.ndarray
    """(T,) the point's sigma per horizontal axis (m); NaN without one."""


@dataclass(frozen=True, eq=False)
class RecordedMission:
    """A recorded mission ready for ``api.estimate``: its world, its one run of measurements
    and the scenario adapted to it (``[noise]`` from the reports' sigmas, ``[time]`` from the
    data where the scenario's does not cover it, the survey sigma from the survey)."""

    world: World
    meas: Measurements
    scenario: object
    sources: tuple[str, ...]
    platform_ids: tuple[str, ...]
    reference_s: float
    """UTC seconds since 1970 of t = 0 s (the earliest reference date's midnight)."""
    labelled_reports: int
    """Reports whose truth tag names a scenario target."""
    unlabelled_reports: int
    """Reports put with the false reports (no tag naming a target)."""
    surveyed: np.ndarray
    """(T,) bool: the target has a surveyed point."""
    notes: tuple[str, ...]


@dataclass
class _Sensor:
    """One platform's dwells (K_p) and reports (N_p), from every file that holds it, in time order."""

    t_s: np.ndarray
    X_s: np.ndarray
    V_s: np.ndarray
    R_s: np.ndarray
    lla: np.ndarray
    where: list
    """Per dwell (source, packet, segment)."""
    z: np.ndarray
    sigma: np.ndarray
    entity: np.ndarray
    dwell: np.ndarray
    """Row of each report's dwell in this platform's dwells."""
    X_t: np.ndarray


def recorded_mission(files, scn, scenario_world: World, survey: Survey | None = None) -> RecordedMission:
    """The mission of ``files`` (a sequence of decoded ``DwellFile``) in scenario ``scn``, whose
    own world (``api.prepare(scn)``) gives the terrain, the targets and their roads."""
    files = list(files)
    if not files:
        raise ValueError("--dwells: give at least one .4607 file")
    frame = scenario_world.frame
    reference_s = _reference_s(files)
    sensors = _gather(files, reference_s)
    if not sensors:
        raise DwellFileError(files[0].source, "platforms", 0, "the files hold no dwell of any platform")
    beyond = sum(_check_region(sensor, frame, scn) for sensor in sensors.values())
    ids = tuple(sensors)
    parts = list(sensors.values())
    t = np.concatenate([s.t_s for s in parts])
    s_of = np.concatenate([np.full(s.t_s.size, i) for i, s in enumerate(parts)])
    order = np.lexsort((s_of, t))
    K, T = t.size, scenario_world.n_targets
    cat = lambda name: np.concatenate([getattr(s, name) for s in parts])  # noqa: E731
    X_s, V_s, R_s, lla = cat("X_s")[order], cat("V_s")[order], cat("R_s")[order], cat("lla")[order]
    world = World(
        frame=frame, target_names=scenario_world.target_names, is_static=scenario_world.is_static,
        sensor_names=ids, orbits=(), paths=scenario_world.paths, dwell_t_s=t[order], dwell_sensor=s_of[order],
        sensor_ecef=X_s, sensor_vel_ecef=V_s, sensor_lla=lla, sensor_R_enu_ecef=R_s,
        truth_en_m=np.full((K, T, 2), np.nan), truth_ven_mps=np.full((K, T, 2), np.nan),
        truth_ecef=np.full((K, T, 3), np.nan), truth_vel_ecef=np.full((K, T, 3), np.nan),
        truth_lla=np.full((K, T, 3), np.nan), truth_map_offset_m=np.full((K, T), np.nan),
    )
    _seed_derived(world)
    row_of = np.empty(K, np.int64)
    row_of[order] = np.arange(K)  # global dwell row of each (platform-ordered) dwell
    offsets = np.concatenate([[0], np.cumsum([s.t_s.size for s in parts])])
    dwell = np.concatenate([s.dwell + offsets[i] for i, s in enumerate(parts)])
    meas, labelled, dropped = _measurements(world, row_of[dwell], cat("z"), cat("entity"), cat("X_t"), survey)
    scenario, notes = _adapted_scenario(scn, world, cat("sigma"), survey, files)
    if beyond:
        notes.append(f"{beyond} reports beyond the edge of the scenario's terrain left out")
    if dropped > beyond:
        notes.append(f"{dropped - beyond} reports without a height (D32.6) or range rate left out")
    n_rep = int(dwell.size - dropped)
    notes.insert(0, f"recorded data: {len(ids)} platform{'s' * (len(ids) != 1)} ({', '.join(ids)}), {K} dwells, "
                 f"{n_rep} reports ({labelled} with a truth tag naming a scenario target, {n_rep - labelled} "
                 f"unlabelled, as clutter) inside the terrain of scenario {scn.info.name!r}")
    notes.append("no truth in recorded data: no_bias is not run; HTLE, track and bias NEES, GOSPA and the "
                 "bound (pcrlb_m) are left empty")
    surveyed = np.isfinite(meas.survey_en_m[0, :, 0])
    return RecordedMission(world, meas, scenario, tuple(f.source for f in files), ids, reference_s, labelled,
                           n_rep - labelled, surveyed, tuple(notes))


def _reference_s(files) -> float:
    days = [m.reference_date.toordinal() for f in files for p in f.platforms.values() for m in p.missions]
    return float(min(days) - _EPOCH) * 86400.0 if days else 0.0


def _gather(files, reference_s: float) -> dict[str, _Sensor]:
    """Every platform's dwells and reports, by platform ID across the files, with the reports'
    (r, theta, rdot) recomputed (``platform_measurements``)."""
    chunks: dict[str, list] = {}
    for f in files:
        for pid, p in f.platforms.items():
            d = p.dwells
            if len(d) == 0:
                continue
            bad = ~(np.isfinite(d.sensor_track_rad) & np.isfinite(d.sensor_speed_mps))
            if bad.any():
                k = int(np.argmax(bad))
                raise DwellFileError(f.source, "D15/D16 sensor track and speed", "not sent",
                                     f"needed for the range rate (platform {pid!r}, dwell {k})",
                                     packet=int(d.packet_index[k]), segment=int(d.segment_index[k]))
            m = platform_measurements(p)
            lla = np.stack([d.sensor_lat_rad, d.sensor_lon_rad, d.sensor_height_m], axis=-1)
            where = [(f.source, int(a), int(b)) for a, b in zip(d.packet_index, d.segment_index, strict=True)]
            chunks.setdefault(pid, []).append((d.time_s - reference_s, m, lla, where))
    return {pid: _joined(parts) for pid, parts in chunks.items()}


def _joined(parts) -> _Sensor:
    """One platform's chunks (one per file) joined, its dwells in time order."""
    t = np.concatenate([c[0] for c in parts])
    order = np.argsort(t, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    start = np.concatenate([[0], np.cumsum([c[0].size for c in parts])])
    dwell = np.concatenate([c[1].dwell + start[i] for i, c in enumerate(parts)])
    where = [w for c in parts for w in c[3]]
    cat = lambda get: np.concatenate([get(c) for c in parts])  # noqa: E731
    return _Sensor(t[order], cat(lambda c: c[1].sensor_ecef)[order], cat(lambda c: c[1].sensor_vel_ecef)[order],
                   cat(lambda c: c[1].sensor_R_enu_ecef)[order], cat(lambda c: c[2])[order],
                   [where[i] for i in order], cat(lambda c: c[1].z), cat(lambda c: c[1].sigma),
                   cat(lambda c: c[1].truth_entity), rank[dwell], cat(lambda c: c[1].target_ecef))


REGION_INSIDE_SHARE = 0.5
"""A platform whose reports lie on the scenario's terrain grid less often than this is refused;
above it, the reports beyond the grid's edge (clutter near a corner) are left out."""


def _check_region(sensor: _Sensor, frame, scn) -> int:
    """The platform's reports on the scenario's terrain grid: those beyond its edge get NaN
    measurements (left out, counted); a platform mostly outside is refused with one line naming
    the file and the distance. Returns the number left out."""
    X_t = sensor.X_t
    if X_t.size == 0:
        return 0
    lla = geodesy.ecef2lla(X_t)
    inside = frame.terrain.contains(lla[:, 0], lla[:, 1]) | ~np.isfinite(lla[:, 0])
    if inside.mean() >= REGION_INSIDE_SHARE:
        sensor.z[~inside] = np.nan
        return int((~inside).sum())
    i = int(np.argmax(~inside))
    source, packet, segment = sensor.where[int(sensor.dwell[i])]
    d_km = float(np.linalg.norm(frame.horizontal(X_t[i]))) / 1000.0
    raise DwellFileError(source, "D32.2/D32.3 report location",
                         f"{np.degrees(lla[i, 0]):.5f} deg, {np.degrees(lla[i, 1]):.5f} deg",
                         f"{d_km:.1f} km from the centre of scenario {scn.info.name!r}, outside its terrain "
                         f"({scn.terrain.extent_m / 2000:.1f} km half side), as {(~inside).mean():.0%} of the "
                         "platform's reports; give a --scenario whose region and terrain cover the data (a terrain "
                         "for foreign data is not built)", packet=packet, segment=segment)


def _seed_derived(world: World) -> None:
    """The world's derived tables that the simulation computes from truth and orbits, from the
    data instead: no road truth (NaN), the sensors' ground tracks at every dwell (a sensor's
    position between its own dwells interpolated in time; in a turn outside its dwells' span and
    in gaps of more than twice its usual revisit), and the bias Jacobians (``_RecordedJacobians``)."""
    K, T = world.dwell_t_s.size, len(world.paths)
    world.derived("truth_road_state", lambda: np.full((K, T, 2), np.nan))

    def tracks():
        en = world.frame.horizontal(world.sensor_ecef)
        pos, turn = np.empty((K, world.n_sensors, 3)), np.ones((K, world.n_sensors), bool)
        for s in range(world.n_sensors):  # a few sensors
            own = world.dwell_sensor == s
            t = world.dwell_t_s[own]
            for c, v in enumerate((en[own, 0], en[own, 1], world.sensor_lla[own, 2])):
                pos[:, s, c] = np.interp(world.dwell_t_s, t, v)
            # "in a turn": before its first dwell, after its last, or inside a gap of more than
            # twice its usual revisit (a sensor in a turn reports nothing)
            i = np.clip(np.searchsorted(t, world.dwell_t_s), 1, max(t.size - 1, 1))
            gap = t[i] - t[i - 1] if t.size > 1 else np.zeros(K)
            usual = np.median(np.diff(t)) if t.size > 1 else 0.0
            turn[:, s] = (world.dwell_t_s < t[0]) | (world.dwell_t_s > t[-1]) | (gap > 2 * usual)
            turn[own, s] = False
        return pos, turn

    world.derived("sensor_positions", tracks)
    world.derived("bias_jacobians", lambda: _RecordedJacobians(world))


class _RecordedJacobians(dict):
    """``measurement.bias_jacobians``' per-dwell cache for a recorded world, which has no orbits
    to place the sensors with: an entry is computed when first asked for (``in``), each sensor
    where the data put it at that time (its reported positions interpolated between its own
    dwells, held beyond them), at the targets' (NaN) truth and the region centre."""

    def __init__(self, world: World):
        super().__init__()
        self.world = world

    def __contains__(self, k) -> bool:
        if not super().__contains__(k):
            self[k] = self._jacobian(int(k))
        return True

    def _jacobian(self, k: int) -> np.ndarray:
        from core.models.measurement import bias_ground_jacobian

        w = self.world
        X_s = np.empty((w.n_sensors, 3))
        for s in range(w.n_sensors):  # a few sensors
            own = w.dwell_sensor == s
            X_s[s] = [np.interp(w.dwell_t_s[k], w.dwell_t_s[own], w.sensor_ecef[own, c]) for c in range(3)]
        lla = geodesy.ecef2lla(X_s)
        R_s = geodesy.R_enu_ecef(lla[:, 0], lla[:, 1])
        pts = np.concatenate([w.truth_ecef[k], w.frame.ground(np.zeros(2))[0][None]])  # (T + 1, 3)
        return bias_ground_jacobian(pts[None], X_s[:, None], R_s[:, None], w.frame)


def _measurements(world: World, dwell, z, entity, X_t, survey: Survey | None):
    """One run of measurements: labelled reports in their target's column, the rest as false
    reports; returns (Measurements, labelled count, dropped count)."""
    K, T, S = world.dwell_t_s.size, world.n_targets, world.n_sensors
    ok = np.all(np.isfinite(z), axis=-1)
    dropped = int((~ok).sum())
    dwell, z, entity, X_t = dwell[ok], z[ok], entity[ok], X_t[ok]
    z_b = np.full((K, 1, T, 3), np.nan)
    detected = np.zeros((K, 1, T), bool)
    target = np.where((entity >= 1) & (entity <= T), entity - 1, -1)
    labelled = np.zeros(dwell.size, bool)
    tagged = np.flatnonzero(target >= 0)
    _, first = np.unique(dwell[tagged] * T + target[tagged], return_index=True)
    first = tagged[first]  # the first report of each target in each dwell; a second one is a false report
    labelled[first] = True
    detected[dwell[first], 0, target[first]] = True
    z_b[dwell[first], 0, target[first]] = z[first]
    rest = np.flatnonzero(~labelled)
    rest = rest[np.argsort(dwell[rest], kind="stable")]
    counts = np.bincount(dwell[rest], minlength=K)
    F = int(counts.max(initial=0))
    slot = np.arange(rest.size) - np.concatenate([[0], np.cumsum(counts)])[dwell[rest]]
    false_z = np.full((K, 1, F, 3), np.nan)
    false_en = np.full((K, 1, F, 2), np.nan)
    false_valid = np.zeros((K, 1, F), bool)
    false_z[dwell[rest], 0, slot] = z[rest]
    false_en[dwell[rest], 0, slot] = world.frame.horizontal(X_t[rest]) if rest.size else np.zeros((0, 2))
    false_valid[dwell[rest], 0, slot] = True
    survey_en = np.full((1, T, 2), np.nan) if survey is None else survey.en_m[None].copy()
    meas = Measurements(z_biased=z_b, z_unbiased=np.full_like(z_b, np.nan), detected=detected,
                        bias_true=np.full((K, 1, S, N_BIAS), np.nan), survey_en_m=survey_en, false_z=false_z,
                        false_valid=false_valid, false_en_m=false_en)
    return meas, int(labelled.sum()), dropped


def _adapted_scenario(scn, world: World, sigma: np.ndarray, survey: Survey | None, files):
    """The scenario with ``[noise]`` from the reports' sigmas (median), ``[time]`` from the
    data where the scenario's does not cover it, and the survey sigma from the survey."""
    from core.scenario import ScenarioError, with_overrides

    notes, keys = [], {}
    noise = scn.noise
    median = np.array([np.nanmedian(sigma[:, c]) if np.isfinite(sigma[:, c]).any() else np.nan for c in range(3)])
    given = (noise.range_sigma_m, noise.azimuth_sigma_rad, noise.range_rate_sigma_mps)
    names = (("noise.range_sigma_m", 1.0), ("noise.azimuth_sigma_mrad", 1e3), ("noise.range_rate_sigma_mps", 1.0))
    for (key, scale), m, g in zip(names, median, given, strict=True):
        if np.isfinite(m) and abs(m - g) > SIGMA_AGREEMENT * g:
            keys[key] = float(m * scale)
    if keys:
        notes.append("measurement sigmas from the reports (median; the estimator takes one R for every report): "
                     + ", ".join(f"{k} = {v:.6g}" for k, v in keys.items()))
    t0, t1 = float(world.dwell_t_s[0]), float(world.dwell_t_s[-1])
    tm = scn.time
    if not (tm.track_start_s <= t0 and t1 <= tm.end_s):
        start, end = math.floor(t0), max(math.ceil(t1), math.floor(t0) + 1)
        keys.update({"time.track_start_s": start, "time.start_s": start, "time.end_s": end})
        notes.append(f"time window from the data: {start}-{end} s after the reference midnight (the scenario's "
                     f"{tm.track_start_s:g}-{tm.end_s:g} s does not cover the dwells)")
    if survey is not None and np.isfinite(survey.sigma_m).any():
        s = float(np.nanmax(survey.sigma_m))
        if s != scn.fiducials.survey_sigma_m:
            keys["fiducials.survey_sigma_m"] = s
            notes.append(f"fiducials.survey_sigma_m = {s:g} from {survey.source} (the largest of its points)")
    try:
        return (with_overrides(scn, **keys) if keys else scn), notes
    except ScenarioError as exc:
        raise DwellFileError(files[0].source, "the data's sigmas or times", ", ".join(keys),
                             f"not a valid scenario: {' '.join(str(exc).split())}") from None


def read_survey(path, world: World, source: str | None = None) -> Survey:
    """Surveyed points from a TOML file of ``[[points]]`` tables (``export.survey_toml`` writes
    one): ``truth_tag`` (the static mover's D32.17 entity, index + 1) or ``name`` (a static
    mover's name), ``lat_deg``, ``lon_deg`` (WGS-84), optional ``height_m`` (ellipsoidal; the
    terrain's there when absent, it does not enter the region-frame position) and ``sigma_m``.
    Every refusal one line naming the file, the point, the key and what is allowed."""
    source = os.fspath(path) if source is None else source
    try:
        size = os.path.getsize(path)
        if size > MAX_SURVEY_BYTES:
            raise DwellFileError(source, "size", f"{size} bytes", f"a survey file is at most {MAX_SURVEY_BYTES} bytes")
        with open(path, "rb") as fh:
            data = tomllib.loads(fh.read().decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DwellFileError(source, "TOML", "unreadable", " ".join(str(exc).split())) from None
    return parse_survey(data, world, source)


def parse_survey(data: dict, world: World, source: str) -> Survey:
    """``read_survey`` of already-parsed TOML."""
    points = data.get("points")
    extra = set(data) - {"points"}
    if extra:
        raise DwellFileError(source, sorted(extra)[0], "a key", "a survey file holds only [[points]] tables")
    if not isinstance(points, list) or not points or not all(isinstance(p, dict) for p in points):
        raise DwellFileError(source, "points", "missing", "one or more [[points]] tables")
    if len(points) > MAX_SURVEY_POINTS:
        raise DwellFileError(source, "points", len(points), f"at most {MAX_SURVEY_POINTS}")
    T = world.n_targets
    static = {world.target_names[j]: int(j) for j in world.static_index}
    en, sigma = np.full((T, 2), np.nan), np.full(T, np.nan)
    for i, p in enumerate(points):
        where = f"points[{i}]"
        bad = set(p) - _SURVEY_KEYS
        if bad:
            raise DwellFileError(source, f"{where}.{sorted(bad)[0]}", "a key",
                                 f"allowed: {', '.join(sorted(_SURVEY_KEYS))}")
        j = _survey_target(p, where, static, T, source)
        lat = _number(p, "lat_deg", where, source, -90.0, 90.0)
        lon = _number(p, "lon_deg", where, source, -180.0, 360.0)
        s = _number(p, "sigma_m", where, source, 0.0, 1e4, default=np.nan)
        lat_r, lon_r = np.radians(lat), np.radians(lon)
        if not world.frame.terrain.contains(lat_r, lon_r):
            raise DwellFileError(source, f"{where}.lat_deg/lon_deg", f"{lat:g}, {lon:g}",
                                 "a point on the scenario's terrain grid")
        h = float(world.frame.terrain.height_ellipsoid_m(lat_r, lon_r))
        h = _number(p, "height_m", where, source, -1000.0, 10000.0, default=h)
        if np.isfinite(en[j, 0]):
            raise DwellFileError(source, where, world.target_names[j], "one point per static mover; named twice")
        en[j] = world.frame.horizontal(geodesy.lla2ecef(np.array([lat_r, lon_r, h])))
        sigma[j] = s
    return Survey(source, en, sigma)


def _survey_target(p: dict, where: str, static: dict, T: int, source: str) -> int:
    tag, name = p.get("truth_tag"), p.get("name")
    if tag is not None:
        if isinstance(tag, bool) or not isinstance(tag, int) or (tag - 1) not in static.values():
            raise DwellFileError(source, f"{where}.truth_tag", tag, "the truth tag (index + 1) of a static mover: "
                                 + ", ".join(str(j + 1) for j in static.values()))
        return tag - 1
    if not isinstance(name, str) or name not in static:
        raise DwellFileError(source, f"{where}.name", name, "a static mover's name: " + ", ".join(static)
                             + " (or give truth_tag)")
    return static[name]


def _number(p: dict, key: str, where: str, source: str, lo: float, hi: float, default=None) -> float:
    """p[key] as a float in [lo, hi]; ``default`` where the key is absent (required without one)."""
    if key not in p:
        if default is None:
            raise DwellFileError(source, f"{where}.{key}", "missing", f"a number in [{lo:g}, {hi:g}]")
        return float(default)
    v = p[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise DwellFileError(source, f"{where}.{key}", v, f"a number in [{lo:g}, {hi:g}]")
    return float(v)
