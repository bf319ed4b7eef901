"""Track and bias accuracy metrics.

HTLE (horizontal track location error) is the horizontal distance between a track's estimate
and the truth. Both are ground points given by region-frame horizontal coordinates; the
distance is taken in the region frame, which equals the distance in the target's local
horizontal plane to about 1e-4 relative (the frames differ by a rotation of < 1e-3 rad and a
scale of (M + h) / (M + h0) over a ~10 km region), i.e. well under a millimetre at these errors
(checked in tests/test_metrics.py).
"""
from __future__ import annotations

import functools

import numpy as np
from numba import njit

from core.kernels.bundles import kernel_array
from core.tracking.assignment import assign_batch, assign_one


def htle_m(track_x, track_valid, truth_en_m):
    """HTLE per dwell, mode, run and target.

    track_x : (K, L, R, T, >=2); track_valid : (K, L, R, T); truth_en_m : (K, T, 2)
    Returns (K, L, R, T), NaN where no track exists yet.
    """
    d = track_x[..., :2] - truth_en_m[:, None, None]
    h = np.hypot(d[..., 0], d[..., 1])
    return np.where(track_valid, h, np.nan)


def rms(a, axis):
    """Root mean square over an axis, ignoring NaN (NaN where all are NaN)."""
    with np.errstate(invalid="ignore"):
        n = np.sum(~np.isnan(a), axis=axis)
        s = np.nansum(np.square(a), axis=axis)
        return np.where(n > 0, np.sqrt(s / np.maximum(n, 1)), np.nan)


def window_mask(times_s, start_s, end_s):
    t = np.asarray(times_s)
    return (t >= start_s) & (t <= end_s)


