"""The tables of a result as NumPy columns (``core.evaluation.columns``; what ``gmti-bias run``
writes, without pandas) and as pandas frames of those columns (imported when a frame is made;
what the pages and the API give): ``X_columns`` and ``X_frame`` for each table.

Every function takes a result (``result_data.ResultData``: what ``core.evaluation.results.Results``
holds) and reads its arrays and figures; none runs an estimation. The Figure 4 table and its
bands, and the notes on the summary, are here too.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from core.evaluation import columns, consistency, intervals
from core.evaluation.metrics import chi2_ppf, nanmax, nanmean, nees_band, window_mask
from core.evaluation.result_metrics import PCRLB_MAX_STATES
from core.models.bias_dynamics import BIAS_COMPONENTS

if TYPE_CHECKING:
    import pandas as pd

    from core.evaluation.result_data import ResultData


def summary_columns(res: ResultData) -> dict[str, np.ndarray]:
    """mode, target, rms_htle_m, rms_htle_lo_m, rms_htle_hi_m, pcrlb_m, runs, association,
    track_purity, gospa_m, ospa_m, identity_switches, false_tracks, missed_share,
    fiducials_from_false_tracks, dropped_tracks, track_nees_in_band,
    track_position_nees_in_band, bias_nees_in_band, tracked_share: one row per mode and moving
    target, plus all_movers; rms_htle_lo_m / _hi_m the 95 % bootstrap interval over the runs
    (``Results.rms_htle_bootstrap``; NaN with one run); pcrlb_m the posterior CRLB of the
    mode's information set, time-averaged like rms_htle_m (``Results.mean_pcrlb``); the
    consistency shares (``consistency.consistency_shares``) on the aggregate rows; the association's figures
    (``Results.track_metrics``; gospa_m and ospa_m time-averaged, mean over runs;
    dropped_tracks: branches or new tracks that found no free slot, all runs) on the
    aggregate rows only; ``tracked_share`` on every row. rms_htle_m and its interval are NaN
    for a target never tracked in the window (``Results.untracked``, ``Results.notes``),
    track_purity where no track took a report."""
    rows = []
    idx, agg = res.reported_targets
    names = [res.world.target_names[j] for j in idx] + [agg]
    dropped = res.est.dropped_tracks
    lo, hi = res.rms_htle_bootstrap.intervals()  # (L, G), G: names
    shares = consistency.consistency_shares(res)
    for li, mode in enumerate(res.mode_names):
        g = res.mean_gospa(mode)
        o = res.mean_gospa(mode, "ospa_m")
        tm = res.track_metrics(mode)
        for gi, tgt in enumerate(names):
            row = {"mode": mode, "target": tgt, "rms_htle_m": res.mean_rms_htle(mode, tgt),
                   "rms_htle_lo_m": float(lo[li, gi]), "rms_htle_hi_m": float(hi[li, gi]),
                   "pcrlb_m": res.mean_pcrlb(mode, tgt), "runs": res.runs,
                   "association": res.scenario.tracker.association}
            agg_row = tgt == agg
            row["track_purity"] = tm["track_purity"] if agg_row else np.nan
            row["gospa_m"] = g if agg_row else np.nan
            row["ospa_m"] = o if agg_row else np.nan
            for key in ("identity_switches", "false_tracks", "missed_share", "fiducials_from_false_tracks"):
                row[key] = tm[key] if agg_row else np.nan
            row["dropped_tracks"] = int(dropped[li]) if agg_row else np.nan
            for key, value in shares[mode].items():
                row[key] = value if agg_row else np.nan
            row["tracked_share"] = res.tracked_share(mode, tgt)
            rows.append(row)
    return columns.columns_of_rows(rows)


def notes(res: ResultData) -> list[str]:
    """One-line notes on the summary for the command line and the page (empty when there
    is nothing to say): a window holding no dwell, the tracker's branches or new tracks
    that found no free slot, targets that never had a track in the window."""
    start, end = res.window()
    if not window_mask(res.times_s, start, end).any():
        return [f"the window {start:g}-{end:g} s holds no dwell: the summary's time averages are empty"]
    lines = []
    if res.pcrlb is None:
        lines.append(f"pcrlb_m left empty: the bound's joint state would exceed {PCRLB_MAX_STATES} states "
                     "(its cost grows as their cube)")
    dropped = res.est.dropped_tracks
    if dropped.any():
        per_mode = ", ".join(f"{mode} {int(n)}" for mode, n in zip(res.mode_names, dropped, strict=True) if n)
        lines.append(f"{int(dropped.sum())} track branches or new tracks found no free slot and were dropped "
                     f"({per_mode}; all runs; tracker.max_tracks = {res.scenario.tracker.max_tracks} per mode "
                     "and run): raise tracker.max_tracks")
    modes_of: dict[str, list[str]] = {}
    for mode, target in res.untracked():
        modes_of.setdefault(target, []).append(mode)
    for target, modes in modes_of.items():
        which = ("any mode" if len(modes) == len(res.mode_names) else
                 ("mode " if len(modes) == 1 else "modes ") + ", ".join(modes))
        lines.append(f"{target}: never tracked in the window {start:g}-{end:g} s ({res.runs} run"
                     f"{'' if res.runs == 1 else 's'}, {which}): tracked_share 0, rms_htle_m left empty")
    return lines


def format_columns(table: dict[str, np.ndarray], float_format=lambda v: f"{v:.2f}") -> str:
    """The columns as a text table without pandas (what ``gmti-bias run`` prints): a header line
    and one line per row, each column right-aligned to its widest cell or header, two spaces
    between columns; floats through float_format and NaN as 'NaN', other values as ``str``."""
    texts = []
    for name, a in table.items():
        a = np.asarray(a)
        if a.dtype.kind == "f":
            cells = ["NaN" if v != v else float_format(v) for v in a.tolist()]
        else:
            cells = [str(v) for v in a.tolist()]
        width = max([len(str(name))] + [len(c) for c in cells])
        texts.append([str(name).rjust(width)] + [c.rjust(width) for c in cells])
    return "\n".join("  ".join(row) for row in zip(*texts, strict=True))


def track_quality_frame(res: ResultData, lost_m: float = 50.0) -> pd.DataFrame:
    """``track_quality_columns`` as a pandas frame."""
    return columns.frame(track_quality_columns(res, lost_m))


def track_quality_columns(res: ResultData, lost_m: float = 50.0) -> dict[str, np.ndarray]:
    """mode, run, target, rms_htle_m, max_htle_m, lost: every reported track of every run over
    the window (start_s..end_s); lost when its HTLE exceeds lost_m there at some dwell (a
    track that left its target: with many movers, RMS figures over all tracks are ruled by
    those, medians and the lost share are not). rms_htle_m and max_htle_m are NaN (lost
    False) for a track that never existed in the window."""
    m = window_mask(res.times_s, *res.window())
    idx = res.reported_targets[0]
    h = res.htle[m][..., idx]  # (K, L, R, T)
    rms_ = np.sqrt(nanmean(h**2, axis=0))  # (L, R, T)
    mx = nanmax(h, axis=0)
    L, R, T = rms_.shape
    li, ri, ti = np.meshgrid(np.arange(L), np.arange(R), np.arange(T), indexing="ij")
    return {
        "mode": np.array(res.mode_names, dtype=object)[li.ravel()], "run": ri.ravel().astype(np.int64),
        "target": np.array(res.world.target_names, dtype=object)[idx][ti.ravel()],
        "rms_htle_m": rms_.ravel(), "max_htle_m": mx.ravel(), "lost": (mx > lost_m).ravel(),
    }


def htle_frame(res: ResultData) -> pd.DataFrame:
    """``htle_columns`` as a pandas frame."""
    return columns.frame(htle_columns(res))


def htle_columns(res: ResultData) -> dict[str, np.ndarray]:
    """time_s, mode, target, htle_rms_m, pcrlb_m: RMS over runs at every dwell of the window
    (time.start_s .. time.end_s), per moving target and for all_movers, and its posterior CRLB
    (``Results.pcrlb``); one block of rows per mode and target."""
    m = window_mask(res.times_s, *res.window())
    t = res.times_s[m]
    blocks = []
    idx, agg = res.reported_targets
    for li, mode in enumerate(res.mode_names):
        for j in idx:
            name = res.world.target_names[j]
            blocks.append({"time_s": t, "mode": mode, "target": name, "htle_rms_m": res.htle_rms[m, li, j],
                           "pcrlb_m": res.pcrlb_curve(mode, name)[m]})
        blocks.append({"time_s": t, "mode": mode, "target": agg, "htle_rms_m": res.htle_rms_movers[m, li],
                       "pcrlb_m": res.pcrlb_curve(mode)[m]})
    return columns.stack_blocks(blocks, HTLE_COLUMNS)


HTLE_COLUMNS = ("time_s", "mode", "target", "htle_rms_m", "pcrlb_m")


def measurements_frame(res: ResultData, run: int = 0) -> pd.DataFrame:
    """``measurements_columns`` as a pandas frame."""
    return columns.frame(measurements_columns(res, run))


def measurements_columns(res: ResultData, run: int = 0) -> dict[str, np.ndarray]:
    """The biased measurement set of one run, with sensor, truth and true bias columns.

    False reports (clutter) have an empty target and no truth (NaN). ``track_<mode>``: the
    track each mode's association updated with the report (-1: none). With gnn / mht the
    numbers are the tracker's own per mode and run; the oracle's track j is target j. Rows
    by time (stable: each dwell's false reports after its target reports)."""
    w, m = res.world, res.meas
    kt, tt = np.nonzero(m.detected[:, run])  # target reports
    kf, jf = np.nonzero(m.false_valid[:, run])  # false reports: no target, no truth
    kk = np.concatenate([kt, kf])
    jj = np.concatenate([tt, w.n_targets + jf])  # the report's index in Measurements.dwell_reports
    z = np.concatenate([m.z_biased[kt, run, tt], m.false_z[kf, run, jf]])
    truth = np.concatenate([w.truth_lla[kt, tt], np.full((kf.size, 3), np.nan)])
    target = np.concatenate([np.array(w.target_names, dtype=object)[tt], np.full(kf.size, "", dtype=object)])
    s = w.dwell_sensor[kk]
    b = m.bias_true[kk, run, s]
    block = {
        "run": run, "time_s": w.dwell_t_s[kk], "sensor": np.array(w.sensor_names, dtype=object)[s],
        "target": target, "range_m": z[:, 0], "azimuth_rad": z[:, 1], "range_rate_mps": z[:, 2],
        "sensor_lat_deg": np.degrees(w.sensor_lla[kk, 0]), "sensor_lon_deg": np.degrees(w.sensor_lla[kk, 1]),
        "sensor_alt_m": w.sensor_lla[kk, 2],
        "target_lat_deg": np.degrees(truth[:, 0]), "target_lon_deg": np.degrees(truth[:, 1]),
        "target_alt_m": truth[:, 2],
        "bias_x_m": b[:, 0], "bias_y_m": b[:, 1], "bias_z_m": b[:, 2],
        "bias_range_m": b[:, 3], "bias_azimuth_rad": b[:, 4],
    }
    # the track each mode's association gave the report (-1: none; the oracle's track j is target j)
    tr = res.est.tracker
    for li, mode in enumerate(res.mode_names):
        block[f"track_{mode}"] = np.where(jj < w.n_targets, jj, -1) if tr is None else tr.report_track[kk, li, run, jj]
    out = columns.stack_blocks([block], block)
    return columns.take_rows(out, np.argsort(out["time_s"], kind="stable"))


TRACKS_COLUMNS = ("run", "time_s", "mode", "target", "est_lat_deg", "est_lon_deg", "true_lat_deg",
                  "true_lon_deg", "htle_m")


def tracks_frame(res: ResultData, run: int = 0) -> pd.DataFrame:
    """``tracks_columns`` as a pandas frame."""
    return columns.frame(tracks_columns(res, run))


def tracks_columns(res: ResultData, run: int = 0) -> dict[str, np.ndarray]:
    """Estimated and true positions of every track of one run, every mode and dwell."""
    w = res.world
    blocks = []
    true_lla = w.truth_lla
    for li, mode in enumerate(res.mode_names):
        valid = res.est.track_valid[:, li, run]
        kk, tt = np.nonzero(valid)
        en = res.est.track_en[kk, li, run, tt]
        lla = w.frame.ground_lla(en)
        blocks.append({
            "run": run, "time_s": w.dwell_t_s[kk], "mode": mode, "target": np.array(w.target_names, dtype=object)[tt],
            "est_lat_deg": np.degrees(lla[:, 0]), "est_lon_deg": np.degrees(lla[:, 1]),
            "true_lat_deg": np.degrees(true_lla[kk, tt, 0]), "true_lon_deg": np.degrees(true_lla[kk, tt, 1]),
            "htle_m": res.htle[kk, li, run, tt],
        })
    return columns.stack_blocks(blocks, TRACKS_COLUMNS)


BIASES_COLUMNS = ("run", "time_s", "mode", "sensor", "component", "true", "estimate", "sigma")


def biases_frame(res: ResultData, run: int = 0) -> pd.DataFrame:
    """``biases_columns`` as a pandas frame."""
    return columns.frame(biases_columns(res, run))


def biases_columns(res: ResultData, run: int = 0) -> dict[str, np.ndarray]:
    """run, time_s, mode, sensor, component, true, estimate, sigma (estimating modes)."""
    w, est = res.world, res.est
    S = w.n_sensors
    blocks = []
    for li, mode in enumerate(est.modes):
        if not mode.estimates_bias:
            continue
        for s in range(S):
            for c, comp in enumerate(BIAS_COMPONENTS):
                blocks.append({
                    "run": run, "time_s": w.dwell_t_s, "mode": mode.name, "sensor": w.sensor_names[s],
                    "component": comp, "true": res.meas.bias_true[:, run, s, c],
                    "estimate": est.bias_est[:, li, run, s, c], "sigma": est.bias_sigma[:, li, run, s, c],
                })
    return columns.stack_blocks(blocks, BIASES_COLUMNS)


NEES_COLUMNS = ("time_s", "mode", "sensor", "nees_mean", "band_lo", "band_hi", "runs", "nis_mean", "nis_dof",
                "nis_band_lo", "nis_band_hi")


def nees_frame(res: ResultData) -> pd.DataFrame:
    """``nees_columns`` as a pandas frame."""
    return columns.frame(nees_columns(res))


def nees_columns(res: ResultData) -> dict[str, np.ndarray]:
    """time_s, mode, sensor, nees_mean, band_lo, band_hi, runs, nis_mean, nis_dof, nis_band_lo,
    nis_band_hi: the bias filter's NEES of the dwell sensor's posterior, averaged over the
    runs, with its two-sided 95% chi-square band; and the NIS of the dwell's compound update
    averaged over the runs that had fiducials, its mean degrees of freedom (2 per fiducial)
    and its 95% band (the sum over those runs is chi-square with the summed dof)."""
    lo, hi = nees_band(5, res.runs)
    blocks = []
    for li, mode in enumerate(res.est.modes):
        if not mode.estimates_bias:
            continue
        # dwells with no fiducial in any run are all-NaN: NaN (empty) means and bands
        n = nanmean(res.est.bias_nees[:, li], axis=1)
        nis = res.est.bias_nis[:, li]
        has = np.isfinite(nis)
        runs_with = has.sum(axis=1)
        dof = np.where(has, 2 * res.est.n_fiducials[:, li], 0).sum(axis=1)
        nis_mean = nanmean(nis, axis=1)
        n_lo = np.where(runs_with > 0, chi2_ppf(0.025, np.maximum(dof, 1)) / np.maximum(runs_with, 1), np.nan)
        n_hi = np.where(runs_with > 0, chi2_ppf(0.975, np.maximum(dof, 1)) / np.maximum(runs_with, 1), np.nan)
        dof_mean = np.where(runs_with > 0, dof / np.maximum(runs_with, 1), np.nan)
        blocks.append({"time_s": res.times_s, "mode": mode.name,
                       "sensor": np.array(res.world.sensor_names, dtype=object)[res.world.dwell_sensor],
                       "nees_mean": n, "band_lo": lo, "band_hi": hi, "runs": res.runs,
                       "nis_mean": nis_mean, "nis_dof": dof_mean, "nis_band_lo": n_lo,
                       "nis_band_hi": n_hi})
    return columns.stack_blocks(blocks, NEES_COLUMNS)


# -- Figure 4 of the paper

PAPER_FIGURE4_M = {
    "no_bias": 2.0, "surveyed": 2.0, "non_surveyed": 5.0, "tracks": 8.0, "bias_comp": 8.0,
}
"""Time-averaged RMS HTLE read off the paper's Figure 4 / Sec. 5 text (m). For ``tracks`` the
paper says "no statistically significant reduction" against bias comp (about 8 m)."""

# Figure 4 bands (issue 2): ratios to the same run's no_bias figure.
BANDS = {
    "no_bias": ("abs", 1.5, 3.5),
    "bias_comp": ("over_no_bias", 2.5, 6.0),
    "surveyed": ("over_no_bias", 0.0, 1.25),
    "non_surveyed": ("over_no_bias", 1.5, 3.5),
    "tracks": ("over_bias_comp", 0.85, np.inf),
}


FIGURE4_COLUMNS = ("target", "mode", "paper_m", "ours_m", "ours_lo_m", "ours_hi_m", "ours_over_no_bias",
                   "ours_over_no_bias_lo", "ours_over_no_bias_hi", "ours_over_bias_comp", "ours_over_bias_comp_lo",
                   "ours_over_bias_comp_hi", "band", "in_band", "band_check")
"""The Figure 4 table's columns (``figure4_table``)."""


def figure4_table(res: ResultData, target: str) -> pd.DataFrame:
    """Per mode: the paper's figure, ours (time-averaged RMS HTLE) with its 95 % interval over
    the runs, ours over no_bias and over bias_comp with their paired intervals (numerator and
    denominator from the same resamples of runs, ``Results.rms_htle_bootstrap``), the band
    (``BANDS``), whether our figure falls in it (``in_band``) and whether the interval decides
    that (``band_check``: "resolved in" / "resolved out" when it lies entirely inside / outside
    the band, "unresolved" when it straddles an edge or is empty, as with one run). ``attrs``
    ``order_ok``: surveyed < non_surveyed < bias_comp on the figures."""
    import pandas as pd

    boot = res.rms_htle_bootstrap
    agg = target in ("all_movers", "all_static")
    rep = {m: boot.of(m, boot.targets[-1] if agg else target) for m in res.mode_names}
    ours = {m: res.mean_rms_htle(m, target) for m in res.mode_names}
    nan3 = (np.nan, np.nan, np.nan)

    def over(mode, base):  # (value, lo, hi) of ours[mode] / ours[base]
        if base not in ours:
            return nan3
        return (ours[mode] / ours[base], *map(float, (rep[mode] / rep[base]).interval()))

    rows = []
    for mode in res.mode_names:
        v = (ours[mode], *map(float, rep[mode].interval()))
        nb, bc = over(mode, "no_bias"), over(mode, "bias_comp")
        kind, lo, hi = BANDS.get(mode, (None, np.nan, np.nan))
        checked, band = {"abs": (v, f"{lo:g}-{hi:g} m"), "over_no_bias": (nb, f"{lo:g}-{hi:g} x no_bias"),
                         "over_bias_comp": (bc, f">= {lo:g} x bias_comp")}.get(kind, (nan3, ""))
        ok = bool(lo <= checked[0] <= hi) if kind else None
        verdict = intervals.band_verdict(checked[1], checked[2], lo, hi) if kind else ""
        rows.append({"target": target, "mode": mode, "paper_m": PAPER_FIGURE4_M.get(mode, np.nan),
                     "ours_m": v[0], "ours_lo_m": v[1], "ours_hi_m": v[2],
                     "ours_over_no_bias": nb[0], "ours_over_no_bias_lo": nb[1], "ours_over_no_bias_hi": nb[2],
                     "ours_over_bias_comp": bc[0], "ours_over_bias_comp_lo": bc[1],
                     "ours_over_bias_comp_hi": bc[2], "band": band, "in_band": ok,
                     "band_check": {"in": "resolved in", "out": "resolved out"}.get(verdict, verdict)})
    df = pd.DataFrame(rows, columns=list(FIGURE4_COLUMNS))
    if {"surveyed", "non_surveyed", "bias_comp"} <= set(ours):
        order_ok = ours["surveyed"] < ours["non_surveyed"] < ours["bias_comp"]
        df.attrs["order_ok"] = order_ok
    return df


def figure4_target(res: ResultData) -> str:
    """The single target of the Figure 4 table: the paper's target-3 where the scenario has a
    moving target of that name, else its first moving target (or the static aggregate)."""
    movers = [res.world.target_names[j] for j in res.world.mover_index]
    if "target-3" in movers:
        return "target-3"
    return movers[0] if movers else res.reported_targets[1]
