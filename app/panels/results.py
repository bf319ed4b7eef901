"""The Results folder: HTLE plot (with the playback cursor), bias plot, table and downloads, and the
button that opens the expanded plots pane (app/panels/plots_pane.py), which shows large copies of
the same plots drawn from the same PlotSpec."""
from __future__ import annotations

import io
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core import api

from .. import report
from ..text import html_text, md_text
from ..view import View
from .plots_pane import PlotsPane, PlotSpec

# (core.api.BIAS_COMPONENTS name, label, display unit, factor from SI)
COMPONENT_LABELS = (("x_m", "platform east bias", "m", 1.0), ("y_m", "platform north bias", "m", 1.0),
                    ("z_m", "platform up bias", "m", 1.0), ("range_m", "range bias", "m", 1.0),
                    ("azimuth_rad", "azimuth bias", "mrad", 1000.0))
assert tuple(c[0] for c in COMPONENT_LABELS) == api.BIAS_COMPONENTS
ALL_MOVERS = "all movers"
_EMPTY_PLOT = ((np.zeros(2), np.zeros(2)), ({"label": "time (s)"}, {"label": "-", "stroke": "#999"}))
NO_LEGEND = "gmti-no-legend"
"""uPlot series class of a series kept out of the legend: a band's second edge (a band needs two
series; its first edge carries the band's one legend entry). ``PLOT_STYLE`` hides it."""
TABLE_CLASS = "gmti-table"
"""Class of the element around the results table (``PLOT_STYLE`` styles its cells)."""
PLOT_STYLE = (f"<style>.uplot .u-legend .u-series.{NO_LEGEND} {{ display: none; }}"
              f" .{TABLE_CLASS} {{ overflow-x: auto; }}"
              f" .{TABLE_CLASS} table {{ font-size: 11px !important; }}"
              f" .{TABLE_CLASS} td, .{TABLE_CLASS} th {{ padding: 2px 3px !important; white-space: nowrap;"
              " border-left: 1px solid var(--mantine-color-gray-3); }"
              f" .{TABLE_CLASS} th {{ white-space: normal; vertical-align: bottom; }}"
              f" .{TABLE_CLASS} td + td {{ text-align: right; }}</style>")
"""CSS of the plots' legends and the results table (one add_html; a style element applies to
the whole page)."""
PLOT_ASPECT = 1.05
"""Width over height of the plots: the control panel's full width and nearly as tall."""
BOUND_DASH = (6, 4)


def plot_axes(y_label: str) -> tuple:
    """uPlot axes with labels and units: time (s) and y_label."""
    return ({"label": "time (s)"}, {"label": y_label})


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


def paper_settings(scn) -> bool:
    """Whether a scenario has the paper's settings: its values (``api.scenario_values``) are
    those of the paper scenario file as it is now (a moved control, another file: no)."""
    return api.scenario_values(scn) == api.scenario_values(api.load_scenario(api.DEFAULT_SCENARIO))


def _cell(value: float, fmt: str = ".2f") -> str:
    return "–" if not np.isfinite(value) else format(value, fmt)


def _share(value: float) -> str:
    return "–" if not np.isfinite(value) else f"{100 * value:.0f} %"


def unresolved_pairs(res, target: str, order) -> list:
    """The ``Ranking`` of each pair of modes adjacent in ``order`` (both with a figure) whose
    order the paired bootstrap over the runs leaves unresolved (``Results.rank_modes``)."""
    out = []
    for a, b in zip(order[:-1], order[1:], strict=True):
        if np.isfinite(res.mean_rms_htle(a, target)) and np.isfinite(res.mean_rms_htle(b, target)):
            r = res.rank_modes(a, b, target)
            if not r.resolved:
                out.append(r)
    return out


