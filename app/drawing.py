"""Geometry for the map, as plain arrays: polylines, ellipses, arrows, shaded relief, contours.

Everything here is NumPy in, NumPy out (kilometres for the scene, metres for inputs where a
name says so); the dashboard hands the arrays to viser, one scene node per layer.
"""
from __future__ import annotations

import numpy as np

# Colours (RGB 0-255) of what is not a mode; the modes' are core.api.mode_style(name).rgb. The
# sensors' are dark shades outside the modes' palette (tab10-like: green, red, orange, brown,
# blue, purple, pink, cyan), so that a sensor's footprint never reads as a mode's ellipse.
SENSOR_COLOURS = ((30, 45, 125), (120, 105, 0), (0, 105, 95), (115, 30, 95))
TURN_COLOUR = (150, 150, 150)
TRUTH_COLOUR = (30, 30, 30)
"""Truth is black everywhere on the map: paths, positions and the true bias arrows."""

LABEL_CHAR_EM = 0.62
"""Advance width of one character of a scene label, in em: the system sans-serif font viser's
labels are drawn with measures 0.5-0.6 em for digits, lower case and "-"; 0.62 bounds them."""
LABEL_LINE_EM = 1.2
"""Height of a label's line box (ascent + descent), in em."""
LABEL_PAD = 0.2
"""viser's padding around a label's text, each side, as a fraction of the line height
(client/src/label/labelLayout.ts, BACKGROUND_PADDING_FRACTION)."""


def css(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N, 3) points -> (N-1, 2, 3) segments joining consecutive points."""
    return np.stack([points[:-1], points[1:]], axis=1)


def masked_polyline_segments(points: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Segments of a polyline whose both ends are kept: (M, 2, 3)."""
    seg = polyline_segments(points)
    return seg[keep[:-1] & keep[1:]]


def ellipse_segments(centres_km: np.ndarray, cov_m2: np.ndarray, scale: float, z_km: float,
                     n_sides: int = 32) -> np.ndarray:
    """Closed ellipses of 2 sigma (times scale) around centres: (N * n_sides, 2, 3) segments (km).

    centres_km : (N, 2); cov_m2 : (N, 2, 2) horizontal covariance in m^2. A rank-one
    covariance (a road-constrained track) gives a line along its road.
    """
    centres_km = np.asarray(centres_km, float).reshape(-1, 2)
    cov = np.asarray(cov_m2, float).reshape(-1, 2, 2)
    if centres_km.shape[0] == 0:
        return np.zeros((0, 2, 3))
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    vals, vecs = np.linalg.eigh(cov)
    radii_km = 2.0 * scale * np.sqrt(np.clip(vals, 0.0, None)) / 1000.0  # (N, 2)
    ang = np.linspace(0.0, 2 * np.pi, n_sides + 1)
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (n+1, 2)
    pts = centres_km[:, None, :] + np.einsum("nij,nj,kj->nki", vecs, radii_km, unit)
    pts3 = np.concatenate([pts, np.full(pts.shape[:2] + (1,), z_km)], axis=-1)
    seg = np.stack([pts3[:, :-1], pts3[:, 1:]], axis=2)  # (N, n, 2, 3)
    return seg.reshape(-1, 2, 3)


def dashed(segments: np.ndarray) -> np.ndarray:
    """Every other segment of a polyline's or ellipse's segments (M, 2, 3): a dashed line."""
    return segments[::2]


