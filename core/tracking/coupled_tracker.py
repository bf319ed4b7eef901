"""The coupled (augmented) estimator with the measurement-driven tracker: modes
``<fiducial mode>@coupled`` with ``tracker.association = gnn`` or ``mht``.

The oracle version (``core.tracking.coupled``) gives target j's block the reports of target j.
Here the tracker (``tracker.MeasurementTracker``, unchanged) decides which report belongs to
which track, which tracks are confirmed, static movers, ambiguous; the coupled estimator keeps,
per lane and run, one Gaussian state over

* both sensors' five biases (OU, exact),
* the surveyed locations (surveyed modes; each from the start with its survey prior, so a
  survey error is a constant of the location, as in the oracle version),
* a block per track in the joint state, in fixed slots ("blocks", ``block_capacity``): a
  road track's (s, s_dot) on its road (the two-model IMM, mixed as in the oracle version), or
  a recognised static track's (e, n) (non-surveyed modes and modes without static fiducials,
  ``tracks@coupled``: at most ``fiducials.static_movers_used``, the oldest first; in the latter
  every report of it is own-only, below),

with every cross-covariance kept. A track's block is updated with its report when the
decoupled modes would take it as a fiducial: confirmed, its leaf in the best global
hypothesis has a report and it is not ambiguous (``fiducials.select_fiducials``); road tracks in
every coupled mode (the information sets of ``evaluation.pcrlb.information_set``: the movers
inform the biases in every coupled mode), static tracks by the mode's fiducial rule, a surveyed
location by the static track that took it (``fiducials.snap_surveyed``). Any other report the
tracker gives a track with a block (ambiguous, or a static track no longer among the fiducials)
updates that block alone, a Schmidt (consider) update: the biases and the other states keep
their means, the covariance is the Joseph form for that gain (the tracker's own filters take
such reports too; a wrong one must not drag the biases). Within a dwell the
updates are sequential, one track of every problem at a time (relinearised at the current
joint estimate, as in the oracle version); a road track's update is made under each IMM model
on the joint state and collapsed (``coupled`` module docstring).

The consider filter with the tracker (mode ``consider``, ``CoupledTracker`` with every lane
``consider``) is the same joint state without surveyed locations, with a block for every
confirmed track (road or static) and only Schmidt updates: the biases stay consider states
(mean 0, their covariance the OU prior), each track carries its cross-covariance with them. Unlike
``tracking.consider`` (oracle), the two IMM models share a road track's cross-covariances here
(as in the coupled modes).

Births and deaths: a track's block starts at its first fiducial-grade report, from that report
(``coupled.CoupledEstimator._start``: position inverted with the current bias estimate, its error
-G (H_b b_tilde + v), so its cross-covariance with every state is -G H_b P_b.), with the
tracker's own speed estimate and variance (uncorrelated with the rest; the oracle version
starts at speed 0 with ``initial_speed_sigma_mps``, the tracker's leaf has already filtered a
few reports). A block is freed (its rows and columns cleared) when its track is deleted, its
slot goes to a new track, or, with mht, the track's best leaf moves to another road or from
road to static (the block then starts again from the next report). A track that finds no free
block keeps its decoupled tracker state (``blocks_dropped`` counts them).

What the tracker sees: after every update the block's marginal is written back into the
track's best leaf (the pool's slot: road IMM states, model probabilities, combined state;
static point), so the tracker's next prediction, gate and scores use the coupled estimate and
its marginal covariance, with the joint bias prediction and its covariance as the bias share
(``gating``). The gate leaves out the track-bias cross-covariance of the joint state (the
gating phase is the decoupled one's, per slot); the update uses it. Leaves other than the
best (mht) keep their decoupled states.

Compiled (``CoupledTracker.compiled``, the default): the joint time update, the blocks' IMM
prediction, the dwell's joint updates (every problem, track after track, predictions included),
the stale-block check, the write-back and the bias record are kernels of
``core.kernels.coupled_steps`` (``joint_time_update``, ``blocks_predict``, ``tracker_updates``,
``stale_blocks``, ``blocks_write_back``, ``joint_bias_record``), one call each per dwell; the
updates run over each problem's active states only (the biases, the surveyed locations, the
blocks up to the last used one: a free block is uncorrelated with every state). The fiducial
step before the updates (recognition, snapping, frees, the masks, the provenance rows) is one
compiled call too (``core.tracking.coupled_fiducials``, ``fused_fiducials``; its NumPy form
``fiducials_reference``); block starts stay NumPy. ``compiled = False`` runs the NumPy reference
(the predictions in NumPy, one ``point_updates`` / ``road_pair_updates`` call per round), which
tests/tracking/test_coupled_kernels.py compares the kernels with.
"""
from __future__ import annotations

