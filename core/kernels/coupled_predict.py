"""Compiled time updates and report predictions of the coupled estimator
(``core.kernels.coupled_steps``): the joint time update (diagonal on the biases, the identity on
the static blocks, a 2 x 2 shear on each mover block: O(n nb) instead of F P F'), the movers' IMM
interaction and model-conditioned predictions, the tracker blocks' predictions from their
tracks' best leaves and the stale-block test, and one report's prediction and Jacobian at the
current joint estimate (``_static_measure``, ``_road_measure``: the arithmetic of
``steps.static_predict`` / ``road_predict``).

Tests: ``tests/tracking/test_coupled_kernels.py``, ``tests/tracking/test_coupled_tracker.py``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from core.kernels.coupled_update import _mirror
from core.kernels.devices import _ground1, _ground_jacobian, _measure1, _road_lerp


@njit(cache=True, nogil=True, error_model="numpy")
def _measure_scratch():  # pragma: no cover - compiled
    """``_static_measure`` / ``_road_measure``'s scratch (a named function, not a lambda:
    ``coupled_update._pair_scratch`` says why)."""
    return (np.empty(3), np.empty(3), np.empty((3, 2)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 5)),
            np.zeros(3), np.empty(13), np.empty(3))


@njit(cache=True, nogil=True, error_model="numpy")
def _static_measure(e, nn, ground, sensor, bias, zp, Hl, w):  # pragma: no cover - compiled
    """Predicted report zp (3,) of the ground point (e, nn) with the biases ``bias`` (5,) and its
    Jacobian Hl (3, 7): w.r.t. (e, n) then the five biases; the arithmetic of
    ``steps.static_predict`` (so ``coupled.predict_static``). w: ``_measure_scratch()``."""
    origin, R0, grid, heights = ground
    X_s, R_s, V_s = sensor
    X, lla, J, dd, dv, db, zero3, _, _ = w
    _ground1(e, nn, origin, R0, grid, heights, X, lla, J)
    _measure1(X, zero3, X_s, R_s, V_s, bias, zp, dd, dv, db)
    _ground_jacobian(dd, R_s, J, Hl)
    for r in range(3):
        for a in range(5):
            Hl[r, 2 + a] = db[r, a]


@njit(cache=True, nogil=True, error_model="numpy")
def _road_measure(roads, road, s, s_dot, sensor, bias, zp, Hl, w):  # pragma: no cover - compiled
    """Predicted report zp (3,) of the road state (s, s_dot) on road ``road`` with the biases
    ``bias`` (5,) and its Jacobian Hl (3, 7): w.r.t. (s, s_dot) then the five biases; the
    arithmetic of ``steps.road_predict`` (so ``coupled.predict_road``). w: ``_measure_scratch()``."""
    tab, off, cnt, length, ds = roads
    X_s, R_s, V_s = sensor
    _, _, _, dd, dv, db, _, row, Vt = w
    _road_lerp(tab, off, cnt, length, ds, road, s, row)
    for a in range(3):
        Vt[a] = row[3 + a] * s_dot
    _measure1(row[0:3], Vt, X_s, R_s, V_s, bias, zp, dd, dv, db)
    for r in range(3):
        hs = 0.0
        hv = 0.0
        for a in range(3):
            rdx = R_s[a, 0] * row[3] + R_s[a, 1] * row[4] + R_s[a, 2] * row[5]
            rd2x = R_s[a, 0] * row[6] + R_s[a, 1] * row[7] + R_s[a, 2] * row[8]
            hs += dd[r, a] * rdx + dv[r, a] * rd2x * s_dot
            hv += dv[r, a] * rdx
        Hl[r, 0] = hs
        Hl[r, 1] = hv
        for a in range(5):
            Hl[r, 2 + a] = db[r, a]


@njit(cache=True, nogil=True, error_model="numpy")
def joint_time_update(x, P, Fb, Qb, i_block, road, dt):  # pragma: no cover - compiled
    """The joint states' time update, in place: x (B, n), P (B, n, n); the nb = Fb.size bias
    states decay (x_b <- F x_b, P <- F P F' on their rows and columns, + diag Qb: exact OU);
    each road block (i_block[c], road (B, C) True) moves s <- s + dt s_dot (rows of every block
    first, then columns, as the NumPy form ``P[:, i, :] += d P[:, i + 1, :]`` ... does). Its
    process noise comes with the IMM prediction (``CoupledTracker.predict``)."""
    B, n = x.shape
    nb = Fb.size
    C = i_block.size
    for b in range(B):
        for a in range(nb):
            x[b, a] *= Fb[a]
            for c in range(n):
                P[b, a, c] *= Fb[a]
        for a in range(n):
            for c in range(nb):
                P[b, a, c] *= Fb[c]
        for a in range(nb):
            P[b, a, a] += Qb[a]
        for k in range(C):
            if road[b, k]:
                i = i_block[k]
                x[b, i] += dt * x[b, i + 1]
                for c in range(n):
                    P[b, i, c] += dt * P[b, i + 1, c]
        for k in range(C):
            if road[b, k]:
                i = i_block[k]
                for a in range(n):
                    P[b, a, i] += dt * P[b, a, i + 1]


@njit(cache=True, nogil=True, error_model="numpy")
def joint_predict(states, models, ou, i_mover, started, motion, dt):  # pragma: no cover - compiled
    """The oracle coupled estimator's time update of every problem, in place (NumPy reference
    ``CoupledEstimator.time_update`` with ``_imm_predict``).

    states (``JointStates``); models (``MoverModels``); ou (``BiasStep``) the biases' OU step;
    i_mover (Tm,) each mover block's first state; started
    (N, Tm) bool the mover's block is in the joint state; motion (``bundles.MotionModel``: Pi,
    q and q_gap, empty or (N Tm,) problem-major: each mover's coasting PSD,
    ``target_filter.coast_psd``, added to both models' q where > 0); dt the step. The biases
    decay (rows and columns scaled, + Qb), every mover block takes s <- s + dt s_dot on its rows
    then its columns (mover after mover), each mover's IMM interaction and model-conditioned
    prediction gives models.x, .P and c, and where the mover's block is started the joint
    state's block becomes their moment-matched combination (its cross-covariances are the
    shear's: both models share F)."""
    x, P = states
    xj, Pj, mu, c = models
    Pi, q, q_gap = motion
    N, n = x.shape
    Fb, Qb, S = ou
    nb = 5 * S
    Tm = i_mover.size
    dt2, dt3 = dt * dt / 2.0, dt * dt * dt / 3.0
    x0 = np.empty((2, 2))
    P0 = np.empty((2, 2, 2))
    for p in range(N):
        for a in range(nb):
            fa = Fb[a % 5]
            x[p, a] *= fa
            for b in range(nb):
                P[p, a, b] *= fa * Fb[b % 5]
            for b in range(nb, n):
                P[p, a, b] *= fa
                P[p, b, a] *= fa
        for a in range(nb):
            P[p, a, a] += Qb[a % 5]
        for m in range(Tm):
            i = i_mover[m]
            x[p, i] += dt * x[p, i + 1]
            for b in range(n):
                P[p, i, b] += dt * P[p, i + 1, b]
            for a in range(n):
                P[p, a, i] += dt * P[p, a, i + 1]
        _mirror(P[p], n)  # the shears of two mover blocks round their cross-covariances differently
        # (a change of _mirror reaches this cached kernel only with a change of this file: numba's
        # cache checks the defining file alone)
    for p in range(N):
        for m in range(Tm):
            for j in range(2):
                c[p, m, j] = Pi[0, j] * mu[p, m, 0] + Pi[1, j] * mu[p, m, 1]
            for j in range(2):
                cj = max(c[p, m, j], 1e-300)
                w0 = Pi[0, j] * mu[p, m, 0] / cj
                w1 = Pi[1, j] * mu[p, m, 1] / cj
                for a in range(2):
                    x0[j, a] = w0 * xj[p, m, 0, a] + w1 * xj[p, m, 1, a]
                for a in range(2):
                    for b in range(2):
                        P0[j, a, b] = (w0 * Pj[p, m, 0, a, b] + w1 * Pj[p, m, 1, a, b]) \
                            + (w0 * (xj[p, m, 0, a] - x0[j, a]) * (xj[p, m, 0, b] - x0[j, b])
                               + w1 * (xj[p, m, 1, a] - x0[j, a]) * (xj[p, m, 1, b] - x0[j, b]))
            for j in range(2):  # F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
                xj[p, m, j, 0] = x0[j, 0] + dt * x0[j, 1]
                xj[p, m, j, 1] = x0[j, 1]
                p00, p01, p10, p11 = P0[j, 0, 0], P0[j, 0, 1], P0[j, 1, 0], P0[j, 1, 1]
                Pj[p, m, j, 0, 0] = (p00 + dt * p10) + dt * (p01 + dt * p11) + q[j] * dt3
                Pj[p, m, j, 0, 1] = (p01 + dt * p11) + q[j] * dt2
                Pj[p, m, j, 1, 0] = (p10 + dt * p11) + q[j] * dt2
                Pj[p, m, j, 1, 1] = p11 + q[j] * dt
                if q_gap.shape[0] > 0 and q_gap[p * Tm + m] > 0.0:  # coasting: on top of the model's own
                    g = q_gap[p * Tm + m]
                    Pj[p, m, j, 0, 0] += g * dt3
                    Pj[p, m, j, 0, 1] += g * dt2
                    Pj[p, m, j, 1, 0] += g * dt2
                    Pj[p, m, j, 1, 1] += g * dt
            if not started[p, m]:
                continue
            i = i_mover[m]
            for a in range(2):
                x[p, i + a] = c[p, m, 0] * xj[p, m, 0, a] + c[p, m, 1] * xj[p, m, 1, a]
            for a in range(2):
                for b in range(2):
                    acc = 0.0
                    for j in range(2):
                        acc += c[p, m, j] * (Pj[p, m, j, a, b] + (xj[p, m, j, a] - x[p, i + a])
                                             * (xj[p, m, j, b] - x[p, i + b]))
                    P[p, i + a, i + b] = acc