def split_segments(segments: np.ndarray, pieces: int) -> np.ndarray:
    """Each segment (M, 2, 3) cut into ``pieces`` equal ones: (M * pieces, 2, 3)."""
    seg = np.asarray(segments, float)
    f = np.linspace(0.0, 1.0, pieces + 1)[None, :, None]
    pts = seg[:, :1] + f * (seg[:, 1:] - seg[:, :1])  # (M, pieces + 1, 3)
    return np.stack([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 2, 3)


def arrow_segments(tails_km: np.ndarray, vectors_km: np.ndarray, z_km: float, head: float = 0.25) -> np.ndarray:
    """Arrows (shaft and two head strokes) from tails along vectors: (3N, 2, 3) segments."""
    tails_km = np.asarray(tails_km, float).reshape(-1, 2)
    v = np.asarray(vectors_km, float).reshape(-1, 2)
    tips = tails_km + v
    back = -v * head
    c, s = np.cos(0.45), np.sin(0.45)
    left = np.stack([c * back[:, 0] - s * back[:, 1], s * back[:, 0] + c * back[:, 1]], axis=-1)
    right = np.stack([c * back[:, 0] + s * back[:, 1], -s * back[:, 0] + c * back[:, 1]], axis=-1)
    starts = np.concatenate([tails_km, tips, tips])
    ends = np.concatenate([tips, tips + left, tips + right])
    z = np.full((starts.shape[0], 1), z_km)
    return np.stack([np.hstack([starts, z]), np.hstack([ends, z])], axis=1)


def hillshade_rgb(height_m: np.ndarray, post_m: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0,
                  exaggeration: float = 5.0) -> np.ndarray:
    """Shaded relief (H, W, 3) uint8 of a height grid whose row 0 is the SOUTH edge.

    Lambertian shading from a light at the given azimuth (clockwise from north) and
    altitude, heights exaggerated so that 100 m hills over kilometres read; tinted from
    green (low) to brown (high). The image is returned north-up (row 0 = north).
    """
    h = np.asarray(height_m, float) * exaggeration
    dh_dn, dh_de = np.gradient(h, post_m)
    az, alt = np.radians(azimuth_deg), np.radians(altitude_deg)
    light = np.array([np.sin(az) * np.cos(alt), np.cos(az) * np.cos(alt), np.sin(alt)])
    normal = np.stack([-dh_de, -dh_dn, np.ones_like(h)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    shade = np.clip(normal @ light, 0.0, 1.0)
    span = np.ptp(height_m) or 1.0
    t = ((height_m - np.min(height_m)) / span)[..., None]
    low, high = np.array([200, 215, 170]), np.array([190, 160, 120])
    rgb = (low * (1 - t) + high * t) * (0.55 + 0.45 * shade[..., None])
    return np.clip(rgb, 0, 255).astype(np.uint8)[::-1]


def contour_segments(e_km: np.ndarray, n_km: np.ndarray, height_m: np.ndarray, interval_m: float,
                     z_km: float) -> tuple[np.ndarray, np.ndarray]:
    """Contour lines of a height grid every interval_m: (M, 2, 3) segments (km) and their levels (M,).

    e_km, n_km, height_m : (Ny, Nx) grids. Marching squares by matplotlib's contour generator.
    """
    import contourpy

    lo = np.ceil(np.min(height_m) / interval_m) * interval_m
    levels = np.arange(lo, np.max(height_m), interval_m)
    gen = contourpy.contour_generator(e_km, n_km, height_m)
    segs, lev = [], []
    for level in levels:  # a few dozen levels
        for line in gen.lines(level):
            if len(line) > 1:
                p = np.hstack([line, np.full((len(line), 1), z_km)])
                segs.append(polyline_segments(p))
                lev.append(np.full(len(line) - 1, level))
    if not segs:
        return np.zeros((0, 2, 3)), np.zeros(0)
    return np.concatenate(segs), np.concatenate(lev)


# ------------------------------------------------------------------ labels

def label_box_size(text: str, font_height: float) -> tuple[float, float]:
    """(width, height) of a one-line scene label's background box, in the units of font_height
    (its em): the text's advance width plus viser's padding on each side."""
    line = LABEL_LINE_EM * font_height
    pad = LABEL_PAD * line
    return LABEL_CHAR_EM * font_height * len(text) + 2 * pad, line + 2 * pad


_SIDES = tuple((sx, sy) for sy in (1, 0, -1) for sx in (1, 0, -1) if (sx, sy) != (0, 0))
_ANCHOR_Y = {1: "bottom", 0: "center", -1: "top"}  # a box above its point hangs from its bottom edge
_ANCHOR_X = {1: "left", 0: "center", -1: "right"}


def label_box(point: np.ndarray, size, side, gap: float) -> np.ndarray:
    """(x0, y0, x1, y1) of a label box of size (w, h) on one side (sx, sy in -1, 0, 1) of a point,
    ``gap`` away from it along each axis the side names."""
    (w, h), (sx, sy) = size, side
    x0 = point[0] + (sx * gap if sx else 0.0) - (w if sx < 0 else w / 2 if sx == 0 else 0.0)
    y0 = point[1] + (sy * gap if sy else 0.0) - (h if sy < 0 else h / 2 if sy == 0 else 0.0)
    return np.array([x0, y0, x0 + w, y0 + h])


def boxes_intersect(a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
    """Whether boxes (x0, y0, x1, y1) overlap (or come closer than margin)."""
    return bool(a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin)


def place_labels(points: np.ndarray, sizes: np.ndarray, gap, marker, margin: float = 0.0):
    """Label sides that keep every label box clear of the others and of the labelled points.

    points : (N, 2) the labelled points, in a plane parallel to the screen; sizes : (N, 2) their
    boxes' (w, h); gap : a box's distance from its point; marker : half-size of the square kept
    free around every point (its symbol); gap and marker: one value, or one per point (N,);
    margin : the least distance between two boxes.

    Deterministic and greedy, in the given order: a label takes the first of the eight sides
    around its point, tried from the one facing away from the nearest other point, whose box is
    free; if none is, it moves out from its point in steps of its height, on the same sides.
    Returns (sides: list of (sx, sy), offsets (N, 2): the anchor point minus the point, boxes
    (N, 4)); the anchor name of a side is ``label_anchor(side)``.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    n = pts.shape[0]
    gap, marker = np.broadcast_to(np.asarray(gap, float), (n,)), np.broadcast_to(np.asarray(marker, float), (n,))
    keep_out = [np.r_[p - m, p + m] for p, m in zip(pts, marker, strict=True)]
    placed: list[np.ndarray] = []
    sides, offsets, boxes = [], np.zeros((n, 2)), np.zeros((n, 4))
    for i in range(n):
        order = _sides_away(pts, i)
        w, h = sizes[i]
        choice = None
        for step in range(6):  # a few rings out, then the best side overlapping
            g = gap[i] + step * h
            for side in order:
                box = label_box(pts[i], (w, h), side, g)
                if not any(boxes_intersect(box, b, margin) for b in placed) and not any(
                        boxes_intersect(box, k) for j, k in enumerate(keep_out) if j != i):
                    choice = (side, g, box)
                    break
            if choice is not None:
                break
        if choice is None:
            choice = (order[0], gap[i], label_box(pts[i], (w, h), order[0], gap[i]))
        side, g, box = choice
        placed.append(box)
        sides.append(side)
        offsets[i] = np.array(side, float) * g
        boxes[i] = box
    return sides, offsets, boxes


def _sides_away(pts: np.ndarray, i: int) -> list:
    """The eight sides, from the one facing most directly away from the nearest other point
    (ties in a fixed order; up-right first for a lone point)."""
    if pts.shape[0] < 2:
        return list(_SIDES)
    d = np.linalg.norm(pts - pts[i], axis=1)
    d[i] = np.inf
    away = pts[i] - pts[int(np.argmin(d))]
    norm = float(np.linalg.norm(away))
    if norm == 0.0:
        return list(_SIDES)
    away /= norm
    score = [-(np.dot(np.array(s, float) / np.hypot(*s), away)) for s in _SIDES]
    return [_SIDES[j] for j in np.argsort(score, kind="stable")]


def label_anchor(side) -> str:
    """viser's anchor name of a label on side (sx, sy) of its point: the box corner or edge
    centre that sits at the anchor point, e.g. (1, 1) -> "bottom-left"."""
    return f"{_ANCHOR_Y[side[1]]}-{_ANCHOR_X[side[0]]}"


HEAT_ANCHORS = ((68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37))
"""The heat map's colours from low to high (viridis at 0, 1/4, 1/2, 3/4, 1: ordered in lightness,
readable in grey and by the colour-blind)."""
NO_VALUE_COLOUR = (200, 200, 200)


def heat_rgb(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(..., 3) uint8 colours of values between lo (first anchor) and hi (last), clipped; NaN grey."""
    v = np.asarray(values, float)
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(v)
    anchors = np.asarray(HEAT_ANCHORS, float)
    x = np.nan_to_num(t) * (len(anchors) - 1)
    i = np.minimum(x.astype(int), len(anchors) - 2)
    f = (x - i)[..., None]
    rgb = anchors[i] * (1 - f) + anchors[i + 1] * f
    rgb[~np.isfinite(v)] = NO_VALUE_COLOUR
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def heat_image(values_ny_nx: np.ndarray, lo: float, hi: float, pixels_per_cell: int = 4) -> np.ndarray:
    """A (ny, nx) grid whose row 0 is the SOUTH edge as an image for viser's ``add_image``, which
    draws an image's row 0 at its -y (south) edge (checked in Chromium: tests/app/test_browser.py),
    each cell a block of pixels_per_cell squared pixels (crisp cells under the texture's filtering)."""
    rgb = heat_rgb(values_ny_nx, lo, hi)
    return np.repeat(np.repeat(rgb, pixels_per_cell, axis=0), pixels_per_cell, axis=1)


def heat_css_gradient() -> str:
    """The heat map's colours as a CSS linear-gradient from low (left) to high (right)."""
    stops = ", ".join(f"{css(c)} {100 * i / (len(HEAT_ANCHORS) - 1):g}%" for i, c in enumerate(HEAT_ANCHORS))
    return f"linear-gradient(to right, {stops})"
