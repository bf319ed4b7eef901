"""The Map folder, the map's legend and the 3-D scene: what is drawn (app/scene.py) and from
where it is seen.

The legend sits in a small floating window over the bottom-left corner of the map, open from
the first load: on the map itself (where a first-time viewer looks), not in the control panel,
where it would push the status and the plots down or hide in a closed folder; it lists only the
symbols drawn (``scene.legend_entries``). The same window holds the one-click view choice
(surveillance region / whole theatre / follow the target chosen in the Map folder).
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import drawing, scene
from ..text import html_text
from ..view import View
from .playback import PlaybackPanel

VIEWS = ("surveillance region", "whole theatre", "follow target")
LEGEND_WIDTH_PX, LEGEND_MARGIN_PX = 380, 12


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
        self._claims: tuple = (None, {})  # (the Results, scene.covariance_claims of it)
        self._drawing = False
        self._frame_wanted = False
        self.extra_legend: list[Callable[[], list]] = []
        """Legend entries of layers other panels draw (the Plan folder's map, the edit handles):
        callables giving ``scene.LegendEntry`` lists, appended to the legend; ``show_legend()``
        after they change."""
        self.legend_window = gui.add_panel()
        with self.legend_window.add_tab("Map legend"):
            self.view_choice = gui.add_button_group("view", VIEWS)
            self.view_choice.on_click(lambda e: self._choose_view(e.client, e.target.value))
            self.legend = gui.add_html("<div style='font-size:12px'>Map legend: waiting for the first result…</div>")
        self.legend_window.float(x=LEGEND_MARGIN_PX, y=-LEGEND_MARGIN_PX, width=LEGEND_WIDTH_PX)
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
                h.on_update(lambda e: self._style_changed())
            self.follow_target = gui.add_dropdown("follow", ("-",), hint="the target the view \"follow target\" "
                                                  "(in the map's legend window) follows")

    # ------------------------------------------------------------------ a new result

    def show_follow_options(self, view: View):
        g = view.geometry
        fopts = ("-",) + g.mover_names + g.static_names
        if self.follow_target.options != fopts:
            self.follow_target.options = fopts
            if g.mover_names:
                self.follow_target.value = g.mover_names[-1]

    def show_static(self, view: View):
        """The layers that change with a result only: the map (when it is another: framed anew
        for everyone, and for browsers still to come), the static movers and the legend."""
        sc = self._server.scene
        key = scene.geometry_key(view.geometry)
        claims = scene.covariance_claims(view.results)  # outside the lock (a few tens of ms)
        with self._lock:
            self._claims = (view.results, claims)
            if key != self._map_key:
                self._map_key = key
                self._layers = scene.draw_map(sc, view.geometry)
                self._apply_terrain_style()
                pose = scene.opening_pose(view.geometry)
                cam = self._server.initial_camera
                cam.up, cam.position, cam.look_at = (0.0, 0.0, 1.0), pose.position_km, pose.look_at_km
                for client in self._server.get_clients().values():
                    self.set_camera(client, "region")
        scene.draw_static_movers(sc, view)
        self.show_legend(view)

    def _apply_terrain_style(self):
        style = self.terrain_style.value
        with self._lock:
            if self._layers is not None:
                self._layers.relief.visible = style == "shaded relief"
                self._layers.contours.visible = style == "contours"

    def frame_style(self) -> scene.FrameStyle:
        """The Map folder's settings now."""
        return scene.FrameStyle(float(self.magnify_tracks.value), float(self.magnify_bias.value),
                                self.trail.value == "whole run", bool(self.show_arrows.value))

    def show_legend(self, view: View | None = None):
        """The legend of what the map draws for the shown result and the Map folder's settings."""
        view = view if view is not None else self._current_view()
        if view is None:
            return
        with self._lock:
            res, claims = self._claims
            claims = claims if res is view.results else {}
        extra = [e for entries in self.extra_legend for e in entries()]
        self.legend.content = legend_html(scene.legend_entries(view, self.frame_style(), claims) + extra)

    def _style_changed(self):
        self.show_legend()
        self.request_frame()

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
            style = self.frame_style()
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
        self.set_camera(client, "region")

    def on_disconnect(self, client):
        with self._lock:
            self._follow.pop(client.client_id, None)

    def _choose_view(self, client, which: str):
        if which == "follow target":
            self._follow_client(client)
        else:
            self.set_camera(client, "theatre" if which == "whole theatre" else "region")

    def pose_for(self, client, which: str) -> scene.CameraPose | None:
        """The camera pose of a view ("region" or "theatre") for a client's picture (None before
        the first result)."""
        view = self._current_view()
        if view is None:
            return None
        aspect, fov = _picture(client)
        if which == "region":
            return scene.opening_pose(view.geometry, aspect, fov)
        return scene.theatre_pose(view.geometry, aspect, fov)

    def set_camera(self, client, which: str):
        """Frame the surveillance region from the sensors' side ("region") or look straight down
        on the whole theatre ("theatre"); stops following."""
        if client is None:
            return
        with self._lock:
            self._follow[client.client_id] = None
        pose = self.pose_for(client, which)
        if pose is None:  # before the first result: a wide view south of the region
            pose = scene.CameraPose((0.0, -50.3, 300.0), (0.0, -50.0, 0.0))
        self._look(client, pose)

    @staticmethod
    def _look(client, pose: scene.CameraPose):
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = pose.position_km
            client.camera.look_at = pose.look_at_km

    def _follow_client(self, client):
        if client is None or self.follow_target.value == "-":
            return
        with self._lock:
            self._follow[client.client_id] = self.follow_target.value
        self.request_frame()

    def _move_followers(self, f: _Frame, drawn_now_m):
        """Each following client's camera on its target, from the sensors' side, wide enough for
        its tracks, their magnified ellipses and its neighbours (scene.follow_half_km)."""
        if not f.follow:
            return
        names = f.view.results.target_names
        clients = self._server.get_clients()
        for cid, target in f.follow.items():
            if target is None or cid not in clients or target not in names:
                continue
            j = names.index(target)
            centre_m = f.view.truth_en_m[f.k, j]
            if not np.all(np.isfinite(centre_m)):  # no truth (a recording): where its tracks are drawn
                tracked = drawn_now_m[:, j][np.all(np.isfinite(drawn_now_m[:, j]), axis=-1)]
                if not len(tracked):
                    continue
                centre_m = tracked.mean(axis=0)
            half = scene.follow_half_km(f.view, f.k, j, drawn_now_m, f.style.magnify_tracks)
            aspect, fov = _picture(clients[cid])
            self._look(clients[cid], scene.follow_pose(f.view.geometry, centre_m / 1000.0, half, aspect, fov))


def _picture(client) -> tuple[float, float]:
    """(aspect, vertical fov) of a client's picture, as its browser reported them (the defaults
    before it has)."""
    cam = getattr(client, "camera", None)
    try:
        aspect, fov = float(cam.aspect), float(cam.fov)
    except (AttributeError, TypeError, ValueError):
        return scene.OPENING_ASPECT, scene.CAMERA_FOV_RAD
    ok = np.isfinite(aspect) and aspect > 0.2 and np.isfinite(fov) and 0.05 < fov < 3.0
    return (aspect, fov) if ok else (scene.OPENING_ASPECT, scene.CAMERA_FOV_RAD)


def legend_html(entries) -> str:
    """The legend as HTML: every text through html_text (names come from scenario files)."""
    rows = []
    for e in entries:
        if e.kind == "heading":
            rows.append(f"<div style='font-weight:600;margin-top:5px'>{html_text(e.text)}</div>")
        elif e.kind == "note":
            rows.append(f"<div style='font-style:italic;color:#444'>{html_text(e.text)}</div>")
        else:
            rows.append(f"<div style='padding-left:3.2em;text-indent:-3.2em'><span style='display:inline-block;"
                        f"width:3.2em;text-indent:0;color:{drawing.css(e.rgb)}'>{html_text(e.symbol)}</span>"
                        f"{html_text(e.text)}</div>")
    return ("<div style='font-size:11.5px;line-height:1.3;max-height:46vh;overflow-y:auto'>"
            + "".join(rows) + "</div>")
