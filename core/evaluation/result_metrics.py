"""The figures of one result: time-averaged RMS HTLE, tracked share, GOSPA, the association's
figures, the bias series and NEES, and the posterior CRLB of every mode.

Every function takes the result first (``res``, a ``result_data.ResultData``: what
``core.evaluation.results.Results`` holds, which delegates to these functions and caches the
costly ones: ``htle``, ``pcrlb``, ``gospa``). The array metrics they are built on are in
``metrics``; the bound's computation is ``pcrlb.pcrlb``.
"""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from core.evaluation.metrics import GOSPA_CUTOFF_M, gospa_batch, nanmean, nees_band, rms, time_average, window_mask
from core.models.bias_dynamics import BIAS_COMPONENTS

if TYPE_CHECKING:
    from core.evaluation.result_data import ResultData
    from core.models.world import World

PCRLB_MAX_RUNS = 10
"""Runs the bound is computed from (the first ones)."""
PCRLB_MAX_STATES = 80
"""Largest joint state (biases, used static movers, movers) the bound is computed for."""
GOSPA_MAX_DISTANCES = 20_000_000
"""Largest number of track-truth distances the GOSPA of one result forms."""


def reported_targets(world: World) -> tuple[np.ndarray, str]:
    """Targets the figures are about and the name of their aggregate: the moving targets
    and 'all_movers'; in a scenario without movers, the static movers and 'all_static'."""
    if world.mover_index.size:
        return world.mover_index, "all_movers"
    return world.static_index, "all_static"


def htle_rms_reported(res: ResultData) -> np.ndarray:
    """(K, L) RMS of the HTLE over runs and the reported targets (the moving targets if any)."""
    h = res.htle[..., res.reported_targets[0]]
    K, L = h.shape[:2]
    return rms(np.moveaxis(h, 2, -1).reshape(K, L, -1), axis=-1)


def mean_rms_htle(res: ResultData, mode: str, target: str = "all_movers") -> float:
    """Time-averaged RMS HTLE (m) of a mode for a target or the aggregate ('all_movers'),
    over the window's dwells at which some run had a track; NaN (no warning) for a target
    that never had one there (``tracked_share`` 0, see ``untracked``)."""
    li = res.mode_names.index(mode)
    if target in ("all_movers", "all_static"):
        curve = res.htle_rms_movers[:, li]
    else:
        curve = res.htle_rms[:, li, res.world.target_names.index(target)]
    return float(time_average(curve, res.times_s, *res.window()))


def all_movers_over_median_track(res: ResultData, mode: str, resamples: int = 1000, seed: int = 0) -> dict:
    """How much the worst tracks rule the all-movers figure: the time-averaged RMS HTLE over
    runs and movers (``mean_rms_htle``) over the median, over runs and movers, of each mover
    track's RMS HTLE over the window (``tables.track_quality_columns``' rms_htle_m), with its
    95 % percentile interval from ``resamples`` bootstrap resamples of whole runs (numerator
    and denominator from the same resample; ``default_rng([0xA11, seed])``; NaN with one run).
    dict: ratio, lo, hi, all_movers_m, median_track_m, per_run (R,) each run's ratio alone."""
    from core.evaluation.intervals import percentile_interval

    li = res.mode_names.index(mode)
    h = res.htle[:, li][..., res.reported_targets[0]]  # (K, R, T)
    window = res.window()
    track = np.sqrt(nanmean(h[window_mask(res.times_s, *window)] ** 2, axis=0))  # (R, T)

    def ratio(runs):
        curve = rms(h[:, runs].reshape(h.shape[0], -1), axis=-1)
        allm = float(time_average(curve, res.times_s, *window))
        med = float(np.nanmedian(track[runs])) if np.isfinite(track[runs]).any() else float("nan")
        return allm / med, allm, med

    R = h.shape[1]
    point, allm, med = ratio(np.arange(R))
    lo = hi = float("nan")
    if R >= 2:
        pick = np.random.default_rng([0xA11, int(seed)]).integers(R, size=(resamples, R))
        lo, hi = (float(v) for v in percentile_interval(np.array([ratio(p)[0] for p in pick])))
    per_run = np.array([ratio(np.array([r]))[0] for r in range(R)])
    return {"ratio": point, "lo": lo, "hi": hi, "all_movers_m": allm, "median_track_m": med, "per_run": per_run}


def worst_track_error(res: ResultData, mode: str, run: int = 0) -> dict:
    """The largest HTLE of any reported track of one run over the window, and what the track
    claimed there: dict target, time_s, error_m, claimed_m (sqrt of the trace of its (e, n)
    covariance; the result keeps it for its first runs only: run < covariance runs), and
    since_report_s, the time since the target's last detected report before that dwell (the
    dwell's own counts; inf if none)."""
    li = res.mode_names.index(mode)
    idx = res.reported_targets[0]
    m = window_mask(res.times_s, *res.window())
    h = np.where(m[:, None], res.htle[:, li, run][:, idx], np.nan)  # (K, T)
    if not np.isfinite(h).any():
        raise ValueError(f"mode {mode!r}, run {run}: no track of a reported target in the window")
    k, t = np.unravel_index(np.nanargmax(h), h.shape)
    j = int(idx[t])
    seen = np.flatnonzero(res.meas.detected[: k + 1, run, j])
    P = res.est.track_P_en[k, li, run, j]
    return {"target": res.world.target_names[j], "time_s": float(res.times_s[k]), "error_m": float(h[k, t]),
            "claimed_m": float(np.sqrt(np.trace(P))),
            "since_report_s": float(res.times_s[k] - res.times_s[seen[-1]]) if seen.size else float("inf")}


