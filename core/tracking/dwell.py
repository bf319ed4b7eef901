"""The tracker's dwell in two compiled calls over every problem (lane x run), each phase still its
own function.

``MeasurementTracker`` (``core.tracking.tracker``) runs a dwell's phases 1-6 as two parallel
kernels, each a loop over chunks of consecutive problems (``core.tracking.parallel``) that runs
the phases' per-problem kernels one after the other on its chunk:

* ``predict_gate_associate``: the slots' prediction (``pool._predict_active_problems``), the gate
  (``gating._gate_reports_problems``), then GNN's assignment (``hypotheses._gnn_assign_problems``)
  or the MHT's branching (``hypotheses._mht_branch_problems``);
* ``select_update_manage``: the global hypotheses (``global_hypotheses._mht_select_problems``;
  for GNN each family's one leaf, ``_gnn_best_problems``), the kept MHT children's parent state
  (``hypotheses._copy_branch_problems``), the filter update (``pool._update_active_problems``) and
  track management (``track_management._manage_problems``).

A problem's phases read and write only its own rows, so running them problem by problem gives what
running each phase over all problems in turn gives, bit for bit: tests/tracking/test_dwell.py
checks the two against each other on clutter runs (the phase-by-phase path is the tracker's with
``tracker.FUSED`` off, whose phases are tested against their NumPy references). Between the two
calls and after them only Python at the ends of the dwell: the junction branches and the reports
before; after, initiation (one compiled call, ``initiation.initiate_reports``), the fiducials (one
compiled call, ``core.tracking.fiducial_phase.fiducial_phase``) and the record (one compiled call with
its GOSPA, ``truth._record_dwell``). Per dwell that is two thread
launches where the phase-by-phase path makes seven, and one unboxing of the pool's arrays per call;
the tracker types each call's arguments at its first call only (``typed_once.TypedOnce``: numba's
dispatcher would type the bundles' every array at every call).

numba's cache keys a kernel on its own file: a change in a module whose kernels these call (the
phases' modules) would leave the cached kernels here as they were compiled; the project's cache
folder is therefore keyed by every kernel source (``core.kernels.cache_folder``), so any such
change compiles them again.

The bundles below are flat (arrays and numbers): numba's parallel loop passes its body neither a
bundle nested in a bundle nor one built in the kernel, so the per-problem functions rebuild the
phases' bundles (``MotionModel``, ``SelectRule`` ...) from them.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from core.kernels.bundles import (
    GroundArrays,
    MotionModel,
    NoiseModel,
    RoadArrays,
    RoadPrediction,
    SensorState,
    StaticPrediction,
)
from core.tracking.bundles import LeafScores, ManageOutputs, ReportWindow, SelectRule, StatusRule
from core.tracking.gating import GateScores, _gate_reports_problems
from core.tracking.global_hypotheses import _mht_select_problems
from core.tracking.hypotheses import _copy_branch_problems, _gnn_assign_problems, _mht_branch_problems
from core.tracking.pool import _predict_active_problems, _update_active_problems
from core.tracking.track_management import _manage_problems


class DwellModels(NamedTuple):
    """What the slots' prediction takes besides the pool, flat: the IMM's Pi (M, M) and q (M,)
    (``MotionModel``), the time step dt (s), the road table's arrays (``RoadArrays``: table,
    offset, count, length_m, ds_m), the ground's (``GroundArrays``: origin_ecef, R_enu_ecef, grid,
    heights_m), the sensor's (``SensorState``: X, R, V) and the noise's (``NoiseModel``: R_meas,
    sig_b2, map_var)."""

    Pi: np.ndarray
    q: np.ndarray
    dt: float
    table: np.ndarray
    offset: np.ndarray
    count: np.ndarray
    length_m: np.ndarray
    ds_m: float
    origin_ecef: np.ndarray
    R_enu_ecef: np.ndarray
    grid: np.ndarray
    heights_m: np.ndarray
    X_s: np.ndarray
    R_s: np.ndarray
    V_s: np.ndarray
    R_meas: np.ndarray
    sig_b2: np.ndarray
    map_var: np.ndarray


class DwellGate(NamedTuple):
    """The dwell's reports as the gate and the association take them: z (B, J, 3), z_ok (B, J),
    Pb (B, 5, 5) each problem's predicted bias covariance, gate the chi-square threshold, the
    score terms ln_pd, ln_miss and ln_beta (B, J) (``LeafScores``)."""

    z: np.ndarray
    z_ok: np.ndarray
    Pb: np.ndarray
    gate: float
    ln_pd: float
    ln_miss: float
    ln_beta: np.ndarray


class Branching(NamedTuple):
    """The association: mht (else GNN); the MHT's branching: rid this dwell's first report id, n_ps
    static slots per problem, max_children a leaf's most children, src (B, P) each child's parent
    (-1: none), dropped (B,)."""

    mht: bool
    rid: int
    n_ps: int
    max_children: int
    src: np.ndarray
    dropped: np.ndarray


class DwellSelect(NamedTuple):
    """The global hypotheses' inputs, flat: mht (else GNN), the ``SelectRule`` (k_best, prune_gap,
    amb_gap, max_leaves, max_enum), the ``ReportWindow`` (rid, rid_lo, stride), and the branching's
    src (B, P) and n_ps (``Branching``)."""

    mht: bool
    k_best: int
    prune_gap: float
    amb_gap: float
    max_leaves: int
    max_enum: float
    rid: int
    rid_lo: int
    stride: int
    src: np.ndarray
    n_ps: int


class DwellUpdate(NamedTuple):
    """The filter update's inputs and output: z (B, J, 3) the reports, zs (B, P, 3) each slot's
    report (out), and the road table's arrays (``RoadArrays``)."""

    z: np.ndarray
    zs: np.ndarray
    table: np.ndarray
    offset: np.ndarray
    count: np.ndarray
    length_m: np.ndarray
    ds_m: float


