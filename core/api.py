"""The facade of ``core``: what the command line and the dashboard call, and nothing else.

    scn = load_scenario("scenarios/paper_eds1.toml")
    res = run(scn, modes=PAPER_MODES, runs=20, seed=1)
    res.summary()            # pandas DataFrame: mode, target, rms_htle_m, runs
    res.write("out/")        # summary.csv, htle.csv, measurements.csv, tracks.csv, biases.csv, htle.png

``Results`` and its tables, figure and files are ``core.evaluation`` (results, tables, plots,
files), the bias Jacobians ``core.models.measurement.bias_jacobians``: re-exported here.
"""
from __future__ import annotations

import importlib.resources
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core import planning
from core.budget import check_coupled, check_run, check_scenario
from core.estimation.bias_estimators import DecoupledBiasEKF
from core.estimation.loop import run_estimation
from core.estimation.modes import (
    ALL_SINGLE_MODES,
    COUPLED_MODES,
    FIDUCIAL_SOURCES,
    MODE_STYLES,
    PAPER_MODES,
    REFERENCE_MODES,
    Mode,
    ModeStyle,
    ignored_inputs,
    mode_style,
    parse_mode,
)
from core.estimation.parameters import FilterSettings, filter_settings
from core.estimation.results import EstimationResult, GospaSeries, TrackerResult, TrackView
from core.estimation.threads import measurements_of_runs, merge_runs, run_side_by_side, run_slices, side_by_side_safe
from core.evaluation.explain import (
    AzimuthEffect,
    BiasCycle,
    SettingsNumbers,
    added_in_quadrature_m,
    azimuth_effect,
    bias_comp_sigmas,
    bias_cycle,
    cycle_modes,
    ground_displacement_m,
    settings_numbers,
)
from core.evaluation.joint_dwell import JointDwell
from core.evaluation.metrics import GOSPA_CUTOFF_M, lesson_dwell
from core.evaluation.results import Results
from core.evaluation.spikes import SPIKE_MIN_RATIO, Spike, detect_spikes
from core.evaluation.sweep_table import read_sweep_table
from core.evaluation.tables import BANDS, PAPER_FIGURE4_M, figure4_table, figure4_target
from core.geometry.geodesy import lla2ecef
from core.geometry.platforms import platform_ecef, sensor_ground_tracks
from core.models.bias_dynamics import BIAS_COMPONENTS, bias_prior
from core.models.measurement import bias_jacobians
from core.planning import CELLS_RANGE as PLAN_CELLS_RANGE
from core.planning import MAX_REFLECTORS as PLAN_MAX_REFLECTORS
from core.planning import MONTE_CARLO_MODE as PLAN_MONTE_CARLO_MODE
from core.planning import PLAN_MODES, PLAN_NODES, ReflectorChoice, ReflectorMap, plan_kind, with_reflectors
from core.scenario import (
    ASSOCIATIONS,
    MAX_SCENARIO_BYTES,
    Scenario,
    ScenarioError,
    key_spec,
    load_scenario,
    loads_scenario,
    scenario_to_dict,
    scenario_to_toml,
    with_overrides,
)
from core.scenario.edits import add_static_mover, move_orbit, move_static_mover, remove_static_mover
from core.simulation import Measurements, World, build_world, simulate
from core.tracking.oracle import OracleAssociation
from core.tracking.track_management import CONFIRMED, TENTATIVE

__all__ = [
    "PAPER_MODES", "COUPLED_MODES", "PAPER_FIGURE4_M", "Results", "Scenario", "ScenarioError", "load_scenario",
    "scenario_to_toml", "with_overrides", "parse_modes", "prepare", "run", "reproduce", "set_compute_threads",
    "DEFAULT_SCENARIO", "SCENARIO_DIR", "list_scenarios", "parse_scenario_text", "scenario_values", "key_spec",
    "BIAS_COMPONENTS", "GOSPA_CUTOFF_M", "SceneGeometry", "scene_geometry", "ignored_inputs", "sensor_positions",
    "bias_jacobians",
    "ASSOCIATIONS", "CONFIRMED", "TENTATIVE", "MAX_SCENARIO_BYTES", "figure4_target", "figure4_table", "BANDS",
    "estimate", "ALL_SINGLE_MODES", "FIDUCIAL_SOURCES", "MODE_STYLES", "ModeStyle", "mode_style",
    "EstimationResult", "TrackerResult", "TrackView", "GospaSeries", "report_html", "write_report",
    "read_sweep_table", "model_motion_consistency", "track_nees_figures", "lesson_dwell", "joint_dwell", "JointDwell",
    "REFERENCE_MODES", "bias_cycle", "BiasCycle", "cycle_modes", "settings_numbers", "SettingsNumbers",
    "bias_comp_sigmas", "ground_displacement_m", "azimuth_effect", "AzimuthEffect", "detect_spikes", "Spike",
    "SPIKE_MIN_RATIO", "added_in_quadrature_m",
    "export_4607", "load_dwells", "run_recorded", "RECORDED_MODES", "MAX_DWELL_FILE_BYTES", "decode_dwells",
    "recorded_modes", "recorded_scene_geometry", "modes_to_compute",
    "add_static_mover", "move_static_mover", "remove_static_mover", "move_orbit",
    "reflector_map", "ReflectorMap", "choose_reflectors", "ReflectorChoice", "with_reflectors", "plan_kind",
    "PLAN_CELLS_RANGE", "PLAN_MAX_REFLECTORS", "PLAN_MONTE_CARLO_MODE", "PLAN_NODES", "PLAN_MODES",
]

