"""The coupled estimator with the measurement-driven tracker (core/tracking/coupled_tracker.py):
its low-rank update against the dense joint EKF, and on the paper scenario with gnn its gain
over the decoupled scheme, its consistency and that the other lanes stay as they were."""
import numpy as np
import pytest

from core import api
from core.budget import block_capacity, joint_state_bytes
from core.evaluation.consistency import consistency_shares, nees_figures
from core.kernels.coupled_bundles import PairPosterior, PairPrior, PairReport
from core.tracking.coupled import joint_update
from core.tracking.coupled_tracker import joint_time_update, lowrank_update, point_updates, road_pair_updates


def test_the_compiled_joint_time_update_equals_its_numpy_form():
    """``joint_time_update`` against the NumPy form it replaced (CoupledTracker.time_update as of
    commit 84b00ca): the biases' OU decay on rows then columns plus Q, then every road block's
    s <- s + dt s_dot on rows, then columns; the same values (exact equality)."""
    rng = np.random.default_rng(3)
    B, nb, C, dt = 4, 10, 5, 2.5
    n = nb + 4 + 2 * C
    A = rng.normal(size=(B, n, n))
    P = A @ np.swapaxes(A, 1, 2)
    x = rng.normal(size=(B, n))
    Fb, Qb = rng.uniform(0.9, 1.0, nb), rng.uniform(0.0, 1.0, nb)
    i_block = nb + 4 + 2 * np.arange(C)
    road = rng.random((B, C)) < 0.5
    x_ref, P_ref = x.copy(), P.copy()
    x_ref[:, :nb] *= Fb
    P_ref[:, :nb, :] *= Fb[None, :, None]
    P_ref[:, :, :nb] *= Fb[None, None, :]
    P_ref[:, np.arange(nb), np.arange(nb)] += Qb
    d = dt * road
    x_ref[:, i_block] += d * x_ref[:, i_block + 1]
    P_ref[:, i_block, :] += d[:, :, None] * P_ref[:, i_block + 1, :]
    P_ref[:, :, i_block] += d[:, None, :] * P_ref[:, :, i_block + 1]
    joint_time_update(x, P, Fb, Qb, i_block, road, dt)
    assert np.array_equal(x, x_ref) and np.array_equal(P, P_ref)


