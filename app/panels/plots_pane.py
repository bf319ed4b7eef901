"""The expanded plots pane: large copies of the HTLE, bias and NEES plots in a window over the map.

"Expand plots" (Results folder) opens a floating window on the right of the map, beside the
control panel and clear of the map's legend (lower left); its "Close plots" button hides it.
The window is one for every browser, as the rest of the GUI (``server.gui``).

One plot, one ``PlotSpec``: the panel that owns a plot (results.py: HTLE and bias plots,
consistency.py: NEES plot) builds the spec once per change, applies it to its own uPlot and
hands the same spec to the pane (``PlotsPane.send``; the playback cursor: ``send_data``). The
pane keeps the newest spec of each plot and applies it to its large copy only while it is
open: a closed pane costs a result nothing, and opening sends the newest spec of each plot.
The specs and the open flag are guarded by the dashboard's lock; the panels call ``send``
while holding it, having checked that their View is still the one shown.
"""
from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass

import numpy as np

PANE_WIDTH_PX = 760
"""Width of the window: large enough to read at a meeting, narrow enough to sit beside the
control panel on a 1600 px screen without covering the map's legend."""
PANE_MARGIN_PX = 12
CONTROL_PANEL_PX = 384 + 15
"""The control panel's width and its gap from the right edge in viser 1.1.1's client
(control_width "large": 24 em of 16 px; the dock's PANEL_PAD_PX): the pane sits left of it."""
PANE_ASPECT = 2.6
"""Width over height of the large plots (the three, with their legends, fit a 1000 px screen)."""
_EMPTY = ((np.zeros(2), np.zeros(2)), ({"label": "time (s)"}, {"label": "-", "stroke": "#999"}))


@dataclass(frozen=True)
class PlotSpec:
    """What one uPlot shows, built once and sent to each copy of the plot."""

    series: tuple
    """uPlot series (dicts), the x series (time) first."""
    data: tuple
    """One float array per series, all the same length (NaN: a gap)."""
    bands: tuple | None
    """uPlot bands: (upper, lower) series index pairs and their fill."""
    axes: tuple
    """uPlot axes, with labels and units."""
    y_range: tuple[float, float]
    """The y axis range (explicit: a NaN would blank an auto-scaled uPlot)."""
    caption: str = ""
    """Markdown, what the plot shows (the control panel's choices), written above the large copy."""

    @property
    def scales(self) -> dict:
        return {"x": {"time": False}, "y": {"auto": False, "range": tuple(float(v) for v in self.y_range)}}

    def with_data(self, data) -> PlotSpec:
        return dataclasses.replace(self, data=tuple(data))

    def apply(self, handle) -> None:
        """Set a uPlot handle to this spec (the caller holds the lock, inside ``server.atomic()``)."""
        handle.series = self.series
        handle.bands = self.bands
        handle.axes = self.axes
        handle.scales = self.scales
        handle.data = self.data


class PlotsPane:
    """The floating window of large plots; ``open()`` / ``close()`` from any thread.

    ``add_plot(name, title, axes)`` adds a large copy (at construction, in page order);
    ``send(name, spec)`` and ``send_data(name, data)`` record the newest spec of a plot and
    draw it while the window is open. Guarded by the dashboard's lock: the specs, the open flag.
    """

    def __init__(self, gui, server, lock: threading.RLock, style_html: str = ""):
        self._gui, self._server, self._lock = gui, server, lock
        self._specs: dict[str, PlotSpec] = {}
        self._open = False
        self.plots: dict = {}  # name -> the large uPlot handle
        self.captions: dict = {}  # name -> the markdown above it
        self.window = gui.add_panel(visible=False)
        self._tab = self.window.add_tab("Plots (large)")
        with self._tab:
            if style_html:
                gui.add_html(style_html)  # the legends' style, also while the Results folder is closed
            self.close_button = gui.add_button("Close plots", hint="hide this window (Results → Expand plots "
                                                                    "opens it again)")
        self.close_button.on_click(lambda e: self.close())
        self.window.float(x=-(CONTROL_PANEL_PX + PANE_MARGIN_PX), y=PANE_MARGIN_PX, width=PANE_WIDTH_PX)

    def add_plot(self, name: str, title: str, axes: tuple):
        """A large copy of a plot, empty until the pane is open and the plot has been drawn."""
        with self._tab:
            self.captions[name] = self._gui.add_markdown("")
            self.plots[name] = self._gui.add_uplot(*_EMPTY, title=title, aspect=PANE_ASPECT, axes=axes,
                                                   legend={"live": False},
                                                   scales={"x": {"time": False},
                                                           "y": {"auto": False, "range": (0.0, 1.0)}})
        return self.plots[name]

    @property
    def is_open(self) -> bool:
        with self._lock:
            return self._open

    def spec(self, name: str) -> PlotSpec | None:
        """The newest spec of a plot (what its small copy shows), or None before it is drawn."""
        with self._lock:
            return self._specs.get(name)

    def send(self, name: str, spec: PlotSpec):
        """A plot's new spec (the caller holds the lock, its View still the one shown)."""
        with self._lock:
            self._specs[name] = spec
            if self._open and name in self.plots:
                self.captions[name].content = spec.caption
                spec.apply(self.plots[name])

    def send_data(self, name: str, data: tuple):
        """New data for a plot, the rest of its spec unchanged (the HTLE plot's cursor)."""
        with self._lock:
            spec = self._specs.get(name)
            if spec is None:
                return
            self._specs[name] = spec.with_data(data)
            if self._open and name in self.plots:
                self.plots[name].data = self._specs[name].data

    def open(self):
        """Show the window with the newest spec of each plot (and un-minimize it)."""
        with self._lock, self._server.atomic():
            if not self._open:
                for name, spec in self._specs.items():
                    if name in self.plots:
                        self.captions[name].content = spec.caption
                        spec.apply(self.plots[name])
                self._open = True
            self.window.visible = True
            self.window.expand()

    def close(self):
        """Hide the window; nothing is sent to it until it opens again."""
        with self._lock:
            self._open = False
            self.window.visible = False
