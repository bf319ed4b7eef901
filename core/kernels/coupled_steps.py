"""Compiled kernels of the coupled (augmented) estimator (``core.tracking.coupled``, oracle, and
``core.tracking.coupled_tracker``, gnn / mht).

The joint state of one problem (one lane and run) is x (n,), P (n, n): both sensors' five biases
(nb = 5 S), then the static movers' (e, n) blocks (oracle; the tracker: surveyed locations),
then the movers' (s, s_dot) blocks (the tracker: its track blocks). The kernels loop over every
problem of the dwell (N = L R) in one compiled call, their arguments bundled in the named tuples
of ``coupled_bundles`` (as ``core.kernels.bundles``), and use its structure:

* the time update is diagonal on the biases (exact OU: rows and columns scaled by F, + Q on the
  diagonal), the identity on the static blocks and a 2 x 2 shear s <- s + dt s_dot on each mover
  block, so it costs O(n nb) instead of the dense F P F' (``joint_predict``,
  ``joint_time_update``); the movers' IMM interaction and model-conditioned predictions (2 x 2
  blocks) come with it (``joint_predict``, ``blocks_predict``);
* a report measures 7 states (its target's block and the dwell sensor's five biases): the
  update is P - G' G with G = L^-1 P[idx] H' (L the Cholesky factor of S), which is
  P - K (P H')' for the optimal gain and so the Joseph form, in O(n^2) per report with
  contiguous inner loops; every entry is a sum of products G[r, a] G[r, b], so P stays exactly
  symmetric (``_report_update``); a mover's report is taken under each IMM model and collapsed
  in one pass (``_pair_update``); the tracker's own-only (Schmidt) reports take the Joseph form
  for their gain (``_lowrank_row``, ``_road_pair_row``, the former compiled updates);
* the reports of a dwell are taken one target after another within each problem, as the NumPy
  references do (``CoupledEstimator`` / ``CoupledTracker`` with ``compiled = False``),
  relinearised at the current joint estimate (predictions ``_static_measure``,
  ``_road_measure``: the arithmetic of ``steps.static_predict`` / ``road_predict``);
* with the tracker a free block is uncorrelated with every state: the updates run over the
  problem's active states only, a prefix (the biases, the surveyed locations, the blocks up to
  the last used one);
* a joint covariance that has lost positive definiteness (the IMM model-conditioned block under
  shared cross-covariances can do that) gives an indefinite S: the updates then take it as the
  references do (``_whitened_gain``);
* ``joint_update`` and ``tracker_updates`` run their problems in chunks on numba's threads, as
  the tracker's phases (``core.tracking.parallel``; the same result on any number of threads).

What the kernels leave to Python: a block's start from its first report (the inversion onto the
terrain and the road projection, once per target and problem, and the rare restart of a lost
mover): ``joint_update`` stops a problem at the target that needs it and resumes after it; the
tracker's block starts (its frees and fiducial selection before the updates are one compiled
call of ``core.tracking.coupled_fiducials``).

The kernels live by phase, and this module re-exports them for the estimators (``coupled``,
``coupled_tracker``) and the tests: their bundles in ``coupled_bundles``, the time updates and
report predictions in ``coupled_predict``, one report's update of a joint state in
``coupled_update``, the record and write-back in ``coupled_record``; here the dwell's sequential
updates over every problem (``joint_update``, ``tracker_updates``).

Tests: ``tests/tracking/test_coupled_kernels.py`` (compiled against the NumPy references, whole
runs, and the device updates against the dense Joseph update) and
``tests/tracking/test_coupled_tracker.py`` (``point_updates``, ``road_pair_updates``,
``joint_time_update`` against ``coupled_tracker.lowrank_update`` and the NumPy time update).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from core.kernels.coupled_bundles import (  # re-exported: the estimators build them from here
    BiasRecord,
    BiasStep,
    DwellMeasurement,
    JointDwell,
    JointLayout,
    JointRecord,
    JointStates,
    JointTruth,
    MoverModels,
    PairPosterior,
    PairPrior,
    PairReport,
    PoolRows,
    SurveyLinks,
    TrackerDwell,
    TrackLinks,
)
from core.kernels.coupled_predict import (
    _measure_scratch,
    _road_measure,
    _static_measure,
    blocks_predict,
    joint_predict,
    joint_time_update,
    stale_blocks,
)
from core.kernels.coupled_record import blocks_write_back, joint_bias_record, joint_record
from core.kernels.coupled_update import (
    PAIR_BEYOND_GATE,
    PAIR_UPDATED,
    _fast_scratch,
    _lowrank_row,
    _mirror,
    _pair_scratch,
    _pair_update,
    _report_update,
    _road_pair_row,
    point_updates,
    road_pair_updates,
)
from core.kernels.devices import _map_share, _wrap

__all__ = [  # the kernels and bundles the estimators and tests take from here
    "BiasRecord", "BiasStep", "DwellMeasurement", "JointDwell", "JointLayout", "JointRecord", "JointStates",
    "JointTruth", "MoverModels", "PairPosterior", "PairPrior", "PairReport", "PoolRows",
    "SurveyLinks", "TrackerDwell", "TrackLinks", "blocks_predict", "blocks_write_back", "joint_bias_record",
    "joint_predict", "joint_record", "joint_time_update", "joint_update", "point_updates", "road_pair_updates",
    "stale_blocks", "tracker_updates", "_fast_scratch", "_pair_scratch", "_pair_update", "_report_update",
    "_road_pair_row", "PAIR_BEYOND_GATE", "PAIR_UPDATED",
]


@njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def joint_update(states, models, layout, dwell, sensor, ground, roads, R_meas, s, gate, n_chunks):
    # pragma: no cover - compiled
    """``_joint_update_problems`` on every problem, in n_chunks chunks of consecutive problems run
    in parallel (as the tracker's phases: ``core.tracking.parallel``; no problem reads another's
    arrays: the same result for any n_chunks)."""
    N = states.x.shape[0]
    n = min(N, n_chunks)
    for c in prange(n):
        _joint_update_problems(c * N // n, (c + 1) * N // n, states, models, layout, dwell,
                               DwellMeasurement(sensor, ground, roads, R_meas, s), gate)


@njit(cache=True, nogil=True, error_model="numpy")
def _joint_update_problems(p0, p1, states, models, layout, dwell, meas, gate):
    # pragma: no cover - compiled
    """The dwell's reports into the joint states of problems [p0, p1), target after target, in place (NumPy
    reference ``CoupledEstimator.update``).

    states, models, layout, dwell: the bundles (``coupled_bundles``); meas
    (``DwellMeasurement``): the sensor, ground, roads, R_meas and the dwell's sensor s; gate the
    lost-mover gate (``coupled.LOST_GATE``). For each problem p from target dwell.resume[p]:

    * a started static block with a report: the whitened update with its Jacobian on the block
      and sensor s's biases (``_report_update``); where layout.own_only, the Schmidt update of
      the block alone (``_lowrank_row``: the optimal gain's block rows, the Joseph form for that
      gain; no other state's mean moves);
    * a mover without a report (or not started): mu = c; a started mover with a report: the
      update under each IMM model and the collapse (``_pair_update``), the models' posteriors
      into models, unless the report lies beyond the gate under both IMM models (S over the
      joint state, the block at each model's own prior: the smaller distance, as the decoupled
      oracle's gate; ``_pair_update`` tells from the gains it computes): the problem then stops
      there, nothing changed (the block restarts in Python);
    * a target with a report and no block yet: the problem stops there.

    dwell.stop[p]: the target where problem p stopped (T: it went through); dwell.n_used counts
    the reports of started blocks that updated the biases (a lost mover's included; no
    own-only report), dwell.loglik adds the log-likelihood of those that updated the joint state
    (``JointDwell``)."""
    x, P = states
    xj, Pj, mu, c = models
    block, mover, own_only, started, _ = layout
    z, has, resume, stop, n_used, loglik = dwell
    sensor, ground, roads, R_meas, s = meas
    n = x.shape[1]
    T = block.size
    b0 = 5 * s
    idx = np.empty(7, np.int64)
    for a in range(5):
        idx[2 + a] = b0 + a
    zp = np.empty(3)
    y = np.empty(3)
    Hl = np.empty((3, 7))
    Hl2 = np.empty((2, 3, 7))
    y2 = np.empty((2, 3))
    R2 = np.empty((2, 3, 3))
    for j in range(2):
        for a in range(3):
            for b in range(3):
                R2[j, a, b] = R_meas[a, b]
    w = _measure_scratch()
    PHt, S, Si = np.empty((n, 3)), np.empty((3, 3)), np.empty((3, 3))  # the own-only update's
    K, u = np.empty((n, 3)), np.empty((2, n))  # the own-only update's
    fast = _fast_scratch(n)
    xb_out = np.empty((2, 2))
    Pb_out = np.empty((2, 2, 2))
    w_out = np.empty(2)
    report = PairReport(Hl2, y2, R2)
    post = PairPosterior(xb_out, Pb_out, w_out)
    for p in range(p0, p1):
        stop[p] = T
        if resume[p] > 0 and resume[p] < T:  # after a start in Python: P exactly symmetric again
            _mirror(P[p], n)
        for t in range(resume[p], T):
            i = block[t]
            m = mover[t]
            upd = has[p, t] and started[p, t]
            if m >= 0 and not upd:
                mu[p, m, 0] = c[p, m, 0]
                mu[p, m, 1] = c[p, m, 1]
            if upd:
                own = own_only[p, t]
                n_used[p] += not own
                idx[0] = i
                idx[1] = i + 1
                bias = x[p, b0:b0 + 5]
                if m < 0:
                    _static_measure(x[p, i], x[p, i + 1], ground, sensor, bias, zp, Hl, w)
                    for a in range(3):
                        y[a] = z[p, t, a] - zp[a]
                    y[1] = _wrap(y[1])
                    if own:
                        _lowrank_row(x[p], P[p], idx, Hl, y, R_meas, True, PHt, K, S, Si, u)
                    else:
                        ll = _report_update(x[p], P[p], idx, Hl, y, R_meas, fast, n, True, True)
                        if ll > -np.inf:
                            loglik[p] += ll
                else:
                    for j in range(2):
                        _road_measure(roads, m, xj[p, m, j, 0], xj[p, m, j, 1], sensor, bias, zp, Hl2[j], w)
                        for a in range(3):
                            y2[j, a] = z[p, t, a] - zp[a]
                        y2[j, 1] = _wrap(y2[j, 1])
                    done = _pair_update(x[p], P[p], idx, PairPrior(xj[p, m], Pj[p, m], c[p, m]), report, post, fast,
                                        n, True, gate)
                    if done == PAIR_BEYOND_GATE:  # lost under both models: restart in Python
                        stop[p] = t
                        break
                    if done == PAIR_UPDATED:
                        lw = fast[5]  # ln c_j N(y; 0, S_j), left by _pair_update
                        top = max(lw[0], lw[1])
                        loglik[p] += top + math.log(math.exp(lw[0] - top) + math.exp(lw[1] - top))
                        for j in range(2):
                            mu[p, m, j] = w_out[j]
                            for a in range(2):
                                xj[p, m, j, a] = xb_out[j, a]
                                for b in range(2):
                                    Pj[p, m, j, a, b] = Pb_out[j, a, b]
            elif has[p, t] and not started[p, t]:  # a new block: started in Python
                stop[p] = t
                break


@njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def tracker_updates(states, blocks, links, dwell, sensor, ground, roads, noise, s, n_chunks):  # pragma: no cover
    """``_tracker_updates_problems`` on every problem, in n_chunks chunks of consecutive problems
    run in parallel (as the tracker's phases: ``core.tracking.parallel``; no problem reads
    another's arrays: the same result for any n_chunks)."""
    B = states.x.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _tracker_updates_problems(c * B // n, (c + 1) * B // n, states, blocks, links, dwell, sensor, ground, roads,
                                  noise, s)


@njit(cache=True, nogil=True, error_model="numpy")
def _tracker_updates_problems(p0, p1, states, blocks, links, dwell, sensor, ground, roads, noise, s):
    # pragma: no cover - compiled
    """The measurement tracker's joint updates of a dwell, problems [p0, p1), in place (NumPy reference
    ``CoupledTracker._updates_reference``: one ``point_updates`` / ``road_pair_updates`` call per
    round, the predictions in NumPy).

    states (``JointStates``, (B, n)); blocks (``MoverModels`` over (B, C): each road block's
    model-conditioned states, predicted and updated model probabilities); links
    (``TrackLinks``); dwell (``TrackerDwell``): within each problem the tracks in family order,
    as the reference's rounds (problems are independent); sensor, ground, roads as in
    ``joint_update``; noise (``bundles.NoiseModel``: R_meas and each road's map-error variance,
    added to a road report's R as ``steps.road_predict`` does); s the dwell's sensor. Each
    update is predicted at the current joint estimate (the block, sensor s's biases): a point
    (static track, surveyed location) by ``_static_measure`` and the low-rank update, a road
    track under each IMM model and collapsed; own rows take the Schmidt form (``_lowrank_row``,
    ``_road_pair_row``), the others the whitened one (``_report_update``, ``_pair_update``) on
    the problem's active states [0, ne): the biases, surveyed locations and blocks up to the
    last used one (the free blocks after it are uncorrelated with them: their gains are 0).
    Each problem's P is mirrored before its first update (exactly symmetric)."""
    x, P = states
    xj, Pj, mu, c = blocks
    blk_road, _, _, _, i_block, _, _ = links
    upd, on_survey, own, fam_blk, f_sv, best_rep, z, i_survey, n_fixed = dwell
    R_meas, _, map_var = noise
    tab, off, cnt, length, ds = roads
    R_s = sensor[1]
    n = x.shape[1]
    C = blk_road.shape[1]
    F = upd.shape[1]
    b0 = 5 * s
    idx = np.empty(7, np.int64)
    for a in range(5):
        idx[2 + a] = b0 + a
    zp = np.empty(3)
    y = np.empty(3)
    Hl = np.empty((3, 7))
    Hl2 = np.empty((2, 3, 7))
    y2 = np.empty((2, 3))
    R2 = np.empty((2, 3, 3))
    w = _measure_scratch()
    dd = w[3]
    PHt, K, S, Si, u = np.empty((n, 3)), np.empty((n, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((2, n))
    pair = _pair_scratch(n)
    fast = _fast_scratch(n)
    xb_out = np.empty((2, 2))
    Pb_out = np.empty((2, 2, 2))
    w_out = np.empty(2)
    report = PairReport(Hl2, y2, R2)
    post = PairPosterior(xb_out, Pb_out, w_out)
    for p in range(p0, p1):
        first = True
        for f in range(F):
            if not upd[p, f]:
                continue
            if first:  # the active states; P exactly symmetric
                last = 0
                for cb in range(C):
                    if blk_road[p, cb] > -2:
                        last = cb + 1
                ne = n_fixed + 2 * last
                _mirror(P[p], ne)
                first = False
            if on_survey[p, f]:
                i, wr, cb = i_survey[f_sv[p, f]], -1, -1
            else:
                cb = fam_blk[p, f]
                i, wr = i_block[cb], blk_road[p, cb]
            idx[0] = i
            idx[1] = i + 1
            bias = x[p, b0:b0 + 5]
            zr = z[p, best_rep[p, f]]
            if wr < 0:
                _static_measure(x[p, i], x[p, i + 1], ground, sensor, bias, zp, Hl, w)
                for a in range(3):
                    y[a] = zr[a] - zp[a]
                y[1] = _wrap(y[1])
                if own[p, f]:
                    _lowrank_row(x[p], P[p], idx, Hl, y, R_meas, True, PHt, K, S, Si, u)
                else:
                    _report_update(x[p], P[p], idx, Hl, y, R_meas, fast, ne, False, False)
                continue
            for j in range(2):
                _road_measure(roads, wr, xj[p, cb, j, 0], xj[p, cb, j, 1], sensor, bias, zp, Hl2[j], w)
                for a in range(3):
                    y2[j, a] = zr[a] - zp[a]
                y2[j, 1] = _wrap(y2[j, 1])
                for a in range(3):
                    for b in range(3):
                        R2[j, a, b] = R_meas[a, b]
                if map_var.shape[0] > 0 and map_var[wr] > 0.0:
                    _map_share(tab, off, cnt, length, ds, wr, xj[p, cb, j, 0], R_s, dd, map_var[wr], R2[j])
            prior = PairPrior(xj[p, cb], Pj[p, cb], c[p, cb])
            if own[p, f]:
                ok = _road_pair_row(x[p], P[p], idx, prior, report, True, post, pair)
            else:
                ok = _pair_update(x[p], P[p], idx, prior, report, post, fast, ne, False, np.inf) == PAIR_UPDATED
            if ok:
                for j in range(2):
                    mu[p, cb, j] = w_out[j]
                    for a in range(2):
                        xj[p, cb, j, a] = xb_out[j, a]
                        for b in range(2):
                            Pj[p, cb, j, a, b] = Pb_out[j, a, b]


