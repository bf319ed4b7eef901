"""Monte-Carlo intervals of the headline figures: a bootstrap over the runs.

A result's headline figure, the time-averaged RMS HTLE of a mode (``Results.mean_rms_htle``),
is computed from R Monte-Carlo runs of one scenario; its sampling uncertainty is that of the
runs. A bootstrap resample draws R runs with replacement (run r taken c_r times) and computes
the figure again exactly as ``mean_rms_htle`` does: at every dwell k of the window the RMS
over the resampled runs (and, for the aggregate, over its targets) of the HTLE,

    rms_k = sqrt( sum_r c_r S_r(k) / sum_r c_r N_r(k) ),

S_r(k) the sum of the squared HTLE of run r's tracks of the target(s) and N_r(k) their
number, then the mean of rms_k over the dwells where some resampled run had a track. The
95 % interval is the 2.5 and 97.5 percentiles of the resampled figures (percentile bootstrap).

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
    from core.evaluation.results import Results

RESAMPLES = 1000
"""Bootstrap resamples of the runs (B)."""
LEVEL = 0.95
"""Coverage of the intervals."""
BOOTSTRAP_STREAM = 0xB0075
"""Mixed with the result's seed into the resamples' generator (a stream of its own, apart from
the simulation's ``default_rng(seed)``)."""
CHUNK_ELEMENTS = 4_000_000
"""Largest resample x dwell x column block computed at once (bounds the memory, 32 MB)."""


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


def time_averaged_rms(S: np.ndarray, N: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The time-averaged RMS of every resample: S, N (K, R, M) as ``squared_sums`` gives them
    (the window's dwells only), weights (B, R). Returns (B, M): the mean over k of
    sqrt(sum_r w_r S_r(k) / sum_r w_r N_r(k)) over the dwells where the denominator is > 0
    (NaN where there is none). With all weights 1 it is ``Results.mean_rms_htle``."""
    K, R, M = S.shape
    B = weights.shape[0]
    out = np.full((B, M), np.nan)
    if B == 0 or K == 0 or M == 0:
        return out
    step = max(1, CHUNK_ELEMENTS // (B * K))
    for m0 in range(0, M, step):
        m1 = min(M, m0 + step)
        s = np.moveaxis(S[:, :, m0:m1], 1, 0).reshape(R, -1)  # (R, K * m)
        n = np.moveaxis(N[:, :, m0:m1], 1, 0).reshape(R, -1)
        num = (weights @ s).reshape(B, K, m1 - m0)
        den = (weights @ n).reshape(B, K, m1 - m0)
        ok = den > 0
        np.divide(num, den, out=num, where=ok)
        np.sqrt(num, out=num)
        num[~ok] = 0.0
        count = ok.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, m0:m1] = np.where(count > 0, num.sum(axis=1) / np.maximum(count, 1), np.nan)
    return out


def percentile_interval(samples, level: float = LEVEL, axis: int = 0):
    """(lo, hi): the percentile interval of bootstrap samples over an axis, ignoring NaN
    resamples (those that drew no run with a track); NaN where no sample is finite (also for
    no samples at all: one run)."""
    a = np.asarray(samples, dtype=float)
    q = [50.0 * (1.0 - level), 50.0 * (1.0 + level)]
    if a.shape[axis] == 0:
        shape = np.delete(np.array(a.shape), axis)
        nan = np.full(tuple(shape), np.nan)[()]
        return nan, nan
    ok = np.isfinite(a)
    if ok.all():
        lo, hi = np.percentile(a, q, axis=axis)
    else:
        a = np.where(ok, a, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices: NaN, as documented
            lo, hi = np.nanpercentile(a, q, axis=axis)
    return lo[()], hi[()]


def paired_ratio_interval(numerator, denominator, level: float = LEVEL) -> tuple[float, float]:
    """Interval of a ratio of two figures from the same resamples: (B,) bootstrap samples of
    numerator and denominator, resample b of both from the same runs."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return percentile_interval(np.asarray(numerator, float) / np.asarray(denominator, float), level)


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
        pct = f"{100 * self.level:g}%"
        return (f"{self.target}: {self.a} vs {self.b}: {self.verdict} ({self.a} - {self.b} = "
                f"{self.difference_m:+.2f} m, {pct} [{self.lo_m:+.2f}, {self.hi_m:+.2f}] m, {self.runs} runs)")


def rank(a: str, b: str, value_a: float, value_b: float, samples_a, samples_b, target: str = "",
         runs: int = 0, level: float = LEVEL) -> Ranking:
    """Rank two figures from their values and paired bootstrap samples (resample i of both from
    the same runs): the interval of samples_a - samples_b."""
    lo, hi = percentile_interval(np.asarray(samples_a, float) - np.asarray(samples_b, float), level)
    return Ranking(a, b, target, float(value_a - value_b), float(lo), float(hi), runs, level)


@dataclass(frozen=True)
class RunBootstrap:
    """Bootstrap resamples of a result's time-averaged RMS HTLE: ``samples`` (B, L, G) for the
    modes and the reported targets followed by their aggregate (B = 0 with one run)."""

    modes: tuple
    targets: tuple
    samples: np.ndarray
    runs: int

    def of(self, mode: str, target: str) -> np.ndarray:
        """(B,) the resampled figures of one mode and target (or the aggregate)."""
        return self.samples[:, self.modes.index(mode), self.targets.index(target)]

    def interval(self, mode: str, target: str, level: float = LEVEL) -> tuple[float, float]:
        lo, hi = percentile_interval(self.of(mode, target), level)
        return float(lo), float(hi)

    def intervals(self, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (L, G): every mode's and target's interval at once."""
        return percentile_interval(self.samples, level)


def bootstrap_rms_htle(res: Results, resamples: int = RESAMPLES) -> RunBootstrap:
    """The bootstrap of ``res.mean_rms_htle`` over its runs, for every mode and reported target
    and the aggregate, from one set of resamples (``bootstrap_rng(res.seed)``)."""
    idx, agg = res.reported_targets
    targets = tuple(res.world.target_names[j] for j in idx) + (agg,)
    L = len(res.mode_names)
    w = resample_weights(res.runs, resamples, bootstrap_rng(res.seed))
    m = window_mask(res.times_s, *res.window())
    if w.shape[0] == 0 or not m.any():
        return RunBootstrap(res.mode_names, targets, np.full((w.shape[0], L, len(targets)), np.nan), res.runs)
    h = res.htle[m][..., idx]  # (K, L, R, T)
    S, N = squared_sums(h, [[j] for j in range(idx.size)] + [np.arange(idx.size)])  # (K, L, R, G)
    K, _, R, G = S.shape
    flat = lambda a: np.moveaxis(a, 1, 2).reshape(K, R, L * G)  # noqa: E731
    samples = time_averaged_rms(flat(S), flat(N), w).reshape(-1, L, G)
    return RunBootstrap(res.mode_names, targets, samples, res.runs)


def rank_modes(res: Results, a: str, b: str, target: str = "all_movers", level: float = LEVEL) -> Ranking:
    """Rank two modes of a result on the time-averaged RMS HTLE of a target (or the aggregate):
    the paired difference a - b over the runs with its bootstrap interval
    (``Results.rms_htle_bootstrap``); "a < b", "a > b" or "unresolved"."""
    boot = res.rms_htle_bootstrap
    if target == "all_movers" and target not in boot.targets:
        target = boot.targets[-1]
    return rank(a, b, res.mean_rms_htle(a, target), res.mean_rms_htle(b, target), boot.of(a, target),
                boot.of(b, target), target, res.runs, level)
