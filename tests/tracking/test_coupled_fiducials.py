"""The coupled tracker's fiducial step in one compiled call (``core.tracking.coupled_fiducials``)
against the NumPy step it replaced (``CoupledTracker.fused_fiducials`` off:
``fiducials.recognise_static``, the block masks, ``_free_stale``, ``_start``, ``_updates``,
``_write_back``, ``TrackerLog.log_fiducials``; the recognition's and the snap's kernels are checked
against their NumPy references in test_pool_kernels and test_fiducial_phase, the updates' in
test_coupled_kernels).

Expected values: the NumPy step on the same scenario, seed and modes: every array of the
estimation result (tests/checks.py ``result_arrays``: the biases, tracks, NEES, the tracker's
result with its fiducial provenance log) equal bit for bit, for every @coupled fiducial kind and
the consider mode, with gnn and mht."""
from __future__ import annotations

import numpy as np
import pytest

from checks import result_arrays
from core import api
from core.tracking import coupled_tracker
from core.tracking.coupled_tracker import CoupledTracker

MODE_SETS = {
    "coupled": ("surveyed@coupled", "non_surveyed@coupled", "tracks@coupled"),
    "consider": ("consider",),
}


def _scenario(association):
    """The clutter file's first 1000 s (at 600 s, 3 runs, mht frees no block)."""
    return api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                              **{"tracker.association": association, "time.end_s": 1000.0})


@pytest.mark.parametrize("association", ["gnn", "mht"])
@pytest.mark.parametrize("modes", ["coupled", "consider"])
def test_the_compiled_fiducial_step_gives_the_numpy_steps_result_bit_for_bit(monkeypatch, association, modes):
    scn = _scenario(association)
    monkeypatch.setattr(CoupledTracker, "fused_fiducials", False)
    ref = result_arrays(api.run(scn, MODE_SETS[modes], runs=3, seed=2).est)

    seen = {"calls": 0, "started": 0, "freed": 0, "own": 0, "on_survey": 0, "updated": 0}
    original = coupled_tracker.coupled_fiducials

    def counted(*args):
        n_new, n_upd, n_log = original(*args)
        out = args[-1]
        seen["calls"] += 1
        seen["started"] += n_new
        seen["updated"] += n_upd
        seen["freed"] += int(out.stale.sum())
        seen["own"] += int(out.own.sum())
        seen["on_survey"] += int(out.on_survey.sum())
        return n_new, n_upd, n_log

    monkeypatch.setattr(coupled_tracker, "coupled_fiducials", counted)
    monkeypatch.setattr(CoupledTracker, "fused_fiducials", True)
    new = result_arrays(api.run(scn, MODE_SETS[modes], runs=3, seed=2).est)
    assert ref.keys() == new.keys() and len(ref) > 30
    differ = [k for k in ref if not np.array_equal(ref[k], new[k], equal_nan=True)]
    assert not differ, differ
    # the runs exercised the step: blocks started and freed, fiducial and own-only updates, and
    # (the surveyed mode) static tracks on their surveyed locations
    assert seen["calls"] > 100 and min(seen["started"], seen["freed"], seen["own"], seen["updated"]) > 0, seen
    assert (seen["on_survey"] > 0) == (modes == "coupled"), seen
    assert new["est.tracker.fiducial_log"].shape[0] > 0 or modes == "consider"
