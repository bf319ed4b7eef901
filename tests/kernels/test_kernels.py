"""The engine's fused per-dwell steps against the compositions of public functions they replace.

Oracle: the NumPy building blocks, each tested on its own (filterpy for kalman.update,
numerical derivatives for measurement.measure, the NumPy geodesy for GroundFrame.ground, the
stacked Joseph form for bias_filter.compound_update). Tolerance 1e-9 relative: the same
arithmetic in another order.
"""
import numpy as np
import pytest
from kernel_inputs import R_MEAS, SIG_B, spd

from core.estimation.parameters import road_table
from core.filters import kalman
from core.filters.bias_filter import compound_update
from core.filters.target_filter import cv_predict, imm_combine, imm_mix, imm_probabilities, switching_matrix
from core.kernels import steps as kernels
from core.kernels.bundles import (
    BiasOutputs,
    FiducialBatch,
    MotionModel,
    NoiseModel,
    RoadCombined,
    RoadPrediction,
    RoadTracks,
    SensorState,
    StaticPrediction,
)
from core.models.measurement import measure, wrap_innovation


def close(a, b, rtol=1e-9, atol=1e-12):
    assert np.isfinite(a).all() and np.isfinite(b).all()
    np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


def sensor(world, k=40):
    return world.sensor_ecef[k], world.sensor_vel_ecef[k], world.sensor_R_enu_ecef[k]


@pytest.mark.parametrize("coasting", [False, True])
def test_road_predict_and_update_equal_the_numpy_imm_cycle(world, coasting):
    """coasting: half the tracks carry a coasting PSD (motion.q_gap, target_filter.coast_psd),
    which the reference adds to each model's q (cv_predict takes q per track)."""
    rng = np.random.default_rng(1)
    table = road_table(world)
    N, M = 40, 2
    road = rng.integers(0, table.offset.size, N)
    s = rng.uniform(200.0, 3000.0, (N, M))
    x = np.stack([s, rng.normal(10.0, 1.0, (N, M))], axis=-1)
    P = spd(rng, (N, M), 2, 2.0)
    mu = rng.dirichlet([1.0, 1.0], N)
    Pi = switching_matrix(0.01, 0.05)
    q = np.array([1e-4, 0.2])
    Xs, Vs, Rs = sensor(world)
    bias = rng.standard_normal((N, 5)) * SIG_B
    inflate = rng.random(N) < 0.5
    upd = rng.random(N) < 0.8
    X0, dX0, *_ = table.evaluate(road, s[:, 0] + 3.0)
    z = measure(X0, dX0 * 10.0, Xs, Rs, Vs, bias) + rng.standard_normal((N, 3)) * [6.0, 2e-3, 2.0]
    dt = 1.5
    q_gap = np.where(rng.random(N) < 0.5, rng.uniform(1e-4, 0.02, N), 0.0) if coasting else np.zeros(N)
    motion = MotionModel(Pi, q, q_gap) if coasting else MotionModel(Pi, q)

    # reference: the NumPy functions, composed as the engine used to
    x0, P0, c = imm_mix(x, P, mu, Pi)
    xp, Pp = cv_predict(x0, P0, dt, q[None, :] + q_gap[:, None])
    X, dX, d2X, _, _ = table.evaluate(road[:, None], xp[..., 0])
    zp, dd, dv, db = measure(X, dX * xp[..., 1, None], Xs, Rs, Vs, bias[:, None, :], jacobian=True)
    RdX, Rd2X = dX @ Rs.T, d2X @ Rs.T
    h_s = (dd @ RdX[..., None])[..., 0] + (dv @ Rd2X[..., None])[..., 0] * xp[..., 1, None]
    H = np.stack([h_s, (dv @ RdX[..., None])[..., 0]], axis=-1)
    Rk = np.broadcast_to(R_MEAS, zp.shape[:-1] + (3, 3)).copy()
    extra = np.einsum("...ij,j->...i", db[..., :2, :] ** 2, SIG_B**2)
    Rk[..., 0, 0] += np.where(inflate[:, None], extra[..., 0], 0.0)
    Rk[..., 1, 1] += np.where(inflate[:, None], extra[..., 1], 0.0)
    y = wrap_innovation(np.broadcast_to(z[:, None, :], zp.shape), zp)
    xu, Pu, ll, _ = kalman.update(xp, Pp, y, H, Rk, np.broadcast_to(upd[:, None], (N, M)))
    mu_ref = imm_probabilities(c, ll, upd)
    xc_ref, Pc_ref = imm_combine(xu, Pu, mu_ref)
    row_ref = np.concatenate(table.evaluate(road, xc_ref[..., 0]), axis=-1)

    xr, Pr, mur = x.copy(), P.copy(), mu.copy()
    xc, Pc, row = np.empty((N, 2)), np.empty((N, 2, 2)), np.empty((N, 13))
    ck, zk, Hk, Rkk = np.empty((N, M)), np.empty((N, M, 3)), np.empty((N, M, 3, 2)), np.empty((N, M, 3, 3))
    Hbk = np.empty((N, M, 3, 5))
    tracks, pred = RoadTracks(xr, Pr, mur), RoadPrediction(ck, zk, Hk, Rkk, Hbk)
    kernels.road_predict(tracks, motion, dt, road, table.kernel_arrays, SensorState(Xs, Rs, Vs), bias,
                         inflate, NoiseModel(R_MEAS, SIG_B**2), pred)
    # the predictions the tracker sees
    close(xr, xp)
    close(Pr, Pp)
    close(ck, c)
    close(zk, zp)
    close(Hk, H)
    close(Rkk, Rk)
    close(Hbk, db)  # the bias gradient the tracker gates with
    kernels.road_update(tracks, pred, z, upd, road, table.kernel_arrays, RoadCombined(xc, Pc, row))
    close(xr, xu)
    close(Pr, Pu)
    close(mur, mu_ref)
    close(xc, xc_ref)
    close(Pc, Pc_ref)
    close(row, row_ref, rtol=1e-12, atol=1e-9)