def test_the_low_rank_update_equals_the_dense_joint_update():
    """A report measures a track block and the sensor's biases (7 of n states): updating with
    the 3 x 7 Jacobian on those states equals the dense EKF (``coupled.joint_update``, itself
    checked against the stacked update) with the Jacobian scattered into n columns."""
    rng = np.random.default_rng(11)
    N, n = 5, 24
    A = rng.normal(size=(N, n, n))
    P = A @ np.swapaxes(A, 1, 2) + np.eye(n)
    x = rng.normal(size=(N, n))
    idx = np.stack([np.concatenate([rng.choice(np.arange(10, n, 2), 1) + np.arange(2), np.arange(5)])
                    for _ in range(N)])
    Hl = rng.normal(size=(N, 3, 7))
    R = np.tile(np.diag([4.0, 1e-2, 1.0]), (N, 1, 1))
    y = rng.normal(size=(N, 3))
    H = np.zeros((N, 3, n))
    for i in range(N):
        H[i][:, idx[i]] = Hl[i]
    x_ref, P_ref = x.copy(), P.copy()
    ll_ref = joint_update(x_ref, P_ref, y, H, R[0])
    ll = lowrank_update(x, P, idx, Hl, y, R)
    np.testing.assert_allclose(x, x_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(ll, ll_ref, rtol=1e-12)


def test_the_own_block_update_is_the_schmidt_update_in_joseph_form():
    """own_only rows: the gain is the optimal gain's rows of the track's two states, zero
    elsewhere; the covariance the Joseph form (I - K H) P (I - K H)' + K R K' for that gain
    (written out densely here), so no other state's mean moves and P stays honest."""
    rng = np.random.default_rng(12)
    N, n = 4, 20
    A = rng.normal(size=(N, n, n))
    P = A @ np.swapaxes(A, 1, 2) + np.eye(n)
    x = rng.normal(size=(N, n))
    idx = np.tile(np.concatenate([[12, 13], np.arange(5)]), (N, 1))
    Hl = rng.normal(size=(N, 3, 7))
    R = np.tile(np.diag([4.0, 1e-2, 1.0]), (N, 1, 1))
    y = rng.normal(size=(N, 3))
    own = np.array([True, False, True, True])
    H = np.zeros((N, 3, n))
    H[:, :, idx[0]] = Hl
    S = H @ P @ np.swapaxes(H, 1, 2) + R
    K = P @ np.swapaxes(H, 1, 2) @ np.linalg.inv(S)
    K[own] = np.where(np.isin(np.arange(n), [12, 13])[None, :, None], K[own], 0.0)
    IKH = np.eye(n) - K @ H
    P_ref = IKH @ P @ np.swapaxes(IKH, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)
    x_ref = x + np.einsum("nij,nj->ni", K, y)
    lowrank_update(x, P, idx, Hl, y, R, own)
    np.testing.assert_allclose(x, x_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8, atol=1e-8)
    assert np.all(x[own][:, :5] == x_ref[own][:, :5])


def test_block_capacity_and_memory():
    assert block_capacity(40, 8) == 16 and block_capacity(10, 8) == 10
    n = 10 + 2 * 5 + 2 * 16  # two sensors' biases, five surveyed locations, 16 blocks
    assert joint_state_bytes(60, 2, 5, 16) == 6 * 8 * 60 * n * n


def test_a_joint_state_that_does_not_fit_is_refused_before_it_is_built():
    """The dense grid (200 movers, 156 track slots) at 10000 runs of two coupled modes: the
    joint states alone would need about 6 * 8 * 20000 * (10 + 2 * 5 + 2 * 156)^2 bytes = 99 GiB."""
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "dense_grid.toml"), **{"tracker.association": "gnn"})
    with pytest.raises(ValueError, match=r"runs = 10000: the coupled estimator's joint states .* at most \d+ runs fit"):
        api.run(scn, ("surveyed@coupled", "tracks@coupled"), runs=10000)


@pytest.fixture(scope="module")
def gnn_runs():
    """The paper scenario with gnn, 4 runs: the decoupled and the coupled non-surveyed lanes and
    the consider filter together, and the decoupled lane alone."""
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"tracker.association": "gnn"})
    both = api.run(scn, ("non_surveyed", "non_surveyed@coupled", "tracks@coupled", "consider"), runs=4, seed=3)
    alone = api.run(scn, ("non_surveyed",), runs=4, seed=3)
    return both, alone


def test_coupled_gnn_beats_the_decoupled_scheme_and_is_consistent(gnn_runs):
    """The done-when figures of issue 11 with gnn: the coupled non-surveyed lane below the
    decoupled one, its bias NEES in band. Against the bound: since the road IMM's quiet PSD is
    1e-8 (2026-12-24) the bound is that of nearly constant speeds, which the speed ramps leave
    behind (evaluation.pcrlb): measured here (4 runs, seed 3) non_surveyed@coupled 3.27 m against
    a bound of 1.63 m (2.0x), tracks@coupled 4.5 m against 2.4 m; before, 1.1-1.3x of a bound
    made with the quiet PSD 1e-4."""
    both, _ = gnn_runs
    rms, bound = both.mean_rms_htle, both.mean_pcrlb
    assert rms("non_surveyed@coupled") < rms("non_surveyed")
    assert bound("non_surveyed@coupled") < rms("non_surveyed@coupled") < 2.5 * bound("non_surveyed@coupled")
    assert bound("tracks@coupled") < rms("tracks@coupled") < 2.5 * bound("tracks@coupled")
    shares = consistency_shares(both)
    for mode in ("non_surveyed@coupled", "tracks@coupled"):
        assert shares[mode]["bias_nees_in_band"] > 0.8, mode
    assert shares["non_surveyed"]["bias_nees_in_band"] < 0.4
    # the joint covariances stay positive definite (the blocks started in one dwell are
    # correlated through the bias error, ``CoupledTracker._start``)
    Pb = both.est.bias_P[:, 1:, 0]
    assert np.linalg.eigvalsh(Pb).min() > 0


