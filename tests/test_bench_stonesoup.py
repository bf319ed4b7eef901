"""Stone Soup's GNN side by side (core.commands.bench_stonesoup): the comparison times a Stone
Soup tracker that tracks the targets, on the clutter file's own reports.

Expected values: the associations' share from the track's own target comes from the simulation's
labels (Measurements.dwell_reports; measured 100 % over 60 dwells of run 0, so 95 % leaves room
for a rare clutter report inside a gate while a tracker that lost its targets fails); the counts
are those of the reports themselves; the ratio is the printed arithmetic.
"""
import numpy as np
import pytest

pytest.importorskip("stonesoup")

from core import api  # noqa: E402
from core.commands.bench import TRACKER_SCENARIO  # noqa: E402
from core.commands.bench_stonesoup import WARM_DWELLS, gnn_side_by_side, stonesoup_gnn_us  # noqa: E402

DWELLS = 8


@pytest.fixture(scope="module")
def clutter_run():
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / TRACKER_SCENARIO), **{"tracker.association": "gnn"})
    return api.run(scn, ("no_bias",), runs=1, seed=1)


def test_stonesoup_gnn_tracks_its_targets_on_the_same_reports(clutter_run):
    ss = stonesoup_gnn_us(clutter_run, DWELLS)
    T = clutter_run.world.n_targets
    reports = [int(clutter_run.meas.dwell_reports(k)[1][0].sum()) for k in range(WARM_DWELLS, DWELLS)]
    assert ss["updates"] == (DWELLS - WARM_DWELLS) * T
    assert ss["pairs"] == T * sum(reports)
    assert np.isfinite(ss["per_update_us"]) and ss["per_update_us"] > 0
    assert ss["associated"] >= 0.5 * DWELLS * T  # most targets are detected at most dwells
    assert ss["right"] >= 0.95, ss


def test_side_by_side_ratio_is_stonesoup_over_the_tracker(capsys):
    fig = gnn_side_by_side({"gnn_paper_us": 2.0, "mht_paper_us": 4.0}, TRACKER_SCENARIO, max_dwells=WARM_DWELLS + 2)
    assert fig["stonesoup_gnn_over_gnn"] == pytest.approx(fig["stonesoup_gnn_per_update_us"] / 2.0, rel=1e-12)
    assert fig["stonesoup_gnn_over_mht"] == pytest.approx(fig["stonesoup_gnn_per_update_us"] / 4.0, rel=1e-12)
    assert "goal >= 250x" in capsys.readouterr().out
