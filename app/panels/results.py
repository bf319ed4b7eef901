"""The Results folder: HTLE plot (with the playback cursor), bias plot, table and downloads."""
from __future__ import annotations

import io
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core import api

from ..text import html_text, md_text
from ..view import View

# (core.api.BIAS_COMPONENTS name, label, display unit, factor from SI)
COMPONENT_LABELS = (("x_m", "platform east bias", "m", 1.0), ("y_m", "platform north bias", "m", 1.0),
                    ("z_m", "platform up bias", "m", 1.0), ("range_m", "range bias", "m", 1.0),
                    ("azimuth_rad", "azimuth bias", "mrad", 1000.0))
assert tuple(c[0] for c in COMPONENT_LABELS) == api.BIAS_COMPONENTS
ALL_MOVERS = "all movers"
_EMPTY_PLOT = ((np.zeros(2), np.zeros(2)), ({"label": "time (s)"}, {"label": "-", "stroke": "#999"}))


def row_quantile(a: np.ndarray, q: float) -> np.ndarray:
    """Quantile q of each row of a 2-D array, ignoring NaN (NaN for an all-NaN row).

    Linear interpolation between order statistics, as numpy's default; vectorised, unlike
    np.nanpercentile, which loops over rows when any NaN is present.
    """
    srt = np.sort(a, axis=1)  # NaN sort last
    n = np.sum(np.isfinite(a), axis=1)
    pos = np.clip((n - 1) * q, 0, None)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
    rows = np.arange(a.shape[0])
    frac = pos - lo
    out = srt[rows, lo] * (1 - frac) + srt[rows, hi] * frac
    return np.where(n > 0, out, np.nan)


def htle_curves(view: View, target: str | None):
    """(times, {mode: RMS curve}, (focus, p10, p90) of the focus mode over runs, or None) in the
    averaging window; of one target, or of the reported targets (target None)."""
    res = view.results
    t = res.times_s
    lo, hi = res.window()
    m = (t >= lo) & (t <= hi)
    j = None if target is None else res.target_names.index(target)
    curves = {}
    for li, mode in enumerate(res.mode_names):
        curves[mode] = res.htle_rms_movers[m, li] if j is None else res.htle_rms[m, li, j]
    band = None
    focus = view.request.focus
    if focus in res.mode_names and res.runs >= 5:
        h = res.htle[m, res.mode_names.index(focus)]  # (K, R, T)
        cols = res.reported_targets[0] if j is None else [j]
        with np.errstate(invalid="ignore"):
            per_run = np.sqrt(np.nanmean(h[..., cols] ** 2, axis=-1))  # (K, R)
        if np.isfinite(per_run).any():
            band = (focus, row_quantile(per_run, 0.1), row_quantile(per_run, 0.9))
    return t[m], curves, band


@dataclass(frozen=True)
class _Curves:
    """The HTLE plot's data as last sent: the cursor is the last series, drawn up to ymax."""

    data: tuple
    ymax: float