def test_tracks_coupled_static_tracks_are_own_only_blocks_with_honest_covariances(gnn_runs):
    """With gnn, tracks@coupled's recognised static tracks get blocks of the joint state whose
    every report is own-only (``CoupledTracker.fiducials``): their covariance carries the bias
    error they inherit. Measured (4 runs, seed 3): static-mover NEES median 1.73 of its 2 dof,
    as non_surveyed@coupled's 1.76 (their errors share the biases'); before, plain tracks that
    ignore the bias, 108.8."""
    both, _ = gnn_runs
    f = nees_figures(both)
    assert f["tracks@coupled"]["static_movers (e, n)"]["median_over_dof"] < 2.5
    assert f["non_surveyed"]["static_movers (e, n)"]["median_over_dof"] > 20.0  # the decoupled plain tracks


def test_the_decoupled_lanes_are_unchanged_next_to_coupled_ones(gnn_runs):
    """The coupled lanes run in a loop of their own; merged back, the decoupled lane's tracks,
    biases and tracker figures are bit for bit those of running it alone."""
    both, alone = gnn_runs
    for f in ("track_en", "bias_est", "bias_nees", "track_nees"):
        np.testing.assert_array_equal(getattr(both.est, f)[:, 0], getattr(alone.est, f)[:, 0])
    tb, ta = both.est.tracker, alone.est.tracker
    np.testing.assert_array_equal(tb.report_track[:, 0], ta.report_track[:, 0])
    np.testing.assert_array_equal(tb.purity[0], ta.purity[0])
    np.testing.assert_array_equal(tb.gospa.gospa_m[:, 0], ta.gospa.gospa_m[:, 0])
    assert tb.fiducial_updates[0] == ta.fiducial_updates[0]
    assert tb.fiducial_updates[1] > 0  # the coupled lane's joint updates are logged too


def test_the_consider_filter_with_gnn_keeps_honest_track_covariances(gnn_runs):
    """Measured at 20 runs (README): with gnn the consider filter's mover NEES in s is 0.8-0.9
    (1 dof) and its static tracks' 2-dof NEES about 2, where the decoupled modes' static tracks
    reach about 300 (their covariance shrinks as 1/N under a bias that does not). Here, 4 runs:
    both inside generous bounds, and the biases are not estimated (the prior, mean 0)."""
    res, _ = gnn_runs
    lane = res.mode_names.index("consider")
    m = (res.times_s >= res.window()[0]) & (res.times_s <= res.window()[1])
    w = res.world
    mover = np.nanmean(res.est.track_nees_position[m][:, lane][..., w.mover_index])
    static = np.nanmean(res.est.track_nees[m][:, lane][..., w.static_index])
    decoupled_static = np.nanmean(res.est.track_nees[m][:, 0][..., w.static_index])
    assert 0.5 < mover < 1.5
    assert static < 4.0 < 50.0 < decoupled_static
    assert np.all(res.est.bias_est[:, lane] == 0.0) and np.all(np.isnan(res.est.bias_nees[:, lane]))


def test_a_reused_family_slot_does_not_inherit_the_old_tracks_block():
    """Initiation may give a deleted track's family slot to a new track in the same dwell; the
    link from that slot to the old track's block must go (it did not once: on the clutter file
    with gnn three runs of non_surveyed@coupled then updated a freed block with a report 5-9 km
    from it and the biases ran off by kilometres). Slot 0 of problem 0 holds track 7 in block
    2; the slot now holds track 9; slot 1 still holds track 4 in block 0."""
    from types import SimpleNamespace

    from core.tracking.coupled_tracker import CoupledTracker

    stub = SimpleNamespace(fam_blk=np.array([[2, 0]]), blk_uid=np.array([[4, -1, 7]]),
                           pool=SimpleNamespace(f_uid=np.array([[9, 4]])))
    CoupledTracker._unlink(stub)
    assert stub.fam_blk.tolist() == [[-1, 0]]


def _random_joint(rng, N, n):
    A = rng.normal(size=(N, n, n))
    return rng.normal(size=(N, n)), A @ np.swapaxes(A, 1, 2) + np.eye(n)