import time

import numpy as np

from core.budget import block_capacity
from core.estimation.interfaces import BiasPrediction, Dwell, Record
from core.estimation.parameters import FilterSettings
from core.estimation.results import CONFIRMED
from core.filters.kalman import wrap_angle
from core.kernels import coupled_steps as joint_kernels
from core.kernels.coupled_steps import (  # noqa: F401 (joint_time_update, point_updates, road_pair_updates: tested here)
    BiasRecord,
    JointStates,
    MoverModels,
    PoolRows,
    SurveyLinks,
    TrackerDwell,
    TrackLinks,
    joint_time_update,
    point_updates,
    road_pair_updates,
)
from core.models.bias_dynamics import N_BIAS, ou_transition
from core.tracking.coupled import _view, first_report_prior, onto_road, predict_road, predict_static
from core.tracking.coupled_fiducials import CoupledMasks, coupled_fiducials
from core.tracking.fiducial_phase import DwellFiducials
from core.tracking.fiducials import oldest, recognise_static
from core.tracking.parallel import thread_chunks
from core.tracking.pool import allocate
from core.tracking.tracker import MeasurementTracker
from core.tracking.typed_once import TypedOnce


def lowrank_update(x, P, idx, Hl, y, R, own_only=None):
    """EKF update of joint states x (M, n), P (M, n, n) (in place) with a measurement of the few
    states idx (M, k): y (M, 3) innovations, Hl (M, 3, k) the Jacobian on those states, R
    (M, 3, 3). P - K S K' (symmetrised; the Joseph form equals it for this optimal gain), in
    O(n^2) per row. Returns ln N(y; 0, S) (M,). The NumPy reference of the compiled
    ``point_updates`` / ``road_pair_updates`` the tracker runs (tested against both).

    own_only (M,) bool: in those rows a Schmidt (consider) update of the first two states of idx
    alone: the gain is the optimal one's rows of those states and zero elsewhere (no other state's
    mean moves), and P the Joseph form for that gain, P - K H P - P H' K' + K S K'."""
    Pc = np.take_along_axis(P, idx[:, None, :], axis=2)  # (M, n, k)
    PHt = Pc @ np.swapaxes(Hl, -1, -2)  # (M, n, 3)
    Pkk = np.take_along_axis(Pc, idx[:, :, None], axis=1)  # (M, k, k)
    S = Hl @ Pkk @ np.swapaxes(Hl, -1, -2) + R
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)  # (M, n, 3)
    if own_only is not None and own_only.any():
        o = np.flatnonzero(own_only)
        Ko = np.zeros_like(K[o])
        rows = idx[o, :2]
        Ko[np.arange(o.size)[:, None], rows] = K[o[:, None], rows]
        HP = np.swapaxes(PHt[o], -1, -2)  # (m, 3, n)
        KHP = Ko @ HP
        P[o] = P[o] - KHP - np.swapaxes(KHP, -1, -2) + Ko @ S[o] @ np.swapaxes(Ko, -1, -2)
        x[o] += np.einsum("mij,mj->mi", Ko, y[o])
        full = np.flatnonzero(~own_only)
        x[full] += np.einsum("mij,mj->mi", K[full], y[full])
        P[full] -= K[full] @ np.swapaxes(PHt[full], -1, -2)
    else:
        x += np.einsum("mij,mj->mi", K, y)
        P -= K @ np.swapaxes(PHt, -1, -2)
    P[...] = 0.5 * (P + np.swapaxes(P, -1, -2))
    _, logdet = np.linalg.slogdet(S)
    return -0.5 * (np.einsum("mi,mi->m", y, np.linalg.solve(S, y[..., None])[..., 0]) + logdet
                   + 3 * np.log(2.0 * np.pi))


