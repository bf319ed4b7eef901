"""The coupled tracker's fiducial step (``CoupledTracker.fiducials``) as one compiled call per
dwell before the joint updates, each of its phases a per-problem function.

``coupled_fiducials`` runs, over every problem (lane x run) b:

* the recognised static tracks and their surveyed locations: the decoupled fiducial phase's rows
  (``fiducial_phase.recognise_and_snap``: ``fiducials.static_track_row``, ``_snap_clear_row`` and ``_snap_row``, the
  surveyed gate by ``fiducial_phase._gate_d2``: ``fiducials.recognise_static``'s arithmetic);
* the stale blocks freed (``coupled_predict.stale_blocks``, then ``_free_row`` and, when any was
  freed, ``_unlink_row``: ``CoupledTracker._free_stale`` and ``_unlink``);
* the block masks (``_masks_row``): road, on_survey, static_blk, own_static, schmidt_static (or,
  consider, every confirmed track with a report), which tracks need a new block (``new``), which
  update (``upd``: the fiducial-grade ones, the surveyed locations, the own-only ones), the
  fiducials used (``n_used``);
* the fiducials' provenance rows (``_log_rows``: ``truth.TrackerLog.log_fiducials``'s columns).

Then Python starts the new blocks where there are any (``CoupledTracker._start``: a few times a
run, the inversion onto the terrain and the road projection), and the dwell's joint updates and
write-back are the compiled ``coupled_steps.tracker_updates`` and ``blocks_write_back``, one call
each. Every call is typed once (``typed_once``).

The masks do not depend on the new blocks' starts: a track with a new block neither updates nor
takes an own-only report at its start, and the others' links do not change. The rows restate the
NumPy step's rules (``CoupledTracker.fiducials_reference``, ``CoupledTracker.fused_fiducials =
False``) row by row; a problem's rows read and write only its own arrays but for the surveyed
gate's one-number case (``_gate_d2``'s single), so the results are the reference's bit for bit
(tests/tracking/test_coupled_fiducials.py: whole results of every @coupled kind and the consider
mode, gnn and mht).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from core.estimation.results import CONFIRMED
from core.kernels.coupled_predict import stale_blocks
from core.tracking.fiducial_phase import LOG_COLUMNS, recognise_and_snap


class CoupledMasks(NamedTuple):
    """The step's outputs, allocated once per tracker (``allocate``): static_track (B, F) the
    recognised static tracks; n_cand (B,) each problem's candidates for a surveyed location;
    stale (B, C) the blocks freed; per problem and family slot (B, F) new (a block to start),
    on_survey (its report updates its surveyed location), own (an own-only, Schmidt, update of
    its block), upd (any update: the fiducial-grade road and static blocks, on_survey, own),
    fid (the fiducials used: the non-own updates and on_survey); n_used (B,) their count; log
    (B F, LOG_COLUMNS) the provenance rows."""

    static_track: np.ndarray
    n_cand: np.ndarray
    stale: np.ndarray
    new: np.ndarray
    on_survey: np.ndarray
    own: np.ndarray
    upd: np.ndarray
    fid: np.ndarray
    n_used: np.ndarray
    log: np.ndarray

    @classmethod
    def allocate(cls, B: int, F: int, C: int):
        def flags():
            return np.zeros((B, F), bool)

        return cls(flags(), np.zeros(B, np.int64), np.zeros((B, C), bool), flags(), flags(), flags(), flags(),
                   flags(), np.zeros(B, np.int64), np.zeros((B * F, LOG_COLUMNS), np.int64))


@njit(cache=True, nogil=True, error_model="numpy")
def coupled_fiducials(tracks, dwell, rule, survey, states, links, fam_blk, consider, out):  # pragma: no cover
    """The coupled tracker's fiducial step of every problem before its joint updates (module
    docstring): tracks the pool's arrays (``fiducial_phase.FiducialTracks``; f_sv in place), dwell
    a ``fiducial_phase.DwellFiducials``, rule a ``fiducial_phase.FiducialRule``, survey a
    ``fiducial_phase.SurveyArrays``; states (``JointStates``), links (``TrackLinks``) and fam_blk
    (B, F) the joint state and its blocks (in place: the stale blocks freed); consider the consider
    filter's rule; out a ``CoupledMasks``. Returns (the tracks to start a block for, the tracks to
    update, the provenance rows)."""
    B = tracks.f_active.shape[0]
    Ps = links.Ps
    recognise_and_snap(tracks, rule, survey, Ps, out.static_track, out.n_cand)  # as fiducial_phase's
    if stale_blocks(links, tracks.f_active, tracks.road_key, out.stale):
        for b in range(B):
            _free_row(b, states.x, states.P, links, out.stale)
        for b in range(B):
            _unlink_row(b, links, fam_blk)
    n_new = n_upd = 0
    for b in range(B):
        n_new += _masks_row(b, tracks, dwell.best_rep, out.static_track, rule, fam_blk, consider, out)
        for f in range(fam_blk.shape[1]):
            n_upd += out.upd[b, f]
    return n_new, n_upd, _log_rows(tracks, dwell, rule, Ps, out)


@njit(cache=True, nogil=True, error_model="numpy")
def _free_row(b, x, P, links, stale):  # pragma: no cover - compiled
    """Problem b's stale blocks freed (``CoupledTracker._free_stale``): their rows and columns of
    P cleared, their variances 1, their means 0, the block free (blk_uid -1, blk_road -2)."""
    n = P.shape[1]
    for c in range(stale.shape[1]):
        if not stale[b, c]:
            continue
        i = links.i_block[c]
        for a in range(i, i + 2):
            for j in range(n):
                P[b, a, j] = 0.0
                P[b, j, a] = 0.0
        for a in range(i, i + 2):
            P[b, a, a] = 1.0
            x[b, a] = 0.0
        links.blk_uid[b, c] = -1
        links.blk_road[b, c] = -2


@njit(cache=True, nogil=True, error_model="numpy")
def _unlink_row(b, links, fam_blk):  # pragma: no cover - compiled
    """``CoupledTracker._unlink`` of problem b: a family's link to a block holds only while the
    block holds that family's track."""
    for f in range(fam_blk.shape[1]):
        c = fam_blk[b, f]
        if c >= 0 and links.blk_uid[b, c] != links.f_uid[b, f]:
            fam_blk[b, f] = -1


