"""Geometry for the map, as plain arrays: polylines, ellipses, arrows, shaded relief, contours.

Everything here is NumPy in, NumPy out (kilometres for the scene, metres for inputs where a
name says so); the dashboard hands the arrays to viser, one scene node per layer.
"""
from __future__ import annotations

import numpy as np

# Colours (RGB 0-255) of what is not a mode; the modes' are core.api.mode_style(name).rgb.
SENSOR_COLOURS = ((220, 60, 60), (40, 110, 230), (30, 160, 90), (200, 140, 20))
TURN_COLOUR = (150, 150, 150)
TRUTH_COLOUR = (30, 30, 30)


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
