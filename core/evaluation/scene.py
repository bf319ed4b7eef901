"""The scene of one result the dashboard draws: where the sensors fly and how far each sensor's
bias moves a report on the ground (its uncertainty's footprint, and the true and estimated offset).

Every function takes the result first (``res``, a ``result_data.ResultData``); the geometry is
``core.models.measurement.bias_jacobians`` (cached on the world) and
``core.geometry.platforms.sensor_ground_tracks``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from core.geometry.platforms import sensor_ground_tracks
from core.models.measurement import bias_jacobians

if TYPE_CHECKING:
    from core.evaluation.result_data import ResultData


def sensor_positions(res: ResultData) -> tuple[np.ndarray, np.ndarray]:
    """Every sensor at every dwell: (K, S, 3) region-frame east, north of its ground track and
    altitude (m), and (K, S) in-turn flags (a sensor in a turn reports nothing). Cached on the
    world (``World.derived``)."""
    w = res.world
    return w.derived("sensor_positions", lambda: sensor_ground_tracks(w.orbits, w.frame.origin_lla, w.dwell_t_s))


def _dwells(res: ResultData, dwells) -> np.ndarray:
    return np.arange(res.times_s.size) if dwells is None else np.atleast_1d(np.asarray(dwells, int))


def bias_footprint_cov(res: ResultData, run: int = 0, modes=None, dwells=None) -> np.ndarray:
    """(K, L, S, T + 1, 2, 2): the ground footprint of each sensor's bias uncertainty.

    The bias covariance P_b of sensor s in mode l after dwell k, mapped through that
    sensor's geometry at time k to horizontal position error (m^2) at every target's
    true position and, last, at the region centre: J P_b J' with J from
    ``measurement.bias_jacobians``. Modes that estimate nothing get their prior
    (the stationary bias covariance), which is what bias_comp inflates R with.
    modes : names of the modes to map (default all); the L axis follows them.
    dwells : indices of the dwells to map (default all K); the K axis follows them.
    """
    if run >= res.est.bias_P.shape[2]:
        raise ValueError(f"run = {run}: bias covariances are kept for runs 0..{res.est.bias_P.shape[2] - 1}")
    ks = _dwells(res, dwells)
    J = bias_jacobians(res.world, ks)  # (K', S, T + 1, 2, 5)
    idx = [res.mode_names.index(m) for m in (res.mode_names if modes is None else modes)]
    P = res.est.bias_P[ks][:, idx, run]  # (K', L, S, 5, 5)
    return np.einsum("ksp...ia,klsab,ksp...jb->klspij", J, P, J, optimize=True)


def bias_ground_offsets(res: ResultData, run: int = 0, dwells=None) -> tuple[np.ndarray, np.ndarray]:
    """How far each sensor's bias moves a report at the region centre (m, region frame).

    Returns (true (K, S, 2), estimated (K, L, S, 2)): -J b for the true bias of one run
    and for each mode's estimate (zero for modes that estimate nothing). When the
    estimate is good the two arrows coincide. dwells: indices (default all K).
    """
    ks = _dwells(res, dwells)
    J = bias_jacobians(res.world, ks)[:, :, -1]  # (K', S, 2, 5) at the region centre
    b_true = res.meas.bias_true[ks, run]  # (K', S, 5)
    b_est = np.where(np.array([m.estimates_bias for m in res.est.modes])[None, :, None, None],
                     res.est.bias_est[ks][:, :, run], 0.0)
    return -np.einsum("ksia,ksa->ksi", J, b_true), -np.einsum("ksia,klsa->klsi", J, b_est)
