"""The Plan folder: where one more surveyed reflector helps most (issue 27, items 2 and 3).

"Map one more reflector" asks a worker of its own (``LatestOnlyWorker``: never viser's callback
pool, and not the estimator's worker, whose latest-only queue a slider keeps busy) for
``api.reflector_map`` of the scenario with the controls' values, for the chosen mode and
target, and draws it on the ground as a coloured grid under the scene's layers, with a colour
bar (its min and max) and the map's own one-line ``statement``; a toggle shows the least-
observable bias direction's sigma instead. "Choose for me" asks for ``api.choose_reflectors``
(k greedy choices; with Monte-Carlo runs > 0 also the coupled estimator's RMS for 1..k), marks
the chosen cells and lists them; "Apply" adds them to the scenario (``api.with_reflectors``) as
one undoable edit of the Edit folder. Every number is core's; this module only draws.

Shared state, guarded by the dashboard's lock: the last map and choices shown.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core import api

from .. import drawing, scene
from ..text import describe, html_text, md_text, one_line
from ..worker import LatestOnlyWorker
from .editing import EditPanel
from .status import StatusPanel

ALL_MOVERS = "all movers"
CELLS_DEFAULT = 40
MAP_Z_KM = -0.045
"""The map lies over the relief (-0.05) and under the contours (-0.04) and every other layer."""
CHOSEN_COLOUR = (220, 30, 30)
STALE_NOTE = "Of the scenario as it was when mapped: it has changed since (map again)."
RMS_LAYER, SIGMA_LAYER = "predicted RMS HTLE (m)", "weakest bias direction σ (posterior / prior)"


PLAN_MODES = api.PLAN_MODES
"""The modes the Plan folder offers: those core's reflector map answers (``api.PLAN_MODES``: the
surveyed modes, the reflector beside the used fiducials, and the tracks modes, the reflector as
the only surveyed fiducial)."""


@dataclass(frozen=True)
class PlanRequest:
    """One job of the planner: a map ("map") or k greedy choices ("choose") on a scenario."""

    kind: str
    scenario: object
    mode: str
    target: str | None
    cells: int
    k: int = 0
    runs: int = 0
    seed: int = 1


@dataclass(frozen=True)
class PlanAnswer:
    """What a job gives: the map drawn (for "choose", the first of its maps) and the choices."""

    request: PlanRequest
    map: object
    choices: tuple = ()


def plan(req: PlanRequest, check=None) -> PlanAnswer:
    """The planner's job (its thread): core computes, nothing here but the call."""
    if req.kind == "map":
        return PlanAnswer(req, api.reflector_map(req.scenario, req.mode, req.target, cells=req.cells, seed=req.seed))
    maps: list = []
    choices = api.choose_reflectors(req.scenario, req.mode, req.target, k=req.k, cells=req.cells, seed=req.seed,
                                    runs=req.runs, maps=maps)
    return PlanAnswer(req, maps[0], tuple(choices))


def range_text(lo: float, hi: float) -> tuple[str, str]:
    """lo and hi with the fewest significant digits (3 to 6) that tell them apart (a map's
    cells may differ in the fourth digit)."""
    for digits in range(3, 7):
        a, b = f"{lo:.{digits}g}", f"{hi:.{digits}g}"
        if a != b:
            break
    return a, b


def colour_bar_html(lo: float, hi: float, what: str) -> str:
    """A colour bar of the heat map's colours with its min and max (``what`` names the value)."""
    a, b = range_text(lo, hi)
    return ("<div style='font-size:11.5px'>"
            f"<div style='height:10px;background:{drawing.heat_css_gradient()};border:1px solid #888'></div>"
            f"<div style='display:flex;justify-content:space-between'><span>{a}</span>"
            f"<span>{html_text(what)}</span><span>{b}</span></div></div>")


def choices_markdown(choices, mc_runs: int) -> str:
    """The choices as a table: where each goes, the map's prediction at its cell, the full bound
    with 1..n placed and (with Monte-Carlo runs) the coupled estimator's RMS and its 95 % interval."""
    mc_head = " Monte Carlo m [95 %] |" if mc_runs else ""
    rows = ["| # | east km | north km | predicted m | bound with 1..# m |" + mc_head,
            "|---|---|---|---|---|" + ("---|" if mc_runs else "")]
    for c in choices:
        row = (f"| {c.order} | {c.east_km:.2f} | {c.north_km:.2f} | {c.predicted_rms_htle_m:.3f} | "
               f"{c.bound_rms_htle_m:.3f} |")
        if mc_runs:
            iv = ("" if not (math.isfinite(c.monte_carlo_lo_m) and math.isfinite(c.monte_carlo_hi_m))
                  else f" [{c.monte_carlo_lo_m:.2f}, {c.monte_carlo_hi_m:.2f}]")
            row += f" {c.monte_carlo_rms_htle_m:.2f}{iv} |"
        rows.append(row)
    return "\n".join(rows)