def test_road_predict_with_zero_coasting_psds_is_bit_identical(world):
    """motion.q_gap all 0 (no track missed its update, ``target_filter.coast_psd``) gives the
    same bits as no q_gap at all (the default, as before the coasting noise): the kernel skips
    the addition; a track with q_gap > 0 changes only its own covariance."""
    rng = np.random.default_rng(4)
    table = road_table(world)
    N, M = 20, 2
    road = rng.integers(0, table.offset.size, N)
    x = np.stack([rng.uniform(200.0, 3000.0, (N, M)), rng.normal(10.0, 1.0, (N, M))], axis=-1)
    P = spd(rng, (N, M), 2, 2.0)
    mu = rng.dirichlet([1.0, 1.0], N)
    Xs, Vs, Rs = sensor(world)
    bias = rng.standard_normal((N, 5)) * SIG_B
    inflate = rng.random(N) < 0.5
    Pi, q = switching_matrix(0.01, 0.05), np.array([1e-4, 0.2])

    def predict(motion):
        tracks = RoadTracks(x.copy(), P.copy(), mu.copy())
        pred = RoadPrediction(np.empty((N, M)), np.empty((N, M, 3)), np.empty((N, M, 3, 2)), np.empty((N, M, 3, 3)),
                              np.empty((N, M, 3, 5)))
        kernels.road_predict(tracks, motion, 1.5, road, table.kernel_arrays, SensorState(Xs, Rs, Vs), bias, inflate,
                             NoiseModel(R_MEAS, SIG_B**2), pred)
        return tracks, pred

    before, zero = predict(MotionModel(Pi, q)), predict(MotionModel(Pi, q, np.zeros(N)))
    for a, b in zip(before[0] + before[1], zero[0] + zero[1], strict=True):
        assert np.array_equal(a, b)
    one = np.zeros(N)
    one[3] = 0.01
    tracks, _ = predict(MotionModel(Pi, q, one))
    assert np.array_equal(np.delete(tracks.P, 3, axis=0), np.delete(before[0].P, 3, axis=0))
    assert (tracks.P[3, :, 1, 1] > before[0].P[3, :, 1, 1]).all()


