"""The estimation engine: target IMM-EKFs and per-sensor bias EKFs over all modes at once.

Modes are a leading array axis ("lanes") next to the Monte-Carlo runs and the targets, so
one loop over the dwells processes every mode, run and target together (paper Fig. 3):

    for each dwell k of sensor s:
        OU time update of sensor s's bias estimate                      (bias time update)
        IMM mix + time update of every road-constrained mover track (static tracks stay put),
        predicted measurements and gradients with the predicted bias   (measurement prediction)
        association of the dwell's reports to tracks                    (oracle here; core.tracker)
        EKF update of every model, IMM probabilities, new tracks started
        compound bias update of sensor s from the fiducial tracks       (bias filter)

The per-dwell filter work runs in compiled steps (``core.kernels``) on flat views of the
state arrays; the NumPy functions they replace are their tested references.

Modes
-----
``no_bias``       the same scenario measured without biases, nothing estimated
``ignore``        biased measurements, nothing done
``bias_comp``     no estimation; R inflated by the bias variances mapped to range / azimuth
``surveyed``      bias EKF on the static movers at their surveyed locations
``non_surveyed``  bias EKF on the same static movers located online by their tracks
``tracks``        bias EKF on the moving-target tracks
``a+b``           any union of the three fiducial sources, e.g. ``non_surveyed+tracks``
                  (a static mover both surveyed and tracked is used at its survey location)
"""
from __future__ import annotations

import time

import numpy as np

from core.estimation.modes import (
    ModeLanes,
)
from core.estimation.results import EstimationResult
from core.filters.bias_filter import bias_predict
from core.filters.target_filter import switching_matrix
from core.geometry.roads import RoadTable, tabulate_roads
from core.kernels import steps as kernels
from core.models.bias_dynamics import N_BIAS
from core.models.measurement import ground_from_measurement, horizontal_covariance_from_measurement
from core.scenario import ASSOCIATIONS
from core.simulation import Measurements, World, bias_sigmas


def bias_prior(bias) -> tuple[np.ndarray, np.ndarray]:
    """The bias filter's prior 1-sigma (5,) and correlation times (5,) from ``[bias]``.

    A bias switched off (sigma 0) keeps a tiny prior (1 um, 1 nrad) so that the bias
    covariance stays invertible for the information-form update. Lanes that estimate
    nothing carry this stationary prior as their bias covariance.
    """
    sigma_b, tau_b = bias_sigmas(bias)
    return np.maximum(sigma_b, np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-9])), np.maximum(tau_b, 1e-9)


def _fiducial_masks(modes, world: World, static_used: int):
    """Per lane and target: use as fiducial, and at its surveyed location. (L, T) bool each."""
    T = world.n_targets
    is_used_static = np.zeros(T, bool)
    is_used_static[world.static_index[:static_used]] = True
    mover = ~world.is_static
    fid = np.zeros((len(modes), T), bool)
    surveyed = np.zeros((len(modes), T), bool)
    for i, m in enumerate(modes):  # a few modes, set up once
        if "surveyed" in m.fiducials:
            fid[i] |= is_used_static
            surveyed[i] |= is_used_static
        if "non_surveyed" in m.fiducials:
            fid[i] |= is_used_static
        if "tracks" in m.fiducials:
            fid[i] |= mover
    return fid, surveyed


def filter_parameters(scn) -> tuple:
    """(Pi, q, R_meas, sigma_b, tau_b) of a scenario: the IMM switching matrix (2, 2), the two
    models' PSDs (2,), the measurement covariance (3, 3) and the bias prior (``bias_prior``)."""
    trk = scn.tracker
    Pi = switching_matrix(trk.quiet_to_manoeuvre_prob, trk.manoeuvre_to_quiet_prob)
    q = np.array([trk.quiet_q_m2ps3, trk.manoeuvre_q_m2ps3])
    sig_noise = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    return (Pi, q, np.diag(sig_noise**2)) + bias_prior(scn.bias)


def road_table(world: World) -> RoadTable:
    """The road table of a world's moving targets (built once per world)."""
    return world.derived("road_table", lambda: tabulate_roads(world.paths, world.frame))