class ResultsPanel:
    """HTLE of (which mover), the HTLE plot, bias plot and its choices, the table, downloads.

    ``current_view()`` gives the View shown (or None); the dropdowns here redraw their plot
    from it. The HTLE plot's curves as last sent and the cursor's dwell are written by the
    worker (a new result) and read when the playback time moves (playback thread, callbacks):
    guarded by the dashboard's lock, as is every write of the plots (a plot is drawn only from
    the View still shown, so a slow callback never overwrites a newer result's curves).
    """

    def __init__(self, gui, server, lock: threading.RLock, scn, current_view: Callable[[], View | None],
                 playback_time: Callable[[], float]):
        self._server, self._lock = server, lock
        self._current_view, self._playback_time = current_view, playback_time
        self._curves: _Curves | None = None
        self._cursor_i: int | None = None  # the dwell the cursor was last drawn at
        with gui.add_folder("Results"):
            self.htle_target = gui.add_dropdown("HTLE of", (ALL_MOVERS,))
            self.htle_target.on_update(lambda e: self.show_curves(self._current_view()))
            self.htle_plot = gui.add_uplot(*_EMPTY_PLOT, title="HTLE (m), RMS over runs", aspect=1.4,
                                           scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}})
            self.bias_sensor = gui.add_dropdown("bias of sensor", tuple(s.name for s in scn.sensors))
            self.bias_component = gui.add_dropdown("component", tuple(c[1] for c in COMPONENT_LABELS),
                                                   initial_value="azimuth bias")
            self.bias_mode = gui.add_dropdown("estimated in mode", ("-",))
            for h in (self.bias_sensor, self.bias_component, self.bias_mode):
                h.on_update(lambda e: self.show_bias(self._current_view()))
            self.bias_plot = gui.add_uplot(*_EMPTY_PLOT, title="bias: truth, estimate ± 2σ (run 0)", aspect=1.4,
                                           scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}})
            self.table = gui.add_markdown("")
            gui.add_button("Download results (CSV)").on_click(self.download_csv)
            gui.add_button("Download HTLE plot (PNG)").on_click(self.download_png)
            gui.add_button("Download all result files (zip)").on_click(self.download_zip)

    def set_scenario(self, scn):
        self.bias_sensor.options = tuple(s.name for s in scn.sensors)

    def show_options(self, view: View):
        """The dropdowns' choices for a new result (movers, modes that estimate biases)."""
        opts = (ALL_MOVERS,) + view.geometry.mover_names
        if self.htle_target.options != opts:
            self.htle_target.options = opts
        est = tuple(m for m in view.results.mode_names if api.parse_modes([m])[0].estimates_bias) or ("-",)
        if self.bias_mode.options != est:
            self.bias_mode.options = est
        if view.request.focus in est:
            self.bias_mode.value = view.request.focus

    def _target(self) -> str | None:
        v = self.htle_target.value
        return None if v == ALL_MOVERS else v

    # ------------------------------------------------------------------ HTLE plot

    def show_curves(self, view: View | None):
        """The HTLE curves of a result (the chosen mover's, or of all movers), the focus mode's
        spread over runs (p10-p90) and the playback cursor."""
        if view is None:
            return
        t, curves, band = htle_curves(view, self._target())
        series, data = [{"label": "time (s)"}], [t]
        for mode, y in curves.items():
            series.append({"label": mode, "stroke": api.mode_style(mode).css, "width": 2})
            data.append(y)
        bands = None
        if band is not None:
            name, p10, p90 = band
            c = api.mode_style(name).css
            series += [{"label": f"{name} p90 of runs", "stroke": c + "55", "width": 1},
                       {"label": f"{name} p10 of runs", "stroke": c + "55", "width": 1}]
            data += [p90, p10]
            bands = ({"series": (len(series) - 2, len(series) - 1), "fill": c + "22"},)
        ymax = max([np.nanmax(y) for y in data[1:] if np.isfinite(y).any()] or [1.0]) * 1.05
        series.append({"label": "playback time", "stroke": "#444", "width": 1, "dash": (4, 4)})
        data.append(np.full(t.size, np.nan))
        with self._lock, self._server.atomic():
            if view is not self._current_view():
                return  # a newer result came meanwhile: its curves are (being) sent
            self._curves = _Curves(tuple(data), float(ymax))
            self.htle_plot.series = tuple(series)
            self.htle_plot.bands = bands
            self.htle_plot.scales = {"x": {"time": False}, "y": {"auto": False, "range": (0.0, float(ymax))}}
            self.move_cursor(self._playback_time(), force=True)

    def move_cursor(self, t_s: float, force: bool = False):
        """Draw the cursor of the HTLE plot at time t_s (a near-vertical stroke); the curves are
        resent only when the cursor moves to another dwell (or with force)."""
        with self._lock:
            if self._curves is None:
                return
            data = list(self._curves.data)
            t = data[0]
            i = int(np.searchsorted(t, t_s))
            if not force and i == self._cursor_i:
                return
            self._cursor_i = i
            now = np.full(t.size, np.nan)
            if 0 <= i < t.size - 1:
                now[i], now[i + 1] = self._curves.ymax, 0.0
            data[-1] = now
            self.htle_plot.data = tuple(np.asarray(d, float) for d in data)

    # ------------------------------------------------------------------ bias plot and table

    def show_bias(self, view: View | None):
        """One sensor's bias component: truth, and the chosen mode's estimate ± 2σ (run 0)."""
        if view is None:
            return
        res = view.results
        mode, sensor = self.bias_mode.value, self.bias_sensor.value
        labels = [c[1] for c in COMPONENT_LABELS]
        comp, label, unit, factor = COMPONENT_LABELS[labels.index(self.bias_component.value)]
        if sensor not in res.sensor_names:
            sensor = res.sensor_names[0]
        shown = mode if mode in res.mode_names else res.mode_names[0]
        t, true, est, sig = res.bias_series(shown, sensor, comp, 0)
        true, est, sig = true * factor, est * factor, sig * factor
        data = (t, true, est, est + 2 * sig, est - 2 * sig)
        finite = np.concatenate([d[np.isfinite(d)] for d in data[1:]])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1.0, 1.0)
        pad = 0.05 * (hi - lo or 1.0)
        series = ({"label": "time (s)"}, {"label": f"true {label} ({unit})", "stroke": "#222", "width": 2},
                  {"label": f"estimate ({mode})", "stroke": api.mode_style(mode).css, "width": 2},
                  {"label": "+2σ", "stroke": "#999", "width": 1, "dash": (5, 3)},
                  {"label": "-2σ", "stroke": "#999", "width": 1, "dash": (5, 3)})
        with self._lock, self._server.atomic():
            if view is not self._current_view():
                return  # a newer result came meanwhile
            self.bias_plot.series = series
            self.bias_plot.scales = {"x": {"time": False}, "y": {"auto": False, "range": (lo - pad, hi + pad)}}
            self.bias_plot.data = tuple(np.asarray(d, float) for d in data)

    def show_table(self, view: View):
        """Per mode: time-averaged RMS HTLE, GOSPA, purity, ID switches (and the paper's Fig. 4
        figure on the paper scenario)."""
        res = view.results
        paper = Path(str(res.scenario.source_path)).name == api.DEFAULT_SCENARIO.name
        agg = res.reported_targets[1]
        rows = ["| mode | RMS HTLE (m), " + md_text(agg.replace("_", " ")) + " | GOSPA (m) | purity | ID switches"
                + (" | paper Fig. 4 (m) |" if paper else " |"),
                "|---|---|---|---|---|" + ("---|" if paper else "")]
        for mode in res.mode_names:  # core's mode names (api.parse_modes): escaped as HTML only
            tm = res.track_metrics(mode)
            cells = (f"{res.mean_rms_htle(mode, agg):.2f} | {res.mean_gospa(mode):.2f} | {tm['track_purity']:.3f} | "
                     f"{tm['identity_switches']:.1f}")
            if paper:
                p = api.PAPER_FIGURE4_M.get(mode)
                rows.append(f"| {html_text(mode)} | {cells} | {f'≈ {p:g}' if p else '–'} |")
            else:
                rows.append(f"| {html_text(mode)} | {cells} |")
        lo, hi = res.window()
        note = (f"\n\nTime-averaged {lo:g}–{hi:g} s over {res.runs} runs (seed {res.seed}); GOSPA of the mover "
                f"tracks, c = {api.GOSPA_CUTOFF_M:g} m, p = 2, "
                f"association {md_text(res.scenario.tracker.association)}; "
                "purity: share of the mover tracks' reports from their target; ID switches per run.")
        if paper:
            note += " Paper: its target 3, read off Fig. 4."
        self.table.content = "\n".join(rows) + note

    # ------------------------------------------------------------------ downloads (button callbacks)

    def download_csv(self, event):
        view = self._current_view()
        if view is None:
            return
        res = view.results
        summary = res.summary().rename(columns={"rms_htle_m": "time_avg_rms_htle_m"})
        buf = io.StringIO()
        buf.write(f"# gmti-bias results: scenario {res.scenario.info.name}, {res.runs} runs, seed {res.seed}\n")
        buf.write("# time-averaged RMS HTLE per mode and target (window {:g}-{:g} s)\n".format(*res.window()))
        summary.to_csv(buf, index=False)
        buf.write("# HTLE RMS over runs at every dwell\n")
        res.htle_frame().to_csv(buf, index=False)
        event.client.send_file_download("gmti_bias_results.csv", buf.getvalue().encode())

    def download_png(self, event):
        view = self._current_view()
        if view is None:
            return
        buf = io.BytesIO()  # matplotlib writes the PNG straight into memory
        target = self._target()
        view.results.plot_htle(buf, "all_movers" if target is None else target)
        event.client.send_file_download("htle.png", buf.getvalue())

    def download_zip(self, event):
        """The files `gmti-bias run` writes (summary, htle, measurements, tracks, biases, NEES,
        htle.png) and the settings as TOML, in one zip."""
        view = self._current_view()
        if view is None:
            return
        import tempfile
        import zipfile

        res = view.results
        buf = io.BytesIO()
        with tempfile.TemporaryDirectory() as d:
            paths = res.write(d)
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
                for p in paths:
                    zf.write(p, arcname=p.name)
                zf.writestr("settings.toml", api.scenario_to_toml(res.scenario))
        event.client.send_file_download("gmti_bias_results.zip", buf.getvalue())