#: The default scenarios and the example sweeps: the package data ``core/scenario_files`` of an
#: installed wheel (setup.py ships the top-level scenarios/ folder there), else the checkout's
#: ``scenarios/`` beside core/ (an editable install, a source tree).
_SHIPPED_SCENARIOS = Path(str(importlib.resources.files("core") / "scenario_files"))
SCENARIO_DIR = (_SHIPPED_SCENARIOS if _SHIPPED_SCENARIOS.is_dir()
                else Path(__file__).resolve().parent.parent / "scenarios")
DEFAULT_SCENARIO = SCENARIO_DIR / "paper_eds1.toml"


def list_scenarios(folder=SCENARIO_DIR) -> list[Path]:
    """The scenario files (``*.toml``) of a folder, sorted by name."""
    return sorted(Path(folder).glob("*.toml"))


def parse_scenario_text(text: str | bytes, source: str = "<upload>", base_dir=SCENARIO_DIR,
                        terrain_dir=None) -> Scenario:
    """A validated scenario from TOML text (e.g. an uploaded file); ScenarioError says what is wrong.

    Relative terrain paths resolve against ``base_dir``. The loader's limits apply: at most
    ``MAX_SCENARIO_BYTES``, nesting, string lengths, and the resource budget (``core.budget``).

    terrain_dir : where a ``terrain.source = "file"`` may point, for text from an untrusted
    source (the dashboard's upload passes ``SCENARIO_DIR``): a path outside it is refused before
    the file is touched, so an upload cannot probe the server's files.
    """
    scn = loads_scenario(text, source, base_dir=base_dir)
    if terrain_dir is not None and scn.terrain.source == "file":
        root = Path(terrain_dir).resolve()
        path = Path(scn.terrain.path).resolve()
        if root != path and root not in path.parents:
            raise ScenarioError(f"{scn.source_path}: terrain.path: must name a file inside the scenarios folder "
                                f"of the server ({root.name}/) for an uploaded scenario", source=source,
                                key="terrain.path")
    return scn


def scenario_values(scn: Scenario) -> dict:
    """The scenario in file units as a nested dict (what a TOML file holds)."""
    return scenario_to_dict(scn)


def parse_modes(text_or_list) -> tuple[Mode, ...]:
    """Modes from "a,b,c" or a list of names; ValueError names the bad one."""
    names = text_or_list.split(",") if isinstance(text_or_list, str) else list(text_or_list)
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise ValueError("modes: empty; give at least one mode")
    modes = tuple(parse_mode(n) for n in names)
    seen = set()
    for m in modes:
        if m.name in seen:
            raise ValueError(f"mode {m.name!r} given twice")
        seen.add(m.name)
    return modes


class _WorldCache:
    """The worlds of the last few scenarios (least recently used first out), safe to share
    between threads (the dashboard's worker and its upload callback both prepare worlds).

    Keyed by the world's input tables themselves (frozen dataclasses, hashed and compared by
    value). A world is built outside the lock; when two threads build the same one at once,
    the first stored is the one both get, so ``Results.world is world`` holds."""

    def __init__(self, size: int = 8):
        self.size = size
        self._worlds: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get_or_build(self, key, build):
        with self._lock:
            w = self._worlds.get(key)
            if w is not None:
                self._worlds.move_to_end(key)
                return w
        w = build()
        with self._lock:
            w = self._worlds.setdefault(key, w)
            self._worlds.move_to_end(key)
            while len(self._worlds) > self.size:
                self._worlds.popitem(last=False)
            return w

    def __len__(self) -> int:
        with self._lock:
            return len(self._worlds)


_WORLDS = _WorldCache()


_WORLD_INPUTS = ("region", "terrain", "time", "sensors", "targets", "static_movers")
"""The scenario tables ``simulation.build_world`` reads: the world's cache key."""


def prepare(scn: Scenario) -> World:
    """Build (and cache by the tables it depends on) the deterministic world of a scenario."""
    def build():
        check_scenario(scn)  # the world's size is counted before it is built
        return build_world(scn)
    return _WORLDS.get_or_build(tuple(getattr(scn, name) for name in _WORLD_INPUTS), build)


