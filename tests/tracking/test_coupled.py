"""The coupled estimator (core/tracking/coupled.py): its update against the stacked EKF, its
reduction to the decoupled filter when there is nothing to couple, and its consistency."""
import numpy as np
import pytest

from core import api
from core.tracking.coupled import joint_update


def test_sequential_updates_equal_one_stacked_update():
    """For linear measurements, updating a joint Gaussian with two reports one after the other
    equals one update with the stacked measurement (Bar-Shalom, Li and Kirubarajan, Sec. 5.2.5;
    here the plain dense EKF written out in the test)."""
    rng = np.random.default_rng(5)
    n, N = 7, 4
    A = rng.normal(size=(N, n, n))
    P = A @ np.swapaxes(A, 1, 2) + np.eye(n)
    x = rng.normal(size=(N, n))
    H1, H2 = rng.normal(size=(N, 3, n)), rng.normal(size=(N, 3, n))
    R = np.diag([4.0, 1e-2, 1.0])
    y1, y2 = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    xs, Ps = x.copy(), P.copy()
    joint_update(xs, Ps, y1, H1, R)
    # the second innovation must be taken at the updated state: y2 = z2 - H2 x_1
    y2_seq = y2 - np.einsum("nij,nj->ni", H2, xs - x)
    joint_update(xs, Ps, y2_seq, H2, R)
    H = np.concatenate([H1, H2], axis=1)
    Rs = np.kron(np.eye(2), R)
    S = H @ P @ np.swapaxes(H, 1, 2) + Rs
    K = P @ np.swapaxes(H, 1, 2) @ np.linalg.inv(S)
    x_ref = x + np.einsum("nij,nj->ni", K, np.concatenate([y1, y2], axis=1))
    P_ref = P - K @ S @ np.swapaxes(K, 1, 2)
    np.testing.assert_allclose(xs, x_ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Ps, P_ref, rtol=1e-8, atol=1e-9)


def test_the_update_is_masked_and_returns_the_gaussian_log_likelihood():
    x, P = np.zeros((2, 2)), np.tile(np.eye(2), (2, 1, 1))
    H = np.tile(np.eye(2), (2, 1, 1))
    y = np.array([[1.0, 0.0], [1.0, 0.0]])
    ll = joint_update(x, P, y, H, np.eye(2), mask=np.array([True, False]))
    assert np.allclose(x[0], [0.5, 0.0]) and np.allclose(x[1], 0.0) and np.allclose(P[1], np.eye(2))
    assert ll[0] == pytest.approx(-0.5 * (0.5 + 2 * np.log(2.0) + 2 * np.log(2 * np.pi)))


def test_the_own_only_update_moves_its_block_alone_and_its_covariance_is_true():
    """The Schmidt (own-only) update of tracks@coupled's static movers (``gain_rows``): the other
    states' means and their covariance stay as they were, and the covariance it returns is that
    of its errors. Checked by Monte Carlo on a linear model (truth drawn from the prior, one
    report): 40000 draws, the sample covariance of the errors within 3 % of the returned P."""
    rng = np.random.default_rng(11)
    n, M = 5, 40000
    A = rng.normal(size=(n, n))
    P0 = A @ A.T + np.eye(n)
    H = rng.normal(size=(3, n))
    R = np.diag([2.0, 0.5, 1.0])
    truth = rng.multivariate_normal(np.zeros(n), P0, size=M)
    z = truth @ H.T + rng.multivariate_normal(np.zeros(3), R, size=M)
    x, P = np.zeros((M, n)), np.tile(P0, (M, 1, 1))
    joint_update(x, P, z, np.tile(H, (M, 1, 1)), R, gain_rows=slice(1, 3))
    assert np.all(x[:, [0, 3, 4]] == 0.0)
    np.testing.assert_allclose(P[0][np.ix_([0, 3, 4], [0, 3, 4])], P0[np.ix_([0, 3, 4], [0, 3, 4])], rtol=1e-12)
    e = x - truth
    d = 1.0 / np.sqrt(np.diag(P[0]))
    assert np.abs(d[:, None] * (e.T @ e / M - P[0]) * d[None, :]).max() < 0.03  # in units of the sigmas
    optimal_x, optimal_P = np.zeros((1, n)), P0[None].copy()
    joint_update(optimal_x, optimal_P, z[:1], H[None], R)
    np.testing.assert_allclose(P[0][1:3, 1:3], optimal_P[0][1:3, 1:3], rtol=1e-9)  # the block's: the optimal one's


def test_with_nothing_to_couple_it_is_the_decoupled_filter(monkeypatch):
    """Biases switched off and both IMM models the same: the coupled tracks@coupled lane and the
    no_bias lane are the same filter (the joint state's mover blocks are then independent and
    GPB1 and the IMM coincide). They differ only in a new track's first covariance (the exact
    inverse of dz/dx here, the horizontal-range approximation there): measured at most 1.3 cm
    apart in position, and the same RMS HTLE to 0.1 %. The restart of a lost mover is switched
    off (the decoupled tracks have none; with both models quiet the speed changes put reports
    beyond its gate)."""
    from core.tracking import coupled, oracle

    monkeypatch.setattr(coupled, "LOST_GATE", np.inf)
    monkeypatch.setattr(oracle, "LOST_GATE", np.inf)  # the decoupled lane's restart too
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    q = scn.tracker.quiet_q_m2ps3
    scn = api.with_overrides(scn, **{"bias.range_sigma_m": 0.0, "bias.azimuth_sigma_mrad": 0.0,
                                     "bias.platform_sigma_m": 0.0, "tracker.manoeuvre_q_m2ps3": q})
    res = api.run(scn, ("no_bias", "tracks@coupled"), runs=2, seed=1)
    m = res.world.mover_index
    a, b = res.est.track_en[:, 0][:, :, m], res.est.track_en[:, 1][:, :, m]
    ok = res.est.track_valid[:, 0][:, :, m]
    assert np.array_equal(ok, res.est.track_valid[:, 1][:, :, m])
    np.testing.assert_allclose(a[ok], b[ok], rtol=0, atol=0.03)
    assert res.mean_rms_htle("tracks@coupled") == pytest.approx(res.mean_rms_htle("no_bias"), rel=2e-3)


