"""The posterior Cramer-Rao lower bound (core/evaluation/pcrlb.py).

1. Its recursion against linear-Gaussian cases where the PCRLB is the Kalman filter's
   covariance: a scalar random walk (closed-form steady state) and a constant-velocity target
   with missed detections (a plain KF and Tichavsky's information recursion written here).
2. Its Jacobians against finite differences of the measurement, and the whole bound of a
   short stretch of the paper scenario against a direct per-run, per-target EKF covariance
   recursion built from those finite differences.
3. On the paper scenario: the bounds order as the information sets nest, unions and the
   non-estimating modes map to their sets, and the oracle filters' measured RMS HTLE lies
   above the bound.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core import api
from core.evaluation import pcrlb as pc
from core.evaluation.metrics import nanmean, time_average
from core.models.bias_dynamics import N_BIAS, ou_transition
from core.models.measurement import measure
from core.simulation import bias_sigmas

MODES = ("no_bias", "bias_comp", "ignore", "surveyed", "non_surveyed", "tracks", "surveyed+tracks",
         "non_surveyed+tracks")


# ----------------------------------------------------------------------------- 1. linear-Gaussian


def test_scalar_random_walk_reaches_the_closed_form_steady_state():
    # x_k = x_{k-1} + w, E w^2 = q; z = x + v, E v^2 = r. The posterior variance's fixed point
    # P = (P + q) r / (P + q + r) gives P^2 + q P - q r = 0: P = (-q + sqrt(q^2 + 4 q r)) / 2.
    q, r = 0.3, 2.0
    P = np.full((1, 1), 1e6)
    for _ in range(300):
        P = pc.time_update(P, np.eye(1), np.full((1, 1), q))
        P = pc.measurement_update(P, np.full((1, 1), 1.0 / np.sqrt(r)))
    assert P[0, 0] == pytest.approx((-q + np.sqrt(q * q + 4 * q * r)) / 2, rel=1e-12)


def test_constant_velocity_bound_equals_the_kalman_filter_and_the_information_recursion():
    rng = np.random.default_rng(3)
    q, sig = np.array([0.05, 2.0]), np.array([3.0, 0.5])  # two cases on a leading axis
    P = np.stack([np.diag([100.0, 25.0])] * 2)
    P_kf = P.copy()
    J = np.linalg.inv(P)
    for _ in range(60):
        dt = rng.uniform(0.5, 3.0)
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q[:, None, None] * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        seen = rng.random() < 0.7  # a missed detection is a zero row
        h = np.array([[1.0, 0.0]]) * seen
        P = pc.measurement_update(pc.time_update(P, F, Q), h / sig[:, None, None])
        # the plain Kalman filter, covariance form
        Pp = F @ P_kf @ F.T + Q
        if seen:
            S = Pp[:, :1, :1] + sig[:, None, None] ** 2
            K = Pp[:, :, :1] / S
            Pp = (np.eye(2) - K @ np.array([[1.0, 0.0]])) @ Pp
        P_kf = Pp
        # Tichavsky, Muravchik & Nehorai (1998), linear-Gaussian: J <- (Q + F J^-1 F')^-1 + H' R^-1 H
        J = np.linalg.inv(Q + F @ np.linalg.inv(J) @ F.T) + (h.T @ h)[None] / sig[:, None, None] ** 2
        np.testing.assert_allclose(P, P_kf, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(P, np.linalg.inv(J), rtol=1e-8, atol=1e-12)


def test_known_states_stay_known():
    # a state with P = 0 and no process noise stays exactly known through updates
    P = np.diag([0.0, 4.0])
    P = pc.measurement_update(P, np.array([[1.0, 1.0], [0.0, 0.5]]))
    assert P[0, 0] == 0.0 and P[0, 1] == 0.0 and 0 < P[1, 1] < 4.0


# ----------------------------------------------------------------------------- 2. the whole bound


@pytest.fixture(scope="module")
def short():
    """Run 0-1 of the paper scenario, cut to its first 80 dwells (world and measurements)."""
    res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("no_bias",), runs=2, seed=4)
    k = slice(0, 80)
    w, m = res.world, res.meas
    world = dataclasses.replace(w, **{f: getattr(w, f)[k] for f in (
        "dwell_t_s", "dwell_sensor", "sensor_ecef", "sensor_vel_ecef", "sensor_lla", "sensor_R_enu_ecef",
        "truth_en_m", "truth_ven_mps", "truth_ecef", "truth_vel_ecef", "truth_lla")})
    meas = dataclasses.replace(m, **{f: getattr(m, f)[k] for f in (
        "z_biased", "z_unbiased", "detected", "bias_true", "false_z", "false_valid", "false_en_m")})
    return world, meas, res.scenario


def _fd_jacobian(world, scn, k, bias):
    """(Tu, 3, n) finite-difference Jacobian of dwell k's (r, theta, rdot) of every used
    target w.r.t. the state (biases of all sensors, static (e, n), movers (s, s_dot)), not
    whitened. Static movers through the exact ground (frame.ground); movers through the road
    geometry as the filters model it: the ground point X(s) and velocity dX/ds s_dot, with the
    road table's X, dX, d2X at the true arc length (a second-order expansion, so that the
    check is of the Jacobian's assembly and not of the table's 2 m interpolation)."""
    lay = pc._Layout(world.n_sensors, world.static_index[:scn.fiducials.static_movers_used], world.mover_index)
    Xst0, Jst, X, dX, d2X, v = pc._truth(world, lay)
    en_st = world.truth_en_m[0, lay.static_used]
    Xs, Vs, Rs = world.sensor_ecef[k], world.sensor_vel_ecef[k], world.sensor_R_enu_ecef[k]
    s = int(world.dwell_sensor[k])
    Tsu, Tu = lay.static_used.size, lay.targets.size
    H = np.zeros((Tu, 3, lay.n))

    def h_static(u, en, b):
        return measure(world.frame.ground(en)[0], np.zeros(3), Xs, Rs, Vs, b)

    def h_mover(j, ds, dv, b):
        Xt = X[k, j] + dX[k, j] * ds + 0.5 * d2X[k, j] * ds**2
        return measure(Xt, (dX[k, j] + d2X[k, j] * ds) * (v[k, j] + dv), Xs, Rs, Vs, b)

    steps = np.array([1e-2, 1e-2, 1e-2, 1e-2, 1e-7])
    for u in range(Tu):  # a few targets, a test
        f = ((lambda b, u=u: h_static(u, en_st[u], b)) if u < Tsu
             else (lambda b, j=u - Tsu: h_mover(j, 0.0, 0.0, b)))
        for c in range(N_BIAS):
            e = np.zeros(N_BIAS)
            e[c] = steps[c]
            H[u, :, N_BIAS * s + c] = (f(bias + e) - f(bias - e)) / (2 * steps[c])
        col = lay.col(u)
        for a in range(2):
            d = np.zeros(2)
            d[a] = 1e-2
            if u < Tsu:
                dz = h_static(u, en_st[u] + d, bias) - h_static(u, en_st[u] - d, bias)
            else:
                dz = h_mover(u - Tsu, d[0], d[1], bias) - h_mover(u - Tsu, -d[0], -d[1], bias)
            H[u, :, col + a] = dz / 2e-2
    return H


def test_jacobians_equal_finite_differences(short):
    world, meas, scn = short
    lay = pc._Layout(world.n_sensors, world.static_index[:scn.fiducials.static_movers_used], world.mover_index)
    truth = pc._truth(world, lay)
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    for k in (0, 1, 41, 79):  # both sensors
        b = meas.bias_true[k, :, world.dwell_sensor[k]]  # (R, 5)
        H = pc._dwell_jacobian(lay, k, world, truth, b, sig) * sig[:, None]
        for r in range(b.shape[0]):
            np.testing.assert_allclose(H[r], _fd_jacobian(world, scn, k, b[r]), rtol=1e-4, atol=1e-11)


def _direct_bound(world, meas, scn, info_set, run):
    """The bound of one run written out plainly: dense F, Q; every detected target's report
    taken in turn with finite-difference Jacobians, a Joseph-form EKF update with R
    unwhitened; movers start at their first detection. Returns per dwell the traces (K, Tu)
    and the bias variances (K, 5 S)."""
    lay = pc._Layout(world.n_sensors, world.static_index[:scn.fiducials.static_movers_used], world.mover_index)
    S, nb, n, Tsu, Tu = lay.S, lay.nb, lay.n, lay.static_used.size, lay.targets.size
    sigma_b, tau_b = bias_sigmas(scn.bias)
    Rm = np.diag(np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad,
                           scn.noise.range_rate_sigma_mps]) ** 2)
    known = info_set == "no_bias"
    q = scn.tracker.quiet_q_m2ps3
    big = pc.DIFFUSE_SIGMA_M**2
    v0 = scn.tracker.initial_speed_sigma_mps**2
    p_static = scn.fiducials.survey_sigma_m**2 if info_set == "surveyed" else big
    P = np.diag(np.concatenate([np.zeros(nb) if known else np.tile(sigma_b**2, S), np.full(2 * Tsu, p_static),
                                np.tile([big, v0], Tu - Tsu)]))
    seen = np.zeros(Tu, bool)
    K = world.dwell_t_s.size
    tr, bv = np.full((K, Tu), np.nan), np.zeros((K, nb))
    for k in range(K):
        dt = world.dwell_t_s[k] - world.dwell_t_s[k - 1] if k else 0.0
        F, Q = np.eye(n), np.zeros((n, n))
        fb, qb = ou_transition(dt, tau_b, sigma_b)
        for s in range(S):
            for c in range(N_BIAS):
                i = N_BIAS * s + c
                F[i, i], Q[i, i] = fb[c], 0.0 if known else qb[c]
        for u in range(Tsu, Tu):
            i = lay.col(u)
            F[i, i + 1] = dt
            Q[i:i + 2, i:i + 2] = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        P = F @ P @ F.T + Q
        for u in range(Tsu, Tu):
            if not seen[u]:
                i = lay.col(u)
                P[i:i + 2, :] = 0.0
                P[:, i:i + 2] = 0.0
                P[i, i], P[i + 1, i + 1] = big, v0
        b = np.zeros(N_BIAS) if known else meas.bias_true[k, run, world.dwell_sensor[k]]
        Hall = _fd_jacobian(world, scn, k, b)
        for u in range(Tu):
            if not meas.detected[k, run, lay.targets[u]] or (u < Tsu and info_set == "tracks"):
                continue
            H = Hall[u]
            Sm = H @ P @ H.T + Rm
            Kg = P @ H.T @ np.linalg.inv(Sm)
            A = np.eye(n) - Kg @ H
            P = A @ P @ A.T + Kg @ Rm @ Kg.T  # Joseph: P - K S K' loses a diffuse prior's 1e12
            P = 0.5 * (P + P.T)
            seen[u] = True
        d = np.diag(P)
        for u in range(Tu):
            if seen[u] and not (u < Tsu and info_set == "tracks"):
                i = lay.col(u)
                tr[k, u] = d[i] + (d[i + 1] if u < Tsu else 0.0)
        bv[k] = d[:nb]
    return lay, tr, bv


@pytest.mark.parametrize("mode", ["no_bias", "surveyed", "non_surveyed", "tracks"])
def test_bound_equals_a_direct_per_run_recursion(short, mode):
    world, meas, scn = short
    b = pc.pcrlb(world, meas, scn, (mode,))
    tr_runs, bv_runs = [], []
    for run in range(meas.n_runs):
        lay, tr, bv = _direct_bound(world, meas, scn, mode, run)
        tr_runs.append(tr)
        bv_runs.append(bv)
    tr, bv = np.array(tr_runs), np.array(bv_runs)  # (R, K, Tu), (R, K, nb)
    want = np.sqrt(nanmean(tr, axis=0))
    got = b.htle_m[:, 0, lay.targets]
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=2e-5)
    np.testing.assert_allclose(b.bias[:, 0].reshape(len(got), -1), np.sqrt(bv.mean(axis=0)), rtol=2e-5, atol=1e-12)


def test_a_smaller_diffuse_prior_hardly_moves_the_bound(short, monkeypatch):
    world, meas, scn = short
    ref = pc.pcrlb(world, meas, scn, ("non_surveyed", "tracks"))
    monkeypatch.setattr(pc, "DIFFUSE_SIGMA_M", 1e4)
    b = pc.pcrlb(world, meas, scn, ("non_surveyed", "tracks"))
    np.testing.assert_allclose(b.htle_m, ref.htle_m, rtol=1e-3)
    np.testing.assert_allclose(b.bias, ref.bias, rtol=1e-3)


# ----------------------------------------------------------------------------- 3. paper scenario


@pytest.fixture(scope="module")
def paper():
    res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), MODES, runs=10, seed=1)
    return res, pc.pcrlb(res.world, res.meas, res.scenario, res.est.modes)


def _avg(res, curve):
    return float(time_average(curve, res.times_s, *res.window()))


@pytest.mark.slow
def test_bounds_order_as_the_information_sets_nest(paper):
    # no_bias (biases known) contains surveyed's information (the survey prior is finite
    # information on the static movers, known biases infinite on the biases), surveyed contains
    # non_surveyed's (same reports, a diffuse static prior), non_surveyed contains tracks' (the
    # static movers' reports added). The Riccati recursion is monotone in the prior and the
    # information added, so the bounds order the other way, at every dwell.
    res, b = paper
    li = {m: i for i, m in enumerate(b.mode_names)}
    order = ["no_bias", "surveyed", "non_surveyed", "tracks"]
    for j in list(res.world.mover_index):
        avg = [_avg(res, b.htle_m[:, li[m], j]) for m in order]
        assert np.all(np.diff(avg) > 0), (res.target_names[j], avg)
    avg = [_avg(res, b.htle_reported_m[:, li[m]]) for m in order]
    assert np.all(np.diff(avg) > 0), avg
    # per dwell, for the sets linearised at the same (true-bias) point
    h = b.htle_m[..., res.world.mover_index]
    ok = ~np.isnan(h[:, li["tracks"]])
    assert np.all(h[:, li["surveyed"]][ok] <= h[:, li["non_surveyed"]][ok] * (1 + 1e-9))
    assert np.all(h[:, li["non_surveyed"]][ok] <= h[:, li["tracks"]][ok] * (1 + 1e-9))
    assert np.all(b.bias[:, li["surveyed"]] <= b.bias[:, li["non_surveyed"]] * (1 + 1e-9) + 1e-15)
    assert np.all(b.bias[:, li["non_surveyed"]] <= b.bias[:, li["tracks"]] * (1 + 1e-9) + 1e-15)


@pytest.mark.slow
def test_unions_and_non_estimating_modes_take_their_information_set(paper):
    res, b = paper
    li = {m: i for i, m in enumerate(b.mode_names)}
    assert b.info_sets == ("no_bias", "tracks", "tracks", "surveyed", "non_surveyed", "tracks", "surveyed",
                           "non_surveyed")
    for mode, same in (("bias_comp", "tracks"), ("ignore", "tracks"), ("surveyed+tracks", "surveyed"),
                       ("non_surveyed+tracks", "non_surveyed")):
        np.testing.assert_array_equal(b.htle_m[:, li[mode]], b.htle_m[:, li[same]])
        np.testing.assert_array_equal(b.bias[:, li[mode]], b.bias[:, li[same]])
    # biases known in no_bias; elsewhere within the stationary prior
    sigma_b = bias_sigmas(res.scenario.bias)[0]
    assert np.all(b.bias[:, li["no_bias"]] == 0.0)
    assert np.all(b.bias[:, li["tracks"]] <= sigma_b * (1 + 1e-12))
    # the static movers: bounded by their survey where surveyed, not in the tracks set
    si = res.world.static_index[:res.scenario.fiducials.static_movers_used]
    assert not np.any(b.htle_m[:, li["surveyed"]][:, si] > np.sqrt(2) * res.scenario.fiducials.survey_sigma_m)
    assert np.isnan(b.htle_m[:, li["tracks"]][:, si]).all()
    # NaN before a target's first detection in any run, finite from then on
    first = np.argmax(res.meas.detected.any(axis=1), axis=0)  # (T,)
    for j in res.world.mover_index:
        assert np.isnan(b.htle_m[:first[j], :, j]).all() and np.isfinite(b.htle_m[first[j]:, :, j]).all()


@pytest.mark.slow
def test_the_oracle_filters_lie_above_the_bound(paper):
    # the filters' RMS HTLE over 10 runs against the bound of their information set,
    # time-averaged over the window; 0.85 leaves room for the Monte-Carlo spread of 10 runs
    # and for the truth's constant speed, which the quiet model's random walk does not credit
    res, b = paper
    for li, mode in enumerate(b.mode_names):
        got = res.mean_rms_htle(mode)
        bound = _avg(res, b.htle_reported_m[:, li])
        assert got >= 0.85 * bound, (mode, got, bound)
        for j in res.world.mover_index:
            name = res.target_names[j]
            got, bound = res.mean_rms_htle(mode, name), _avg(res, b.htle_m[:, li, j])
            assert got >= 0.85 * bound, (mode, name, got, bound)
