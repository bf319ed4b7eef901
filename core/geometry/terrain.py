"""DTED-like elevation grids referenced to the geoid, and their bilinear interpolation.

An :class:`ElevationGrid` holds posts (samples) on a regular latitude/longitude lattice, row 0
the southern row, with orthometric heights (above the geoid / MSL, as DTED, SRTM and most
GeoTIFF DEMs are). Targets sit on the ellipsoid height

.. math:: h_{ell} = H_{msl} + N_{geoid}

with a single geoid undulation :math:`N_{geoid}` for the whole grid (it varies by well under a
metre over the ~20 km regions used here).

Grids come from :func:`synthetic_terrain` (seeded Gaussian hills on DTED level-1 posts) or
from :func:`load_elevation_file` (DTED, GeoTIFF, SRTM .hgt through rasterio).

Interpolation is vectorised over any leading shape and never raises: points outside the grid
are clamped to its edge, and NaN inputs give NaN heights. Callers that must know whether a
path lies on the grid check :meth:`ElevationGrid.contains`.
"""

from __future__ import annotations

import errno
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.geometry.geodesy import meridian_radius_m, prime_vertical_radius_m

__all__ = [
    "ElevationGrid",
    "synthetic_terrain",
    "load_elevation_file",
    "ARCSEC_RAD",
    "MAX_NODATA_FRACTION",
]

ARCSEC_RAD = math.pi / (180.0 * 3600.0)
"""One arc-second in radians."""

MAX_NODATA_FRACTION = 0.05
"""Largest fraction of void posts :func:`load_elevation_file` fills (by nearest valid post)."""

_EDGE_TOLERANCE_POSTS = 1e-9  # contains(): slack on the edges, in post spacings

_RASTER_SUFFIXES = {
    ".dt0": "DTED",
    ".dt1": "DTED",
    ".dt2": "DTED",
    ".tif": "GTiff",
    ".tiff": "GTiff",
    ".hgt": "SRTMHGT",
}


