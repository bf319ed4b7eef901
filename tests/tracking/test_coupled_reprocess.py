"""Re-processing on recognition (``CoupledEstimator.reprocess_window``, NumPy path): where a
mover's manoeuvre probability first crosses the threshold after a quiet window, the joint state
is rolled back and the window's reports run again with that mover's IMM held on the manoeuvre
model from the onset of largest likelihood (``CoupledEstimator._reprocess``)."""
import numpy as np
import pytest

from core import api
from core.tracking import coupled
from core.tracking.reprocess import Reprocessing
from tests.checks import assert_est_arrays_match

WINDOW = 12
"""Dwells kept to roll back (18 s on the paper file: a ramp is recognised 6-16 dwells late)."""
REL_TOL = 1e-9
"""The compiled kernels against the NumPy path: tests/tracking/test_coupled_kernels.py's tolerance
(their rounding, measured there at <= 1.1e-10 of each array's scale)."""


def _ramp_starts(world):
    """{mover: dwell indices where its true speed starts to change} (the scripted ramps)."""
    s_dot = world.truth_road_state[..., 1]
    changing = np.abs(np.diff(s_dot, axis=0)) > 1e-3  # (K - 1, Tm): the speed changes into dwell k + 1
    starts = {}
    for m in range(s_dot.shape[1]):
        k = np.flatnonzero(changing[:, m]) + 1
        starts[m] = k[np.r_[True, np.diff(k) > 1]] if k.size else k
    return starts


@pytest.fixture(scope="module")
def scenario():
    return api.load_scenario(api.DEFAULT_SCENARIO)


def test_the_rollback_is_the_filter_told_the_onset(scenario, monkeypatch, coupled_estimators):
    """The rolled-back estimator equals, after each re-processing, a filter run once with the
    mover's IMM held on the manoeuvre model from the onset that the re-processing chose to the
    dwell that triggered it (told the onset, no rollback): the same bias estimates and covariances
    at every dwell outside the held stretches. Expected equal to rounding (the replay runs the
    same NumPy steps on a subset of the problems); asserted to 1e-9 of each array's scale."""
    monkeypatch.setattr(coupled.CoupledEstimator, "compiled", False)
    monkeypatch.setattr(coupled.CoupledEstimator, "reprocess_window", WINDOW)
    made = coupled_estimators
    a = api.run(scenario, ("non_surveyed@coupled",), runs=3, seed=1)
    events = made[0].reprocessed
    assert events, "no re-processing on the paper file's ramps"
    K, N, Tm = a.times_s.size, made[0].N, made[0].Tm
    hold = np.zeros((K, N, Tm), bool)  # the filter told the onset: held on the manoeuvre model there
    stale = np.zeros((K, N), bool)  # the rollback's own record there is its real-time one, before it
    for k, m, rows, onsets in events:
        for r, k0 in zip(rows, onsets, strict=True):
            if k0 >= 0:
                hold[k0:k + 1, r, m] = True
                stale[k0:k, r] = True

    monkeypatch.setattr(coupled.CoupledEstimator, "reprocess_window", 0)
    real = coupled.CoupledEstimator.time_update

    def told(self, dwell):
        self.forced[...] = hold[dwell.k]
        return real(self, dwell)

    monkeypatch.setattr(coupled.CoupledEstimator, "time_update", told)
    b = api.run(scenario, ("non_surveyed@coupled",), runs=3, seed=1)
    keep = ~stale.reshape(K, 1, N)
    for name in ("bias_est", "bias_sigma", "track_en", "track_nees"):
        x, y = getattr(a.est, name), getattr(b.est, name)
        sel = np.broadcast_to(keep.reshape(keep.shape + (1,) * (x.ndim - 3)), x.shape)
        xa, ya = x[sel], y[sel]
        ok = np.isfinite(xa)
        assert np.array_equal(ok, np.isfinite(ya)), name
        scale = np.abs(ya[ok]).max()
        assert np.abs(xa[ok] - ya[ok]).max() <= 1e-9 * scale, name
    assert not np.array_equal(a.est.bias_est, made[1].x[:, :0]) and hold.any()


