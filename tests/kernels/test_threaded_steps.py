"""The oracle engine's steps on numba's threads (``core.kernels.threaded_steps``) give the serial
steps' results (``core.kernels.steps``), bit for bit, however the items are chunked.

Expected values: the serial step on the same inputs (the inputs of tests/kernels/test_kernels.py,
which checks the serial steps against their NumPy references), and for the whole oracle run the
same run on one numba thread. Chunk counts 1, 2 and 3 split the items unevenly (40 tracks: 13,
13, 14), so a chunk that read or wrote another chunk's item would differ.
"""
from __future__ import annotations

import numba
import numpy as np
import pytest
from kernel_inputs import R_MEAS, SIG_B, spd

from checks import result_arrays
from core import api
from core.estimation.parameters import road_table
from core.filters.target_filter import switching_matrix
from core.kernels import steps, threaded_steps
from core.kernels.bundles import (
    BiasOutputs,
    FiducialBatch,
    MotionModel,
    NoiseModel,
    RoadCombined,
    RoadPrediction,
    RoadTracks,
    SensorState,
    StaticPrediction,
)
from core.models.measurement import measure

CHUNKS = (1, 2, 3)


def sensor(world, k):
    return SensorState(world.sensor_ecef[k], world.sensor_R_enu_ecef[k], world.sensor_vel_ecef[k])


def copies(bundle):
    return type(bundle)(*(np.array(a, copy=True) for a in bundle))


def same(a, b):
    a, b = tuple(a), tuple(b)
    assert len(a) == len(b)
    for u, v in zip(a, b, strict=True):
        assert np.array_equal(u, v, equal_nan=True)


def road_inputs(world, coasting, map_error):
    """test_kernels.test_road_predict_and_update_equal_the_numpy_imm_cycle's inputs (seed 1, 40
    tracks), with every track's coasting PSD and each road's map variance optional."""
    rng = np.random.default_rng(1)
    table = road_table(world)
    N, M = 40, 2
    road = rng.integers(0, table.offset.size, N)
    s = rng.uniform(200.0, 3000.0, (N, M))
    x = np.stack([s, rng.normal(10.0, 1.0, (N, M))], axis=-1)
    P = spd(rng, (N, M), 2, 2.0)
    mu = rng.dirichlet([1.0, 1.0], N)
    Pi, q = switching_matrix(0.01, 0.05), np.array([1e-4, 0.2])
    sen = sensor(world, 40)
    bias = rng.standard_normal((N, 5)) * SIG_B
    inflate = rng.random(N) < 0.5
    upd = rng.random(N) < 0.8
    X0, dX0, *_ = table.evaluate(road, s[:, 0] + 3.0)
    z = measure(X0, dX0 * 10.0, sen.X, sen.R, sen.V, bias) + rng.standard_normal((N, 3)) * [6.0, 2e-3, 2.0]
    q_gap = np.where(rng.random(N) < 0.5, rng.uniform(1e-4, 0.02, N), 0.0)
    motion = MotionModel(Pi, q, q_gap) if coasting else MotionModel(Pi, q)
    map_var = rng.uniform(0.0, 25.0, table.offset.size)
    noise = NoiseModel(R_MEAS, SIG_B**2, map_var) if map_error else NoiseModel(R_MEAS, SIG_B**2)
    tracks = RoadTracks(x, P, mu)
    pred = RoadPrediction(np.zeros((N, M)), np.zeros((N, M, 3)), np.zeros((N, M, 3, 2)), np.zeros((N, M, 3, 3)),
                          np.zeros((N, M, 3, 5)))
    combined = RoadCombined(np.zeros((N, 2)), np.zeros((N, 2, 2)), np.zeros((N, 13)))
    return tracks, motion, road, table.kernel_arrays, sen, bias, inflate, noise, pred, z, upd, combined


@pytest.mark.parametrize("coasting, map_error", [(False, False), (True, True)])
def test_road_predict_and_update_in_chunks_are_the_serial_steps(world, coasting, map_error):
    tracks, motion, road, roads, sen, bias, inflate, noise, pred, z, upd, combined = road_inputs(
        world, coasting, map_error)

    def cycle(predict, update):
        t, p, c = copies(tracks), copies(pred), copies(combined)
        predict(t, p)
        after_predict = copies(t) + copies(p)
        update(t, p, c)
        return after_predict, t + p + c

    ref = cycle(lambda t, p: steps.road_predict(t, motion, 1.5, road, roads, sen, bias, inflate, noise, p),
                lambda t, p, c: steps.road_update(t, p, z, upd, road, roads, c))
    for n in CHUNKS:
        for predict, update in (
                (lambda t, p, n=n: threaded_steps._road_predict_chunks(t, motion, 1.5, road, roads, sen, bias,
                                                                       inflate, noise, p, n),
                 lambda t, p, c, n=n: threaded_steps._road_update_chunks(t, p, z, upd, road, roads, c, n)),
                (lambda t, p, n=n: threaded_steps.road_predict(t, motion, 1.5, road, roads, sen, bias, inflate,
                                                               noise, p, n),
                 lambda t, p, c, n=n: threaded_steps.road_update(t, p, z, upd, road, roads, c, n))):
            got = cycle(predict, update)
            same(got[0], ref[0])
            same(got[1], ref[1])
    assert np.isfinite(ref[1][0]).all() and (ref[1][5] != 0.0).any()  # the steps did compute