def nanmean(a, axis=None):
    """Mean ignoring NaN, NaN where there is nothing to average (all NaN, or an empty axis).

    The same numbers as ``np.nanmean`` (it also sums with the NaN set to 0 and divides by
    the count) without its "Mean of empty slice" RuntimeWarning: a target that never had a
    track has an all-NaN HTLE curve, and its average is then simply empty.
    """
    a = np.asarray(a, dtype=float)
    ok = ~np.isnan(a)
    n = np.sum(ok, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sum(np.where(ok, a, 0.0), axis=axis)
        return np.where(n > 0, s / np.maximum(n, 1), np.nan)[()]


def nanmax(a, axis=None):
    """Maximum ignoring NaN, NaN where there is nothing to compare (no RuntimeWarning)."""
    a = np.asarray(a, dtype=float)
    ok = ~np.isnan(a)
    if a.size == 0:  # np.max of an empty axis raises; nothing to compare: NaN
        return np.full(np.sum(ok, axis=axis).shape, np.nan)[()]
    return np.where(np.any(ok, axis=axis), np.max(np.where(ok, a, -np.inf), axis=axis), np.nan)[()]


def time_average(curve, times_s, start_s, end_s, axis=0):
    """Mean of a curve over the dwells in [start_s, end_s] (the 'average value' of Fig. 4),
    ignoring NaN (dwells without a track); NaN, without a warning, where nothing is left."""
    m = window_mask(times_s, start_s, end_s)
    return nanmean(np.compress(m, curve, axis=axis), axis=axis)


def chi2_ppf(q, dof):
    """The chi-square quantile: ``scipy.stats.chi2.ppf(q, dof)`` to the bit, without importing
    ``scipy.stats`` (about 0.4 s, most of ``gmti-bias run``'s fixed cost once): the same
    ``2 * gammaincinv(dof / 2, q)`` that ``chi2._ppf`` evaluates, with ``ppf``'s edges (0 at
    q = 0, inf at q = 1, NaN for q outside [0, 1] or dof <= 0). Each distinct (q, dof) pair is
    evaluated once, through a memo when there are at most ``_PPF_MEMO_SIZE`` of them: the
    consistency tables ask for the same few bands over (dwell, target) arrays, many times (44
    calls, 0.34 s of ``gammaincinv`` at large dof, per table at 100 runs)."""
    q, dof = np.asarray(q, dtype=float), np.asarray(dof, dtype=float)
    qb, db = np.broadcast_arrays(q, dof)
    if q.ndim == 0:  # one quantile (the bands): the distinct dof alone, a 1-D unique (~20x faster)
        d, inverse = np.unique(db.ravel(), return_inverse=True)
        pairs = np.stack([np.full_like(d, float(q)), d], axis=1)
    else:
        pairs, inverse = np.unique(np.stack([qb.ravel(), db.ravel()], axis=1), axis=0, return_inverse=True)
    if len(pairs) <= _PPF_MEMO_SIZE:
        values = np.array([_chi2_ppf_memo(float(a), float(b)) for a, b in pairs], dtype=float)
    else:
        values = _chi2_ppf(pairs[:, 0], pairs[:, 1])
    return values[inverse.ravel()].reshape(qb.shape)[()]


_PPF_MEMO_SIZE = 256


@functools.lru_cache(maxsize=4096)
def _chi2_ppf_memo(q: float, dof: float) -> float:
    return float(_chi2_ppf(np.asarray(q), np.asarray(dof)))


def _chi2_ppf(q, dof):
    from scipy.special import gammaincinv

    ok = (dof > 0) & (q >= 0) & (q <= 1)
    with np.errstate(invalid="ignore"):
        x = 2 * gammaincinv(np.where(ok, dof, 1) / 2, np.where(ok, q, 0.5))
    x = np.where(q == 0, 0.0, np.where(q == 1, np.inf, x))
    return np.where(ok, x, np.nan)[()]


def nees_band(dof, n_runs, prob=0.95):
    """Two-sided chi-square band for the run-averaged NEES: chi2(dof * n) / n."""
    lo = chi2_ppf((1 - prob) / 2, dof * n_runs) / n_runs
    hi = chi2_ppf(1 - (1 - prob) / 2, dof * n_runs) / n_runs
    return lo, hi


def gospa(est_en, truth_en, c_m: float, p: float = 2.0) -> dict:
    """GOSPA with alpha = 2 (Rahmathullah, Garcia-Fernandez, Svensson 2017) of one time step.

    est_en : (N, 2) estimated positions; truth_en : (M, 2) true positions (m); c_m > 0 the
    cut-off; p >= 1. The metric is

        d = ( min_gamma sum_{(i,j) in gamma} d(x_i, y_j)^p + c^p / 2 (N + M - 2 |gamma|) )^(1/p)

    over assignments gamma of pairs closer than c. Returns a dict: ``gospa_m`` (d),
    ``localisation_m`` ((sum over assigned pairs of d^p)^(1/p)), ``missed`` (truths left
    unassigned) and ``false`` (estimates left unassigned); d^p = localisation^p +
    c^p / 2 (missed + false).
    """
    est_en = np.asarray(est_en, float).reshape(1, -1, 2)
    truth_en = np.asarray(truth_en, float).reshape(1, -1, 2)
    g = gospa_batch(est_en, np.ones(est_en.shape[:2], bool), truth_en, np.ones(truth_en.shape[:2], bool), c_m, p)
    return {"gospa_m": float(g["gospa_m"][0]), "localisation_m": float(g["localisation_m"][0]),
            "missed": int(g["missed"][0]), "false": int(g["false"][0])}


def ospa(est_en, truth_en, c_m: float, p: float = 2.0) -> float:
    """OSPA (Schuhmacher, Vo, Vo 2008) of one time step, in metres.

    For |X| = m <= n = |Y|: ( (min_pi sum_i min(d(x_i, y_pi(i)), c)^p + c^p (n - m)) / n )^(1/p);
    0 when both sets are empty, c when one is.
    """
    if not c_m > 0 or not p >= 1:
        raise ValueError(f"ospa: c_m = {c_m!r} must be > 0 and p = {p!r} >= 1")
    est_en = np.asarray(est_en, float).reshape(-1, 2)
    truth_en = np.asarray(truth_en, float).reshape(-1, 2)
    m, n = sorted((est_en.shape[0], truth_en.shape[0]))
    if n == 0:
        return 0.0
    if m == 0:
        return float(c_m)
    cost = np.minimum(np.linalg.norm(est_en[:, None] - truth_en[None], axis=-1), c_m) ** p
    col = assign_batch(cost[None])[0]
    paired = col >= 0
    return float(((cost[np.flatnonzero(paired), col[paired]].sum() + c_m**p * (n - m)) / n) ** (1.0 / p))


GOSPA_CUTOFF_M = 50.0
"""GOSPA cut-off c used in the results tables (m): ten times the RMS error of a good track
here, small against the targets' separation."""


def gospa_batch(est_en, est_ok, truth_en, truth_ok, c_m: float = GOSPA_CUTOFF_M, p: float = 2.0) -> dict:
    """:func:`gospa` for a batch of time steps / runs at once (compiled).

    est_en : (B, N, 2), est_ok : (B, N) bool; truth_en : (B, M, 2), truth_ok : (B, M) bool.
    Returns a dict of (B,) arrays: gospa_m, localisation_m, missed, false, and ospa_m.

    OSPA (Schuhmacher, Vo, Vo 2008; :func:`ospa`) comes from the same assignment: with
    N estimates and M truths, n = max(N, M), the optimal OSPA assignment pairs what GOSPA
    pairs (closer than c) and pads with pairs that cost c^p each, so
    n OSPA^p = GOSPA^p + c^p / 2 |N - M| (0 when both sets are empty).

    Only pairs closer than c can lower the metric (a pair at or beyond c costs c^p, as a miss
    plus a false track), so where those pairs form a matching (no estimate near two truths,
    no truth near two estimates: the usual case) taking all of them is optimal and the
    assignment is skipped; the other problems are solved as ``assignment.assign_batch``
    solves them (``gospa_pairs``, one compiled loop over the problems).
    """
    if not c_m > 0 or not p >= 1:
        raise ValueError(f"gospa: c_m = {c_m!r} must be > 0 and p = {p!r} >= 1")
    # one specialisation of the kernel whatever the inputs' layout (``kernel_array``)
    est_en, truth_en = kernel_array(est_en, np.shape(est_en)), kernel_array(truth_en, np.shape(truth_en))
    est_ok, truth_ok = kernel_array(est_ok, np.shape(est_ok), bool), kernel_array(truth_ok, np.shape(truth_ok), bool)
    B = est_en.shape[0]
    loc = np.zeros(B)
    n_close = np.zeros(B, np.int64)
    gospa_pairs(est_en, est_ok, truth_en, truth_ok, float(c_m), float(p), loc, n_close)
    return gospa_finish(loc, n_close, est_ok.sum(axis=1), truth_ok.sum(axis=1), c_m, p)


def gospa_finish(loc, n_close, n_est, n_truth, c_m: float, p: float) -> dict:
    """:func:`gospa_batch`'s dict from each problem's sum of the close pairs' d^p (loc), their
    number, and the numbers of estimates and truths."""
    missed = n_truth - n_close
    false = n_est - n_close
    total = loc + c_m**p / 2.0 * (missed + false)
    n_max = np.maximum(n_est, n_truth)
    ospa_p = (total + c_m**p / 2.0 * np.abs(n_est - n_truth)) / np.maximum(n_max, 1)
    return {"gospa_m": total ** (1.0 / p), "localisation_m": loc ** (1.0 / p), "missed": missed, "false": false,
            "ospa_m": np.where(n_max > 0, ospa_p, 0.0) ** (1.0 / p)}


@njit(cache=True, error_model="numpy")
def _pow(x, p):  # pragma: no cover - compiled
    """x^p with NumPy's bits for p = 1 and 2 (its ``**`` fast paths: x itself, x * x); other p by
    libm's pow, which may differ from NumPy's own pow in the last bit."""
    if p == 2.0:
        return x * x
    return x if p == 1.0 else x**p


@njit(cache=True, error_model="numpy")
def gospa_pairs(est_en, est_ok, truth_en, truth_ok, c_m, p, loc, n_close):  # pragma: no cover - compiled
    """For each problem b, the sum of d^p over GOSPA's pairs closer than c (added to loc[b], in
    the order of the estimates) and their number (added to n_close[b]); shapes as
    :func:`gospa_batch`'s. Raises ValueError on a NaN distance that needs the assignment."""
    B, N, M = est_en.shape[0], est_en.shape[1], truth_en.shape[1]
    d = np.empty((N, M))
    cost = np.empty((N, M))
    col = np.empty(N, np.int64)
    rows = np.empty(N, np.int64)
    cols = np.empty(M, np.int64)
    u = np.full(N, np.inf)
    n_row, n_col = np.empty(N, np.int64), np.empty(M, np.int64)
    for b in range(B):
        n_row[:] = 0
        n_col[:] = 0
        matching = True
        for i in range(N):
            for j in range(M):
                dx, dy = est_en[b, i, 0] - truth_en[b, j, 0], est_en[b, i, 1] - truth_en[b, j, 1]
                d[i, j] = np.sqrt(dx * dx + dy * dy)
                if est_ok[b, i] and truth_ok[b, j] and d[i, j] < c_m:
                    n_row[i] += 1
                    n_col[j] += 1
                    matching &= n_row[i] <= 1 and n_col[j] <= 1
        if matching:  # every near pair is taken
            for i in range(N):
                for j in range(M):
                    if est_ok[b, i] and truth_ok[b, j] and d[i, j] < c_m:
                        loc[b] += _pow(d[i, j], p)
                        n_close[b] += 1
            continue
        for i in range(N):
            for j in range(M):
                x = d[i, j] if est_ok[b, i] and truth_ok[b, j] else c_m
                if np.isnan(x):
                    raise ValueError("gospa: NaN distance")
                cost[i, j] = _pow(min(x, c_m), p)
                d[i, j] = x
        assign_one(cost, est_ok[b], truth_ok[b], u, col, rows, cols)
        for i in range(N):
            if col[i] >= 0 and d[i, col[i]] < c_m:
                loc[b] += _pow(d[i, col[i]], p)
                n_close[b] += 1


def track_purity(report_label, track_id, n_tracks: int | None = None) -> dict:
    """Track purity from the reports each track was updated with.

    report_label : (K, ..., N) int, the true target of each track's report at each dwell
    (-1 for a false report); track_id : same shape, the track it was assigned to (-1: none).
    Leading axes other than the first (dwells) are batches (mode, run) scored separately.
    Purity of a track = share of its reports that come from its most frequent target (false
    reports count against it). Returns a dict: ``purity`` (..., n_tracks) per track (NaN for a
    track without reports) and ``overall`` (...), the reports from each track's majority
    target over all its reports.
    """
    report_label = np.asarray(report_label)
    track_id = np.asarray(track_id)
    if report_label.shape != track_id.shape:
        raise ValueError(f"report_label {report_label.shape} and track_id {track_id.shape} must have one shape")
    n_tracks = int(track_id.max(initial=-1)) + 1 if n_tracks is None else n_tracks
    n_labels = int(report_label.max(initial=-1)) + 2  # slot 0: false reports
    batch = report_label.shape[1:-1]
    lab = np.moveaxis(report_label, 0, -2).reshape(-1, report_label.shape[0] * report_label.shape[-1])
    trk = np.moveaxis(track_id, 0, -2).reshape(lab.shape)
    B = lab.shape[0]
    counts = np.zeros((B, max(n_tracks, 1), n_labels), np.int64)
    b, i = np.nonzero(trk >= 0)
    np.add.at(counts, (b, trk[b, i], lab[b, i] + 1), 1)
    total = counts.sum(axis=-1)
    majority = counts[..., 1:].max(axis=-1) if n_labels > 1 else np.zeros_like(total)
    with np.errstate(invalid="ignore", divide="ignore"):
        purity = np.where(total > 0, majority / np.maximum(total, 1), np.nan)
        overall = majority.sum(axis=-1) / np.maximum(total.sum(axis=-1), 1)
    return {"purity": purity[:, :n_tracks].reshape(batch + (n_tracks,)), "overall": overall.reshape(batch)}


def identity_switches(assigned_track) -> np.ndarray:
    """Identity switches per truth: how often the track assigned to a target changes.

    assigned_track : (K, ..., T) int, the track assigned to each target at each dwell (by a
    track-to-truth assignment such as GOSPA's; -1 for none). A switch is a dwell where a
    target's track differs from the last track it had (gaps without a track do not count).
    Returns (..., T) int.
    """
    a = np.asarray(assigned_track)
    K = a.shape[0]
    last = np.full(a.shape[1:], -1)
    switches = np.zeros(a.shape[1:], np.int64)
    for k in range(K):  # over dwells only
        cur = a[k]
        switches += (cur >= 0) & (last >= 0) & (cur != last)
        last = np.where(cur >= 0, cur, last)
    return switches


def assign_tracks_to_truth(est_en, est_ok, truth_en, truth_ok, c_m: float = GOSPA_CUTOFF_M, p: float = 2.0):
    """Track-to-truth assignment of a batch of time steps (GOSPA's: min sum of min(d, c)^p).

    est_en (B, N, 2), est_ok (B, N); truth_en (B, M, 2), truth_ok (B, M). Returns (B, M) int:
    the track assigned to each truth, -1 where none is within c_m; the HTLE of a truth is then
    the distance to that track (for a tracker whose track numbers carry no truth label).
    """
    est_en = np.asarray(est_en, float)
    truth_en = np.asarray(truth_en, float)
    d = np.linalg.norm(truth_en[:, :, None, :2] - est_en[:, None, :, :2], axis=-1)  # (B, M, N)
    col = assign_batch(np.minimum(d, c_m) ** p, truth_ok, est_ok)
    b, i = np.nonzero(col >= 0)
    far = d[b, i, col[b, i]] >= c_m
    col[b[far], i[far]] = -1
    return col


def lesson_dwell(res, mode: str, time_s: float | None = None, run: int = 0) -> int | None:
    """The dwell a one-dwell walk-through shows (the teaching panel, ``joint_dwell``): the one
    nearest time_s (default: the middle of the averaging window) at which the mode took at least
    one fiducial in run ``run`` and the dwell's sensor had a dwell before; None if none has."""
    if mode not in res.mode_names:
        return None
    t = res.times_s
    if time_s is None:
        time_s = 0.5 * sum(res.window())
    li = res.mode_names.index(mode)
    sensor = res.world.dwell_sensor
    first = np.array([np.flatnonzero(sensor == s)[0] if (sensor == s).any() else -1
                      for s in range(res.world.n_sensors)])
    ok = (res.est.n_fiducials[:, li, run] > 0) & (np.arange(t.size) != first[sensor]) & (np.arange(t.size) > 0)
    if not ok.any():
        return None
    cand = np.flatnonzero(ok)
    return int(cand[np.argmin(np.abs(t[cand] - time_s))])
