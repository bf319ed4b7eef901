"""Write a dense scenario: many movers on a grid of crossing roads, plus the paper's static movers.

    python scenarios/make_dense.py [--movers 100] [--seed 7] [--out scenarios/dense_grid.toml]

Everything but the targets, the static movers and the terrain extent is taken from
scenarios/paper_eds1.toml (sensors, biases, noise, detection, tracker, times). The roads are
a square grid (roads every SPACING_KM inside +-HALF_GRID_KM, turned ROTATION_DEG); each
mover starts at a random point of a random road, drives to the next crossing, and there goes
straight or turns left or right (90 deg, bend radius TURN_RADIUS_M) at random, never leaving
the grid, at a speed drawn per leg from 5-15 m/s, until its path covers the whole run. The
bends are cut into the straight parts, so every path lies on the grid lines: movers share
roads and cross each other at the crossings (issue 4's dense scenario).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from core import api  # noqa: E402
from core.filters.target_filter import road_motion_design  # noqa: E402
from core.scenario import parse_scenario, scenario_to_dict  # noqa: E402

SPACING_KM = 2.5
HALF_GRID_KM = 10.0
TURN_RADIUS_M = 40.0
SPEED_MPS = (5.0, 15.0)
TERRAIN_EXTENT_KM = 30.0
FIDUCIAL_GATE_PROBABILITY = 0.999
ROTATION_DEG = 40.0
"""The grid is turned 40 deg clockwise, so that both road directions lie 20-70 deg off the
paper sensors' lines of sight (bearings 153 and 200 deg): on a north-south / east-west grid
the east-west roads run across both lines of sight, and their movers sit in the MDV notch
for minutes, far longer than a road-constrained track can coast through a bend."""
DIRECTIONS = np.array([[0, 1], [1, 0], [0, -1], [-1, 0]])  # north, east, south, west (heading 0, 90, 180, 270)


def mover_path(rng, run_length_m: float) -> dict:
    """One mover on the grid: start, heading and legs (km, m/s, deg) covering run_length_m.

    The path never comes back to a crossing it has passed (a self-avoiding walk, drawn again
    until one is long enough): a road-constrained track of a path that revisits a place could
    lock on to the wrong pass."""
    for _ in range(1000):  # retries of a random walk; almost all succeed at once
        path = _walk(rng, run_length_m)
        if path is not None:
            return path
    raise RuntimeError("no self-avoiding path found; enlarge the grid")


def _walk(rng, run_length_m: float):
    n_lines = int(round(2 * HALF_GRID_KM / SPACING_KM)) + 1
    lines = -HALF_GRID_KM + SPACING_KM * np.arange(n_lines)
    d = int(rng.integers(4))
    along = rng.uniform(-HALF_GRID_KM + 0.5, HALF_GRID_KM - 0.5)
    line = lines[rng.integers(n_lines)]
    pos = np.array([line, along]) if DIRECTIONS[d, 0] == 0 else np.array([along, line])
    # the next crossing ahead along the direction of travel
    coord = pos[1] if DIRECTIONS[d, 0] == 0 else pos[0]
    sign = DIRECTIONS[d].sum()
    nxt = lines[lines > coord + 1e-9].min() if sign > 0 else lines[lines < coord - 1e-9].max()
    legs, covered = [], 0.0
    seg_km = abs(nxt - coord)
    start, heading = pos.copy(), 90.0 * d
    pos = pos + DIRECTIONS[d] * seg_km
    r_km = TURN_RADIUS_M / 1000.0
    cut_in = 0.0  # the previous bend took r off the start of this straight
    visited = {tuple(np.round(pos, 6))}
    while covered < run_length_m:
        options = []
        for turn, nd in ((0, d), (90, (d + 1) % 4), (-90, (d - 1) % 4)):
            ahead = pos + DIRECTIONS[nd] * SPACING_KM
            if np.all(np.abs(ahead) <= HALF_GRID_KM + 1e-9) and tuple(np.round(ahead, 6)) not in visited:
                options.append((turn, nd))
        if not options:
            return None
        turn, nd = options[rng.integers(len(options))]
        cut_out = r_km if turn else 0.0
        length = seg_km - cut_in - cut_out
        if length <= 0.0:  # a start closer to its first bend than the bend radius: draw again
            return None
        speed = float(rng.uniform(*SPEED_MPS))
        legs.append({"length_km": round(length, 6), "speed_mps": round(speed, 3), "turn_deg": float(turn)})
        covered += 1000.0 * (length + (np.pi / 2 * r_km if turn else 0.0))
        cut_in, d, seg_km = cut_out, nd, SPACING_KM
        pos = pos + DIRECTIONS[d] * SPACING_KM
        visited.add(tuple(np.round(pos, 6)))
    legs[-1]["turn_deg"] = 0.0
    rot = np.radians(ROTATION_DEG)  # clockwise: east, north -> rotated east, north
    e, n = start
    start = (e * np.cos(rot) + n * np.sin(rot), -e * np.sin(rot) + n * np.cos(rot))
    return {"start_east_km": round(float(start[0]), 6), "start_north_km": round(float(start[1]), 6),
            "heading_deg": (heading + ROTATION_DEG) % 360.0, "turn_radius_m": TURN_RADIUS_M, "accel_mps2": 0.5,
            "legs": legs}


def dense_scenario(movers: int = 100, seed: int = 7):
    """The dense scenario as a validated Scenario."""
    base = api.load_scenario(api.DEFAULT_SCENARIO)
    data = scenario_to_dict(base)
    rng = np.random.default_rng(seed)
    run_length_m = SPEED_MPS[1] * (base.time.end_s + 60.0)
    data["scenario"] = {"name": f"dense_grid_{movers}",
                        "description": f"{movers} movers on a {SPACING_KM:g} km grid of crossing roads "
                                       f"(+-{HALF_GRID_KM:g} km) and the paper's 5 static movers; sensors, "
                                       "biases and noise as paper_eds1 (written by scenarios/make_dense.py, "
                                       f"seed {seed})."}
    data["terrain"]["extent_km"] = TERRAIN_EXTENT_KM
    # with 100 movers some tracks are lost (MDV gaps through bends and speed changes); a lost
    # track used as a fiducial drags the bias estimate, and every track with it, away
    data["tracker"]["fiducial_gate_probability"] = FIDUCIAL_GATE_PROBABILITY
    # room for every target's track and the tentative ones (gnn / mht)
    data["tracker"]["max_tracks"] = int(1.3 * (movers + len(base.static_movers))) + 20
    # movers share grid roads, so a new track's road is ambiguous among the paths through it
    # until they part: the MHT starts a branch on up to 8 and keeps up to 8 per track (100
    # movers, 1 run, tracks mode, before junction branches: all-movers RMS HTLE 27 m and 231
    # identity switches with 3 and 3, 17 m and 174 with 8 and 8)
    data["tracker"]["init_road_candidates"] = 8
    data["tracker"]["mht_max_leaves"] = 8
    # no re-processing of recognised ramps in the coupled estimator: with 100 movers a ramp starts
    # every few seconds and each re-runs the whole joint state over 12 dwells (tracks@coupled, 1
    # run, seed 1: 7.2 s without, 72 s with; all-movers RMS HTLE 8.54 and 8.26 m)
    data["tracker"]["coupled_reprocess_dwells"] = 0
    targets = []
    for i in range(movers):  # a script run once, not a hot loop
        t = mover_path(rng, run_length_m)
        t["name"] = f"mover-{i + 1:03d}"
        targets.append(t)
    data["targets"] = targets
    # the road trackers' IMM from these targets' own legs and ramps (as the paper file's)
    scn = parse_scenario(data, "dense", base_dir=HERE)
    dt = min(s.revisit_s for s in scn.sensors) / len(scn.sensors)
    data["tracker"].update({k: float(f"{v:.2g}") for k, v in road_motion_design(scn.targets, dt).items()})
    return parse_scenario(data, "dense", base_dir=HERE)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--movers", type=int, default=100)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--out", default=str(HERE / "dense_grid.toml"))
    args = p.parse_args(argv)
    scn = dense_scenario(args.movers, args.seed)
    api.prepare(scn)  # every path must stay on the terrain
    header = ("# Written by scenarios/make_dense.py (python scenarios/make_dense.py --movers "
              f"{args.movers} --seed {args.seed}); edit that script, not this file.\n")
    Path(args.out).write_text(header + api.scenario_to_toml(scn))
    print(f"wrote {args.out}: {len(scn.targets)} movers, {len(scn.static_movers)} static movers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
