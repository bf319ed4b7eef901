"""Track management for a measurement-driven tracker: confirmation, deletion, ambiguity,
static-mover recognition. Arrays over any leading axes (mode, run, track slot); no loops.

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

from core.estimation.results import CONFIRMED, FREE, TENTATIVE

__all__ = ["CONFIRMED", "FREE", "TENTATIVE", "update_status", "ambiguous_tracks", "recognised_static"]


def _popcount(x: np.ndarray) -> np.ndarray:
    x = x.astype(np.uint64)
    count = np.zeros(x.shape, np.int64)
    while np.any(x):
        count += (x & np.uint64(1)).astype(np.int64)
        x = x >> np.uint64(1)
    return count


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
    if not 1 <= m <= n <= 63:
        raise ValueError(f"M-of-N: m = {m}, n = {n}: need 1 <= m <= n <= 63")
    if max_misses < 1:
        raise ValueError(f"max_misses = {max_misses}: must be >= 1")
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


def manage(pool, cfg, z, ll, srr, rep_track_k):
    """The track-management phase after the global hypothesis: ambiguity on the best leaves,
    range-rate residuals of static best leaves, M-of-N confirmation and deletion (a hit is a
    report on the family's leaf in the best global hypothesis), families without leaves gone.
    Writes each best leaf's report's track number into rep_track_k (B, J).

    Returns (best_rep (B, F) each family's report in the best hypothesis (-1: none),
    used_rep (B, J) the reports some kept branch took)."""
    Ps = pool.Ps
    B, F = pool.f_active.shape
    f_best, f_active = pool.f_best, pool.f_active
    has_best = f_best >= 0
    best_p = np.maximum(f_best, 0)
    best_rep = np.where(has_best, np.take_along_axis(pool.report, best_p, axis=1), -1)  # (B, F)
    # shared-gate ambiguity on the best leaves
    in_gate = np.take_along_axis(ll, best_p[..., None], axis=1) > -np.inf  # (B, F, J)
    in_gate &= (f_active & has_best)[..., None]
    pool.f_amb |= ambiguous_tracks(in_gate, best_rep)
    # static recognition: range-rate residuals of the static best leaves
    st_upd = has_best & (best_rep >= 0) & (f_best < Ps) & f_active
    if st_upd.any():
        bb, ff = np.nonzero(st_upd)
        pp = f_best[bb, ff]
        v = z[bb, best_rep[bb, ff], 2] - pool.zp_s[bb * Ps + pp, 2]
        slot = pool.f_rn[bb, ff] % cfg.static_window
        pool.f_rv[bb, ff, slot] = v
        pool.f_rvar[bb, ff, slot] = srr[bb, pp]
        pool.f_rn[bb, ff] += 1
    hit = has_best & (best_rep >= 0)
    pool.f_status, pool.f_bits, pool.f_chances, pool.f_misses = update_status(
        pool.f_status, pool.f_bits, pool.f_chances, pool.f_misses, hit, f_active, cfg.confirm_m, cfg.confirm_n,
        cfg.delete_misses)
    # a family without leaves is gone too
    active, family = pool.active, pool.family
    has_leaf = np.zeros((B, F), bool)
    bb, pp = np.nonzero(active)
    has_leaf[bb, family[bb, pp]] = True
    gone = f_active & ((pool.f_status == FREE) | ~has_leaf)
    if gone.any():
        kill = gone[np.arange(B)[:, None], np.maximum(family, 0)] & active
        active &= ~kill
        f_active &= ~gone
        pool.f_status[gone] = FREE
        f_best[gone] = -1
        pool.f_sv[gone] = -1
    # the reports a track took in the best hypothesis
    bb, ff = np.nonzero(f_active & (f_best >= 0) & (best_rep >= 0))
    rep_track_k[bb, best_rep[bb, ff]] = pool.f_uid[bb, ff]
    # a report that some kept branch took does not start a track (it would duplicate that one)
    used_rep = np.zeros((B, z.shape[1]), bool)
    bb, pp = np.nonzero(active & (pool.report >= 0))
    used_rep[bb, pool.report[bb, pp]] = True
    return best_rep, used_rep
