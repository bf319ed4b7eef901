"""The decoupled oracle's per-dwell glue in compiled calls (``core.tracking.oracle.OracleAssociation``):
the dwell's reports to its tracks, the fiducial batch, the record.

The oracle's per-dwell NumPy glue (selections, copies, masks: some hundred NumPy calls per dwell)
cost more than its filter kernels at a few runs: the dashboard's 2-run preview spent most of its
time there. Each kernel here does what those NumPy expressions did, with the same arithmetic in
the same order (only copies, selections and the record's few products), and is tested against
them bit for bit (tests/tracking/test_oracle_dwell.py):

* ``oracle_reports``: track j takes report j (``OracleAssociation.associate``): each lane's
  reports (biased or not), which tracks take one, the flat mover and static-group copies the
  filter kernels take, the movers' coast check and report times, and whether a track starts.
* ``oracle_fiducials``: the estimating lanes' fiducial inputs (``OracleAssociation.fiducials``).
* ``record_oracle_dwell`` writes what ``core.tracking.recording.write_tracks`` writes for the
oracle's layout (static movers first, then movers; each lane's static tracks those of its static
group, ``OracleAssociation._static_groups``), with the same arithmetic in the same order: the
road tracks' (e, n), velocity, covariance and NEES by ``recording.road_state_en`` /
``road_state_nees``, the static tracks' NEES by ``linalg.quad2`` (``results.nees2``'s operations),
NaN NEES where a target has no track. ``write_tracks`` is the NumPy reference it is tested against
(tests/tracking/test_oracle_record.py, bit for bit); one call instead of about forty NumPy calls
per dwell (the 2-run preview of the dashboard spends most of its time in such per-dwell glue).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from core.kernels.linalg import quad2
from core.tracking.recording import road_state_en, road_state_nees


class OracleTrackState(NamedTuple):
    """The oracle's tracks as ``record_oracle_dwell`` reads them: xs_g (G, R, Ts, 2), Ps_g (G, R,
    Ts, 2, 2) the static groups' tracks, lane_group (L,) each lane's group; rows (L, R, Tm,
    ROW_WIDTH), x (L, R, Tm, 2), P (L, R, Tm, 2, 2), mu (L, R, Tm, 2) the road tracks' combined
    rows, states, covariances and model probabilities; valid (L, R, T) the targets with a track."""

    xs_g: np.ndarray
    Ps_g: np.ndarray
    lane_group: np.ndarray
    rows: np.ndarray
    x: np.ndarray
    P: np.ndarray
    mu: np.ndarray
    valid: np.ndarray


class TrackRows(NamedTuple):
    """One dwell's track rows of ``interfaces.Record`` (views of its arrays at dwell k): en, ven
    (L, R, T, 2), P_en (L, Rc, T, 2, 2), valid (L, R, T), mu1 (L, Rc, T) (the manoeuvre
    probability), nees, nees_pos (L, R, T)."""

    en: np.ndarray
    ven: np.ndarray
    P_en: np.ndarray
    valid: np.ndarray
    mu1: np.ndarray
    nees: np.ndarray
    nees_pos: np.ndarray

    @classmethod
    def of(cls, out, k: int) -> TrackRows:
        """The rows of dwell k of a Record."""
        return cls(out.track_en[k], out.track_ven[k], out.track_P_en[k], out.track_valid[k], out.manoeuvre_prob[k],
                   out.track_nees[k], out.track_nees_position[k])


@njit(cache=True, error_model="numpy", nogil=True)
def record_oracle_dwell(tracks, truth_road, truth_en_s, out):  # pragma: no cover - compiled
    """One dwell's track rows (module docstring) of the tracks (``OracleTrackState``) into out
    (``TrackRows``); truth_road (Tm, 2) the movers' true (s, s_dot), truth_en_s (Ts, 2) the
    static movers' true (e, n)."""
    xs_g, Ps_g, lane_group, rows, x, P, mu, valid = tracks
    en, ven, P_en, valid_out, mu1, nees, nees_pos = out
    L, R, Tm = x.shape[0], x.shape[1], x.shape[2]
    Ts = xs_g.shape[2]
    Rc = P_en.shape[1]
    scratch = np.empty((2, 2))
    for lane in range(L):
        g = lane_group[lane]
        for run in range(R):
            cov = run < Rc
            for j in range(Ts):
                e0, e1 = xs_g[g, run, j, 0], xs_g[g, run, j, 1]
                a, b = Ps_g[g, run, j, 0, 0], Ps_g[g, run, j, 0, 1]
                c, d = Ps_g[g, run, j, 1, 0], Ps_g[g, run, j, 1, 1]
                en[lane, run, j, 0], en[lane, run, j, 1] = e0, e1
                if cov:
                    P_en[lane, run, j, 0, 0], P_en[lane, run, j, 0, 1] = a, b
                    P_en[lane, run, j, 1, 0], P_en[lane, run, j, 1, 1] = c, d
                ok = valid[lane, run, j]
                valid_out[lane, run, j] = ok
                v = quad2(e0 - truth_en_s[j, 0], e1 - truth_en_s[j, 1], a, b, c, d) if ok else np.nan
                nees[lane, run, j] = v
                nees_pos[lane, run, j] = v
            for m in range(Tm):
                t = Ts + m
                if cov:
                    road_state_en(rows[lane, run, m], x[lane, run, m], P[lane, run, m], en[lane, run, t],
                                  ven[lane, run, t], P_en[lane, run, t])
                else:  # the covariance of the first Rc runs only
                    road_state_en(rows[lane, run, m], x[lane, run, m], P[lane, run, m], en[lane, run, t],
                                  ven[lane, run, t], scratch)
                ok = valid[lane, run, t]
                valid_out[lane, run, t] = ok
                if cov:
                    mu1[lane, run, t] = mu[lane, run, m, 1]
                if ok:
                    nees[lane, run, t], nees_pos[lane, run, t] = road_state_nees(x[lane, run, m], P[lane, run, m],
                                                                                 truth_road[m])
                else:
                    nees[lane, run, t] = np.nan
                    nees_pos[lane, run, t] = np.nan


