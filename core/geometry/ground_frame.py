"""The region frame: region-frame horizontal coordinates (e, n) to points on the terrain.

Ground positions are tracked in the *region frame*: the ENU tangent plane at the
surveillance-region centre, horizontal coordinates ``(e, n)`` in metres. A ground point
``(e, n)`` stands for the geodetic point below the tangent-plane point, lifted to the terrain
height (DTED referenced to the geoid, paper Sec. 2).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from core.geometry import geodesy
from core.geometry.terrain import ElevationGrid
from core.kernels import steps as kernels
from core.kernels.bundles import GroundArrays


@dataclass(frozen=True)
class GroundFrame:
    """Maps region-frame horizontal coordinates to points on the terrain.

    Attributes
    ----------
    origin_lla : ndarray (3,)
        Region centre [lat_rad, lon_rad, 0] (tangent plane at the ellipsoid).
    terrain : ElevationGrid
        Heights of the ground (ellipsoid height = orthometric + geoid undulation).
    """

    origin_lla: np.ndarray
    terrain: ElevationGrid

    # the frame is immutable: its derived arrays are computed once (callers must not write to them)
    @cached_property
    def origin_ecef(self) -> np.ndarray:
        return geodesy.lla2ecef(self.origin_lla)

    @cached_property
    def R_enu_ecef(self) -> np.ndarray:
        return geodesy.R_enu_ecef(self.origin_lla[0], self.origin_lla[1])

    def horizontal(self, X):
        """Region-frame (e, n) of the ground point below or above ECEF points X (..., 3).

        The inverse of :meth:`ground` in the horizontal: the point of the tangent plane on the
        ellipsoid normal through X (ground lifts tangent-plane points along that normal).
        """
        lla = geodesy.ecef2lla(X)
        lla[..., 2] = 0.0
        Xe = geodesy.lla2ecef(lla)
        u_hat = geodesy.R_enu_ecef(lla[..., 0], lla[..., 1])[..., 2, :]
        R0 = self.R_enu_ecef
        t = -((Xe - self.origin_ecef) @ R0[2]) / (u_hat @ R0[2])
        return (Xe + t[..., None] * u_hat - self.origin_ecef) @ R0[:2].T

    def ground_lla(self, en):
        """en (..., 2) -> lla (..., 3) of the terrain point (alt = ellipsoid height)."""
        return self.ground(en)[1]

    def ground(self, en, jacobian=False):
        """Ground point of region-frame horizontal coordinates.

        Parameters
        ----------
        en : (..., 2) east, north (m) in the region frame.
        jacobian : bool
            Also return ``J = dX/d(e, n)``, (..., 3, 2), in ECEF.

        Returns
        -------
        X : (..., 3) ECEF (m); lla : (..., 3); [J : (..., 3, 2)]

        Notes
        -----
        Compiled (``core.kernels.ground_point``). With p the tangent-plane point,
        (lat, lon, h0) = ecef2lla(p) and h = terrain(lat, lon), X = lla2ecef(lat, lon, h).
        The exact derivative uses d lat = n_hat . dp / (M + h0), d lon = e_hat . dp / ((N + h0) cos lat),
        dX/d lat = (M + h) n_hat + dh/dlat u_hat, dX/d lon = (N + h) cos(lat) e_hat + dh/dlon u_hat.
        """
        X, lla, J = kernels.ground_point(np.asarray(en, dtype=float), *self.kernel_arrays)
        if not jacobian:
            return X, lla
        return X, lla, J

    @cached_property
    def grid_params(self) -> np.ndarray:
        """(5,) the terrain grid's lat0, lon0, dlat, dlon (rad) and geoid undulation (m)."""
        t = self.terrain
        return np.array([t.lat0_rad, t.lon0_rad, t.dlat_rad, t.dlon_rad, t.geoid_undulation_m])

    @cached_property
    def kernel_arrays(self) -> GroundArrays:
        """The frame as the compiled steps take it (``kernels.bundles.GroundArrays``)."""
        return GroundArrays(self.origin_ecef, self.R_enu_ecef, self.grid_params, self.terrain.heights_m)
