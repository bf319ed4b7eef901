"""The compiled coupled estimator (core/kernels/coupled_steps.py, ``CoupledEstimator.compiled``,
``CoupledTracker.compiled``) against its NumPy reference (``compiled = False``: for the oracle
dense Joseph-form updates, one NumPy call per target and model; with gnn / mht the predictions
in NumPy and one ``point_updates`` / ``road_pair_updates`` call per round), run on the same code
and the same measurements.

Tolerance: the two differ in rounding only (the whitened low-rank update P - G'G against the
dense Joseph form, Cholesky and closed-form 3 x 3 inverses against LAPACK, the collapse's
summation order). Measured on the paper scenario (2026-12-24, the day's IMM parameters) as
max |compiled - reference| / max |reference| over each float array of ``est``: 20 runs, every
dwell, non_surveyed@coupled + surveyed@coupled + tracks@coupled, worst 1.1e-10 (oracle),
1.0e-10 (gnn, mht); the worst array manoeuvre_prob, then bias_nees 2e-11, bias_est 1.1e-11,
track_en 8e-13; booleans and counts equal; mean RMS HTLE equal to 1e-12 relative. Against the
code before the kernels (commit 26e1054's coupled.py and coupled_tracker.py on the same tree):
2.5e-11 (oracle), 1.0e-10 (gnn), 5.9e-11 (mht). The tests below (2 runs, dwells 100-500 s)
assert REL_TOL = 1e-9 of each array's scale."""

import numpy as np
import pytest

from core import api
from core.kernels import coupled_steps as ck
from core.tracking import coupled, coupled_tracker
from tests.checks import assert_est_arrays_match

REL_TOL = 1e-9
"""max |compiled - reference| / max |reference| per array of est (measured <= 1.0e-10)."""


def _joint(rng, n, inactive=0):
    """A random joint state x (n,), P (n, n) exactly symmetric and positive definite, its last
    ``inactive`` states uncorrelated with the rest (P = I there, x = 0: a free block)."""
    m = n - inactive
    A = rng.normal(size=(m, m))
    P = np.eye(n)
    P[:m, :m] = A @ A.T + np.eye(m)
    P = np.triu(P) + np.triu(P, 1).T
    x = np.zeros(n)
    x[:m] = rng.normal(size=m)
    return x, P


