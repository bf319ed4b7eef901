"""Track and bias accuracy metrics.

HTLE (horizontal track location error) is the horizontal distance between a track's estimate
and the truth. Both are ground points given by region-frame horizontal coordinates; the
distance is taken in the region frame, which equals the distance in the target's local
horizontal plane to about 1e-4 relative (the frames differ by a rotation of < 1e-3 rad and a
scale of (M + h) / (M + h0) over a ~10 km region), i.e. well under a millimetre at these errors
(checked in tests/test_metrics.py).
"""
from __future__ import annotations

import numpy as np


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


def time_average(curve, times_s, start_s, end_s, axis=0):
    """Mean of a curve over the dwells in [start_s, end_s] (the 'average value' of Fig. 4)."""
    m = window_mask(times_s, start_s, end_s)
    return np.nanmean(np.compress(m, curve, axis=axis), axis=axis)


def nees_band(dof, n_runs, prob=0.95):
    """Two-sided chi-square band for the run-averaged NEES: chi2(dof * n) / n."""
    from scipy.stats import chi2

    lo = chi2.ppf((1 - prob) / 2, dof * n_runs) / n_runs
    hi = chi2.ppf(1 - (1 - prob) / 2, dof * n_runs) / n_runs
    return lo, hi