@njit(cache=True, nogil=True, error_model="numpy")
def blocks_predict(states, blocks, links, pool):  # pragma: no cover - compiled
    """Each road block's IMM prediction from its track's best leaf, in place (NumPy reference
    ``CoupledTracker.predict`` with ``compiled = False``): the leaf's model-conditioned states,
    covariances and predicted model probabilities (pool, ``PoolRows``) into blocks
    (``MoverModels``: x, P, c) and their moment-matched combination into the joint state's
    block (its cross-covariances are the joint time update's)."""
    x, P = states
    xj, Pj, _, cj = blocks
    blk_road, blk_uid, f_uid, f_best, i_block, Ps, Pm = links
    xr, Pr, _, c_r, _, _, _, _, _ = pool
    B, C = blk_road.shape
    for b in range(B):
        for c in range(C):
            if blk_road[b, c] < 0:
                continue
            f = _family(f_uid[b], blk_uid[b, c])
            fl = b * Pm + f_best[b, f] - Ps
            for j in range(2):
                cj[b, c, j] = c_r[fl, j]
                for a in range(2):
                    xj[b, c, j, a] = xr[fl, j, a]
                    for q in range(2):
                        Pj[b, c, j, a, q] = Pr[fl, j, a, q]
            i = i_block[c]
            for a in range(2):
                x[b, i + a] = cj[b, c, 0] * xj[b, c, 0, a] + cj[b, c, 1] * xj[b, c, 1, a]
            for a in range(2):
                for q in range(2):
                    acc = 0.0
                    for j in range(2):
                        acc += cj[b, c, j] * (Pj[b, c, j, a, q] + (xj[b, c, j, a] - x[b, i + a])
                                              * (xj[b, c, j, q] - x[b, i + q]))
                    P[b, i + a, i + q] = acc