def results_table(res, target: str | None, paper: bool) -> str:
    """Markdown: per mode (lowest RMS HTLE first) the time-averaged RMS HTLE of a mover (None:
    the aggregate of the reported targets) with its 95 % interval, its bound, the consistency
    shares, with a tracker its GOSPA, purity and ID switches, and the paper's Fig. 4 figure
    where ``paper`` (the paper's settings) and the mover is the paper's (``api.figure4_target``);
    then a line for each pair of neighbouring modes whose order is not resolved."""
    agg = res.reported_targets[1]
    tgt = agg if target is None else target
    sm = res.summary()
    row = sm[sm.target == tgt].set_index("mode")
    per_mode = sm[sm.target == agg].set_index("mode")
    tracker = res.scenario.tracker.association != "oracle"
    show_paper = paper and tgt == api.figure4_target(res)
    order = sorted(res.mode_names, key=lambda m: (not np.isfinite(row.rms_htle_m[m]), row.rms_htle_m[m]))
    head = ["mode", "RMS HTLE (m)", "95 % interval (m)", "bound (m)", "track NEES in band", "bias NEES in band"]
    head += ["GOSPA (m)", "purity", "ID switches"] if tracker else []
    head += ["paper Fig. 4 (m)"] if show_paper else []
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for mode in order:  # core's mode names (api.parse_modes): escaped as HTML only
        r, a = row.loc[mode], per_mode.loc[mode]
        cells = [html_text(mode), _cell(r.rms_htle_m), f"{_cell(r.rms_htle_lo_m)}–{_cell(r.rms_htle_hi_m)}",
                 _cell(r.pcrlb_m), _share(a.track_nees_in_band), _share(a.bias_nees_in_band)]
        if tracker:
            cells += [_cell(a.gospa_m), _cell(a.track_purity, ".3f"), _cell(a.identity_switches, ".1f")]
        if show_paper:
            p = api.PAPER_FIGURE4_M.get(mode)
            cells.append(f"≈ {p:g}" if p else "–")
        lines.append("| " + " | ".join(cells) + " |")
    # raw HTML around a markdown table: viser's markdown renders both (a blank line each side)
    caption = f"**RMS HTLE of {md_text(tgt.replace('_', ' '))}**, time-averaged; lowest first."
    return (f'{caption}\n\n<div class="{TABLE_CLASS}">\n\n' + "\n".join(lines) + "\n\n</div>\n\n"
            + _table_notes(res, tgt, order, tracker, paper, show_paper))


def _table_notes(res, tgt: str, order, tracker: bool, paper: bool, show_paper: bool) -> str:
    """The lines under the results table: orders not resolved, then what the columns are."""
    runs = f"{res.runs} run{'' if res.runs == 1 else 's'}"
    notes = []
    for r in unresolved_pairs(res, tgt, order):
        interval = (f"paired 95 % interval [{r.lo_m:+.2f}, {r.hi_m:+.2f}] m" if np.isfinite(r.lo_m)
                    and np.isfinite(r.hi_m) else "no interval")
        notes.append(f"**{html_text(r.a)} and {html_text(r.b)}: order not resolved at {runs}** "
                     f"({html_text(r.a)} − {html_text(r.b)} = {r.difference_m:+.2f} m, {interval}).")
    lo, hi = res.window()
    text = (f"Time-averaged {lo:g}–{hi:g} s over {runs} (seed {res.seed}), association "
            f"{md_text(res.scenario.tracker.association)}. Interval: bootstrap over the runs (BCa). Bound: the "
            f"posterior CRLB of the mode's information set (from the first {min(res.runs, res.PCRLB_MAX_RUNS)} "
            "runs). NEES in band: share of the dwells whose NEES, mean over runs (all movers; bias: of the "
            "dwell's sensor), lies in its 95 % χ² band; about 95 % where the filter's covariance is honest.")
    if tracker:
        text += (f" GOSPA of the mover tracks, c = {api.GOSPA_CUTOFF_M:g} m, p = 2; purity: share of the "
                 "mover tracks' reports from their target; ID switches per run.")
    else:
        text += " Purity and ID switches are 1 and 0 under the oracle association (not shown)."
    if show_paper:
        text += " Paper: its target 3, read off Fig. 4."
    elif paper:
        text += f" The paper's Fig. 4 figures are of {md_text(api.figure4_target(res))}: choose it in \"HTLE of\"."
    return "\n\n".join(notes + [text])