def test_the_compiled_point_updates_equal_the_numpy_update():
    """``point_updates`` (numba, in place on the chosen rows) against ``lowrank_update``, optimal
    and Schmidt rows mixed; the other rows untouched."""
    rng = np.random.default_rng(31)
    N, n = 6, 22
    x, P = _random_joint(rng, N, n)
    rows = np.array([4, 0, 2])
    idx = np.stack([np.concatenate([[10 + 2 * i, 11 + 2 * i], np.arange(5)]) for i in range(3)])
    Hl = rng.normal(size=(3, 3, 7))
    R = np.tile(np.diag([4.0, 1e-2, 1.0]), (3, 1, 1))
    y = rng.normal(size=(3, 3))
    own = np.array([False, True, False])
    xr, Pr = x[rows].copy(), P[rows].copy()
    lowrank_update(xr, Pr, idx, Hl, y, R, own)
    xc, Pc = x.copy(), P.copy()
    point_updates(xc, Pc, rows, idx, Hl, y, R, own)
    np.testing.assert_allclose(xc[rows], xr, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(Pc[rows], Pr, rtol=1e-9, atol=1e-9)
    untouched = np.setdiff1d(np.arange(N), rows)
    assert np.array_equal(xc[untouched], x[untouched]) and np.array_equal(Pc[untouched], P[untouched])


def test_the_compiled_road_pair_update_equals_the_numpy_composition():
    """``road_pair_updates`` against the same steps in NumPy: each IMM model's block set into
    the joint state (cross-covariances shared), ``lowrank_update``, weights c_j N(y_j; 0, S_j)
    normalised, and the moment-matched mixture (spread included)."""
    rng = np.random.default_rng(32)
    N, n, M = 5, 24, 4
    x, P = _random_joint(rng, N, n)
    rows = np.array([3, 1, 0, 4])
    blk = 10 + 2 * np.array([0, 3, 5, 1])
    idx = np.concatenate([blk[:, None] + np.arange(2), np.tile(np.arange(5), (M, 1))], axis=1)
    xb = rng.normal(size=(M, 2, 2))
    B = rng.normal(size=(M, 2, 2, 2))
    Pb = B @ np.swapaxes(B, -1, -2) + np.eye(2)
    Hl = rng.normal(size=(M, 2, 3, 7))
    y = rng.normal(size=(M, 2, 3))
    R = np.tile(np.diag([4.0, 1e-2, 1.0]), (M, 2, 1, 1))
    own = np.array([False, False, True, False])
    c = np.array([[0.9, 0.1], [0.5, 0.5], [0.2, 0.8], [0.99, 0.01]])
    xs, Ps, lls = [], [], []
    for j in range(2):
        xj, Pj = x[rows].copy(), P[rows].copy()
        for m in range(M):
            xj[m, blk[m]:blk[m] + 2] = xb[m, j]
            Pj[m, blk[m]:blk[m] + 2, blk[m]:blk[m] + 2] = Pb[m, j]
        lls.append(lowrank_update(xj, Pj, idx, Hl[:, j], y[:, j], R[:, j], own))
        xs.append(xj)
        Ps.append(Pj)
    lw = np.log(c) + np.stack(lls, axis=-1)
    w = np.exp(lw - lw.max(axis=-1, keepdims=True))
    w /= w.sum(axis=-1, keepdims=True)
    x_ref = w[:, :1] * xs[0] + w[:, 1:] * xs[1]
    P_ref = sum(w[:, j, None, None] * (Ps[j] + (xs[j] - x_ref)[:, :, None] * (xs[j] - x_ref)[:, None, :])
                for j in range(2))
    xo, Po, wo = np.empty_like(xb), np.empty_like(Pb), np.empty((M, 2))
    xc, Pc = x.copy(), P.copy()
    road_pair_updates(xc, Pc, rows, idx, PairPrior(xb, Pb, c), PairReport(Hl, y, R), own, PairPosterior(xo, Po, wo))
    np.testing.assert_allclose(wo, w, rtol=1e-10)
    np.testing.assert_allclose(xc[rows], x_ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Pc[rows], P_ref, rtol=1e-8, atol=1e-8)
    for j in range(2):
        np.testing.assert_allclose(xo[:, j], [xs[j][m, blk[m]:blk[m] + 2] for m in range(M)], rtol=1e-9, atol=1e-9)