def test_it_fires_at_the_ramps_only_and_finds_their_onset(scenario, monkeypatch, coupled_estimators):
    """On the paper file's scripted paths (3 movers, 6 speed ramps at 0.5 m/s^2; 8 runs of
    non_surveyed@coupled and tracks@coupled) every re-processing comes at a ramp (within 18 dwells
    of its true start: no false alarm on a constant-speed leg), at most ramps of most runs, and the
    onset it chooses lies within 6 dwells before to 7 dwells after the ramp's true start. Measured
    (50 runs, seed 1): the IMM recognises a ramp 6-16 dwells after its start, the chosen onset is
    -4 to +6 dwells from it (mostly +2 to +4: a ramp's first seconds move a mover by less than its
    reports' noise)."""
    monkeypatch.setattr(coupled.CoupledEstimator, "compiled", False)
    monkeypatch.setattr(coupled.CoupledEstimator, "reprocess_window", WINDOW)
    made = coupled_estimators
    res = api.run(scenario, ("non_surveyed@coupled", "tracks@coupled"), runs=8, seed=1)
    starts = _ramp_starts(res.world)
    est = made[0]
    onsets = []
    for k, m, _, chosen in est.reprocessed:
        near = starts[m][starts[m] <= k]
        assert near.size and k - near[-1] <= 18, (k, m)
        onsets += [c - near[-1] for c in chosen if c >= 0]
    assert len(onsets) >= 0.8 * est.N * sum(v.size for v in starts.values())
    assert -6 <= min(onsets) and max(onsets) <= 7, (min(onsets), max(onsets))


def test_the_compiled_re_processing_equals_the_numpy_reference(monkeypatch, coupled_estimators):
    """The re-processing on the compiled kernels (their per-problem log-likelihood,
    ``JointDwell.loglik``; the hold around ``joint_predict``) against the NumPy path, 2 runs,
    non_surveyed@coupled and tracks@coupled, to 900 s (the six ramps): the same re-processings
    (dwells, movers, problems, onsets) and every array of est to ``test_coupled_kernels.REL_TOL``
    of its scale (the kernels' rounding, measured there)."""
    monkeypatch.setattr(coupled.CoupledEstimator, "reprocess_window", WINDOW)
    made = coupled_estimators
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"time.end_s": 900.0})
    modes = ("non_surveyed@coupled", "tracks@coupled")
    fast = api.run(scn, modes, runs=2, seed=1)
    monkeypatch.setattr(coupled.CoupledEstimator, "compiled", False)
    ref = api.run(scn, modes, runs=2, seed=1)
    assert_est_arrays_match(fast, ref, REL_TOL)
    a, b = made[0].reprocessed, made[1].reprocessed
    assert a and len(a) == len(b)
    for (ka, ma, ra, oa), (kb, mb, rb, ob) in zip(a, b, strict=True):
        assert (ka, ma) == (kb, mb) and np.array_equal(ra, rb) and np.array_equal(oa, ob)


def _fake_window(llr_of_dwell, W=12, stride=2, candidates=3):
    """An object with the history ``_candidate_onsets`` reads: one problem, one mover, whose IMM
    had the log-likelihood ratio llr_of_dwell[i] (manoeuvre over quiet) at window dwell i (c the
    same at every dwell, mu after the update c times the ratio)."""
    from types import SimpleNamespace

    c = np.array([0.9, 0.1])
    states = []
    for llr in llr_of_dwell:
        w = c * np.array([1.0, np.exp(llr)])
        states.append({"mu": (w / w.sum())[None, None], "c": c[None, None].copy()})
    hist = [{"state": {"mu": np.zeros((1, 1, 2)), "c": np.zeros((1, 1, 2))}}] + [{"state": s} for s in states[:-1]]
    return SimpleNamespace(reprocess_window=W, reprocess_stride=stride, reprocess_candidates=candidates,
                           _history=hist, mu=states[-1]["mu"], c=states[-1]["c"])


@pytest.mark.parametrize("start, before, expected", [(6, -1.0, [4, 6, 8]), (7, -2.0, [6, 8, 10]),
                                                     (0, -1.0, [0, 2, 4]), (11, -1.0, [6, 8, 10])])
def test_the_candidate_onsets_are_the_grid_nearest_the_cusum_estimate(start, before, expected):
    """Closed form: a ratio of ``before`` (< 0) at the dwells before ``start`` and +1 from it on
    makes the sum over dwells >= o largest at the grid's onset nearest ``start`` (start 7, before
    -2: the sum is 3 at o = 6 and 4 at o = 8, so 8); its neighbours are tried, shifted inside the
    window at its ends (start 0: 0, 2, 4; start 11: the estimate 10, then 6, 8, 10)."""
    llr = np.where(np.arange(12) >= start, 1.0, before)
    got = Reprocessing._candidate_onsets(_fake_window(llr), np.array([0]), 0)
    assert got[:, 0].tolist() == expected


def test_the_whole_grid_when_the_candidates_cover_it():
    llr = np.where(np.arange(12) >= 5, 1.0, -1.0)
    got = Reprocessing._candidate_onsets(_fake_window(llr, candidates=6), np.array([0]), 0)
    assert got[:, 0].tolist() == [0, 2, 4, 6, 8, 10]