def htle_series(view: View, target: str | None, bounds: bool):
    """(series, data, bands, ymax) of the HTLE plot, the cursor excluded: every mode's RMS curve,
    with bounds each mode's PCRLB as a thin dashed line of its colour, and the focus mode's
    p10-p90 over runs as a band (one legend entry)."""
    t, curves, band = htle_curves(view, target)
    res = view.results
    series, data = [{"label": "time (s)"}], [t]
    for mode, y in curves.items():
        series.append({"label": mode, "stroke": api.mode_style(mode).css, "width": 2})
        data.append(y)
    if bounds:
        lo, hi = res.window()
        m = (res.times_s >= lo) & (res.times_s <= hi)
        name = "all_movers" if target is None else target
        for mode in curves:
            series.append({"label": f"{mode} bound", "stroke": api.mode_style(mode).css, "width": 1,
                           "dash": BOUND_DASH})
            data.append(res.pcrlb_curve(mode, name)[m])
    bands = None
    if band is not None:
        name, p10, p90 = band
        c = api.mode_style(name).css
        series += [{"label": f"{name} p10-p90 of runs", "stroke": c + "55", "width": 1},
                   {"label": f"{name} p10 of runs", "stroke": c + "55", "width": 1, "class": NO_LEGEND}]
        data += [p90, p10]
        bands = ({"series": (len(series) - 2, len(series) - 1), "fill": c + "22"},)
    ymax = max([np.nanmax(y) for y in data[1:] if np.isfinite(y).any()] or [1.0]) * 1.05
    return series, data, bands, float(ymax)


HTLE_TITLE = "HTLE, RMS over runs; dashed: its bound (PCRLB)"
BIAS_TITLE = "bias (run 0): truth, estimate ± 2σ, bound"
CURSOR_SERIES = {"label": "playback time", "stroke": "#444", "width": 1, "dash": (4, 4)}


def htle_spec(view: View, target: str | None, bounds: bool) -> PlotSpec:
    """The HTLE plot (``htle_series``) with the playback cursor as its last series (not drawn
    yet: ``with_cursor`` places it)."""
    series, data, bands, ymax = htle_series(view, target, bounds)
    series.append(dict(CURSOR_SERIES))
    data.append(np.full(data[0].size, np.nan))
    of = ALL_MOVERS if target is None else target
    return PlotSpec(tuple(series), tuple(np.asarray(d, float) for d in data), bands, plot_axes("HTLE (m)"),
                    (0.0, ymax), f"HTLE of **{md_text(of)}**")


def cursor_dwell(spec: PlotSpec, t_s: float) -> int:
    """The index of the first time of the HTLE plot at or after t_s (where the cursor goes)."""
    return int(np.searchsorted(spec.data[0], t_s))


def with_cursor(spec: PlotSpec, i: int) -> PlotSpec:
    """The HTLE plot with its cursor (the last series) at dwell i: a near-vertical stroke from
    the top of the y axis to 0 between dwells i and i + 1 (nothing outside the plotted times)."""
    t = spec.data[0]
    now = np.full(t.size, np.nan)
    if 0 <= i < t.size - 1:
        now[i], now[i + 1] = spec.y_range[1], 0.0
    return spec.with_data(spec.data[:-1] + (now,))


def bias_spec(res, mode: str, sensor: str, component: str) -> PlotSpec:
    """The bias plot: one sensor's bias component (a ``COMPONENT_LABELS`` label) in run 0, its
    truth, the mode's estimate ± 2σ (the filter's claim, shaded; of the first computed mode
    where ``mode`` is not among them) and truth ± 2 × the bound on that component's RMS error
    (the PCRLB's bias block, dashed: where an efficient estimator's error would lie)."""
    labels = [c[1] for c in COMPONENT_LABELS]
    comp, label, unit, factor = COMPONENT_LABELS[labels.index(component)]
    if sensor not in res.sensor_names:
        sensor = res.sensor_names[0]
    shown = mode if mode in res.mode_names else res.mode_names[0]
    t, true, est, sig = res.bias_series(shown, sensor, comp, 0)
    bound = res.pcrlb_bias(shown, sensor, comp) * factor
    true, est, sig = true * factor, est * factor, sig * factor
    data = (t, true, est, est + 2 * sig, est - 2 * sig, true + 2 * bound, true - 2 * bound)
    finite = np.concatenate([d[np.isfinite(d)] for d in data[1:]])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1.0, 1.0)
    pad = 0.05 * (hi - lo or 1.0)
    c = api.mode_style(shown).css
    series = ({"label": "time (s)"}, {"label": f"true {label}", "stroke": "#222", "width": 2},
              {"label": f"estimate ({shown})", "stroke": c, "width": 2},
              {"label": "estimate ± 2σ (the filter's claim)", "stroke": c + "66", "width": 1},
              {"label": "estimate - 2σ", "stroke": c + "66", "width": 1, "class": NO_LEGEND},
              {"label": "truth ± 2 × bound (PCRLB)", "stroke": "#555", "width": 1, "dash": BOUND_DASH},
              {"label": "truth - 2 × bound", "stroke": "#555", "width": 1, "dash": BOUND_DASH,
               "class": NO_LEGEND})
    caption = f"{md_text(label)} of **{md_text(sensor)}**, estimated in **{md_text(shown)}** (run 0)"
    return PlotSpec(series, tuple(np.asarray(d, float) for d in data), ({"series": (3, 4), "fill": c + "22"},),
                    plot_axes(f"{label} ({unit})"), (lo - pad, hi + pad), caption)


