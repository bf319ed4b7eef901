"""The Consistency folder: NEES over time with its 95 % bands, and the observability report.

Is a filter's covariance honest? Its NEES, averaged over the Monte-Carlo runs, lies in the
95 % chi-square band about 95 % of the time when it is (``core.evaluation.consistency``); above
the band the filter claims more than it knows. The plot shows one mode's track NEES (movers,
(s, s_dot) on the road, mean over runs and movers) and each sensor's bias NEES (5 biases, mean
over runs, at that sensor's dwells), each with its band shaded (a linear axis: uPlot draws a NaN, a dwell of the other
sensor, as a joined line there, and as a drop to the bottom on a log axis). The bars show,
per sensor, the observability report (``Results.observability_frame``): along each direction of
the bias space, the posterior over the prior sigma the filter claims, and the actual error
over the runs along the same direction.
"""
from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from core import api

from ..drawing import SENSOR_COLOURS, css
from ..text import html_text, md_text
from ..view import View
from .plots_pane import PlotsPane, PlotSpec
from .results import NO_LEGEND, PLOT_ASPECT, plot_axes

TRACK_STATE = {"movers": "s, s_dot", "static_movers": "e, n"}
"""The state of a target class whose track NEES is plotted (``Results.track_nees_frame``)."""
BIAS_BAND_COLOUR = "#777777"
NEES_TITLE = "NEES, mean over runs, and 95 % bands (y cut at the 95th percentile)"
_EMPTY = ((np.zeros(2), np.ones(2)), ({"label": "time (s)"}, {"label": "-", "stroke": "#999"}))


def nees_figures_text(res, mode: str) -> str:
    """The plotted track NEES in figures (``core.api.track_nees_figures``: median over its dof,
    the shares in the band and above the 99.9 % bound), and why the movers' curve spikes."""
    rows = api.track_nees_figures(res).get(mode, {})
    lines = [f"- {md_text(state)}: median {f['median_over_dof']:.2f} x its dof, in band at {f['in_band']:.0%} "
             f"of the dwells, above the 99.9 % bound at {f['above_999']:.0%}" for state, f in rows.items()]
    if not lines:
        return ""
    return ("**Track NEES over the window** (" + md_text(mode) + ")\n\n" + "\n".join(lines) + "\n\n"
            "The movers' curve spikes where a mover changes speed: the road filter's IMM (derived from the "
            "scenario's legs and ramps) believes a speed change only after a few reports and is overconfident "
            "until then; between the changes its median sits at its dof (docs/consistency.md).")


def nees_series(res, mode: str):
    """(series, data, bands, (0, top)) of the NEES plot of a mode over the window: the
    track NEES of the movers (of the static movers in a scenario without movers) and its band,
    each sensor's bias NEES (estimating modes) and the bias band (the same for every sensor)."""
    lo_s, hi_s = res.window()
    t_all = res.times_s
    m = (t_all >= lo_s) & (t_all <= hi_s)
    series, data, bands = [{"label": "time (s)"}], [t_all[m]], []
    colour = api.mode_style(mode).css
    tf = res.track_nees_frame()
    tf = tf[tf["mode"] == mode]
    for targets, state in TRACK_STATE.items():
        f = tf[(tf["targets"] == targets) & (tf["state"] == state)]
        if len(f):
            break
    if len(f):
        word = targets.replace("_", " ")
        series += [{"label": f"track NEES ({word}, {state})", "stroke": colour, "width": 2},
                   {"label": f"track NEES 95 % band ({int(f['dof'].iloc[0])} dof)", "stroke": colour + "55",
                    "width": 1},
                   {"label": "track band low", "stroke": colour + "55", "width": 1, "class": NO_LEGEND}]
        data += [f["nees_mean"].to_numpy()[m], f["band_hi"].to_numpy()[m], f["band_lo"].to_numpy()[m]]
        bands.append({"series": (len(series) - 2, len(series) - 1), "fill": colour + "22"})
    nf = res.nees_frame()
    nf = nf[nf["mode"] == mode]
    if len(nf):
        sensor_of = nf["sensor"].to_numpy()
        nees = nf["nees_mean"].to_numpy()
        for s, sensor in enumerate(res.sensor_names):
            # the sensor's dwells only; the line spans the other sensors' dwells
            series.append({"label": f"bias NEES, {sensor}", "stroke": css(SENSOR_COLOURS[s % len(SENSOR_COLOURS)]),
                           "width": 1.5, "spanGaps": True})
            data.append(np.where(sensor_of == sensor, nees, np.nan)[m])
        series += [{"label": "bias NEES 95 % band (5 dof)", "stroke": BIAS_BAND_COLOUR + "88", "width": 1},
                   {"label": "bias band low", "stroke": BIAS_BAND_COLOUR + "88", "width": 1, "class": NO_LEGEND}]
        data += [nf["band_hi"].to_numpy()[m], nf["band_lo"].to_numpy()[m]]
        bands.append({"series": (len(series) - 2, len(series) - 1), "fill": BIAS_BAND_COLOUR + "22"})
    data = [np.asarray(d, float) for d in data]
    return series, data, tuple(bands), (0.0, nees_top(data, bands))


def nees_spec(res, mode: str) -> PlotSpec:
    """The NEES plot of a mode (``nees_series``), for the Consistency folder and the plots pane."""
    series, data, bands, y_range = nees_series(res, mode)
    return PlotSpec(tuple(series), tuple(data), bands, plot_axes("NEES"), y_range,
                    f"NEES of mode **{md_text(mode)}**")


