"""The resource budget of a scenario: memory and time, computed from the file before anything
is allocated.

Every size that a scenario's values imply is counted here from the values alone, with no
array built: terrain posts (extent, post spacing, latitude), dwells (time window, revisit),
targets and static movers, road samples (the road table tabulates every road at 2 m), false
reports per dwell (a Poisson mean over the terrain square, with its tail), names. Two checks
use the counts:

- ``check_scenario(scn)`` (called by the loader for every Scenario constructed, so also by
  ``with_overrides`` and the dashboard's upload): the run-independent sizes -- the world, the
  terrain grid, the road table and one run's arrays -- must fit ``MAX_BYTES``, and the counts
  their caps;
- ``check_run(scn, n_modes, runs)`` (called by ``api.run`` before the world is built): the
  memory of ``runs`` Monte-Carlo runs of ``n_modes`` modes must fit ``MAX_BYTES`` and their
  estimated time ``MAX_RUN_S``.

A refusal is a one-line ``ScenarioError`` naming the key, its value and what would fit, e.g.
``terrain.post_spacing_arcsec = 0.01: the terrain grid needs 3.0e+09 posts (23 GiB); at most
2.5e+07 posts fit: post_spacing_arcsec >= 1.1 with terrain.extent_km = 18``.

The byte counts are per element of each array the code builds (float64 = 8 B), with the
temporaries of the largest expressions; the time constants were measured on a 2-core machine
(``gmti-bias bench``; README *Speed and memory*) and are deliberately on the slow side. They
are estimates, not guarantees; they exist to refuse in a second what would otherwise run out
of memory or run for hours.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from core.errors import ScenarioError, show_value
from core.geometry.geodesy import meridian_radius_m, prime_vertical_radius_m

__all__ = ["MAX_BYTES", "MAX_RUN_S", "Cost", "check_run", "check_scenario", "max_runs", "run_bytes",
           "run_seconds", "scenario_cost"]

MAX_BYTES = 8 * 2**30
"""Largest working set a scenario or a run may need (the machines here have 24 GiB)."""

MAX_RUN_S = 3600.0
"""Longest estimated computation of one ``api.run`` call (s)."""

MAX_TERRAIN_POSTS = 25_000_000
"""Most terrain posts (a 5000 x 5000 grid: 200 MB of heights, about 1 GB with the synthetic
generator's temporaries)."""

MAX_DWELLS = 50_000
"""Most dwells of all sensors together in a run (the paper scenario has 833; the longest run,
10 h, at the paper's 3 s revisit from two sensors has 24 000). Measured at 186 000 dwells
(revisit 0.014 s on the paper file), one run of the five modes took 2 min 28 s and 3.8 GB, and
wrote 1.1 GB of CSV files, mostly biases.csv; at 49 000 dwells (revisit 0.053 s) 39 s, 1.2 GB and
515 MB of files (``/usr/bin/time -v gmti-bias run --runs 1``)."""

MAX_SENSORS = 64
MAX_TARGETS = 20_000
"""Most static movers plus moving targets."""

MAX_LEGS = 10_000
"""Most legs of one target's road."""

MAX_FALSE_PER_DWELL = 20_000
"""Most false reports expected per dwell (density x terrain area)."""

MAX_POLE_LAT_DEG = 89.0
"""The terrain square must stay within this latitude: towards a pole the longitude posts
crowd together (their east-west spacing falls as cos(latitude)) and the grid's longitude
span exceeds 360 deg at the pole."""

ROAD_STEP_M = 2.0
"""The road table's arc-length step (``roads.tabulate_roads``)."""

# bytes per element, counted from the arrays the code builds
_B_TERRAIN_POST = 8 * 5      # heights, the separable product, its centred copy, scene decimation
_B_WORLD_KT = 8 * 13 + 64    # truth en, ven (2+2), ecef, vel, lla (3+3+3), ground() temporaries
_B_ROAD_SAMPLE = 8 * 49      # s, road, en, tangent, X, dX, d2X, dX/dn, J (3x2), the 16-column stack, gradients
_B_MEAS_KRT = 8 * 7 * 2      # z_biased, z_unbiased (3+3), detected, noise and measure() temporaries
_B_FALSE_KRF = 8 * 40        # en, ground point, X, zeros, z, noise, speeds, the masked copies
_B_EST_KLRT = 8 * 6 + 1      # track_en (2), track_nees (2: full state, position), track_valid, manoeuvre probability
_B_TRACKER_SLOT_REPORT = 8 * 4
_B_TRACKER_FIXED = 64 * 2**20  # gnn / mht: the tracker's compiled steps and per-dwell work arrays
                               # (measured: 77 MiB peak growth for 1 run on the clutter file)
_B_TABLE_ROW = 8 * 24        # a row of run 0's measurements / tracks tables (pandas, before the
                             # names' own characters, 4 B each as numpy unicode)

# seconds per unit of work (measured, rounded up: README *Speed and memory*)
_S_DWELL = 150e-6            # the per-dwell Python and kernel-call overhead
_S_TARGET_UPDATE = 1.0e-6    # oracle: one target update of one mode and run (measured 0.3-0.6 us)
_S_TRACKER_LANE = 20e-6      # gnn / mht: per mode, run and dwell, before its reports
_S_TRACKER_J15 = {"gnn": 3.6e-6, "mht": 5.5e-6}
"""gnn / mht: per mode, run and dwell, times J^1.5 for J reports and tracks (the cost grows
about as n^1.6 with the movers, README: 'MHT on the dense grid'). Fitted to the measured wall
times: clutter file (J ~ 11), 20 runs: gnn 9.3 s, mht 12.1 s; dense grid (J ~ 105), 2 runs:
gnn 34 s, mht 50 s."""
_S_SIMULATE = 0.3e-6         # the simulation, per dwell, run and report


@dataclass(frozen=True)
class Cost:
    """The sizes a scenario implies, counted from its values (nothing allocated)."""

    terrain_posts: int
    dwells: int
    sensors: int
    targets: int
    road_samples: int
    false_per_dwell: float
    """Largest expected number of false reports in a dwell (Poisson mean plus 6 sigma)."""
    world_bytes: int
    """The world: terrain, truth at every dwell, the road table (independent of runs)."""
    run_bytes_per_lane_run: int
    """One mode of one Monte-Carlo run: its per-dwell results (and the tracker's arrays)."""
    meas_bytes_per_run: int
    """One Monte-Carlo run's measurements and false reports."""


def _terrain_posts(scn) -> tuple[float, float]:
    """(posts along latitude, along longitude) of the terrain grid, as ``synthetic_terrain``
    lays them out (a file's grid is cropped to the same square; its own spacing is checked
    when the file is read)."""
    t, lat = scn.terrain, scn.region.center_lat_rad
    d = t.post_spacing_rad
    half = 0.5 * t.extent_m
    m_per_rad_lat = float(meridian_radius_m(lat))
    m_per_rad_lon = float(prime_vertical_radius_m(lat)) * math.cos(lat)
    n_lat = 2.0 * max(1.0, math.ceil(half / (m_per_rad_lat * d) - 1e-9)) + 1.0
    n_lon = 2.0 * max(1.0, math.ceil(half / (m_per_rad_lon * d) - 1e-9)) + 1.0 if m_per_rad_lon > 0 else math.inf
    return n_lat, n_lon


def _dwells(scn) -> int:
    """Dwells of all sensors, turns not taken off (an upper bound of what the schedule keeps)."""
    t0, t1 = scn.time.track_start_s, scn.time.end_s
    total = 0.0
    for s in scn.sensors:
        a = (t0 - s.first_dwell_s) / s.revisit_s - 1e-9
        b = (t1 - s.first_dwell_s) / s.revisit_s + 1e-9
        if not (abs(a) < 1e15 and abs(b) < 1e15):  # a revisit so short the count is beyond any budget
            total += max(0.0, b - a) if math.isfinite(b - a) else math.inf
            continue
        total += max(0.0, math.floor(b) - math.ceil(a) + 1.0)
    return int(min(total, 2**62))


def _road_length_m(target) -> float:
    return sum(leg.length_m + target.turn_radius_m * abs(leg.turn_rad) for leg in target.legs)


def scenario_cost(scn) -> Cost:
    """Count what a scenario implies; see the module docstring."""
    n_lat, n_lon = _terrain_posts(scn)
    posts = n_lat * n_lon
    K = _dwells(scn)
    S = len(scn.sensors)
    T = len(scn.static_movers) + len(scn.targets)
    samples = sum(math.ceil(_road_length_m(tg) / ROAD_STEP_M) + 2 for tg in scn.targets)
    lam = scn.detection.false_alarm_density_per_km2 * (scn.terrain.extent_m / 1000.0) ** 2
    F = lam + 6.0 * math.sqrt(lam) + (1.0 if lam > 0 else 0.0)
    name_chars = max([len(x.name) for x in (*scn.sensors, *scn.static_movers, *scn.targets)], default=0)
    tables = K * T * (_B_TABLE_ROW + 2 * 4 * name_chars)  # run 0's tables, written at the end
    world = (posts * _B_TERRAIN_POST if math.isfinite(posts) else math.inf) + K * T * _B_WORLD_KT \
        + K * 8 * 24 + samples * _B_ROAD_SAMPLE + tables
    lane = K * (T * _B_EST_KLRT + S * 5 * 2 * 8 + 16)
    tr = scn.tracker
    if tr.association != "oracle":
        slots = 2 * tr.max_tracks * (tr.mht_max_leaves if tr.association == "mht" else 1)
        J = T + 2 * lam + 10
        lane += slots * J * _B_TRACKER_SLOT_REPORT + K * J * 4
        world += _B_TRACKER_FIXED
    meas = K * (T * _B_MEAS_KRT + S * 5 * 8) + K * F * _B_FALSE_KRF
    return Cost(terrain_posts=int(min(posts, 2**62)), dwells=K, sensors=S, targets=T, road_samples=samples,
                false_per_dwell=F, world_bytes=int(min(world, 2**62)), run_bytes_per_lane_run=int(lane),
                meas_bytes_per_run=int(meas))


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**28 else f"{n / 2**20:.0f} MiB"


def _fail(scn, key: str, value, problem: str):
    src = scn.source_path or "<Scenario>"
    raise ScenarioError(f"{src}: {key} = {show_value(value)}: {problem}", source=src, key=key)


def check_counts(src: str, n_sensors: int, n_static: int, n_targets: int) -> None:
    """Refuse more than ``MAX_SENSORS`` sensors or ``MAX_TARGETS`` static movers and targets
    together. The loader calls it on the file's arrays before it parses their entries (100 000
    static movers took 10-30 s of per-entry checks to be refused), ``check_scenario`` on a
    scenario built otherwise."""
    if n_sensors > MAX_SENSORS:
        raise ScenarioError(f"{src}: sensors = {show_value(f'{n_sensors} entries')}: at most {MAX_SENSORS} sensors",
                            source=src, key="sensors")
    if n_static + n_targets > MAX_TARGETS:
        key, n = ("static_movers", n_static) if n_static >= n_targets else ("targets", n_targets)
        raise ScenarioError(f"{src}: {key} = {show_value(f'{n} entries')}: at most {MAX_TARGETS} static movers and "
                            f"targets together ({n_static} + {n_targets} given)", source=src, key=key)


def check_scenario(scn) -> Cost:
    """Refuse a scenario whose world (terrain, dwells, truth, roads) or whose single run would
    not fit; return its cost otherwise."""
    t, reg = scn.terrain, scn.region
    half_lat_deg = math.degrees(0.5 * t.extent_m / float(meridian_radius_m(reg.center_lat_rad)))
    edge = abs(math.degrees(reg.center_lat_rad)) + half_lat_deg
    if edge > MAX_POLE_LAT_DEG:
        _fail(scn, "region.center_lat_deg", math.degrees(reg.center_lat_rad),
              f"the terrain square (terrain.extent_km = {t.extent_m / 1000:g}) reaches latitude {edge:.3f} deg; "
              f"it must stay within +-{MAX_POLE_LAT_DEG:g} deg (longitudes converge at the pole): "
              f"|center_lat_deg| <= {MAX_POLE_LAT_DEG - half_lat_deg:.3f}")
    check_counts(scn.source_path or "<Scenario>", len(scn.sensors), len(scn.static_movers), len(scn.targets))
    for i, tg in enumerate(scn.targets):
        if len(tg.legs) > MAX_LEGS:
            _fail(scn, f"targets[{i}].legs", f"{len(tg.legs)} entries", f"at most {MAX_LEGS} legs per target")
    cost = scenario_cost(scn)
    if cost.terrain_posts > MAX_TERRAIN_POSTS:
        n_lat, n_lon = _terrain_posts(scn)
        factor = math.sqrt(cost.terrain_posts / MAX_TERRAIN_POSTS) * 1.01
        arcsec = math.degrees(t.post_spacing_rad) * 3600
        _fail(scn, "terrain.post_spacing_arcsec", arcsec,
              f"the terrain grid needs {n_lat:.3g} x {n_lon:.3g} = {cost.terrain_posts:.3g} posts; at most "
              f"{MAX_TERRAIN_POSTS:.3g} fit: post_spacing_arcsec >= {arcsec * factor:.3g} with terrain.extent_km = "
              f"{t.extent_m / 1000:g} (or extent_km <= {t.extent_m / 1000 / factor:.3g})")
    if cost.dwells > MAX_DWELLS:
        worst = min(range(len(scn.sensors)), key=lambda i: scn.sensors[i].revisit_s)
        s = scn.sensors[worst]
        span = scn.time.end_s - scn.time.track_start_s
        _fail(scn, f"sensors[{worst}].revisit_s", s.revisit_s,
              f"the run (time.track_start_s..end_s = {span:g} s) would have {cost.dwells:.3g} dwells of "
              f"{len(scn.sensors)} sensor(s); at most {MAX_DWELLS} fit: revisit_s >= "
              f"{s.revisit_s * cost.dwells / MAX_DWELLS * 1.01:.3g} (s), or a shorter run")
    if cost.false_per_dwell > MAX_FALSE_PER_DWELL:
        area = (t.extent_m / 1000.0) ** 2
        _fail(scn, "detection.false_alarm_density_per_km2", scn.detection.false_alarm_density_per_km2,
              f"about {cost.false_per_dwell:.3g} false reports per dwell over the {area:g} km^2 terrain square; "
              f"at most {MAX_FALSE_PER_DWELL} fit: false_alarm_density_per_km2 <= "
              f"{MAX_FALSE_PER_DWELL / 1.1 / area:.3g} with terrain.extent_km = {t.extent_m / 1000:g}")
    one_run = cost.world_bytes + cost.meas_bytes_per_run + cost.run_bytes_per_lane_run
    if one_run > MAX_BYTES:
        parts = {
            "terrain.post_spacing_arcsec": cost.terrain_posts * _B_TERRAIN_POST,
            "static_movers" if len(scn.static_movers) >= len(scn.targets) else "targets":
                cost.dwells * cost.targets * (_B_WORLD_KT + _B_MEAS_KRT + _B_TABLE_ROW),
            "targets[].legs (road length)": cost.road_samples * _B_ROAD_SAMPLE,
            "detection.false_alarm_density_per_km2": cost.dwells * cost.false_per_dwell * _B_FALSE_KRF,
            "tracker.max_tracks": cost.run_bytes_per_lane_run,
        }
        key = max(parts, key=parts.get)
        shown = {"terrain.post_spacing_arcsec": math.degrees(t.post_spacing_rad) * 3600,
                 "static_movers": f"{len(scn.static_movers)} entries", "targets": f"{len(scn.targets)} entries",
                 "targets[].legs (road length)": f"{cost.road_samples * ROAD_STEP_M / 1000:.4g} km of road",
                 "detection.false_alarm_density_per_km2": scn.detection.false_alarm_density_per_km2,
                 "tracker.max_tracks": scn.tracker.max_tracks}[key]
        _fail(scn, key, shown,
              f"one run of this scenario needs about {_gib(one_run)} ({_gib(parts[key])} of it from this key, "
              f"with {cost.dwells} dwells); at most {_gib(MAX_BYTES)} fit")
    return cost


def run_bytes(cost: Cost, n_modes: int, runs: int) -> int:
    """Memory of ``runs`` runs of ``n_modes`` modes: the world, the measurements, the
    per-dwell results, with the temporaries of the result tables (x1.5)."""
    return int(cost.world_bytes + 1.5 * runs * (cost.meas_bytes_per_run + n_modes * cost.run_bytes_per_lane_run))


def run_seconds(scn, cost: Cost, n_modes: int, runs: int) -> float:
    """Estimated computation time of ``runs`` runs of ``n_modes`` modes (s)."""
    K, T, F = cost.dwells, cost.targets, cost.false_per_dwell
    assoc = scn.tracker.association
    if assoc == "oracle":
        per_lane_run = T * _S_TARGET_UPDATE
    else:
        lam = scn.detection.false_alarm_density_per_km2 * (scn.terrain.extent_m / 1000.0) ** 2
        per_lane_run = _S_TRACKER_LANE + _S_TRACKER_J15[assoc] * (T + lam) ** 1.5
    return K * (_S_DWELL + n_modes * runs * per_lane_run + runs * (T + F) * _S_SIMULATE)


def max_runs(scn, cost: Cost, n_modes: int) -> int:
    """The most runs of ``n_modes`` modes that fit both budgets."""
    per_run_b = 1.5 * (cost.meas_bytes_per_run + n_modes * cost.run_bytes_per_lane_run)
    by_mem = (MAX_BYTES - cost.world_bytes) / per_run_b if per_run_b > 0 else math.inf
    one = run_seconds(scn, cost, n_modes, 1) - cost.dwells * _S_DWELL
    by_time = (MAX_RUN_S - cost.dwells * _S_DWELL) / one if one > 0 else math.inf
    return max(0, int(min(by_mem, by_time, 10**9)))


EXTRA_BLOCKS = 8
"""Track blocks of the coupled estimator with a tracker beyond the number of true targets
(tracks on false reports, duplicates, the short overlap of a deleted track and its successor)."""


def block_capacity(max_tracks: int, n_targets: int) -> int:
    """Track blocks in each joint state of the coupled estimator with a tracker: the tracker's
    capacity, at most the targets plus ``EXTRA_BLOCKS``."""
    return int(min(max_tracks, n_targets + EXTRA_BLOCKS))


def joint_state_bytes(problems: int, n_sensors: int, n_survey: int, blocks: int) -> int:
    """Bytes of the coupled estimator's joint covariances and their working copies (about six
    (problems, n, n) arrays at once in a road track's two-model update), n = 5 per sensor +
    2 per surveyed location + 2 per track block."""
    n = 5 * n_sensors + 2 * n_survey + 2 * blocks
    return 6 * 8 * problems * n * n


def check_coupled(scn, n_coupled: int, runs: int, association: str) -> None:
    """Refuse ``runs`` runs of ``n_coupled`` coupled modes whose joint states would not fit
    ``MAX_BYTES`` (ValueError naming ``runs`` and what fits)."""
    if not n_coupled:
        return
    n_static = min(scn.fiducials.static_movers_used, len(scn.static_movers))
    n_targets = len(scn.static_movers) + len(scn.targets)
    blocks = len(scn.targets) if association == "oracle" else block_capacity(scn.tracker.max_tracks, n_targets)
    need = joint_state_bytes(n_coupled * runs, len(scn.sensors), n_static, blocks)
    if need > MAX_BYTES:
        fit = MAX_BYTES // max(1, joint_state_bytes(n_coupled, len(scn.sensors), n_static, blocks))
        raise ValueError(f"runs = {runs}: the coupled estimator's joint states ({n_coupled} @coupled modes, "
                         f"{blocks} track blocks, association {association}) need about {_gib(need)}; at most "
                         f"{fit} runs fit in {_gib(MAX_BYTES)}")


def check_run(scn, n_modes: int, runs: int) -> Cost:
    """Refuse ``runs`` Monte-Carlo runs of ``n_modes`` modes that would not fit the memory or
    time budget (ValueError naming ``runs`` and what fits); return the scenario's cost."""
    cost = check_scenario(scn)
    need = run_bytes(cost, n_modes, runs)
    secs = run_seconds(scn, cost, n_modes, runs)
    fit = max_runs(scn, cost, n_modes)
    if need > MAX_BYTES:
        raise ValueError(f"runs = {runs}: needs about {_gib(need)} for {n_modes} modes of this scenario; "
                         f"at most {fit} runs fit in {_gib(MAX_BYTES)}")
    if secs > MAX_RUN_S:
        raise ValueError(f"runs = {runs}: would take about {secs / 60:.0f} min for {n_modes} modes of this "
                         f"scenario ({cost.dwells} dwells, {cost.targets} targets, association "
                         f"{scn.tracker.association}); at most {fit} runs fit in {MAX_RUN_S / 60:.0f} min")
    return cost
