"""The decoupled (oracle) engine's fused steps on numba's threads.

``road_predict``, ``static_predict``, ``road_update``, ``static_update`` and ``bias_step`` here
take the arguments of the serial steps of ``core.kernels.steps`` and one more, ``n_chunks``:
with one chunk they call the serial step itself (a parallel launch costs tens of us, more than a
one-run step's work); with more, a ``parallel=True`` kernel (``_..._chunks``) runs the serial
step on n_chunks chunks of consecutive items (tracks; (mode, run) problems for the bias step)
with ``numba.prange``, each chunk through a serial ``_..._range(i0, i1, ...)`` that slices the
per-item arrays and the bundles' per-item arrays and calls the step on the slices, as
``core.tracking.pool`` does for the tracker's slots.

No item reads or writes another's arrays: every output is per item, nothing sums over items,
and each step's scratch is written before it is read for every item (``_ekf23`` writes all of
its scratch; ``bias_step`` zeroes its sums per problem, and ``spd_inverse`` reads only the
lower triangle of its factor, which it writes). So any number of chunks and threads gives the
serial step's bits (``tests/kernels/test_threaded_steps.py``). ``n_chunks`` has no default, so
that each parallel kernel compiles one signature per argument types (``core.tracking.parallel``).

``step_chunks`` picks the chunks: one per numba thread, but no chunk of fewer than the step's
``MIN_ITEMS_PER_CHUNK`` items, below which two threads cost more than they save.
"""
from __future__ import annotations

import numba
from numba import njit, prange

from core.kernels import steps
from core.kernels.bundles import (
    BiasOutputs,
    FiducialBatch,
    MotionModel,
    RoadCombined,
    RoadPrediction,
    RoadTracks,
    StaticPrediction,
)

MIN_ITEMS_PER_CHUNK = {"road_predict": 48, "road_update": 48, "static_predict": 64, "static_update": 96,
                       "bias_step": 5}
"""The fewest items (tracks; (mode, run) problems for ``bias_step``) worth a chunk of their own, per
step: below twice this count a step runs serial on one thread. Measured on the project's 2-core
VM with its second core free (serial / two chunks, best of 300 calls, us): road_predict 36 / 33 at
64 tracks, 102 / 67 at 256, 510 / 280 at 1500; road_update 37 / 33 at 64, 118 / 65 at 256;
static_predict 28 / 28 at 64, 47 / 37 at 128; static_update 21 / 20 at 128, 40 / 28 at 256;
bias_step 50 / 46 at 8 problems, 70 / 55 at 12, 1270 / 566 at 300 (a launch costs ~8 us more than
a serial call). With the cores taken by other work (load 5-7) two chunks gain nothing below
~256 tracks or 24 problems. The paper scenario's one-run steps (15 tracks, 3 problems) stay
serial, as before; from 20 runs on (300 tracks, 60 problems) every step splits."""