@pytest.fixture(scope="module")
def paper():
    return api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("no_bias", "non_surveyed", "non_surveyed@coupled"),
                   runs=8, seed=1)


def test_coupling_recovers_the_non_surveyed_loss_and_is_consistent(paper):
    """The issue's goals, measured at 20 runs: non_surveyed@coupled 3.23 m against the decoupled
    6.05 m (<= 0.8 x) and no_bias 2.46 m (<= 1.6 x); its bias NEES 5.2 (5 dof) in band at 97 % of
    the dwells where the decoupled filter's is 27 / 13 and never in band; the static movers'
    NEES 2.2 (2 dof) against 307."""
    from core.evaluation.consistency import consistency_shares

    assert paper.mean_rms_htle("non_surveyed@coupled") <= 0.8 * paper.mean_rms_htle("non_surveyed")
    assert paper.mean_rms_htle("non_surveyed@coupled") <= 1.6 * paper.mean_rms_htle("no_bias")
    shares = consistency_shares(paper)
    assert shares["non_surveyed@coupled"]["bias_nees_in_band"] > 0.8
    assert shares["non_surveyed"]["bias_nees_in_band"] < 0.2
    m = (paper.times_s >= paper.window()[0]) & (paper.times_s <= paper.window()[1])
    st = np.nanmean(paper.est.track_nees[m][:, 2][:, :, paper.world.static_index])
    assert 1.0 < st < 4.0


def test_coupled_modes_parse_and_refuse_malformed_names():
    assert api.parse_modes("non_surveyed+tracks@coupled")[0].name == "non_surveyed+tracks@coupled"
    for bad, needle in (("bias_comp@coupled", "needs a fiducial mode"), ("surveyed@joint", "unknown suffix")):
        with pytest.raises(ValueError, match=needle):
            api.parse_modes(bad)


def test_a_lost_mover_restarts_instead_of_dragging_the_biases(monkeypatch, coupled_estimators):
    """On the dense grid (10 movers) some decoupled oracle tracks lose their target for good
    (a start on the wrong leg, a long MDV notch: per-track RMS of hundreds of metres); the
    coupled estimator restarts a mover whose report lies beyond chi2_3(1 - 1e-6) of its
    prediction instead of updating the joint state with it. Expected from the construction:
    some restarts, and every mover's per-run RMS HTLE under 150 m where the decoupled lane has
    one over 1 km (a lost track gives km; mover-003's 90 s in the MDV notch, coasting, gives
    about 100 m in both lanes)."""
    from core.tracking import oracle

    monkeypatch.setattr(oracle, "LOST_GATE", np.inf)  # the decoupled lane without its own restart
    made = coupled_estimators
    scn = api.load_scenario(api.SCENARIO_DIR / "sweeps" / "variants" / "dense_010.toml")
    res = api.run(scn, ("tracks", "tracks@coupled"), runs=4, seed=1)
    assert made and made[0].restarts > 0
    t = res.times_s
    lo, hi = res.window()
    w = (t >= lo) & (t <= hi)
    per_track = np.sqrt(np.nanmean(res.htle[w] ** 2, axis=0))  # (L, R, T)
    movers = ~res.is_static
    assert np.nanmax(per_track[0][:, movers]) > 1000.0  # the decoupled lane has a lost track
    assert np.nanmax(per_track[1][:, movers]) < 150.0


def test_no_paper_report_lies_beyond_the_gate_of_both_imm_models(monkeypatch, coupled_estimators):
    """At a 1e-6 gate a consistent filter puts a report beyond it about once per 10^6 reports; the
    paper scenario's 8 runs hold about 2 x 10^4 mover reports. The gate is the smaller distance
    over the two IMM models (``CoupledEstimator._outside_gate``, as the decoupled oracle's):
    measured (8 runs, seed 1, surveyed@ and non_surveyed@coupled), no report beyond it. Under the
    moment-matched block's S alone (before), a mover's first reports in a speed ramp, which only
    the manoeuvre model explains, lay beyond it at every ramp and restarted the block from one
    report (on the dense grid, onto the wrong leg of a bend)."""
    from core.tracking import coupled

    log = []
    real = coupled.CoupledEstimator._lost_again

    def lost_again(self, m, r, out, t_s):
        if out.any():
            log.append((t_s, m))
        return real(self, m, r, out, t_s)

    monkeypatch.setattr(coupled.CoupledEstimator, "_lost_again", lost_again)
    made = coupled_estimators
    api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("surveyed@coupled", "non_surveyed@coupled"), runs=8, seed=1)
    assert made and made[0].restarts == 0 and made[0].outliers == 0
    assert log == []