@njit(cache=True, nogil=True, error_model="numpy")
def stale_blocks(links, f_active, road_key, stale):  # pragma: no cover - compiled
    """stale (B, C) <- the used blocks whose track is gone, or whose best leaf is now on another
    road or of another kind (NumPy reference ``CoupledTracker._free_stale`` with ``compiled =
    False``); returns whether any is."""
    blk_road, blk_uid, f_uid, f_best, _, Ps, _ = links
    B, C = blk_road.shape
    found = False
    for b in range(B):
        for c in range(C):
            stale[b, c] = False
            if blk_road[b, c] == -2:
                continue
            f = _family(f_uid[b], blk_uid[b, c])
            leaf = f_best[b, f]
            alive = f_active[b, f] and f_uid[b, f] == blk_uid[b, c] and leaf >= 0
            leaf = max(leaf, 0)
            road_now = road_key[b, leaf] if leaf >= Ps else -1
            if not alive or road_now != blk_road[b, c]:
                stale[b, c] = True
                found = True
    return found


@njit(cache=True, nogil=True, error_model="numpy")
def _family(f_uid, uid):  # pragma: no cover - compiled
    """The first family slot holding track uid (0 where none: as ``np.argmax`` of no match)."""
    for f in range(f_uid.size):
        if f_uid[f] == uid:
            return f
    return 0