def test_the_whitened_report_update_equals_the_dense_joseph_update():
    """``coupled_steps._report_update`` (P - G'G, G = L^-1 Q) against the NumPy reference's dense
    Joseph-form ``coupled.joint_update`` with the 3 x 7 Jacobian scattered into n columns: the
    same mean, covariance and likelihood to rounding, and P stays exactly symmetric."""
    rng = np.random.default_rng(21)
    n = 26
    for _ in range(5):
        x, P = _joint(rng, n)
        idx = np.concatenate([[14, 15], np.arange(5)]).astype(np.int64)
        Hl = rng.normal(size=(3, 7))
        y = rng.normal(size=3)
        R = np.diag([4.0, 1e-2, 1.0])
        H = np.zeros((1, 3, n))
        H[0][:, idx] = Hl
        x_ref, P_ref = x[None].copy(), P[None].copy()
        ll_ref = coupled.joint_update(x_ref, P_ref, y[None], H, R)[0]
        ll = ck._report_update(x, P, idx, Hl, y, R, ck._fast_scratch(n), n, True, True)
        np.testing.assert_allclose(x, x_ref[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(P, P_ref[0], rtol=1e-11, atol=1e-11)
        assert ll == pytest.approx(ll_ref, rel=1e-12)
        assert np.array_equal(P, P.T)


def test_the_whitened_pair_update_equals_road_pair_row():
    """``coupled_steps._pair_update`` (a road report under both IMM models, collapsed) against
    ``_road_pair_row`` (tested against the NumPy ``lowrank_update`` composition in
    test_coupled_tracker.py): the same joint state, model posteriors and weights; P exactly
    symmetric."""
    rng = np.random.default_rng(22)
    n = 26
    for _ in range(5):
        x, P = _joint(rng, n)
        idx = np.concatenate([[20, 21], np.arange(5, 10)]).astype(np.int64)
        A = rng.normal(size=(2, 2, 2))
        xb = rng.normal(size=(2, 2))
        Pb = P[20:22, 20:22] + A @ np.swapaxes(A, 1, 2) + np.eye(2)  # each model's joint stays positive
        Hl = rng.normal(size=(2, 3, 7))
        y = rng.normal(size=(2, 3))
        R = np.tile(np.diag([4.0, 1e-2, 1.0]), (2, 1, 1))
        c = np.array([0.8, 0.2])
        out = [np.empty((2, 2)), np.empty((2, 2, 2)), np.empty(2)]
        ref = [np.empty((2, 2)), np.empty((2, 2, 2)), np.empty(2)]
        x_ref, P_ref = x.copy(), P.copy()
        prior, report = ck.PairPrior(xb, Pb, c), ck.PairReport(Hl, y, R)
        assert ck._road_pair_row(x_ref, P_ref, idx, prior, report, False, ck.PairPosterior(*ref), ck._pair_scratch(n))
        assert ck._pair_update(x, P, idx, prior, report, ck.PairPosterior(*out), ck._fast_scratch(n), n, False,
                               np.inf) == ck.PAIR_UPDATED
        np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(P, P_ref, rtol=1e-11, atol=1e-11)
        for a, b in zip(out, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        assert np.array_equal(P, P.T)


def test_the_updates_on_the_active_states_leave_the_uncorrelated_ones_and_equal_the_full_ones():
    """States after ne uncorrelated with the first ne (free blocks): the updates over [0, ne)
    equal those over every state on [0, ne) and leave the rest exactly as it was."""
    rng = np.random.default_rng(23)
    n, ne = 36, 26
    x, P = _joint(rng, n, inactive=n - ne)
    idx = np.concatenate([[14, 15], np.arange(5)]).astype(np.int64)
    Hl, y, R = rng.normal(size=(3, 7)), rng.normal(size=3), np.diag([4.0, 1e-2, 1.0])
    xa, Pa = x.copy(), P.copy()
    ck._report_update(x, P, idx, Hl, y, R, ck._fast_scratch(n), n, False, False)
    ck._report_update(xa, Pa, idx, Hl, y, R, ck._fast_scratch(n), ne, False, False)
    assert np.array_equal(xa, x) and np.array_equal(Pa, P)


def _both(monkeypatch, modes, runs=2, end_s=500.0, covariance_runs=1, **overrides):
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"time.end_s": end_s, **overrides})
    fast = api.run(scn, modes, runs=runs, seed=1, covariance_runs=covariance_runs)
    monkeypatch.setattr(coupled.CoupledEstimator, "compiled", False)
    monkeypatch.setattr(coupled_tracker.CoupledTracker, "compiled", False)
    ref = api.run(scn, modes, runs=runs, seed=1, covariance_runs=covariance_runs)
    return fast, ref


def _assert_same(fast, ref):
    assert assert_est_arrays_match(fast, ref, REL_TOL) >= 8


@pytest.mark.parametrize("modes, covariance_runs", [(("non_surveyed@coupled",), 1),
                                                     (("surveyed@coupled", "tracks@coupled"), 2)])
def test_the_compiled_coupled_estimator_equals_the_numpy_reference(monkeypatch, modes, covariance_runs):
    """Every array of est (tracks, covariances, NEES, biases, their NEES, fiducial counts) of the
    compiled kernels equals the NumPy reference's to REL_TOL of its scale; so does HTLE.
    tracks@coupled takes its static movers' reports in own-only (Schmidt) updates; with two
    lanes and full covariances of both runs the record's lane / run split is checked too."""
    fast, ref = _both(monkeypatch, modes, covariance_runs=covariance_runs)
    _assert_same(fast, ref)
    for m in modes:
        assert fast.mean_rms_htle(m) == pytest.approx(ref.mean_rms_htle(m), rel=1e-9)


def test_coasting_movers_are_the_same_in_both(monkeypatch):
    """Movers that miss updates take the coasting PSD (``target_filter.coast_psd``; the compiled
    ``joint_predict`` through motion.q_gap, the NumPy ``_imm_predict`` on top of the models' own q): the
    same results to REL_TOL. The paper file's rate (1.2e-3 per s) raised a hundredfold so that
    the coasting share is not lost in the rounding; the spy checks that some movers coasted."""
    gaps = []
    orig = coupled.CoupledEstimator._coast_psd

    def spy(self, dwell):
        q = orig(self, dwell)
        gaps.append(int((q > 0).sum()))
        return q

    monkeypatch.setattr(coupled.CoupledEstimator, "_coast_psd", spy)
    fast, ref = _both(monkeypatch, ("non_surveyed@coupled", "tracks@coupled"),
                      **{"tracker.coast_ramp_rate_per_s": 0.12, "detection.probability": 0.7})
    assert sum(gaps) > 0
    _assert_same(fast, ref)


def test_the_compiled_joint_covariances_stay_exactly_symmetric_and_positive(monkeypatch, coupled_estimators):
    """At the end of a run (all dwells, 3 runs): every joint covariance of the compiled oracle
    estimator exactly symmetric and positive definite."""
    made = coupled_estimators
    api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("non_surveyed@coupled", "surveyed@coupled"), runs=3, seed=2)
    P = made[0].P
    assert np.array_equal(P, np.swapaxes(P, 1, 2))
    assert np.linalg.eigvalsh(P).min() > 0


