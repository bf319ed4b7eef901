"""Consistency of the covariances a run reports: the tracks' and the bias filters' NEES against
their 95% chi-square bands, per mode.

A filter is consistent when its NEES, averaged over n independent Monte-Carlo runs, lies in
the band chi2_{n dof}(0.025, 0.975) / n at about 95% of the time steps (Bar-Shalom, Li and
Kirubarajan, *Estimation with Applications to Tracking and Navigation*, Sec. 5.4.2). Above the
band the filter claims more than it knows: its ellipses are too small.

Per target, then over the targets. The band holds for independent samples: the runs are, the
targets of one run are not where a bias is estimated (every track of a sensor carries the same
bias error; in the coupled modes the static movers' errors correlate at ~0.37 on the paper file).
So the in-band, above-99.9 % and below-band shares (``nees_figures``, ``consistency_shares``)
test each target's NEES averaged over the runs against the band of its run count, and count the
(dwell, target) pairs. Pooling runs *and* targets into one mean against the band of their total
count would call an honest estimator overconfident: errors drawn from the coupled estimator's
own joint covariance land in that pooled band at 74 % of the dwells (static movers,
non_surveyed@coupled), against 95 % per target (tests/evaluation/test_consistency.py shows the
effect on constructed correlated samples). The medians (``median_over_dof``) and the series of
``track_nees.csv`` are the mean over runs and targets: an unbiased estimate of the dof whatever
the correlation; that file's band columns are the pooled band, exact only where the targets'
errors are independent (``no_bias``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from core.evaluation import columns
from core.evaluation.metrics import chi2_ppf, nanmean, window_mask

if TYPE_CHECKING:
    import pandas as pd

    from core.evaluation.result_data import ResultData

TRACK_NEES_COLUMNS = ("time_s", "mode", "targets", "state", "nees_mean", "dof", "band_lo", "band_hi", "samples")

# (targets, state, which array, dof)
_TRACK_STATES = (("movers", "s, s_dot", "track_nees", 2), ("movers", "s", "track_nees_position", 1),
                 ("static_movers", "e, n", "track_nees", 2))


def averaged_band(dof: int, n):
    """The two-sided 95% band of the mean of n independent chi2(dof) values: chi2_{n dof} / n
    (NaN where n = 0)."""
    n = np.asarray(n)
    safe = np.maximum(n, 1)
    lo = np.where(n > 0, chi2_ppf(0.025, dof * safe) / safe, np.nan)
    hi = np.where(n > 0, chi2_ppf(0.975, dof * safe) / safe, np.nan)
    return lo, hi


def _track_series(res: ResultData, li: int, targets: str, array: str):
    """(mean NEES (K,), samples (K,)) of a mode's tracks of one target class, over runs and targets."""
    idx = res.world.mover_index if targets == "movers" else res.world.static_index
    nees = getattr(res.est, array)[:, li][:, :, idx].reshape(res.times_s.size, -1)  # (K, R * n)
    n = np.isfinite(nees).sum(axis=1)
    return nanmean(nees, axis=1), n


def track_nees_frame(res: ResultData) -> pd.DataFrame:
    """``track_nees_columns`` as a pandas frame."""
    return columns.frame(track_nees_columns(res))


def track_nees_columns(res: ResultData) -> dict[str, np.ndarray]:
    """time_s, mode, targets, state, nees_mean, dof, band_lo, band_hi, samples: every mode's track
    NEES in its own filter state, averaged over the runs and the targets of a class (movers:
    (s, s_dot) on the road, 2 dof, and the position s alone, 1 dof; static movers: (e, n), 2 dof),
    with the 95% band of that average (``samples`` values averaged)."""
    blocks = []
    for li, mode in enumerate(res.mode_names):
        for targets, state, array, dof in _TRACK_STATES:
            if not (res.world.mover_index if targets == "movers" else res.world.static_index).size:
                continue
            mean, n = _track_series(res, li, targets, array)
            lo, hi = averaged_band(dof, n)
            blocks.append({"time_s": res.times_s, "mode": mode, "targets": targets, "state": state,
                           "nees_mean": mean, "dof": dof, "band_lo": lo, "band_hi": hi, "samples": n})
    return columns.stack_blocks(blocks, TRACK_NEES_COLUMNS)


def share_in_band(mean, lo, hi, mask) -> float:
    """Share of the masked time steps with a defined mean whose mean lies in [lo, hi] (NaN: none)."""
    ok = mask & np.isfinite(mean) & np.isfinite(lo)
    if not ok.any():
        return float("nan")
    return float(((mean[ok] >= lo[ok]) & (mean[ok] <= hi[ok])).mean())


