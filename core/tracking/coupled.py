"""The coupled (augmented) estimator: the paper's "full coupled filter" (its future work), modes
``<fiducial mode>@coupled``.

Per lane and run one Gaussian state holds both sensors' five biases, every static mover's
ground position (the used ones in the surveyed modes: from the start, with the survey prior, so a
survey error is a constant of each static mover; every other: from its first report) and every
mover's (s, s_dot) on its road, with every cross-covariance kept. Every report of a fiducial or
a mover updates the whole state (EKF, sequentially target by target within a dwell; for the
linearised model that equals one stacked update). A static mover that is not one of the lane's
fiducials (every static mover in ``tracks@coupled``, those beyond
``fiducials.static_movers_used`` in the others) takes its reports in a Schmidt (own-only) update:
the optimal gain's rows of its (e, n) and zero elsewhere (the biases and movers learn nothing
from it: the mode's information set), with the Joseph form (I - K H) P (I - K H)' + K R K', the
true covariance of that gain's update; its predicted report uses the bias estimate, and its
cross-covariances with the biases carry the bias error into its (e, n) covariance. The information sets are those of the
posterior CRLB (``evaluation.pcrlb.information_set``): the movers' reports inform the biases in
every coupled mode.

Motion models are those of the decoupled modes: the biases OU (exact), static movers fixed,
movers the two-model IMM of nearly-constant-speed filters (quiet / manoeuvre PSD, the tracker's
Markov switching), with the same interaction and the same model-conditioned (s, s_dot) states
x_j, P_j as the decoupled road tracks. How the mixing treats the cross-covariances:

* The joint state's mover block is the moment-matched combination of the model-conditioned
  predictions (sum_j c_j x_j, sum_j c_j (P_j + spread)); its cross-covariances with every other
  state are carried by the joint time update, exactly, since both models share
  F = [[1, dt], [0, 1]].
* The cross-covariance of a mover with the rest is taken the same under both models (the
  mixture's: the rest's mean does not depend on the mover's model, so the mixing adds no spread
  term to it).
* A reported mover's update is done under each model j on the joint state (its block set to
  x_j, P_j, the cross-covariances shared), giving the model-conditioned posteriors of the whole
  state and the likelihoods N(y; 0, S_j); mu_j ~ c_j N(y; 0, S_j); the mover keeps its two
  model-conditioned blocks for the next interaction, and the joint state becomes the
  moment-matched mixture of the two joint posteriors (mean and full covariance, spread
  included). A mover without a report keeps its predictions, mu = c.

With no biases and the two models' PSDs equal the coupled lane is the decoupled filter (tested).

A track (a state block) starts from its target's first report: x0 = g(z, b_hat) (the report
inverted onto the terrain with the current bias estimate, onto the road for movers), with the
error x0 - x = -G (H_b b_tilde + v), G = (dz/dx)^-1 on range and azimuth, so its covariance is
G (H_b P_bb H_b' + R) G' and its cross-covariance with every other state -G H_b P_b,. (a
diffuse prior updated by that first report, to first order). Association: oracle
(with gnn / mht: ``core.tracking.coupled_tracker``).

A mover's report beyond ``LOST_GATE`` (chi-square, 3 dof, at 1 - 1e-6) of its predicted
measurement under both IMM models (the smaller distance, as the decoupled oracle's gate)
updates nothing (an outlier: the mover's models keep their predictions); the block
restarts from such a report when one of the mover's two previous reports lay beyond the gate
too, or when it had none for more than ``LOST_COAST_S`` (``gating``: the decoupled oracle's own
rule, ``CoupledEstimator._lost_again``). A track that has lost its target (on the dense grid: a
start on the wrong leg of a bend, a long MDV notch) would otherwise drag every bias and track
with it; a single outlying report (a 5-sigma azimuth error, once in 10^5 reports) no longer
restarts a healthy block, which put target-3 398 m off in one run of 100 at 1084.5 s. On the
paper scenario the reports beyond the gate come during a speed ramp or within 15 s of its end,
where the road IMM answers late (tests/tracking/test_coupled.py).

Re-processing on recognition (``CoupledEstimator.reprocess_window``, on by default; ``_reprocess``,
the Willsky-Jones idea done by re-running the filter): until the road IMM believes a speed ramp
(several updates after its start, its entry rate being what keeps the legs honest) its quiet model
explains the mover's innovations partly by the biases, which every track shares, so the joint
state's biases, and the static movers with them, are dragged along the common shift the reports
barely see, and the drag persists. So each (lane, run) keeps its joint state and reports for the
last ``reprocess_window`` dwells; where a mover's manoeuvre probability first crosses
``reprocess_threshold`` after a quiet window, the problem is rolled back to each candidate onset
(``reprocess_candidates`` of the window's every ``reprocess_stride``-th dwell: those nearest the
CUSUM estimate from the IMM's own model likelihoods) and the window's reports run again with that
mover's IMM held on the manoeuvre model from the onset to the present (``forced``: both models
start from the manoeuvre model's state, the block is its prediction); the run whose reports have
the largest likelihood, the original one among them, is kept. The result equals a filter told
the onset (tests/tracking/test_coupled_reprocess.py). The candidates run as one batch of
problems (``Reprocessing._replay``). Measured (paper file, 50 runs, seed 1):
the static movers in band at 98 % (non_surveyed@coupled) and 95 % (tracks@coupled) of the
(dwell, target) pairs, 73 % and 52 % without (docs/consistency.md).

Compiled (``CoupledEstimator.compiled``, the default): the time update, the dwell's sequential
updates and the record run in the kernels of ``core.kernels.coupled_steps``, one call each over
every (lane, run) problem (``joint_predict``, ``joint_update``, ``joint_record``); a block's start
(``_start``) stays the NumPy code below, called where ``joint_update`` stops. ``compiled =
False`` runs the NumPy implementation (``joint_update`` dense Joseph form, one NumPy call per
target and model), the reference the kernels are tested against
(tests/tracking/test_coupled_kernels.py).
"""
from __future__ import annotations

