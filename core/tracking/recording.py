"""The one track recorder: a road track's combined state (s, s_dot) on its road, with its
covariance, mapped to what the results keep of it (``interfaces.Record``): its position (e, n)
and velocity (ve, vn) in the region frame, its (e, n) covariance and its NEES against the truth.

A road track at arc length s has the road table's row there (``bundles.ROW_EN``: (e, n),
``ROW_TANGENT``: the unit tangent t in (e, n)); its position is the row's (e, n), its velocity
t s_dot and its (e, n) covariance P_ss t t' (a position on the road varies along the tangent
only). Its NEES is taken in its own state, (s, s_dot) against the true (s, s_dot) on its road
(2 dof), and of s alone (1 dof).

``road_state_en`` and ``road_state_nees`` are one track's (compiled, callable from a kernel:
``truth._write_tracks``' road leaves take the same arithmetic); ``road_states_record`` runs them
over every track of a (problems, movers) layout for the Python strategies, and ``write_tracks``
writes a dwell's rows of a (lane, run, target) record (the oracle and the consider filter).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from core.estimation.results import nees2
from core.kernels.bundles import ROW_EN, ROW_TANGENT, ROW_WIDTH
from core.kernels.linalg import quad2


@njit(cache=True, error_model="numpy", nogil=True)
def road_state_en(row, x, P, en, ven, P_en):  # pragma: no cover - compiled
    """One road track's (e, n) record (module docstring): from its road-table row (ROW_WIDTH,)
    at s, its state x (2,) = (s, s_dot) and covariance P (2, 2), writes its position en (2,),
    velocity ven (2,) (m/s) and (e, n) covariance P_en (2, 2) (m^2), P_ss t_i t_j."""
    t0, t1 = row[ROW_TANGENT], row[ROW_TANGENT + 1]
    en[0], en[1] = row[ROW_EN], row[ROW_EN + 1]
    ven[0], ven[1] = t0 * x[1], t1 * x[1]
    pss = P[0, 0]
    P_en[0, 0], P_en[0, 1] = pss * t0 * t0, pss * t0 * t1
    P_en[1, 0], P_en[1, 1] = pss * t1 * t0, pss * t1 * t1


@njit(cache=True, error_model="numpy", nogil=True)
def road_state_nees(x, P, truth):  # pragma: no cover - compiled
    """(NEES, NEES of s alone) of one road track's state x (2,) = (s, s_dot), covariance P
    (2, 2), against its target's true (s, s_dot) truth (2,) on the same road: e' P^-1 e
    (``linalg.quad2``, NaN unless det P > 0) and e_s^2 / P_ss."""
    e0, e1 = x[0] - truth[0], x[1] - truth[1]
    return quad2(e0, e1, P[0, 0], P[0, 1], P[1, 0], P[1, 1]), e0 * e0 / P[0, 0]


@njit(cache=True, error_model="numpy", nogil=True)
def _road_states(rows, x, P, truth, en, ven, P_en, nees, nees_pos):  # pragma: no cover - compiled
    """``road_states_record`` on flat arrays: N = problems x movers tracks, the movers last
    (track i is mover i % M, truth (M, 2))."""
    M = truth.shape[0]
    for i in range(x.shape[0]):
        road_state_en(rows[i], x[i], P[i], en[i], ven[i], P_en[i])
        nees[i], nees_pos[i] = road_state_nees(x[i], P[i], truth[i % M])


class RoadStateRecord(NamedTuple):
    """What the results keep of road tracks (..., M): en (..., M, 2) (m), ven (..., M, 2) (m/s),
    P_en (..., M, 2, 2) (m^2), nees (..., M) (2 dof) and nees_position (..., M) (1 dof)."""

    en: np.ndarray
    ven: np.ndarray
    P_en: np.ndarray
    nees: np.ndarray
    nees_position: np.ndarray


def road_states_record(rows, x, P, truth) -> RoadStateRecord:
    """The record (module docstring) of road tracks laid out (..., M), one per mover: their
    road-table rows (..., M, ROW_WIDTH) at their s, states x (..., M, 2) = (s, s_dot),
    covariances P (..., M, 2, 2) and the movers' true (s, s_dot) truth (M, 2)."""
    lead = x.shape[:-1]
    N = int(np.prod(lead))
    out = RoadStateRecord(np.empty((*lead, 2)), np.empty((*lead, 2)), np.empty((*lead, 2, 2)), np.empty(lead),
                          np.empty(lead))
    _road_states(np.ascontiguousarray(rows).reshape(N, ROW_WIDTH), np.ascontiguousarray(x).reshape(N, 2),
                 np.ascontiguousarray(P).reshape(N, 2, 2), np.ascontiguousarray(truth, dtype=float),
                 out.en.reshape(N, 2), out.ven.reshape(N, 2), out.P_en.reshape(N, 2, 2), out.nees.reshape(N),
                 out.nees_position.reshape(N))
    return out


def _as_slice(index: np.ndarray):
    """The targets ``index`` (sorted) as a slice where they are consecutive (the static movers
    first, then the movers: a view instead of a copy), else the index itself."""
    if index.size and index[-1] - index[0] == index.size - 1:
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def write_tracks(out, k: int, world, static_en, static_P, rows, x, P, mu, valid) -> None:
    """A dwell k's track rows of ``out`` (``interfaces.Record``) for tracks laid out (L, R, T),
    static movers first, then movers: the static tracks' (e, n) static_en (L, R, Ts, 2) and
    covariance static_P (L, R, Ts, 2, 2) (NEES against the true (e, n)); the road tracks' rows
    (L, R, Tm, ROW_WIDTH), combined states x (L, R, Tm, 2), covariances P (L, R, Tm, 2, 2) and
    model probabilities mu (L, R, Tm, 2) (``road_states_record``); valid (L, R, T) the targets
    with a track (NEES NaN elsewhere). Covariances and manoeuvre probabilities for the first
    Rc runs (``out.track_P_en``'s)."""
    Rc = out.track_P_en.shape[2]
    si, mi = _as_slice(world.static_index), _as_slice(world.mover_index)
    road = road_states_record(rows, x, P, world.truth_road_state[k])
    out.track_en[k][:, :, si] = static_en
    out.track_en[k][:, :, mi] = road.en
    out.track_ven[k][:, :, mi] = road.ven
    out.track_P_en[k][:, :, si] = static_P[:, :Rc]
    out.track_P_en[k][:, :, mi] = road.P_en[:, :Rc]
    out.track_valid[k] = valid
    out.manoeuvre_prob[k][:, :, mi] = mu[:, :Rc, :, 1]
    nees, nees_pos = out.track_nees[k], out.track_nees_position[k]
    nees[:, :, mi], nees_pos[:, :, mi] = road.nees, road.nees_position
    nees[:, :, si] = nees_pos[:, :, si] = nees2(static_en - world.truth_en_m[k, si], static_P)
    nees[~valid] = nees_pos[~valid] = np.nan