def test_static_predict_and_update_in_chunks_are_the_serial_steps(world):
    """test_kernels.test_static_predict_and_update_equal_ground_measure_update's inputs (seed 2,
    30 tracks), with a random bias per track (the bias-corrected static tracks' case)."""
    rng = np.random.default_rng(2)
    frame = world.frame
    N = 30
    xs = rng.uniform(-6000.0, 6000.0, (N, 2))
    Ps = spd(rng, (N,), 2, 5.0)
    sen = sensor(world, 100)
    inflate = rng.random(N) < 0.5
    upd = rng.random(N) < 0.8
    Xt, _ = frame.ground(xs + 4.0)
    z = measure(Xt, np.zeros_like(Xt), sen.X, sen.R, sen.V, np.zeros(5)) + rng.standard_normal((N, 3)) * [6.0, 2e-3,
                                                                                                            2.0]
    bias = rng.standard_normal((N, 5)) * SIG_B
    noise = NoiseModel(R_MEAS, SIG_B**2)
    pred0 = StaticPrediction(np.zeros((N, 3)), np.zeros((N, 3, 2)), np.zeros((N, 3, 3)), np.zeros((N, 3, 5)))

    def cycle(predict, update):
        x, P, p = xs.copy(), Ps.copy(), copies(pred0)
        predict(x, p)
        update(x, P, p)
        return (x, P) + tuple(p)

    ref = cycle(lambda x, p: steps.static_predict(x, frame.kernel_arrays, sen, bias, inflate, noise, p),
                lambda x, P, p: steps.static_update(x, P, p, z, upd))
    for n in CHUNKS:
        for predict, update in (
                (lambda x, p, n=n: threaded_steps._static_predict_chunks(x, frame.kernel_arrays, sen, bias, inflate,
                                                                         noise, p, n),
                 lambda x, P, p, n=n: threaded_steps._static_update_chunks(x, P, p, z, upd, n)),
                (lambda x, p, n=n: threaded_steps.static_predict(x, frame.kernel_arrays, sen, bias, inflate, noise,
                                                                 p, n),
                 lambda x, P, p, n=n: threaded_steps.static_update(x, P, p, z, upd, n))):
            same(cycle(predict, update), ref)
    assert not np.array_equal(ref[0], xs)  # the update did move the tracks


def bias_inputs(world, map_error):
    """test_kernels.test_bias_step_equals_compound_update's inputs (seed 3, 12 problems, one
    without fiducials, one with a report 500 m off in range), with each road fiducial's map
    variance optional (test_map_error's 4, 0, 25 m^2): xb, Pb, fiducials, sensor, b_true."""
    rng = np.random.default_rng(3)
    frame, table = world.frame, road_table(world)
    N, Ts, Tm = 12, 5, 3
    sen = sensor(world, 200)
    xb = rng.standard_normal((N, 5)) * SIG_B
    Pb = spd(rng, (N,), 5, 1.0) * np.outer(SIG_B, SIG_B) / 5.0
    xs = rng.uniform(-5000.0, 5000.0, (N, Ts, 2))
    Ps = spd(rng, (N, Ts), 2, 3.0)
    surveyed = rng.random((N, Ts)) < 0.5
    X_sv, _, J_sv = frame.ground(xs + rng.standard_normal(xs.shape), jacobian=True)
    P_survey = np.eye(2) * 0.25
    row_m = np.concatenate(table.evaluate(np.arange(Tm), rng.uniform(300.0, 3000.0, (N, Tm))), axis=-1)
    Pss = rng.uniform(1.0, 20.0, (N, Tm))
    use = rng.random((N, Ts + Tm)) < 0.7
    use[0] = False
    Xf_s, _, _ = frame.ground(xs, jacobian=True)
    Xf = np.concatenate([np.where(surveyed[..., None], X_sv, Xf_s), row_m[..., 0:3]], axis=1)
    z = measure(Xf, np.zeros_like(Xf), sen.X, sen.R, sen.V, np.zeros(5)) + rng.standard_normal((N, Ts + Tm, 3)) * [
        6.0, 2e-3, 2.0]
    z[3, int(np.flatnonzero(use[3])[0]), 0] += 500.0
    b_true = rng.standard_normal((N, 5)) * SIG_B
    extra = {"road_map_var": np.tile([4.0, 0.0, 25.0], (N, 1))} if map_error else {}
    fid = FiducialBatch(xs, Ps, surveyed, X_sv, J_sv, P_survey, row_m, Pss, z, use, **extra)
    return xb, Pb, fid, sen, b_true


