"""Tests for core.evaluation.joint_dwell (one dwell of the coupled estimator, replayed).

Where the expected values come from:
- the replay's posterior: the result's own stored biases (the compiled estimator's record,
  ``EstimationResult.bias_est`` / ``bias_sigma``); the replay with the kernels against the one
  with the NumPy reference at every dwell (``reference="all"``);
- the stacked joint update: ``core.tracking.coupled.joint_update`` (the estimator's Joseph form)
  on the same x, P, y, H, R;
- the cross-covariances zeroed: ``core.filters.bias_filter.compound_update`` (the decoupled
  filter's information-form compound update) with P_b, H_b, S_f = H_f P_f H_f' + R_2 built here
  from the predicted joint state;
- the predicted bias block: ``bias_filter.bias_predict`` (exact OU step) of the previous posterior;
- H and y of a static fiducial: ``core.models.measurement.measure`` at ``frame.ground`` of the
  predicted block (Jacobian dz_dd R_s J, dz_db);
- sigma / correlation / NEES by their definitions (sqrt diag, P_ij / (s_i s_j), e' P^-1 e) and
  the NEES band from scipy's chi-square.
"""
import numpy as np
import pytest
from scipy import stats

from core import api
from core.estimation.parameters import bias_prior, road_table
from core.evaluation import joint_dwell as J
from core.filters.bias_filter import bias_predict, compound_update
from core.filters.kalman import wrap_angle
from core.models.measurement import measure
from core.tracking.coupled import joint_update

RUNS = 4
MODES = ["surveyed@coupled", "non_surveyed@coupled", "tracks@coupled", "surveyed"]


@pytest.fixture(scope="module")
def scn():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def res(scn):
    return api.run(scn, MODES, runs=RUNS, seed=1)


@pytest.fixture(scope="module", params=["surveyed@coupled", "non_surveyed@coupled", "tracks@coupled"])
def jd(request, res):
    return api.joint_dwell(res, request.param)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_api_exports_the_function_and_its_type():
    assert "joint_dwell" in api.__all__ and "JointDwell" in api.__all__
    assert api.JointDwell is J.JointDwell


def test_only_coupled_oracle_modes_are_replayed(res):
    assert J.coupled_modes(res) == MODES[:3]
    with pytest.raises(ValueError, match="coupled modes"):
        api.joint_dwell(res, "surveyed")
    with pytest.raises(ValueError, match="run"):
        api.joint_dwell(res, "surveyed@coupled", run=RUNS)
    with pytest.raises(ValueError, match="k = "):
        api.joint_dwell(res, "surveyed@coupled", k=res.times_s.size)
    with pytest.raises(ValueError, match="reference"):
        api.joint_dwell(res, "surveyed@coupled", reference="fast")


def test_the_dwell_is_the_one_nearest_the_window_middle_with_reports(res, jd):
    li = res.mode_names.index(jd.mode)
    assert res.est.n_fiducials[jd.k, li, 0] > 0
    assert abs(jd.t_s - 0.5 * sum(res.window())) <= 6.0  # two sensors at a 3 s revisit
    assert jd.t_s == res.times_s[jd.k] and jd.sensor == res.world.dwell_sensor[jd.k]
    assert api.joint_dwell(res, jd.mode) is jd  # cached


def test_the_blocks_cover_the_joint_state(res, jd):
    w = res.world
    kinds = [b.kind for b in jd.blocks]
    n_static = 0 if jd.mode.startswith("tracks") else res.scenario.fiducials.static_movers_used
    assert kinds == ["bias"] * w.n_sensors + ["static"] * n_static + ["mover"] * w.mover_index.size
    n = jd.x_pred.shape[1]
    unused = 2 * res.scenario.fiducials.static_movers_used if jd.mode.startswith("tracks") else 0
    assert sum(b.size for b in jd.blocks) + unused == n == len(jd.labels)
    assert jd.labels.count("(unused)") == unused
    cover = np.zeros(n, int)
    for b in jd.blocks:
        cover[b.index] += 1
        assert jd.labels[b.start] == f"{b.name}.{b.components[0]}"
    assert (cover <= 1).all() and cover.sum() == n - unused
    assert jd.bias_block.sensor == jd.sensor and jd.bias_block.name == w.sensor_names[jd.sensor]
    assert {b.name for b in jd.blocks if b.target >= 0} <= set(w.target_names)


def test_the_replay_reproduces_the_results_stored_biases(jd):
    f = jd.update("filter")
    bs = jd.bias_block.index
    np.testing.assert_allclose(f.x[:, bs], jd.stored_bias, rtol=0, atol=1e-9 * np.abs(jd.stored_bias).max())
    np.testing.assert_allclose(f.bias_sigma, jd.stored_bias_sigma, rtol=1e-9)