def tracked_share(res: ResultData, mode: str, target: str = "all_movers") -> float:
    """Share of the window's (start_s..end_s) dwells at which a target had a track, over
    all runs: 1 when tracked throughout, 0 when never (its RMS HTLE is then NaN). For the
    aggregate ('all_movers') over its targets too: 1 - ``track_metrics``' missed_share.
    With gnn / mht "had a track" is a confirmed track assigned to it (``gospa``'s
    assignment). NaN when the window holds no dwell or the aggregate no target."""
    li = res.mode_names.index(mode)
    m = window_mask(res.times_s, *res.window())
    if target in ("all_movers", "all_static"):
        cols = res.reported_targets[0]
    else:
        cols = [res.world.target_names.index(target)]
    return float(nanmean(res.est.track_valid[m][:, li][..., cols]))


def untracked(res: ResultData) -> list[tuple[str, str]]:
    """(mode, target) of every reported target (not the aggregate) that had no track at
    any dwell of the window in any run of that mode: ``tracked_share`` 0, its
    ``rms_htle_m`` in the summary empty (NaN)."""
    idx = res.reported_targets[0]
    m = window_mask(res.times_s, *res.window())
    if not m.any():
        return []
    ever = res.est.track_valid[m].any(axis=(0, 2))  # (L, T)
    return [(mode, res.world.target_names[j]) for li, mode in enumerate(res.mode_names)
            for j in idx if not ever[li, j]]


def gospa_dwells(res: ResultData) -> np.ndarray:
    """The dwells ``gospa`` is evaluated at: all of them, or for a large scenario every n-th
    (n the smallest that keeps the distances under GOSPA_MAX_DISTANCES; 1 for the paper
    scenario; 21 for the dense one at 10 runs of five modes), so its time average is over those.
    With gnn / mht the tracker evaluates it at every dwell."""
    K = res.times_s.size
    if res.est.tracker is not None:
        return np.arange(K)
    per_dwell = len(res.mode_names) * res.runs * res.reported_targets[0].size ** 2
    stride = max(1, int(np.ceil(K * per_dwell / GOSPA_MAX_DISTANCES)))
    return np.arange(0, K, stride)


def gospa(res: ResultData) -> dict:
    """GOSPA (c = metrics.GOSPA_CUTOFF_M, p = 2) of every mode's tracks of the reported
    targets (the movers, as the all_movers figures; see ``reported_targets``) against
    their truth at the dwells ``res.gospa_dwells``: dict of (K', L, R) arrays gospa_m,
    localisation_m, missed, false, ospa_m (metrics.gospa_batch)."""
    if res.est.tracker is not None:  # the tracker's confirmed road tracks at every dwell
        return res.est.tracker.gospa.as_dict()
    idx = res.reported_targets[0]
    ks = res.gospa_dwells
    K, L, R, T = ks.size, len(res.mode_names), res.runs, idx.size
    est = res.est.track_en[ks][:, :, :, idx].reshape(K * L * R, T, 2)
    ok = res.est.track_valid[ks][:, :, :, idx].reshape(K * L * R, T)
    truth = np.repeat(res.world.truth_en_m[ks][:, idx], L * R, axis=0)
    g = gospa_batch(est, ok, truth, np.ones((K * L * R, T), bool), GOSPA_CUTOFF_M)
    return {k: v.reshape(K, L, R) for k, v in g.items()}


def mean_gospa(res: ResultData, mode: str, metric: str = "gospa_m") -> float:
    """Time-averaged (start_s..end_s, over ``gospa_dwells``) GOSPA of a mode, mean over the
    runs (m); ``metric="ospa_m"`` gives the OSPA (same c and p) instead."""
    li = res.mode_names.index(mode)
    return float(time_average(res.gospa[metric][:, li].mean(axis=1), res.times_s[res.gospa_dwells],
                              *res.window()))