class DwellReports(NamedTuple):
    """The dwell's reports of every run: z_b, z_0 (R, T, 3) with and without the biases,
    detected (R, T)."""

    z_b: np.ndarray
    z_0: np.ndarray
    detected: np.ndarray


class LaneLayout(NamedTuple):
    """The oracle's lanes: unbiased (L,) bool (the lane takes the unbiased reports), group_rep
    (G,) a lane of each static group, Ts the static movers (the first Ts targets)."""

    unbiased: np.ndarray
    group_rep: np.ndarray
    Ts: int


class TrackReports(NamedTuple):
    """What ``oracle_reports`` writes: z (L, R, T, 3) each track's report, upd (L, R, T) the track
    takes it (reported and tracked), z_m (Nm, 3), u_m (Nm,) the mover tracks' flat (lane, run,
    mover) copies, z_s (Ns, 3), u_s (Ns,) the static groups' (group, run, static mover) copies,
    coast_m (Nm,) the mover track's last report is more than the coast limit old (before this
    dwell's), t_report_m (Nm,) the time of each mover track's last report (updated in place)."""

    z: np.ndarray
    upd: np.ndarray
    z_m: np.ndarray
    u_m: np.ndarray
    z_s: np.ndarray
    u_s: np.ndarray
    coast_m: np.ndarray
    t_report_m: np.ndarray