import time

import numpy as np

from core.estimation.interfaces import BiasPrediction, Dwell, Record
from core.estimation.parameters import FilterSettings
from core.estimation.results import nees2
from core.filters.kalman import wrap_angle
from core.filters.target_filter import coast_psd
from core.kernels import coupled_steps as joint_kernels
from core.kernels import steps as kernels
from core.kernels.bundles import MotionModel, RoadPrediction, RoadTracks, StaticPrediction
from core.kernels.coupled_steps import (
    BiasStep,
    JointDwell,
    JointLayout,
    JointRecord,
    JointStates,
    JointTruth,
    MoverModels,
)
from core.models.bias_dynamics import N_BIAS, ou_transition
from core.models.measurement import ground_from_measurement
from core.tracking.gating import LOST_COAST_S, LOST_GATE  # the decoupled oracle's own rule
from core.tracking.parallel import thread_chunks
from core.tracking.recording import road_states_record
from core.tracking.reprocess import Reprocessing
from core.tracking.typed_once import TypedOnce


def predict_static(frame, noise, en, bias, dwell):
    """zp (n, 3), H (n, 3, 2) w.r.t. (e, n), Hb (n, 3, 5) and R (n, 3, 3) at ground points en
    (n, 2) with the biases ``bias`` (n, 5) (``kernels.static_predict``)."""
    n = en.shape[0]
    pred = StaticPrediction(np.zeros((n, 3)), np.zeros((n, 3, 2)), np.zeros((n, 3, 3)), np.zeros((n, 3, 5)))
    kernels.static_predict(np.ascontiguousarray(en), frame.kernel_arrays, dwell.sensor_state,
                           np.ascontiguousarray(bias), np.zeros(n, bool), noise, pred)
    return pred.zp, pred.H, pred.Hb, pred.R


def predict_road(table, noise, road, xm, bias, dwell):
    """zp (n, 3), H (n, 3, 2) w.r.t. (s, s_dot), Hb (n, 3, 5) and R (n, 3, 3) of states xm (n, 2)
    on roads ``road`` (n,) (``kernels.road_predict``, no time step)."""
    n = xm.shape[0]
    pred = RoadPrediction(np.zeros((n, 1)), np.zeros((n, 1, 3)), np.zeros((n, 1, 3, 2)), np.zeros((n, 1, 3, 3)),
                          np.zeros((n, 1, 3, 5)))
    P1 = np.zeros((n, 1, 2, 2))  # the identity (unused with no time step)
    P1[:, :, 0, 0] = P1[:, :, 1, 1] = 1.0
    tracks = RoadTracks(xm[:, None].copy(), P1, np.ones((n, 1)))
    kernels.road_predict(tracks, MotionModel(np.ones((1, 1)), np.zeros(1)), 0.0, np.ascontiguousarray(road),
                         table.kernel_arrays, dwell.sensor_state, np.ascontiguousarray(bias),
                         np.zeros(n, bool), noise, pred)
    return pred.zp[:, 0], pred.H[:, 0], pred.Hb[:, 0], pred.R[:, 0]


def first_report_prior(frame, noise, R_meas, z, b_hat, P_b_rows, P_bb, dwell):
    """A new block from its first reports z (n, 3) (module docstring): the ground point en0
    (n, 2) inverted with the bias estimate b_hat (n, 5), C (n, 2, dim) = -G H_b P_b. its
    cross-covariance with every state (P_b_rows (n, 5, dim) the bias rows of the joint
    covariance) and its covariance P0 = G (H_b P_bb H_b' + R) G' (n, 2, 2)."""
    en0 = ground_from_measurement(z, b_hat, dwell.X_s, dwell.R_s, frame)
    _, H, Hb, _ = predict_static(frame, noise, en0, b_hat, dwell)
    G = np.linalg.inv(H[:, :2, :])  # (n, 2, 2)
    GHb = G @ Hb[:, :2, :]  # (n, 2, 5)
    C = -GHb @ P_b_rows
    P0 = GHb @ P_bb @ np.swapaxes(GHb, -1, -2) + G @ R_meas[:2, :2] @ np.swapaxes(G, -1, -2)
    return en0, C, P0


def onto_road(table, road, en0, C, P0):
    """A first report's prior (``first_report_prior``) moved onto roads ``road`` (n,): the arc
    length s0 (n,) of the Mahalanobis-nearest sample, the cross-covariance of s (n, dim) and its
    variance (n,), along the road's tangent there."""
    s0 = table.project(road, en0, P0)
    tan = table.evaluate(road, s0)[4]  # (n, 2)
    return s0, np.einsum("na,nad->nd", tan, C), np.einsum("na,nab,nb->n", tan, P0, tan)