@dataclass(frozen=True, eq=False)
class ElevationGrid:
    """Regular latitude/longitude grid of orthometric heights (posts), row 0 = south.

    Post ``(i, j)`` is at latitude ``lat0_rad + i * dlat_rad`` and longitude
    ``lon0_rad + j * dlon_rad``. ``eq=False``: grids compare by identity (array fields).
    """

    lat0_rad: float
    """Latitude of the southern row of posts (rad)."""
    lon0_rad: float
    """Longitude of the western column of posts (rad)."""
    dlat_rad: float
    """Post spacing in latitude (rad), > 0."""
    dlon_rad: float
    """Post spacing in longitude (rad), > 0."""
    heights_m: np.ndarray
    """Orthometric heights above the geoid (m). Shape (n_lat, n_lon), n_lat, n_lon >= 2;
    row 0 is the southern row. Stored as a read-only float64 copy."""
    geoid_undulation_m: float = 0.0
    """Geoid undulation N (m): ellipsoid height = orthometric height + N."""
    source: str = ""
    """Free-text description of where the heights came from."""

    def __post_init__(self):
        for name in ("lat0_rad", "lon0_rad", "dlat_rad", "dlon_rad", "geoid_undulation_m"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a real number, got {value!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        for name in ("dlat_rad", "dlon_rad"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")

        try:
            heights = np.array(self.heights_m, dtype=np.float64)  # a copy, owned by the grid
        except (TypeError, ValueError) as exc:
            raise ValueError(f"heights_m must be a 2-D array of numbers: {exc}") from None
        if heights.ndim != 2:
            raise ValueError(f"heights_m must be 2-D (n_lat, n_lon), got shape {heights.shape}")
        if heights.shape[0] < 2 or heights.shape[1] < 2:
            raise ValueError(f"heights_m needs at least 2x2 posts, got shape {heights.shape}")
        if not np.all(np.isfinite(heights)):
            raise ValueError(
                f"heights_m must be finite; {np.count_nonzero(~np.isfinite(heights))} posts are not"
            )
        heights.setflags(write=False)
        object.__setattr__(self, "heights_m", heights)

        lat_max = self.lat0_rad + (heights.shape[0] - 1) * self.dlat_rad
        if self.lat0_rad < -math.pi / 2 - 1e-12 or lat_max > math.pi / 2 + 1e-12:
            raise ValueError(
                f"lat0_rad/dlat_rad put posts outside [-pi/2, pi/2]: {self.lat0_rad!r}..{lat_max!r}"
            )
        if (heights.shape[1] - 1) * self.dlon_rad >= 2.0 * math.pi:
            raise ValueError("dlon_rad * (n_lon - 1) must be less than 2 pi")
        if not isinstance(self.source, str):
            raise ValueError(f"source must be a str, got {type(self.source).__name__}")

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(n_lat, n_lon) posts."""
        return self.heights_m.shape

    @property
    def bounds_rad(self) -> tuple[float, float, float, float]:
        """(lat_min, lat_max, lon_min, lon_max) of the outer posts (rad).

        ``lon_max`` may exceed pi for a grid that crosses the antimeridian.
        """
        n_lat, n_lon = self.heights_m.shape
        return (
            self.lat0_rad,
            self.lat0_rad + (n_lat - 1) * self.dlat_rad,
            self.lon0_rad,
            self.lon0_rad + (n_lon - 1) * self.dlon_rad,
        )

    @property
    def lat_posts_rad(self) -> np.ndarray:
        """Latitudes of the rows of posts, south to north. Shape (n_lat,)."""
        return self.lat0_rad + self.dlat_rad * np.arange(self.heights_m.shape[0])

    @property
    def lon_posts_rad(self) -> np.ndarray:
        """Longitudes of the columns of posts, west to east. Shape (n_lon,)."""
        return self.lon0_rad + self.dlon_rad * np.arange(self.heights_m.shape[1])

    def _fractional_index(self, lat_rad, lon_rad):
        """Fractional (row, column) of each point: u = (lat - lat0)/dlat, v likewise.

        Longitudes are taken within +-pi of the grid's central meridian, so a grid across
        the antimeridian works and a point far west of the grid clamps to its west edge.
        """
        lat = np.asarray(lat_rad, dtype=np.float64)
        lon = np.asarray(lon_rad, dtype=np.float64)
        half_width = 0.5 * (self.heights_m.shape[1] - 1) * self.dlon_rad
        d_lon = lon - self.lon0_rad
        # Whole turns to remove; subtracting 0.0 (the usual case) keeps d_lon exact.
        d_lon = d_lon - (2.0 * math.pi) * np.rint((d_lon - half_width) * (0.5 / math.pi))
        u = (lat - self.lat0_rad) * (1.0 / self.dlat_rad)
        v = d_lon * (1.0 / self.dlon_rad)
        return u, v  # not broadcast yet: the arithmetic downstream broadcasts them

    def contains(self, lat_rad, lon_rad) -> np.ndarray:
        """Whether each point lies on the grid (edges included); NaN -> False.

        The edges are widened by 1e-9 of a post spacing (~0.1 micrometre for DTED level 1) so
        that a point computed on an edge, e.g. from :attr:`bounds_rad`, counts as inside
        despite float rounding of its coordinates.

        Parameters
        ----------
        lat_rad, lon_rad : array_like, shape (...)
            Broadcast together.

        Returns
        -------
        inside : ndarray of bool, shape (...)
        """
        u, v = self._fractional_index(lat_rad, lon_rad)
        n_lat, n_lon = self.heights_m.shape
        tol = _EDGE_TOLERANCE_POSTS
        return (u >= -tol) & (u <= n_lat - 1 + tol) & (v >= -tol) & (v <= n_lon - 1 + tol)

    # ------------------------------------------------------------- interpolation
    def _corners(self, lat_rad, lon_rad):
        """Cell corner heights and in-cell coordinates for each (clamped) point.

        Returns h00, h10, h01, h11 (``h{di}{dj}`` = post (i + di, j + dj): south-west,
        north-west, south-east, north-east), t, s in [0, 1] (fractions of the cell north and
        east of post (i, j)), and in_lat, in_lon: whether the point was inside the grid's
        latitude / longitude range (not clamped).
        """
        u, v = self._fractional_index(lat_rad, lon_rad)
        n_lat, n_lon = self.heights_m.shape
        u_c = np.minimum(np.maximum(u, 0.0), n_lat - 1)  # clamped; NaN stays NaN
        v_c = np.minimum(np.maximum(v, 0.0), n_lon - 1)
        # Cell index: floor of the clamped coordinate, at most n - 2 so that the far edge uses
        # the last cell with t = 1. fmin ignores NaN (NaN -> n - 2, a valid index) while t, s
        # keep it, so NaN inputs give NaN heights instead of an IndexError.
        i = np.fmin(u_c, n_lat - 2).astype(np.intp)
        j = np.fmin(v_c, n_lon - 2).astype(np.intp)
        t = u_c - i
        s = v_c - j
        flat = self.heights_m.reshape(-1)
        k = i * n_lon + j  # broadcasts lat against lon
        h00 = flat[k]
        h01 = flat[k + 1]
        h10 = flat[k + n_lon]
        h11 = flat[k + (n_lon + 1)]
        return h00, h10, h01, h11, t, s, u == u_c, v == v_c

    def height_msl_m(self, lat_rad, lon_rad) -> np.ndarray:
        r"""Orthometric height (above the geoid) by bilinear interpolation of the posts.

        .. math::
            H = h_{00} + t (h_{10} - h_{00}) + s (h_{01} - h_{00})
                + t s (h_{11} - h_{10} - h_{01} + h_{00})

        with :math:`t, s \in [0, 1]` the fractions of the cell north and east of post
        :math:`(i, j)`. Points outside the grid are clamped to its edge.

        Parameters
        ----------
        lat_rad, lon_rad : array_like, shape (...)
            Geodetic latitude and longitude (rad); broadcast together.

        Returns
        -------
        height_msl_m : ndarray, shape (...)
        """
        h00, h10, h01, h11, t, s, _, _ = self._corners(lat_rad, lon_rad)
        d_lat0 = h10 - h00
        return h00 + s * (h01 - h00) + t * (d_lat0 + s * ((h11 - h01) - d_lat0))

    def height_ellipsoid_m(self, lat_rad, lon_rad) -> np.ndarray:
        """Height above the WGS-84 ellipsoid: :meth:`height_msl_m` + ``geoid_undulation_m``.

        This is the altitude targets on the ground sit at.

        Parameters
        ----------
        lat_rad, lon_rad : array_like, shape (...)

        Returns
        -------
        height_ellipsoid_m : ndarray, shape (...)
        """
        return self.height_msl_m(lat_rad, lon_rad) + self.geoid_undulation_m

    def height_and_gradient(self, lat_rad, lon_rad):
        r"""Ellipsoid height and its exact derivatives for the bilinear interpolant.

        Inside cell :math:`(i, j)`:

        .. math::
            \frac{\partial h}{\partial\varphi} &= \frac{(1-s)(h_{10}-h_{00}) + s (h_{11}-h_{01})}
                {\Delta\varphi} \\
            \frac{\partial h}{\partial\lambda} &= \frac{(1-t)(h_{01}-h_{00}) + t (h_{11}-h_{10})}
                {\Delta\lambda}

        On a line of posts the derivative across it is the one of the cell to the north /
        east (south / west on the grid's northern / eastern edge). Outside the grid the height
        is clamped, so the derivative in the clamped direction is 0 (consistent with the
        clamped height, e.g. for a Jacobian).

        Parameters
        ----------
        lat_rad, lon_rad : array_like, shape (...)
            Geodetic latitude and longitude (rad); broadcast together.

        Returns
        -------
        h_ellipsoid_m : ndarray, shape (...)
        dh_dlat_m_per_rad : ndarray, shape (...)
        dh_dlon_m_per_rad : ndarray, shape (...)
        """
        h00, h10, h01, h11, t, s, in_lat, in_lon = self._corners(lat_rad, lon_rad)
        d_lat0 = h10 - h00  # along the western side of the cell
        d_lon0 = h01 - h00  # along the southern side
        g_lat = d_lat0 + s * ((h11 - h01) - d_lat0)  # height step across the cell at s
        h = h00 + s * d_lon0 + t * g_lat + self.geoid_undulation_m
        dh_dlat = g_lat * (1.0 / self.dlat_rad) * in_lat  # 0 where clamped
        dh_dlon = (d_lon0 + t * ((h11 - h10) - d_lon0)) * (1.0 / self.dlon_rad) * in_lon
        return h, dh_dlat, dh_dlon


def synthetic_terrain(
    center_lat_rad: float,
    center_lon_rad: float,
    extent_m: float,
    relief_m: float,
    base_height_m: float,
    n_hills: int,
    rng: np.random.Generator,
    post_spacing_arcsec: float = 3.0,
    geoid_undulation_m: float = 0.0,
) -> ElevationGrid:
    r"""Seeded smooth terrain: Gaussian hills and hollows on a DTED-like post lattice.

    The grid is square on the ground, at least ``extent_m`` on a side, centred on a post at
    the centre, with posts every ``post_spacing_arcsec`` in both latitude and longitude
    (DTED level 1 is 3 arc-seconds). Real DTED widens the longitude spacing above 50 deg
    latitude (x2 at 50-70 deg, x3 at 70-75, x4 at 75-80, x6 above 80); this function keeps
    equal spacing, which only changes how finely longitude is sampled.

    Heights are

    .. math:: H = H_0 + c \left(\sum_k A_k \exp\left(-\frac{\Delta e_k^2 + \Delta n_k^2}
              {2 \sigma_k^2}\right) - \mu\right)

    with centres uniform over the square, :math:`\sigma_k` uniform in [1, 4] km, signed
    amplitudes :math:`A_k` uniform in [-1, 1], :math:`\mu` the grid mean and :math:`c` chosen
    so that max - min over the grid is ``relief_m`` and the mean is ``base_height_m``
    (to rounding). East/north offsets use the radii of curvature at the centre.

    Parameters
    ----------
    center_lat_rad, center_lon_rad : float
        Centre of the grid (rad).
    extent_m : float
        Side of the square (m), > 0.
    relief_m : float
        Peak-to-trough height over the grid (m), >= 0.
    base_height_m : float
        Mean orthometric height (m).
    n_hills : int
        Number of Gaussian hills and hollows, >= 1 unless ``relief_m`` is 0.
    rng : numpy.random.Generator
        Source of randomness; the same seed gives the same grid.
    post_spacing_arcsec : float
        Post spacing in latitude and longitude (arc-seconds).
    geoid_undulation_m : float
        Stored on the grid: ellipsoid height = orthometric height + this.

    Returns
    -------
    ElevationGrid
    """
    if not (math.isfinite(extent_m) and extent_m > 0.0):
        raise ValueError(f"extent_m must be positive, got {extent_m!r}")
    if not (math.isfinite(relief_m) and relief_m >= 0.0):
        raise ValueError(f"relief_m must be >= 0, got {relief_m!r}")
    if not math.isfinite(base_height_m):
        raise ValueError(f"base_height_m must be finite, got {base_height_m!r}")
    if int(n_hills) != n_hills or n_hills < 0:
        raise ValueError(f"n_hills must be a non-negative integer, got {n_hills!r}")
    n_hills = int(n_hills)
    if n_hills == 0 and relief_m > 0.0:
        raise ValueError("n_hills must be >= 1 for a non-zero relief_m")
    if not (math.isfinite(post_spacing_arcsec) and post_spacing_arcsec > 0.0):
        raise ValueError(f"post_spacing_arcsec must be positive, got {post_spacing_arcsec!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")

    d_rad = post_spacing_arcsec * ARCSEC_RAD
    M_m = float(meridian_radius_m(center_lat_rad))  # metres per radian of latitude
    P_m = float(prime_vertical_radius_m(center_lat_rad)) * math.cos(center_lat_rad)  # per rad lon
    half_m = 0.5 * extent_m
    k_lat = max(1, math.ceil(half_m / (M_m * d_rad) - 1e-9))  # posts each side of the centre
    k_lon = max(1, math.ceil(half_m / (P_m * d_rad) - 1e-9))
    north_m = M_m * d_rad * np.arange(-k_lat, k_lat + 1)  # (n_lat,)
    east_m = P_m * d_rad * np.arange(-k_lon, k_lon + 1)  # (n_lon,)

    # Draw every parameter whatever relief_m is, so the stream use depends on n_hills only.
    centre_east_m = rng.uniform(-half_m, half_m, n_hills)
    centre_north_m = rng.uniform(-half_m, half_m, n_hills)
    sigma_m = rng.uniform(1000.0, 4000.0, n_hills)
    amplitude = rng.uniform(-1.0, 1.0, n_hills)

    if relief_m == 0.0:
        heights = np.full((north_m.size, east_m.size), float(base_height_m))
    else:
        # A 2-D Gaussian is separable: sum_k A_k g_k(north) g_k(east) = G_n diag(A) G_e^T.
        g_north = np.exp(-0.5 * ((north_m[:, None] - centre_north_m) / sigma_m) ** 2)  # (n_lat, K)
        g_east = np.exp(-0.5 * ((east_m[:, None] - centre_east_m) / sigma_m) ** 2)  # (n_lon, K)
        f = (g_north * amplitude) @ g_east.T  # (n_lat, n_lon)
        f -= f.mean()
        span = f.max() - f.min()
        if not span > 0.0:
            raise ValueError("the hills came out flat; use more hills or another seed")
        heights = base_height_m + f * (relief_m / span)

    return ElevationGrid(
        lat0_rad=center_lat_rad - k_lat * d_rad,
        lon0_rad=center_lon_rad - k_lon * d_rad,
        dlat_rad=d_rad,
        dlon_rad=d_rad,
        heights_m=heights,
        geoid_undulation_m=geoid_undulation_m,
        source=(
            f"synthetic: {n_hills} Gaussian hills, relief {relief_m:g} m, base {base_height_m:g} m, "
            f'{post_spacing_arcsec:g}" posts, {extent_m:g} m square'
        ),
    )


def _crop_slice(lo, hi, origin, step, n, name):
    """Inclusive post index range covering [lo, hi] plus one post each side, clipped."""
    i_lo = math.floor((lo - origin) / step) - 1
    i_hi = math.ceil((hi - origin) / step) + 1
    i_lo, i_hi = max(i_lo, 0), min(i_hi, n - 1)
    if i_hi - i_lo < 1:
        raise ValueError(f"bounds_rad {name} range [{lo!r}, {hi!r}] does not overlap the file's posts")
    return slice(i_lo, i_hi + 1)


MAX_FILE_POSTS = 50_000_000
"""Most posts an elevation file may have (400 MB as float64): a 1 x 1 deg DTED level-2 tile has 13 M."""


def load_elevation_file(path, geoid_undulation_m: float = 0.0, bounds_rad=None) -> ElevationGrid:
    """Read a DTED (.dt0/.dt1/.dt2), GeoTIFF (.tif/.tiff) or SRTM (.hgt) file into a grid.

    Reading goes through rasterio (GDAL), imported here so the rest of the package works
    without it. Band 1 is read, as orthometric heights (DTED and SRTM are referenced to
    EGM96 / MSL; pass the local ``geoid_undulation_m`` to get ellipsoid heights).

    - The raster must be in EPSG:4326 (WGS-84 geographic) and not rotated.
    - North-up rasters (row 0 = north, the usual case) are flipped to row 0 = south.
    - Post positions are ``transform * (col + 0.5, row + 0.5)``. GDAL reports DTED and SRTM
      posts, and GeoTIFFs tagged PixelIsPoint, with an area-style transform whose origin is
      half a post west and north of the first post, so this holds for every format.
    - Void posts (the raster's nodata value, or non-finite) are replaced by the nearest valid
      post if they are at most ``MAX_NODATA_FRACTION`` of the (cropped) grid; more raise.
    - ``bounds_rad = (lat_min, lat_max, lon_min, lon_max)`` crops to the posts covering those
      bounds plus a one-post margin on each side.

    Parameters
    ----------
    path : str or os.PathLike
    geoid_undulation_m : float
        Geoid undulation N (m) stored on the grid.
    bounds_rad : tuple of 4 floats, optional
        Crop window (rad).

    Returns
    -------
    ElevationGrid

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ImportError
        rasterio is not installed.
    ValueError
        Unsupported extension, CRS other than EPSG:4326, rotated transform, too many voids,
        or bounds that miss the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, "elevation file not found", str(path))
    suffix = path.suffix.lower()
    if suffix not in _RASTER_SUFFIXES:
        raise ValueError(
            f"{path}: unsupported elevation file extension {suffix!r}; "
            f"expected one of {sorted(_RASTER_SUFFIXES)}"
        )
    if bounds_rad is not None:
        bounds_rad = tuple(float(b) for b in bounds_rad)
        if len(bounds_rad) != 4 or not all(math.isfinite(b) for b in bounds_rad):
            raise ValueError(f"bounds_rad must be 4 finite numbers, got {bounds_rad!r}")
        if bounds_rad[0] > bounds_rad[1] or bounds_rad[2] > bounds_rad[3]:
            raise ValueError(f"bounds_rad needs lat_min <= lat_max, lon_min <= lon_max: {bounds_rad!r}")
    try:
        import rasterio
        import rasterio.errors
        from rasterio.crs import CRS
    except ImportError as exc:
        raise ImportError("reading elevation files needs rasterio: pip install -e '.[terrain]'") from exc

    try:
        return _read_raster(path, rasterio, CRS, geoid_undulation_m, bounds_rad)
    except rasterio.errors.RasterioError as exc:
        raise ValueError(f"{path}: not a readable elevation file ({' '.join(str(exc).split())[:200]})") from None


def _read_raster(path, rasterio, CRS, geoid_undulation_m, bounds_rad) -> ElevationGrid:
    with rasterio.open(path) as src:
        if src.width * src.height > MAX_FILE_POSTS:
            raise ValueError(f"{path}: {src.height} x {src.width} posts; at most {MAX_FILE_POSTS:.3g} posts "
                             "can be read (crop the file, e.g. with gdal_translate -projwin)")
        if src.count < 1:
            raise ValueError(f"{path}: the raster has no band")
        crs = src.crs
        if crs is None:
            raise ValueError(f"{path}: the raster has no CRS; expected EPSG:4326")
        if not (crs.to_epsg() == 4326 or crs == CRS.from_epsg(4326)):
            raise ValueError(f"{path}: CRS {crs.to_string()!r} is not EPSG:4326 (WGS-84 geographic)")
        T = src.transform
        if T.b != 0.0 or T.d != 0.0:
            raise ValueError(f"{path}: rotated/sheared transform {tuple(T)[:6]} is not supported")
        heights = src.read(1).astype(np.float64)
        nodata = src.nodata
        driver = src.driver

    void = ~np.isfinite(heights)
    if nodata is not None and math.isfinite(nodata):
        void |= heights == nodata

    # Post centres: lon_j = c + a (j + 0.5), lat_r = f + e (r + 0.5).
    n_rows, n_cols = heights.shape
    dlon_deg = T.a
    lon0_deg = T.c + 0.5 * T.a
    if dlon_deg < 0.0:  # east-to-west columns (unusual): flip to west first
        heights, void = heights[:, ::-1], void[:, ::-1]
        lon0_deg = T.c + T.a * (n_cols - 0.5)
        dlon_deg = -dlon_deg
    if T.e < 0.0:  # north-up: row 0 is the northern row
        heights, void = heights[::-1, :], void[::-1, :]
        lat0_deg = T.f + T.e * (n_rows - 0.5)
    else:
        lat0_deg = T.f + 0.5 * T.e
    dlat_deg = abs(T.e)

    lat0_rad, dlat_rad = math.radians(lat0_deg), math.radians(dlat_deg)
    lon0_rad, dlon_rad = math.radians(lon0_deg), math.radians(dlon_deg)
    source = f"{driver} file {path}"

    if bounds_rad is not None:
        lat_min, lat_max, lon_min, lon_max = bounds_rad
        rows = _crop_slice(lat_min, lat_max, lat0_rad, dlat_rad, heights.shape[0], "lat")
        # West bound relative to the western posts, wrapped into [-pi, pi), so that bounds
        # and file may differ by 2 pi (e.g. across the antimeridian); the width is kept.
        lon_min_off = (lon_min - lon0_rad + math.pi) % (2.0 * math.pi) - math.pi
        lon_max_off = lon_min_off + (lon_max - lon_min)
        cols = _crop_slice(lon_min_off, lon_max_off, 0.0, dlon_rad, heights.shape[1], "lon")
        heights, void = heights[rows, cols], void[rows, cols]
        lat0_rad += rows.start * dlat_rad
        lon0_rad += cols.start * dlon_rad
        source += f" cropped to posts [{rows.start}:{rows.stop}, {cols.start}:{cols.stop}]"

    n_void = int(np.count_nonzero(void))
    if n_void:
        fraction = n_void / void.size
        if fraction > MAX_NODATA_FRACTION:
            raise ValueError(
                f"{path}: {n_void} of {void.size} posts ({100 * fraction:.1f} %) are nodata, "
                f"more than the {100 * MAX_NODATA_FRACTION:g} % that can be filled"
            )
        from scipy.ndimage import distance_transform_edt

        # Index of the nearest valid post for every post (valid posts map to themselves).
        nearest = distance_transform_edt(void, return_distances=False, return_indices=True)
        heights = heights[tuple(nearest)]
        source += f", {n_void} nodata posts filled from the nearest valid post"

    return ElevationGrid(
        lat0_rad=lat0_rad,
        lon0_rad=lon0_rad,
        dlat_rad=dlat_rad,
        dlon_rad=dlon_rad,
        heights_m=heights,
        geoid_undulation_m=geoid_undulation_m,
        source=source,
    )