def sensor_positions(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Every sensor at every dwell time: (K, S, 3) region-frame east, north of its ground track
    and altitude (m), and (K, S) in-turn flags (a sensor in a turn reports nothing)."""
    return world.derived("sensor_positions",
                         lambda: sensor_ground_tracks(world.orbits, world.frame.origin_lla, world.dwell_t_s))


@dataclass(frozen=True)
class SceneGeometry:
    """What a map of a scenario draws that does not change with the estimator (region frame, m).

    terrain_en_m : (Ny, Nx, 2) ground positions of a decimated grid of terrain posts
    terrain_height_m : (Ny, Nx) their heights above mean sea level
    orbit_en_m : per sensor (N, 2), one lap of its ground track; orbit_in_turn : per sensor (N,) bool
    orbit_altitude_m : per sensor
    static_en_m : (Ts, 2) true static-mover positions; static_names
    mover_path_en_m : per moving target (N, 2), its true path over the run; mover_names
    """

    terrain_en_m: np.ndarray
    terrain_height_m: np.ndarray
    orbit_en_m: tuple
    orbit_in_turn: tuple
    orbit_altitude_m: tuple
    sensor_names: tuple
    static_en_m: np.ndarray
    static_names: tuple
    mover_path_en_m: tuple
    mover_names: tuple


def scene_geometry(scn: Scenario, max_posts: int = 121) -> SceneGeometry:
    """The fixed geometry of a scenario's map; terrain decimated to at most max_posts a side.

    Built once per world and max_posts (it depends on nothing else)."""
    world = prepare(scn)
    return world.derived(("scene_geometry", max_posts), lambda: _scene_geometry(world, scn, max_posts))


def _scene_geometry(world: World, scn: Scenario, max_posts: int) -> SceneGeometry:
    frame, terr = world.frame, world.frame.terrain
    lat, lon = terr.lat_posts_rad, terr.lon_posts_rad
    lat = lat[np.unique(np.linspace(0, lat.size - 1, min(max_posts, lat.size)).round().astype(int))]
    lon = lon[np.unique(np.linspace(0, lon.size - 1, min(max_posts, lon.size)).round().astype(int))]
    LA, LO = np.meshgrid(lat, lon, indexing="ij")
    h = terr.height_msl_m(LA, LO)
    X = lla2ecef(np.stack([LA, LO, terr.height_ellipsoid_m(LA, LO)], axis=-1))
    en = frame.horizontal(X)
    orbit_en, orbit_turn, alt = [], [], []
    for orb in world.orbits:  # a few sensors
        t = orb.mid_leg_time_s + np.linspace(0.0, orb.period_s, 241)
        _, lla, in_turn, e = platform_ecef(orb, frame.origin_lla, t)
        orbit_en.append(e)
        orbit_turn.append(in_turn)
        alt.append(orb.altitude_m)
    t_run = np.linspace(scn.time.track_start_s, scn.time.end_s, 201)
    paths = tuple(p.sample(t_run)[0] for p in world.paths)
    si, mi = world.static_index, world.mover_index
    geometry = SceneGeometry(
        terrain_en_m=en, terrain_height_m=h, orbit_en_m=tuple(orbit_en), orbit_in_turn=tuple(orbit_turn),
        orbit_altitude_m=tuple(alt), sensor_names=world.sensor_names,
        static_en_m=world.truth_en_m[0, si], static_names=tuple(world.target_names[j] for j in si),
        mover_path_en_m=paths, mover_names=tuple(world.target_names[j] for j in mi),
    )
    return geometry


def _mode_input_key(scn: Scenario, mode: Mode) -> str:
    """What a mode's results depend on: the scenario without the inputs it ignores."""
    data = scenario_to_dict(scn)
    for dotted in ignored_inputs(mode):
        table, _, key = dotted.partition(".")
        if key:
            data.get(table, {}).pop(key, None)
        else:
            data.pop(table, None)
    return repr(data)


_LANE_FIELDS = ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "bias_est",
                "bias_sigma", "bias_P", "bias_nees", "bias_nis", "n_fiducials", "track_nees",
                "track_nees_position")


def _merge_lanes(modes, parts: list[EstimationResult], keep=None) -> EstimationResult:
    """One engine result with the modes in ``modes`` order, from results holding them.

    keep : names to take from the first part only (an earlier result with more modes)."""
    where = {m.name: (p, i) for p in parts[1:] for i, m in enumerate(p.modes)}
    where.update({m.name: (parts[0], i) for i, m in enumerate(parts[0].modes) if keep is None or m.name in keep})
    arrays = {}
    for f in _LANE_FIELDS:
        arrays[f] = np.stack([getattr(where[m.name][0], f)[:, where[m.name][1]] for m in modes], axis=1)
    seconds = {"engine": sum(p.seconds.get("engine", 0.0) for p in parts)}
    tracker = _merge_trackers(modes, parts, where) if any(p.tracker is not None for p in parts) else None
    return EstimationResult(modes=tuple(modes), seconds=seconds, tracker=tracker, **arrays)