def test_static_predict_and_update_equal_ground_measure_update(world):
    rng = np.random.default_rng(2)
    frame = world.frame
    N = 30
    xs = rng.uniform(-6000.0, 6000.0, (N, 2))
    Ps = spd(rng, (N,), 2, 5.0)
    Xs, Vs, Rs = sensor(world, 100)
    inflate = rng.random(N) < 0.5
    upd = rng.random(N) < 0.8
    Xt, _ = frame.ground(xs + 4.0)
    z = measure(Xt, np.zeros_like(Xt), Xs, Rs, Vs, np.zeros(5)) + rng.standard_normal((N, 3)) * [6.0, 2e-3, 2.0]

    X, _, J = frame.ground(xs, jacobian=True)
    zp, dd, _, db = measure(X, np.zeros_like(X), Xs, Rs, Vs, np.zeros(5), jacobian=True)
    H = dd @ (Rs @ J)
    Rk = np.broadcast_to(R_MEAS, (N, 3, 3)).copy()
    extra = np.einsum("...ij,j->...i", db[..., :2, :] ** 2, SIG_B**2)
    Rk[:, 0, 0] += np.where(inflate, extra[:, 0], 0.0)
    Rk[:, 1, 1] += np.where(inflate, extra[:, 1], 0.0)
    x_ref, P_ref, _, _ = kalman.update(xs, Ps, wrap_innovation(z, zp), H, Rk, upd)

    xk, Pk = xs.copy(), Ps.copy()
    zk, Hk, Rkk = np.empty((N, 3)), np.empty((N, 3, 2)), np.empty((N, 3, 3))
    Hbk = np.empty((N, 3, 5))
    pred = StaticPrediction(zk, Hk, Rkk, Hbk)
    kernels.static_predict(xk, frame.kernel_arrays, SensorState(Xs, Rs, Vs), np.zeros((N, 5)), inflate,
                           NoiseModel(R_MEAS, SIG_B**2), pred)
    close(zk, zp, rtol=1e-12)
    close(Hk, H)
    close(Rkk, Rk)
    close(Hbk, db)
    kernels.static_update(xk, Pk, pred, z, upd)
    close(xk, x_ref)
    close(Pk, P_ref)


