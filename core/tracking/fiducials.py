"""Fiducial selection (paper Sec. 4: only high-confidence tracks feed the bias filter).

A track is a fiducial at this dwell when it is confirmed, its leaf in the best global
hypothesis has a report, and it is not ambiguous. Static movers are recognised from their
tracks: a static track whose range-rate residual, averaged over its last ``static_window``
updates, is within 3 standard errors of zero and under 1 m/s. In the surveyed modes a
recognised static track within the 99.9 % gate of a surveyed location (track, survey and prior
bias covariances) takes that location (each location one track); the non-surveyed modes use
at most ``fiducials.static_movers_used`` recognised static tracks, the oldest first; ``tracks``
uses the confirmed road tracks.
"""
from __future__ import annotations

import numpy as np

from core.estimation.interfaces import FiducialBatch
from core.estimation.results import CONFIRMED
from core.models.measurement import bias_ground_jacobian
from core.tracking.track_management import recognised_static

STATIC_MAX_SPEED_MPS = 1.0
"""Largest mean radial speed of a track recognised as a static mover."""


def static_footprint(world, meas, sigma_b):
    """(R, Ts, 2, 2) prior bias footprint summed over the sensors at each surveyed location:
    how far a static track (located from biased reports) may sit from its surveyed point."""
    si = world.static_index
    k_mid = world.dwell_t_s.size // 2
    out = np.zeros((meas.n_runs, si.size, 2, 2))
    if si.size == 0:
        return out
    X, _ = world.frame.ground(meas.survey_en_m[:, si])
    for s in range(world.n_sensors):  # two or three sensors
        ks = np.flatnonzero(world.dwell_sensor == s)
        k = ks[np.argmin(np.abs(ks - k_mid))] if ks.size else k_mid
        J = bias_ground_jacobian(X, world.sensor_ecef[k], world.sensor_R_enu_ecef[k], world.frame)
        out += J @ np.diag(sigma_b**2) @ np.swapaxes(J, -1, -2)
    return out


def oldest(static_track, uid, n):
    """(B', F) bool: the n oldest (lowest track number) recognised static tracks of each problem."""
    key = np.where(static_track, uid, np.iinfo(np.int64).max)
    rank = np.argsort(np.argsort(key, axis=1, kind="stable"), axis=1)
    return static_track & (rank < n)


def snap_surveyed(f_sv, static_track, xs, Pcs, Ps, best_p, survey_en, foot, P_survey, gate, run_of, lane_of,
                  lane_surveyed):
    """A recognised static track within the gate of a surveyed location takes it (each location
    one track; in place on f_sv). The gate's covariance: track + survey + the prior bias footprint."""
    cand = static_track & (f_sv < 0) & lane_surveyed[lane_of][:, None]
    lost = (f_sv >= 0) & ~static_track
    f_sv[lost] = -1
    if not cand.any():
        return
    bb, ff = np.nonzero(cand)
    fl = bb * Ps + best_p[bb, ff]
    r = run_of[bb]
    dx = xs[fl][:, None, :] - survey_en[r]  # (n, U, 2)
    Sg = Pcs[fl][:, None] + P_survey + foot[r]
    d2 = np.einsum("nui,nuij,nuj->nu", dx, np.linalg.inv(Sg), dx)
    taken = np.zeros((f_sv.shape[0], survey_en.shape[1] + 1), bool)
    bt, ft = np.nonzero(f_sv >= 0)
    taken[bt, f_sv[bt, ft]] = True
    d2 = np.where(taken[bb, :-1], np.inf, d2)
    u = np.argmin(d2, axis=1)
    ok = d2[np.arange(bb.size), u] <= gate
    for i in np.flatnonzero(ok):  # the few tracks recognised at this dwell
        if not taken[bb[i], u[i]]:
            f_sv[bb[i], ff[i]] = u[i]
            taken[bb[i], u[i]] = True


def recognise_static(pool, cfg, survey, lanes, lane_of, run_of):
    """Confirmed static tracks recognised as static movers (B, F) bool; in the surveyed modes
    they take their surveyed locations (``snap_surveyed``)."""
    f_best, f_active = pool.f_best, pool.f_active
    W = cfg.static_window
    B, F = f_active.shape
    recognised = recognised_static(np.moveaxis(pool.f_rv, -1, 0), np.sqrt(np.moveaxis(pool.f_rvar, -1, 0)),
                                   np.broadcast_to(pool.f_rn >= W, (W, B, F)), W, 3.0, STATIC_MAX_SPEED_MPS)
    static_track = f_active & (pool.f_status == CONFIRMED) & (f_best < pool.Ps) & (f_best >= 0) & recognised
    if cfg.n_used and lanes.surveyed.any():
        snap_surveyed(pool.f_sv, static_track, pool.xs, pool.Pcs, pool.Ps, np.maximum(f_best, 0), survey.en,
                      survey.footprint, survey.P, cfg.snap_gate, run_of, lane_of, lanes.surveyed)
    return static_track


def select_fiducials(pool, cfg, survey, lanes, lane_of, run_of, best_rep, static_track, zs):
    """The fiducial batch of the estimating problems, and the rows (problem, family) of the
    fiducials used (for their provenance). ``best_rep`` (B, F) from track management."""
    Ps, Pm = pool.Ps, pool.Pm
    B, P = pool.active.shape
    f_best, f_sv = pool.f_best, pool.f_sv
    conf = pool.f_active & (pool.f_status == CONFIRMED) & (f_best >= 0) & (best_rep >= 0) & ~pool.f_amb
    is_static_leaf = f_best < Ps
    eb_i = np.flatnonzero(lanes.estimates[lane_of])  # problems of estimating lanes
    le = lane_of[eb_i]
    Ne = eb_i.size
    st_e, sv_e = static_track[eb_i], f_sv[eb_i]
    use_f = conf[eb_i] & (
        (st_e & ((lanes.surveyed[le][:, None] & (sv_e >= 0))
                 | (lanes.non_surveyed[le][:, None] & oldest(st_e, pool.f_uid[eb_i], cfg.n_used))))
        | (~is_static_leaf[eb_i] & lanes.tracks[le][:, None]))
    use = np.zeros((Ne, P), bool)
    bb, ff = np.nonzero(use_f)
    use[bb, f_best[eb_i][bb, ff]] = True
    surveyed_slot = np.zeros((Ne, Ps), bool)
    Xsv = np.zeros((Ne, Ps, 3))
    Jsv = np.zeros((Ne, Ps, 3, 2))
    sv_ok = use_f & is_static_leaf[eb_i] & (sv_e >= 0) & lanes.surveyed[le][:, None]
    bb2, ff2 = np.nonzero(sv_ok)
    if bb2.size:
        pp2 = f_best[eb_i][bb2, ff2]
        surveyed_slot[bb2, pp2] = True
        rr_ = run_of[eb_i][bb2]
        Xsv[bb2, pp2] = survey.X[rr_, sv_e[bb2, ff2]]
        Jsv[bb2, pp2] = survey.J[rr_, sv_e[bb2, ff2]]
    batch = FiducialBatch(
        static_en=pool.xs.reshape(B, Ps, 2)[eb_i], static_P=pool.Pcs.reshape(B, Ps, 2, 2)[eb_i],
        surveyed=surveyed_slot, survey_X=Xsv, survey_J=Jsv, survey_P=survey.P,
        road_row=pool.row_c.reshape(B, Pm, 13)[eb_i], road_var=pool.Pc.reshape(B, Pm, 2, 2)[eb_i][..., 0, 0],
        z=zs[eb_i], use=use)
    return batch, eb_i[bb], ff, is_static_leaf
