"""The map's scene layers, drawn from a View (km, region frame: x east, y north, z up).

Static layers (once per map): terrain (shaded relief and contours), scale bar, outline, sensor
racetracks (legs in the sensor's colour, turns grey, where it reports nothing), the movers'
true paths. Per result: the static movers (surveyed / non-surveyed fiducials, or unused). Per
frame (dwell k of run 0): every computed mode's track trails and heads, false reports,
tentative tracks, true positions, 2-sigma ellipses of the tracks and of each sensor's bias
uncertainty mapped to the ground, aircraft and lines of sight, bias arrows, labels. Errors of
a few metres are invisible on a 200 km map, so track errors and ellipses are drawn magnified.

One scene node per layer, replaced as a whole. Scene budget: software WebGL (no GPU, as on the
CI machines) redraws ~3000 thick line segments in ~0.1 s, and a redraw in progress delays the
plots; so trails are short and decimated, ellipses coarse, paths and orbits sampled at a few
hundred points. Mode colours come from ``core.api.mode_style``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core import api

from . import drawing
from .view import View

TRAIL_S = 200
"""Trails show the last TRAIL_S seconds (every other dwell) unless the whole run is asked for."""
TENTATIVE_COLOUR = (255, 159, 0)
CROWDED_MOVERS = 20  # above this many movers the map draws the estimator's mode only, unlabelled
MAP_LABEL_KM = 0.3  # labels inside the region scale with the map: unreadable in the theatre view, clear in the region
TRACK_ELLIPSE_SIDES = 20
FOOTPRINT_SIDES = 32
SURVEYED_COLOUR, NON_SURVEYED_COLOUR, UNUSED_COLOUR = (230, 180, 0), (0, 170, 200), (130, 130, 130)
_LINES = {"thickness_units": "screen"}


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
    img = drawing.hillshade_rgb(g.terrain_height_m, post_m, exaggeration=15.0)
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
                               font_size_mode="scene", font_scene_height=MAP_LABEL_KM)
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
    parts = (view.request.focus or "").split("+")
    used = view.request.static_movers_used
    cols = []
    for j in range(len(g.static_names)):
        if j < used and "surveyed" in parts:
            cols.append(SURVEYED_COLOUR)
        elif j < used and "non_surveyed" in parts:
            cols.append(NON_SURVEYED_COLOUR)
        else:
            cols.append(UNUSED_COLOUR)
    if not len(g.static_names):
        return
    pts = _at_height(g.static_en_m / 1000.0, 0.08)
    sc.add_point_cloud("/static_movers", pts.astype(np.float32), np.array(cols, np.uint8), point_size=0.4,
                       point_shape="diamond", precision="float32")
    for j, name in enumerate(g.static_names):
        sc.add_label(f"/labels/static/{name}", name, position=tuple(pts[j] + np.array([0.25, 0.25, 0.0])),
                     font_size_mode="scene", font_scene_height=MAP_LABEL_KM)


# ------------------------------------------------------------------ one frame

def fiducial_targets(view: View) -> np.ndarray:
    """Target indices the focus mode takes as fiducials (static movers used; movers for tracks)."""
    parts = (view.request.focus or "").split("+")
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
    for j in ([] if crowded else view.mover_index):  # one label node each: not for a crowd
        name = view.results.target_names[j]
        sc.add_label(f"/labels/movers/{name}", name, position=(view.truth_en_m[k, j, 0] / 1000.0 + 0.25,
                                                              view.truth_en_m[k, j, 1] / 1000.0 + 0.25, 0.1),
                     font_size_mode="scene", font_scene_height=MAP_LABEL_KM)
    return drawn_trail[-1]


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
                       point_size=0.16, point_shape="diamond", precision="float32")
    truth_now = _at_height(view.truth_en_m[k, view.mover_index] / 1000.0, 0.035)
    sc.add_point_cloud("/truth/now", truth_now.astype(np.float32), drawing.TRUTH_COLOUR, point_size=0.15,
                       point_shape="square", precision="float32")


def _draw_footprints(sc, view: View, k, magnify):
    """Each sensor's bias footprint (footprint_mode) at the fiducials and the region centre."""
    S = len(view.results.sensor_names)
    at = np.append(fiducial_targets(view), len(view.results.target_names))  # fiducials, then the centre
    centres = np.concatenate([view.truth_en_m[k], np.zeros((1, 2))])[at]
    cen = np.broadcast_to(centres / 1000.0, (S,) + centres.shape).reshape(-1, 2)
    fp = view.footprint_at(k)[:, at].reshape(-1, 2, 2)
    fseg = drawing.ellipse_segments(cen, fp, magnify, 0.06, n_sides=FOOTPRINT_SIDES)
    fcol = np.repeat(np.array([drawing.SENSOR_COLOURS[s % 4] for s in range(S)], np.uint8),
                     centres.shape[0] * FOOTPRINT_SIDES, axis=0)[:, None].repeat(2, axis=1)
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
    los = np.stack([pos, np.zeros_like(pos)], axis=1)
    sc.add_line_segments("/los", los.astype(np.float32), np.repeat(scol[:, None], 2, axis=1), thickness=1.0, **_LINES)
    for s, name in enumerate(view.results.sensor_names):
        sc.add_label(f"/labels/sensor-{s}", name + (" (turn)" if turn[s] else ""),
                     position=tuple(pos[s] + np.array([2.0, 2.0, 0.0])))


def _draw_arrows(sc, view: View, k, style: FrameStyle):
    """True (dark) and estimated (light) bias effect of each sensor at the region centre."""
    if not style.arrows:
        sc.add_line_segments("/bias_arrows", np.zeros((0, 2, 3), np.float32), (0, 0, 0))
        return
    off_true, off_est = view.offsets_at(k)
    lf = view.results.mode_names.index(view.footprint_mode)
    estimates = api.parse_modes([view.footprint_mode])[0].estimates_bias
    mb = style.magnify_bias
    arrows, acol = [], []
    for s in range(len(view.results.sensor_names)):
        c = np.array(drawing.SENSOR_COLOURS[s % 4], float)
        arrows.append(drawing.arrow_segments(np.zeros((1, 2)), mb * off_true[s] / 1000.0, 0.07))
        acol.append(np.broadcast_to((0.6 * c).astype(np.uint8), (3, 2, 3)))
        if estimates:
            arrows.append(drawing.arrow_segments(np.zeros((1, 2)), mb * off_est[lf, s] / 1000.0, 0.075))
            acol.append(np.broadcast_to((0.5 * c + 127).astype(np.uint8), (3, 2, 3)))
    sc.add_line_segments("/bias_arrows", np.concatenate(arrows).astype(np.float32), np.concatenate(acol),
                         thickness=3.0, **_LINES)