@njit(cache=True, nogil=True, error_model="numpy")
def _oldest(b, f, static_track, f_uid, n):  # pragma: no cover - compiled
    """``fiducials.oldest`` of family f of problem b: a recognised static track among the n
    oldest (lowest track number; ties: the family) of its problem."""
    if not static_track[b, f]:
        return False
    big = np.iinfo(np.int64).max
    key, rank = f_uid[b, f], 0
    for g in range(f_uid.shape[1]):
        kg = f_uid[b, g] if static_track[b, g] else big
        if kg < key or (kg == key and g < f):
            rank += 1
    return rank < n


@njit(cache=True, nogil=True, error_model="numpy")
def _masks_row(b, tracks, best_rep, static_track, rule, fam_blk, consider, out):  # pragma: no cover - compiled
    """Problem b's block masks (``CoupledTracker.fiducials_reference``) into out.new, on_survey,
    own, upd, fid [b] and out.n_used[b]; returns the tracks that need a new block."""
    Ps, le = tracks.xs.shape[0] // tracks.f_active.shape[0], rule.lane_of[b]
    sv, nsv = rule.lane_surveyed[le], rule.lane_non_surveyed[le]
    n_new = n_used = 0
    for f in range(fam_blk.shape[1]):
        p = tracks.f_best[b, f]
        seen = tracks.f_active[b, f] and p >= 0 and best_rep[b, f] >= 0  # a track with this dwell's report
        tracked = seen and tracks.f_status[b, f] == CONFIRMED
        if consider:  # every confirmed track with a report, own-only; the biases are consider states
            road, on_sv, own_static, schmidt = tracked and p >= Ps, False, tracked and p < Ps, False
        else:
            conf = tracked and not tracks.f_amb[b, f]
            road = conf and p >= Ps
            static = conf and p < Ps
            on_sv = static and static_track[b, f] and tracks.f_sv[b, f] >= 0 and sv
            static_blk = static and not on_sv and _oldest(b, f, static_track, tracks.f_uid, rule.n_used)
            own_static = static_blk and nsv
            schmidt = static_blk and not (nsv or sv)  # tracks@coupled: a block, every report own-only
        with_block = road or own_static or schmidt
        new = with_block and fam_blk[b, f] < 0
        upd_b = with_block and not new and not schmidt
        own = fam_blk[b, f] >= 0 and not upd_b and not new and seen
        if consider:
            own, upd_b = own or upd_b, False
        out.new[b, f], out.on_survey[b, f], out.own[b, f] = new, on_sv, own
        out.upd[b, f] = upd_b or on_sv or own
        out.fid[b, f] = upd_b or on_sv
        n_new += new
        n_used += upd_b + on_sv
    out.n_used[b] = n_used
    return n_new


@njit(cache=True, nogil=True, error_model="numpy")
def _log_rows(tracks, dwell, rule, Ps, out):  # pragma: no cover - compiled
    """The fiducials' provenance rows into out.log, in (problem, family) order (``log_fiducials``):
    dwell, problem, track number, the label of its report (-1: a false report), 1 for a static
    leaf (else 0); returns their count."""
    n = 0
    for b in range(out.fid.shape[0]):
        for f in range(out.fid.shape[1]):
            if not out.fid[b, f]:
                continue
            out.log[n, 0] = dwell.k
            out.log[n, 1] = b
            out.log[n, 2] = tracks.f_uid[b, f]
            out.log[n, 3] = dwell.label[rule.run_of[b], dwell.best_rep[b, f]]
            out.log[n, 4] = 1 if tracks.f_best[b, f] < Ps else 0
            n += 1
    return n
