"""The map's scene layers, drawn from a View (km, region frame: x east, y north, z up).

Static layers (once per map): terrain (shaded relief and contours), scale bar, outline, sensor
racetracks (legs in the sensor's colour, turns grey, where it reports nothing), the movers'
true paths. Per result: the static movers (surveyed / non-surveyed fiducials, or unused). Per
frame (dwell k of run 0): every computed mode's track trails and heads, false reports,
tentative tracks, true positions, 2-sigma ellipses of the tracks and of each sensor's bias
uncertainty mapped to the ground, aircraft and lines of sight, bias arrows, labels. Errors of
a few metres are invisible on a 200 km map, so track errors and ellipses are drawn magnified.

Also here: where the map is seen from (``CameraPose``: the opening view of the surveillance
region from the sensors' side, the whole theatre, a followed target), where labels go so that
they do not overlap (``label_layout``), and what the legend lists (``legend_entries``: only what
is drawn, with the covariances labelled by whose claim they are and how far their NEES says
they can be trusted).

Symbols, each drawn one way only: truth is black (paths as lines, positions as squares, the
true bias arrows solid); a mode's tracks are its colour (trails as lines, heads as circles,
2-sigma ellipses as solid rings; its estimated bias arrows dashed); static movers are large
diamonds in the colour of their role; bias footprints are dashed rings in the sensor's colour;
false reports grey sparkles; tentative tracks orange rounded squares.

One scene node per layer, replaced as a whole. Scene budget: software WebGL (no GPU, as on the
CI machines) redraws ~3000 thick line segments in ~0.1 s, and a redraw in progress delays the
plots; so trails are short and decimated, ellipses coarse, paths and orbits sampled at a few
hundred points. Mode colours come from ``core.api.mode_style``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core import api

from . import drawing
from .text import MAX_NAME_CHARS, one_line
from .view import View

TRAIL_S = 200
"""Trails show the last TRAIL_S seconds (every other dwell) unless the whole run is asked for."""
TENTATIVE_COLOUR = (255, 159, 0)
CROWDED_MOVERS = 20  # above this many movers the map draws the estimator's mode only, unlabelled
MAP_LABEL_KM = 0.3  # labels inside the region scale with the map: unreadable in the theatre view, clear in the region
TRACK_ELLIPSE_SIDES = 20
FOOTPRINT_SIDES = 32
LOS_PIECES = 40
SURVEYED_COLOUR, NON_SURVEYED_COLOUR, UNUSED_COLOUR = (230, 180, 0), (0, 170, 200), (130, 130, 130)
_LINES = {"thickness_units": "screen"}
LABEL_GAP_KM = 0.25  # a label box's distance from its point (clear of the 0.4 km static-mover diamond)
LABEL_MARKER_KM = 0.2  # half-size of the square around every labelled point that no label covers

CAMERA_FOV_RAD = math.radians(75.0)
"""Vertical field of view of viser's camera (three.js's default, which viser keeps)."""
OPENING_ELEVATION_RAD = math.radians(55.0)
"""The opening view looks down at 55 degrees: the ground reads as a map, the lines of sight
(about 5 degrees above the ground at 100 km and 9 km altitude) come in from the near edge."""
OPENING_ASPECT = 1.6
"""Width / height of the canvas assumed before a browser says (1600 x 1000, the issue's window)."""
FREE_WIDTH = 0.5
"""Share of the canvas width the region is fitted into, centred: the control panel covers the
right quarter of a 1600 px canvas (400 px) and the legend the bottom-left corner (390 px)."""
REGION_PAD_KM = 0.5
"""Room kept around the region's points in the opening view (a label's width)."""
FIT_MARGIN = 0.92
"""Share of the free half-width / half-height the framed points may reach."""
FOLLOW_MIN_HALF_KM, FOLLOW_MAX_HALF_KM, FOLLOW_NEIGHBOUR_KM = 1.0, 5.0, 3.0
"""A followed target's view: at least 2 km across, at most 10; neighbours within 3 km of it
are kept in view."""


def _rgb(mode: str) -> np.ndarray:
    return np.array(api.mode_style(mode).rgb, np.uint8)


def _at_height(en_km: np.ndarray, z_km: float) -> np.ndarray:
    """(N, 2) km -> (N, 3) km at height z_km."""
    en_km = np.asarray(en_km, float).reshape(-1, 2)
    return np.hstack([en_km, np.full((en_km.shape[0], 1), z_km)])


@dataclass(frozen=True)
class MapLayers:
    """The static layers' handles a frame or a control changes later."""

    relief: object
    contours: object
    scale_label: object
    bar_km: float


@dataclass(frozen=True)
class FrameStyle:
    """The Map folder's settings a frame is drawn with."""

    magnify_tracks: float
    magnify_bias: float
    whole_trail: bool
    arrows: bool


# ------------------------------------------------------------------ static layers

def geometry_key(g: api.SceneGeometry):
    """Equal for the same map (terrain grid and orbits)."""
    return id(g.terrain_en_m), g.orbit_en_m[0].tobytes()[:64] if g.orbit_en_m else b""


def draw_map(sc, g: api.SceneGeometry) -> MapLayers:
    """Terrain (relief and contours), scale bar, outline, orbits, true paths, sensor labels."""
    en = g.terrain_en_m / 1000.0
    e0, e1 = en[..., 0].min(), en[..., 0].max()
    n0, n1 = en[..., 1].min(), en[..., 1].max()
    post_m = 1000.0 * (e1 - e0) / max(en.shape[1] - 1, 1)
    # north-up (row 0 = north) turned south-up: viser draws an image's row 0 at its -y (south) edge
    img = drawing.hillshade_rgb(g.terrain_height_m, post_m, exaggeration=15.0)[::-1]
    relief = sc.add_image("/terrain/relief", img, render_width=e1 - e0, render_height=n1 - n0,
                          position=((e0 + e1) / 2, (n0 + n1) / 2, -0.05), cast_shadow=False, receive_shadow=False)
    segs, _ = drawing.contour_segments(en[..., 0], en[..., 1], g.terrain_height_m, 10.0, -0.04)
    contours = sc.add_line_segments("/terrain/contours", segs.astype(np.float32), (120, 100, 70), thickness=1.0,
                                    **_LINES)
    bar_km = float(10 ** np.floor(np.log10(max((e1 - e0) / 3, 1e-3))))
    bar = np.array([[e0 + 0.5, n0 + 0.5, 0.1], [e0 + 0.5 + bar_km, n0 + 0.5, 0.1]])
    ticks = np.array([[bar[0], bar[0] + [0, 0.3, 0]], [bar[1], bar[1] + [0, 0.3, 0]]])
    sc.add_line_segments("/scale_bar", np.concatenate([bar[None], ticks]), (0, 0, 0), thickness=3.0, **_LINES)
    scale_label = sc.add_label("/labels/scale_bar", "", position=(e0 + 0.5, n0 + 0.9, 0.1),
                               font_screen_scale=0.8)  # at the near corner of the opening view: screen-sized
    box = np.array([[e0, n0, 0], [e1, n0, 0], [e1, n1, 0], [e0, n1, 0], [e0, n0, 0]])
    sc.add_line_segments("/terrain/outline", drawing.polyline_segments(box), (90, 90, 90), thickness=1.5, **_LINES)
    _draw_orbits(sc, g)
    paths = [drawing.polyline_segments(_at_height(p / 1000.0, 0.0)) for p in g.mover_path_en_m]
    if paths:
        sc.add_line_segments("/truth/paths", np.concatenate(paths), drawing.TRUTH_COLOUR, thickness=1.0, **_LINES)
    for s, name in enumerate(g.sensor_names):
        sc.add_label(f"/labels/sensor-{s}", name, position=(0, 0, 0), font_screen_scale=0.9)
    return MapLayers(relief, contours, scale_label, bar_km)


def _draw_orbits(sc, g: api.SceneGeometry):
    legs, legc, turns = [], [], []
    for s, (oen, turn, alt) in enumerate(zip(g.orbit_en_m, g.orbit_in_turn, g.orbit_altitude_m, strict=True)):
        p = _at_height(oen / 1000.0, alt / 1000.0)
        seg_leg = drawing.masked_polyline_segments(p, ~turn)
        legs.append(seg_leg)
        legc.append(np.broadcast_to(np.array(drawing.SENSOR_COLOURS[s % 4], np.uint8), seg_leg.shape))
        turns.append(drawing.masked_polyline_segments(p, turn))
    sc.add_line_segments("/orbits/legs", np.concatenate(legs), np.concatenate(legc), thickness=3.0, **_LINES)
    sc.add_line_segments("/orbits/turns", np.concatenate(turns), drawing.TURN_COLOUR, thickness=1.5, **_LINES)


def draw_static_movers(sc, view: View):
    """The static movers, coloured by their role in the estimator's mode, and their labels."""
    g = view.geometry
    if not len(g.static_names):
        return
    known = np.all(np.isfinite(g.static_en_m), axis=-1)  # a recording's: only the surveyed ones are placed
    cols = np.array([ROLE_COLOURS[role] for role in static_roles(view)], np.uint8).reshape(-1, 3)[known]
    pts = _at_height(g.static_en_m[known] / 1000.0, 0.08)
    sc.add_point_cloud("/static_movers", pts.astype(np.float32), cols, point_size=0.4,
                       point_shape="diamond", precision="float32")


ROLES = ("surveyed", "non_surveyed", "unused")
ROLE_COLOURS = {"surveyed": SURVEYED_COLOUR, "non_surveyed": NON_SURVEYED_COLOUR, "unused": UNUSED_COLOUR}
ROLE_TEXT = {"surveyed": "static mover, a surveyed fiducial (known place)",
             "non_surveyed": "static mover, a non-surveyed fiducial (tracked place)",
             "unused": "static mover, not a fiducial of the estimator's mode"}


def focus_fiducials(view: View) -> frozenset:
    """The fiducial sources of the estimator's mode (none without one); a mode name may carry
    ``@coupled`` or be a ``+`` union, so it is parsed, never split."""
    focus = view.request.focus
    return api.parse_modes([focus])[0].fiducials if focus else frozenset()


def static_roles(view: View) -> list[str]:
    """Each static mover's role in the estimator's mode: "surveyed", "non_surveyed" or "unused"
    (the first ``fiducials.static_movers_used`` are fiducials, surveyed first where a union has both)."""
    parts, used = focus_fiducials(view), view.request.static_movers_used
    roles = []
    for j in range(len(view.geometry.static_names)):
        if j < used and "surveyed" in parts:
            roles.append("surveyed")
        elif j < used and "non_surveyed" in parts:
            roles.append("non_surveyed")
        else:
            roles.append("unused")
    return roles


# ------------------------------------------------------------------ one frame

def fiducial_targets(view: View) -> np.ndarray:
    """Target indices the focus mode takes as fiducials (static movers used; movers for tracks)."""
    parts = focus_fiducials(view)
    idx = []
    if "surveyed" in parts or "non_surveyed" in parts:
        idx += list(np.flatnonzero(view.results.is_static)[:view.request.static_movers_used])
    if "tracks" in parts:
        idx += list(view.mover_index)
    return np.array(idx, int)


def tentative_tracks(view: View, k: int) -> np.ndarray:
    """(n, 3) km: the tentative tracks of the estimator's mode (or the first) at dwell k, run 0
    (gnn / mht; none for the oracle). Drawn where they are, not magnified: they have no truth."""
    tr = view.results.est.tracker
    if tr is None:
        return np.zeros((0, 3))
    li = view.results.mode_names.index(view.footprint_mode)
    return _at_height(tr.view.tentative_en(k, li) / 1000.0, 0.045)


def trail_dwells(times_s: np.ndarray, k: int, whole: bool) -> np.ndarray:
    """The dwells a trail ending at dwell k joins: every other one over TRAIL_S (or the whole
    run), and k itself (software WebGL pays per segment)."""
    k0 = 0 if whole else int(np.searchsorted(times_s, times_s[k] - TRAIL_S))
    return np.unique(np.append(np.arange(k, k0 - 1, -2)[::-1], k))


def draw_frame(sc, view: View, k: int, style: FrameStyle) -> np.ndarray:
    """Draw the dynamic layers at dwell k (call it inside ``server.atomic()``); returns the
    drawn (magnified) track positions (L, T, 2) m at dwell k."""
    names = view.results.mode_names
    steps = trail_dwells(view.times_s, k, style.whole_trail)
    truth = view.truth_en_m[steps, None]
    # no truth (a recording): the tracks are drawn where they are, their errors unknown, not magnified
    truth = np.where(np.isfinite(truth), truth, view.track_en_m[steps])
    drawn_trail = truth + style.magnify_tracks * (view.track_en_m[steps] - truth)  # (len(steps), L, T, 2)
    # with many movers only the estimator's mode is drawn (software WebGL pays per segment)
    crowded = view.mover_index.size > CROWDED_MOVERS
    lanes = [names.index(view.footprint_mode)] if crowded else list(range(len(names)))
    _draw_trails(sc, view, steps, drawn_trail, lanes)
    _draw_tracks_now(sc, view, k, drawn_trail[-1], lanes, style.magnify_tracks)
    _draw_points(sc, view, k)
    _draw_footprints(sc, view, k, style.magnify_bias)
    _draw_aircraft(sc, view, k)
    _draw_arrows(sc, view, k, style)
    _draw_labels(sc, view, k, crowded)
    return drawn_trail[-1]


def _draw_labels(sc, view: View, k: int, crowded: bool):
    """The static movers' and movers' labels at dwell k, placed apart (one node each: no movers'
    labels for a crowd)."""
    g = view.geometry
    known = np.flatnonzero(np.all(np.isfinite(g.static_en_m), axis=-1))  # a recording: the surveyed only
    names = [g.static_names[j] for j in known]
    pts = [_at_height(g.static_en_m[known] / 1000.0, 0.08)]
    movers = [] if crowded else [j for j in view.mover_index if np.all(np.isfinite(view.truth_en_m[k, j]))]
    names += [view.results.target_names[j] for j in movers]
    pts.append(_at_height(view.truth_en_m[k, movers] / 1000.0, 0.1))
    folder = ["static"] * len(known) + ["movers"] * len(movers)
    for name, kind, (pos, anchor) in zip(names, folder, label_layout(np.concatenate(pts), names,
                                                                    opening_pose(g)), strict=True):
        sc.add_label(f"/labels/{kind}/{name}", name, position=tuple(pos), anchor=anchor,
                     font_size_mode="scene", font_scene_height=MAP_LABEL_KM)


def _draw_trails(sc, view: View, steps, drawn_trail, lanes):
    """Each drawn mode's track trails of the movers (the layer stays as it was if none has one)."""
    segs, cols = [], []
    for li in lanes:  # a few modes
        c = _rgb(view.results.mode_names[li])
        for j in view.mover_index:  # a few movers
            p = _at_height(drawn_trail[:, li, j] / 1000.0, 0.03)
            s_ = drawing.masked_polyline_segments(p, view.track_valid[steps, li, j])
            segs.append(s_)
            cols.append(np.broadcast_to(c, s_.shape))
    if segs and sum(len(s) for s in segs):
        sc.add_line_segments("/tracks/trails", np.concatenate(segs).astype(np.float32), np.concatenate(cols),
                             thickness=2.0, **_LINES)


def _draw_tracks_now(sc, view: View, k, drawn_now, lanes, magnify):
    """Track heads at dwell k and their 2-sigma ellipses (magnified as the errors)."""
    names = view.results.mode_names
    valid_now = view.track_valid[k].copy()  # (L, T)
    valid_now[[li for li in range(len(names)) if li not in lanes]] = False
    li_idx, tj = np.nonzero(valid_now)
    heads = _at_height(drawn_now[li_idx, tj] / 1000.0, 0.04)
    hcol = np.array([api.mode_style(names[i]).rgb for i in li_idx], np.uint8).reshape(-1, 3)
    sc.add_point_cloud("/tracks/heads", heads.astype(np.float32), hcol, point_size=0.12, point_shape="circle",
                       precision="float32")
    ell = drawing.ellipse_segments(drawn_now[li_idx, tj] / 1000.0, view.track_cov_m2[k, li_idx, tj], magnify, 0.05,
                                   n_sides=TRACK_ELLIPSE_SIDES)
    ecol = np.repeat(np.repeat(hcol, TRACK_ELLIPSE_SIDES, axis=0)[:, None], 2, axis=1)
    sc.add_line_segments("/ellipses/tracks", ell.astype(np.float32), ecol, thickness=1.5, **_LINES)


def _draw_points(sc, view: View, k):
    """False reports of the dwell, tentative tracks, true positions of the movers."""
    fv = view.false_valid[k]
    false_now = _at_height(view.false_en_m[k][fv] / 1000.0, 0.045)
    sc.add_point_cloud("/false_reports", false_now.astype(np.float32), (90, 90, 90), point_size=0.18,
                       point_shape="sparkle", precision="float32")
    sc.add_point_cloud("/tracks/tentative", tentative_tracks(view, k).astype(np.float32), TENTATIVE_COLOUR,
                       point_size=0.16, point_shape="rounded", precision="float32")
    truth_now = view.truth_en_m[k, view.mover_index]
    truth_now = _at_height(truth_now[np.all(np.isfinite(truth_now), axis=-1)] / 1000.0, 0.035)
    sc.add_point_cloud("/truth/now", truth_now.astype(np.float32), drawing.TRUTH_COLOUR, point_size=0.15,
                       point_shape="square", precision="float32")


def _draw_footprints(sc, view: View, k, magnify):
    """Each sensor's bias footprint (footprint_mode) at the fiducials and the region centre,
    dashed (FOOTPRINT_SIDES is even: every other side of each ring is drawn)."""
    S = len(view.results.sensor_names)
    at = np.append(fiducial_targets(view), len(view.results.target_names))  # fiducials, then the centre
    centres = np.concatenate([view.truth_en_m[k], np.zeros((1, 2))])[at]
    placed = np.all(np.isfinite(centres), axis=-1)  # a recording's fiducials have no true place: the centre only
    at, centres = at[placed], centres[placed]
    cen = np.broadcast_to(centres / 1000.0, (S,) + centres.shape).reshape(-1, 2)
    fp = view.footprint_at(k)[:, at].reshape(-1, 2, 2)
    fseg = drawing.dashed(drawing.ellipse_segments(cen, fp, magnify, 0.06, n_sides=FOOTPRINT_SIDES))
    fcol = np.repeat(np.array([drawing.SENSOR_COLOURS[s % 4] for s in range(S)], np.uint8),
                     centres.shape[0] * FOOTPRINT_SIDES // 2, axis=0)[:, None].repeat(2, axis=1)
    sc.add_line_segments("/ellipses/bias_footprints", fseg.astype(np.float32), fcol, thickness=1.5, **_LINES)


def _sensor_colours(view: View, k) -> np.ndarray:
    turn = view.sensor_in_turn[k]
    return np.array([drawing.TURN_COLOUR if turn[s] else drawing.SENSOR_COLOURS[s % 4] for s in range(turn.size)],
                    np.uint8)


def _draw_aircraft(sc, view: View, k):
    """Aircraft (grey in a turn), their lines of sight to the region centre, their labels."""
    pos = view.sensor_pos_m[k] / 1000.0  # (S, 3)
    turn = view.sensor_in_turn[k]
    scol = _sensor_colours(view, k)
    sc.add_point_cloud("/aircraft", pos.astype(np.float32), scol, point_size=2.5, point_shape="circle",
                       precision="float32")
    # in pieces: a single segment from an aircraft behind the camera (as in the opening view)
    # is drawn wrongly by three.js's wide lines; pieces wholly behind it are simply clipped
    los = drawing.split_segments(np.stack([pos, np.zeros_like(pos)], axis=1), LOS_PIECES)
    lcol = np.repeat(np.repeat(scol, LOS_PIECES, axis=0)[:, None], 2, axis=1)
    sc.add_line_segments("/los", los.astype(np.float32), lcol, thickness=1.5, **_LINES)
    for s, name in enumerate(view.results.sensor_names):
        sc.add_label(f"/labels/sensor-{s}", name + (" (turn)" if turn[s] else ""),
                     position=tuple(pos[s] + np.array([2.0, 2.0, 0.0])))


def _draw_arrows(sc, view: View, k, style: FrameStyle):
    """Each sensor's bias effect at the region centre: true as a solid black shaft, the
    estimator's mode's estimate as a dashed shaft in that mode's colour; the heads in the
    sensor's colour say which sensor's."""
    if not style.arrows:
        sc.add_line_segments("/bias_arrows", np.zeros((0, 2, 3), np.float32), (0, 0, 0))
        return
    off_true, off_est = view.offsets_at(k)
    lf = view.results.mode_names.index(view.footprint_mode)
    estimates = api.parse_modes([view.footprint_mode])[0].estimates_bias
    mode_rgb = _rgb(view.footprint_mode)
    mb = style.magnify_bias
    arrows, acol = [], []
    for s in range(len(view.results.sensor_names)):
        head = np.array(drawing.SENSOR_COLOURS[s % 4], np.uint8)
        if np.all(np.isfinite(off_true[s])):  # no true bias in a recording
            a = drawing.arrow_segments(np.zeros((1, 2)), mb * off_true[s] / 1000.0, 0.07)  # shaft, two head strokes
            arrows.append(a)
            acol.append(np.stack([np.array(drawing.TRUTH_COLOUR, np.uint8), head, head])[:, None].repeat(2, axis=1))
        if estimates:
            a = drawing.arrow_segments(np.zeros((1, 2)), mb * off_est[lf, s] / 1000.0, 0.075)
            shaft = drawing.dashed(drawing.split_segments(a[:1], 9))
            arrows.append(np.concatenate([shaft, a[1:]]))
            acol.append(np.concatenate([np.broadcast_to(mode_rgb, (shaft.shape[0], 2, 3)),
                                        np.broadcast_to(head, (2, 2, 3))]))
    if not arrows:
        sc.add_line_segments("/bias_arrows", np.zeros((0, 2, 3), np.float32), (0, 0, 0))
        return
    sc.add_line_segments("/bias_arrows", np.concatenate(arrows).astype(np.float32), np.concatenate(acol),
                         thickness=3.0, **_LINES)


# ------------------------------------------------------------------ cameras

@dataclass(frozen=True)
class CameraPose:
    """Where a camera is and what it looks at (km, region frame, +z up), and its vertical field
    of view. ``project`` maps points to the image plane: x right, y up, in units of tan(fov / 2)
    (the top edge of the picture is y = 1, the right edge x = aspect)."""

    position_km: tuple
    look_at_km: tuple
    fov_rad: float = CAMERA_FOV_RAD

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors; right is horizontal (the camera is never straight
        overhead: theatre_pose tilts it a thousandth)."""
        f = np.subtract(self.look_at_km, self.position_km).astype(float)
        f /= np.linalg.norm(f)
        r = np.cross(f, (0.0, 0.0, 1.0))
        r /= np.linalg.norm(r)
        return f, r, np.cross(r, f)

    def project(self, points_km) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) km -> (image-plane xy (N, 2) in units of tan(fov / 2), depth (N,) km
        along the view axis; behind the camera: depth <= 0)."""
        f, r, u = self.axes()
        v = np.asarray(points_km, float).reshape(-1, 3) - np.asarray(self.position_km, float)
        depth = v @ f
        t = math.tan(self.fov_rad / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.stack([v @ r, v @ u], axis=-1) / (depth[:, None] * t), depth

    def ground_footprint_km(self, aspect: float) -> np.ndarray:
        """(4, 2) where the picture's corner rays (bottom-left, bottom-right, top-right, top-left)
        meet the ground z = 0; NaN for a ray at or above the horizon."""
        f, r, u = self.axes()
        t = math.tan(self.fov_rad / 2)
        out = np.full((4, 2), np.nan)
        p = np.asarray(self.position_km, float)
        for i, (sx, sy) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
            ray = f + sx * aspect * t * r + sy * t * u
            if ray[2] < -1e-12:
                out[i] = (p + ray * (-p[2] / ray[2]))[:2]
        return out


def region_points_km(g: api.SceneGeometry) -> np.ndarray:
    """(N, 2) km: where something happens in the surveillance region: the static movers and the
    movers' true paths (sampled); the terrain's corners when the scenario has no target (or,
    recorded, none placed)."""
    pts = [np.asarray(g.static_en_m, float).reshape(-1, 2)] + [np.asarray(p, float) for p in g.mover_path_en_m]
    pts = np.concatenate(pts) / 1000.0
    pts = pts[np.all(np.isfinite(pts), axis=1)]  # a recording's static movers without a surveyed point
    if pts.shape[0] == 0:
        en = g.terrain_en_m.reshape(-1, 2) / 1000.0
        return _box_corners(en.min(axis=0), en.max(axis=0))
    return pts


def region_box_km(g: api.SceneGeometry, pad_km: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(lo (2,), hi (2,)) km: the box around region_points_km, padded."""
    pts = region_points_km(g)
    return pts.min(axis=0) - pad_km, pts.max(axis=0) + pad_km


def theatre_box_km(g: api.SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) km of the whole theatre: the region centre and every sensor's racetrack."""
    pts = np.concatenate([np.zeros((1, 2))] + [np.asarray(o, float) / 1000.0 for o in g.orbit_en_m])
    return pts.min(axis=0), pts.max(axis=0)


def toward_sensors(g: api.SceneGeometry) -> np.ndarray:
    """(2,) unit vector from the region centre toward where the opening view stands: just past
    the counter-clockwise end of the arc of the sensors' bearings (each racetrack's mean; a
    tenth of the arc, at least 3 degrees, past it). Seen from there every line of sight comes in
    from the bottom edge on the left, clear of the control panel on the right. South when the
    sensors surround the region (their arc over 150 degrees)."""
    b = np.array([math.atan2(m[0], m[1]) for m in (np.mean(o, axis=0) for o in g.orbit_en_m)
                  if np.linalg.norm(m) > 0])  # bearings, clockwise from north
    if b.size == 0:
        return np.array([0.0, -1.0])
    b = np.sort(np.mod(b, 2 * np.pi))
    gaps = np.diff(np.append(b, b[0] + 2 * np.pi))
    start = (int(np.argmax(gaps)) + 1) % b.size  # the arc begins after its widest gap
    arc = 2 * np.pi - float(gaps.max())
    if arc > math.radians(150.0):
        return np.array([0.0, -1.0])
    bearing = b[start] - max(0.1 * arc, math.radians(3.0))
    return np.array([math.sin(bearing), math.cos(bearing)])


def fit_pose(points_km, look_at_km, toward, elevation_rad: float = OPENING_ELEVATION_RAD,
             aspect: float = OPENING_ASPECT, fov_rad: float = CAMERA_FOV_RAD,
             free_width: float = FREE_WIDTH) -> CameraPose:
    """The camera looking at look_at_km from the horizontal direction ``toward`` (2,), down at
    elevation_rad, as close as it can be with every point (N, 2 or 3 km) inside the centred
    free share of the picture (``free_width`` of its width, all its height, FIT_MARGIN of each)."""
    pts = np.asarray(points_km, float)
    pts = np.hstack([pts, np.zeros((pts.shape[0], 1))]) if pts.shape[1] == 2 else pts
    c = np.array([look_at_km[0], look_at_km[1], look_at_km[2] if len(look_at_km) > 2 else 0.0])
    back = np.array([toward[0] * math.cos(elevation_rad), toward[1] * math.cos(elevation_rad),
                     math.sin(elevation_rad)])
    half_w, half_h = FIT_MARGIN * free_width * aspect, FIT_MARGIN

    def pose(d):
        return CameraPose(tuple(float(x) for x in c + d * back), tuple(float(x) for x in c), float(fov_rad))

    def fits(d):
        xy, depth = pose(d).project(pts)
        return bool(np.all(depth > 0) and np.all(np.abs(xy[:, 0]) <= half_w) and np.all(np.abs(xy[:, 1]) <= half_h))

    hi = max(float(np.max(np.linalg.norm(pts - c, axis=1))), 1e-3)
    while not fits(hi):
        hi *= 2.0
    lo = 0.0
    for _ in range(40):  # bisection to a part in 10^12 of the distance
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return pose(hi)


def _box_corners(lo, hi) -> np.ndarray:
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


_OPENING_POSES: dict = {}  # (id(g), aspect, fov) -> (g, pose): the labels ask every frame


def opening_pose(g: api.SceneGeometry, aspect: float = OPENING_ASPECT, fov_rad: float = CAMERA_FOV_RAD) -> CameraPose:
    """opening_view_pose, remembered for the last few maps (a fit costs a few milliseconds)."""
    key = (id(g), float(aspect), float(fov_rad))
    hit = _OPENING_POSES.get(key)
    if hit is not None and hit[0] is g:
        return hit[1]
    pose = opening_view_pose(g, aspect, fov_rad)
    if len(_OPENING_POSES) > 16:
        _OPENING_POSES.clear()
    _OPENING_POSES[key] = (g, pose)
    return pose


def opening_view_pose(g: api.SceneGeometry, aspect: float = OPENING_ASPECT,
                      fov_rad: float = CAMERA_FOV_RAD) -> CameraPose:
    """The opening view: every static mover and every mover's path, with REGION_PAD_KM around
    them, seen from the sensors' side (their lines of sight come in from the near edge), looking
    at the centre of their box."""
    pts = region_points_km(g)
    ring = REGION_PAD_KM * np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)
    lo, hi = region_box_km(g)
    return fit_pose((pts[:, None] + ring).reshape(-1, 2), (lo + hi) / 2, toward_sensors(g), aspect=aspect,
                    fov_rad=fov_rad)


def theatre_pose(g: api.SceneGeometry, aspect: float = OPENING_ASPECT, fov_rad: float = CAMERA_FOV_RAD) -> CameraPose:
    """Straight down (north up; tilted a thousandth so the heading is defined) on the whole theatre."""
    lo, hi = theatre_box_km(g)
    c = (lo + hi) / 2
    span = float(np.max(hi - lo))
    height = 1.1 * span / 2 / math.tan(fov_rad / 2) / min(1.0, aspect * FREE_WIDTH)
    return CameraPose((c[0], c[1] - 0.001 * height, height), (c[0], c[1], 0.0), fov_rad)


def follow_half_km(view: View, k: int, j: int, drawn_now_m: np.ndarray, magnify: float) -> float:
    """Half the width of a followed target's view (km): its drawn tracks' spread and their
    magnified 2-sigma ellipses, and its neighbours within FOLLOW_NEIGHBOUR_KM, with room around
    them; between FOLLOW_MIN_HALF_KM and FOLLOW_MAX_HALF_KM."""
    truth = view.truth_en_m[k]
    d = drawn_now_m[:, j] - truth[j]
    spread_km = float(np.nanmax(np.linalg.norm(d, axis=-1))) / 1000.0 if np.isfinite(d).any() else 0.0
    valid = view.track_valid[k, :, j]
    ell_km = 0.0
    if valid.any():
        vals = np.linalg.eigvalsh(view.track_cov_m2[k, valid, j])
        ell_km = 2.0 * magnify * float(np.sqrt(np.clip(vals, 0.0, None)).max()) / 1000.0
    dist_km = np.linalg.norm(truth - truth[j], axis=-1) / 1000.0
    dist_km[j] = np.inf
    near = dist_km[dist_km <= FOLLOW_NEIGHBOUR_KM]
    half = max(1.3 * (spread_km + ell_km), 1.15 * float(near.max()) if near.size else 0.0)
    return float(np.clip(half, FOLLOW_MIN_HALF_KM, FOLLOW_MAX_HALF_KM))


def follow_pose(g: api.SceneGeometry, centre_km, half_km: float, aspect: float = OPENING_ASPECT,
                fov_rad: float = CAMERA_FOV_RAD) -> CameraPose:
    """A followed target's view: the square of half-width half_km around it, from the sensors' side."""
    c = np.asarray(centre_km, float)[:2]
    return fit_pose(_box_corners(c - half_km, c + half_km), c, toward_sensors(g), aspect=aspect, fov_rad=fov_rad)


# ------------------------------------------------------------------ labels

def label_layout(points_km: np.ndarray, names, pose: CameraPose, font_km: float = MAP_LABEL_KM):
    """Where each label goes so that none covers another or another labelled point, seen from
    ``pose``: [(position (3,) km, viser anchor name)], one per point (N, 3) km and name.

    Scene labels are billboards: a box of (w, h) km spanned by the camera's right and up axes at
    the point's depth, so it shows as (w, h) / depth in the image plane, and an offset along those
    axes keeps the depth. The boxes are placed in the image plane (drawing.place_labels), then
    the offsets are taken back to the scene."""
    pts = np.asarray(points_km, float).reshape(-1, 3)
    if pts.shape[0] == 0:
        return []
    _, r, u = pose.axes()
    xy, depth = pose.project(pts)
    t = math.tan(pose.fov_rad / 2)
    per_km = 1.0 / (depth * t)  # image-plane units per km at each point's depth
    sizes = np.array([drawing.label_box_size(one_line(n, MAX_NAME_CHARS), font_km) for n in names]) * per_km[:, None]
    sides, offsets, _ = drawing.place_labels(xy, sizes, LABEL_GAP_KM * per_km, LABEL_MARKER_KM * per_km,
                                             margin=0.05 * font_km * float(per_km.min()))
    out = []
    for i, side in enumerate(sides):
        off_km = offsets[i] / per_km[i]
        out.append((pts[i] + off_km[0] * r + off_km[1] * u, drawing.label_anchor(side)))
    return out


def label_screen_boxes(layout, names, pose: CameraPose, font_km: float = MAP_LABEL_KM) -> np.ndarray:
    """(N, 4) image-plane boxes (x0, y0, x1, y1) of labels laid out at (position, anchor), as
    viser draws them seen from ``pose`` (billboards of drawing.label_box_size, anchored at the
    named corner or edge centre)."""
    _, r, u = pose.axes()
    boxes = []
    for (pos, anchor), name in zip(layout, names, strict=True):
        w, h = drawing.label_box_size(one_line(name, MAX_NAME_CHARS), font_km)
        vert, horiz = anchor.split("-")
        x0 = {"left": 0.0, "center": -w / 2, "right": -w}[horiz]
        y0 = {"bottom": 0.0, "center": -h / 2, "top": -h}[vert]
        corners = [pos + (x0 + a) * r + (y0 + b) * u for a in (0.0, w) for b in (0.0, h)]
        xy, _ = pose.project(np.array(corners))
        boxes.append(np.r_[xy.min(axis=0), xy.max(axis=0)])
    return np.array(boxes).reshape(-1, 4)


# ------------------------------------------------------------------ legend

@dataclass(frozen=True)
class Claim:
    """How far a mode's covariances on the map can be trusted: whose they are and their NEES
    averaged over the window (NaN where the mode has none) against the 95% band of the run
    average (Results.track_nees_frame, Results.bias_nees)."""

    whose: str
    static_nees: float
    static_band: tuple
    bias_nees: float
    bias_band: tuple

    @staticmethod
    def verdict(nees: float, band) -> str:
        if not np.isfinite(nees) or not np.all(np.isfinite(band)):
            return ""
        return "overconfident" if nees > band[1] else "underconfident" if nees < band[0] else "consistent"


def covariance_claims(res: api.Results) -> dict[str, Claim]:
    """Per mode: whose covariance its ellipses and footprints are, and their NEES."""
    t0, t1 = res.window()
    frame = res.track_nees_frame()
    static = frame[(frame["targets"] == "static_movers") & (frame["time_s"] >= t0) & (frame["time_s"] <= t1)]
    out = {}
    for mode in res.mode_names:
        m = api.parse_modes([mode])[0]
        whose = ("the coupled filter's covariance" if m.coupled else "the decoupled filter's claim"
                 if m.estimates_bias else "the track filter's claim")
        rows = static[static["mode"] == mode]
        s_nees, s_band = _window_mean(rows["nees_mean"]), (_window_mean(rows["band_lo"]), _window_mean(rows["band_hi"]))
        b_nees, b_band = float("nan"), (float("nan"), float("nan"))
        if m.estimates_bias:
            series, band = res.bias_nees(mode)
            b_nees, b_band = _window_mean(series), (float(band[0]), float(band[1]))
        out[mode] = Claim(whose, s_nees, s_band, b_nees, b_band)
    return out


def _window_mean(values) -> float:
    v = np.asarray(values, float)
    return float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")


def _nees_text(nees: float, band, ideal: int) -> str:
    verdict = Claim.verdict(nees, band)
    if not verdict:
        return ""
    return f"{verdict}: NEES ≈ {nees:.3g}, 95% band {band[0]:.2g}-{band[1]:.2g}, ideal {ideal}"


@dataclass(frozen=True)
class LegendEntry:
    """One line of the map's legend: a symbol drawn in rgb and plain text (kind "item"), or a
    heading or a note (no symbol)."""

    symbol: str
    rgb: tuple | None
    text: str
    kind: str = "item"


def _heading(text: str) -> LegendEntry:
    return LegendEntry("", None, text, "heading")


def legend_entries(view: View, style: FrameStyle, claims: dict[str, Claim] | None = None) -> list[LegendEntry]:
    """What the map draws for this result and these settings, one entry per symbol, in the
    symbols' own colours: tracks of every drawn mode (and whose claim their static-mover rings
    are), truth, static movers by their role in the estimator's mode (only the roles present),
    sensors, bias footprints and arrows of the estimator's mode, false reports (where run 0 has
    any) and tentative tracks (gnn / mht only)."""
    res, g = view.results, view.geometry
    claims = claims or {}
    crowded = view.mover_index.size > CROWDED_MOVERS
    drawn = [view.footprint_mode] if crowded else list(res.mode_names)
    out = [_heading(f"Tracks of run 0: trail, head, 2σ ring (errors ×{style.magnify_tracks:g})")]
    out += [LegendEntry("━●◯", api.mode_style(m).rgb, f"{m}: {api.mode_style(m).label}") for m in drawn]
    if len(g.static_names) and (note := _static_rings_note(drawn, claims)):
        out.append(LegendEntry("", None, note, "note"))
    if view.recorded:
        out.append(LegendEntry("", None, "recorded data: no truth; the tracks are drawn where they are "
                                         "(not magnified)", "note"))
    else:
        out.append(LegendEntry("━■", drawing.TRUTH_COLOUR, "truth (black): paths of the movers, positions now"))
    roles = static_roles(view)
    if roles:
        out.append(_heading(f"Static movers, as {view.request.focus or 'no estimator'} uses them"))
        out += [LegendEntry("◆", ROLE_COLOURS[r], ROLE_TEXT[r]) for r in ROLES if r in roles]
    out.append(_heading("Sensors"))
    for s, name in enumerate(g.sensor_names):
        out.append(LegendEntry("●━◌", drawing.SENSOR_COLOURS[s % 4],
                               f"{one_line(name, MAX_NAME_CHARS)} (grey: in turn, no reports): aircraft, "
                               + ("its path through its dwells" if view.recorded else "racetrack")
                               + ", line of sight; dashed rings: its bias footprints"))
    out += _bias_entries(view, style, claims.get(view.footprint_mode))
    if bool(np.any(view.false_valid)):
        out.append(LegendEntry("✦", (90, 90, 90), "the recording's reports of the dwell" if view.recorded
                               else "false reports of the dwell (run 0)"))
    if res.est.tracker is not None:
        out.append(LegendEntry("▢", TENTATIVE_COLOUR, f"tentative (unconfirmed) tracks of {view.footprint_mode} "
                                                      "(run 0, where they are: not magnified)"))
    return out


def _static_rings_note(modes, claims: dict[str, Claim]) -> str:
    """Whose claim the rings at the static movers (their tracks' 2-sigma ellipses) are, by mode,
    with their NEES (2 dof), modes of the same kind and verdict together."""
    groups: dict[tuple, list] = {}
    band = None
    for m in modes:
        c = claims.get(m)
        if c is None or not (verdict := Claim.verdict(c.static_nees, c.static_band)):
            continue
        groups.setdefault((c.whose, verdict), []).append((m, c.static_nees))
        band = band or c.static_band
    if not groups:
        return ""
    parts = [f"{whose} in {', '.join(m for m, _ in ms)} ({verdict}: NEES ≈ {', '.join(f'{v:.3g}' for _, v in ms)})"
             for (whose, verdict), ms in groups.items()]
    return (f"The rings at the static movers are their tracks' 2σ: {'; '.join(parts)}; "
            f"ideal 2, 95% band {band[0]:.2g}-{band[1]:.2g}.")


def _bias_entries(view: View, style: FrameStyle, claim: Claim | None) -> list[LegendEntry]:
    mode = view.footprint_mode
    estimates = api.parse_modes([mode])[0].estimates_bias
    if not estimates:
        whose = "the bias prior (nothing is estimated)"
    elif claim is None:
        whose = "the filter's claim"
    else:
        nt = _nees_text(claim.bias_nees, claim.bias_band, 5)
        whose = claim.whose + (f" ({nt})" if nt else "")
    out = [LegendEntry("", None, f"Bias footprints of {mode} (×{style.magnify_bias:g}): the 2σ ground error each "
                                 f"sensor's bias leaves, at the fiducials and the region centre; {whose}.", "note")]
    if style.arrows:
        out.append(LegendEntry("➜", drawing.TRUTH_COLOUR, f"true bias effect at the region centre (solid black, "
                                                          f"×{style.magnify_bias:g}; head: the sensor's colour)"))
        if estimates:
            out.append(LegendEntry("⇢", api.mode_style(mode).rgb, f"{mode}'s estimate of it (dashed, its colour)"))
    return out
