"""The compiled coupled estimator (core/kernels/coupled_steps.py, ``CoupledOracle.compiled``,
``CoupledTracker.compiled``) against its NumPy reference (``compiled = False``: for the oracle
dense Joseph-form updates, one NumPy call per target and model; with gnn / mht the predictions
in NumPy and one ``point_updates`` / ``road_pair_updates`` call per round), run on the same code
and the same measurements.

Tolerance: the two differ in rounding only (the low-rank update P - K (P H')' on the upper
triangle against the dense Joseph form; Cholesky and closed-form 3 x 3 inverses against LAPACK).
Measured on the paper scenario, 2 runs, dwells 100-500 s (the test below), every mode: max abs
difference / max abs of the array <= 2e-12 for every float array of ``est`` (track_en 6e-14,
bias_est 1e-11, bias_nees 3e-12, track_nees 1.4e-11), the boolean and integer arrays equal.
The test asserts 1e-9 of each array's scale."""
import dataclasses

import numpy as np
import pytest

from core import api
from core.tracking import coupled, coupled_tracker

REL_TOL = 1e-9
"""max |compiled - reference| / max |reference| per array of est (measured <= 4e-11)."""


def _both(monkeypatch, modes, runs=2, end_s=500.0, **overrides):
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"time.end_s": end_s, **overrides})
    fast = api.run(scn, modes, runs=runs, seed=1)
    monkeypatch.setattr(coupled.CoupledOracle, "compiled", False)
    monkeypatch.setattr(coupled_tracker.CoupledTracker, "compiled", False)
    ref = api.run(scn, modes, runs=runs, seed=1)
    return fast, ref


def _assert_same(fast, ref):
    checked = 0
    for f in dataclasses.fields(ref.est):
        a, b = getattr(fast.est, f.name), getattr(ref.est, f.name)
        if not isinstance(b, np.ndarray):
            continue
        if b.dtype.kind in "biu":
            assert np.array_equal(a, b), f.name
            continue
        assert np.array_equal(np.isnan(a), np.isnan(b)), f.name
        ok = ~np.isnan(b)
        if not ok.any():
            continue
        scale = np.max(np.abs(b[ok]))
        assert np.max(np.abs(a[ok] - b[ok])) <= REL_TOL * max(scale, 1e-300), f.name
        checked += 1
    assert checked >= 8


@pytest.mark.parametrize("modes", [("non_surveyed@coupled",), ("surveyed@coupled", "tracks@coupled")])
def test_the_compiled_coupled_estimator_equals_the_numpy_reference(monkeypatch, modes):
    """Every array of est (tracks, covariances, NEES, biases, their NEES, fiducial counts) of the
    compiled kernels equals the NumPy reference's to REL_TOL of its scale; so do HTLE and NEES
    summaries. tracks@coupled has static movers outside the joint state (plain tracks)."""
    fast, ref = _both(monkeypatch, modes)
    _assert_same(fast, ref)
    for m in modes:
        assert fast.mean_rms_htle(m) == pytest.approx(ref.mean_rms_htle(m), rel=1e-9)


def test_a_lost_mover_restarts_the_same_in_both(monkeypatch):
    """A tight lost-mover gate makes restarts frequent (the kernel stops a problem there and the
    NumPy ``_start`` restarts the block): the same restarts and the same results."""
    made = []
    orig = coupled.CoupledOracle.__init__

    def init(self, *a, **k):
        orig(self, *a, **k)
        made.append(self)

    monkeypatch.setattr(coupled.CoupledOracle, "__init__", init)
    monkeypatch.setattr(coupled, "LOST_GATE", 6.0)
    fast, ref = _both(monkeypatch, ("non_surveyed@coupled",), end_s=500.0)
    assert made[0].restarts > 0 and made[0].restarts == made[1].restarts
    _assert_same(fast, ref)


@pytest.mark.parametrize("association", ["gnn", "mht"])
def test_the_compiled_tracker_updates_equal_the_numpy_reference(monkeypatch, association):
    """With the measurement-driven tracker: the dwell's joint updates in one compiled call
    (``coupled_steps.tracker_updates``), the blocks' predictions, write-back and bias record
    compiled, against the NumPy reference; the coupled lanes and the consider filter (its own
    ``CoupledTracker``, Schmidt updates only); every array of est and the tracker's track
    counts and report-to-track assignments the same (to REL_TOL; measured <= 4e-11 of each
    scale)."""
    modes = ("non_surveyed@coupled", "surveyed@coupled", "tracks@coupled", "consider")
    fast, ref = _both(monkeypatch, modes, **{"tracker.association": association})
    _assert_same(fast, ref)
    assert np.array_equal(fast.est.tracker.tracks_confirmed, ref.est.tracker.tracks_confirmed)
    assert np.array_equal(fast.est.tracker.report_track, ref.est.tracker.report_track)
