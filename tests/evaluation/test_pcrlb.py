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
4. The compiled recursion against the plain NumPy one it replaced (kept here, verbatim, as
   ``_recursion_reference``: one batched Joseph update of all of a dwell's reports per (set,
   run)), on the paper scenario with and without clutter, for every information set.
"""
from __future__ import annotations

import dataclasses
from fractions import Fraction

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


def _update(P, H):
    """The compiled block update of P (n, n) with whitened rows H (m <= 3, n), nonzero
    anywhere: padded to 3 rows with zero rows (no measurement), all n columns."""
    P = np.array(P, dtype=float)
    H3 = np.zeros((3, P.shape[0]))
    H3[:H.shape[0]] = H
    n = P.shape[0]
    pc._update_block1(P, np.arange(n), H3, np.empty((3, n)), np.empty((3, n)), np.empty((n, 3)),
                      np.empty((3, 3)))
    return P


@pytest.mark.parametrize("impl", ["compiled", "reference"])
def test_scalar_random_walk_reaches_the_closed_form_steady_state(impl):
    # x_k = x_{k-1} + w, E w^2 = q; z = x + v, E v^2 = r. The posterior variance's fixed point
    # P = (P + q) r / (P + q + r) gives P^2 + q P - q r = 0: P = (-q + sqrt(q^2 + 4 q r)) / 2.
    q, r = 0.3, 2.0
    P = np.full((1, 1), 1e6)
    h = np.full((1, 1), 1.0 / np.sqrt(r))
    for _ in range(300):
        if impl == "compiled":  # a one-state "bias" layout: diagonal F = 1, Q = q
            pc._time_update1(P, np.ones(1), np.full(1, q), 1, 0.0, 0.0)
            P = _update(P, h)
        else:
            P = measurement_update(time_update(P, np.eye(1), np.full((1, 1), q)), h)
    assert P[0, 0] == pytest.approx((-q + np.sqrt(q * q + 4 * q * r)) / 2, rel=1e-12)


@pytest.mark.parametrize("impl", ["compiled", "reference"])
def test_constant_velocity_bound_equals_the_kalman_filter_and_the_information_recursion(impl):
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
        if impl == "compiled":  # a one-mover layout: (s, s_dot) from column 0
            for c in range(2):
                pc._time_update1(P[c], np.empty(0), np.empty(0), 0, dt, q[c])
                P[c] = _update(P[c], h / sig[c])
        else:
            P = measurement_update(time_update(P, F, Q), h / sig[:, None, None])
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


@pytest.mark.parametrize("impl", ["compiled", "reference"])
def test_known_states_stay_known(impl):
    # a state with P = 0 and no process noise stays exactly known through updates
    H = np.array([[1.0, 1.0], [0.0, 0.5]])
    P = (_update if impl == "compiled" else measurement_update)(np.diag([0.0, 4.0]), H)
    assert P[0, 0] == 0.0 and P[0, 1] == 0.0 and P[1, 0] == 0.0 and 0 < P[1, 1] < 4.0


def test_the_time_update_equals_dense_f_p_f_plus_q():
    # the sparse in-place F P F' + Q against the dense products, on the bound's layout: 2 OU
    # states, 2 fixed ones, 2 (s, s_dot) pairs
    rng = np.random.default_rng(5)
    A = rng.normal(size=(8, 8))
    P = A @ A.T
    fd, qd, dt, q = np.array([0.9, 0.7]), np.array([0.3, 0.2]), 1.7, 0.4
    F, Q = np.eye(8), np.zeros((8, 8))
    F[[0, 1], [0, 1]], Q[[0, 1], [0, 1]] = fd, qd
    for c in (4, 6):
        F[c, c + 1] = dt
        Q[c:c + 2, c:c + 2] = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    want = F @ P @ F.T + Q
    pc._time_update1(P, fd, qd, 4, dt, q)
    np.testing.assert_allclose(P, want, rtol=1e-13, atol=1e-13)


def _exact_posterior(P, H):
    """P - P H' (H P H' + I)^-1 H P in exact rational arithmetic (fractions), rounded once."""
    n, m = P.shape[0], H.shape[0]
    Pf = [[Fraction(x) for x in row] for row in P]
    Hf = [[Fraction(x) for x in row] for row in H]
    HP = [[sum(Hf[r][a] * Pf[a][j] for a in range(n)) for j in range(n)] for r in range(m)]
    M = [[sum(HP[r][a] * Hf[c][a] for a in range(n)) + (r == c) for c in range(m)] + HP[r] for r in range(m)]
    for c in range(m):  # Gauss-Jordan on [S | HP]: S is SPD, no pivoting needed
        M[c] = [x / M[c][c] for x in M[c]]
        for r in range(m):
            if r != c:
                M[r] = [x - M[r][c] * y for x, y in zip(M[r], M[c], strict=True)]
    return np.array([[float(Pf[i][j] - sum(HP[r][i] * M[r][m + j] for r in range(m))) for j in range(n)]
                     for i in range(n)])


def test_the_block_updates_in_turn_equal_one_batched_update_of_all_rows():
    # targets' 3-row blocks taken in turn, each in its own columns (here 2 "sensor" columns
    # shared by all and 2 of each target's own), equal one update with every row at once:
    # the whitened rows are independent. Against the exact posterior and the reference's
    # batched update; one state known (P = 0), one with a broad prior (1e6).
    rng = np.random.default_rng(6)
    n = 8
    A = rng.normal(size=(n, n))
    P = A @ A.T
    P[7, :] = P[:, 7] = 0.0
    P[7, 7] = 1e6
    P[:, 1] = P[1, :] = 0.0
    blocks = [np.array([0, 1, 2, 3]), np.array([0, 1, 4, 5]), np.array([0, 1, 6, 7])]
    Hs = [rng.normal(size=(3, 4)) for _ in blocks]
    Hfull = np.zeros((9, n))
    got = P.copy()
    for b, (cols, H) in enumerate(zip(blocks, Hs, strict=True)):
        Hfull[3 * b:3 * b + 3, cols] = H
        pc._update_block1(got, cols, H, np.empty((3, n)), np.empty((3, n)), np.empty((n, 3)), np.empty((3, 3)))
    exact = _exact_posterior(P, Hfull)
    scale = np.sqrt(np.outer(np.diag(exact), np.diag(exact)))  # errors relative to the sigmas
    ok = scale > 0
    assert np.all(np.abs(got - exact)[ok] <= 1e-13 * scale[ok])
    np.testing.assert_allclose(got, measurement_update(P, Hfull), rtol=1e-10, atol=1e-13)
    assert np.all(got[1] == 0.0) and np.all(got[:, 1] == 0.0) and np.all(got == got.T)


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
    ks = np.array([0, 1, 41, 79])  # both sensors, one vectorised call
    b = meas.bias_true[ks[:, None], np.arange(meas.n_runs), world.dwell_sensor[ks][:, None]]  # (4, R, 5)
    Hc = pc._dwell_jacobians(lay, ks, world, truth, b, sig) * sig[:, None]  # (4, R, Tu, 3, 7)
    for i, k in enumerate(ks):
        s = world.dwell_sensor[k]
        for r in range(meas.n_runs):
            H = np.zeros((lay.targets.size, 3, lay.n))  # the compact columns in place
            for u in range(lay.targets.size):
                H[u, :, N_BIAS * s:N_BIAS * (s + 1)] = Hc[i, r, u, :, :N_BIAS]
                H[u, :, lay.col(u):lay.col(u) + 2] = Hc[i, r, u, :, N_BIAS:]
            np.testing.assert_allclose(H, _fd_jacobian(world, scn, k, b[i, r]), rtol=1e-4, atol=1e-11)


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


# ----------------------------------------------------------------------------- 4. the NumPy reference
# The recursion as it was before it was compiled (core/evaluation/pcrlb.py until 2026-12-15),
# verbatim but for the names: per dwell, the dense transition and one batched Joseph update
# of all the dwell's whitened reports, over (set, run) at once.


def time_update(P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """P <- F P F' + Q over any leading axes (the information filter's prediction,
    (F J^-1 F' + Q)^-1, in covariance form)."""
    return F @ P @ np.swapaxes(F, -1, -2) + Q


def measurement_update(P: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Joseph-form update with whitened measurements (noise covariance I): P <- (P^-1 + H'H)^-1.

    P (..., n, n); H (..., m, n) the Jacobian divided row-wise by the noise sigmas; a zero
    row is no measurement. Needs no inverse of P (P may be singular: known states).
    """
    PHt = P @ np.swapaxes(H, -1, -2)
    S = H @ PHt
    S += np.eye(H.shape[-2])
    Kt = np.linalg.solve(S, np.swapaxes(PHt, -1, -2))  # (..., m, n) = K'
    K = np.swapaxes(Kt, -1, -2)
    A = np.eye(P.shape[-1]) - K @ H
    P = A @ P @ np.swapaxes(A, -1, -2) + K @ Kt
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def _dwell_jacobian_reference(lay, k, world, truth, bias, sig):
    """Whitened Jacobian (R', Tu, 3, n) of dwell k's reports of every used target w.r.t. the
    state, at bias (R', 5)."""
    Xst, Jst, X, dX, d2X, v = truth
    s = int(world.dwell_sensor[k])
    Xs, Vs, Rs = world.sensor_ecef[k], world.sensor_vel_ecef[k], world.sensor_R_enu_ecef[k]
    Xt = np.concatenate([Xst, X[k]])  # (Tu, 3)
    Vt = np.concatenate([np.zeros_like(Xst), dX[k] * v[k][:, None]])
    _, dd, dv, db = measure(Xt[None], Vt[None], Xs, Rs, Vs, bias[:, None], jacobian=True)
    Tsu = lay.static_used.size
    Ht = np.empty(dd.shape[:-1] + (2,))  # (R', Tu, 3, 2)
    Ht[:, :Tsu] = dd[:, :Tsu] @ (Rs @ Jst)
    RdX, Rd2X = dX[k] @ Rs.T, d2X[k] @ Rs.T  # (Tm, 3) in sensor ENU
    Ht[:, Tsu:, :, 0] = (np.einsum("rtij,tj->rti", dd[:, Tsu:], RdX)
                         + np.einsum("rtij,tj->rti", dv[:, Tsu:], Rd2X) * v[k][None, :, None])
    Ht[:, Tsu:, :, 1] = np.einsum("rtij,tj->rti", dv[:, Tsu:], RdX)
    H = np.zeros(Ht.shape[:-1] + (lay.n,))
    H[..., N_BIAS * s:N_BIAS * (s + 1)] = db
    Tu = Xt.shape[0]
    c = lay.col(np.arange(Tu))
    u = np.arange(Tu)
    H[:, u, :, c] = np.moveaxis(Ht[..., 0], 1, 0)
    H[:, u, :, c + 1] = np.moveaxis(Ht[..., 1], 1, 0)
    return H / sig[:, None]


def _set_jacobians_reference(lay, k, world, meas, truth, known, sig):
    """Dwell k's whitened Jacobians per set: at each run's true bias, or at zero bias in the
    known-bias set (``no_bias`` is measured without biases). (G or 1, R, Tu, 3, n)."""
    b_true = meas.bias_true[k, :, int(world.dwell_sensor[k])]  # (R, 5)
    if known.all():
        return _dwell_jacobian_reference(lay, k, world, truth, np.zeros_like(b_true), sig)[None]
    if not known.any():
        return _dwell_jacobian_reference(lay, k, world, truth, b_true, sig)[None]
    R = b_true.shape[0]
    H = _dwell_jacobian_reference(lay, k, world, truth, np.concatenate([b_true, np.zeros_like(b_true)]), sig)
    return np.where(known[:, None, None, None, None], H[None, R:], H[None, :R])


def _transition_reference(lay, dt, sigma_b, tau_b, q, known):
    """F (n, n) and Q (G, n, n) of a step dt; the known-bias sets' bias Q is 0."""
    n, nb = lay.n, lay.nb
    fb, qb = ou_transition(dt, tau_b, sigma_b)
    F = np.eye(n)
    Q = np.zeros((n, n))
    ib = np.arange(nb)
    F[ib, ib] = np.tile(fb, lay.S)
    Q[ib, ib] = np.tile(qb, lay.S)
    cm = lay.col(np.arange(lay.static_used.size, lay.targets.size))
    F[cm, cm + 1] = dt
    Q[cm, cm] = q * dt**3 / 3
    Q[cm, cm + 1] = Q[cm + 1, cm] = q * dt**2 / 2
    Q[cm + 1, cm + 1] = q * dt
    Qg = np.broadcast_to(Q, (known.size, n, n)).copy()
    Qg[known, :nb, :nb] = 0.0
    return F, Qg


def _recursion_reference(world, meas, scn, sets: tuple[str, ...]) -> dict:
    """Run the bound for the information sets ``sets`` over all runs; per set (axis 1):
    htle (K, G, T), reported (K, G), bias (K, G, S, 5)."""
    lay = pc._Layout(world.n_sensors, world.static_index[:scn.fiducials.static_movers_used], world.mover_index)
    K, R, G, T, Tsu, Tu, n = world.dwell_t_s.size, meas.n_runs, len(sets), world.n_targets, \
        lay.static_used.size, lay.targets.size, lay.n
    sigma_b, tau_b = bias_sigmas(scn.bias)
    tau_b = np.maximum(tau_b, 1e-9)
    known = np.array([g == "no_bias" for g in sets])
    static_rep = np.array([g != "tracks" for g in sets])
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    q = scn.tracker.quiet_q_m2ps3
    mover_prior = np.array([pc.DIFFUSE_SIGMA_M**2, scn.tracker.initial_speed_sigma_mps**2])
    # prior at the first dwell
    P = np.zeros((G, R, n, n))
    d0 = np.zeros((G, n))
    d0[:, :lay.nb] = np.where(known[:, None], 0.0, np.tile(sigma_b**2, lay.S)[None])
    for g, name in enumerate(sets):  # the few sets
        sv = scn.fiducials.survey_sigma_m if name == "surveyed" else pc.DIFFUSE_SIGMA_M
        d0[g, lay.nb:lay.nb + 2 * Tsu] = sv**2
        d0[g, lay.nb + 2 * Tsu:] = np.tile(mover_prior, lay.movers.size)
    P[..., np.arange(n), np.arange(n)] = d0[:, None]
    # which report rows each set holds, per used target (G, Tu)
    use_rows = np.ones((G, Tu), bool)
    use_rows[:, :Tsu] = static_rep[:, None]
    truth = pc._truth(world, lay)
    mcols = lay.col(np.arange(Tsu, Tu))
    mcols2 = np.stack([mcols, mcols + 1], axis=-1).reshape(-1)
    seen = np.zeros((R, Tu), bool)
    det = meas.detected[:, :, lay.targets]  # (K, R, Tu)
    htle = np.full((K, G, T), np.nan)
    reported = np.full((K, G), np.nan)
    bias = np.zeros((K, G, lay.S, N_BIAS))
    rep_u = np.flatnonzero(np.isin(lay.targets, world.mover_index if world.mover_index.size
                                   else world.static_index))
    for k in range(K):  # the dwells
        dt = float(world.dwell_t_s[k] - world.dwell_t_s[k - 1]) if k else 0.0
        F, Q = _transition_reference(lay, dt, sigma_b, tau_b, q, known)
        P = time_update(P, F, Q[:, None])
        fresh = ~seen[:, Tsu:]  # movers not yet detected: the prior, uncorrelated
        if fresh.any():
            fc = np.repeat(fresh, 2, axis=1)  # (R, 2 Tm) over mcols2
            keep = np.ones((R, n))
            keep[:, mcols2] = ~fc
            P *= keep[:, :, None] * keep[:, None, :]
            P[..., mcols2, mcols2] += fc * np.tile(mover_prior, lay.movers.size)
        if Tu:
            H = _set_jacobians_reference(lay, k, world, meas, truth, known, sig)  # (G or 1, R, Tu, 3, n)
            mask = det[k][None] & use_rows[:, None]  # (G, R, Tu)
            P = measurement_update(P, (H * mask[..., None, None]).reshape(G, R, 3 * Tu, n))
        seen |= det[k]
        diag = np.diagonal(P, axis1=-2, axis2=-1)  # (G, R, n)
        tr = diag[..., lay.col(np.arange(Tu))]
        tr[..., :Tsu] += diag[..., lay.col(np.arange(Tsu)) + 1]
        tr = np.where(seen[None] & use_rows[:, None], np.maximum(tr, 0.0), np.nan)
        htle[k][:, lay.targets] = np.sqrt(nanmean(tr, axis=1))
        if rep_u.size:
            reported[k] = np.sqrt(nanmean(tr[..., rep_u].reshape(G, -1), axis=1))
        bias[k] = np.sqrt(np.maximum(diag[..., :lay.nb], 0.0).mean(axis=1)).reshape(G, lay.S, N_BIAS)
    return {"htle": htle, "reported": reported, "bias": bias}


def _assert_equal_to_the_reference(world, meas, scn, modes, rtol=1e-10):
    """The compiled bound of ``modes`` against ``_recursion_reference`` of their sets: the
    same NaN, the same zeros (known biases), elsewhere equal to rtol."""
    got = pc.pcrlb(world, meas, scn, modes)
    sets = tuple(s for s in pc.INFO_SETS if s in got.info_sets)
    ref = _recursion_reference(world, meas, scn, sets)
    gi = [sets.index(s) for s in got.info_sets]
    for name, g, want in (("htle", got.htle_m, ref["htle"][:, gi]), ("reported", got.htle_reported_m,
                                                                      ref["reported"][:, gi]),
                          ("bias", got.bias, ref["bias"][:, gi])):
        np.testing.assert_array_equal(np.isnan(g), np.isnan(want), err_msg=name)
        np.testing.assert_array_equal(g == 0.0, want == 0.0, err_msg=name)
        assert np.isfinite(want).any(), name  # something was compared
        np.testing.assert_allclose(g, want, rtol=rtol, atol=0.0, err_msg=name)
    return got


# every set, the @coupled modes (their sets as their decoupled modes'), mixed known / unknown
PAPER_MODES_AND_COUPLED = ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks", "surveyed@coupled",
                           "non_surveyed+tracks@coupled", "tracks@coupled")


@pytest.mark.slow
def test_the_compiled_bound_equals_the_numpy_reference_on_the_paper_scenario(paper):
    res, _ = paper
    b = _assert_equal_to_the_reference(res.world, res.meas, res.scenario, PAPER_MODES_AND_COUPLED)
    assert b.info_sets[-3:] == ("surveyed", "non_surveyed", "tracks")


@pytest.mark.slow
def test_the_compiled_bound_equals_the_numpy_reference_with_missed_detections():
    # Pd 0.9: targets missed in some runs and dwells, movers first seen at different dwells
    res = api.run(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"), ("no_bias",), runs=3, seed=2)
    assert not res.meas.detected.all()
    _assert_equal_to_the_reference(res.world, res.meas, res.scenario, PAPER_MODES_AND_COUPLED)


@pytest.mark.parametrize("modes", [("no_bias",), ("tracks", "non_surveyed@coupled"), ("surveyed", "no_bias")])
def test_the_compiled_bound_equals_the_numpy_reference_in_blocks_of_any_size(short, monkeypatch, modes):
    # all sets known, none known, mixed (the Jacobians' two linearisation points); blocks of 7
    # dwells (80 = 11 x 7 + 3) give the same numbers as the default block
    world, meas, scn = short
    ref = _assert_equal_to_the_reference(world, meas, scn, modes)
    monkeypatch.setattr(pc, "BLOCK_DWELLS", 7)
    b = pc.pcrlb(world, meas, scn, modes)
    np.testing.assert_allclose(b.htle_m, ref.htle_m, rtol=1e-14)
    np.testing.assert_allclose(b.bias, ref.bias, rtol=1e-14)