def track_metrics(res: ResultData, mode: str) -> dict:
    """The association's figures for a mode, over the window (start_s..end_s), mean over runs:

    ``track_purity``: share of the mover tracks' reports that came from their most frequent
    target (1 for the oracle, whose track j takes only target j's reports);
    ``identity_switches``: changes of a mover's track per run; ``false_tracks``: confirmed
    tracks on no target (time average); ``missed_share``: share of mover-dwells without a
    track; ``fiducial_updates``, ``fiducials_from_false_reports``,
    ``fiducials_from_false_tracks``: fiducial uses in the bias filter (all runs), and of
    those, on a false report or on a track whose most frequent source is clutter.
    """
    li = res.mode_names.index(mode)
    idx = res.reported_targets[0]
    missed = 1.0 - tracked_share(res, mode)  # NaN: no dwell or no target
    tr = res.est.tracker
    if tr is None:
        return {"track_purity": 1.0, "identity_switches": 0.0, "false_tracks": 0.0, "missed_share": missed,
                "fiducial_updates": int(res.est.n_fiducials[:, li].sum()), "fiducials_from_false_reports": 0,
                "fiducials_from_false_tracks": 0}
    purity = float(nanmean(tr.purity[li]))  # NaN: no track took a report
    return {"track_purity": purity,
            "identity_switches": float(tr.identity_switches[li][:, idx].sum(axis=1).mean()),
            "false_tracks": float(time_average(tr.false_tracks[:, li].mean(axis=1), res.times_s,
                                               *res.window())),
            "missed_share": missed,
            "fiducial_updates": int(tr.fiducial_updates[li]),
            "fiducials_from_false_reports": int(tr.fiducials_from_false_reports[li]),
            "fiducials_from_false_tracks": int(tr.fiducials_from_false_tracks[li])}


def bias_series(res: ResultData, mode: str, sensor: str, component: str, run: int = 0):
    """(times_s, true, estimate, sigma) of one bias component of one sensor in one run (SI units).

    For a mode that estimates nothing, estimate and sigma are NaN."""
    s = res.world.sensor_names.index(sensor)
    c = BIAS_COMPONENTS.index(component)
    li = res.mode_names.index(mode)
    true = res.meas.bias_true[:, run, s, c]
    if not res.est.modes[li].estimates_bias:
        nan = np.full_like(true, np.nan)
        return res.times_s, true, nan, nan
    return res.times_s, true, res.est.bias_est[:, li, run, s, c], res.est.bias_sigma[:, li, run, s, c]


def bias_nees(res: ResultData, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Run-averaged NEES of the bias filter at each dwell in the window, and (lo, hi) band."""
    li = res.mode_names.index(mode)
    m = window_mask(res.times_s, *res.window())
    n = res.est.bias_nees[m, li]
    return nanmean(n, axis=1), np.array(nees_band(5, res.runs))  # NaN: no run had a fiducial


# -- the posterior CRLB (``pcrlb.pcrlb``) of a result

def pcrlb(res: ResultData):
    """The posterior CRLB of every mode's information set (``evaluation.pcrlb.PCRLB``) from
    the first ``PCRLB_MAX_RUNS`` runs (the bound depends on a run only through its detections
    and true bias; about 1 s for the paper's five modes at 10 runs), or None when its joint
    state would exceed ``PCRLB_MAX_STATES`` (its cost grows as the cube of the states: the
    dense grid's 100 movers would take minutes)."""
    from core.evaluation.pcrlb import pcrlb as bound

    w = res.world
    U = min(res.scenario.fiducials.static_movers_used, w.static_index.size)
    if 5 * w.n_sensors + 2 * U + 2 * w.mover_index.size > PCRLB_MAX_STATES:
        return None
    n = min(res.runs, PCRLB_MAX_RUNS)
    m = res.meas
    if n < m.n_runs:
        m = dataclasses.replace(m, **{f.name: (getattr(m, f.name)[:n] if f.name == "survey_en_m"
                                               else getattr(m, f.name)[:, :n]) for f in dataclasses.fields(m)})
    return bound(w, m, res.scenario, res.est.modes)


def pcrlb_curve(res: ResultData, mode: str, target: str = "all_movers") -> np.ndarray:
    """(K,) the bound on the RMS HTLE of a target (or of the reported targets) at every dwell."""
    li = res.mode_names.index(mode)
    if res.pcrlb is None:
        return np.full(res.times_s.size, np.nan)
    if target in res.world.target_names:
        return res.pcrlb.htle_m[:, li, res.world.target_names.index(target)]
    return res.pcrlb.htle_reported_m[:, li]


def pcrlb_bias(res: ResultData, mode: str, sensor: str, component: str) -> np.ndarray:
    """(K,) the bound on the RMS error of one bias component (``BIAS_COMPONENTS``) of one
    sensor after every dwell (SI units: m, or rad for the azimuth), the bias block of the
    mode's bound (``PCRLB.bias``): 0 where the biases are known (no_bias), NaN when the
    bound is not computed (``res.pcrlb`` None)."""
    li = res.mode_names.index(mode)
    if res.pcrlb is None:
        return np.full(res.times_s.size, np.nan)
    return res.pcrlb.bias[:, li, res.world.sensor_names.index(sensor), BIAS_COMPONENTS.index(component)]


def mean_pcrlb(res: ResultData, mode: str, target: str = "all_movers") -> float:
    """The bound time-averaged over the window as ``mean_rms_htle`` averages the HTLE (m)."""
    return float(time_average(pcrlb_curve(res, mode, target), res.times_s, *res.window()))