@njit(cache=True, error_model="numpy", nogil=True)
def oracle_reports(reports, lanes, valid, t_s, coast_s, out):  # pragma: no cover - compiled
    """Track j takes report j (module docstring): from the dwell's reports (``DwellReports``) and
    the lanes (``LaneLayout``), with valid (L, R, T) the targets tracked before the dwell, writes
    out (``TrackReports``); coast_m is t_s - t_report_m > coast_s before t_report_m takes t_s where
    the mover is reported. Returns whether a reported target has no track yet (a track starts)."""
    z_b, z_0, det = reports
    unbiased, rep, Ts = lanes
    z, upd, z_m, u_m, z_s, u_s, coast_m, t_report_m = out
    L, R, T = valid.shape
    Tm = T - Ts
    start = False
    for lane in range(L):
        src = z_0 if unbiased[lane] else z_b
        for run in range(R):
            for t in range(T):
                for a in range(3):
                    z[lane, run, t, a] = src[run, t, a]
                upd[lane, run, t] = det[run, t] and valid[lane, run, t]
                start = start or (det[run, t] and not valid[lane, run, t])
            for m in range(Tm):
                i = (lane * R + run) * Tm + m
                for a in range(3):
                    z_m[i, a] = z[lane, run, Ts + m, a]
                u_m[i] = upd[lane, run, Ts + m]
                coast_m[i] = t_s - t_report_m[i] > coast_s
                if det[run, Ts + m]:
                    t_report_m[i] = t_s
    for g in range(rep.size):
        for run in range(R):
            for j in range(Ts):
                i = (g * R + run) * Ts + j
                for a in range(3):
                    z_s[i, a] = z[rep[g], run, j, a]
                u_s[i] = upd[rep[g], run, j]
    return start


class FiducialGather(NamedTuple):
    """What ``oracle_fiducials`` takes besides the tracks: est_idx (Le,) the estimating lanes,
    fid (Le, T) bool the lane's fiducial targets, z (L, R, T, 3) and upd (L, R, T) the dwell's
    reports (``TrackReports``)."""

    est_idx: np.ndarray
    fid: np.ndarray
    z: np.ndarray
    upd: np.ndarray


class FiducialParts(NamedTuple):
    """The per-dwell arrays of a ``bundles.FiducialBatch`` (Ne = Le R problems): static_en (Ne, Ts,
    2), static_P (Ne, Ts, 2, 2), road_row (Ne, Tm, ROW_WIDTH), road_var (Ne, Tm), z (Ne, T, 3),
    use (Ne, T)."""

    static_en: np.ndarray
    static_P: np.ndarray
    road_row: np.ndarray
    road_var: np.ndarray
    z: np.ndarray
    use: np.ndarray


@njit(cache=True, error_model="numpy", nogil=True)
def oracle_fiducials(tracks, gather, out):  # pragma: no cover - compiled
    """The estimating lanes' fiducial inputs (``OracleAssociation.fiducials``) from the tracks
    (``OracleTrackState``) and ``FiducialGather`` into out (``FiducialParts``), problem n = e R +
    run of estimating lane est_idx[e]: each lane's static group's tracks, its road tracks' rows and
    along-road variances, its reports, and use = fiducial and reported and tracked."""
    xs_g, Ps_g, lane_group, rows, _, P, _, _ = tracks
    est_idx, fid, z, upd = gather
    static_en, static_P, road_row, road_var, z_e, use = out
    R, Tm, W = rows.shape[1], rows.shape[2], rows.shape[3]
    Ts, T = xs_g.shape[2], z.shape[2]
    for e in range(est_idx.size):
        lane = est_idx[e]
        g = lane_group[lane]
        for run in range(R):
            n = e * R + run
            for j in range(Ts):
                for a in range(2):
                    static_en[n, j, a] = xs_g[g, run, j, a]
                    for b in range(2):
                        static_P[n, j, a, b] = Ps_g[g, run, j, a, b]
            for m in range(Tm):
                for c in range(W):
                    road_row[n, m, c] = rows[lane, run, m, c]
                road_var[n, m] = P[lane, run, m, 0, 0]
            for t in range(T):
                for a in range(3):
                    z_e[n, t, a] = z[lane, run, t, a]
                use[n, t] = fid[e, t] and upd[lane, run, t]