def nees_top(data, bands) -> float:
    """The top of the NEES plot's y axis: 1.2 x the highest band edge, or the 95th percentile of
    the NEES where it is higher (a spike above it is cut at the top)."""
    edges = {i for b in bands for i in b["series"]}
    band = [d[np.isfinite(d)] for i, d in enumerate(data) if i in edges]
    nees = [d[np.isfinite(d)] for i, d in enumerate(data) if i and i not in edges]
    band = np.concatenate(band) if band else np.zeros(0)
    nees = np.concatenate(nees) if nees else np.zeros(0)
    top = 1.2 * float(band.max()) if band.size else 0.0
    if nees.size:
        top = max(top, float(np.percentile(nees, 95)))
    return top if top > 0 else 1.0


def observability_html(res, mode: str) -> str:
    """HTML bars of the observability report of a mode, one block per sensor: per direction
    (1: least observable) the claimed posterior / prior sigma (bar) and the actual error over
    the runs along it (black tick), with the direction's description."""
    obs = res.observability_frame()
    obs = obs[obs["mode"] == mode]
    if not len(obs):
        return (f"<p style='font-size:12px'>Observability: {html_text(mode)} estimates no bias "
                "(choose an estimating mode).</p>")
    colour = api.mode_style(mode).css
    parts = [f"<div style='font-size:12px'><b>Observability of the biases ({html_text(mode)})</b>: along each "
             "direction of a sensor's bias space, the posterior over the prior sigma the filter claims "
             "(bar; 1: nothing learned) and the actual error over the runs (black tick; near the bar: "
             "honest). Direction 1 is the least observable."]
    for sensor, block in obs.groupby("sensor", sort=False):
        parts.append(f"<div style='margin-top:6px'><b>{html_text(sensor)}</b></div>")
        for _, r in block.iterrows():
            bar = 100 * min(max(float(r.sigma_ratio), 0.0), 1.0)
            err = float(r.error_ratio)
            tick = ("" if not np.isfinite(err) else
                    f"<div style='position:absolute;left:calc({100 * min(err, 1.0):.1f}% - 1px);top:-2px;"
                    "width:2px;height:14px;background:#000'></div>")
            err_text = "–" if not np.isfinite(err) else f"{err:.2f}"
            parts.append(
                "<div style='display:flex;align-items:center;gap:4px'>"
                f"<span style='width:1em'>{int(r.direction)}</span>"
                "<div style='flex:1;position:relative;height:10px;background:#eee'>"
                f"<div style='width:{bar:.1f}%;height:100%;background:{colour}'></div>{tick}</div>"
                f"<span style='width:7em;text-align:right'>{r.sigma_ratio:.2f} / {err_text}</span></div>"
                f"<div style='color:#555;margin:0 0 2px 1.3em'>{html_text(r.description)}</div>")
    parts.append("</div>")
    return "".join(parts)


class ConsistencyPanel:
    """NEES of (a mode), the NEES plot and the observability bars.

    ``current_view()`` gives the View shown (or None). The mode dropdown follows the estimator
    (focus) mode with each new result and redraws from the View shown when changed by hand.
    Writes of the plot and bars are made under the dashboard's lock, from the View still shown;
    with ``use_pane``, the plot's PlotSpec also goes to the expanded plots pane.
    """

    def __init__(self, gui, server, lock: threading.RLock, current_view: Callable[[], View | None]):
        self._server, self._lock, self._current_view = server, lock, current_view
        self._setting = 0  # > 0 while show() sets the dropdown (guarded by the lock)
        self._pane: PlotsPane | None = None  # guarded by the lock, as is _spec
        self._spec: PlotSpec | None = None  # the NEES plot as last sent
        with gui.add_folder("Consistency"):
            self.mode = gui.add_dropdown("NEES of mode", ("-",))
            self.mode.on_update(lambda e: self._on_mode())
            self.nees_plot = gui.add_uplot(*_EMPTY, title=NEES_TITLE,
                                           aspect=PLOT_ASPECT, axes=plot_axes("NEES"), legend={"live": False},
                                           scales={"x": {"time": False},
                                                   "y": {"auto": False, "range": (0.0, 10.0)}})
            self.figures = gui.add_markdown("")
            self.observability = gui.add_html("")

    def use_pane(self, pane: PlotsPane):
        """Show a large copy of the NEES plot in the expanded plots pane too."""
        pane.add_plot("nees", NEES_TITLE, plot_axes("NEES"))
        with self._lock:
            self._pane = pane
            if self._spec is not None:
                pane.send("nees", self._spec)

    def _on_mode(self):
        with self._lock:
            if self._setting:
                return
        view = self._current_view()
        if view is not None:
            self._draw(view, self.mode.value)

    def show(self, view: View):
        """A new result: the dropdown's modes (the estimator's mode chosen), the plot and bars."""
        res = view.results
        names = res.mode_names
        with self._lock:
            if view is not self._current_view():
                return
            self._setting += 1
            try:
                if self.mode.options != names:
                    self.mode.options = names
                if view.request.focus in names:
                    self.mode.value = view.request.focus
                elif self.mode.value not in names:
                    self.mode.value = names[0]
            finally:
                self._setting -= 1
            mode = self.mode.value
        self._draw(view, mode)

    def _draw(self, view: View, mode: str):
        res = view.results
        if mode not in res.mode_names:
            return
        spec = nees_spec(res, mode)
        bars = observability_html(res, mode)
        figures = nees_figures_text(res, mode)
        with self._lock, self._server.atomic():
            if view is not self._current_view():
                return  # a newer result came meanwhile
            self._spec = spec
            spec.apply(self.nees_plot)
            if self._pane is not None:
                self._pane.send("nees", spec)
            self.observability.content = bars
            self.figures.content = figures
