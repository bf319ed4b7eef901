"""The Map folder and the 3-D scene: what is drawn (app/scene.py) and from where it is seen."""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core import api

from .. import drawing, scene
from ..text import MAX_NAME_CHARS, html_text
from ..view import View
from .playback import PlaybackPanel


@dataclass(frozen=True)
class _Frame:
    """What one frame is drawn from, taken under the lock."""

    view: View
    k: int
    style: scene.FrameStyle
    layers: scene.MapLayers | None
    follow: dict


class MapPanel:
    """Terrain style, magnifications, bias arrows, trails, legend, camera views and following.

    Shared state, guarded by the dashboard's lock: the static layers' handles and the map they
    show (written by the worker with a new result, read by frames and the terrain control);
    who follows which target (callbacks, connects and disconnects; read by frames); whether a
    frame is being drawn and whether another is wanted. A frame is drawn outside the lock, from
    what ``_take_frame`` copied under it, by one thread at a time: a frame asked for meanwhile
    (from any thread) is drawn by that thread right after, at the newest playback time.
    """

    def __init__(self, gui, server, lock: threading.RLock, current_view: Callable[[], View | None],
                 playback: PlaybackPanel):
        self._server, self._lock = server, lock
        self._current_view, self._playback = current_view, playback
        self._map_key = None  # scene.geometry_key of the map drawn
        self._layers: scene.MapLayers | None = None
        self._follow: dict[int, str | None] = {}  # client id -> the target its camera follows
        self._drawing = False
        self._frame_wanted = False
        with gui.add_folder("Map", expand_by_default=False):
            self.terrain_style = gui.add_dropdown("terrain", ("shaded relief", "contours", "off"),
                                                  initial_value="shaded relief")
            self.terrain_style.on_update(lambda e: self._apply_terrain_style())
            self.magnify_tracks = gui.add_slider("magnify track errors ×", 1, 500, 1, 100)
            self.magnify_bias = gui.add_slider("magnify bias footprints ×", 1, 100, 1, 10)
            self.show_arrows = gui.add_checkbox("bias arrows (true / estimated)", True)
            self.trail = gui.add_dropdown("track trails", ("last 200 s", "whole run"), initial_value="last 200 s",
                                          hint="the whole run draws several thousand segments: slow in software WebGL")
            for h in (self.magnify_tracks, self.magnify_bias, self.show_arrows, self.trail):
                h.on_update(lambda e: self.request_frame())
            self.legend = gui.add_html("")
            gui.add_button("View: whole theatre").on_click(lambda e: self.set_camera(e.client, "theatre"))
            gui.add_button("View: surveillance region").on_click(lambda e: self.set_camera(e.client, "region"))
            self.follow_target = gui.add_dropdown("follow", ("-",))
            gui.add_button("Follow target").on_click(lambda e: self._follow_client(e.client))

    # ------------------------------------------------------------------ a new result

    def show_follow_options(self, view: View):
        g = view.geometry
        fopts = ("-",) + g.mover_names + g.static_names
        if self.follow_target.options != fopts:
            self.follow_target.options = fopts
            if g.mover_names:
                self.follow_target.value = g.mover_names[-1]

    def show_static(self, view: View):
        """The layers that change with a result only: the map (when it is another), the static
        movers and the legend."""
        sc = self._server.scene
        key = scene.geometry_key(view.geometry)
        with self._lock:
            if key != self._map_key:
                self._map_key = key
                self._layers = scene.draw_map(sc, view.geometry)
                self._apply_terrain_style()
                for client in self._server.get_clients().values():  # a new map: frame it for everyone
                    self.set_camera(client, "theatre")
        scene.draw_static_movers(sc, view)
        self.legend.content = self._legend_html(view)

    def _apply_terrain_style(self):
        style = self.terrain_style.value
        with self._lock:
            if self._layers is not None:
                self._layers.relief.visible = style == "shaded relief"
                self._layers.contours.visible = style == "contours"

    def _legend_html(self, view: View) -> str:
        items = []
        for mode in view.results.mode_names:
            items.append(f"<span style='color:{api.mode_style(mode).css}'>■</span> {html_text(mode)}")
        for s, name in enumerate(view.geometry.sensor_names):  # names from the scenario file
            items.append(f"<span style='color:{drawing.css(drawing.SENSOR_COLOURS[s % 4])}'>━</span> "
                         f"{html_text(name, MAX_NAME_CHARS)} "
                         "(grey: in turn, no reports)")
        items += [f"<span style='color:{drawing.css(scene.SURVEYED_COLOUR)}'>◆</span> surveyed fiducial",
                  f"<span style='color:{drawing.css(scene.NON_SURVEYED_COLOUR)}'>◆</span> non-surveyed fiducial",
                  f"<span style='color:{drawing.css(scene.UNUSED_COLOUR)}'>◆</span> static mover not used",
                  "━ true paths (black)",
                  "<span style='color:#5a5a5a'>✦</span> false reports of the dwell (run 0)"]
        if view.results.est.tracker is not None:
            items.append(f"<span style='color:{drawing.css(scene.TENTATIVE_COLOUR)}'>◆</span> tentative "
                         "(unconfirmed) tracks of the estimator's mode (run 0, true places)")
        mt, mb = self.magnify_tracks.value, self.magnify_bias.value
        items.append(f"<i>Track errors and track ellipses (2σ) drawn ×{mt:g}; bias footprints (2σ) and "
                     f"arrows ×{mb:g}.</i>")
        return "<div style='font-size:12px;line-height:1.4'>" + "<br>".join(items) + "</div>"

    # ------------------------------------------------------------------ frames

    def request_frame(self):
        """Draw the dynamic layers at the playback time, from the shown View (any thread)."""
        with self._lock:
            self._frame_wanted = True
            if self._drawing:
                return  # the thread drawing draws this one next
            self._drawing = True
        try:
            while (frame := self._take_frame()) is not None:
                self._draw(frame)
        except BaseException:
            with self._lock:
                self._drawing = False
            raise

    def _take_frame(self) -> _Frame | None:
        """The next frame wanted, or None (then no frame is being drawn any more)."""
        with self._lock:
            view = self._current_view()
            if not self._frame_wanted or view is None:
                self._frame_wanted = self._drawing = False
                return None
            self._frame_wanted = False
            style = scene.FrameStyle(float(self.magnify_tracks.value), float(self.magnify_bias.value),
                                     self.trail.value == "whole run", bool(self.show_arrows.value))
            return _Frame(view, self._playback.dwell(view.times_s), style, self._layers, dict(self._follow))

    def _draw(self, f: _Frame):
        if f.layers is not None:
            mt, bar_km = f.style.magnify_tracks, f.layers.bar_km
            f.layers.scale_label.text = (f"{bar_km:g} km  (track errors ×{mt:g}: this bar = "
                                         f"{1000 * bar_km / mt:.3g} m of error)")
        with self._server.atomic():
            drawn_now = scene.draw_frame(self._server.scene, f.view, f.k, f.style)
        self._move_followers(f, drawn_now)

    # ------------------------------------------------------------------ cameras

    def on_connect(self, client):
        self.set_camera(client, "theatre")

    def on_disconnect(self, client):
        with self._lock:
            self._follow.pop(client.client_id, None)

    def set_camera(self, client, which: str):
        """Look straight down (north up) on the whole theatre or on the surveillance region."""
        if client is None:
            return
        with self._lock:
            self._follow[client.client_id] = None
        view = self._current_view()
        if which == "region" and view is not None:
            half = float(np.abs(view.geometry.terrain_en_m).max()) / 1000.0
            self._look(client, (0.0, 0.0), 2.2 * half)
        elif view is not None:
            pts = np.concatenate([np.zeros((1, 2))] + list(view.geometry.orbit_en_m)) / 1000.0
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            self._look(client, (lo + hi) / 2, 1.1 * float(np.max(hi - lo)))
        else:
            self._look(client, (0.0, -50.0), 300.0)

    @staticmethod
    def _look(client, centre_km, height_km):
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = (centre_km[0], centre_km[1] - 0.001 * height_km, height_km)
            client.camera.look_at = (centre_km[0], centre_km[1], 0.0)

    def _follow_client(self, client):
        if client is None or self.follow_target.value == "-":
            return
        with self._lock:
            self._follow[client.client_id] = self.follow_target.value
        self.request_frame()

    def _move_followers(self, f: _Frame, drawn_now_m):
        """Centre each following client's camera on its target, low enough to see its tracks' spread."""
        if not f.follow:
            return
        names = f.view.results.target_names
        truth = f.view.truth_en_m[f.k]
        clients = self._server.get_clients()
        for cid, target in f.follow.items():
            if target is None or cid not in clients or target not in names:
                continue
            j = names.index(target)
            spread = np.nanmax(np.abs(drawn_now_m[:, j] - truth[j])) if np.isfinite(drawn_now_m[:, j]).any() else 0.0
            self._look(clients[cid], truth[j] / 1000.0, max(3.0 * float(spread) / 1000.0, 1.0))