def joint_update(x, P, y, H, R, mask=None, gain_rows=None):
    """EKF update of joint states x (N, n), P (N, n, n) with innovations y (N, m), Jacobians H
    (N, m, n), noise R (m, m); only where mask (N,) (all when None). In place. Returns the
    log-likelihood ln N(y; 0, S) (N,).

    gain_rows (a slice of the states): a Schmidt update, the optimal gain's rows there and zero
    elsewhere (no other state's mean moves); the Joseph form below is the true covariance of the
    update with that gain."""
    Ht = np.swapaxes(H, -1, -2)
    PHt = P @ Ht
    S = H @ PHt + R
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)  # (N, n, m)
    if gain_rows is not None:
        keep = np.zeros(P.shape[-1], bool)
        keep[gain_rows] = True
        K = np.where(keep[None, :, None], K, 0.0)
    A = np.eye(P.shape[-1]) - K @ H
    P_new = A @ P @ np.swapaxes(A, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)  # Joseph form
    P_new = 0.5 * (P_new + np.swapaxes(P_new, -1, -2))
    x_new = x + np.einsum("nij,nj->ni", K, y)
    _, logdet = np.linalg.slogdet(S)
    ll = -0.5 * (np.einsum("ni,ni->n", y, np.linalg.solve(S, y[..., None])[..., 0]) + logdet
                 + y.shape[-1] * np.log(2.0 * np.pi))
    if mask is None:
        x[...], P[...] = x_new, P_new
    else:
        x[...] = np.where(mask[:, None], x_new, x)
        P[...] = np.where(mask[:, None, None], P_new, P)
    return ll


def _view(a: np.ndarray, shape) -> np.ndarray:
    """a viewed with shape (an error where that would need a copy: the kernels write through it)."""
    v = a.view()
    v.shape = shape
    return v