@pytest.mark.parametrize("map_error", [False, True])
@pytest.mark.parametrize("gate", [np.inf, -2.0 * np.log(1e-9)], ids=["no gate", "gate"])
def test_bias_step_in_chunks_is_the_serial_step(world, map_error, gate):
    """On ``bias_inputs``; the gate (chi-square 2 dof at 1 - 1e-9) leaves the outlier out."""
    xb, Pb, fid, sen, b_true = bias_inputs(world, map_error)
    frame, N = world.frame, xb.shape[0]

    def run(step):
        x, P = xb.copy(), Pb.copy()
        out = BiasOutputs(np.zeros(N), np.zeros(N, np.int64), np.zeros(N))
        step(x, P, out)
        return (x, P) + tuple(out)

    ref = run(lambda x, P, out: steps.bias_step(x, P, fid, frame.kernel_arrays, sen, R_MEAS[:2, :2], b_true, out,
                                                gate))
    for n in CHUNKS:
        same(run(lambda x, P, out, n=n: threaded_steps._bias_step_chunks(x, P, fid, frame.kernel_arrays, sen,
                                                                         R_MEAS[:2, :2], b_true, out, gate, n)), ref)
        same(run(lambda x, P, out, n=n: threaded_steps.bias_step(x, P, fid, frame.kernel_arrays, sen, R_MEAS[:2, :2],
                                                                 b_true, out, gate, n)), ref)
    assert np.isnan(ref[2][0]) and (ref[3][1:] > 0).all()  # problem 0 has no fiducial, the others some


def test_step_chunks_splits_only_what_is_worth_a_thread():
    """One chunk per numba thread, none smaller than the step's MIN_ITEMS_PER_CHUNK (the
    expected counts follow from that rule and numba's thread count)."""
    threads = numba.get_num_threads()
    for step, least in threaded_steps.MIN_ITEMS_PER_CHUNK.items():
        assert threaded_steps.step_chunks(0, step) == 1
        assert threaded_steps.step_chunks(2 * least - 1, step) == 1
        assert threaded_steps.step_chunks(2 * least, step) == min(2, threads)
        assert threaded_steps.step_chunks(1000 * least, step) == threads


def test_oracle_run_on_threads_is_the_one_thread_run(monkeypatch):
    """The paper modes, 4 runs: on one numba thread (every step serial), on two with every step
    split (no chunk size floor) and in 3 chunks each; every result array the same bits."""
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    threads = numba.get_num_threads()

    def run(n_threads, chunks=None):
        with monkeypatch.context() as m:
            m.setattr(threaded_steps, "MIN_ITEMS_PER_CHUNK", dict.fromkeys(threaded_steps.MIN_ITEMS_PER_CHUNK, 1))
            if chunks is not None:
                m.setattr(threaded_steps, "step_chunks", lambda n, step: max(1, min(int(n), chunks)))
            numba.set_num_threads(n_threads)
            try:
                return result_arrays(api.run(scn, api.PAPER_MODES, runs=4, seed=1).est)
            finally:
                numba.set_num_threads(threads)

    one = run(1)
    for other in (run(threads), run(1, chunks=3)):
        assert one.keys() == other.keys() and len(one) > 10
        differ = [k for k in one if not np.array_equal(one[k], other[k], equal_nan=True)]
        assert not differ, differ
    assert np.isfinite(one["est.bias_est"]).all()


def test_parallel_steps_are_cached_on_disk(monkeypatch):
    """Each parallel step's compiled code loads from numba's cache (one compiled in every process
    would cost seconds at each start; see tests/tracking/test_parallel.py): after a one-run oracle
    run with every step split in two chunks."""
    monkeypatch.setattr(threaded_steps, "step_chunks", lambda n, step: max(1, min(int(n), 2)))
    api.run(api.load_scenario(api.DEFAULT_SCENARIO), api.PAPER_MODES, runs=1, seed=1)
    kernels = (threaded_steps._road_predict_chunks, threaded_steps._road_update_chunks,
               threaded_steps._static_predict_chunks, threaded_steps._static_update_chunks,
               threaded_steps._bias_step_chunks)
    for kernel in kernels:
        assert kernel.overloads, f"{kernel.__name__}: not called by the run"
        for sig in kernel.overloads:
            assert kernel._cache.load_overload(sig, kernel.targetctx) is not None, \
                f"{kernel.__name__}{sig}: not in numba's cache"