def per_target_shares(nees, dof: int, mask) -> dict[str, float]:
    """Shares of the masked (dwell, target) pairs whose NEES, averaged over the runs, lies in its
    95 % band (``in_band``), above its 99.9 % bound (``above_999``) or below the band (``below``);
    ``nees`` is (K, R, targets), the band that of each pair's count of finite runs (see the
    module docstring for why per target). NaN where no pair is defined."""
    nees = np.asarray(nees, float)
    n = np.isfinite(nees).sum(axis=1)  # (K, targets)
    mean = nanmean(nees, axis=1)
    ok = np.asarray(mask, bool)[:, None] & (n > 0) & np.isfinite(mean)
    if not ok.any():
        return dict.fromkeys(("in_band", "above_999", "below"), float("nan"))
    lo, hi = averaged_band(dof, n)
    safe = np.maximum(n, 1)
    hi999 = chi2_ppf(0.999, dof * safe) / safe
    mo, lo_, hi_, h9 = mean[ok], lo[ok], hi[ok], hi999[ok]
    return {"in_band": float(((mo >= lo_) & (mo <= hi_)).mean()), "above_999": float((mo > h9).mean()),
            "below": float((mo < lo_).mean())}


SHARE_COLUMNS = ("track_nees_in_band", "track_position_nees_in_band", "bias_nees_in_band")


def consistency_shares(res: ResultData) -> dict[str, dict[str, float]]:
    """Per mode: the share of the window's dwells at which the run-averaged NEES lies in its 95%
    band: the movers' tracks in their full state (``track_nees_in_band``, (s, s_dot)) and in
    position alone (``track_position_nees_in_band``, s), and the bias filter of the dwell's
    sensor (``bias_nees_in_band``); NaN where the mode has no such NEES."""
    m = window_mask(res.times_s, *res.window())
    out = {}
    for li, mode in enumerate(res.est.modes):
        row = dict.fromkeys(SHARE_COLUMNS, float("nan"))
        if res.world.mover_index.size:
            for col, array, dof in (("track_nees_in_band", "track_nees", 2),
                                    ("track_position_nees_in_band", "track_nees_position", 1)):
                nees = getattr(res.est, array)[:, li][:, :, res.world.mover_index]
                row[col] = per_target_shares(nees, dof, m)["in_band"]
        if mode.estimates_bias:
            b = res.est.bias_nees[:, li]
            n = np.isfinite(b).sum(axis=1)
            row["bias_nees_in_band"] = share_in_band(nanmean(b, axis=1), *averaged_band(5, n), m)
        out[mode.name] = row
    return out


def nees_figures(res: ResultData) -> dict[str, dict[str, dict[str, float]]]:
    """Per mode and tracked state, the window's figures of the run-averaged track NEES
    (``track_nees_columns``): ``median_over_dof`` (the median over the dwells of the mean NEES,
    over its degrees of freedom: 1 for an honest filter), ``in_band`` (share of the dwells in the
    95 % band), ``above_999`` (share above the 99.9 % bound of that mean: overconfident beyond
    the noise) and ``below`` (share below the band: underconfident). States: ``movers (s, s_dot)``,
    ``movers (s)`` and ``static_movers (e, n)``."""
    return nees_figures_of(res.times_s, window_mask(res.times_s, *res.window()), res.mode_names,
                           res.world.mover_index, res.world.static_index, res.est.track_nees,
                           res.est.track_nees_position)


def nees_figures_of(times_s, window, mode_names, mover_index, static_index, track_nees, track_nees_position):
    """``nees_figures`` of NEES arrays (K, L, R, T) given whole: e.g. runs of independent worlds
    stacked along the run axis (``api.model_motion_consistency``)."""
    out = {}
    arrays = {"track_nees": track_nees, "track_nees_position": track_nees_position}
    for li, mode in enumerate(mode_names):
        row = {}
        for targets, state, array, dof in _TRACK_STATES:
            idx = mover_index if targets == "movers" else static_index
            if not idx.size:
                continue
            nees = arrays[array][:, li][:, :, idx]  # (K, R, targets)
            pooled = nanmean(nees.reshape(len(times_s), -1), axis=1)
            ok = window & np.isfinite(pooled)
            if not ok.any():
                continue
            row[f"{targets} ({state})"] = {"median_over_dof": float(np.median(pooled[ok]) / dof),
                                           **per_target_shares(nees, dof, window)}
        out[mode] = row
    return out