class CoupledEstimator(Reprocessing):
    """The coupled estimator for the ``@coupled`` lanes with the truth labels (association
    ``oracle``; with the tracker's associations: ``coupled_tracker.CoupledTracker``): both an
    ``Association`` and a ``BiasEstimator`` of the dwell loop (the biases are part of its joint
    state)."""

    compiled = True
    """Run the compiled kernels (``core.kernels.coupled_steps``); False: the NumPy reference."""

    reprocess_window = None
    """Re-processing on recognition (``_reprocess``; 0: off): the dwells kept to roll back; None: the
    scenario's ``tracker.coupled_reprocess_dwells`` (12 by default: 18 s on the paper file, where
    the road IMM recognises a ramp 6-16 dwells after its start)."""
    reprocess_stride = 2
    """The onsets tried: every ``reprocess_stride``-th dwell of the window, from its first (1 and 3
    gave the same in-band shares to 1 point, 50 runs, seed 1; 2 costs about half of 1)."""
    reprocess_candidates = 3
    """The onsets tried per re-processing: those of the window's onset grid nearest the CUSUM
    estimate (``Reprocessing._candidate_onsets``); the grid's size (6 at 12 dwells) tries them all."""
    reprocess_threshold = 0.5
    """A mover's manoeuvre probability that, first crossed after ``reprocess_window`` dwells
    below it, triggers the re-processing."""

    def __init__(self, world, meas, scn, settings: FilterSettings, modes, covariance_runs: int = 1):
        if any(not m.coupled for m in modes):
            raise ValueError("CoupledEstimator runs @coupled modes only")
        self.world, self.meas, self.frame = world, meas, world.frame
        self.table, self.motion, self.R_meas = settings.road_table, settings.motion, settings.meas_cov
        self.Pi, self.q = self.motion.Pi, self.motion.q
        self.coast = settings.coast  # the coasting noise's (rate, a, ramp, after) (``target_filter.coast_psd``)
        self.noise = settings.noise  # the map's share of R (never inflated: no problem is flagged bias_comp)
        self.sigma_b, self.tau_b = settings.bias_sigma, settings.bias_tau_s
        if self.reprocess_window is None:
            self.reprocess_window = scn.tracker.coupled_reprocess_dwells
        self.initial_speed_sigma_mps = settings.initial_speed_sigma_mps
        L, R, S, T = len(modes), meas.n_runs, world.n_sensors, world.n_targets
        si, mi = world.static_index, world.mover_index
        U = min(scn.fiducials.static_movers_used, si.size)
        self.L, self.R, self.S, self.T, self.U, self.Tm = L, R, S, T, U, mi.size
        self.Rc = min(covariance_runs, R)
        self.N = L * R
        self.lane_of = np.repeat(np.arange(L), R)
        self.run_of = np.tile(np.arange(R), L)
        self.uses_static = np.array([bool(m.fiducials & {"surveyed", "non_surveyed"}) for m in modes])[self.lane_of]
        self.surveyed = np.array(["surveyed" in m.fiducials for m in modes])[self.lane_of]
        # layout of the joint state: biases, static movers (every one), movers (Tm)
        self.nb = N_BIAS * S
        self.i_static = self.nb + 2 * np.arange(si.size)
        self.i_mover = self.nb + 2 * si.size + 2 * np.arange(self.Tm)
        n = self.nb + 2 * si.size + 2 * self.Tm
        self.x = np.zeros((self.N, n))
        self.P = np.tile(np.eye(n), (self.N, 1, 1))
        self.P[:, :self.nb, :self.nb] = np.diag(np.tile(self.sigma_b**2, S))
        self.started = np.zeros((self.N, T), bool)  # the target's block is in the joint state
        self.mu = np.full((self.N, self.Tm, 2), 0.5)
        self.xj = np.zeros((self.N, self.Tm, 2, 2))  # each mover's model-conditioned state (s, s_dot)
        self.Pj = np.tile(np.eye(2), (self.N, self.Tm, 2, 1, 1))
        if U:  # surveyed static movers: in the state from the start, with the survey prior
            sv = np.flatnonzero(self.surveyed)
            survey = meas.survey_en_m[:, si[:U]]  # (R, U, 2)
            for u in range(U):
                i = self.i_static[u]
                self.x[sv, i:i + 2] = survey[self.run_of[sv], u]
                self.P[sv, i:i + 2, i:i + 2] = settings.survey_cov_m2
            self.started[np.ix_(sv, si[:U])] = True
        self.valid = np.zeros((self.N, T), bool)
        # (N, T) the target's reports update its block alone (a Schmidt update): the static
        # movers that are not the lane's fiducials (every one in tracks@coupled)
        self.own_only = np.zeros((self.N, T), bool)
        self.own_only[:, si] = True
        self.own_only[:, si[:U]] = ~self.uses_static[:, None]
        self.in_joint = ~self.own_only  # the target's reports update the whole joint state
        self.t_target = 0.0
        self.restarts = 0  # mover blocks started again after a report outside LOST_GATE
        self.outliers = 0  # mover reports beyond LOST_GATE that updated nothing
        self.out1 = np.zeros((self.N, self.Tm), bool)  # the mover's last report lay beyond LOST_GATE
        self.out2 = np.zeros((self.N, self.Tm), bool)  # ... the one before
        self.t_report = np.zeros((self.N, self.Tm))  # the time of the mover's last report
        self.c = np.zeros((self.N, self.Tm, 2))
        # the kernels' layout (``coupled_steps.JointLayout``): each target's block and mover index
        self.k_block = np.full(T, -1, np.int64)
        self.k_block[si] = self.i_static
        self.k_block[mi] = self.i_mover
        self.k_mover = np.full(T, -1, np.int64)
        self.k_mover[mi] = np.arange(self.Tm)
        self.mi, self.is_static = mi, world.is_static
        self._ou_steps: dict = {}  # dt -> the biases' OU step (``BiasStep``)
        self.ground, self.roads = self.frame.kernel_arrays, self.table.kernel_arrays
        # the dwell update's per-problem arrays, reused dwell after dwell (``_update_compiled``)
        self.n_used = np.zeros(self.N, np.int64)
        self._resume, self._stop = np.zeros(self.N, np.int64), np.empty(self.N, np.int64)
        self._chunks = thread_chunks(self.N)  # the threads of the calling thread, which runs the loop
        self._rec_views = None  # (out, its arrays viewed per problem, ``_record_compiled``)
        # the per-dwell compiled calls, typed at their first call only (``typed_once``: every
        # argument is one of the arrays above, the world's or the record's, or made the same way
        # at every dwell)
        self._joint_predict = TypedOnce(joint_kernels.joint_predict)
        self._joint_update = TypedOnce(joint_kernels.joint_update)
        self._joint_record = TypedOnce(joint_kernels.joint_record)
        self.forced = np.zeros((self.N, self.Tm), bool)  # the mover's IMM held on the manoeuvre model
        self.waiting = None  # (N,) bool or None: problems the compiled update skips (``_replay``)
        self.loglik = np.zeros(self.N)  # the dwell's log-likelihood of the reports that update the joint state
        self._history: list = []  # the last reprocess_window dwells (``_reprocess``)
        self.k_high = np.full((self.N, self.Tm), -10**9)  # the last dwell the manoeuvre probability was high
        self.reprocessed = []  # (k, mover, rows, onset dwells) of every re-processing

    # -- helpers

    def _block(self, t: int) -> int:
        if self.world.is_static[t]:
            return int(self.i_static[int(np.searchsorted(self.world.static_index, t))])
        return int(self.i_mover[int(np.searchsorted(self.world.mover_index, t))])

    def _bias(self, s: int) -> slice:
        return slice(s * N_BIAS, (s + 1) * N_BIAS)

    def _models(self) -> MoverModels:
        return MoverModels(self.xj, self.Pj, self.mu, self.c)

    def _layout(self) -> JointLayout:
        return JointLayout(self.k_block, self.k_mover, self.own_only, self.started, self.valid)

    # -- the time update of the whole joint state (called by CoupledBias.predict)
    def time_update(self, dwell: Dwell) -> BiasPrediction:
        t0 = time.perf_counter()
        self._time_step(dwell)
        self.t_target += time.perf_counter() - t0
        s = dwell.sensor
        x_s = self.x[:, self._bias(s)].reshape(self.L, self.R, N_BIAS)
        P_s = self.P[:, self._bias(s), self._bias(s)].reshape(self.L, self.R, N_BIAS, N_BIAS)
        return BiasPrediction(x_s, P_s, x_s, np.ones(self.L, bool))

    def _time_step(self, dwell: Dwell) -> None:
        dt = dwell.dt_s
        if self.reprocess_window:
            self._remember(dwell)
        if self.compiled:
            step = self._ou_steps.get(dt)
            if step is None:  # a few distinct steps between dwells: each computed once
                step = self._ou_steps[dt] = BiasStep(*ou_transition(dt, self.tau_b, self.sigma_b), self.S)
            held = self.forced.any()
            if held:  # held on the manoeuvre model (``_imm_predict``): both models start from it
                self.mu[self.forced] = (0.0, 1.0)
            q_gap = self._coast_psd(dwell)
            motion = self.motion._replace(q_gap=q_gap.ravel()) if q_gap.any() else self.motion
            self._joint_predict(JointStates(self.x, self.P), self._models(), step, self.i_mover,
                                np.ascontiguousarray(self.started[:, self.mi]), motion, float(dt))
            # (C order: one type whatever the problems' count, a re-processing's few included)
            if held:  # ... and the joint block is its prediction
                self.c[self.forced] = (0.0, 1.0)
                p, m = np.nonzero(self.forced & self.started[:, self.mi])
                i = self.i_mover[m]
                for a in range(2):
                    self.x[p, i + a] = self.xj[p, m, 1, a]
                    for b in range(2):
                        self.P[p, i + a, i + b] = self.Pj[p, m, 1, a, b]
        else:
            self._time_update_numpy(dt, *ou_transition(dt, self.tau_b, self.sigma_b), self._coast_psd(dwell))

    def _coast_psd(self, dwell: Dwell) -> np.ndarray:
        """(N, Tm) each mover's coasting PSD for this step, from the time of its last report
        (``target_filter.coast_psd``: 0 unless the step starts after that report)."""
        return coast_psd(self.t_report, dwell.t_s - dwell.dt_s, dwell.t_s, *self.coast)

    def _time_update_numpy(self, dt, F_b, Q_b, q_gap) -> None:
        """The NumPy reference of ``coupled_steps.joint_predict`` (q_gap (N, Tm): the movers'
        coasting PSDs of the step)."""
        F = np.ones(self.x.shape[1])
        F[:self.nb] = np.tile(F_b, self.S)
        self.x[:, :self.nb] *= F[:self.nb]
        P = self.P * F[None, :, None] * F[None, None, :]
        P[:, np.arange(self.nb), np.arange(self.nb)] += np.tile(Q_b, self.S)
        # movers: s <- s + dt s_dot (the process noise per model comes with the update)
        for i in self.i_mover:
            self.x[:, i] += dt * self.x[:, i + 1]
            P[:, i, :] += dt * P[:, i + 1, :]
            P[:, :, i] += dt * P[:, :, i + 1]
        self.P = P
        self._imm_predict(dt, q_gap)

    def _imm_predict(self, dt: float, q_gap: np.ndarray) -> None:
        """Each mover's IMM interaction and model-conditioned prediction (local (s, s_dot) blocks);
        the joint state's mover block becomes their moment-matched combination (module docstring).
        The cross-covariances were carried by the joint time update (F shared by both models)."""
        Pi, mu = self.Pi, self.mu
        if self.forced.any():  # held on the manoeuvre model: both models start from it, the block is its prediction
            mu = np.where(self.forced[..., None], np.array([0.0, 1.0]), mu)
        c = np.einsum("ij,...i->...j", Pi, mu)  # (N, Tm, 2)
        w = Pi[None, None] * mu[..., :, None] / np.maximum(c, 1e-300)[..., None, :]  # w_ij (N, Tm, 2, 2)
        if self.forced.any():
            c = np.where(self.forced[..., None], np.array([0.0, 1.0]), c)
        self.c = c
        x0 = np.einsum("...ij,...ia->...ja", w, self.xj)
        d = self.xj[..., :, None, :] - x0[..., None, :, :]  # (N, Tm, i, j, 2)
        P0 = np.einsum("...ij,...iab->...jab", w, self.Pj) + np.einsum("...ij,...ija,...ijb->...jab", w, d, d)
        F = np.array([[1.0, dt], [0.0, 1.0]])
        self.xj = np.einsum("ab,...b->...a", F, x0)
        Q_unit = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])  # white acceleration of unit PSD
        self.Pj = F @ P0 @ F.T + self.q[:, None, None] * Q_unit
        if q_gap.any():  # coasting movers: the same white acceleration on top of both models' own
            self.Pj = self.Pj + q_gap[..., None, None, None] * Q_unit
        xbar = np.einsum("...j,...ja->...a", c, self.xj)
        dd = self.xj - xbar[..., None, :]
        Pbar = np.einsum("...j,...jab->...ab", c, self.Pj + dd[..., :, None] * dd[..., None, :])
        started = self.started[:, self.world.mover_index]  # (N, Tm)
        for m, i in enumerate(self.i_mover):
            r = np.flatnonzero(started[:, m])
            self.x[r, i:i + 2] = xbar[r, m]
            self.P[r, i:i + 2, i:i + 2] = Pbar[r, m]

    # -- the Association protocol
    def predict(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """Nothing left: the joint state's time update is the bias estimator's (``CoupledBias``)."""

    def associate(self, dwell: Dwell, bias: BiasPrediction) -> None:
        k = dwell.k
        self.z = self.meas.z_biased[k][self.run_of]  # (N, T, 3)
        self.has = self.meas.detected[k][self.run_of]  # (N, T)

    def update(self, dwell: Dwell, bias: BiasPrediction) -> None:
        t0 = time.perf_counter()
        self.loglik[:] = 0.0
        if self.compiled:
            self._update_compiled(dwell)
        else:
            self._update_numpy(dwell)
        self.valid |= self.has & self.started
        if self.reprocess_window:
            self._history[-1].update(z=self.z, has=self.has, loglik=self.loglik.copy())
            self._reprocess(dwell)
        self.t_target += time.perf_counter() - t0

    def _update_compiled(self, dwell: Dwell) -> None:
        """``coupled_steps.joint_update`` over every problem; where it stops a problem (a target
        whose block must start, or a lost mover), the block starts here (``_start``) and the
        kernel resumes after it."""
        s, T = dwell.sensor, self.T
        self.n_used[:] = 0
        self._resume[:] = 0
        if self.waiting is not None:  # a re-processing's candidates before their onset: skipped (T)
            self._resume[self.waiting] = T
        rep = JointDwell(self.z, self.has, self._resume, self._stop, self.n_used, self.loglik)
        states = JointStates(self.x, self.P)
        mi = self.mi
        reported = self.has[:, mi] & self.started[:, mi]  # the movers' reports the kernel will gate
        beyond = np.zeros_like(reported)
        while True:  # a few rounds: one per start (each target's first report, a rare restart)
            self._joint_update(states, self._models(), self._layout(), rep, dwell.sensor_state,
                               self.ground, self.roads, self.R_meas, s, LOST_GATE, self._chunks)
            stopped = rep.stop < T
            if not stopped.any():
                break
            for t in np.unique(rep.stop[stopped]):
                rows = stopped & (rep.stop == t)
                lost = rows & self.started[:, t]  # started already: a mover beyond the gate
                if lost.any():
                    m = int(np.searchsorted(mi, t))
                    r = np.flatnonzero(lost)
                    beyond[r, m] = True
                    again = self._lost_again(m, r, np.ones(r.size, bool), dwell.t_s)
                    skip = r[~again]  # an outlier: no update, the models keep their predictions
                    self.mu[skip, m] = self.c[skip, m]
                    self.outliers += skip.size
                    rows = rows.copy()
                    rows[skip] = False
                    self.restarts += int(again.sum())
                if rows.any():
                    self._start(int(t), s, rows, dwell)
            rep.resume[:] = np.where(stopped, rep.stop + 1, T)
        within = reported & ~beyond  # the reports within the gate: the history moves on
        if within.any():
            np.copyto(self.out2, self.out1, where=within)
            np.copyto(self.out1, False, where=within)
            np.copyto(self.t_report, dwell.t_s, where=within)

    def _update_numpy(self, dwell: Dwell) -> None:
        """The NumPy reference of ``_update_compiled``."""
        s = dwell.sensor
        self.n_used = np.zeros(self.N, np.int64)
        for t in range(self.T):  # a few targets: sequential updates of the joint state
            upd = self.has[:, t] & self.started[:, t]
            if self.world.is_static[t]:
                self._update_static(t, s, upd, dwell)
            else:
                self._update_mover(t, s, upd, dwell)
            self.n_used += upd & ~self.own_only[:, t]
            new = self.has[:, t] & ~self.started[:, t]
            if new.any():
                self._start(t, s, new, dwell)

    def _H_full(self, t, s, H, Hb, n_rows):
        Hf = np.zeros((n_rows, 3, self.x.shape[1]))
        i = self._block(t)
        Hf[:, :, i:i + 2] = H
        Hf[:, :, self._bias(s)] = Hb
        return Hf

    def _update_static(self, t, s, upd, dwell):
        r = np.flatnonzero(upd)
        if not r.size:
            return
        i = self._block(t)
        zp, H, Hb, _ = predict_static(self.frame, self.noise, self.x[r, i:i + 2], self.x[r, self._bias(s)], dwell)
        y = self.z[r, t] - zp
        y[:, 1] = wrap_angle(y[:, 1])
        x, P = self.x[r], self.P[r]
        Hf = self._H_full(t, s, H, Hb, r.size)
        own = self.own_only[r, t]
        ll = joint_update(x, P, y, Hf, self.R_meas, mask=~own)
        self.loglik[r] += np.where(own, 0.0, ll)
        if own.any():  # the Schmidt update: the gain's rows of the block alone
            joint_update(x, P, y, Hf, self.R_meas, mask=own, gain_rows=slice(i, i + 2))
        self.x[r], self.P[r] = x, P

    def _update_mover(self, t, s, upd, dwell):
        """One mover's report under each IMM model on the joint state, then the collapse
        (module docstring)."""
        m = int(np.searchsorted(self.world.mover_index, t))
        i = self._block(t)
        c = self.c[:, m]  # (N, 2)
        quiet = ~upd
        if quiet.any():  # no report: the models keep their predictions, mu = c
            self.mu[quiet, m] = c[quiet]
        r = np.flatnonzero(upd)
        if not r.size:
            return
        out = self._outside_gate(m, i, t, s, r, dwell)
        again = self._lost_again(m, r, out, dwell.t_s)
        skip = out & ~again
        if skip.any():  # an outlier: no update, the models keep their predictions
            self.mu[r[skip], m] = c[r[skip]]
            self.outliers += int(skip.sum())
            r, out = r[~skip], out[~skip]
            if not r.size:
                return
        lost = r[out]
        if lost.size:  # the track has lost its target: start it again, the biases untouched
            rows = np.zeros(self.N, bool)
            rows[lost] = True
            self._start(t, s, rows, dwell)
            self.restarts += lost.size
            r = np.setdiff1d(r, lost)
            if not r.size:
                return
        xs, Ps, lls = [], [], []
        for j in range(2):
            x, P = self.x[r].copy(), self.P[r].copy()
            # the model-conditioned block; its cross-covariances are the joint's, shared by both models
            P[:, i:i + 2, i:i + 2] = self.Pj[r, m, j]
            x[:, i:i + 2] = self.xj[r, m, j]
            zp, H, Hb, _ = predict_road(self.table, self.noise, np.full(r.size, m), x[:, i:i + 2], x[:, self._bias(s)],
                                        dwell)
            y = self.z[r, t] - zp
            y[:, 1] = wrap_angle(y[:, 1])
            lls.append(joint_update(x, P, y, self._H_full(t, s, H, Hb, r.size), self.R_meas))
            self.xj[r, m, j] = x[:, i:i + 2]
            self.Pj[r, m, j] = P[:, i:i + 2, i:i + 2]
            xs.append(x)
            Ps.append(P)
        lw = np.log(np.maximum(c[r], 1e-300)) + np.stack(lls, axis=-1)
        lw_max = lw.max(axis=-1, keepdims=True)
        self.loglik[r] += lw_max[:, 0] + np.log(np.exp(lw - lw_max).sum(axis=-1))  # ln sum_j c_j N(y; 0, S_j)
        w = np.exp(lw - lw_max)
        w /= w.sum(axis=-1, keepdims=True)
        x = w[:, 0, None] * xs[0] + w[:, 1, None] * xs[1]
        P = sum(w[:, j, None, None] * (Ps[j] + (xs[j] - x)[:, :, None] * (xs[j] - x)[:, None, :]) for j in range(2))
        self.x[r], self.P[r] = x, 0.5 * (P + np.swapaxes(P, -1, -2))
        self.mu[r, m] = w

    def _lost_again(self, m: int, r: np.ndarray, out: np.ndarray, t_s: float) -> np.ndarray:
        """(len(r),) bool: which of mover m's reports in rows r, ``out`` beyond ``LOST_GATE``,
        restart its block: one of its two previous reports was beyond the gate too, or it had
        none for more than ``LOST_COAST_S`` (the decoupled oracle's rule, ``gating``); the
        others update nothing (an outlier). Keeps the rows' history."""
        again = out & (self.out1[r, m] | self.out2[r, m] | (t_s - self.t_report[r, m] > LOST_COAST_S))
        self.out2[r, m] = self.out1[r, m] & ~again
        self.out1[r, m] = out & ~again
        self.t_report[r, m] = t_s
        return again

    def _outside_gate(self, m, i, t, s, r, dwell) -> np.ndarray:
        """(len(r),) bool: the report of mover m lies outside ``LOST_GATE`` of its predicted
        measurement under both IMM models (S = H P H' + R over the whole joint state, the block
        at each model's own x_j, P_j, the cross-covariances shared): the smaller distance, as
        the decoupled oracle's gate (``gating.road_outside_gate``; a model whose S is not positive
        definite is skipped, a report with none is not outside).

        A consistent filter puts a report there once in 10^6; a track that has lost its target
        (on the dense grid: a start on the wrong leg, a long MDV notch) puts every report there,
        and updating the joint state with them would drag every bias and track with it. Under
        the moment-matched block alone (before) a speed change that only the manoeuvre model
        explains put its first reports beyond the gate, and the restart that followed, from one
        report, could land on the wrong leg of a bend (dense grid: mover-026 at 781.5 s, -240 m)."""
        d2 = np.full(r.size, np.inf)
        for j in range(2):
            x, P = self.x[r].copy(), self.P[r].copy()
            x[:, i:i + 2], P[:, i:i + 2, i:i + 2] = self.xj[r, m, j], self.Pj[r, m, j]
            zp, H, Hb, _ = predict_road(self.table, self.noise, np.full(r.size, m), x[:, i:i + 2],
                                        x[:, self._bias(s)], dwell)
            y = self.z[r, t] - zp
            y[:, 1] = wrap_angle(y[:, 1])
            Hf = self._H_full(t, s, H, Hb, r.size)
            S = Hf @ P @ np.swapaxes(Hf, -1, -2) + self.R_meas
            S = 0.5 * (S + np.swapaxes(S, -1, -2))
            pd = np.all(np.linalg.eigvalsh(S) > 0.0, axis=-1)
            S = np.where(pd[:, None, None], S, np.eye(3))
            dj = np.einsum("ni,ni->n", y, np.linalg.solve(S, y[..., None])[..., 0])
            d2 = np.minimum(d2, np.where(pd, dj, np.inf))
        return (d2 > LOST_GATE) & np.isfinite(d2)

    def _start(self, t, s, rows, dwell):
        """A target's block enters the joint state from its first report (module docstring)."""
        r = np.flatnonzero(rows)
        bs = self._bias(s)
        en0, C, P0 = first_report_prior(self.frame, self.noise, self.R_meas, self.z[r, t], self.x[r, bs],
                                        self.P[r, bs, :], self.P[r, bs, bs], dwell)
        i = self._block(t)
        if self.world.is_static[t]:
            x0, C0, Pblk = en0, C, P0
        else:
            m = int(np.searchsorted(self.world.mover_index, t))
            s0, c_s, var_s = onto_road(self.table, np.full(r.size, m), en0, C, P0)
            x0 = np.stack([s0, np.zeros_like(s0)], axis=-1)
            C0 = np.zeros_like(C)
            C0[:, 0] = c_s
            Pblk = np.zeros((r.size, 2, 2))
            Pblk[:, 0, 0] = var_s
            Pblk[:, 1, 1] = self.initial_speed_sigma_mps**2
            self.mu[r, m] = 0.5
            self.k_high[r, m] = dwell.k  # no re-processing within the window of a block's start
            self.t_report[r, m] = dwell.t_s
            self.out1[r, m] = self.out2[r, m] = False
            self.xj[r, m] = x0[:, None]
            self.Pj[r, m] = Pblk[:, None]
        P = self.P[r]
        P[:, i:i + 2, :] = C0
        P[:, :, i:i + 2] = np.swapaxes(C0, -1, -2)
        P[:, i:i + 2, i:i + 2] = Pblk
        self.P[r] = P
        self.x[r, i:i + 2] = x0
        self.started[r, t] = True

    def fiducials(self, dwell: Dwell):
        return None  # the joint update used every report

    def record(self, dwell: Dwell, out: Record) -> None:
        if self.compiled:
            self._record_compiled(dwell, out)
        else:
            self._record_numpy(dwell, out)

    def _record_compiled(self, dwell: Dwell, out: Record) -> None:
        """``coupled_steps.joint_record`` straight into the dwell's rows of ``out``."""
        k, L, R, T, S, N = dwell.k, self.L, self.R, self.T, self.S, self.N
        s = dwell.sensor
        if self._rec_views is None or self._rec_views[0] is not out:  # out's arrays per problem, viewed once
            K = out.track_en.shape[0]
            self._rec_views = (out, JointRecord(
                _view(out.track_en, (K, N, T, 2)), out.track_P_en, _view(out.track_ven, (K, N, T, 2)),
                out.manoeuvre_prob, _view(out.track_nees, (K, N, T)), _view(out.track_nees_position, (K, N, T)),
                _view(out.bias_est, (K, N, S, N_BIAS)), _view(out.bias_sigma, (K, N, S, N_BIAS)), out.bias_P,
                _view(out.bias_nees, (K, N))))
        rec = JointRecord(*(a[k] for a in self._rec_views[1]))
        truth = JointTruth(self.world.truth_en_m[k], self.world.truth_road_state[k],
                           self.meas.bias_true[k][self.run_of, s])
        self._joint_record(JointStates(self.x, self.P), self._models(), self._layout(), truth, self.roads, s, rec)
        out.track_valid[k] = self.valid.reshape(L, R, T)
        out.n_fiducials[k] = self.n_used.reshape(L, R)

    def _record_numpy(self, dwell: Dwell, out: Record) -> None:
        """The NumPy reference of ``_record_compiled``."""
        k, Rc, L, R = dwell.k, self.Rc, self.L, self.R
        w = self.world
        si, mi = w.static_index, w.mover_index
        en = np.full((self.N, self.T, 2), np.nan)
        Pen = np.full((self.N, self.T, 2, 2), np.nan)
        nees = np.full((self.N, self.T), np.nan)
        nees_pos = np.full((self.N, self.T), np.nan)
        for t in si:  # a few static movers: their joint blocks
            i = self._block(t)
            x, P = self.x[:, i:i + 2], self.P[:, i:i + 2, i:i + 2]
            en[:, t], Pen[:, t] = x, P
            nees[:, t] = nees_pos[:, t] = nees2(x - w.truth_en_m[k, t], P)
        if mi.size:
            xm = self.x[:, self.i_mover[:, None] + np.arange(2)]  # (N, Tm, 2)
            Pm = self.P[:, self.i_mover[:, None, None] + np.arange(2)[:, None], self.i_mover[:, None, None]
                        + np.arange(2)[None, :]]  # (N, Tm, 2, 2)
            row = np.concatenate(self.table.evaluate(np.broadcast_to(np.arange(self.Tm), (self.N, self.Tm)),
                                                     xm[..., 0]), axis=-1)
            road = road_states_record(row, xm, Pm, w.truth_road_state[k])
            en[:, mi], Pen[:, mi] = road.en, road.P_en
            out.track_ven[k][:, :, mi] = road.ven.reshape(L, R, self.Tm, 2)
            out.manoeuvre_prob[k][:, :, mi] = self.mu[:, :, 1].reshape(L, R, self.Tm)[:, :Rc]
            nees[:, mi], nees_pos[:, mi] = road.nees, road.nees_position
        valid = self.valid
        nees[~valid] = nees_pos[~valid] = np.nan
        out.track_en[k] = en.reshape(L, R, self.T, 2)
        out.track_P_en[k] = Pen.reshape(L, R, self.T, 2, 2)[:, :Rc]
        out.track_valid[k] = valid.reshape(L, R, self.T)
        out.track_nees[k] = nees.reshape(L, R, self.T)
        out.track_nees_position[k] = nees_pos.reshape(L, R, self.T)
        # the biases, from the joint state
        b = self.x[:, :self.nb].reshape(L, R, self.S, N_BIAS)
        Pb = np.stack([self.P[:, self._bias(s), self._bias(s)] for s in range(self.S)], axis=1)  # (N, S, 5, 5)
        out.bias_est[k] = b
        out.bias_sigma[k] = np.diagonal(Pb, axis1=-2, axis2=-1).reshape(L, R, self.S, N_BIAS)
        out.bias_P[k] = Pb.reshape(L, R, self.S, N_BIAS, N_BIAS)[:, :Rc]
        s = dwell.sensor
        e = self.meas.bias_true[k][self.run_of, s] - self.x[:, self._bias(s)]
        Pss = self.P[:, self._bias(s), self._bias(s)]
        out.bias_nees[k] = np.einsum("ni,ni->n", e, np.linalg.solve(Pss, e[..., None])[..., 0]).reshape(L, R)
        out.n_fiducials[k] = self.n_used.reshape(L, R)

    def seconds(self) -> dict:
        return {"target_steps": self.t_target}

    def result(self):
        return None


class CoupledBias:
    """The loop's ``BiasEstimator`` for the coupled lanes: the time update of the joint state
    (its bias, static and mover blocks) and the record of the biases are the estimator's; the
    compound update is the joint update the association already made."""

    def __init__(self, coupled: CoupledEstimator):
        self.coupled = coupled

    def predict(self, dwell: Dwell) -> BiasPrediction:
        return self.coupled.time_update(dwell)

    def update(self, dwell, prediction, fiducials, out) -> None:
        return None

    def record(self, k: int, out: Record) -> None:
        return None  # written with the tracks in CoupledEstimator.record
