"""Track management for a measurement-driven tracker: confirmation, deletion, ambiguity,
static-mover recognition. The rules are array functions over any leading axes (mode, run, track
slot); ``manage``, the tracker's phase, applies them in one compiled pass over the families.

These are the rules the tracker of issue 4 applies after each dwell's association:

* **M-of-N confirmation.** A tentative track is confirmed once at least ``m`` of its last ``n``
  dwells of the sensors that could see it had a report assigned (a hit). It is dropped once it
  can no longer reach ``m`` hits within its first ``n`` chances.
* **Deletion.** A confirmed track is deleted after ``max_misses`` consecutive misses.
* **Ambiguity.** A track's report is ambiguous when the report also lies in another track's
  gate, or the track's gate holds more than one report: such a track is not a fiducial for
  that dwell (paper Sec. 4: only high-confidence tracks feed the bias filter).
* **Static-mover recognition.** A confirmed track is a static mover when the mean of the
  speeds it measured over its last ``window`` updates is consistent with zero (within
  ``k_sigma`` standard errors, and under ``max_speed_mps``).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from core.estimation.results import CONFIRMED, FREE, TENTATIVE
from core.tracking.bundles import ManageOutputs, StatusRule
from core.tracking.parallel import thread_chunks

__all__ = ["CONFIRMED", "FREE", "TENTATIVE", "update_status", "ambiguous_tracks", "recognised_static"]


def _popcount(x: np.ndarray) -> np.ndarray:
    x = x.astype(np.uint64)
    count = np.zeros(x.shape, np.int64)
    while np.any(x):
        count += (x & np.uint64(1)).astype(np.int64)
        x = x >> np.uint64(1)
    return count


def _check_rules(m: int, n: int, max_misses: int) -> None:
    if not 1 <= m <= n <= 63:
        raise ValueError(f"M-of-N: m = {m}, n = {n}: need 1 <= m <= n <= 63")
    if max_misses < 1:
        raise ValueError(f"max_misses = {max_misses}: must be >= 1")


def update_status(status, history, chances, misses, hit, observable, m: int = 3, n: int = 4,
                  max_misses: int = 3):
    """One dwell of M-of-N confirmation and deletion for every track slot.

    status : (...) int, FREE / TENTATIVE / CONFIRMED; history : (...) uint64, bit i set when the
    track had a hit i chances ago; chances : (...) int, chances since the track started;
    misses : (...) int, consecutive misses; hit : (...) bool, a report was assigned this dwell;
    observable : (...) bool, this dwell was a chance for the track (its sensor looked at it).
    Returns new (status, history, chances, misses). Slots that are FREE stay FREE (a new track
    is started by the caller with status TENTATIVE, history 1, chances 1, misses 0).
    """
    _check_rules(m, n, max_misses)
    status = np.asarray(status).copy()
    hit = np.asarray(hit, bool) & observable
    active = (status != FREE) & observable
    mask = np.uint64((1 << n) - 1)
    history = np.where(active, ((history.astype(np.uint64) << np.uint64(1)) | hit.astype(np.uint64)) & mask,
                       history.astype(np.uint64))
    chances = np.where(active, chances + 1, chances)
    misses = np.where(active, np.where(hit, 0, misses + 1), misses)
    hits = _popcount(history)
    tent = active & (status == TENTATIVE)
    confirm = tent & (hits >= m)
    # hits still possible within the first n chances: those already had plus those left
    hopeless = tent & ~confirm & (hits + np.maximum(n - chances, 0) < m)
    status[confirm] = CONFIRMED
    status[hopeless] = FREE
    status[active & (status == CONFIRMED) & (misses >= max_misses)] = FREE
    return status, history, chances, misses


def ambiguous_tracks(in_gate, assign) -> np.ndarray:
    """Which tracks' assigned reports are ambiguous.

    in_gate : (..., T, N) bool, report j lies in track i's gate; assign : (..., T) int, the
    report assigned to each track (-1: none). A track with a report is ambiguous when that
    report is in another track's gate or its own gate holds more than one report; a track
    without a report is not ambiguous (it is simply not a fiducial this dwell).
    Returns (..., T) bool.
    """
    in_gate = np.asarray(in_gate, bool)
    assign = np.asarray(assign)
    has = assign >= 0
    j = np.maximum(assign, 0)
    tracks_per_report = in_gate.sum(axis=-2)  # (..., N)
    shared_report = np.take_along_axis(tracks_per_report, j, axis=-1) > 1
    crowded_gate = in_gate.sum(axis=-1) > 1
    return has & (shared_report | crowded_gate)


def recognised_static(speed_mps, speed_sigma_mps, updated, window: int = 10, k_sigma: float = 3.0,
                      max_speed_mps: float = 1.0) -> np.ndarray:
    """Static-mover recognition from a track's recent speed measurements.

    speed_mps, speed_sigma_mps : (W, ...) a speed the track measured at each of its last W
    updates and its standard deviation (the tracker passes the range-rate residual of a static
    track: the target's radial speed over the ground, zero for a static mover); updated :
    (W, ...) bool, which entries are real updates (newest last). A track is recognised static
    when its last ``window`` entries all exist and their mean is consistent with zero:
    |mean| <= min(k_sigma * sqrt(sum sigma^2) / window, max_speed_mps). The mean over the
    window separates what single entries cannot: a reported mover's radial speed exceeds the
    MDV (2 m/s), the range-rate noise is 2 m/s, and the mean of 10 has 0.63 m/s.
    Returns (...) bool.
    """
    speed = np.asarray(speed_mps, float)
    sig = np.asarray(speed_sigma_mps, float)
    upd = np.asarray(updated, bool)
    if speed.shape[0] < window:
        raise ValueError(f"window = {window}: needs at least that many entries, got {speed.shape[0]}")
    s, g, u = speed[-window:], sig[-window:], upd[-window:]
    mean = s.mean(axis=0)
    sem = np.sqrt((g**2).sum(axis=0)) / window
    return np.all(u, axis=0) & (np.abs(mean) <= np.minimum(k_sigma * sem, max_speed_mps))


@njit(cache=True, error_model="numpy")
def _popcount1(x):  # pragma: no cover - compiled
    """The number of bits set in one uint64."""
    count = 0
    while x:
        count += np.int64(x & np.uint64(1))
        x = x >> np.uint64(1)
    return count


@njit(cache=True, error_model="numpy", parallel=True)
def _manage(window, rule, leaves, families, static_slots, z, ll, srr, outputs, n_chunks):  # pragma: no cover - compiled
    """``_manage_problems`` on every problem b, in n_chunks chunks of consecutive problems run in
    parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = leaves.active.shape[0]
    n = max(1, min(B, n_chunks))
    for c in prange(n):
        _manage_problems(c * B // n, (c + 1) * B // n, window, rule, leaves, families, static_slots, z, ll, srr,
                         outputs)


@njit(cache=True, error_model="numpy")
def _manage_problems(b0, b1, window, rule, leaves, families, static_slots, z, ll, srr,
                     outputs):  # pragma: no cover - compiled
    """The track-management phase of the problems b0 <= b < b1 in one pass (see ``manage``), in place.

    window the range-rate residual window; rule the M-of-N and deletion rules (``StatusRule``).
    leaves, families, static_slots: the pool's (``core.tracking.bundles``; of the static slots,
    the predictions zp_s (B * Ps, 3)); z (B, J, 3) the reports (m, rad, m/s); ll (B, P, J) the
    gate's log-likelihoods (-inf outside); srr (B, P) the range-rate innovation variance
    (m^2/s^2). Outputs (``ManageOutputs``): rep_track_k (B, J) (the best leaves' reports' track
    numbers), best_rep (B, F), used_rep (B, J). Per problem, the same steps in the same order as the NumPy phase:
    ambiguity (``ambiguous_tracks``), static residuals, ``update_status``, families without
    leaves gone, the reports taken.
    """
    m, n, mask, max_misses = rule
    rep_track_k, best_rep, used_rep = outputs
    active, family, report = leaves.active, leaves.family, leaves.report
    f_active, f_best, f_amb, f_status, f_bits, f_chances, f_misses, f_sv, f_uid, f_rn, f_rv, f_rvar = (
        families.f_active, families.f_best, families.f_amb, families.f_status, families.f_bits, families.f_chances,
        families.f_misses, families.f_sv, families.f_uid, families.f_rn, families.f_rv, families.f_rvar)
    zp_s = static_slots.zp_s
    B, P = active.shape
    F = f_active.shape[1]
    J = ll.shape[2]
    Ps = zp_s.shape[0] // B
    n_tracks = np.zeros(J, np.int64)  # tracks whose best leaf's gate holds report j
    n_gate = np.zeros(F, np.int64)  # reports in the best leaf's gate
    has_leaf = np.zeros(F, np.bool_)
    gone = np.zeros(F, np.bool_)
    one = np.uint64(1)
    for b in range(b0, b1):
        n_tracks[:] = 0
        for f in range(F):
            p = f_best[b, f]
            best_rep[b, f] = report[b, p] if p >= 0 else -1
            n_gate[f] = 0
            if f_active[b, f] and p >= 0:
                for j in range(J):
                    if ll[b, p, j] > -np.inf:
                        n_tracks[j] += 1
                        n_gate[f] += 1
        for f in range(F):
            p, r = f_best[b, f], best_rep[b, f]
            # shared-gate ambiguity on the best leaves
            if r >= 0 and (n_tracks[r] > 1 or n_gate[f] > 1):
                f_amb[b, f] = True
            hit = p >= 0 and r >= 0
            if not f_active[b, f]:
                continue
            # static recognition: range-rate residuals of the static best leaves
            if hit and p < Ps:
                slot = f_rn[b, f] % window
                f_rv[b, f, slot] = z[b, r, 2] - zp_s[b * Ps + p, 2]
                f_rvar[b, f, slot] = srr[b, p]
                f_rn[b, f] += 1
            # M-of-N confirmation and deletion (update_status)
            status = f_status[b, f]
            if status == FREE:
                continue
            bits = ((f_bits[b, f] << one) | (one if hit else np.uint64(0))) & mask
            f_bits[b, f] = bits
            chances = f_chances[b, f] + 1
            f_chances[b, f] = chances
            misses = 0 if hit else f_misses[b, f] + 1
            f_misses[b, f] = misses
            if status == TENTATIVE:
                hits = _popcount1(bits)
                if hits >= m:
                    status = CONFIRMED
                elif hits + max(n - chances, 0) < m:
                    status = FREE
            if status == CONFIRMED and misses >= max_misses:
                status = FREE
            f_status[b, f] = status
        # a family without leaves is gone too
        has_leaf[:] = False
        for p in range(P):
            if active[b, p]:
                has_leaf[family[b, p]] = True
        for f in range(F):
            gone[f] = f_active[b, f] and (f_status[b, f] == FREE or not has_leaf[f])
        for p in range(P):
            if active[b, p] and gone[max(family[b, p], 0)]:
                active[b, p] = False
        for f in range(F):
            if gone[f]:
                f_active[b, f] = False
                f_status[b, f] = FREE
                f_best[b, f] = -1
                f_sv[b, f] = -1
        # the reports a track took in the best hypothesis
        for f in range(F):
            if f_active[b, f] and f_best[b, f] >= 0 and best_rep[b, f] >= 0:
                rep_track_k[b, best_rep[b, f]] = f_uid[b, f]
        # a report that some kept branch took does not start a track (it would duplicate that one)
        for p in range(P):
            if active[b, p] and report[b, p] >= 0:
                used_rep[b, report[b, p]] = True


def manage(pool, cfg, z, ll, srr, rep_track_k):
    """The track-management phase after the global hypothesis: ambiguity on the best leaves
    (``ambiguous_tracks``), range-rate residuals of static best leaves, M-of-N confirmation and
    deletion (``update_status``; a hit is a report on the family's leaf in the best global
    hypothesis), families without leaves gone; one compiled pass (``_manage``), in place on the
    pool. Writes each best leaf's report's track number into rep_track_k (B, J).

    Returns (best_rep (B, F) each family's report in the best hypothesis (-1: none),
    used_rep (B, J) the reports some kept branch took)."""
    m, n, max_misses = cfg.confirm_m, cfg.confirm_n, cfg.delete_misses
    _check_rules(m, n, max_misses)
    B, F = pool.f_active.shape
    best_rep = np.empty((B, F), np.int64)
    used_rep = np.zeros((B, z.shape[1]), bool)
    _manage(cfg.static_window, StatusRule(m, n, np.uint64((1 << n) - 1), max_misses), pool.leaves, pool.families,
            pool.static_slots, z, ll, srr, ManageOutputs(rep_track_k, best_rep, used_rep), thread_chunks(B))
    return best_rep, used_rep