def _merge_trackers(modes, parts, where) -> TrackerResult:
    """One tracker result (``TrackerResult``) with the modes in ``modes`` order, from parts that
    all ran the tracker (the coupled lanes and the others run in loops of their own)."""
    if any(p.tracker is None for p in parts):
        raise ValueError("cannot merge a tracker result with an oracle one")
    first = parts[0].tracker
    R = first.report_label.shape[1]

    def take(get, axis):
        return np.stack([np.take(get(where[m.name][0].tracker), where[m.name][1], axis=axis) for m in modes],
                        axis=axis)

    logs = []
    for new_lane, m in enumerate(modes):  # the fiducial log's problem = lane * R + run, renumbered
        p, lane = where[m.name]
        fid = p.tracker.fiducial_log
        rows = fid[fid[:, 1] // R == lane].copy()
        rows[:, 1] = new_lane * R + rows[:, 1] % R
        logs.append(rows)
    seconds: dict = {}
    for p in parts:
        for key, v in p.tracker.seconds.items():
            seconds[key] = seconds.get(key, 0.0) + v
    return TrackerResult(
        association=first.association,
        report_track=take(lambda t: t.report_track, 1), report_label=first.report_label,
        target_track=take(lambda t: t.target_track, 1), purity=take(lambda t: t.purity, 0),
        tracks_confirmed=take(lambda t: t.tracks_confirmed, 1), false_tracks=take(lambda t: t.false_tracks, 1),
        identity_switches=take(lambda t: t.identity_switches, 0),
        gospa=GospaSeries(**{f: take(lambda t, f=f: getattr(t.gospa, f), 1) for f in GospaSeries.__dataclass_fields__}),
        fiducial_updates=take(lambda t: t.fiducial_updates, 0),
        fiducials_from_false_reports=take(lambda t: t.fiducials_from_false_reports, 0),
        fiducials_from_false_tracks=take(lambda t: t.fiducials_from_false_tracks, 0),
        fiducial_log=np.concatenate(logs) if logs else first.fiducial_log[:0],
        view=TrackView(en=take(lambda t: t.view.en, 1), status=take(lambda t: t.view.status, 1),
                       uid=take(lambda t: t.view.uid, 1)),
        dropped=take(lambda t: t.dropped, 0), seconds=seconds)


def estimate(world: World, meas: Measurements, scn: Scenario, modes, covariance_runs: int = 1, progress=None,
             association: str | None = None, settings: FilterSettings | None = None,
             threads: int = 1) -> EstimationResult:
    """Every mode over every Monte-Carlo run of simulated measurements: the facade picks the
    association (``oracle``, ``gnn`` or ``mht``; None: the scenario's ``tracker.association``)
    and the bias estimator and hands them to the one dwell loop, each with the same filter
    settings (None: built here from the scenario and the world, ``filter_settings``).

    threads : Python threads for the dwell loops (oracle only; ``core.estimation.threads``):
    the estimator kinds side by side, and each kind's runs cut in slices when there are fewer
    kinds than threads. The same numbers as one thread, bit for bit."""
    association = scn.tracker.association if association is None else association
    if association not in ASSOCIATIONS:
        raise ValueError(f"association {association!r}: unknown; allowed: {', '.join(ASSOCIATIONS)}")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads = {threads!r}: must be an integer >= 1")
    modes = tuple(modes)
    settings = filter_settings(scn, world) if settings is None else settings
    # the modes by estimator, each kind in its own dwell loop, merged by lane: the coupled
    # estimator (one joint state per lane and run), the consider filter (Schmidt-Kalman tracks)
    # and the paper's decoupled bias EKF
    kinds = [kind for kind in ESTIMATOR_KINDS if any(estimator_kind(m) == kind for m in modes)]

    def loop(kind, meas_k, progress_k):
        lanes = tuple(m for m in modes if estimator_kind(m) == kind)
        build = STRATEGIES[("oracle" if association == "oracle" else "tracker", kind)]
        tracks, bias = build(world, meas_k, scn, settings, lanes, association, covariance_runs)
        return run_estimation(world, lanes, meas_k.n_runs, tracks, bias, covariance_runs=covariance_runs,
                              progress=progress_k)

    if threads > 1 and association == "oracle" and side_by_side_safe():
        slices = run_slices(meas.n_runs, -(-threads // len(kinds)))
        jobs = [(kind, a, b) for kind in kinds for a, b in slices]
        done = run_side_by_side([lambda p, j=j: loop(j[0], measurements_of_runs(meas, j[1], j[2]), p)
                                 for j in jobs], threads, progress)
        parts = [merge_runs([r for j, r in zip(jobs, done, strict=True) if j[0] == kind], covariance_runs)
                 for kind in kinds]
    else:
        parts = [loop(kind, meas, progress if i == len(kinds) - 1 else None) for i, kind in enumerate(kinds)]
    return parts[0] if len(parts) == 1 else _merge_lanes(modes, parts)


ESTIMATOR_KINDS = ("coupled", "consider", "decoupled")
"""The bias estimators a mode can run with, in the order ``estimate`` runs them."""


def estimator_kind(mode: Mode) -> str:
    """Which estimator a mode runs with: ``coupled`` (``...@coupled``), ``consider`` or
    ``decoupled`` (the paper's per-sensor bias EKF)."""
    return "coupled" if mode.coupled else "consider" if mode.consider else "decoupled"


# The strategies: (association, bias estimator) of a set of lanes, built from the world, the
# measurements and the one FilterSettings. The trackers and the joint estimators are imported
# when used: most runs need none of them.

def _oracle_decoupled(world, meas, scn, settings, modes, association, covariance_runs):
    return (OracleAssociation(world, meas, scn, settings, modes, covariance_runs),
            DecoupledBiasEKF(world, meas, settings, modes))


def _tracker_decoupled(world, meas, scn, settings, modes, association, covariance_runs):
    from core.tracking.tracker import MeasurementTracker

    return (MeasurementTracker(world, meas, scn, settings, modes, association, covariance_runs),
            DecoupledBiasEKF(world, meas, settings, modes))


def _oracle_consider(world, meas, scn, settings, modes, association, covariance_runs):
    from core.tracking.consider import ConsiderFilter

    return (ConsiderFilter(world, meas, scn, settings, modes, covariance_runs),
            DecoupledBiasEKF(world, meas, settings, modes))


def _oracle_coupled(world, meas, scn, settings, modes, association, covariance_runs):
    from core.tracking.coupled import CoupledBias, CoupledEstimator

    joint = CoupledEstimator(world, meas, scn, settings, modes, covariance_runs)
    return joint, CoupledBias(joint)


def _tracker_joint(world, meas, scn, settings, modes, association, covariance_runs):
    """The coupled tracker: the joint state with the tracker's associations; it also carries
    the consider lanes under a tracker (their tracks consider the bias as the joint state does)."""
    from core.tracking.coupled import CoupledBias
    from core.tracking.coupled_tracker import CoupledTracker

    joint = CoupledTracker(world, meas, scn, settings, modes, association, covariance_runs)
    return joint, CoupledBias(joint)


STRATEGIES = {
    ("oracle", "decoupled"): _oracle_decoupled,
    ("tracker", "decoupled"): _tracker_decoupled,
    ("oracle", "consider"): _oracle_consider,
    ("tracker", "consider"): _tracker_joint,
    ("oracle", "coupled"): _oracle_coupled,
    ("tracker", "coupled"): _tracker_joint,
}
"""(association: ``oracle`` or ``tracker`` (gnn / mht), estimator kind) -> the function that
builds that pair of strategies for a set of lanes; ``estimate`` looks it up instead of an
if/else chain."""


def run(scn: Scenario, modes=PAPER_MODES, runs: int = 20, seed: int = 1, progress=None,
        covariance_runs: int = 1, reuse: Results | None = None, threads: int = 1) -> Results:
    """Simulate ``runs`` Monte-Carlo runs of the scenario and estimate in every mode.

    The measurements depend only on (scenario, runs, seed), so every mode sees the same
    biased measurement set (paper Sec. 5).

    reuse : an earlier Results; the modes whose inputs (``engine.ignored_inputs``) did not
    change since, with the same runs, seed and covariance_runs, are taken from it instead of
    being recomputed: a bias slider leaves ``no_bias`` as it was, a survey-accuracy slider
    touches only the surveyed modes. ``Results.recomputed`` names the modes computed anew.

    threads : Python threads for the estimation's dwell loops (``estimate``; oracle only): the
    same numbers, bit for bit.
    """
    if isinstance(modes, str) or (modes and isinstance(next(iter(modes)), str)):
        modes = parse_modes(modes)
    if not isinstance(runs, (int, np.integer)) or isinstance(runs, bool) or not 1 <= runs <= 10000:
        raise ValueError(f"runs = {runs!r}: must be an integer in [1, 10000]")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    t0 = time.perf_counter()
    check_coupled(scn, sum(m.coupled for m in modes), runs, scn.tracker.association)
    check_run(scn, len(modes), runs)  # memory and time, refused before anything is allocated
    world = prepare(scn)
    t1 = time.perf_counter()
    meas = simulate(world, scn, runs, np.random.default_rng(seed))
    t2 = time.perf_counter()
    kept = _reusable(scn, world, modes, runs, seed, covariance_runs, reuse)
    todo = tuple(m for m in modes if m.name not in kept)
    if not kept:
        est = estimate(world, meas, scn, todo, covariance_runs=covariance_runs, progress=progress, threads=threads)
    else:
        parts = [reuse.est]
        if todo:
            parts.append(estimate(world, meas, scn, todo, covariance_runs=covariance_runs, progress=progress,
                                  threads=threads))
        est = _merge_lanes(modes, parts, keep=set(kept))
    if kept:  # a kept lane that estimates nothing carries the (new) prior as its bias covariance
        sig = bias_prior(scn.bias)[0]
        for li, m in enumerate(modes):
            if m.name in kept and not m.estimates_bias:
                est.bias_P[:, li] = np.diag(sig**2)
                est.bias_sigma[:, li] = sig
    t3 = time.perf_counter()
    return Results(scn, world, meas, est, runs, seed,
                   seconds={"world": t1 - t0, "simulate": t2 - t1, "estimate": t3 - t2},
                   recomputed=tuple(m.name for m in todo))


def _reusable(scn: Scenario, world: World, modes, runs: int, seed: int, covariance_runs: int,
              reuse: Results | None) -> list[str]:
    """The modes ``run`` takes from ``reuse`` (their inputs unchanged, the same runs and seed)."""
    # lanes are reused with the oracle only (the tracker's own results are not merged by lane)
    if (reuse is not None and reuse.runs == runs and reuse.seed == seed and reuse.world is world
            and scn.tracker.association == "oracle" and reuse.est.tracker is None
            and reuse.est.track_P_en.shape[2] == min(covariance_runs, runs)):
        return [m.name for m in modes if m.name in reuse.mode_names
                and _mode_input_key(reuse.scenario, m) == _mode_input_key(scn, m)]
    return []


def modes_to_compute(scn: Scenario, modes, runs: int = 20, seed: int = 1, covariance_runs: int = 1,
                     reuse: Results | None = None) -> tuple[Mode, ...]:
    """The modes ``run(scn, modes, runs, seed, covariance_runs=..., reuse=reuse)`` would compute
    anew (the others it takes from ``reuse``), without computing anything but the world."""
    if isinstance(modes, str) or (modes and isinstance(next(iter(modes)), str)):
        modes = parse_modes(modes)
    kept = _reusable(scn, prepare(scn), modes, runs, seed, covariance_runs, reuse)
    return tuple(m for m in modes if m.name not in kept)


RECORDED_MODES = ("bias_comp", "surveyed", "non_surveyed", "tracks")
"""The modes ``run_recorded`` runs by default: the paper's without ``no_bias`` (which needs the
unbiased measurements a recording does not have); ``surveyed`` only with a survey."""


def export_4607(scn: Scenario, seed: int, out_path) -> tuple[Path, Path]:
    """Run 0 of ``seed`` (the measurements ``run(scn, runs=1, seed=seed)`` draws) of every sensor
    as a STANAG 4607 file, and beside it ``<out_path>.survey.toml``, the static movers' surveyed
    positions of that run (``core.io.export``). Returns both paths."""
    from core.io import write_4607
    from core.io.export import export_platforms, survey_toml

    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    check_run(scn, 1, 1)
    world = prepare(scn)
    meas = simulate(world, scn, 1, np.random.default_rng(seed))
    out = Path(out_path)
    write_4607(out, export_platforms(world, meas, scn, run=0, seed=int(seed)))
    survey = out.with_name(out.name + ".survey.toml")
    survey.write_text(survey_toml(world, meas, scn, run=0))
    return out, survey


MAX_DWELL_FILE_BYTES = 64 * 1024 * 1024
"""Largest STANAG 4607 file read: the reader's own limit (``core.io.stanag4607_fields.MAX_FILE_BYTES``,
the default ``ReadLimits.max_file_bytes``; tests/app/test_upload_4607.py checks they agree)."""


def decode_dwells(data: bytes, source: str = "<upload>"):
    """The bytes of a STANAG 4607 file (an upload) decoded: a ``core.io.DwellFile`` for
    ``load_dwells``. At most ``MAX_DWELL_FILE_BYTES``; every refusal a one-line ``ValueError``
    (``DwellFileError``) naming ``source``, the packet, the segment and the field."""
    from core.io import decode_4607

    return decode_4607(data, source=source)


def load_dwells(paths, scn: Scenario, survey=None):
    """Recorded STANAG 4607 files (and a survey TOML file) as the estimator's input, in scenario
    ``scn`` (its terrain, roads, bias prior, taus and tracker): a ``core.io.mission.RecordedMission``
    (``.world``, ``.meas``, ``.scenario``, ``.notes``). Refusals are one-line ``ValueError``s.

    paths : file paths, or files already decoded (``decode_dwells``: an upload's bytes)."""
    from core.io import DwellFile, read_4607
    from core.io.mission import read_survey, recorded_mission

    paths = [paths] if isinstance(paths, (str, Path, DwellFile)) else list(paths)
    world = prepare(scn)
    files = [p if isinstance(p, DwellFile) else read_4607(p) for p in paths]
    points = read_survey(survey, world) if survey is not None else None
    return recorded_mission(files, scn, world, points)


def run_recorded(mission, modes=None, association: str | None = None, progress=None) -> Results:
    """Estimate on a recorded mission (``load_dwells``) in every mode: a ``Results`` without truth
    (``core.io.recorded_results.RecordedResults``). Default modes ``RECORDED_MODES`` (``surveyed``
    only with a survey); ``no_bias`` is refused (no unbiased measurements), and so is a surveyed
    mode without a surveyed point for every static mover it uses."""
    from core.io.recorded_results import RecordedResults

    scn = mission.scenario
    if modes is None:
        modes = tuple(m for m in RECORDED_MODES if m != "surveyed" or _surveyed_missing(mission, scn) == [])
    modes = parse_modes(modes) if isinstance(modes, str) or isinstance(next(iter(modes)), str) else tuple(modes)
    for m in modes:
        refusal = _recorded_refusal(mission, scn, m)
        if refusal is not None:
            raise ValueError(refusal)
    if association is not None and association != scn.tracker.association:
        scn = with_overrides(scn, **{"tracker.association": association})
    check_coupled(scn, sum(m.coupled for m in modes), 1, scn.tracker.association)
    t0 = time.perf_counter()
    est = estimate(mission.world, mission.meas, scn, modes, progress=progress)
    return RecordedResults(scn, mission.world, mission.meas, est, 1, 0, seconds={"estimate": time.perf_counter() - t0},
                           recomputed=tuple(m.name for m in modes), mission=mission)


def _recorded_refusal(mission, scn: Scenario, mode: Mode) -> str | None:
    """Why ``run_recorded`` refuses a mode on this mission (one line), or None."""
    if mode.unbiased:
        return f"mode {mode.name}: needs the measurements without bias, which recorded data do not have"
    missing = _surveyed_missing(mission, scn) if "surveyed" in mode.fiducials else []
    if missing:
        return (f"mode {mode.name}: needs a surveyed point (--survey) for each of the first "
                f"fiducials.static_movers_used = {scn.fiducials.static_movers_used} static movers; "
                f"none for {', '.join(missing)}")
    return None


def recorded_modes(mission, modes) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The modes (names) ``run_recorded`` runs on this mission, and the one-line reasons why the
    others are left out (``no_bias``; a surveyed mode without a survey), in ``modes`` order."""
    kept, reasons = [], []
    for m in parse_modes(modes):
        refusal = _recorded_refusal(mission, mission.scenario, m)
        if refusal is None:
            kept.append(m.name)
        else:
            reasons.append(refusal)
    return tuple(kept), tuple(reasons)


def recorded_scene_geometry(res, scn: Scenario, max_posts: int = 121) -> SceneGeometry:
    """The map of a recorded result (``run_recorded``) loaded in scenario ``scn``: that
    scenario's terrain; per platform its path through its dwells' reported positions in place of
    a racetrack (never "in a turn": it reported at each); the static movers at their surveyed
    points (NaN without one: nothing true is known); no movers' paths (none known)."""
    g = scene_geometry(scn, max_posts)
    paths, heights = res.platform_paths()
    w = res.world
    return SceneGeometry(
        terrain_en_m=g.terrain_en_m, terrain_height_m=g.terrain_height_m, orbit_en_m=paths,
        orbit_in_turn=tuple(np.zeros(len(p), bool) for p in paths), orbit_altitude_m=heights,
        sensor_names=w.sensor_names, static_en_m=res.meas.survey_en_m[0, w.static_index],
        static_names=tuple(w.target_names[j] for j in w.static_index), mover_path_en_m=(), mover_names=(),
    )


def _surveyed_missing(mission, scn: Scenario) -> list[str]:
    """The static movers a surveyed mode uses that the mission's survey has no point for."""
    used = mission.world.static_index[:scn.fiducials.static_movers_used]
    return [mission.world.target_names[j] for j in used if not mission.surveyed[j]]


def set_compute_threads(n: int | None = None) -> int:
    """numba threads for the compiled phases that the calling thread runs from now on (the
    tracker's parallel phases, ``core.tracking.parallel``; results are the same for any
    number). None: every thread numba has (``NUMBA_NUM_THREADS``, default the cores). Returns
    the number now in use; ValueError for n outside [1, NUMBA_NUM_THREADS]."""
    import numba

    most = int(numba.config.NUMBA_NUM_THREADS)
    if n is None:
        n = most
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= most:
        raise ValueError(f"compute threads = {n!r}: must be an integer in [1, {most}] (NUMBA_NUM_THREADS)")
    numba.set_num_threads(int(n))
    return int(numba.get_num_threads())


def reproduce(runs: int = 30, seed: int = 1, scenario_path=DEFAULT_SCENARIO, progress=None, coupled: bool = True):
    """Run a scenario's five paper curves (by default the paper scenario) and, with ``coupled``,
    the same three fiducial setups in the coupled estimator (``COUPLED_MODES``, the paper's
    future work); return (Results, table for its Figure 4 target -- ``figure4_target`` -- and
    the aggregate of all movers, one row per mode: the coupled rows have no paper figure)."""
    import pandas as pd

    scn = load_scenario(scenario_path)
    res = run(scn, PAPER_MODES + (COUPLED_MODES if coupled else ()), runs=runs, seed=seed, progress=progress)
    targets = dict.fromkeys((figure4_target(res), res.reported_targets[1]))
    table = pd.concat([figure4_table(res, t) for t in targets], ignore_index=True)
    return res, table


def track_nees_figures(res: Results) -> dict:
    """``core.evaluation.consistency.nees_figures``: per mode and tracked state, the median of the
    run-averaged track NEES over its dof and the shares of the window's dwells in its 95 % band,
    above its 99.9 % bound and below the band."""
    from core.evaluation.consistency import nees_figures

    return nees_figures(res)


def model_motion_consistency(scn: Scenario, modes, worlds: int = 50, seed: int = 1) -> dict:
    """The movers' track-NEES figures (``consistency.nees_figures``) where the filter's motion
    model holds: every target with ``motion = "model"``, over ``worlds`` independent worlds of
    one run each (world w: ``motion_seed`` = seed + w, measurement seed seed + w).

    Independent worlds, not runs of one world: a world's motion draw is the same in all its runs,
    so the runs of one world share the error its process noise causes, and their average NEES is
    not that of independent samples (measured on the paper file, quiet PSD 1e-8, 50 runs of one
    world: speed NEES down to 0.3 of its dof in the runs' spread, the rest in a common error)."""
    from core.evaluation.consistency import nees_figures_of
    from core.evaluation.metrics import window_mask

    if not isinstance(worlds, (int, np.integer)) or isinstance(worlds, bool) or not 1 <= worlds <= 1000:
        raise ValueError(f"worlds = {worlds!r}: must be an integer in [1, 1000]")
    modes = parse_modes(modes) if isinstance(modes, str) or isinstance(next(iter(modes)), str) else modes
    n = len(scn.targets)
    full, pos = [], []
    for w in range(worlds):  # one world each: the motion draw is part of the world
        keys = {f"targets[{i}].motion": "model" for i in range(n)}
        keys.update({f"targets[{i}].motion_seed": seed + w for i in range(n)})
        res = run(with_overrides(scn, **keys), modes, runs=1, seed=seed + w)
        full.append(res.est.track_nees)
        pos.append(res.est.track_nees_position)
    return nees_figures_of(res.times_s, window_mask(res.times_s, *res.window()), res.mode_names,
                           res.world.mover_index, res.world.static_index, np.concatenate(full, axis=2),
                           np.concatenate(pos, axis=2))


def joint_dwell(res: Results, mode: str, k: int | None = None, time_s: float | None = None, run: int = 0,
                reference: str = "compiled") -> JointDwell:
    """``core.evaluation.joint_dwell.joint_dwell``: one dwell of a coupled lane replayed (the
    joint state's blocks, its cross-covariances, the update with them and with them zeroed).
    Imported on first use: it brings in the coupled estimator."""
    from core.evaluation.joint_dwell import joint_dwell as replay

    return replay(res, mode, k=k, time_s=time_s, run=run, reference=reference)


def report_html(res: Results, extra_sections=(), **options) -> str:
    """``core.evaluation.report.report_html``: a result as one self-contained HTML page. Its
    module is imported here, on first use: ``gmti-bias run`` does not need it."""
    from core.evaluation.report import report_html as page

    return page(res, extra_sections, **options)


def write_report(res: Results, path_or_buffer, **options) -> int:
    """``core.evaluation.report.write_report``: the page of ``report_html`` written to a path or
    a file object; the bytes written. Imported on first use, as ``report_html``."""
    from core.evaluation.report import write_report as write

    return write(res, path_or_buffer, **options)


def reflector_map(scn: Scenario, mode, target: str | None = None, cells: int = 40, seed: int = 1,
                  **options) -> ReflectorMap:
    """``core.planning.reflector_map`` (where one more surveyed reflector helps most) on the worlds of ``prepare``."""
    return planning.reflector_map(scn, mode, target, cells, seed, prepare=prepare, **options)


def choose_reflectors(scn: Scenario, mode, target: str | None = None, k: int = 3, cells: int = 40, seed: int = 1,
                      runs: int = 0, **options) -> list[ReflectorChoice]:
    """``core.planning.choose_reflectors`` (k reflectors, greedy on the map) with ``prepare``'s
    worlds and ``run``'s Monte Carlo."""
    return planning.choose_reflectors(scn, mode, target, k, cells, seed, runs, prepare=prepare, run=run, **options)
