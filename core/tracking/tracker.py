"""Measurement-driven tracking: GNN and a track-oriented MHT that pick their own fiducials.

The oracle association (``core.tracking.oracle``) gives track j the reports of target j. Here the tracker
sees the dwell's reports unlabelled (``Measurements.dwell_reports``) and decides which report
belongs to which track, which tracks are static movers and which are sure enough to be
fiducials (paper Sec. 4, Fig. 3). The filters, the bias-aware measurement prediction and the
compound bias update are the oracle's compiled steps; what changes is that tracks live in a
pool of slots per (mode, run), each with its own road (``core.tracking.pool.TrackPool``).

``MeasurementTracker`` is the association strategy the dwell loop (``core.estimation.loop``)
calls; its phases are functions in their own modules: gating (``gating``), hypotheses
(``hypotheses``: GNN assignment, MHT branching and global hypotheses), filter updates
(``pool``), track management (``track_management.manage``), initiation (``initiation``),
fiducial selection (``fiducials``, run as one compiled call per dwell by ``fiducial_phase``) and the
track-to-truth record (``truth``).

Per dwell k of sensor s, for every mode and run at once (B = L x R problems):

1. **Prediction.** OU time update of sensor s's bias; IMM time update of every road slot and
   the bias-aware predicted measurement, gradient and R of every slot (kernels).
2. **Gating.** For every (slot, report) pair, the innovation y and
   S = H P H' + R + H_b P_b H_b', H_b = dz/db of the slot's prediction and P_b the lane's
   predicted bias covariance: the exact first-order share of the bias uncertainty (the
   "bias-aware" innovation covariance). A pair is in the gate when y' S^-1 y <=
   chi2_3(``gate_probability``) (the smallest over the IMM models); its log-likelihood is
   ln sum_m c_m N(y; 0, S_m).
3. **Scores** (log-likelihood ratios against "all reports false", Blackman & Popoli 6.2):
   a new track starts at ln(Pd beta_NT / beta_FA); a hit adds ln Pd + ln N(y; 0, S) -
   ln beta_FA, a miss ln(1 - Pd). beta_FA is the false-report density in measurement space,
   lambda r / (2 (v_max - MDV)) per m rad (m/s) for lambda false reports per m^2 of ground
   at slant range r (dA = r dr dtheta), from ``detection.false_alarm_density_per_km2``
   (floored at 1e-4 per km^2: a tracker never assumes a clean scene); beta_NT the same with
   ``tracker.new_target_density_per_km2``.
4. **Association.**
   * ``gnn``: every track keeps one hypothesis. The maximum-score assignment of reports to
     tracks (each report to at most one track, a track may take none: costs are the negative
     score increments; ``hypotheses.gnn_assign``, the Hungarian method of
     ``assignment.assign_one`` per problem, checked against scipy's ``linear_sum_assignment``).
   * ``mht``: a track is a tree of hypotheses (leaves in slots, one family per track). Each
     leaf branches into "missed" and one child per report in its gate; children of one
     family that reach the same hypothesis (same road, same reports over the N-scan window)
     are merged to the best-scoring.
     Families that share a report anywhere in the N-scan window form a cluster. A global
     hypothesis of a cluster gives each family one leaf or none, no report used twice in the
     window; its score is the sum of its leaves' scores (none scores 0: the track is false).
     The ``mht_hypotheses`` best global hypotheses of a cluster come from an exact branch and
     bound over the joint choices when there are at most ``MAX_ENUMERATED`` of them, else from
     Murty's k-best assignment on this dwell's reports (rows = families, columns = the
     cluster's reports plus one "no report" column per family, costs = minus the best leaf
     score), whose best hypothesis then has its conflicts on earlier reports repaired in score
     order (the lower-scoring family takes its best compatible leaf, or none). Leaves not in a
     global hypothesis within ``mht_prune_log_ratio`` of the best are pruned, except each
     family's best leaf; at most ``mht_max_leaves`` leaves per family are kept. N-scan
     pruning: a family's leaves must agree with its leaf in the best global hypothesis on the
     report of ``mht_n_scan - 1`` dwells ago.
5. **Filter update** of every slot with its report (Joseph form; IMM probabilities).
6. **Track management** (``track_management``): a family is confirmed after
   ``confirm_m`` hits in its first ``confirm_n`` dwells and deleted after ``delete_misses``
   misses in a row; a hit is a report on its leaf in the best global hypothesis.
7. **Initiation.** A report that no kept branch took starts a tentative family (a report some
   branch holds would start a duplicate of that track). It is located on the ground
   (bias-corrected with the lane's estimate, ``measurement.ground_from_measurement``). It is a
   static-mover candidate when its range-rate matches the ground's there (within 2 sigma for
   gnn, 3 for mht); it is a road candidate on each road whose nearest point lies within the
   gate across the road. gnn starts one leaf (static when a candidate, else the nearest road);
   mht starts a leaf for the static candidate and for up to ``init_road_candidates`` roads,
   nearest first. At a junction (a point where a road that ran with a leaf's road parts from
   it, ``roads.road_splits``) an mht leaf that passes it gets a sibling on the parting road. A
   road leaf's initial speed is the range-rate excess over the ground's divided by the line of
   sight's share of the road direction.
8. **Fiducials** (paper Sec. 4: only high-confidence tracks feed the bias filter). A track is a
   fiducial at this dwell when it is confirmed, its leaf in the best global hypothesis has a
   report, and it is not ambiguous: ambiguous when its report is in another track's gate or
   its gate holds another report (``track_management.ambiguous_tracks``), or, for mht, when a
   global hypothesis within ``mht_ambiguity_log_ratio`` of the best gives it another report
   (or none). Static movers are recognised from their tracks: a static track whose range-rate
   residual, averaged over its last ``static_window`` updates, is within 3 standard errors of
   zero and under 1 m/s (a reported mover moves radially faster than the MDV). In the surveyed
   modes a recognised static track within the 99.9 % gate of a surveyed location (track, survey
   and prior bias covariances) takes that location (each location one track); the non-surveyed
   modes use at most ``fiducials.static_movers_used`` recognised static tracks, the oldest first;
   ``tracks`` uses the confirmed road tracks.
9. **Compound bias update** of sensor s from the fiducials (the loop's bias estimator).

Results are mapped back to targets for the HTLE tables: at every dwell the confirmed tracks
are assigned to the true targets (GOSPA's assignment as ``metrics.assign_tracks_to_truth``,
cut-off ``TRUTH_GATE_M``, with a target's track of the last dwell at ``TRACK_CONTINUITY`` of
its distance); a target without a track within the cut-off has no estimate at that dwell. The
tracker's own figures (purity, identity switches, false and missed tracks, GOSPA, the
fiducials' provenance, every report's track) are in ``EstimationResult.tracker``
(``TrackerResult``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from core.estimation.interfaces import BiasPrediction, Dwell, FiducialBatch, Record
from core.estimation.modes import ModeLanes
from core.estimation.parameters import FilterSettings
from core.estimation.results import TENTATIVE
from core.geometry.roads import road_splits
from core.kernels.bundles import ROW_WIDTH, MotionModel, NoiseModel, SensorState
from core.tracking.bundles import LeafStart, SlotBiases
from core.tracking.dwell import (
    Branching,
    DwellGate,
    DwellManage,
    DwellModels,
    DwellSelect,
    DwellUpdate,
    predict_gate_associate,
    select_update_manage,
)
from core.tracking.fiducial_phase import (
    DwellFiducials,
    FiducialOutputs,
    FiducialRule,
    FiducialTracks,
    SurveyArrays,
    fiducial_phase,
)
from core.tracking.fiducials import (
    MAX_WINDOW,
    STATIC_MAX_SPEED_MPS,
    recognise_static,
    select_fiducials,
    static_footprint,
)
from core.tracking.gating import dwell_reports, gate
from core.tracking.global_hypotheses import MAX_ENUMERATED
from core.tracking.hypotheses import assign_gnn, branch_mht, branch_rows, select_global, take_parents
from core.tracking.initiation import (
    InitiationReports,
    initiate,
    initiate_reports,
    initiation_roads,
    initiation_setup,
)
from core.tracking.parallel import thread_chunks
from core.tracking.pool import TrackPool, branch_at_junctions, predict_slots, update_slots
from core.tracking.track_management import _check_rules, manage
from core.tracking.truth import TrackerLog
from core.tracking.typed_once import TypedOnce

FUSED = True
"""Run the dwell's phases 1-6 as the two fused compiled calls of ``core.tracking.dwell`` (else one
call per phase: ``predict_slots``, ``gate``, ``branch_mht`` / ``assign_gnn``, ``select_global``,
``take_parents``, ``update_slots``, ``manage``, the path the phases' reference tests hook into;
tests/tracking/test_dwell.py checks that both give the same results bit for bit)."""

FUSED_FIDUCIALS = True
"""With ``FUSED``, run the fiducial phase as one compiled call per dwell (``fiducial_phase.fiducial_phase``,
Python only to wrap its outputs into the ``FiducialBatch``); else (or ``FUSED`` off, the phase-by-phase
path) as the reference: ``recognise_static``, ``select_fiducials``, the road-map variances and
``TrackerLog.log_fiducials`` in turn (tests/tracking/test_fiducial_phase.py checks that both give the
same results bit for bit)."""

MIN_FALSE_ALARM_DENSITY_PER_KM2 = 1e-4
"""The clutter density a tracker assumes at least (its scores need a finite beta_FA)."""


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's settings, from the scenario's ``[tracker]``, ``[detection]`` and noise."""

    mht: bool
    max_tracks: int
    max_leaves: int  # leaves per family (1 for gnn)
    n_scan: int
    motion: MotionModel
    noise: NoiseModel
    R_meas: np.ndarray
    R_gate: np.ndarray  # a conservative R for gating a new track's road: the noise plus the prior bias
    gate: float  # chi-square 3 dof
    gate1: float  # chi-square 1 dof
    snap_gate: float  # chi-square 2 dof at 99.9 %
    pd: float  # one Pd for the tracker: it cannot tell the classes apart
    ln_pd: float
    ln_miss: float
    fa_density: float
    new_target_density_per_km2: float
    mdv_mps: float
    init_static_k: float
    n_roads_init: int
    feedback: bool
    static_window: int
    confirm_m: int
    confirm_n: int
    delete_misses: int
    k_best: int
    prune_gap: float
    amb_gap: float
    n_used: int
    range_rate_sigma_mps: float
    initial_speed_sigma_mps: float
    box_lo: np.ndarray  # (W, 2) each road's bounding box
    box_hi: np.ndarray

    @classmethod
    def of(cls, scn, settings: FilterSettings, association: str) -> TrackerConfig:
        from core.evaluation.metrics import chi2_ppf as ppf  # scipy.stats.chi2.ppf to the bit, lighter

        mht = association == "mht"
        trk, det, table = scn.tracker, scn.detection, settings.road_table
        R_meas, sig_b2 = settings.meas_cov, settings.noise.sig_b2
        R_gate = R_meas.copy()
        R_gate[0, 0] += sig_b2[3] + sig_b2[:3].mean()
        R_gate[1, 1] += sig_b2[4]
        boxes = [(table.en[o:o + c].min(axis=0), table.en[o:o + c].max(axis=0))
                 for o, c in zip(table.offset, table.count, strict=True)]
        W = table.count.size
        return cls(
            mht=mht, max_tracks=trk.max_tracks, max_leaves=trk.mht_max_leaves if mht else 1,
            n_scan=trk.mht_n_scan if mht else 1, motion=settings.motion, noise=settings.noise,
            R_meas=R_meas, R_gate=R_gate,
            gate=float(ppf(trk.gate_probability, 3)), gate1=float(ppf(trk.gate_probability, 1)),
            snap_gate=float(ppf(0.999, 2)), pd=det.probability, ln_pd=math.log(det.probability),
            ln_miss=math.log(max(1.0 - det.probability, 1e-6)),
            fa_density=max(det.false_alarm_density_per_km2, MIN_FALSE_ALARM_DENSITY_PER_KM2),
            new_target_density_per_km2=trk.new_target_density_per_km2, mdv_mps=det.mdv_mps,
            init_static_k=3.0 if mht else 2.0, n_roads_init=trk.init_road_candidates if mht else 1,
            feedback=trk.static_fiducial_tracks == "bias_corrected", static_window=trk.static_window,
            confirm_m=trk.confirm_m, confirm_n=trk.confirm_n, delete_misses=trk.delete_misses,
            k_best=trk.mht_hypotheses, prune_gap=trk.mht_prune_log_ratio, amb_gap=trk.mht_ambiguity_log_ratio,
            n_used=scn.fiducials.static_movers_used, range_rate_sigma_mps=scn.noise.range_rate_sigma_mps,
            initial_speed_sigma_mps=settings.initial_speed_sigma_mps,
            box_lo=np.array([b[0] for b in boxes]).reshape(W, 2), box_hi=np.array([b[1] for b in boxes]).reshape(W, 2))


