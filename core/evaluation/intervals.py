"""Monte-Carlo intervals of the headline figures: a bootstrap over the runs.

A result's headline figure, the time-averaged RMS HTLE of a mode (``Results.mean_rms_htle``),
is computed from R Monte-Carlo runs of one scenario; its sampling uncertainty is that of the
runs. A bootstrap resample draws R runs with replacement (run r taken c_r times) and computes
the figure again exactly as ``mean_rms_htle`` does: at every dwell k of the window the RMS
over the resampled runs (and, for the aggregate, over its targets) of the HTLE,

    rms_k = sqrt( sum_r c_r S_r(k) / sum_r c_r N_r(k) ),

S_r(k) the sum of the squared HTLE of run r's tracks of the target(s) and N_r(k) their
number, then the mean of rms_k over the dwells where some resampled run had a track. The
95 % interval is the BCa interval of the resampled figures (``bca_interval``: the percentile
interval with its levels corrected for the bias and the skew of the figure, the jackknife
over runs giving the skew). The plain percentile interval sits too low here: the RMS over few
runs is biased low (the square root of a noisy mean square) and the resamples once more; on
the paper scenario (600 runs in 20 sets of 30, each set's intervals against the 600 runs'
figure) the percentile interval held the figure in 89 % of the cases, BCa in 93 %.

Ratios and differences between two modes are *paired*: the modes of one result see the same
measurements in each run, so numerator and denominator are taken from the same resamples of
runs (the run-to-run variation the modes share cancels). A ranking of two modes is
*resolved* when the interval of their difference excludes 0, else "unresolved".

With one run there is nothing to resample: every interval is empty (NaN). The resamples
come from a generator seeded by the result's seed (``bootstrap_rng``), so a result's
intervals are reproducible, and two results of the same seed and number of runs (the same
measurements) get the same resamples and can be paired as well.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from core.evaluation.metrics import window_mask

if TYPE_CHECKING:
    from core.evaluation.result_data import ResultData

RESAMPLES = 1000
"""Bootstrap resamples of the runs (B)."""
LEVEL = 0.95
"""Coverage of the intervals."""
BOOTSTRAP_STREAM = 0xB0075
"""Mixed with the result's seed into the resamples' generator (a stream of its own, apart from
the simulation's ``default_rng(seed)``)."""
CHUNK_ELEMENTS = 1_000_000
"""Largest resample x dwell x column block computed at once (4-8 MB: the fastest measured here)."""


def bootstrap_rng(seed: int) -> np.random.Generator:
    """The generator of a result's resamples: seeded by (BOOTSTRAP_STREAM, seed)."""
    return np.random.default_rng([BOOTSTRAP_STREAM, int(seed)])


def resample_weights(runs: int, resamples: int = RESAMPLES, rng=None) -> np.ndarray:
    """(B, R) how often each run is taken in each resample (each row sums to R); (0, R) for
    fewer than two runs, where there is nothing to resample."""
    if runs < 2:
        return np.zeros((0, runs))
    rng = bootstrap_rng(0) if rng is None else rng
    return rng.multinomial(runs, np.full(runs, 1.0 / runs), size=resamples).astype(float)


def squared_sums(htle: np.ndarray, groups) -> tuple[np.ndarray, np.ndarray]:
    """Per dwell, run and group of targets: the sum of the squared HTLE and the number of tracks.

    htle : (K, ..., R, T) HTLE (NaN: no track); groups : sequence of target index arrays.
    Returns S, N of shape (K, ..., R, G), G = len(groups)."""
    h2 = np.square(np.nan_to_num(htle, nan=0.0))
    ok = ~np.isnan(htle)
    S = np.stack([h2[..., np.atleast_1d(g)].sum(axis=-1) for g in groups], axis=-1)
    N = np.stack([ok[..., np.atleast_1d(g)].sum(axis=-1) for g in groups], axis=-1).astype(float)
    return S, N


def time_averaged_rms(S: np.ndarray, N: np.ndarray, weights: np.ndarray, dtype=np.float64) -> np.ndarray:
    """The time-averaged RMS of every resample: S, N (K, R, M) as ``squared_sums`` gives them
    (the window's dwells only), weights (B, R) (a resample: how often it takes each run).
    Returns (B, M): the mean over k of sqrt(sum_r w_r S_r(k) / sum_r w_r N_r(k)) over the
    dwells where the denominator is > 0 (NaN where there is none). With all weights 1 it is
    ``Results.mean_rms_htle``. ``dtype`` is that of the products (float32: twice as fast,
    1e-7 relative, for the resamples). Computed in blocks of dwells and columns of at most
    CHUNK_ELEMENTS resample-dwell-columns."""
    K, R, M = S.shape
    B = weights.shape[0]
    if B == 0 or K == 0 or M == 0:
        return np.full((B, M), np.nan)
    total, count = np.zeros((B, M)), np.zeros((B, M))
    kstep = max(1, min(K, CHUNK_ELEMENTS // B))
    mstep = max(1, CHUNK_ELEMENTS // (B * kstep))
    for k0 in range(0, K, kstep):
        for m0 in range(0, M, mstep):
            ks, ms = slice(k0, k0 + kstep), slice(m0, m0 + mstep)
            t, c = _rms_sums(S[ks, :, ms], N[ks, :, ms], weights, dtype)
            total[:, ms] += t
            count[:, ms] += c
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _rms_sums(S, N, weights, dtype):
    """(B, M) the sums over the block's dwells of the resamples' RMS, and (B, M) the number of
    dwells where it is defined."""
    K, R, M = S.shape
    B = weights.shape[0]
    if (N == N[:, :1]).all():
        # the usual case: every run has as many tracks at a dwell, so the denominator is
        # W N(k) in every resample (W the sum of its weights); S / N goes into the one product
        n = N[:, 0]  # (K, M)
        scale = np.where(n > 0, 1.0 / np.maximum(n, 1), 0.0)
        s = np.moveaxis(S * scale[:, None], 1, 0).reshape(R, -1).astype(dtype)
        q = ((weights / weights.sum(axis=1, keepdims=True)).astype(dtype) @ s).reshape(B, K, M)
        np.sqrt(q, out=q)
        return q.sum(axis=1, dtype=np.float64), np.broadcast_to((n > 0).sum(axis=0), (B, M))
    num = (weights @ np.moveaxis(S, 1, 0).reshape(R, -1)).reshape(B, K, M)
    den = (weights @ np.moveaxis(N, 1, 0).reshape(R, -1)).reshape(B, K, M)
    ok = den > 0
    np.divide(num, den, out=num, where=ok)
    num[~ok] = 0.0
    np.sqrt(num, out=num)
    return num.sum(axis=1), ok.sum(axis=1)


def all_and_leave_one_out_rms(S: np.ndarray, N: np.ndarray) -> np.ndarray:
    """``time_averaged_rms`` with the weights of every run (row 0) and of each leave-one-run-out
    resample (rows 1..R, ``jackknife_weights``), in closed form: a resample that leaves run i
    out has the sums over every run less run i's, so its R rows cost one pass over S and N, not
    R products of R runs (400 runs, 667 dwells, 36 columns: 0.16-0.28 s against 1.5-2.1 s). S, N (K, R, M);
    returns (1 + R, M); equal to the products to rounding (tests/evaluation/test_intervals.py).
    Computed in blocks of dwells of at most CHUNK_ELEMENTS run-dwell-columns."""
    K, R, M = S.shape
    rows = 1 + R if R > 1 else 1
    total, count = np.zeros((rows, M)), np.zeros((rows, M))
    kstep = max(1, CHUNK_ELEMENTS // max(1, R * M))
    for k0 in range(0, K, kstep):
        s, n = S[k0:k0 + kstep], N[k0:k0 + kstep]  # (k, R, M)
        ts, tn = s.sum(axis=1), n.sum(axis=1)  # (k, M): every run
        for row, (num, den) in enumerate([(ts, tn)] + ([(ts[:, None] - s, tn[:, None] - n)] if R > 1 else [])):
            ok = den > 0.5  # counts of tracks: whole numbers
            q = np.divide(num, den, out=np.zeros_like(num), where=ok)
            np.sqrt(np.maximum(q, 0.0, out=q), out=q)  # a difference of sums: never below 0 but by rounding
            at = slice(0, 1) if row == 0 else slice(1, rows)
            total[at] += q.sum(axis=0).reshape(-1, M)
            count[at] += ok.sum(axis=0).reshape(-1, M)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def jackknife_weights(runs: int) -> np.ndarray:
    """(R, R) the leave-one-run-out weights (row i: every run but i), for BCa's acceleration
    (R >= 2)."""
    return 1.0 - np.eye(runs)


def _quantiles(samples: np.ndarray, q) -> np.ndarray:
    """Quantiles q (in [0, 1], an array broadcasting against samples.shape[1:]) of samples over
    axis 0, ignoring NaN, linearly interpolated as ``np.percentile``; NaN where none is finite."""
    srt = np.sort(samples, axis=0)  # NaN last
    n = np.isfinite(samples).sum(axis=0)
    pos = np.clip(np.asarray(q, float), 0.0, 1.0) * np.maximum(n - 1, 0)
    i0 = np.floor(pos).astype(np.int64)
    i1 = np.minimum(i0 + 1, np.maximum(n - 1, 0))
    frac = pos - i0
    take = lambda i: np.take_along_axis(srt, np.broadcast_to(i, srt.shape[1:])[None], axis=0)[0]  # noqa: E731
    with np.errstate(invalid="ignore"):
        v = take(i0) * (1.0 - frac) + take(i1) * frac
    return np.where(n > 0, v, np.nan)


def percentile_interval(samples, level: float = LEVEL) -> tuple:
    """(lo, hi): the percentile interval of bootstrap samples over axis 0, ignoring NaN
    resamples (those that drew no run with a track); NaN where no sample is finite (also for
    no samples at all: one run)."""
    a = np.asarray(samples, dtype=float)
    if a.shape[0] == 0:
        nan = np.full(a.shape[1:], np.nan)[()]
        return nan, nan
    return _quantiles(a, 0.5 * (1.0 - level))[()], _quantiles(a, 0.5 * (1.0 + level))[()]


def bca_interval(point, samples, jackknife, level: float = LEVEL) -> tuple:
    """(lo, hi): the bias-corrected and accelerated (BCa; Efron 1987) bootstrap interval of a
    statistic, vectorised over trailing axes: point (...) its value on all runs, samples
    (B, ...) on the resamples, jackknife (R, ...) on the leave-one-run-out sets.

    The percentile interval's levels alpha/2 and 1 - alpha/2 become
    Phi(z0 + (z0 + z) / (1 - a (z0 + z))) with z0 = Phi^-1(share of resamples below the point,
    ties counted half) the bias correction and a = sum d^3 / (6 (sum d^2)^1.5), d the jackknife
    values' deviations from their mean, the acceleration. The time-averaged RMS over few runs is
    biased low (the square root of a noisy mean square), and its resamples once more; the
    percentile interval then sits too low, BCa corrects it (see README, Figure 4). NaN
    resamples are left out; NaN where none is finite; identical runs give [point, point]."""
    from scipy.special import ndtr, ndtri

    a_s = np.asarray(samples, dtype=float)
    point = np.asarray(point, dtype=float)
    if a_s.shape[0] == 0:
        nan = np.full(a_s.shape[1:], np.nan)[()]
        return nan, nan
    fin = np.isfinite(a_s)
    B = np.maximum(fin.sum(axis=0), 1)
    share = (np.sum(fin & (a_s < point), axis=0) + 0.5 * np.sum(fin & (a_s == point), axis=0)) / B
    z0 = ndtri(np.clip(share, 1.0 / (B + 1), B / (B + 1.0)))
    jk = np.asarray(jackknife, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN jackknife: acceleration 0
        d = np.nanmean(jk, axis=0) - jk
        num, den = np.nansum(d**3, axis=0), 6.0 * np.nansum(d**2, axis=0) ** 1.5
        acc = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        out = []
        for z in (ndtri(0.5 * (1.0 - level)), ndtri(0.5 * (1.0 + level))):
            zz = z0 + z
            out.append(_quantiles(a_s, np.nan_to_num(ndtr(z0 + zz / (1.0 - acc * zz)), nan=0.5)))
    ok = np.isfinite(point)
    return np.where(ok, out[0], np.nan)[()], np.where(ok, out[1], np.nan)[()]


@dataclass(frozen=True)
class Replicates:
    """A statistic on all runs (``point``), on the bootstrap resamples (``samples``, (B, ...))
    and on the leave-one-run-out sets (``jackknife``, (R, ...)), one set of runs for all: the
    ratio or difference of two figures from one result (or two results of the same seed and
    runs, which share the measurements and the resamples) is again one, paired."""

    point: np.ndarray
    samples: np.ndarray
    jackknife: np.ndarray

    def __truediv__(self, other: Replicates) -> Replicates:
        with np.errstate(invalid="ignore", divide="ignore"):
            return Replicates(self.point / other.point, self.samples / other.samples,
                              self.jackknife / other.jackknife)

    def __sub__(self, other: Replicates) -> Replicates:
        return Replicates(self.point - other.point, self.samples - other.samples,
                          self.jackknife - other.jackknife)

    def interval(self, level: float = LEVEL) -> tuple:
        """(lo, hi), the BCa interval (``bca_interval``); NaN with one run."""
        return bca_interval(self.point, self.samples, self.jackknife, level)


def band_verdict(lo: float, hi: float, band_lo: float, band_hi: float) -> str:
    """Where an interval [lo, hi] lies against a band [band_lo, band_hi]: "in" (entirely
    inside), "out" (entirely outside) or "unresolved" (it straddles an edge, or is empty)."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "unresolved"
    if band_lo <= lo and hi <= band_hi:
        return "in"
    if hi < band_lo or lo > band_hi:
        return "out"
    return "unresolved"


@dataclass(frozen=True)
class Ranking:
    """Two modes ranked on the time-averaged RMS HTLE: ``difference_m`` = a - b (all runs) and
    its paired bootstrap interval; ``verdict`` "a < b", "a > b" or "unresolved"."""

    a: str
    b: str
    target: str
    difference_m: float
    lo_m: float
    hi_m: float
    runs: int
    level: float = LEVEL

    @property
    def resolved(self) -> bool:
        return self.verdict != "unresolved"

    @property
    def verdict(self) -> str:
        if self.hi_m < 0:
            return f"{self.a} < {self.b}"
        if self.lo_m > 0:
            return f"{self.a} > {self.b}"
        return "unresolved"

    def __str__(self) -> str:
        interval = (f"{100 * self.level:g}% [{self.lo_m:+.2f}, {self.hi_m:+.2f}] m"
                    if np.isfinite(self.lo_m) and np.isfinite(self.hi_m) else "no interval")
        return (f"{self.target}: {self.a} vs {self.b}: {self.verdict} ({self.a} - {self.b} = "
                f"{self.difference_m:+.2f} m, {interval}, {self.runs} run{'' if self.runs == 1 else 's'})")


def rank(a: str, b: str, rep_a: Replicates, rep_b: Replicates, target: str = "", runs: int = 0,
         level: float = LEVEL) -> Ranking:
    """Rank two figures from their paired replicates (resample i of both from the same runs):
    the BCa interval of a - b."""
    diff = rep_a - rep_b
    lo, hi = diff.interval(level)
    return Ranking(a, b, target, float(diff.point), float(lo), float(hi), runs, level)


@dataclass(frozen=True)
class RunBootstrap:
    """The time-averaged RMS HTLE of a result's modes (L) and reported targets followed by their
    aggregate (G) as ``Replicates``: point (L, G), samples (B, L, G), jackknife (R, L, G);
    B = 0 with one run."""

    modes: tuple
    targets: tuple
    replicates: Replicates
    runs: int

    def of(self, mode: str, target: str) -> Replicates:
        """The replicates of one mode and target (or the aggregate)."""
        li, gi = self.modes.index(mode), self.targets.index(target)
        r = self.replicates
        return Replicates(r.point[li, gi], r.samples[:, li, gi], r.jackknife[:, li, gi])

    def interval(self, mode: str, target: str, level: float = LEVEL) -> tuple[float, float]:
        lo, hi = self.of(mode, target).interval(level)
        return float(lo), float(hi)

    def intervals(self, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (L, G): every mode's and target's interval at once."""
        return self.replicates.interval(level)


def bootstrap_rms_htle(res: ResultData, resamples: int = RESAMPLES) -> RunBootstrap:
    """The bootstrap of ``res.mean_rms_htle`` over its runs, for every mode and reported target
    and the aggregate, from one set of resamples (``bootstrap_rng(res.seed)``)."""
    idx, agg = res.reported_targets
    targets = tuple(res.world.target_names[j] for j in idx) + (agg,)
    L, G, R = len(res.mode_names), len(targets), res.runs
    w = resample_weights(R, resamples, bootstrap_rng(res.seed))
    m = window_mask(res.times_s, *res.window())
    if not m.any():
        nan = np.full((L, G), np.nan)
        return RunBootstrap(res.mode_names, targets, Replicates(
            nan, np.full((w.shape[0], L, G), np.nan), np.full((R, L, G), np.nan)), R)
    h = res.htle[m][..., idx]  # (K, L, R, T)
    S, N = squared_sums(h, [[j] for j in range(idx.size)] + [np.arange(idx.size)])  # (K, L, R, G)
    K = S.shape[0]
    flat = lambda a: np.moveaxis(a, 1, 2).reshape(K, R, L * G)  # noqa: E731
    S, N = flat(S), flat(N)
    exact = all_and_leave_one_out_rms(S, N).reshape(-1, L, G)  # one run: nothing to leave out
    samples = time_averaged_rms(S, N, w, np.float32).reshape(-1, L, G)
    return RunBootstrap(res.mode_names, targets, Replicates(exact[0], samples, exact[1:]), R)


def rank_modes(res: ResultData, a: str, b: str, target: str = "all_movers", level: float = LEVEL) -> Ranking:
    """Rank two modes of a result on the time-averaged RMS HTLE of a target (or the aggregate):
    the paired difference a - b over the runs with its BCa bootstrap interval
    (``Results.rms_htle_bootstrap``); verdict "a < b", "a > b" or "unresolved"."""
    boot = res.rms_htle_bootstrap
    if target in ("all_movers", "all_static"):
        target = boot.targets[-1]
    return rank(a, b, boot.of(a, target), boot.of(b, target), target, res.runs, level)