def test_the_kernel_replay_equals_the_numpy_reference_at_every_dwell(res):
    mode = "non_surveyed@coupled"
    k = J.joint_dwell_index(res, mode, time_s=250.0)
    a = api.joint_dwell(res, mode, k=k)
    b = api.joint_dwell(res, mode, k=k, reference="all")
    assert _rel(a.P_pred, b.P_pred) < 1e-9 and _rel(a.x_pred, b.x_pred) < 1e-9
    for ua, ub in zip(a.updates, b.updates, strict=True):
        assert _rel(ua.P, ub.P) < 1e-9


def test_the_prediction_is_the_exact_ou_step_of_the_previous_posterior(res, jd):
    sigma, tau = bias_prior(res.scenario.bias)
    for b in (b for b in jd.blocks if b.kind == "bias"):
        x, P = bias_predict(jd.x_prev[:, b.index], jd.P_prev[:, b.index, b.index], jd.dt_s, sigma, tau)
        np.testing.assert_allclose(jd.x_pred[:, b.index], x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(jd.P_pred[:, b.index, b.index], P, rtol=1e-12)
    for b in (b for b in jd.blocks if b.kind == "static"):  # no process noise on a static mover
        np.testing.assert_array_equal(jd.P_pred[:, b.index, b.index], jd.P_prev[:, b.index, b.index])


def test_the_stacked_joint_update_equals_the_estimators_joseph_update(jd):
    T = jd.used.shape[1]
    R = np.kron(np.eye(T), jd.R_meas)
    rt = J.rows_of(T, (0, 1))
    for label, rows, P0 in (("joint", np.arange(3 * T), jd.P_pred), ("joint (r, θ)", rt, jd.P_pred),
                            ("decoupled", rt, J.decoupled_covariance(jd.P_pred, jd.blocks))):
        x, P = jd.x_pred.copy(), P0.copy()
        joint_update(x, P, jd.y[:, rows], jd.H[:, rows], R[np.ix_(rows, rows)])
        u = jd.update(label)
        assert _rel(u.P, P) < 1e-9, label
        assert _rel(u.x - jd.x_pred, x - jd.x_pred) < 1e-9, label


def test_zeroed_cross_covariances_are_the_decoupled_compound_update(jd):
    bs = jd.bias_block.index
    T = jd.used.shape[1]
    Hb = np.zeros((jd.runs, T, 2, 5))
    Sf = np.tile(np.eye(2), (jd.runs, T, 1, 1))
    yf = np.zeros((jd.runs, T, 2))
    blocks = {b.target: b for b in jd.blocks if b.target >= 0}
    for t in range(T):
        if not jd.used[:, t].any():
            continue
        i = blocks[t].index
        H = jd.H[:, 3 * t:3 * t + 2]
        Hf, Pf = H[:, :, i], jd.P_pred[:, i, i]
        Hb[:, t] = H[:, :, bs]
        Sf[:, t] = Hf @ Pf @ np.swapaxes(Hf, -1, -2) + jd.R_meas[:2, :2]
        yf[:, t] = jd.y[:, 3 * t:3 * t + 2]
    x, P, _, n = compound_update(jd.x_pred[:, bs], jd.P_pred[:, bs, bs], yf, Hb, Sf, jd.used)
    assert (n > 0).all()
    u = jd.update("decoupled")
    assert _rel(u.P[:, bs, bs], P) < 1e-9
    assert _rel(u.x[:, bs] - jd.x_pred[:, bs], x - jd.x_pred[:, bs]) < 1e-9
    # the other sensor's biases learn nothing without their cross-covariance
    for b in (b for b in jd.blocks if b.kind == "bias" and b.sensor != jd.sensor):
        np.testing.assert_allclose(u.P[:, b.index, b.index], jd.P_pred[:, b.index, b.index], rtol=1e-14, atol=0)


def test_a_static_fiducials_rows_are_the_measurement_model(res, jd):
    w, meas = res.world, res.meas
    statics = [b for b in jd.fiducials if b.kind == "static"]
    if not statics:
        pytest.skip("no static fiducial in this mode")
    b, r, k, bs = statics[0], jd.run, jd.k, jd.bias_block.index
    X, _, Jg = w.frame.ground(jd.x_pred[r, b.index], jacobian=True)
    z, dd, _, db = measure(X, np.zeros(3), w.sensor_ecef[k], w.sensor_R_enu_ecef[k], w.sensor_vel_ecef[k],
                           jd.x_pred[r, bs], jacobian=True)
    t = b.target
    y = meas.z_biased[k, r, t] - z
    y[1] = wrap_angle(y[1])
    np.testing.assert_allclose(jd.y[r, 3 * t:3 * t + 3], y, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(jd.H[r, 3 * t:3 * t + 3, b.index], dd @ w.sensor_R_enu_ecef[k] @ Jg, rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(jd.H[r, 3 * t:3 * t + 3, bs], db, rtol=1e-9, atol=1e-12)


def test_a_movers_rows_are_the_measurement_model_on_its_road(res, jd):
    """H w.r.t. (s, s_dot) = [dz_dd R_s dX + dz_dv R_s d2X s_dot, dz_dv R_s dX] with V_t = dX s_dot
    (NOTATION.md), at the road table's point of the predicted s."""
    w, meas = res.world, res.meas
    b = next(b for b in jd.fiducials if b.kind == "mover")
    r, k, bs, t = jd.run, jd.k, jd.bias_block.index, b.target
    m = int(np.searchsorted(w.mover_index, t))
    s, s_dot = jd.x_pred[r, b.index]
    X, dX, d2X, _, _ = road_table(w).evaluate(np.array(m), np.array(s))
    Rs = w.sensor_R_enu_ecef[k]
    z, dd, dv, db = measure(X, dX * s_dot, w.sensor_ecef[k], Rs, w.sensor_vel_ecef[k], jd.x_pred[r, bs],
                            jacobian=True)
    y = meas.z_biased[k, r, t] - z
    y[1] = wrap_angle(y[1])
    H = np.stack([dd @ Rs @ dX + dv @ Rs @ d2X * s_dot, dv @ Rs @ dX], axis=-1)
    np.testing.assert_allclose(jd.y[r, 3 * t:3 * t + 3], y, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(jd.H[r, 3 * t:3 * t + 3, b.index], H, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(jd.H[r, 3 * t:3 * t + 3, bs], db, rtol=1e-9, atol=1e-12)


def test_sigmas_correlations_and_nees_follow_their_definitions(jd):
    r = jd.run
    for which, P, started in (("prev", jd.P_prev, jd.started_prev), ("pred", jd.P_pred, jd.started_prev),
                              ("filter", jd.update("filter").P, jd.started_post)):
        for i, (b, s) in enumerate(zip(jd.blocks, jd.sigmas(which), strict=True)):
            want = np.sqrt(np.diag(P[r])[b.index]) if started[r, i] else np.full(b.size, np.nan)
            np.testing.assert_array_equal(s, want)
    for which in ("pred", "filter", "decoupled"):
        C = J.correlation(jd.update(which).P if which != "pred" else jd.P_pred)
        assert np.all(np.abs(C) <= 1.0)
        np.testing.assert_allclose(np.diagonal(C, axis1=-2, axis2=-1), 1.0, rtol=1e-12)
        for b in jd.fiducials:
            P = jd.update(which).P[r] if which != "pred" else jd.P_pred[r]
            a = jd.bias_block
            want = P[a.index, b.index] / np.outer(np.sqrt(np.diag(P)[a.index]), np.sqrt(np.diag(P)[b.index]))
            np.testing.assert_allclose(jd.cross_correlation(which, a, b), want, rtol=1e-12)
    dec = jd.update("decoupled")
    for b in jd.fiducials:  # the decoupled prior holds no cross-covariance; its update makes one
        np.testing.assert_array_equal(J.decoupled_covariance(jd.P_pred, jd.blocks)[:, jd.bias_block.index, b.index], 0)
    bs = jd.bias_block.index
    for u in jd.updates:
        e = jd.bias_true - u.x[:, bs]
        want = np.array([e[i] @ np.linalg.inv(u.P[i, bs, bs]) @ e[i] for i in range(jd.runs)])
        np.testing.assert_allclose(u.bias_nees, want, rtol=1e-9)
        np.testing.assert_allclose(u.bias_sigma, np.sqrt(np.diagonal(u.P[:, bs, bs], axis1=-2, axis2=-1)))
    assert dec.label == "decoupled" and tuple(u.label for u in jd.updates) == J.UPDATES
    lo, hi = stats.chi2.ppf([0.025, 0.975], 5 * jd.runs) / jd.runs
    np.testing.assert_allclose(jd.nees_band, (lo, hi), rtol=1e-6)


def test_the_filters_sequential_update_is_close_to_the_stacked_one(jd):
    """The filter re-linearises after each report and mixes the IMM models; at the paper's
    geometry that changes the posterior bias sigmas by well under 1 % (measured: < 0.1 %)."""
    np.testing.assert_allclose(jd.update("filter").bias_sigma, jd.update("joint").bias_sigma, rtol=1e-2)


def test_surveyed_static_blocks_are_in_the_state_from_the_start_with_the_survey_prior(res):
    jd = api.joint_dwell(res, "surveyed@coupled", k=J.joint_dwell_index(res, "surveyed@coupled", 150.0))
    static = [i for i, b in enumerate(jd.blocks) if b.kind == "static"]
    assert jd.started_prev[:, static].all()
    for i in static:
        assert (jd.sigmas("pred")[i] <= res.scenario.fiducials.survey_sigma_m * (1 + 1e-12)).all()