class PlanPanel:
    """The Plan folder and the map's plan layers.

    scenario : () -> the scenario with the controls' values (what a map is computed for).
    edits : the Edit folder, whose ``apply`` makes "Apply" an undoable edit.
    legend : the map panel, whose legend lists the plan's layers while they are shown (None: no legend).
    """

    def __init__(self, gui, server, lock: threading.RLock, status: StatusPanel, *, scenario: Callable,
                 edits: EditPanel, seed: Callable[[], int] = lambda: 1, legend=None):
        self._server, self._lock, self._status = server, lock, status
        self._legend = legend
        if legend is not None:
            legend.extra_legend.append(self.legend_entries)
        self._scenario, self._edits, self._seed = scenario, edits, seed
        self._answer: PlanAnswer | None = None  # the last map (and choices) shown
        self._targets_of = None
        self._stale = False  # the map shown is of another scenario than the one with the controls' values
        self.worker = LatestOnlyWorker(plan, self._on_answer, self._on_error, name="planner")
        scn = scenario()
        modes = PLAN_MODES
        with gui.add_folder("Plan: one more reflector", expand_by_default=False):
            self.mode = gui.add_dropdown("mode", modes, initial_value="surveyed" if "surveyed" in modes else modes[0],
                                         hint="the estimator the reflector would serve: surveyed (beside the used "
                                              "fiducials) or tracks (the reflector as the only surveyed fiducial)")
            self.target = gui.add_dropdown("target", self._target_options(scn), initial_value=ALL_MOVERS)
            self.cells = gui.add_slider("cells per axis", 10, 80, 5, CELLS_DEFAULT)
            self.map_button = gui.add_button("Map one more reflector")
            self.layer = gui.add_dropdown("map shows", (RMS_LAYER, SIGMA_LAYER), initial_value=RMS_LAYER)
            self.visible = gui.add_checkbox("map on the ground", True)
            self.bar = gui.add_html("")
            self.statement = gui.add_markdown("*No map yet.*")
            self.k = gui.add_slider("reflectors to choose (k)", 1, 5, 1, 3)
            self.mc_runs = gui.add_slider("Monte-Carlo runs (0: bound only)", 0, 50, 1, 0,
                                          hint="runs of the coupled estimator on the planned scenario for 1..k "
                                               "(about a second each at 20 runs)")
            self.choose_button = gui.add_button("Choose for me")
            self.table = gui.add_markdown("")
            self.apply_button = gui.add_button("Apply the chosen reflectors", disabled=True)
        self.map_button.on_click(lambda e: self.request_map())
        self.choose_button.on_click(lambda e: self.request_choice())
        self.apply_button.on_click(lambda e: self.apply_choices())
        for h in (self.layer, self.visible):
            h.on_update(lambda e: self.redraw())

    # ------------------------------------------------------------------ requests

    def _target_options(self, scn) -> tuple[str, ...]:
        movers = [t.name for t in scn.targets]
        return (ALL_MOVERS, *movers)

    def show(self, scn):
        """A new result (of scenario edited ``scn``): its movers as the target choices (the
        choice kept if it is one), and whether the map shown is still of the scenario with the
        controls' values (else its statement says it is of the scenario as it was)."""
        with self._lock:
            if scn is not self._targets_of:
                self._targets_of = scn
                opts = self._target_options(scn)
                if self.target.options != opts:
                    keep = self.target.value if self.target.value in opts else ALL_MOVERS
                    self.target.options = opts
                    self.target.value = keep
            ans = self._answer
        stale = ans is not None and ans.request.scenario != self._scenario()
        with self._lock:
            changed, self._stale = stale != self._stale, stale
        if changed:
            self.redraw()

    def _request(self, kind: str) -> int:
        target = None if self.target.value == ALL_MOVERS else str(self.target.value)
        req = PlanRequest(kind, self._scenario(), str(self.mode.value), target, int(self.cells.value),
                          k=int(self.k.value), runs=int(self.mc_runs.value), seed=int(self._seed()))
        self.statement.content = ("**Mapping…**" if kind == "map" else
                                  f"**Choosing {req.k} reflector{'s' if req.k > 1 else ''}…** (a map per choice"
                                  + (f", then {req.runs} Monte-Carlo runs each" if req.runs else "") + ")")
        return self.worker.submit(req)

    def request_map(self) -> int:
        """Ask the planner for the map of the scenario with the controls' values."""
        return self._request("map")

    def request_choice(self) -> int:
        """Ask the planner for k greedy choices (and, with runs, their Monte-Carlo figures)."""
        return self._request("choose")

    def apply_choices(self) -> bool:
        """Add the chosen reflectors to the scenario: one undoable edit (core's ``with_reflectors``)."""
        with self._lock:
            ans = self._answer
        if ans is None or not ans.choices:
            self._status.show_error("Nothing to apply: choose reflectors first (Choose for me)", "input")
            return False
        positions = [(c.east_km, c.north_km) for c in ans.choices]
        mode = ans.request.mode
        where = ", ".join(f"({e:.2f}, {n:.2f})" for e, n in positions)
        return self._edits.apply(f"added {len(positions)} chosen reflector{'s' if len(positions) > 1 else ''} "
                                 f"at {where} km (mode {mode})", lambda s: api.with_reflectors(s, positions, mode))

    # ------------------------------------------------------------------ answers

    def _on_answer(self, serial, req, ans: PlanAnswer):
        stale = req.scenario != self._scenario()
        with self._lock:
            self._answer, self._stale = ans, stale
            self.apply_button.disabled = not ans.choices
        self.redraw()

    def _on_error(self, serial, req, exc, tb):
        msg = f"Plan refused: {describe(exc)}"
        self.statement.content = md_text(msg)
        self._status.show_error(msg, "input")

    @property
    def answer(self) -> PlanAnswer | None:
        """The last map (and choices) shown."""
        with self._lock:
            return self._answer

    def redraw(self):
        """The last answer on the ground (the layer chosen), its colour bar, statement and table."""
        with self._lock:
            ans = self._answer
            if ans is None:
                return
            m, sc = ans.map, self._server.scene
            values = m.rms_htle_m if self.layer.value == RMS_LAYER else m.weakest_bias_sigma
            base = m.baseline_rms_htle_m if self.layer.value == RMS_LAYER else m.baseline_weakest_bias_sigma
            finite = values[np.isfinite(values)]
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            e, n = np.asarray(m.east_km, float), np.asarray(m.north_km, float)
            de = (e[-1] - e[0]) / max(e.size - 1, 1)
            dn = (n[-1] - n[0]) / max(n.size - 1, 1)
            with self._server.atomic():
                sc.add_image("/plan/map", drawing.heat_image(values, lo, hi), render_width=float(e[-1] - e[0] + de),
                             render_height=float(n[-1] - n[0] + dn), position=(float(e.mean()), float(n.mean()),
                                                                               MAP_Z_KM),
                             cast_shadow=False, receive_shadow=False, visible=bool(self.visible.value))
                pts = np.array([[c.east_km, c.north_km, 0.2] for c in ans.choices], np.float32).reshape(-1, 3)
                sc.add_point_cloud("/plan/chosen", pts, CHOSEN_COLOUR, point_size=0.3, point_shape="circle",
                                   precision="float32", visible=bool(self.visible.value))
                for i, c in enumerate(ans.choices):
                    sc.add_label(f"/plan/labels/{i}", str(c.order), position=(c.east_km, c.north_km, 0.3),
                                 font_screen_scale=1.0, visible=bool(self.visible.value))
                for i in range(len(ans.choices), 5):
                    sc.remove_by_name(f"/plan/labels/{i}")
            what = self.layer.value
            self.bar.content = colour_bar_html(lo, hi, what)
            self.statement.content = (f"{md_text(one_line(m.statement))}  \nWithout it: {base:.3g}; "
                                      f"computed in {m.seconds:.2f} s"
                                      + (f"  \n*{STALE_NOTE}*" if self._stale else ""))
            self.table.content = choices_markdown(ans.choices, ans.request.runs) if ans.choices else ""
        if self._legend is not None:
            self._legend.show_legend()

    def legend_entries(self) -> list:
        """The map legend's lines for the plan's layers (none while no map is shown)."""
        with self._lock:
            ans = self._answer
        if ans is None or not self.visible.value:
            return []
        m, rms = ans.map, self.layer.value == RMS_LAYER
        values = m.rms_htle_m if rms else m.weakest_bias_sigma
        finite = values[np.isfinite(values)]
        lo, hi = range_text(float(finite.min()), float(finite.max())) if finite.size else ("-", "-")
        who = ALL_MOVERS if m.target is None else m.target
        out = [scene.LegendEntry("", None, f"Plan: one more surveyed reflector ({m.mode}, {who})", "heading"),
               scene.LegendEntry("▦", drawing.HEAT_ANCHORS[2], f"{self.layer.value} with it at the cell: {lo} "
                                 f"(dark) to {hi} (light); a bound, not a Monte-Carlo figure")]
        if ans.choices:
            out.append(scene.LegendEntry("●", CHOSEN_COLOUR, "reflectors chosen for you, numbered in the order "
                                                             "placed"))
        if self._stale:
            out.append(scene.LegendEntry("", None, STALE_NOTE, "note"))
        return out

    def close(self):
        self.worker.stop()