class SurveyedLocations(NamedTuple):
    """The surveyed static movers a surveyed mode knows: en (R, U, 2) their surveyed points,
    X (R, U, 3) ECEF, J (R, U, 3, 2) d(ECEF)/d(east, north), footprint (R, U, 2, 2) the prior bias
    footprint there (``fiducials.static_footprint``), P (2, 2) the survey covariance."""

    en: np.ndarray
    X: np.ndarray
    J: np.ndarray
    footprint: np.ndarray
    P: np.ndarray


class MeasurementTracker:
    """GNN or MHT over every lane and run (``interfaces.Association``; see the module docstring)."""

    PHASES = ("predict", "gate", "associate", "update", "manage", "fiducials", "output")

    def __init__(self, world, meas, scn, settings: FilterSettings, modes, association: str, covariance_runs: int = 1):
        if association not in ("gnn", "mht"):
            raise ValueError(f"association {association!r}: the tracker runs 'gnn' or 'mht'")
        self.association = association
        self.world, self.meas, self.frame = world, meas, world.frame
        self.table = settings.road_table
        self.cfg = cfg = TrackerConfig.of(scn, settings, association)
        L, R = len(modes), meas.n_runs
        self.L, self.R, self.B = L, R, L * R
        self.lanes = ModeLanes.of(modes)
        self.lane_of, self.run_of = np.repeat(np.arange(L), R), np.tile(np.arange(R), L)
        self.pool = TrackPool.empty(self.B, cfg.max_tracks, cfg.max_leaves, cfg.n_scan, cfg.static_window,
                                    self.lanes.inflate[self.lane_of])
        si = world.static_index
        survey_en = meas.survey_en_m[:, si[:cfg.n_used]]  # (R, U, 2) the surveyed locations known
        X, _, Jsv = self.frame.ground(survey_en, jacobian=True)
        foot = static_footprint(world, meas, settings.bias_sigma)[:, :cfg.n_used]  # (R, U, 2, 2)
        self.survey = SurveyedLocations(survey_en, X, Jsv, foot, settings.survey_cov_m2)
        self.J = world.n_targets + meas.false_z.shape[2]
        self.log = TrackerLog(world, world.dwell_t_s.size, L, R, cfg.max_tracks, self.J, min(covariance_runs, R))
        self.splits = road_splits(self.table) if cfg.mht else None
        self.t_step = dict.fromkeys(self.PHASES, 0.0)
        # per dwell, between the phases
        self.b_use = self.Pb_use = self.reports = self.ll = self.srr = self.zs = self.best_rep = self.src = None
        self.n_chunks = 1  # the dwell's chunks of problems (``thread_chunks``: numba's threads then)
        self._rows = None  # the fused path's parent rows (``branch_rows``): views of arrays allocated once
        # the fused path's initiation (``initiation.initiate_reports``): what is the same at every dwell
        self._init_setup = initiation_setup(cfg, self.lanes, self.lane_of)
        self._roads = initiation_roads(cfg, self.table)
        self._s0 = float(np.log(cfg.pd * cfg.new_target_density_per_km2 / cfg.fa_density))  # ln(Pd beta_NT / beta_FA)
        # the fused path's compiled calls, typed at their first call only (``typed_once``)
        self._predict_gate_associate_call = TypedOnce(predict_gate_associate)
        self._select_update_manage_call = TypedOnce(select_update_manage)
        self._initiate_call = TypedOnce(initiate_reports)
        self._fiducial_setup()

    def _fiducial_setup(self) -> None:
        """What the compiled fiducial phase takes that is the same at every dwell (``fiducial_phase``):
        its rule, the surveyed locations, its output buffers and the batch's fixed arrays (views of
        the pool's when the estimating problems are consecutive, else the buffers the phase copies
        the rows into)."""
        cfg, pool, lanes, B = self.cfg, self.pool, self.lanes, self.B
        W = cfg.static_window
        if not W <= pool.f_rv.shape[-1] or W > MAX_WINDOW:
            raise ValueError(f"window = {W}: needs at least that many entries (got {pool.f_rv.shape[-1]}), "
                             f"at most {MAX_WINDOW}")
        Ps, Pm, F = pool.Ps, pool.Pm, pool.n_families
        eb = np.flatnonzero(lanes.estimates[self.lane_of])  # the batch's problems, in order
        Ne = eb.size
        e_of = np.full(B, -1, np.int64)
        e_of[eb] = np.arange(Ne)
        consecutive = Ne > 0 and eb[-1] - eb[0] == Ne - 1
        map_var = np.ascontiguousarray(cfg.noise.map_var, float)
        map_error = bool(map_var.any())
        self._fid_rows = slice(eb[0], eb[0] + Ne) if consecutive else None
        self._fid_rule = FiducialRule(W, 3.0, STATIC_MAX_SPEED_MPS, bool(cfg.n_used and lanes.surveyed.any()),
                                      cfg.snap_gate, cfg.n_used, np.ascontiguousarray(self.lane_of, np.int64),
                                      np.ascontiguousarray(self.run_of, np.int64), e_of, eb, lanes.surveyed.copy(),
                                      lanes.non_surveyed.copy(), lanes.tracks.copy(), not consecutive, map_error,
                                      map_var)
        sv = self.survey
        self._fid_survey = SurveyArrays(*(np.ascontiguousarray(a, float) for a in (sv.en, sv.footprint, sv.P, sv.X,
                                                                                    sv.J)))
        out = self._fid_out = FiducialOutputs.allocate(B, F, Ps, Pm, Ne, not consecutive, map_error)
        rows = self._fid_rows
        self._fid_batch = None if not Ne else FiducialBatch(
            static_en=pool.xs.reshape(B, Ps, 2)[rows] if consecutive else out.static_en,
            static_P=pool.Pcs.reshape(B, Ps, 2, 2)[rows] if consecutive else out.static_P,
            surveyed=out.surveyed, survey_X=out.X_sv, survey_J=out.J_sv, survey_P=sv.P,
            road_row=pool.row_c.reshape(B, Pm, ROW_WIDTH)[rows] if consecutive else out.road_row,
            road_var=out.road_var, z=out.z, use=out.use,
            **({"road_map_var": out.road_map_var} if map_error else {}))
        self._fid_tracks = FiducialTracks.of(pool)  # the pool's arrays, allocated once
        self._fiducial_call = TypedOnce(fiducial_phase)

    def _time(self, phase: str, t0: float) -> float:
        t1 = time.perf_counter()
        self.t_step[phase] += t1 - t0
        return t1

    def predict(self, dwell: Dwell, bias: BiasPrediction) -> None:
        t0 = time.perf_counter()
        B = self.B
        self.n_chunks = thread_chunks(B)
        self.b_use = bias.used.reshape(B, -1)
        self.Pb_use = bias.P_used().reshape(B, *bias.P.shape[-2:])
        if self.cfg.mht and self.splits.s_m.size:  # junctions: a branch onto each road that parts from a leaf's
            branch_at_junctions(self.pool, self.splits, dwell.dt_s)
        if FUSED:
            self._predict_gate_associate(dwell)
            self._time("predict", t0)
            return
        predict_slots(self.pool, self.cfg, self.table, self.frame, dwell, self.b_use)
        t0 = self._time("predict", t0)
        self.reports = dwell_reports(self.meas, dwell.k, self.lanes.unbiased[self.lane_of], self.run_of,
                                     self.cfg.fa_density, self.cfg.mdv_mps)
        self.ll, self.srr = gate(self.pool, self.reports, self.Pb_use, self.cfg.gate,
                                 None if self.ll is None else (self.ll, self.srr))
        self._time("gate", t0)

    def _predict_gate_associate(self, dwell: Dwell) -> None:
        """Phases 1-4a in one compiled call (``dwell.predict_gate_associate``)."""
        cfg, pool, B = self.cfg, self.pool, self.B
        reports = self.reports = dwell_reports(self.meas, dwell.k, self.lanes.unbiased[self.lane_of], self.run_of,
                                               cfg.fa_density, cfg.mdv_mps)
        if self.ll is None:
            self.ll, self.srr = np.full((B, pool.active.shape[1], self.J), -np.inf), np.full(pool.active.shape, np.nan)
            self.src = np.empty(pool.active.shape, np.int64)
            self._rows = branch_rows(pool, self.ll, self.srr)
        b_use = np.ascontiguousarray(self.b_use, float)
        b_s = b_use if cfg.feedback else np.zeros_like(b_use)
        models = DwellModels(cfg.motion.Pi, cfg.motion.q, dwell.dt_s, *self.table.kernel_arrays,
                             *self.frame.kernel_arrays, *dwell.sensor_state, *cfg.noise)
        gate_in = DwellGate(reports.z, reports.z_ok, np.ascontiguousarray(self.Pb_use), cfg.gate, cfg.ln_pd,
                            cfg.ln_miss, reports.ln_beta)
        self._predict_gate_associate_call(pool.leaves, pool.static_slots, pool.road_slots, SlotBiases(b_use, b_s),
                                          models, gate_in, self.ll, self.srr, self._branching(dwell), self.n_chunks)

    def _branching(self, dwell: Dwell) -> Branching:
        return Branching(self.cfg.mht, dwell.k * self.J, self.pool.Ps, self.cfg.max_leaves + 1, self.src,
                         self.pool.dropped)

    def associate(self, dwell: Dwell, bias: BiasPrediction) -> None:
        if FUSED:  # in predict's compiled call
            return
        t0 = time.perf_counter()
        if self.cfg.mht:
            self.src = branch_mht(self.pool, self.cfg, self.reports, self.ll, self.srr, dwell.k * self.J)
        else:
            assign_gnn(self.pool, self.cfg, self.reports, self.ll)
        self._time("associate", t0)

    def update(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """The global hypotheses first (they read the leaves' scores and reports only), so that
        the MHT's children take their parents' state and are updated only where they survive."""
        t0 = time.perf_counter()
        k, rid = dwell.k, dwell.k * self.J
        if FUSED:
            used_rep = self._select_update_manage(dwell)
            t0 = self._time("update", t0)
        else:
            select_global(self.pool, self.cfg, k, rid, self.J)
            t0 = self._time("manage", t0)
            if self.cfg.mht:
                take_parents(self.pool, self.src, self.ll, self.srr)
                t0 = self._time("associate", t0)
            self.zs = update_slots(self.pool, self.table, self.reports.z)
            t0 = self._time("update", t0)
            self.best_rep, used_rep = manage(self.pool, self.cfg, self.reports.z, self.ll, self.srr,
                                             self.log.rep_track[k])
        if FUSED:
            self._initiate(dwell, used_rep)
        else:
            initiate(self.pool, self.cfg, self.lanes, self.lane_of, self.table, self.frame, dwell, self.reports,
                     used_rep, self.b_use, self.Pb_use, self.log.rep_track[k], rid)
        self._time("manage", t0)

    def _initiate(self, dwell: Dwell, used_rep: np.ndarray) -> None:
        """Phase 7 in one compiled call (``initiation.initiate_reports``)."""
        cfg, pool, k = self.cfg, self.pool, dwell.k
        if not (self.reports.z_ok & ~used_rep).any():  # no new report: no call (most dwells without clutter)
            return
        rule = LeafStart(self._s0, k * self.J, k, TENTATIVE, cfg.range_rate_sigma_mps, cfg.initial_speed_sigma_mps)
        reports = InitiationReports(self.reports.z, self.reports.z_ok, used_rep,
                                    np.ascontiguousarray(self.b_use, float), np.ascontiguousarray(self.Pb_use))
        self._initiate_call(reports, self._init_setup, SensorState(dwell.X_s, dwell.R_s, dwell.V_s),
                            self.frame.kernel_arrays, self._roads, rule, pool.families, pool.leaves, pool.static_slots,
                            pool.road_slots, self.log.rep_track[k], numba.get_num_threads())

    def _select_update_manage(self, dwell: Dwell) -> np.ndarray:
        """Phases 4b-6 in one compiled call (``dwell.select_update_manage``); returns used_rep (B, J)."""
        cfg, pool, k, J = self.cfg, self.pool, dwell.k, self.J
        B, P = pool.active.shape
        m, n, max_misses = cfg.confirm_m, cfg.confirm_n, cfg.delete_misses
        _check_rules(m, n, max_misses)
        self.zs = np.empty((B, P, 3))
        self.best_rep = np.empty((B, pool.n_families), np.int64)
        used_rep = np.zeros((B, J), bool)
        select = DwellSelect(cfg.mht, cfg.k_best, cfg.prune_gap, cfg.amb_gap, cfg.max_leaves, MAX_ENUMERATED, k * J,
                             max(0, k - cfg.n_scan + 1) * J, J, self.src, pool.Ps)
        static_rows, road_rows, ll_rows, srr_rows = self._rows
        update = DwellUpdate(np.ascontiguousarray(self.reports.z, float), self.zs, *self.table.kernel_arrays)
        manage_io = DwellManage(self.ll, self.srr, cfg.static_window, m, n, np.uint64((1 << n) - 1), max_misses,
                                self.log.rep_track[k], self.best_rep, used_rep)
        self._select_update_manage_call(pool.leaves, pool.families, pool.static_slots, pool.road_slots, select,
                                        static_rows, road_rows, (ll_rows, srr_rows), update, manage_io, self.n_chunks)
        return used_rep

    def fiducials(self, dwell: Dwell) -> FiducialBatch | None:
        if FUSED and FUSED_FIDUCIALS:
            t0 = time.perf_counter()
            batch = self._fiducial_phase(dwell)
            self._time("fiducials", t0)
            return batch
        t0 = time.perf_counter()
        static_track = recognise_static(self.pool, self.cfg, self.survey, self.lanes, self.lane_of, self.run_of)
        batch = None
        if self.lanes.estimates.any():
            batch, gb, ff, is_static_leaf = select_fiducials(self.pool, self.cfg, self.survey, self.lanes,
                                                             self.lane_of, self.run_of, self.best_rep,
                                                             static_track, self.zs)
            map_var = self.cfg.noise.map_var
            if map_var.any():  # the road-map error's share in the road fiducials, by each slot's road
                eb = np.flatnonzero(self.lanes.estimates[self.lane_of])  # the batch's problems
                batch = batch._replace(road_map_var=map_var[np.maximum(self.pool.road_key[eb, self.pool.Ps:], 0)])
            self.log.log_fiducials(dwell.k, gb, ff, self.pool, self.best_rep, is_static_leaf, self.reports.label)
        self._time("fiducials", t0)
        return batch

    def _fiducial_phase(self, dwell: Dwell) -> FiducialBatch | None:
        """Phase 8 in one compiled call (``fiducial_phase.fiducial_phase``): the recognised static
        tracks, their surveyed locations, the estimating problems' fiducials and their provenance
        rows; then the batch of the fixed arrays (``_fiducial_setup``) with this dwell's reports."""
        rule, out = self._fid_rule, self._fid_out
        if not (rule.snap or rule.eb.size):  # nothing estimates: no location to take, no batch
            return None
        n = self._fiducial_call(self._fid_tracks, DwellFiducials(dwell.k, self.best_rep, self.zs, self.reports.label),
                                rule, self._fid_survey, out)
        if n:
            self.log.append_fiducials(out.log[:n].copy())
        if self._fid_batch is None:
            return None
        return self._fid_batch if rule.copy_rows else self._fid_batch._replace(z=self.zs[self._fid_rows])

    def record(self, dwell: Dwell, out: Record) -> None:
        t0 = time.perf_counter()
        self.log.record(dwell.k, self.pool, out)
        self._time("output", t0)

    def seconds(self) -> dict:
        """The phases' seconds; with ``FUSED`` "predict" holds phases 1-4a (prediction, gate,
        association) and "update" phases 4b-6 but initiation (global hypotheses, filter update,
        track management), "gate" and "associate" then nothing, and "target_steps" (predict +
        update) those fused calls whole, not the filter steps alone."""
        out = {"target_steps": self.t_step["predict"] + self.t_step["update"]}
        out.update({f"tracker_{k}": v for k, v in self.t_step.items()})
        return out

    def result(self):
        return self.log.result(self.association, self.meas, self.pool.dropped, self.t_step)