@pytest.mark.parametrize("outlier", [False, True], ids=["all fiducials", "gated outlier"])
def test_bias_step_equals_compound_update(world, outlier):
    """The compiled compound update == bias_filter.compound_update. With a fiducial gate, a
    report 500 m (80 sigma) off in range is left out, and the result is the reference without
    that fiducial; the gate (chi-square 2 dof at 1 - 1e-9, 41.4) lets every other report by."""
    rng = np.random.default_rng(3)
    frame, table = world.frame, road_table(world)
    N, Ts, Tm = 12, 5, 3
    Xs, Vs, Rs = sensor(world, 200)
    xb = rng.standard_normal((N, 5)) * SIG_B
    Pb = spd(rng, (N,), 5, 1.0) * np.outer(SIG_B, SIG_B) / 5.0
    xs = rng.uniform(-5000.0, 5000.0, (N, Ts, 2))
    Ps = spd(rng, (N, Ts), 2, 3.0)
    surveyed = rng.random((N, Ts)) < 0.5
    survey_en = xs + rng.standard_normal(xs.shape)
    X_sv, _, J_sv = frame.ground(survey_en, jacobian=True)
    P_survey = np.eye(2) * 0.25
    s_m = rng.uniform(300.0, 3000.0, (N, Tm))
    row_m = np.concatenate(table.evaluate(np.arange(Tm), s_m), axis=-1)
    Pss = rng.uniform(1.0, 20.0, (N, Tm))
    T = Ts + Tm
    use = rng.random((N, T)) < 0.7
    use[0] = False  # one (mode, run) without fiducials
    Xf_s, _, Jf_s = frame.ground(xs, jacobian=True)
    Xf = np.concatenate([np.where(surveyed[..., None], X_sv, Xf_s), row_m[..., 0:3]], axis=1)
    z = measure(Xf, np.zeros_like(Xf), Xs, Rs, Vs, np.zeros(5)) + rng.standard_normal((N, T, 3)) * [6.0, 2e-3, 2.0]
    b_true = rng.standard_normal((N, 5)) * SIG_B
    gate = np.inf
    if outlier:
        n_out, f_out = 3, int(np.flatnonzero(use[3])[0])
        z[n_out, f_out, 0] += 500.0
        gate = -2.0 * np.log(1e-9)

    # reference: per-fiducial terms, then bias_filter.compound_update
    zp, dd, _, db = measure(Xf, np.zeros_like(Xf), Xs, Rs, Vs, xb[:, None, :], jacobian=True)
    J = np.where(surveyed[..., None, None], J_sv, Jf_s)
    Pf = np.where(surveyed[..., None, None], P_survey, Ps)
    Hg = (dd[:, :Ts, :2, :] @ (Rs @ J))
    Sg = Hg @ Pf @ np.swapaxes(Hg, -1, -2) + R_MEAS[:2, :2]
    hm = (dd[:, Ts:, :2, :] @ (row_m[..., 3:6] @ Rs.T)[..., None])[..., 0]
    Sm = Pss[..., None, None] * hm[..., :, None] * hm[..., None, :] + R_MEAS[:2, :2]
    y = wrap_innovation(z[..., :2].copy(), zp[..., :2])
    use_ref = use.copy()
    if outlier:
        use_ref[n_out, f_out] = False
    xb_ref, Pb_ref, nis_ref, n_ref = compound_update(xb, Pb, y, db[..., :2, :], np.concatenate([Sg, Sm], 1),
                                                     use_ref)

    xk, Pk = xb.copy(), Pb.copy()
    nis, nused, nees = np.empty(N), np.empty(N, np.int64), np.empty(N)
    kernels.bias_step(xk, Pk, FiducialBatch(xs, Ps, surveyed, X_sv, J_sv, P_survey, row_m, Pss, z, use),
                      frame.kernel_arrays, SensorState(Xs, Rs, Vs), R_MEAS[:2, :2], b_true,
                      BiasOutputs(nis, nused, nees), gate)
    assert np.array_equal(nused, n_ref)
    ok = n_ref > 0
    assert np.isnan(nis[~ok]).all() and np.isnan(nees[~ok]).all()
    close(xk / SIG_B, xb_ref / SIG_B)
    close(Pk / np.outer(SIG_B, SIG_B), Pb_ref / np.outer(SIG_B, SIG_B), rtol=1e-8, atol=1e-12)
    close(nis[ok], nis_ref[ok], rtol=1e-7)
    close(nees[ok], kalman.nees(b_true[ok], xb_ref[ok], Pb_ref[ok]), rtol=1e-7)


def test_ekf23_equals_the_general_update():
    """The unrolled 2-state / 3-measurement update == the general Cholesky one (kalman.update)."""
    from numba import njit

    @njit
    def run23(x, P, y, H, R, xo, Po):
        w = kernels._ekf_scratch(2, 3)
        out = np.empty((x.shape[0], 2))
        for i in range(x.shape[0]):
            out[i, 0], out[i, 1] = kernels._ekf23(x[i], P[i], y[i], H[i], R[i], xo[i], Po[i], w)
        return out

    rng = np.random.default_rng(5)
    N = 50
    x = rng.standard_normal((N, 2))
    P = spd(rng, (N,), 2, 1.0)
    y = rng.standard_normal((N, 3))
    H = rng.standard_normal((N, 3, 2))
    R = spd(rng, (N,), 3, 1.0) * np.array([36.0, 4e-6, 4.0])[:, None] ** 0.5 * np.array([36.0, 4e-6, 4.0]) ** 0.5
    xo, Po = np.empty((N, 2)), np.empty((N, 2, 2))
    ll_nis = run23(x, P, y, H, R, xo, Po)
    x_ref, P_ref, ll, nis = kalman.update(x, P, y, H, R)
    close(xo, x_ref)
    close(Po, P_ref)
    close(ll_nis[:, 0], ll)
    close(ll_nis[:, 1], nis)