class CoupledTracker(MeasurementTracker):
    """GNN or MHT association with the coupled estimator (module docstring): both an
    ``Association`` and, through ``coupled.CoupledBias``, the lanes' bias estimator."""

    compiled = True
    """The dwell's joint updates in one compiled call (``coupled_steps.tracker_updates``); False:
    the NumPy reference (``_updates_reference``)."""

    fused_fiducials = True
    """With ``compiled``, the fiducial step in one compiled call before the joint updates and the
    write-back (``coupled_fiducials.coupled_fiducials``: recognition, snapping, stale blocks, the
    masks, the provenance rows); False (or not ``compiled``): the NumPy step
    (``fiducials_reference``), tests/tracking/test_coupled_fiducials.py compares them."""

    def __init__(self, world, meas, scn, settings: FilterSettings, modes, association: str, covariance_runs: int = 1):
        self.consider = all(m.consider for m in modes)
        if not (self.consider or all(m.coupled for m in modes)):
            raise ValueError("CoupledTracker runs either @coupled modes or the consider mode")
        super().__init__(world, meas, scn, settings, modes, association, covariance_runs)
        self.sigma_b, self.tau_b = settings.bias_sigma, settings.bias_tau_s
        self.S = world.n_sensors
        self.nb = N_BIAS * self.S
        # the surveyed locations are states only where a lane uses them (else their rows would only
        # widen every update)
        B, U = self.B, 0 if self.consider or not self.lanes.surveyed.any() else self.survey.en.shape[1]
        C = block_capacity(self.cfg.max_tracks, world.n_targets)
        self.U, self.C = U, C
        self.i_survey = self.nb + 2 * np.arange(U)
        self.i_block = self.nb + 2 * U + 2 * np.arange(C)
        n = self.nb + 2 * U + 2 * C
        self.x = np.zeros((B, n))
        self.P = np.tile(np.eye(n), (B, 1, 1))
        self.P[:, :self.nb, :self.nb] = np.diag(np.tile(self.sigma_b**2, self.S))
        self.sv_lane = self.lanes.surveyed[self.lane_of]  # (B,)
        rows = np.flatnonzero(self.sv_lane)
        for u in range(U):
            i = self.i_survey[u]
            self.x[rows, i:i + 2] = self.survey.en[self.run_of[rows], u]
            self.P[rows, i:i + 2, i:i + 2] = self.survey.P
        F = self.pool.n_families
        self.fam_blk = np.full((B, F), -1, np.int64)  # each track's block
        self.blk_uid = np.full((B, C), -1, np.int64)  # the track (uid) holding each block
        self.blk_road = np.full((B, C), -2, np.int64)  # its road (-1: a static block, -2: free)
        self.xj = np.zeros((B, C, 2, 2))  # road blocks: the model-conditioned (s, s_dot)
        self.Pj = np.tile(np.eye(2), (B, C, 2, 1, 1))
        self.cj = np.full((B, C, 2), 0.5)  # predicted model probabilities
        self.mu_j = np.full((B, C, 2), 0.5)
        self.blocks_dropped = 0
        self._ou_steps: dict = {}  # dt -> the biases' OU step, tiled over the sensors
        self.n_used = np.zeros(B, np.int64)
        self.t_joint = 0.0
        # the fused fiducial step's outputs; the per-dwell compiled calls, typed once (``typed_once``)
        self._masks = CoupledMasks.allocate(B, F, C)
        self._joint_time_call = TypedOnce(joint_time_update)
        self._blocks_predict_call = TypedOnce(joint_kernels.blocks_predict)
        self._bias_record_call = TypedOnce(joint_kernels.joint_bias_record)
        self._fiducials_call = TypedOnce(coupled_fiducials)
        self._updates_call = TypedOnce(joint_kernels.tracker_updates)
        self._write_back_call = TypedOnce(joint_kernels.blocks_write_back)

    # -- the joint time update (called by CoupledBias.predict before the tracker's predict)
    def time_update(self, dwell: Dwell) -> BiasPrediction:
        t0 = time.perf_counter()
        dt = dwell.dt_s
        step = self._ou_steps.get(dt) if self.compiled else None
        if step is None:  # a few distinct steps between dwells: each computed once
            F_b, Q_b = ou_transition(dt, self.tau_b, self.sigma_b)
            step = self._ou_steps[dt] = (np.tile(F_b, self.S), np.tile(Q_b, self.S))
        self._joint_time_call(self.x, self.P, step[0], step[1], self.i_block, self.blk_road >= 0, dt)
        self.t_joint += time.perf_counter() - t0
        return self._bias_prediction(dwell.sensor)

    def _bias_prediction(self, s: int) -> BiasPrediction:
        L, R = self.L, self.R
        bs = slice(s * N_BIAS, (s + 1) * N_BIAS)
        x_s = self.x[:, bs].reshape(L, R, N_BIAS)
        P_s = self.P[:, bs, bs].reshape(L, R, N_BIAS, N_BIAS)
        return BiasPrediction(x_s, P_s, x_s, np.ones(L, bool))

    # -- the Association protocol: the tracker's phases, then the joint state
    def _links(self) -> TrackLinks:
        pool = self.pool
        return TrackLinks(self.blk_road, self.blk_uid, pool.f_uid, pool.f_best, self.i_block, pool.Ps, pool.Pm)

    def _pool_rows(self) -> PoolRows:
        p = self.pool
        return PoolRows(p.xr, p.Pr, p.mu, p.c_r, p.xc, p.Pc, p.row_c, p.xs, p.Pcs)

    def _blocks(self) -> MoverModels:
        return MoverModels(self.xj, self.Pj, self.mu_j, self.cj)

    def predict(self, dwell: Dwell, bias: BiasPrediction) -> None:
        super().predict(dwell, bias)
        t0 = time.perf_counter()
        if self.compiled:
            self._blocks_predict_call(JointStates(self.x, self.P), self._blocks(), self._links(), self._pool_rows())
        else:
            self._predict_reference()
        self.t_joint += time.perf_counter() - t0

    def _predict_reference(self) -> None:
        """The NumPy reference of ``coupled_steps.blocks_predict``."""
        bb, cc = np.nonzero(self.blk_road >= 0)
        if bb.size:  # the IMM prediction of each road block's leaf, moment-matched into the joint state
            ff = self._family_of(bb, cc)
            fl = bb * self.pool.Pm + self.pool.f_best[bb, ff] - self.pool.Ps
            xj, Pj, c = self.pool.xr[fl], self.pool.Pr[fl], self.pool.c_r[fl]
            self.xj[bb, cc], self.Pj[bb, cc], self.cj[bb, cc] = xj, Pj, c
            xbar = np.einsum("nj,nja->na", c, xj)
            d = xj - xbar[:, None]
            Pbar = np.einsum("nj,njab->nab", c, Pj + d[..., :, None] * d[..., None, :])
            i = self.i_block[cc]
            ii = i[:, None] + np.arange(2)
            self.x[bb[:, None], ii] = xbar
            self.P[bb[:, None, None], ii[:, :, None], ii[:, None, :]] = Pbar

    def _family_of(self, bb, cc):
        """The family slot holding each block (b, c) (its track uid is ``blk_uid``)."""
        return np.argmax(self.pool.f_uid[bb] == self.blk_uid[bb, cc][:, None], axis=1)

    def fiducials(self, dwell: Dwell):
        """The fiducial step: the recognised static tracks and their surveyed locations, the stale
        blocks freed, the new blocks started, the joint updates, the write-back, the provenance
        rows. ``fused_fiducials`` (and ``compiled``): ``coupled_fiducials`` then the new blocks'
        starts (Python, rare), ``tracker_updates`` and ``blocks_write_back``, one compiled call
        each; else ``fiducials_reference``."""
        if not (self.compiled and self.fused_fiducials):
            return self.fiducials_reference(dwell)
        t0 = time.perf_counter()
        pool, m = self.pool, self._masks
        joint, links, roads = JointStates(self.x, self.P), self._links(), self.table.kernel_arrays
        n_new, n_upd, n_log = self._fiducials_call(
            self._fid_tracks, DwellFiducials(dwell.k, self.best_rep, self.zs, self.reports.label), self._fid_rule,
            self._fid_survey, joint, links, self.fam_blk, self.consider, m)
        if n_new:
            self._start(dwell, m.new)
        blocks = self._blocks()
        if n_upd:  # n_chunks: the dwell's (``MeasurementTracker.predict``)
            self._updates_call(joint, blocks, links, TrackerDwell(m.upd, m.on_survey, m.own, self.fam_blk, pool.f_sv,
                                                                  self.best_rep, self.reports.z, self.i_survey,
                                                                  self.nb + 2 * self.U),
                               dwell.sensor_state, self.frame.kernel_arrays, roads, self.cfg.noise, dwell.sensor,
                               self.n_chunks)
        self._write_back_call(joint, blocks, links, self._pool_rows(), roads,
                              SurveyLinks(m.on_survey, pool.f_sv, self.i_survey))
        self.n_used = m.n_used
        if n_log:
            self.log.append_fiducials(m.log[:n_log].copy())
        self.t_joint += time.perf_counter() - t0
        self._time("fiducials", t0)
        return None  # the joint update used the fiducial-grade reports

    def fiducials_reference(self, dwell: Dwell):
        """The NumPy fiducial step (``fused_fiducials`` off): ``fiducials.recognise_static``, the
        masks, ``_free_stale``, ``_start``, ``_updates``, ``_write_back``, ``log_fiducials``."""
        t0 = time.perf_counter()
        pool, cfg, lanes = self.pool, self.cfg, self.lanes
        static_track = recognise_static(pool, cfg, self.survey, lanes, self.lane_of, self.run_of)
        self._free_stale()
        Ps = pool.Ps
        f_best = pool.f_best
        conf = (pool.f_active & (pool.f_status == CONFIRMED) & (f_best >= 0) & (self.best_rep >= 0)
                & ~pool.f_amb)
        road = conf & (f_best >= Ps)
        on_survey = conf & (f_best < Ps) & static_track & (pool.f_sv >= 0) & self.sv_lane[:, None]
        static_blk = conf & (f_best < Ps) & ~on_survey & oldest(static_track, pool.f_uid, cfg.n_used)
        own_static = static_blk & lanes.non_surveyed[self.lane_of][:, None]
        # lanes without static fiducials (tracks@coupled): a block too, every report own-only
        schmidt_static = static_blk & ~(lanes.non_surveyed | lanes.surveyed)[self.lane_of][:, None]
        if self.consider:  # every confirmed track with a report; the biases are consider states
            tracked = pool.f_active & (pool.f_status == CONFIRMED) & (f_best >= 0) & (self.best_rep >= 0)
            road, own_static, on_survey = tracked & (f_best >= Ps), tracked & (f_best < Ps), np.zeros_like(tracked)
            schmidt_static = np.zeros_like(tracked)
        with_block = road | own_static | schmidt_static
        new = with_block & (self.fam_blk < 0)
        if new.any():
            self._start(dwell, new)
        upd_b = with_block & ~new & (self.fam_blk >= 0) & ~schmidt_static
        # a track with a block whose report is not fiducial-grade (ambiguous, or a static track
        # no longer among the fiducials): a consider update of its own block, the biases and the
        # other tracks untouched (the tracker updates its tracks with such reports too)
        own = (self.fam_blk >= 0) & ~upd_b & ~new & pool.f_active & (f_best >= 0) & (self.best_rep >= 0)
        if self.consider:
            own, upd_b = own | upd_b, np.zeros_like(upd_b)
        self._updates(dwell, upd_b, on_survey, own)
        self._write_back(on_survey)
        self.n_used = upd_b.sum(axis=1) + on_survey.sum(axis=1)
        gb, ff = np.nonzero(upd_b | on_survey)
        self.log.log_fiducials(dwell.k, gb, ff, pool, self.best_rep, f_best < Ps, self.reports.label)
        self.t_joint += time.perf_counter() - t0
        self._time("fiducials", t0)
        return None  # the joint update used the fiducial-grade reports

    def _free_stale(self) -> None:
        """Free the blocks whose track is gone, or (mht) whose best leaf changed road or kind
        (found by ``coupled_steps.stale_blocks``, or, not ``compiled``, by the NumPy reference)."""
        pool = self.pool
        if self.compiled:
            stale = np.empty(self.blk_road.shape, bool)
            if not joint_kernels.stale_blocks(self._links(), pool.f_active, pool.road_key, stale):
                return
            bb, cc = np.nonzero(stale)
        else:
            bb, cc = np.nonzero(self.blk_road > -2)
            if not bb.size:
                return
            ff = self._family_of(bb, cc)
            alive = pool.f_active[bb, ff] & (pool.f_uid[bb, ff] == self.blk_uid[bb, cc]) & (pool.f_best[bb, ff] >= 0)
            leaf = np.maximum(pool.f_best[bb, ff], 0)
            road_now = np.where(leaf >= pool.Ps, pool.road_key[bb, leaf], -1)
            stale = ~alive | (road_now != self.blk_road[bb, cc])
            if not stale.any():
                return
            bb, cc = bb[stale], cc[stale]
        ii = self.i_block[cc][:, None] + np.arange(2)  # (n, 2)
        self.P[bb[:, None], ii, :] = 0.0
        self.P[bb[:, None], :, ii] = 0.0
        self.P[bb[:, None], ii, ii] = 1.0
        self.x[bb[:, None], ii] = 0.0
        self.blk_uid[bb, cc] = -1
        self.blk_road[bb, cc] = -2
        self._unlink()

    def _unlink(self) -> None:
        """A track's link to a block holds only while the block holds that track: a deleted
        track's family slot may already hold a new track (initiation reuses slots in the same
        dwell), which must not inherit the old block."""
        fb, ff = np.nonzero(self.fam_blk >= 0)
        stale = self.blk_uid[fb, self.fam_blk[fb, ff]] != self.pool.f_uid[fb, ff]
        self.fam_blk[fb[stale], ff[stale]] = -1

    def _start(self, dwell: Dwell, new) -> None:
        """Blocks for the tracks in ``new`` (B, F) from their report (module docstring)."""
        free = self.blk_road == -2
        bb, ff = np.nonzero(new)
        blk = allocate(free, bb, np.ones(bb.size, bool))
        ok = blk >= 0
        self.blocks_dropped += int((~ok).sum())
        bb, ff, blk = bb[ok], ff[ok], blk[ok]
        # one new track of every problem at a time: a later one's cross-covariance with an
        # earlier one (both errors share the bias error) comes through the earlier one's rows
        rank = np.arange(bb.size) - np.searchsorted(bb, bb)
        for q in range(int(rank.max()) + 1 if bb.size else 0):
            sel = rank == q
            self._start_blocks(dwell, bb[sel], ff[sel], blk[sel])

    def _start_blocks(self, dwell: Dwell, bb, ff, blk) -> None:
        """Blocks blk for the tracks (bb, ff), at most one per problem."""
        pool = self.pool
        s = dwell.sensor
        bs = slice(s * N_BIAS, (s + 1) * N_BIAS)
        leaf = pool.f_best[bb, ff]
        z = self.reports.z[bb, self.best_rep[bb, ff]]
        en0, C, P0 = first_report_prior(self.frame, self.cfg.noise, self.cfg.R_meas, z, self.x[bb, bs],
                                        self.P[bb, bs, :], self.P[bb, bs, bs], dwell)
        is_road = leaf >= pool.Ps
        x0, C0, Pblk = en0.copy(), C.copy(), P0.copy()
        w = np.where(is_road, pool.road_key[bb, np.maximum(leaf, 0)], -1)
        r = np.flatnonzero(is_road)
        if r.size:
            fl = bb[r] * pool.Pm + leaf[r] - pool.Ps
            s0, c_s, var_s = onto_road(self.table, w[r], en0[r], C[r], P0[r])
            x0[r] = np.stack([s0, pool.xc[fl, 1]], axis=-1)
            C0[r] = 0.0
            C0[r, 0] = c_s
            Pblk[r] = 0.0
            Pblk[r, 0, 0] = var_s
            Pblk[r, 1, 1] = pool.Pc[fl, 1, 1]
            self.xj[bb[r], blk[r]] = x0[r][:, None]
            self.Pj[bb[r], blk[r]] = Pblk[r][:, None]
            self.mu_j[bb[r], blk[r]] = pool.mu[fl]
        ii = self.i_block[blk][:, None] + np.arange(2)
        self.P[bb[:, None], ii, :] = C0
        self.P[bb[:, None], :, ii] = C0  # advanced indices apart: the (n, 2) axes come first
        self.P[bb[:, None, None], ii[:, :, None], ii[:, None, :]] = Pblk
        self.x[bb[:, None], ii] = x0
        self.fam_blk[bb, ff] = blk
        self.blk_uid[bb, blk] = pool.f_uid[bb, ff]
        self.blk_road[bb, blk] = w

    def _updates(self, dwell: Dwell, upd_b, on_survey, own) -> None:
        """Sequential joint updates, within each problem track after track (family order); the
        tracks in ``own`` (B, F) update their block alone (``lowrank_update``'s own_only).
        Compiled (``compiled``): one ``coupled_steps.tracker_updates`` call over every problem;
        else the NumPy reference ``_updates_reference``."""
        if not self.compiled:
            self._updates_reference(dwell, upd_b, on_survey, own)
            return
        pool = self.pool
        upd = upd_b | on_survey | own
        if not upd.any():
            return
        batch = TrackerDwell(upd, on_survey, own, self.fam_blk, pool.f_sv, self.best_rep, self.reports.z, self.i_survey,
                             self.nb + 2 * self.U)
        joint_kernels.tracker_updates(JointStates(self.x, self.P), self._blocks(), self._links(), batch,
                                      dwell.sensor_state, self.frame.kernel_arrays, self.table.kernel_arrays,
                                      self.cfg.noise, dwell.sensor, thread_chunks(self.B))

    def _updates_reference(self, dwell: Dwell, upd_b, on_survey, own) -> None:
        """The NumPy reference of the compiled ``_updates``: round q takes the q-th updated track
        of every problem, its prediction in NumPy, its update one ``point_updates`` /
        ``road_pair_updates`` call (the low-rank form of ``lowrank_update``)."""
        pool = self.pool
        bb, ff = np.nonzero(upd_b | on_survey | own)
        if not bb.size:
            return
        rank = np.arange(bb.size) - np.searchsorted(bb, bb)  # position within its problem (bb sorted)
        s = dwell.sensor
        bias_idx = s * N_BIAS + np.arange(N_BIAS)
        for q in range(int(rank.max()) + 1):
            sel = rank == q
            b, f = bb[sel], ff[sel]
            y_z = self.reports.z[b, self.best_rep[b, f]]
            surv, o = on_survey[b, f], own[b, f]
            if surv.any():
                i = self.i_survey[pool.f_sv[b[surv], f[surv]]]
                self._update_point(b[surv], i, y_z[surv], bias_idx, dwell, o[surv])
            blk = self.fam_blk[b, f]
            st = ~surv & (self.blk_road[b, np.maximum(blk, 0)] == -1)
            if st.any():
                self._update_point(b[st], self.i_block[blk[st]], y_z[st], bias_idx, dwell, o[st])
            rd = ~surv & ~st
            if rd.any():
                self._update_road(b[rd], blk[rd], y_z[rd], bias_idx, dwell, o[rd])

    def _update_point(self, b, i, z, bias_idx, dwell, own_only) -> None:
        idx = np.concatenate([i[:, None] + np.arange(2), np.broadcast_to(bias_idx, (b.size, N_BIAS))], axis=1)
        x = self.x[b]
        en = x[np.arange(b.size)[:, None], idx[:, :2]]
        zp, H, Hb, Rm = predict_static(self.frame, self.cfg.noise, en, x[:, bias_idx], dwell)
        y = z - zp
        y[:, 1] = wrap_angle(y[:, 1])
        point_updates(self.x, self.P, b.astype(np.int64), idx.astype(np.int64),
                      np.ascontiguousarray(np.concatenate([H, Hb], axis=-1)), y, Rm, np.asarray(own_only, bool))

    def _update_road(self, b, blk, z, bias_idx, dwell, own_only) -> None:
        """One road track's report under each IMM model on the joint state, then the collapse
        (``road_pair_updates``): the two models' predictions first, at their blocks and the
        current biases, then one compiled call."""
        ii = self.i_block[blk][:, None] + np.arange(2)
        idx = np.concatenate([ii, np.broadcast_to(bias_idx, (b.size, N_BIAS))], axis=1).astype(np.int64)
        road = self.blk_road[b, blk]
        bias = self.x[b][:, bias_idx]
        xb, Pb = self.xj[b, blk], self.Pj[b, blk]  # (M, 2, 2), (M, 2, 2, 2)
        Hl = np.empty((b.size, 2, 3, 7))
        y = np.empty((b.size, 2, 3))
        R = np.empty((b.size, 2, 3, 3))
        for j in range(2):
            zp, H, Hb, R[:, j] = predict_road(self.table, self.cfg.noise, road, xb[:, j], bias, dwell)
            y[:, j] = z - zp
            y[:, j, 1] = wrap_angle(y[:, j, 1])
            Hl[:, j] = np.concatenate([H, Hb], axis=-1)
        xo, Po, w = np.empty_like(xb), np.empty_like(Pb), np.empty((b.size, 2))
        prior = joint_kernels.PairPrior(np.ascontiguousarray(xb), np.ascontiguousarray(Pb),
                                        np.ascontiguousarray(self.cj[b, blk]))
        road_pair_updates(self.x, self.P, b.astype(np.int64), idx, prior, joint_kernels.PairReport(Hl, y, R),
                          np.asarray(own_only, bool), joint_kernels.PairPosterior(xo, Po, w))
        self.xj[b, blk], self.Pj[b, blk], self.mu_j[b, blk] = xo, Po, w

    def _write_back(self, on_survey) -> None:
        """Every block's marginal into its track's best leaf (the tracker's next prediction and
        gate use it, and the record reads it): ``coupled_steps.blocks_write_back``, or (not
        ``compiled``) the NumPy reference below."""
        pool = self.pool
        if self.compiled:
            joint_kernels.blocks_write_back(JointStates(self.x, self.P), self._blocks(), self._links(),
                                            self._pool_rows(), self.table.kernel_arrays,
                                            SurveyLinks(on_survey, pool.f_sv, self.i_survey))
            return
        Ps, Pm = pool.Ps, pool.Pm
        bb, cc = np.nonzero(self.blk_road > -2)
        if bb.size:
            ff = self._family_of(bb, cc)
            leaf = pool.f_best[bb, ff]
            ii = self.i_block[cc][:, None] + np.arange(2)
            xb = self.x[bb[:, None], ii]
            Pb = self.P[bb[:, None, None], ii[:, :, None], ii[:, None, :]]
            rd = self.blk_road[bb, cc] >= 0
            if rd.any():
                fl = bb[rd] * Pm + leaf[rd] - Ps
                b, c = bb[rd], cc[rd]
                pool.xr[fl], pool.Pr[fl], pool.mu[fl] = self.xj[b, c], self.Pj[b, c], self.mu_j[b, c]
                pool.xc[fl], pool.Pc[fl] = xb[rd], Pb[rd]
                pool.row_c[fl] = np.concatenate(self.table.evaluate(self.blk_road[b, c], xb[rd, 0]), axis=-1)
            st = ~rd
            if st.any():
                fl = bb[st] * Ps + leaf[st]
                pool.xs[fl], pool.Pcs[fl] = xb[st], Pb[st]
        bb, ff = np.nonzero(on_survey)
        if bb.size:
            ii = self.i_survey[pool.f_sv[bb, ff]][:, None] + np.arange(2)
            fl = bb * Ps + pool.f_best[bb, ff]
            pool.xs[fl] = self.x[bb[:, None], ii]
            pool.Pcs[fl] = self.P[bb[:, None, None], ii[:, :, None], ii[:, None, :]]

    def record(self, dwell: Dwell, out: Record) -> None:
        super().record(dwell, out)
        if not self.compiled:
            self._record_reference(dwell, out)
            return
        k, N, S, s = dwell.k, self.B, self.S, dwell.sensor
        nees = np.empty(N) if self.consider else _view(out.bias_nees[k], (N,))  # consider: no NEES
        self._bias_record_call(JointStates(self.x, self.P), self.meas.bias_true[k][self.run_of, s], s,
                               BiasRecord(_view(out.bias_est[k], (N, S, N_BIAS)),
                                          _view(out.bias_sigma[k], (N, S, N_BIAS)), out.bias_P[k], nees))
        if not self.consider:
            out.n_fiducials[k] = self.n_used.reshape(self.L, self.R)

    def _record_reference(self, dwell: Dwell, out: Record) -> None:
        """The NumPy reference of the compiled bias record (``coupled_steps.joint_bias_record``)."""
        k, L, R, S = dwell.k, self.L, self.R, self.S
        Pb = np.stack([self.P[:, s * N_BIAS:(s + 1) * N_BIAS, s * N_BIAS:(s + 1) * N_BIAS] for s in range(S)], axis=1)
        out.bias_est[k] = self.x[:, :self.nb].reshape(L, R, S, N_BIAS)
        out.bias_sigma[k] = np.diagonal(Pb, axis1=-2, axis2=-1).reshape(L, R, S, N_BIAS)
        out.bias_P[k] = Pb.reshape(L, R, S, N_BIAS, N_BIAS)[:, :self.log.Rc]
        s = dwell.sensor
        bs = slice(s * N_BIAS, (s + 1) * N_BIAS)
        e = self.meas.bias_true[k][self.run_of, s] - self.x[:, bs]
        if self.consider:  # nothing estimated: the bias "estimate" is the prior (mean 0)
            return
        out.bias_nees[k] = np.einsum("ni,ni->n", e, np.linalg.solve(self.P[:, bs, bs], e[..., None])[..., 0]
                                     ).reshape(L, R)
        out.n_fiducials[k] = self.n_used.reshape(L, R)

    def seconds(self) -> dict:
        out = super().seconds()
        out["coupled_joint"] = self.t_joint
        return out