class DwellManage(NamedTuple):
    """Track management's inputs and outputs (``track_management._manage_problems``): ll (B, P, J),
    srr (B, P) the gate's, window the range-rate residual window, the ``StatusRule`` (m, n, mask,
    max_misses); out rep_track_k (B, J), best_rep (B, F), used_rep (B, J)."""

    ll: np.ndarray
    srr: np.ndarray
    window: int
    m: int
    n: int
    mask: np.uint64
    max_misses: int
    rep_track_k: np.ndarray
    best_rep: np.ndarray
    used_rep: np.ndarray


@njit(cache=True, error_model="numpy", parallel=True)
def predict_gate_associate(leaves, static_slots, road_slots, biases, models, reports, ll, srr, branching,
                           n_chunks):  # pragma: no cover - compiled
    """Phases 1-4a of the dwell for every problem, in n_chunks chunks of consecutive problems run
    in parallel (``_predict_gate_associate_problems``): each chunk's slots predicted, gated (ll
    (B, P, J), srr (B, P), in place), then associated (the MHT's branching, into branching.src and
    branching.dropped, or GNN's assignment). leaves, static_slots, road_slots the pool's
    (``core.tracking.bundles``); biases (``SlotBiases``); models (``DwellModels``); reports
    (``DwellGate``); branching (``Branching``). The same result for any n_chunks."""
    B = leaves.active.shape[0]
    n = max(1, min(B, n_chunks))
    for c in prange(n):
        _predict_gate_associate_problems(c * B // n, (c + 1) * B // n, leaves, static_slots, road_slots, biases,
                                         models, reports, ll, srr, branching)


