"""Argument bundles of the compiled steps: named tuples of arrays, unpacked inside the kernels.

Each bundle groups the arrays one concept needs, so a step takes a handful of named
arguments instead of 20 positional arrays. They are plain ``NamedTuple``s: numba types them
as tuples, so they cost nothing in the compiled code.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


def kernel_array(a, shape, dtype=float) -> np.ndarray:
    """a broadcast to shape, as the compiled kernels take their arrays: C-contiguous, writable,
    of dtype; a itself where it is one already, else a copy.

    numba compiles one specialisation per argument type, and a read-only array (what
    ``np.broadcast_to`` returns, even where nothing is broadcast) or a strided one is a type
    of its own: a kernel given sometimes one, sometimes the other compiles again, seconds
    each time, depending only on the shapes a call happens to have."""
    a = np.asarray(a, dtype=dtype)
    shape = tuple(shape)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    if not (a.flags.c_contiguous and a.flags.writeable):
        a = np.array(a, order="C")
    return a


class SensorState(NamedTuple):
    """The dwell sensor's reported ECEF position X (3,), ENU-to-ECEF rotation R (3, 3) and
    ECEF velocity V (3,)."""

    X: np.ndarray
    R: np.ndarray
    V: np.ndarray


class GroundArrays(NamedTuple):
    """What the kernels need of a ``geometry.ground_frame.GroundFrame``: the region origin
    (ECEF, (3,)), its ENU-to-ECEF rotation (3, 3), the terrain grid parameters (lat0, lon0,
    dlat, dlon, geoid undulation) and the heights (n_lat, n_lon)."""

    origin_ecef: np.ndarray
    R_enu_ecef: np.ndarray
    grid: np.ndarray
    heights_m: np.ndarray


class RoadArrays(NamedTuple):
    """What the kernels need of a ``geometry.roads.RoadTable``: the stacked table (N, 16)
    (X, dX, d2X, en, tangent_en, dX_dn), each road's first sample, sample count and length, and
    the sample spacing."""

    table: np.ndarray
    offset: np.ndarray
    count: np.ndarray
    length_m: np.ndarray
    ds_m: float


NO_COAST_PSD = np.zeros(0)
"""The default coasting PSDs of ``MotionModel``: none given, no track coasts (read only)."""


class MotionModel(NamedTuple):
    """The road IMM's model switching matrix Pi (M, M), the models' acceleration PSDs q (M,) and
    q_gap, each track's coasting PSD (m^2/s^3, ``filters.target_filter.coast_psd``) added to every
    model's for this step: (N,) one per track of the call (the coupled ``joint_predict``: (N Tm,),
    problem-major), or empty (the default): none, the arithmetic as without it."""

    Pi: np.ndarray
    q: np.ndarray
    q_gap: np.ndarray = NO_COAST_PSD


NO_MAP_ERROR_1D = np.zeros(0)
"""The default road-map variances of ``NoiseModel``: none given, every map exact (read only)."""
NO_MAP_ERROR_2D = np.zeros((0, 0))
"""The default road-map variances of ``FiducialBatch``: none given (read only)."""


class NoiseModel(NamedTuple):
    """The measurement covariance R_meas (3, 3), the bias prior variances sig_b2 (5,) that
    bias_comp maps into R, and map_var (W,), each road's map-error lateral variance (m^2,
    ``targets[].map_error_sigma_m`` squared; empty or 0: an exact map, nothing added) that a
    prediction on that road adds to R as map_var (dz/dn)(dz/dn)'."""

    R_meas: np.ndarray
    sig_b2: np.ndarray
    map_var: np.ndarray = NO_MAP_ERROR_1D


class RoadTracks(NamedTuple):
    """Road-constrained IMM tracks: per model state x (N, M, 2) [s, s_dot], covariance P
    (N, M, 2, 2) and model probabilities mu (N, M)."""

    x: np.ndarray
    P: np.ndarray
    mu: np.ndarray


class RoadPrediction(NamedTuple):
    """Per track and model: predicted model probability c (N, M), measurement zp (N, M, 3), its
    gradient H (N, M, 3, 2) with respect to (s, s_dot), the R it uses (N, M, 3, 3) and its
    gradient Hb (N, M, 3, 5) with respect to the sensor's bias."""

    c: np.ndarray
    zp: np.ndarray
    H: np.ndarray
    R: np.ndarray
    Hb: np.ndarray


# Columns of a road-table row (``RoadTable.stacked``'s first ROW_WIDTH, ``RoadCombined.row``):
# the ground point X (ECEF, 3), dX/ds (3), d2X/ds2 (3), (e, n) in the region frame (2) and the
# unit tangent in (e, n) (2). Each name is the first column of its block: ``row[..., ROW_EN:ROW_EN + 2]``.
# Plain ints, so the compiled kernels read them as constants.
ROW_X = 0
ROW_DX = 3
ROW_D2X = 6
ROW_EN = 9
ROW_TANGENT = 11
ROW_WIDTH = 13


class RoadCombined(NamedTuple):
    """The moment-matched combination of a road track's models: x (N, 2), P (N, 2, 2) and the
    road table row at its arc length (N, 13)."""

    x: np.ndarray
    P: np.ndarray
    row: np.ndarray


class StaticPrediction(NamedTuple):
    """Per static track: predicted measurement zp (N, 3), gradient H (N, 3, 2) with respect to
    (e, n), R (N, 3, 3) and the gradient Hb (N, 3, 5) with respect to the sensor's bias."""

    zp: np.ndarray
    H: np.ndarray
    R: np.ndarray
    Hb: np.ndarray


class FiducialBatch(NamedTuple):
    """The dwell's fiducials for the compound bias update, per estimating problem (n).

    static_en (n, Ts, 2), static_P (n, Ts, 2, 2): static tracks (region frame, m);
    surveyed (n, Ts) bool: use the surveyed point instead, at survey_X (n, Ts, 3) ECEF with
    survey_J (n, Ts, 3, 2) its d(ECEF)/d(east, north), survey_P (2, 2) the survey covariance;
    road_row (n, Tm, 13) road tracks' combined state row (``RoadCombined.row``), road_var
    (n, Tm) their along-road variance; z (n, Ts + Tm, 3) each slot's report this dwell;
    use (n, Ts + Tm) bool the slot is a fiducial now; road_map_var (n, Tm) the map-error
    lateral variance of each road slot's road (m^2; empty or 0: an exact map): a road
    fiducial's innovation covariance gains road_map_var (dz/dn)(dz/dn)' on range and azimuth.
    """

    static_en: np.ndarray
    static_P: np.ndarray
    surveyed: np.ndarray
    survey_X: np.ndarray
    survey_J: np.ndarray
    survey_P: np.ndarray
    road_row: np.ndarray
    road_var: np.ndarray
    z: np.ndarray
    use: np.ndarray
    road_map_var: np.ndarray = NO_MAP_ERROR_2D


class BiasOutputs(NamedTuple):
    """Per estimating problem (n,): the compound update's NIS, the fiducials it used and the
    NEES of the posterior against the true bias (NaN where no fiducial)."""

    nis: np.ndarray
    n_used: np.ndarray
    nees: np.ndarray
