"""The Sweeps folder: a sweep's table (``sweep.parquet``, from ``gmti-bias sweep``) plotted, and
one of its points' settings loaded into the controls.

Where the table comes from: the ``sweep.parquet`` files under a results directory
(``SweepPanel.set_results_dir``; none by default) or an upload (at most MAX_SWEEP_UPLOAD_BYTES),
read by ``core.api.read_sweep_table`` (bounded, its columns checked; refused in one line).
The plot: the time-averaged RMS HTLE of the chosen target row (``all_movers``, or
``median_track`` where the sweep has it) against one axis, a line per mode with its 95 %
interval as a band; every other axis held at the value its dropdown shows. A point (of those
on the plot) is chosen in a dropdown; "Load this point's settings" hands its settings (key path
-> value, file units) to the dashboard's callback, which applies them to the scenario edited
(``api.with_overrides``) and shows them in the controls. A ``scenario`` axis (a file per point)
is not applied: the panel says which file the point ran.

Every string from a table (axis names, values, modes, targets, file names) reaches the page
through app.text. The table shown, the dropdowns' tables (label -> file / value / point) and
the file list are written by upload and dropdown callbacks and read by others: guarded by the
dashboard's lock; a table is parsed outside it, one at a time.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from core import api

from ..text import MAX_NAME_CHARS, describe, md_text, one_line, size_text
from . import Quiet
from .results import NO_LEGEND
from .status import StatusPanel

MAX_SWEEP_UPLOAD_BYTES = 16 * 2**20
"""Largest sweep table upload accepted (the reader's own limit, core.evaluation.sweep_table)."""
MAX_SWEEP_FILES = 200
"""Most sweep.parquet files listed from a results directory."""
MAX_FIXED_AXES = 7
"""Dropdowns for the axes held fixed (a sweep has at most 8 axes)."""
NONE = "(none)"
UPLOADED = "uploaded: "
SCENARIO_AXIS = "scenario"
_EMPTY = ((np.zeros(2), np.zeros(2)), ({"label": "-"}, {"label": "-", "stroke": "#999"}))


@dataclass(frozen=True)
class SweepTable:
    """A sweep table as read: its rows, axis columns, modes and targets (in table order)."""

    name: str
    table: pd.DataFrame
    axes: tuple[str, ...]
    modes: tuple[str, ...]
    targets: tuple[str, ...]

    @classmethod
    def of(cls, name: str, table: pd.DataFrame) -> SweepTable:
        axes = tuple(table.columns[:list(table.columns).index("mode")])
        return cls(name, table, axes, tuple(pd.unique(table["mode"])), tuple(pd.unique(table["target"])))

    def values(self, axis: str) -> list:
        """An axis's distinct values (Python scalars), sorted where they are numbers."""
        vals = [_py(v) for v in pd.unique(self.table[axis])]
        return sorted(vals) if all(_is_number(v) for v in vals) else vals


def _py(v):
    """A numpy scalar as the Python value a scenario override takes."""
    return v.item() if isinstance(v, np.generic) else v


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def value_label(v) -> str:
    """An axis value as a dropdown shows it (one line)."""
    return one_line(repr(v) if isinstance(v, str) else f"{v:g}" if isinstance(v, float) else v, MAX_NAME_CHARS)


def _equal(column: pd.Series, value) -> pd.Series:
    if isinstance(value, float) and np.isnan(value):
        return column.isna()
    return column == value


def plot_rows(sw: SweepTable, x_axis: str, fixed: dict, target: str) -> pd.DataFrame:
    """The table's rows on the plot: the target's, every other axis at its ``fixed`` value,
    ordered by the x axis's value (its order in ``sw.values``); of rows repeating a point's
    mode (a table not written by a sweep), the first."""
    rows = sw.table[sw.table["target"] == target]
    for axis, value in fixed.items():
        rows = rows[_equal(rows[axis], value)]
    order = {value_label(v): i for i, v in enumerate(sw.values(x_axis))}
    rows = rows.assign(_x=[order[value_label(_py(v))] for v in rows[x_axis]])
    return rows.drop_duplicates(["_x", "mode"]).sort_values("_x", kind="stable")


def plot_data(sw: SweepTable, x_axis: str, fixed: dict, target: str):
    """(x, series, data, bands, ymax) of the uPlot: x the axis's values where they are numbers,
    else their positions 0, 1, ...; per mode its RMS HTLE, then its interval's upper and lower
    edges (a band, one legend entry)."""
    rows = plot_rows(sw, x_axis, fixed, target)
    vals = sw.values(x_axis)
    numeric = all(_is_number(v) for v in vals)
    xs = np.array([float(v) for v in vals] if numeric else np.arange(len(vals)), float)
    series, data, bands = [{"label": x_axis if numeric else f"{x_axis} (position)"}], [xs], []
    for mode in sw.modes:
        m = rows[rows["mode"] == mode].set_index("_x")
        y, lo, hi = (np.array([float(m[c].get(i, np.nan)) for i in range(len(vals))]) for c in
                     ("rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m"))
        if not np.isfinite(y).any():
            continue
        c = api.mode_style(mode).css
        series += [{"label": mode, "stroke": c, "width": 2, "points": {"show": True}},
                   {"label": f"{mode} 95 % interval", "stroke": c + "55", "width": 1},
                   {"label": f"{mode} interval, lower", "stroke": c + "55", "width": 1, "class": NO_LEGEND}]
        data += [y, hi, lo]
        bands.append({"series": (len(series) - 2, len(series) - 1), "fill": c + "22"})
    finite = [np.nanmax(d) for d in data[1:] if np.isfinite(d).any()]
    return xs, series, data, tuple(bands), float(max(finite or [1.0]) * 1.08)


class SweepPanel:
    """Sweep result, HTLE of, against, the other axes, the plot, point, load.

    ``on_load_point(settings)`` applies a point's settings (key path -> file value) to the
    scenario edited; it may raise (a ScenarioError), shown in the status panel.
    """

    def __init__(self, gui, lock: threading.RLock, quiet: Quiet, status: StatusPanel,
                 on_load_point: Callable[[dict], None], results_dir=None):
        self._lock, self._quiet, self._status, self._on_load_point = lock, quiet, status, on_load_point
        self._files: dict[str, Path | None] = {}  # label -> file (None: an upload, kept in _uploaded)
        self._uploaded: dict[str, SweepTable] = {}
        self._shown: SweepTable | None = None
        self._fixed_values: list[dict] = [{} for _ in range(MAX_FIXED_AXES)]  # per dropdown: label -> value
        self._points: dict[str, dict] = {}  # the point dropdown's label -> the point's settings
        self._one_parse = threading.BoundedSemaphore(1)
        with gui.add_folder("Sweeps", expand_by_default=False):
            self.file = gui.add_dropdown("sweep result", (NONE,),
                                         hint="the sweep.parquet files of the results directory, and uploads")
            self.file.on_update(lambda e: self.load_named(self.file.value))
            self.upload = gui.add_upload_button("Upload sweep.parquet", mime_type=".parquet,application/octet-stream",
                                                hint=f"at most {size_text(MAX_SWEEP_UPLOAD_BYTES)}")
            self.upload.on_upload(self._on_upload)
            self.target = gui.add_dropdown("HTLE of", ("all_movers",))
            self.x_axis = gui.add_dropdown("against", ("-",))
            self.fixed = [gui.add_dropdown(f"axis {i + 2}", ("-",), visible=False) for i in range(MAX_FIXED_AXES)]
            for h in (self.target, self.x_axis, *self.fixed):
                h.on_update(lambda e: self.redraw())
            self.plot = gui.add_uplot(*_EMPTY, title="sweep: time-averaged RMS HTLE, 95 % intervals", aspect=1.05,
                                      axes=({"label": "-"}, {"label": "RMS HTLE (m)"}), legend={"live": False},
                                      scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}})
            self.point = gui.add_dropdown("point", ("-",))
            gui.add_button("Load this point's settings").on_click(lambda e: self.load_point())
            self.info = gui.add_markdown("")
        if results_dir is not None:
            self.set_results_dir(results_dir)

    # ------------------------------------------------------------------ where tables come from

    def set_results_dir(self, results_dir) -> list[str]:
        """List the sweep.parquet files under ``results_dir`` (by their folder, relative to it;
        at most MAX_SWEEP_FILES); the uploads stay. Returns the labels listed."""
        root = Path(results_dir)
        found = sorted(root.rglob("sweep.parquet"))[:MAX_SWEEP_FILES] if root.is_dir() else []
        files = {one_line(p.parent.relative_to(root).as_posix() or ".", MAX_NAME_CHARS): p for p in found}
        with self._lock:
            self._files = {**files, **{k: None for k in self._uploaded}}
            with self._quiet:
                self.file.options = (NONE, *self._files)
                self.file.value = NONE
        return list(files)

    def load_named(self, label: str) -> bool:
        """The dropdown's choice: read its file (or take the upload kept under it) and show it."""
        with self._lock:
            if self._quiet.on or label not in self._files:
                return False
            path, kept = self._files[label], self._uploaded.get(label)
        if kept is not None:
            return self._show(kept)
        try:
            with self._one_parse:
                sw = SweepTable.of(label, api.read_sweep_table(path, name=label))
        except Exception as exc:  # noqa: BLE001 - any failure is one line, never a traceback
            self._status.show_error(f"Sweep refused: {describe(exc)}", "sweep")
            return False
        return self._show(sw)

    def _on_upload(self, event):
        try:
            value = event.target.value
            self.load_uploaded(value.name, value.content)
        except Exception as exc:  # noqa: BLE001 - nothing escapes to viser's pool
            self._status.show_error(f"Sweep refused: {describe(exc)}", "sweep")

    def load_uploaded(self, filename: str, content: bytes) -> bool:
        """Read an uploaded sweep table; on success list it and show it, else say why in one
        line naming the file. Never raises."""
        name = one_line(filename, MAX_NAME_CHARS) or "(unnamed file)"
        if len(content) > MAX_SWEEP_UPLOAD_BYTES:
            self._status.show_error(f"Sweep refused: {name}: {size_text(len(content))} is over the "
                                    f"{size_text(MAX_SWEEP_UPLOAD_BYTES)} limit of a sweep table", "sweep")
            return False
        try:
            with self._one_parse:
                sw = SweepTable.of(UPLOADED + name, api.read_sweep_table(content, name=name))
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Sweep refused: {describe(exc)}", "sweep")
            return False
        with self._lock:
            self._uploaded[sw.name] = sw
            self._files[sw.name] = None
            with self._quiet:
                self.file.options = (NONE, *self._files)
                self.file.value = sw.name
        return self._show(sw)

    # ------------------------------------------------------------------ the plot

    def _show(self, sw: SweepTable) -> bool:
        """A table becomes the one shown: its targets, axes and their values in the dropdowns."""
        with self._lock:
            self._shown = sw
            with self._quiet:
                self.target.options = sw.targets
                self.target.value = "all_movers" if "all_movers" in sw.targets else sw.targets[0]
                self.x_axis.options = tuple(one_line(a, MAX_NAME_CHARS) for a in sw.axes)
                self.x_axis.value = self.x_axis.options[0]
            self._status.clear_error("sweep")
            self.redraw()
        return True

    def shown(self) -> SweepTable | None:
        with self._lock:
            return self._shown

    def _axis_of(self, sw: SweepTable, label: str) -> str:
        return next((a for a in sw.axes if one_line(a, MAX_NAME_CHARS) == label), sw.axes[0])

    def _set_fixed(self, sw: SweepTable, x_axis: str) -> dict:
        """The other axes' dropdowns (each keeps its value where it still can); their values."""
        others = [a for a in sw.axes if a != x_axis][:MAX_FIXED_AXES]
        fixed = {}
        for i, h in enumerate(self.fixed):
            if i >= len(others):
                h.visible = False
                self._fixed_values[i] = {}
                continue
            table = {value_label(v): v for v in sw.values(others[i])}
            label = one_line(others[i], MAX_NAME_CHARS)
            keep = h.value if h.label == label and h.value in table else next(iter(table))
            h.label, h.options, h.value, h.visible = label, tuple(table), keep, True
            self._fixed_values[i] = table
            fixed[others[i]] = table[keep]
        return fixed

    def redraw(self):
        """Draw the plot and list its points from the dropdowns' values."""
        with self._lock:
            sw = self._shown
            if self._quiet.on or sw is None:
                return
            x_axis = self._axis_of(sw, self.x_axis.value)
            target = self.target.value if self.target.value in sw.targets else sw.targets[0]
            with self._quiet:
                fixed = self._set_fixed(sw, x_axis)
            xs, series, data, bands, ymax = plot_data(sw, x_axis, fixed, target)
            self.plot.series = tuple(series)
            self.plot.bands = bands
            self.plot.axes = ({"label": one_line(series[0]["label"], MAX_NAME_CHARS)}, {"label": "RMS HTLE (m)"})
            self.plot.scales = {"x": {"time": False}, "y": {"auto": False, "range": (0.0, ymax)}}
            self.plot.data = tuple(np.asarray(d, float) for d in data)
            self._list_points(sw, x_axis, fixed)
            self.info.content = self._info(sw, x_axis, target, len(xs))

    def _list_points(self, sw: SweepTable, x_axis: str, fixed: dict):
        points = {}
        for v in sw.values(x_axis):
            settings = {a: (v if a == x_axis else fixed[a]) for a in sw.axes if a == x_axis or a in fixed}
            points[one_line(", ".join(f"{a}={value_label(s)}" for a, s in settings.items()))] = settings
        self._points = points
        with self._quiet:
            self.point.options = tuple(points) or ("-",)
            self.point.value = self.point.options[0]

    def _info(self, sw: SweepTable, x_axis: str, target: str, n: int) -> str:
        runs = sorted({int(r) for r in sw.table["runs"].dropna()})
        text = (f"**{md_text(sw.name)}**: {len(sw.table)} rows, {n} values of {md_text(x_axis)}, modes "
                f"{md_text(', '.join(sw.modes))}; {md_text(target)}, runs {md_text(', '.join(map(str, runs)))}.")
        vals = sw.values(x_axis)
        if not all(_is_number(v) for v in vals):
            text += " Positions: " + md_text("; ".join(f"{i}: {value_label(v)}" for i, v in enumerate(vals))) + "."
        return text

    # ------------------------------------------------------------------ a point's settings

    def point_settings(self) -> dict | None:
        """The chosen point's settings (key path -> value), None when no point is listed."""
        with self._lock:
            return dict(self._points[self.point.value]) if self.point.value in self._points else None

    def load_point(self) -> bool:
        """Hand the chosen point's settings (but a scenario file) to the dashboard; say what was
        applied, or why not (one line). Never raises."""
        settings = self.point_settings()
        if settings is None:
            self._status.show_error("Sweeps: no point to load (choose a sweep result)", "sweep")
            return False
        scenario_file = settings.pop(SCENARIO_AXIS, None)
        try:
            self._on_load_point(settings)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Sweep point not loaded: {describe(exc)}", "sweep")
            return False
        note = "" if scenario_file is None else (
            f" This point ran the scenario file {md_text(scenario_file)}, not applied: choose it under Scenario, "
            "then load the point again.")
        with self._lock:
            self.info.content = ("Loaded: " + md_text(", ".join(f"{k}={value_label(v)}" for k, v in settings.items()))
                                 + "." + note)
        return True
