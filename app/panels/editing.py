"""The Edit folder: the scenario edited on the map (issue 27, item 1).

A mode chooses what a click on the ground does: nothing ("off"), add a surveyed reflector (a
static mover the estimator uses as a fiducial: ``fiducials.static_movers_used`` grows by one),
add a static mover (tracked, not a fiducial), or delete the static mover nearest the click
(within ``DELETE_RADIUS_KM``). While the mode is not "off", every static mover and every
sensor's orbit has a drag handle (a transform gizmo in the ground plane): a static mover's moves
it, an orbit's sets the sensor's bearing and stand-off from the region centre (the handle sits
under the middle of the inner leg). A drag is applied once, at its release.

Every edit is ``core.api``'s (``add_static_mover``, ``move_static_mover``,
``remove_static_mover``, ``move_orbit``), applied to the scenario with the controls' values and
validated there; a refusal is the page's one-line error (escaped by the status panel) and the
scenario stays as it was. An accepted edit becomes the scenario edited, as an upload does (the
dashboard's ``use``: its values in the controls, one request). Undo steps back one edit: the
scenario as it was just before it (the controls' values of that moment included).

Shared state, guarded by the dashboard's lock: the undo stack, the handles and what they stand
for. Edits are applied one at a time (``_one_edit``), outside the dashboard's lock.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core import api

from .. import scene
from ..text import describe, md_text, one_line
from .status import StatusPanel

OFF, ADD_SURVEYED, ADD_STATIC, DELETE = "off", "add surveyed reflector", "add static mover", "delete static mover"
MODES = (OFF, ADD_SURVEYED, ADD_STATIC, DELETE)
DELETE_RADIUS_KM = 1.5
"""A click in delete mode removes the static mover nearest it, if one is this close."""
STATIC_HANDLE_KM, ORBIT_HANDLE_KM = 0.8, 8.0
"""Sizes of the drag gizmos: a static mover's is seen in the region view, an orbit's (100 km out
in the paper scenario) in the theatre view."""
HANDLE_Z_KM = 0.12
HANDLE_LEGEND_COLOUR = (210, 40, 40)
"""The legend's colour of the handles (viser's gizmo: a red east arrow, a green north one)."""
MAX_LOG_LINES = 8
"""The Edit folder lists the last this many edits."""


@dataclass(frozen=True)
class Edit:
    """One accepted edit: the scenario before and after it, and what it did (one line)."""

    before: api.Scenario
    after: api.Scenario
    text: str


def ground_point_km(ray_origin, ray_direction) -> tuple[float, float] | None:
    """Where a click's ray meets the ground plane z = 0 (east, north km), or None if it does not
    (the ray points level or up)."""
    o, d = np.asarray(ray_origin, float), np.asarray(ray_direction, float)
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))) or d[2] >= -1e-9:
        return None
    t = -o[2] / d[2]
    if t < 0:
        return None
    p = o + t * d
    return float(p[0]), float(p[1])


def orbit_handle_km(sensor) -> tuple[float, float]:
    """(east, north) km of a sensor's orbit handle: the middle of its inner leg, ``standoff``
    from the region centre along its bearing (clockwise from north)."""
    return (sensor.standoff_m / 1000.0 * math.sin(sensor.bearing_rad),
            sensor.standoff_m / 1000.0 * math.cos(sensor.bearing_rad))


def orbit_from_handle(east_km: float, north_km: float) -> tuple[float, float]:
    """(bearing deg in [0, 360), stand-off km) of an orbit whose handle is at (east, north) km."""
    return math.degrees(math.atan2(east_km, north_km)) % 360.0, math.hypot(east_km, north_km)


def nearest_static_mover(scn, east_km: float, north_km: float, radius_km: float = DELETE_RADIUS_KM) -> str | None:
    """The name of the static mover nearest (east, north) km within radius_km, or None."""
    if not scn.static_movers:
        return None
    pts = np.array([[s.east_m, s.north_m] for s in scn.static_movers]) / 1000.0
    d = np.hypot(pts[:, 0] - east_km, pts[:, 1] - north_km)
    j = int(np.argmin(d))
    return scn.static_movers[j].name if d[j] <= radius_km else None


class EditPanel:
    """The Edit folder, the map's drag handles and the undo stack.

    scenario : () -> the scenario with the controls' values (what an edit edits).
    base : () -> the scenario edited (an undo applies only while it is the last edit's).
    use : (Scenario) -> None: make a scenario the one edited (its values in the controls, one request).
    legend : the map panel, whose legend lists the handles while editing is on (None: no legend).
    """

    def __init__(self, gui, server, lock: threading.RLock, status: StatusPanel, *, scenario: Callable,
                 base: Callable, use: Callable, legend=None):
        self._server, self._lock, self._status = server, lock, status
        self._legend = legend
        if legend is not None:
            legend.extra_legend.append(self.legend_entries)
        self._scenario, self._base, self._use = scenario, base, use
        self._one_edit = threading.Lock()
        self._stack: list[Edit] = []
        self._installed = None  # the scenario the last edit or undo made the one edited
        self._handles: dict[str, object] = {}  # scene node name -> its transform controls
        self._handles_of = None  # the scenario the handles were drawn for
        self._clicks_on = False
        with gui.add_folder("Edit on the map", expand_by_default=False):
            self.mode = gui.add_dropdown(
                "a click on the ground", MODES, initial_value=OFF,
                hint="adds a surveyed reflector (a fiducial the estimator uses) or a static mover (tracked, not a "
                     "fiducial) where you click, or deletes the static mover nearest the click; while not off, "
                     "static movers and orbits have drag handles (an orbit's: its bearing and stand-off)")
            self.undo_button = gui.add_button("Undo last edit", disabled=True)
            self.log = gui.add_markdown("No edits yet.")
        self.mode.on_update(lambda e: self._mode_changed())
        self.undo_button.on_click(lambda e: self.undo())

    # ------------------------------------------------------------------ edits

    @property
    def edits(self) -> tuple[Edit, ...]:
        """The edits that undo can step back, oldest first."""
        with self._lock:
            return tuple(self._stack)

    def apply(self, text: str, edit: Callable) -> bool:
        """Apply ``edit`` (Scenario -> Scenario, core's: it validates) to the scenario with the
        controls' values; accepted, it is the scenario edited (one request) and undoable; refused,
        the page shows one line and nothing changes. Never raises."""
        with self._one_edit:
            before = self._scenario()
            try:
                after = edit(before)
            except Exception as exc:  # noqa: BLE001 - core's one-line refusal (ScenarioError), or any failure
                self._status.show_error(f"Edit refused: {describe(exc)}", "input")
                after = None
            if after is None:  # a handle dragged to a refused place goes back to where it was
                self.show_handles(self._base(), force=True)
                return False
            with self._lock:
                if self._installed is not self._base():
                    self._stack.clear()  # another scenario was chosen since: its edits are not these
                self._stack.append(Edit(before, after, one_line(text)))
                self._use(after)
                self._installed = after
                self._show_log()
            self.show_handles(after)
        return True

    def undo(self) -> bool:
        """Step back one edit: the scenario as it was before it becomes the one edited (one
        request). Nothing to undo (or the scenario replaced since, by a file or an upload): says so."""
        with self._one_edit, self._lock:
            if self._installed is not self._base():
                self._stack.clear()  # another scenario was chosen since: its edits are not these
            if not self._stack:
                self._show_log()
                self._status.show_error("Nothing to undo: no edit on the map since the scenario was chosen", "input")
                return False
            last = self._stack.pop()
            self._use(last.before)
            self._installed = last.before
            self._show_log()
        self.show_handles(last.before)
        return True

    def click_at(self, east_km: float, north_km: float) -> bool:
        """What a click on the ground at (east, north) km does in the chosen mode."""
        mode = self.mode.value
        if mode in (ADD_SURVEYED, ADD_STATIC):
            fiducial = mode == ADD_SURVEYED
            what = "surveyed reflector" if fiducial else "static mover"
            return self.apply(f"added a {what} at ({east_km:.2f}, {north_km:.2f}) km",
                              lambda s: api.add_static_mover(s, east_km, north_km, fiducial))
        if mode == DELETE:
            name = nearest_static_mover(self._scenario(), east_km, north_km)
            if name is None:
                self._status.show_error(f"Edit refused: no static mover within {DELETE_RADIUS_KM:g} km of "
                                        f"({east_km:.2f}, {north_km:.2f}) km", "input")
                return False
            return self.apply(f"deleted {name}", lambda s: api.remove_static_mover(s, name))
        return False

    def move_static(self, name: str, east_km: float, north_km: float) -> bool:
        return self.apply(f"moved {name} to ({east_km:.2f}, {north_km:.2f}) km",
                          lambda s: api.move_static_mover(s, name, east_km, north_km))

    def move_orbit(self, sensor_name: str, east_km: float, north_km: float) -> bool:
        """The orbit of a sensor whose handle was dropped at (east, north) km."""
        bearing_deg, standoff_km = orbit_from_handle(east_km, north_km)
        return self.apply(f"moved {sensor_name}'s orbit to bearing {bearing_deg:.1f}°, stand-off {standoff_km:.1f} km",
                          lambda s: api.move_orbit(s, sensor_name, bearing_deg, standoff_km))

    def _show_log(self):
        """The Edit folder's list of the last edits (names from scenario files: escaped)."""
        with self._lock:
            edits = self._stack[-MAX_LOG_LINES:]
            self.undo_button.disabled = not self._stack
            if not edits:
                self.log.content = "No edits yet."
                return
            more = len(self._stack) - len(edits)
            self.log.content = "  \n".join(([f"… {more} earlier"] if more else [])
                                           + [f"{i}. {md_text(e.text)}" for i, e in
                                              enumerate(edits, start=more + 1)])

    # ------------------------------------------------------------------ the map

    def _mode_changed(self):
        on = self.mode.value != OFF
        with self._lock:
            if on and not self._clicks_on:
                self._server.scene.on_click()(self._on_click)
            elif not on and self._clicks_on:
                self._server.scene.remove_click_callback(self._on_click)
            self._clicks_on = on
        self.show_handles(self._scenario(), force=True)
        if self._legend is not None:
            self._legend.show_legend()

    def legend_entries(self) -> list:
        """The map legend's lines for the handles (none while editing is off)."""
        mode = self.mode.value
        if mode == OFF:
            return []
        return [scene.LegendEntry("", None, f"Editing on the map: a click on the ground will {mode}", "heading"),
                scene.LegendEntry("✥", HANDLE_LEGEND_COLOUR, "drag handles: a static mover's moves it; a sensor's "
                                  "(under the middle of its inner leg) sets its orbit's bearing and stand-off")]

    def _on_click(self, event):
        """viser's scene click (its thread pool): the ground point under the click; nothing escapes."""
        try:
            at = ground_point_km(event.ray_origin, event.ray_direction)
            if at is None:
                self._status.show_error("Edit refused: the click is not on the ground (the ray does not meet it)",
                                        "input")
                return
            self.click_at(*at)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Edit refused: {describe(exc)}", "input")

    def show(self, scn):
        """A new scenario edited (a file, an upload, a result of one): the handles follow it."""
        with self._lock:
            if scn is self._handles_of:
                return
        self.show_handles(scn)

    def show_handles(self, scn, force: bool = False):
        """One drag handle per static mover and per orbit while editing is on (none when off)."""
        sc = self._server.scene
        on = self.mode.value != OFF
        with self._lock:
            if scn is self._handles_of and not force:
                return
            self._handles_of = scn
            wanted: dict[str, tuple] = {}
            if on:
                for j, s in enumerate(scn.static_movers):
                    wanted[f"/edit/static/{j}"] = ("static", s.name, (s.east_m / 1000.0, s.north_m / 1000.0),
                                                   STATIC_HANDLE_KM)
                for i, s in enumerate(scn.sensors):
                    wanted[f"/edit/orbit/{i}"] = ("orbit", s.name, orbit_handle_km(s), ORBIT_HANDLE_KM)
            for node in [n for n in self._handles if n not in wanted]:
                self._handles.pop(node).remove()
            for node, (kind, name, (e, n), size) in wanted.items():
                h = sc.add_transform_controls(node, scale=size, active_axes=(True, True, False),
                                              disable_rotations=True, depth_test=False, line_width=3.0,
                                              position=(e, n, HANDLE_Z_KM))
                h.on_update(lambda ev, k=kind, nm=name: self._on_drag(ev, k, nm))
                self._handles[node] = h

    def handle_of(self, kind: str, name: str):
        """The drag handle of a static mover ("static") or of a sensor's orbit ("orbit"), or None."""
        with self._lock:
            scn = self._handles_of
            if scn is None:
                return None
            items = scn.static_movers if kind == "static" else scn.sensors
            for j, s in enumerate(items):
                if s.name == name:
                    return self._handles.get(f"/edit/{kind}/{j}")
        return None

    def _on_drag(self, event, kind: str, name: str):
        """A handle's drag (viser's thread pool): applied once, at its release; nothing escapes."""
        if getattr(event, "phase", "end") != "end":
            return
        try:
            e, n = (float(v) for v in event.target.position[:2])
            if kind == "static":
                self.move_static(name, e, n)
            else:
                self.move_orbit(name, e, n)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Edit refused: {describe(exc)}", "input")