@dataclass(frozen=True)
class _Curves:
    """The HTLE plot as last sent: the cursor is the last series of ``spec``, drawn up to its top."""

    spec: PlotSpec
    view: View
    bounds: bool
    """Whether the bounds are drawn (they are once the result's bound is computed)."""


RECORDED_HTLE_NOTE = ("*Recorded data*: the HTLE curves are empty (no truth to measure the track error "
                      "against). The bias plot shows the recording's estimates and their 2σ band (no truth, no "
                      "bound); the bias filter's NIS per dwell and its degrees of freedom (2 × the fiducials) "
                      "are in bias_nees.csv of the zip download.")
"""Under the HTLE plot while a recording's result is shown."""


class ResultsPanel:
    """HTLE of (which mover), the HTLE plot, bias plot and its choices, the table, downloads.

    ``current_view()`` gives the View shown (or None); the dropdowns here redraw their plot
    from it. The HTLE plot's curves as last sent and the cursor's dwell are written by the
    worker (a new result) and read when the playback time moves (playback thread, callbacks):
    guarded by the dashboard's lock, as is every write of the plots (a plot is drawn only from
    the View still shown, so a slow callback never overwrites a newer result's curves).

    ``plots_pane`` is the expanded plots pane ("Expand plots"): each plot's PlotSpec, built
    once, goes to the plot here and to the pane (which draws it while open).
    """

    def __init__(self, gui, server, lock: threading.RLock, scn, current_view: Callable[[], View | None],
                 playback_time: Callable[[], float], report_text: Callable[[], str] = lambda: ""):
        self._server, self._lock = server, lock
        self._current_view, self._playback_time = current_view, playback_time
        self._report_text = report_text  # the teaching panel's HTML, for the report
        self._curves: _Curves | None = None
        self._cursor_i: int | None = None  # the dwell the cursor was last drawn at
        self.plots_pane = PlotsPane(gui, server, lock, style_html=PLOT_STYLE)
        self.plots_pane.add_plot("htle", HTLE_TITLE, plot_axes("HTLE (m)"))
        self.plots_pane.add_plot("bias", BIAS_TITLE, plot_axes("bias"))
        with gui.add_folder("Results"):
            gui.add_html(PLOT_STYLE)
            self.expand_plots = gui.add_button("Expand plots", hint="large copies of the HTLE, bias and NEES plots "
                                                                    "in a window over the map")
            self.expand_plots.on_click(lambda e: self.plots_pane.open())
            self.htle_target = gui.add_dropdown("HTLE of", (ALL_MOVERS,))
            self.htle_target.on_update(lambda e: self._on_target())
            self.htle_plot = gui.add_uplot(*_EMPTY_PLOT, title=HTLE_TITLE,
                                           aspect=PLOT_ASPECT, axes=plot_axes("HTLE (m)"), legend={"live": False},
                                           scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}})
            self.recorded_note = gui.add_markdown(RECORDED_HTLE_NOTE, visible=False)
            self.bias_sensor = gui.add_dropdown("bias of sensor", tuple(s.name for s in scn.sensors))
            self.bias_component = gui.add_dropdown("component", tuple(c[1] for c in COMPONENT_LABELS),
                                                   initial_value="azimuth bias")
            self.bias_mode = gui.add_dropdown("estimated in mode", ("-",))
            for h in (self.bias_sensor, self.bias_component, self.bias_mode):
                h.on_update(lambda e: self.show_bias(self._current_view()))
            self.bias_plot = gui.add_uplot(*_EMPTY_PLOT, title=BIAS_TITLE,
                                           aspect=PLOT_ASPECT, axes=plot_axes("bias"), legend={"live": False},
                                           scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}})
            self.table = gui.add_markdown("")
            gui.add_button("Download results (CSV)").on_click(self.download_csv)
            gui.add_button("Download HTLE plot (PNG)").on_click(self.download_png)
            gui.add_button("Download all result files (zip)").on_click(self.download_zip)
            gui.add_button("Download report (HTML)",
                           hint="one self-contained file: settings, table with intervals, HTLE, bias and NEES "
                                "plots, map, teaching text; opens without the server").on_click(self.download_report)

    def set_scenario(self, scn):
        self.bias_sensor.options = tuple(s.name for s in scn.sensors)

    def show_options(self, view: View):
        """The dropdowns' choices for a new result (movers, modes that estimate biases)."""
        opts = (ALL_MOVERS,) + view.geometry.mover_names
        if self.htle_target.options != opts:
            self.htle_target.options = opts
        sensors = tuple(view.results.sensor_names)  # a recording's are its platform IDs
        if tuple(self.bias_sensor.options) != sensors:
            self.bias_sensor.options = sensors
        est = tuple(m for m in view.results.mode_names if api.parse_modes([m])[0].estimates_bias) or ("-",)
        if self.bias_mode.options != est:
            self.bias_mode.options = est
        if view.request.focus in est:
            self.bias_mode.value = view.request.focus

    def _target(self) -> str | None:
        v = self.htle_target.value
        return None if v == ALL_MOVERS else v

    def _on_target(self):
        """"HTLE of" changed: the plot and the table of that mover."""
        view = self._current_view()
        if view is not None:
            self.show_curves(view)
            self.show_table(view)

    # ------------------------------------------------------------------ HTLE plot

    def show_curves(self, view: View | None):
        """The HTLE curves of a result (the chosen mover's, or of all movers), the focus mode's
        spread over runs (p10-p90), the playback cursor and, once the result's bound is computed
        (``show_table`` computes it), every mode's bound; here and in the plots pane."""
        if view is None:
            return
        bounds = view.results.pcrlb_ready
        spec = htle_spec(view, self._target(), bounds)
        with self._lock, self._server.atomic():
            if view is not self._current_view():
                return  # a newer result came meanwhile: its curves are (being) sent
            self.recorded_note.visible = view.recorded
            self._curves = _Curves(spec, view, bounds)
            self._cursor_i = cursor_dwell(spec, self._playback_time())
            spec = with_cursor(spec, self._cursor_i)
            spec.apply(self.htle_plot)
            self.plots_pane.send("htle", spec)

    def move_cursor(self, t_s: float, force: bool = False):
        """Draw the cursor of the HTLE plot at time t_s (a near-vertical stroke); the curves are
        resent (here and to the open plots pane) only when the cursor moves to another dwell (or
        with force)."""
        with self._lock:
            if self._curves is None:
                return
            i = cursor_dwell(self._curves.spec, t_s)
            if not force and i == self._cursor_i:
                return
            self._cursor_i = i
            data = with_cursor(self._curves.spec, i).data
            self.htle_plot.data = data
            self.plots_pane.send_data("htle", data)

    # ------------------------------------------------------------------ bias plot and table

    def show_bias(self, view: View | None):
        """The bias plot of the sensor, component and mode chosen (``bias_spec``), here and in
        the plots pane."""
        if view is None:
            return
        spec = bias_spec(view.results, self.bias_mode.value, self.bias_sensor.value, self.bias_component.value)
        with self._lock, self._server.atomic():
            if view is not self._current_view():
                return  # a newer result came meanwhile
            spec.apply(self.bias_plot)
            self.plots_pane.send("bias", spec)

    def show_table(self, view: View):
        """The table of the mover "HTLE of" shows (``results_table``); then, the bound being
        computed now, the HTLE plot again with the bounds if it was drawn without them."""
        res = view.results
        content = results_table(res, self._target(), paper_settings(res.scenario))
        with self._lock, self._server.atomic():
            if view is not self._current_view():
                return  # a newer result came meanwhile
            self.table.content = content
            redraw = self._curves is not None and self._curves.view is view and not self._curves.bounds
        if redraw:
            self.show_curves(view)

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

    def download_report(self, event):
        """The shown result as one self-contained HTML file (``app.report``), the teaching text
        included; built outside the lock (a few seconds) from the View shown at the click."""
        view = self._current_view()
        if view is None:
            return
        data = report.report_html(view, report.teaching_markdown(self._report_text()), htle_target=self._target())
        event.client.send_file_download(report.report_file_name(view), data)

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