def step_chunks(n_items: int, step: str) -> int:
    """Chunks to split a step's n_items items into: one per numba thread, each of at least
    ``MIN_ITEMS_PER_CHUNK[step]`` items (1: the serial step)."""
    return max(1, min(int(n_items) // MIN_ITEMS_PER_CHUNK[step], numba.get_num_threads()))


# ----------------------------------------------------------------------------- one chunk (serial)


@njit(cache=True, error_model="numpy", nogil=True)
def _road_predict_range(i0, i1, tracks, motion, dt, road, roads, sensor, bias, inflate, noise,
                        pred):  # pragma: no cover - compiled
    """``steps.road_predict`` on tracks i0 <= i < i1 (motion.q_gap sliced where it is given)."""
    xr, Pr, mu = tracks
    Pi, q, q_gap = motion
    c, zp, H, Rk, Hb = pred
    q_gap_c = q_gap[i0:i1] if q_gap.shape[0] > 0 else q_gap[0:0]
    steps.road_predict(RoadTracks(xr[i0:i1], Pr[i0:i1], mu[i0:i1]), MotionModel(Pi, q, q_gap_c), dt, road[i0:i1],
                       roads, sensor, bias[i0:i1], inflate[i0:i1], noise,
                       RoadPrediction(c[i0:i1], zp[i0:i1], H[i0:i1], Rk[i0:i1], Hb[i0:i1]))


@njit(cache=True, error_model="numpy", nogil=True)
def _road_update_range(i0, i1, tracks, pred, z, upd, road, roads, combined):  # pragma: no cover - compiled
    """``steps.road_update`` on tracks i0 <= i < i1."""
    xr, Pr, mu = tracks
    c, zp, H, Rk, Hb = pred
    xc, Pc, row = combined
    steps.road_update(RoadTracks(xr[i0:i1], Pr[i0:i1], mu[i0:i1]),
                      RoadPrediction(c[i0:i1], zp[i0:i1], H[i0:i1], Rk[i0:i1], Hb[i0:i1]), z[i0:i1], upd[i0:i1],
                      road[i0:i1], roads, RoadCombined(xc[i0:i1], Pc[i0:i1], row[i0:i1]))


@njit(cache=True, error_model="numpy", nogil=True)
def _static_predict_range(i0, i1, xs, ground, sensor, bias, inflate, noise, pred):  # pragma: no cover - compiled
    """``steps.static_predict`` on tracks i0 <= i < i1."""
    zp, H, Rk, Hb = pred
    steps.static_predict(xs[i0:i1], ground, sensor, bias[i0:i1], inflate[i0:i1], noise,
                         StaticPrediction(zp[i0:i1], H[i0:i1], Rk[i0:i1], Hb[i0:i1]))


@njit(cache=True, error_model="numpy", nogil=True)
def _static_update_range(i0, i1, xs, Ps, pred, z, upd):  # pragma: no cover - compiled
    """``steps.static_update`` on tracks i0 <= i < i1."""
    zp, H, Rk, Hb = pred
    steps.static_update(xs[i0:i1], Ps[i0:i1], StaticPrediction(zp[i0:i1], H[i0:i1], Rk[i0:i1], Hb[i0:i1]),
                        z[i0:i1], upd[i0:i1])


@njit(cache=True, error_model="numpy", nogil=True)
def _bias_step_range(i0, i1, xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate):  # pragma: no cover
    """``steps.bias_step`` on problems i0 <= n < i1 (fiducials.road_map_var sliced where it is
    given; survey_P is one (2, 2) for all)."""
    f = fiducials
    nis, n_used, nees = out
    mv = f.road_map_var[i0:i1] if f.road_map_var.shape[0] > 0 else f.road_map_var[0:0]
    batch = FiducialBatch(f.static_en[i0:i1], f.static_P[i0:i1], f.surveyed[i0:i1], f.survey_X[i0:i1],
                          f.survey_J[i0:i1], f.survey_P, f.road_row[i0:i1], f.road_var[i0:i1], f.z[i0:i1],
                          f.use[i0:i1], mv)
    steps.bias_step(xb[i0:i1], Pb[i0:i1], batch, ground, sensor, R2, b_true[i0:i1],
                    BiasOutputs(nis[i0:i1], n_used[i0:i1], nees[i0:i1]), gate)


# ----------------------------------------------------------------------------- n_chunks chunks in parallel


@njit(cache=True, error_model="numpy", parallel=True)
def _road_predict_chunks(tracks, motion, dt, road, roads, sensor, bias, inflate, noise, pred,
                         n_chunks):  # pragma: no cover - compiled
    """``_road_predict_range`` on n_chunks chunks of consecutive tracks, in parallel."""
    N = road.shape[0]
    n = max(1, min(N, n_chunks))
    for c in prange(n):
        _road_predict_range(c * N // n, (c + 1) * N // n, tracks, motion, dt, road, roads, sensor, bias, inflate,
                            noise, pred)


@njit(cache=True, error_model="numpy", parallel=True)
def _road_update_chunks(tracks, pred, z, upd, road, roads, combined, n_chunks):  # pragma: no cover - compiled
    """``_road_update_range`` on n_chunks chunks of consecutive tracks, in parallel."""
    N = road.shape[0]
    n = max(1, min(N, n_chunks))
    for c in prange(n):
        _road_update_range(c * N // n, (c + 1) * N // n, tracks, pred, z, upd, road, roads, combined)


@njit(cache=True, error_model="numpy", parallel=True)
def _static_predict_chunks(xs, ground, sensor, bias, inflate, noise, pred, n_chunks):  # pragma: no cover - compiled
    """``_static_predict_range`` on n_chunks chunks of consecutive tracks, in parallel."""
    N = xs.shape[0]
    n = max(1, min(N, n_chunks))
    for c in prange(n):
        _static_predict_range(c * N // n, (c + 1) * N // n, xs, ground, sensor, bias, inflate, noise, pred)


@njit(cache=True, error_model="numpy", parallel=True)
def _static_update_chunks(xs, Ps, pred, z, upd, n_chunks):  # pragma: no cover - compiled
    """``_static_update_range`` on n_chunks chunks of consecutive tracks, in parallel."""
    N = xs.shape[0]
    n = max(1, min(N, n_chunks))
    for c in prange(n):
        _static_update_range(c * N // n, (c + 1) * N // n, xs, Ps, pred, z, upd)


@njit(cache=True, error_model="numpy", parallel=True)
def _bias_step_chunks(xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate, n_chunks):  # pragma: no cover
    """``_bias_step_range`` on n_chunks chunks of consecutive problems, in parallel."""
    N = xb.shape[0]
    n = max(1, min(N, n_chunks))
    for c in prange(n):
        _bias_step_range(c * N // n, (c + 1) * N // n, xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate)


# ----------------------------------------------------------------------------- the steps


def road_predict(tracks, motion, dt, road, roads, sensor, bias, inflate, noise, pred, n_chunks):
    """``steps.road_predict`` in n_chunks chunks of tracks (1: the serial step)."""
    if n_chunks <= 1:
        steps.road_predict(tracks, motion, dt, road, roads, sensor, bias, inflate, noise, pred)
    else:
        _road_predict_chunks(tracks, motion, dt, road, roads, sensor, bias, inflate, noise, pred, n_chunks)


def road_update(tracks, pred, z, upd, road, roads, combined, n_chunks):
    """``steps.road_update`` in n_chunks chunks of tracks (1: the serial step)."""
    if n_chunks <= 1:
        steps.road_update(tracks, pred, z, upd, road, roads, combined)
    else:
        _road_update_chunks(tracks, pred, z, upd, road, roads, combined, n_chunks)


def static_predict(xs, ground, sensor, bias, inflate, noise, pred, n_chunks):
    """``steps.static_predict`` in n_chunks chunks of tracks (1: the serial step)."""
    if n_chunks <= 1:
        steps.static_predict(xs, ground, sensor, bias, inflate, noise, pred)
    else:
        _static_predict_chunks(xs, ground, sensor, bias, inflate, noise, pred, n_chunks)


def static_update(xs, Ps, pred, z, upd, n_chunks):
    """``steps.static_update`` in n_chunks chunks of tracks (1: the serial step)."""
    if n_chunks <= 1:
        steps.static_update(xs, Ps, pred, z, upd)
    else:
        _static_update_chunks(xs, Ps, pred, z, upd, n_chunks)


def bias_step(xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate, n_chunks):
    """``steps.bias_step`` in n_chunks chunks of (mode, run) problems (1: the serial step)."""
    if n_chunks <= 1:
        steps.bias_step(xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate)
    else:
        _bias_step_chunks(xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate, n_chunks)