def test_a_lost_mover_restarts_the_same_in_both(monkeypatch, coupled_estimators):
    """A tight lost-mover gate makes restarts frequent (the kernel stops a problem there and the
    NumPy ``_start`` restarts the block): the same restarts and the same results."""
    made = coupled_estimators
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
    counts and report-to-track assignments the same (to REL_TOL)."""
    modes = ("non_surveyed@coupled", "surveyed@coupled", "tracks@coupled", "consider")
    fast, ref = _both(monkeypatch, modes, **{"tracker.association": association})
    _assert_same(fast, ref)
    assert np.array_equal(fast.est.tracker.tracks_confirmed, ref.est.tracker.tracks_confirmed)
    assert np.array_equal(fast.est.tracker.report_track, ref.est.tracker.report_track)


@pytest.mark.parametrize("association", ["oracle", "gnn"])
def test_the_updates_are_the_same_on_any_number_of_threads(association):
    """``joint_update`` and ``tracker_updates`` run their problems in chunks on numba's threads
    (as the tracker's phases, ``core.tracking.parallel``): one thread and two give the same
    arrays, bit for bit."""
    import numba

    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"time.end_s": 500.0,
                                                                         "tracker.association": association})
    modes = ("non_surveyed@coupled", "surveyed@coupled")
    threads = numba.get_num_threads()
    two = api.run(scn, modes, runs=3, seed=1)
    numba.set_num_threads(1)
    try:
        one = api.run(scn, modes, runs=3, seed=1)
    finally:
        numba.set_num_threads(threads)
    for name in ("track_en", "track_P_en", "bias_est", "bias_P", "bias_nees", "track_nees"):
        assert np.array_equal(getattr(one.est, name), getattr(two.est, name), equal_nan=True), name


def test_the_dense_grid_matches_the_reference_through_a_lost_positive_definiteness(monkeypatch, coupled_estimators):
    """The 10-mover dense grid, 4 runs (as test_coupled's lost-mover test): many restarts; with
    some IMM parameters a joint covariance loses positive definiteness in one run (the IMM
    model-conditioned block under shared cross-covariances: run 2 from dwell 574 with those of
    commit 9b26e2e before the coupled lost-track rule), where the innovation covariance is
    indefinite and the compiled updates take it as the NumPy reference does
    (``_whitened_gain``). The same restarts, every mover's per-run RMS HTLE the same to 1e-6;
    after such a loss the rounding differences grow (measured then, of each array's scale:
    track_en 8e-9, bias_est 7e-7, bias_nees 7e-5, track_nees 2e-4; without one 1e-11)."""
    made = coupled_estimators
    scn = api.load_scenario(api.SCENARIO_DIR / "sweeps" / "variants" / "dense_010.toml")
    fast = api.run(scn, ("tracks@coupled",), runs=4, seed=1)
    monkeypatch.setattr(coupled.CoupledEstimator, "compiled", False)
    ref = api.run(scn, ("tracks@coupled",), runs=4, seed=1)
    assert made[0].restarts == made[1].restarts > 0
    for name, tol in (("track_en", 1e-7), ("bias_est", 1e-5), ("bias_nees", 1e-3), ("track_nees", 1e-3)):
        a, b = getattr(fast.est, name), getattr(ref.est, name)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        ok = ~np.isnan(b)
        assert np.max(np.abs(a[ok] - b[ok])) <= tol * np.max(np.abs(b[ok])), name
    t = ref.times_s
    lo, hi = ref.window()
    w = (t >= lo) & (t <= hi)
    rms = [np.sqrt(np.nanmean(r.htle[w] ** 2, axis=0)) for r in (fast, ref)]
    np.testing.assert_allclose(rms[0], rms[1], rtol=1e-6)
