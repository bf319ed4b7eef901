"""Honest predictions (issue 27 item 5): at cells spread over the region (the best, the worst and
two between), with the reflector actually placed there (``with_reflectors``),

1. the map's value equals the project's full bound (``pcrlb`` on the planned scenario) within 10 %;
2. the coupled estimator's Monte-Carlo RMS HTLE (``surveyed@coupled``) is within 1.3 x of it;
3. where the map says one cell beats another by more than 5 %, Monte Carlo never resolves the
   opposite order (paired BCa intervals, ``intervals.rank``), and it resolves the best against
   the worst in the map's order.

Where the checks can hold: the bound's mover model is the filters' quiet model, so on the paper
scenario's scripted speed ramps the filters' HTLE is ~2.7 x the bound even without biases
(``no_bias``: 1.94 m against 0.72 m, 10 runs; pcrlb's docstring says why). The scenarios here
therefore drive the targets with the filters' own motion model (``motion = "model"``), where the
coupled estimator meets its bound. On the paper geometry (an 18 km region at 100 km) the map
is flat, every cell within 0.2 % (surveyed) or 1 % (tracks) of the others: nothing to order,
so the ordering check runs on the same scenario over an 80 km terrain square (tracks mode: the
reflector the only fiducial), where the corners are 14 % worse than the centre. Figures in
docs/planning.md.
"""
from __future__ import annotations

import numpy as np
import pytest

from core import api
from core.evaluation import intervals
from core.evaluation import pcrlb as pc
from core.evaluation.metrics import time_average
from core.simulation import simulate

RUNS = 20
"""Monte-Carlo runs per cell: at 10 none of the four > 5 % pairs is resolved, at 20 three (the best
against the worst among them), at 30 all four (docs/planning.md)."""
CELLS = 8
"""Cells per axis: more than ``PLAN_NODES``, so that the map's values are interpolated ones."""


def _model_motion(scn, **more):
    return api.with_overrides(scn, **{f"targets[{i}].motion": "model" for i in range(len(scn.targets))}, **more)


def _full_bound(scn, seed=1):
    w = api.prepare(scn)
    b = pc.pcrlb(w, simulate(w, scn, 1, np.random.default_rng(seed)), scn, ["surveyed"])
    return float(time_average(b.htle_reported_m[:, 0], w.dwell_t_s, scn.time.start_s, scn.time.end_s))


def _spread_cells(m, between=2):
    """(i, j) of the best cell, the worst and ``between`` cells at evenly spaced ranks between."""
    order = np.argsort(m.rms_htle_m, axis=None, kind="stable")
    ranks = np.linspace(0, order.size - 1, between + 2).round().astype(int)
    return [np.unravel_index(int(order[r]), m.rms_htle_m.shape) for r in ranks]


def _cells(scn, mode, cells, between, runs=RUNS):
    """Per spread cell: (east_km, north_km, map value, full bound, Monte-Carlo RMS, its replicates)."""
    m = api.reflector_map(scn, mode, cells=cells)
    rows = []
    for i, j in _spread_cells(m, between):
        planned = api.with_reflectors(scn, [(m.east_km[j], m.north_km[i])], mode)
        res = api.run(planned, modes=[api.PLAN_MONTE_CARLO_MODE], runs=runs, seed=1)
        boot = res.rms_htle_bootstrap
        mc = res.mean_rms_htle(api.PLAN_MONTE_CARLO_MODE)
        rows.append((float(m.east_km[j]), float(m.north_km[i]), float(m.rms_htle_m[i, j]), _full_bound(planned), mc,
                     boot.of(api.PLAN_MONTE_CARLO_MODE, boot.targets[-1])))
    return rows


def _check_cells(scn, mode, cells, between):
    rows = _cells(scn, mode, cells, between)
    for e, n, predicted, bound, mc, _ in rows:
        assert predicted == pytest.approx(bound, rel=0.10)  # item 5, first check (measured: < 1e-3)
        assert bound / 1.3 <= mc <= 1.3 * bound, (e, n, mc, bound)
    return [(r[2], r[4], r[5]) for r in rows]


@pytest.mark.slow
def test_the_map_holds_where_the_reflectors_are_placed_on_the_paper_geometry():
    scn = _model_motion(api.load_scenario(api.DEFAULT_SCENARIO))
    rows = _check_cells(scn, "surveyed", cells=CELLS, between=0)
    assert abs(rows[0][0] / rows[-1][0] - 1) < 0.05  # the flat map: no order to check


@pytest.mark.slow
def test_the_map_holds_and_monte_carlo_orders_its_cells_over_a_wide_region():
    wide = _model_motion(api.load_scenario(api.DEFAULT_SCENARIO), **{"terrain.extent_km": 80.0})
    rows = _check_cells(wide, "tracks", cells=CELLS, between=2)
    resolved = 0
    for a, (pa, _, ra) in enumerate(rows):
        for b, (pb, _, rb) in enumerate(rows):
            if pa < pb / 1.05:  # the map says a beats b by more than 5 %
                verdict = intervals.rank("a", "b", ra, rb, runs=RUNS).verdict
                assert verdict != "a > b", (a, b, verdict)
                resolved += verdict == "a < b"
    assert intervals.rank("best", "worst", rows[0][2], rows[-1][2], runs=RUNS).verdict == "best < worst"
    assert resolved >= 2


def _print_figures(runs=RUNS):
    """The figures of docs/planning.md: ``python tests/planning/test_plan_honest.py [RUNS]``."""
    paper = _model_motion(api.load_scenario(api.DEFAULT_SCENARIO))
    cases = (("paper geometry, surveyed", paper, "surveyed", CELLS, 0),
             ("80 km terrain, tracks", _model_motion(paper, **{"terrain.extent_km": 80.0}), "tracks", CELLS, 2))
    for title, scn, mode, cells, between in cases:
        rows = _cells(scn, mode, cells, between, runs)
        print(f"{title} ({runs} runs of {api.PLAN_MONTE_CARLO_MODE}, seed 1)")
        print("| cell (east, north) km | map (m) | full bound (m) | map / bound - 1 | Monte Carlo (m) [95 %] "
              "| MC / bound |")
        print("|---|---|---|---|---|---|")
        for e, n, p, b, mc, rep in rows:
            lo, hi = rep.interval()
            print(f"| ({e:+.1f}, {n:+.1f}) | {p:.3f} | {b:.3f} | {p / b - 1:+.1e} | {mc:.3f} [{lo:.3f}, {hi:.3f}] "
                  f"| {mc / b:.2f} |")
        for ra in rows:
            for rb in rows:
                if ra[2] < rb[2] / 1.05:
                    r = intervals.rank(f"({ra[0]:+.0f}, {ra[1]:+.0f})", f"({rb[0]:+.0f}, {rb[1]:+.0f})", ra[5], rb[5],
                                       runs=runs)
                    print(f"- map {ra[2] / rb[2] - 1:+.1%}: {r}")


if __name__ == "__main__":
    import sys

    _print_figures(int(sys.argv[1]) if len(sys.argv) > 1 else RUNS)