def run_engine(world: World, meas: Measurements, scn, modes, covariance_runs: int = 1,
               progress=None, association: str | None = None) -> EstimationResult:
    """Run every mode over every Monte-Carlo run; see the module docstring.

    progress : callable(done_dwells, total_dwells) or None, called every 25 dwells.
    association : "oracle" (this engine), "gnn" or "mht" (``core.tracker.run_tracker``);
    None: the scenario's ``tracker.association``.
    """
    association = scn.tracker.association if association is None else association
    if association not in ASSOCIATIONS:
        raise ValueError(f"association {association!r}: unknown; allowed: {', '.join(ASSOCIATIONS)}")
    if association != "oracle":
        from core.tracking.tracker import run_tracker

        return run_tracker(world, meas, scn, modes, association, covariance_runs=covariance_runs, progress=progress)
    t_start = time.perf_counter()
    modes = tuple(modes)
    K, R, T, S = world.dwell_t_s.size, meas.n_runs, world.n_targets, world.n_sensors
    L, Mo = len(modes), 2
    Rc = min(covariance_runs, R)
    frame = world.frame
    table = road_table(world)
    si, mi = world.static_index, world.mover_index
    Ts, Tm = si.size, mi.size
    trk = scn.tracker
    Pi, q, R_meas, sigma_b, tau_b = filter_parameters(scn)
    R2 = R_meas[:2, :2]

    lanes = ModeLanes.of(modes)
    unbiased, inflate, est_lane = lanes.unbiased, lanes.inflate, lanes.estimates
    est_idx = np.flatnonzero(est_lane)
    Le = est_idx.size
    fid, surveyed = _fiducial_masks(modes, world, scn.fiducials.static_movers_used)
    fid_e = fid[est_idx][:, None, :]                   # (Le, 1, T)
    surv_s = surveyed[est_idx][:, None, :][..., si]    # (Le, 1, Ts)
    P_survey = np.eye(2) * scn.fiducials.survey_sigma_m**2
    Xsv, _, Jsv = frame.ground(meas.survey_en_m[:, si], jacobian=True)  # (R, Ts, ...) fixed points

    # track states
    # Static-mover tracks depend on a mode only through its measurements (biased or not) and
    # its R (inflated or not), not on the bias estimate (see below): modes that agree on both
    # share one bank of static tracks ("static groups").
    feedback = scn.tracker.static_fiducial_tracks == "bias_corrected"
    group_key = [(m.unbiased, m.inflate_R, i if feedback and m.estimates_bias else -1) for i, m in enumerate(modes)]
    keys = list(dict.fromkeys(group_key))
    lane_group = np.array([keys.index(g) for g in group_key])
    group_rep = np.array([group_key.index(g) for g in keys])  # a mode of each group
    G = len(keys)
    xs_g = np.zeros((G, R, Ts, 2))
    Ps_g = np.tile(np.eye(2), (G, R, Ts, 1, 1))
    xr = np.zeros((L, R, Tm, Mo, 2))
    Pr = np.tile(np.eye(2), (L, R, Tm, Mo, 1, 1))
    mu = np.broadcast_to(np.array([0.5, 0.5]), (L, R, Tm, Mo)).copy()
    valid = np.zeros((L, R, T), bool)
    xb = np.zeros((L, R, S, N_BIAS))
    Pb = np.broadcast_to(np.diag(sigma_b**2), (L, R, S, N_BIAS, N_BIAS)).copy()
    tb_last = np.full(S, world.dwell_t_s[0])

    out_en = np.empty((K, L, R, T, 2))
    out_ven = np.zeros((K, L, R, T, 2))
    out_Pen = np.empty((K, L, Rc, T, 2, 2))
    out_valid = np.empty((K, L, R, T), bool)
    out_mu = np.full((K, L, Rc, T), np.nan)
    out_b = np.empty((K, L, R, S, N_BIAS))
    out_bs = np.empty((K, L, R, S, N_BIAS))
    out_bP = np.empty((K, L, Rc, S, N_BIAS, N_BIAS))
    out_nees = np.full((K, L, R), np.nan)
    out_nf = np.zeros((K, L, R), int)
    out_nis = np.full((K, L, R), np.nan)

    # flat, contiguous views for the compiled per-dwell steps (they update in place)
    Nm, Ns, Ne = L * R * Tm, G * R * Ts, Le * R
    xr_f, Pr_f, mu_f = xr.reshape(Nm, Mo, 2), Pr.reshape(Nm, Mo, 2, 2), mu.reshape(Nm, Mo)
    xs_f, Ps_f = xs_g.reshape(Ns, 2), Ps_g.reshape(Ns, 2, 2)
    road_f = np.broadcast_to(np.arange(Tm), (L, R, Tm)).reshape(-1).copy()
    infl_m = np.broadcast_to(inflate[:, None, None], (L, R, Tm)).reshape(-1).copy()
    infl_s = np.broadcast_to(inflate[group_rep][:, None, None], (G, R, Ts)).reshape(-1).copy()
    xc = np.zeros((L, R, Tm, 2))
    Pc = np.zeros((L, R, Tm, 2, 2))
    row_c = np.zeros((L, R, Tm, 13))
    c_r = np.zeros((L, R, Tm, Mo))
    zp_r = np.zeros((L, R, Tm, Mo, 3))
    H_r = np.zeros((L, R, Tm, Mo, 3, 2))
    Rm_r = np.zeros((L, R, Tm, Mo, 3, 3))
    zp_s = np.zeros((G, R, Ts, 3))
    H_s = np.zeros((G, R, Ts, 3, 2))
    Rm_s = np.zeros((G, R, Ts, 3, 3))
    tab = table._stacked
    sig_b2 = sigma_b**2
    origin, R0, grid, heights = frame.origin_ecef, frame.R_enu_ecef, frame._grid_params, frame.terrain.heights_m
    surv_e = np.broadcast_to(surv_s, (Le, R, Ts)).reshape(Ne, Ts).copy()
    Xsv_e = np.broadcast_to(Xsv, (Le, R, Ts, 3)).reshape(Ne, Ts, 3).copy()
    Jsv_e = np.broadcast_to(Jsv, (Le, R, Ts, 3, 2)).reshape(Ne, Ts, 3, 2).copy()
    if not (np.array_equal(si, np.arange(Ts)) and np.array_equal(mi, np.arange(Ts, T))):
        raise ValueError("targets must be ordered static movers first, then movers (simulation.build_world)")
    # the true bias of the dwell's sensor for every estimating lane, for the NEES: (K, Ne, 5)
    bias_true_e = np.ascontiguousarray(np.broadcast_to(
        meas.bias_true[np.arange(K), :, world.dwell_sensor][:, None], (K, Le, R, N_BIAS)).reshape(K, Ne, N_BIAS))
    nis_e, nused_e, nees_e = np.empty(Ne), np.empty(Ne, np.int64), np.empty(Ne)

    ou_cache: dict = {}  # OU transition per step length
    p_gate = scn.tracker.fiducial_gate_probability
    fiducial_gate = np.inf if p_gate >= 1.0 else float(-2.0 * np.log1p(-p_gate))  # chi-square, 2 dof
    b_s_zero = np.zeros((Ns, N_BIAS))  # static tracks predict without the bias (default)
    t_prev = world.dwell_t_s[0]
    t_target = 0.0  # time in the target-filter steps, for the benchmark
    for k in range(K):  # the hot loop: over dwells only
        s = int(world.dwell_sensor[k])
        t = float(world.dwell_t_s[k])
        Xs, Vs, Rs = world.sensor_ecef[k], world.sensor_vel_ecef[k], world.sensor_R_enu_ecef[k]
        dt = t - t_prev
        t_prev = t

        # -- bias time update of this sensor (OU, exact)
        xb_s, Pb_s = bias_predict(xb[:, :, s], Pb[:, :, s], t - tb_last[s], sigma_b, tau_b, ou_cache)
        tb_last[s] = t
        b_use = np.where(est_lane[:, None, None], xb_s, 0.0)  # (L, R, 5)

        # -- time update and bias-aware measurement prediction of every track (paper Fig. 3)
        b_m = np.repeat(b_use.reshape(L * R, N_BIAS), Tm, axis=0)  # (Nm, 5): every mover track's lane and run
        t_k = time.perf_counter()
        kernels.road_predict(xr_f, Pr_f, mu_f, Pi, dt, q, road_f, tab, table.offset, table.count, table.length_m,
                             table.ds_m, Xs, Rs, Vs, b_m, infl_m, sig_b2, R_meas,
                             c_r.reshape(Nm, Mo), zp_r.reshape(Nm, Mo, 3), H_r.reshape(Nm, Mo, 3, 2),
                             Rm_r.reshape(Nm, Mo, 3, 3))
        # Static-mover tracks predict without the bias estimate by default
        # (tracker.static_fiducial_tracks = "uncorrected"): they are the non-surveyed
        # fiducials, and a fiducial that is itself corrected by the bias it anchors drifts with
        # it along the unobservable directions ("bias_corrected", the paper's Fig. 3 taken
        # literally; see the README for the figures). Kept free of that feedback they average
        # the biased reports over the whole run, and the bias filter estimates the bias
        # relative to that average: the paper's "averaging effect of the dynamic bias models".
        if feedback:
            b_s = np.broadcast_to(b_use[group_rep][:, :, None, :], (G, R, Ts, N_BIAS)).reshape(Ns, N_BIAS).copy()
        else:
            b_s = b_s_zero
        kernels.static_predict(xs_f, origin, R0, grid, heights, Xs, Rs, Vs, b_s, infl_s, sig_b2, R_meas,
                               zp_s.reshape(Ns, 3), H_s.reshape(Ns, 3, 2), Rm_s.reshape(Ns, 3, 3))
        t_target += time.perf_counter() - t_k

        # -- association of the dwell's reports to tracks, given the predictions
        z_rep = np.where(unbiased[:, None, None, None], meas.z_unbiased[k], meas.z_biased[k])  # (L, R, T, 3)
        # oracle: track j takes report j, the report of target j, when detected (the truth-label
        # association of association.associate_oracle, without an index array); gnn and mht run
        # in core.tracker
        has = meas.detected[k]  # (R, T), broadcast against the (L, R, T) arrays below
        z_trk = z_rep
        upd = has & valid

        # -- EKF updates (Joseph form), IMM model probabilities and combination
        # (targets are ordered static movers first, then movers: slices, not index arrays)
        z_m, u_m = z_trk[:, :, Ts:].reshape(Nm, 3), upd[..., Ts:].reshape(-1).copy()
        z_s, u_s = z_trk[group_rep][:, :, :Ts].reshape(Ns, 3), upd[group_rep][..., :Ts].reshape(-1).copy()
        t_k = time.perf_counter()
        kernels.road_update(xr_f, Pr_f, mu_f, c_r.reshape(Nm, Mo), zp_r.reshape(Nm, Mo, 3), H_r.reshape(Nm, Mo, 3, 2),
                            Rm_r.reshape(Nm, Mo, 3, 3), z_m, u_m, road_f, tab, table.offset, table.count,
                            table.length_m, table.ds_m, xc.reshape(Nm, 2), Pc.reshape(Nm, 2, 2),
                            row_c.reshape(Nm, 13))
        kernels.static_update(xs_f, Ps_f, zp_s.reshape(Ns, 3), H_s.reshape(Ns, 3, 2), Rm_s.reshape(Ns, 3, 3), z_s, u_s)
        t_target += time.perf_counter() - t_k

        # -- start tracks from their first report: invert it, on the road for movers
        new = has & ~valid
        if new.any():
            li, ri, ti = np.nonzero(new)
            zn = z_trk[li, ri, ti]
            st = world.is_static[ti]
            # static tracks start without the bias estimate, movers with it
            en0 = ground_from_measurement(zn, np.where(st[:, None] & (not feedback), 0.0, b_use[li, ri]), Xs, Rs,
                                          frame)
            Pen0 = horizontal_covariance_from_measurement(zn, R_meas, Xs, Rs, frame)
            if st.any():  # lanes of a static group start the same track: the last write wins
                j = np.searchsorted(si, ti[st])
                xs_g[lane_group[li[st]], ri[st], j] = en0[st]
                Ps_g[lane_group[li[st]], ri[st], j] = Pen0[st]
            if (~st).any():
                mv = ~st
                j = np.searchsorted(mi, ti[mv])
                s0 = table.project(j, en0[mv])
                X0, dX0, d2X0, e0, tan0 = table.evaluate(j, s0)
                var_s = np.einsum("ni,nij,nj->n", tan0, Pen0[mv], tan0)
                xi = np.stack([s0, np.zeros_like(s0)], axis=-1)
                Pi0 = np.zeros((j.size, 2, 2))
                Pi0[:, 0, 0] = var_s
                Pi0[:, 1, 1] = trk.initial_speed_sigma_mps**2
                xr[li[mv], ri[mv], j] = xi[:, None]
                Pr[li[mv], ri[mv], j] = Pi0[:, None]
                mu[li[mv], ri[mv], j] = 0.5
                xc[li[mv], ri[mv], j] = xi
                Pc[li[mv], ri[mv], j] = Pi0
                row_c[li[mv], ri[mv], j] = np.concatenate([X0, dX0, d2X0, e0, tan0], axis=-1)
            valid = valid | new

        # -- compound bias update of this sensor from the fiducial tracks
        if Le:
            use = (fid_e & upd[est_idx]).reshape(Ne, T)  # fiducial, reported and tracked
            xb_e = xb_s[est_idx].reshape(Ne, N_BIAS).copy()
            Pb_e = Pb_s[est_idx].reshape(Ne, N_BIAS, N_BIAS).copy()
            ge = lane_group[est_idx]
            kernels.bias_step(xb_e, Pb_e, xs_g[ge].reshape(Ne, Ts, 2), Ps_g[ge].reshape(Ne, Ts, 2, 2),
                              surv_e, Xsv_e, Jsv_e, P_survey, row_c[est_idx].reshape(Ne, Tm, 13),
                              Pc[est_idx][..., 0, 0].reshape(Ne, Tm), z_trk[est_idx].reshape(Ne, T, 3),
                              use, origin, R0, grid, heights, Xs, Rs, Vs, R2,
                              bias_true_e[k],
                              nis_e, nused_e, nees_e, fiducial_gate)
            xb_s = xb_s.copy()
            Pb_s = Pb_s.copy()
            xb_s[est_idx] = xb_e.reshape(Le, R, N_BIAS)
            Pb_s[est_idx] = Pb_e.reshape(Le, R, N_BIAS, N_BIAS)
            out_nees[k, est_idx] = nees_e.reshape(Le, R)
            out_nis[k, est_idx] = nis_e.reshape(Le, R)
            out_nf[k, est_idx] = nused_e.reshape(Le, R)
        xb[:, :, s], Pb[:, :, s] = xb_s, Pb_s

        tan_m = row_c[..., 11:13]
        out_en[k][:, :, si] = xs_g[lane_group]
        out_en[k][:, :, mi] = row_c[..., 9:11]
        out_ven[k][:, :, mi] = tan_m * xc[..., 1, None]
        out_Pen[k][:, :, si] = Ps_g[lane_group, :Rc]
        out_Pen[k][:, :, mi] = Pc[:, :Rc, :, 0, 0, None, None] * tan_m[:, :Rc, :, :, None] * tan_m[:, :Rc, :, None, :]
        out_valid[k] = valid
        out_mu[k][:, :, mi] = mu[:, :Rc, :, 1]
        out_b[k] = xb
        out_bs[k] = np.diagonal(Pb, axis1=-2, axis2=-1)  # variances; square-rooted after the loop
        out_bP[k] = Pb[:, :Rc]
        if progress is not None and (k % 25 == 24 or k == K - 1):
            progress(k + 1, K)

    np.sqrt(out_bs, out=out_bs)
    return EstimationResult(
        modes=modes, track_en=out_en, track_ven=out_ven, track_P_en=out_Pen, track_valid=out_valid,
        manoeuvre_prob=out_mu, bias_est=out_b, bias_sigma=out_bs, bias_P=out_bP,
        bias_nees=out_nees, bias_nis=out_nis, n_fiducials=out_nf,
        seconds={"engine": time.perf_counter() - t_start, "target_steps": t_target},
    )