@njit(cache=True, error_model="numpy")
def _predict_gate_associate_problems(b0, b1, leaves, static_slots, road_slots, biases, models, reports, ll, srr,
                                     branching):  # pragma: no cover - compiled
    """``predict_gate_associate`` of the problems b0 <= b < b1: ``_predict_active_problems``,
    ``_gate_reports_problems``, then ``_mht_branch_problems`` or ``_gnn_assign_problems``."""
    m = models
    no_coast = np.empty(0)  # no coasting PSD (bundles.MotionModel.q_gap): the tracker's slots take none yet
    _predict_active_problems(b0, b1, leaves, static_slots, road_slots, biases, MotionModel(m.Pi, m.q, no_coast), m.dt,
                             RoadArrays(m.table, m.offset, m.count, m.length_m, m.ds_m),
                             GroundArrays(m.origin_ecef, m.R_enu_ecef, m.grid, m.heights_m),
                             SensorState(m.X_s, m.R_s, m.V_s),
                             NoiseModel(m.R_meas, m.sig_b2, m.map_var))
    _gate_reports_problems(b0, b1, StaticPrediction(static_slots.zp_s, static_slots.H_s, static_slots.Rm_s,
                                                    static_slots.Hb_s), static_slots.Pcs,
                           RoadPrediction(road_slots.c_r, road_slots.zp_r, road_slots.H_r, road_slots.Rm_r,
                                          road_slots.Hb_r), road_slots.Pr, leaves.active, reports.Pb, reports.z,
                           reports.z_ok, reports.gate, GateScores(ll, srr))
    if branching.mht:
        _mht_branch_problems(b0, b1, ll, leaves, reports.z_ok, LeafScores(reports.ln_pd, reports.ln_miss,
                                                                          reports.ln_beta),
                             branching.rid, branching.n_ps, branching.max_children, branching.src, branching.dropped)
    else:
        _gnn_assign_problems(b0, b1, ll, leaves.active, reports.z_ok, reports.ln_beta, reports.ln_pd, reports.ln_miss,
                             leaves.score, leaves.report)


@njit(cache=True, error_model="numpy")
def _gnn_best_problems(b0, b1, leaves, f_best, f_amb):  # pragma: no cover - compiled
    """GNN's "global hypothesis" of the problems b0 <= b < b1: each family's one leaf is its best
    (f_best (B, F), -1 for none) and no family is ambiguous by hypotheses (f_amb (B, F) False)."""
    active, family = leaves.active, leaves.family
    for b in range(b0, b1):
        for f in range(f_best.shape[1]):
            f_best[b, f] = -1
            f_amb[b, f] = False
        for p in range(active.shape[1]):
            if active[b, p]:
                f_best[b, family[b, p]] = p


@njit(cache=True, error_model="numpy", parallel=True)
def select_update_manage(leaves, families, static_slots, road_slots, select, static_rows, road_rows, gate_rows,
                         update, manage, n_chunks):  # pragma: no cover - compiled
    """Phases 4b-6 of the dwell for every problem, in n_chunks chunks of consecutive problems run
    in parallel (``_select_update_manage_problems``): each chunk's global hypotheses (select, a
    ``DwellSelect``), the kept MHT children's parent rows (static_rows, road_rows, gate_rows = (ll
    rows, srr rows) as ``hypotheses.branch_rows`` makes them), the filter update (update, a
    ``DwellUpdate``) and track management (manage, a ``DwellManage``). The same result for any
    n_chunks."""
    B = leaves.active.shape[0]
    n = max(1, min(B, n_chunks))
    for c in prange(n):
        _select_update_manage_problems(c * B // n, (c + 1) * B // n, leaves, families, static_slots, road_slots,
                                       select, static_rows, road_rows, gate_rows, update, manage)


@njit(cache=True, error_model="numpy")
def _select_update_manage_problems(b0, b1, leaves, families, static_slots, road_slots, select, static_rows, road_rows,
                                   gate_rows, update, manage):  # pragma: no cover - compiled
    """``select_update_manage`` of the problems b0 <= b < b1: ``_mht_select_problems`` and
    ``_copy_branch_problems`` (else ``_gnn_best_problems``), ``_update_active_problems``,
    ``_manage_problems``."""
    s, u, g = select, update, manage
    if s.mht:
        _mht_select_problems(b0, b1, leaves, families.f_active,
                             SelectRule(s.k_best, s.prune_gap, s.amb_gap, s.max_leaves, s.max_enum),
                             ReportWindow(s.rid, s.rid_lo, s.stride), families.f_best, families.f_amb)
        _copy_branch_problems(b0, b1, s.src, s.n_ps, leaves.active, static_rows, road_rows, gate_rows[0],
                              gate_rows[1])
    else:
        _gnn_best_problems(b0, b1, leaves, families.f_best, families.f_amb)
    _update_active_problems(b0, b1, leaves, u.z, static_slots, road_slots,
                            RoadArrays(u.table, u.offset, u.count, u.length_m, u.ds_m), u.zs)
    _manage_problems(b0, b1, g.window, StatusRule(g.m, g.n, g.mask, g.max_misses), leaves, families, static_slots, u.z,
                     g.ll, g.srr, ManageOutputs(g.rep_track_k, g.best_rep, g.used_rep))
