"""The tracker's fused dwell (``core.tracking.dwell``: two compiled calls per dwell, initiation's
steps in one, ``initiation.initiate_reports``, and the fiducial phase in one,
``fiducial_phase.fiducial_phase``) against its phases run one call each (``tracker.FUSED`` off, the
path whose phases are tested against their NumPy references: test_pool_kernels,
test_hypotheses_reference, test_track_management, test_initiation).

Expected values: the phase-by-phase run on the same scenario, seed and modes; every array of the
estimation and of the tracker's result must be equal bit for bit (each problem's phases in the
same order on the same rows; test_parallel splits the problems in uneven chunks on both paths)."""
from __future__ import annotations

import numpy as np
import pytest

from checks import result_arrays
from core import api
from core.tracking import tracker


def _run(association, **overrides):
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                             **{"tracker.association": association, "time.end_s": 600.0, **overrides})
    return result_arrays(api.run(scn, ("bias_comp", "surveyed", "tracks"), runs=3, seed=2).est)


def _calls(monkeypatch, module, name, counter):
    original = getattr(module, name)

    def counted(*args):
        counter[name] = counter.get(name, 0) + 1
        return original(*args)

    monkeypatch.setattr(module, name, counted)


@pytest.mark.parametrize("association, feedback", [("gnn", "uncorrected"), ("mht", "uncorrected"),
                                                    ("mht", "bias_corrected")])
def test_the_fused_dwell_gives_the_phase_by_phase_result_bit_for_bit(monkeypatch, association, feedback):
    """bias_corrected: the static slots predict with the lane's bias too (``SlotBiases.static``)."""
    monkeypatch.setattr(tracker, "FUSED", False)
    phases = _run(association, **{"tracker.static_fiducial_tracks": feedback})
    monkeypatch.setattr(tracker, "FUSED", True)
    calls = {}
    for name in ("predict_gate_associate", "select_update_manage", "initiate_reports", "fiducial_phase"):
        _calls(monkeypatch, tracker, name, calls)
    per_phase = ("predict_slots", "gate", "update_slots", "manage", "select_global", "initiate", "recognise_static",
                 "select_fiducials")
    for name in per_phase:
        _calls(monkeypatch, tracker, name, calls)
    fused = _run(association, **{"tracker.static_fiducial_tracks": feedback})
    assert calls["predict_gate_associate"] == calls["select_update_manage"] == calls["fiducial_phase"] > 100, calls
    # initiation's one call, at the dwells with a report that no kept branch took (the clutter's: most)
    assert calls["select_update_manage"] >= calls["initiate_reports"] > 50, calls
    assert not set(per_phase) & calls.keys(), calls
    assert phases.keys() == fused.keys() and len(phases) > 30
    differ = [k for k in phases if not np.array_equal(phases[k], fused[k], equal_nan=True)]
    assert not differ, differ
    assert np.isfinite(fused["est.track_en"]).any() and (fused["est.tracker.report_track"] >= 0).any()

