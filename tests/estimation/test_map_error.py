"""The road-map error end to end: an exact map changes nothing, the kernels add the map's
lateral share to R and to the road fiducials' innovation covariance, every association passes
the sigma, and on the paper scenario tracks-only estimation gains less over bias_comp as the
map error grows.

Where the expected numbers come from:
- WORLD_SHA256: the paper files' world (truth positions, velocities, ECEF, LLA, the sensors'
  positions and the dwell times) hashed with the code of commit ab17215, before the map error
  existed (``git archive ab17215``, then the hash below on that tree);
- the kernel references: NumPy compositions of public functions (``measurement.measure``,
  ``RoadTable.evaluate`` / ``lateral``, ``GroundFrame.ground``, ``bias_filter.compound_update``)
  with the map's share written out as sigma^2 h h', h = dz/dd R_s dX/dn; tolerance 1e-9
  relative as in tests/kernels/test_kernels.py (the same arithmetic in another order);
- the Figure 4 figures: measured (docs, "Figure 4 with road-map errors").
"""
import hashlib

import numpy as np
import pytest

import estimation_digest as ed
from core import api
from core.estimation.parameters import road_table
from core.filters.bias_filter import compound_update
from core.filters.target_filter import switching_matrix
from core.kernels import steps as kernels
from core.kernels.bundles import (
    BiasOutputs,
    FiducialBatch,
    MotionModel,
    NoiseModel,
    RoadPrediction,
    RoadTracks,
    SensorState,
)
from core.models.map_error import map_error_variances
from core.models.measurement import measure, wrap_innovation
from core.scenario import with_overrides
from core.simulation import build_world

R_MEAS = np.diag([6.0**2, 2e-3**2, 2.0**2])
SIG_B = np.array([2.5, 2.5, 2.5, 6.0, 2e-3])
WORLD_SHA256 = "570cf566b8641236c72c7f254e93a2813d599dc50b37c3fc10fb5e0afd7abe05"
"""The paper file's world before the map error existed (commit ab17215), as the processor and
packages that wrote tests/data/estimation_digest.json compute it (the last bits of the geodesy
are the build's: tests/estimation_digest.py); the digest's ``world:`` cases hold the same world,
checked within the digest's tolerance on any other processor."""


def all_targets(scn, **keys):
    """The scenario with the same map-error keys on every target (file units)."""
    return with_overrides(scn, **{f"targets[{i}].{k}": v for i in range(len(scn.targets)) for k, v in keys.items()})


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def world(paper):
    return api.prepare(paper)


def world_hash(w) -> str:
    h = hashlib.sha256()
    for name in ed.WORLD_ARRAYS:
        h.update(np.ascontiguousarray(getattr(w, name)).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("file", ["paper_eds1.toml", "paper_eds1_clutter.toml"])
def test_an_exact_map_leaves_the_world_bit_identical(file):
    """sigma 0 (the shipped files), whatever the correlation length and seed: the world of
    before the map error, bit for bit, and no offset."""
    scn = api.load_scenario(api.DEFAULT_SCENARIO.parent / file)
    hashes = set()
    for s in (scn, all_targets(scn, map_error_correlation_m=123.0, map_error_seed=9)):
        w = build_world(s)
        hashes.add(world_hash(w))
        assert w.truth_map_offset_m.shape == w.truth_en_m.shape[:2] and not w.truth_map_offset_m.any()
    assert len(hashes) == 1  # the map-error keys change nothing with sigma 0
    data, reduced = ed.load()
    if data["environment"] == ed.environment():  # other packages round differently
        if data["processor"] == ed.processor():  # to the bit only where the digest was written
            assert hashes == {WORLD_SHA256}
        got = {name: np.ascontiguousarray(getattr(w, name)) for name in ed.WORLD_ARRAYS}
        bad = ed.compare(got, data["cases"][f"world:{file}"], reduced[f"world:{file}"])
        assert not bad, "; ".join(bad)
    assert not map_error_variances(scn).any()


def test_map_error_is_per_world_and_per_road(paper):
    """Part of the world: the same world from the same keys; a target's offsets depend on its
    own keys only (its generator is seeded by its map_error_seed and index)."""
    a = build_world(all_targets(paper, map_error_sigma_m=5.0))
    b = build_world(all_targets(paper, map_error_sigma_m=5.0))
    np.testing.assert_array_equal(a.truth_en_m, b.truth_en_m)
    c = build_world(with_overrides(all_targets(paper, map_error_sigma_m=5.0), **{"targets[1].map_error_seed": 4}))
    mi = a.mover_index
    np.testing.assert_array_equal(a.truth_map_offset_m[:, mi[[0, 2]]], c.truth_map_offset_m[:, mi[[0, 2]]])
    assert not np.array_equal(a.truth_map_offset_m[:, mi[1]], c.truth_map_offset_m[:, mi[1]])
    scn_one = with_overrides(paper, **{"targets[2].map_error_sigma_m": 3.0})
    one = build_world(scn_one)
    assert not one.truth_map_offset_m[:, mi[:2]].any() and one.truth_map_offset_m[:, mi[2]].std() > 1.0
    np.testing.assert_array_equal(one.truth_en_m[:, : mi[2]], build_world(paper).truth_en_m[:, : mi[2]])
    np.testing.assert_array_equal(map_error_variances(scn_one), [0.0, 0.0, 9.0])


def _road_inputs(world, rng, N=40):
    table = road_table(world)
    road = rng.integers(0, table.offset.size, N)
    s = rng.uniform(200.0, 3000.0, (N, 2))
    x = np.stack([s, rng.normal(10.0, 1.0, (N, 2))], axis=-1)
    A = rng.standard_normal((N, 2, 2, 2))
    P = (A @ np.swapaxes(A, -1, -2) + 2 * np.eye(2)) * 2.0
    mu = rng.dirichlet([1.0, 1.0], N)
    k = 40
    sensor = SensorState(world.sensor_ecef[k], world.sensor_R_enu_ecef[k], world.sensor_vel_ecef[k])
    bias = rng.standard_normal((N, 5)) * SIG_B
    inflate = rng.random(N) < 0.5
    return table, road, RoadTracks(x, P, mu), sensor, bias, inflate


def _predict(table, road, tracks, sensor, bias, inflate, noise):
    N, M = tracks.mu.shape
    pred = RoadPrediction(np.empty((N, M)), np.empty((N, M, 3)), np.empty((N, M, 3, 2)), np.empty((N, M, 3, 3)),
                          np.empty((N, M, 3, 5)))
    t = RoadTracks(tracks.x.copy(), tracks.P.copy(), tracks.mu.copy())
    kernels.road_predict(t, MotionModel(switching_matrix(0.01, 0.05), np.array([1e-4, 0.2])), 1.5, road,
                         table.kernel_arrays, sensor, bias, inflate, noise, pred)
    return t, pred


def test_road_predict_adds_the_map_share_to_R(world):
    """R of every road prediction = R without the map error + sigma_road^2 h h', h = dz/dd R_s
    dX/dn at the predicted arc length (NumPy: measure's Jacobian, the table's dX/dn), in
    bias_comp lanes (inflated R) and others alike; a road with sigma 0 gets nothing, and an
    all-zero map_var is bit-identical to the NoiseModel without one (the exact-map arithmetic)."""
    rng = np.random.default_rng(7)
    table, road, tracks, sensor, bias, inflate = _road_inputs(world, rng)
    map_var = np.array([4.0, 0.0, 25.0])
    base_t, base = _predict(table, road, tracks, sensor, bias, inflate, NoiseModel(R_MEAS, SIG_B**2))
    _, zero = _predict(table, road, tracks, sensor, bias, inflate, NoiseModel(R_MEAS, SIG_B**2, np.zeros(3)))
    for a, b in zip(base, zero, strict=True):
        assert np.array_equal(a, b)
    t, pred = _predict(table, road, tracks, sensor, bias, inflate, NoiseModel(R_MEAS, SIG_B**2, map_var))
    assert np.array_equal(t.x, base_t.x) and np.array_equal(pred.zp, base.zp) and np.array_equal(pred.H, base.H)
    s_hat = t.x[..., 0]
    X, dX, *_ = table.evaluate(road[:, None], s_hat)
    _, dd, _, _ = measure(X, dX * t.x[..., 1, None], sensor.X, sensor.R, sensor.V, bias[:, None, :], jacobian=True)
    h = np.einsum("...ij,...j->...i", dd, table.lateral(road[:, None], s_hat) @ sensor.R.T)
    share = map_var[road][:, None, None, None] * h[..., :, None] * h[..., None, :]
    np.testing.assert_allclose(pred.R - base.R, share, rtol=1e-9, atol=1e-18)
    assert np.array_equal(pred.R[road == 1], base.R[road == 1])
    assert (np.diagonal(share[road != 1], axis1=-2, axis2=-1)[..., :2] > 0).all()
    # the share is what a lateral shift of the road does to the prediction, to first order
    d_m = 0.05
    Xn, _ = world.frame.ground(table.evaluate(road[:, None], s_hat)[3] + d_m * np.stack(
        [-table.evaluate(road[:, None], s_hat)[4][..., 1], table.evaluate(road[:, None], s_hat)[4][..., 0]], -1))
    z1 = measure(Xn, dX * t.x[..., 1, None], sensor.X, sensor.R, sensor.V, bias[:, None, :])
    z0 = measure(X, dX * t.x[..., 1, None], sensor.X, sensor.R, sensor.V, bias[:, None, :])
    dz = wrap_innovation(z1, z0)[..., :2] / d_m
    np.testing.assert_allclose(dz, h[..., :2], rtol=2e-3, atol=1e-9)


def test_bias_step_adds_the_map_share_to_the_road_fiducials(world):
    """The compound update with road_map_var == bias_filter.compound_update with each road
    fiducial's block Sf + v h h', h = dz/dd[:2] R_s J n (J at the fiducial's point, n the unit
    left normal of its road there); static fiducials unchanged; an empty road_map_var is the
    exact map."""
    rng = np.random.default_rng(3)
    frame, table = world.frame, road_table(world)
    N, Ts, Tm = 12, 5, 3
    k = 200
    Xs, Rs, Vs = world.sensor_ecef[k], world.sensor_R_enu_ecef[k], world.sensor_vel_ecef[k]
    xb = rng.standard_normal((N, 5)) * SIG_B
    A = rng.standard_normal((N, 5, 5))
    Pb = (A @ np.swapaxes(A, -1, -2) + 5 * np.eye(5)) * np.outer(SIG_B, SIG_B) / 5.0
    xs = rng.uniform(-5000.0, 5000.0, (N, Ts, 2))
    B = rng.standard_normal((N, Ts, 2, 2))
    Ps = (B @ np.swapaxes(B, -1, -2) + 2 * np.eye(2)) * 3.0
    surveyed = rng.random((N, Ts)) < 0.5
    X_sv, _, J_sv = frame.ground(xs + rng.standard_normal(xs.shape), jacobian=True)
    P_survey = np.eye(2) * 0.25
    s_m = rng.uniform(300.0, 3000.0, (N, Tm))
    row_m = np.concatenate(table.evaluate(np.arange(Tm), s_m), axis=-1)
    Pss = rng.uniform(1.0, 20.0, (N, Tm))
    use = rng.random((N, Ts + Tm)) < 0.7
    Xf_s, _, Jf_s = frame.ground(xs, jacobian=True)
    Xf = np.concatenate([np.where(surveyed[..., None], X_sv, Xf_s), row_m[..., 0:3]], axis=1)
    z = measure(Xf, np.zeros_like(Xf), Xs, Rs, Vs, np.zeros(5)) + rng.standard_normal((N, Ts + Tm, 3)) * [6, 2e-3, 2]
    b_true = rng.standard_normal((N, 5)) * SIG_B
    v_map = np.tile([4.0, 0.0, 25.0], (N, 1))

    zp, dd, _, db = measure(Xf, np.zeros_like(Xf), Xs, Rs, Vs, xb[:, None, :], jacobian=True)
    J = np.where(surveyed[..., None, None], J_sv, Jf_s)
    Pf = np.where(surveyed[..., None, None], P_survey, Ps)
    Hg = dd[:, :Ts, :2, :] @ (Rs @ J)
    Sg = Hg @ Pf @ np.swapaxes(Hg, -1, -2) + R_MEAS[:2, :2]
    hm = (dd[:, Ts:, :2, :] @ (row_m[..., 3:6] @ Rs.T)[..., None])[..., 0]
    Sm = Pss[..., None, None] * hm[..., :, None] * hm[..., None, :] + R_MEAS[:2, :2]
    _, _, Jm = frame.ground(row_m[..., 9:11], jacobian=True)
    t = row_m[..., 11:13] / np.linalg.norm(row_m[..., 11:13], axis=-1, keepdims=True)
    dXn = np.einsum("...ij,...j->...i", Jm, np.stack([-t[..., 1], t[..., 0]], -1))
    hn = np.einsum("...ij,...j->...i", dd[:, Ts:, :2, :], dXn @ Rs.T)
    Sm_map = Sm + v_map[..., None, None] * hn[..., :, None] * hn[..., None, :]
    y = wrap_innovation(z[..., :2].copy(), zp[..., :2])

    def kernel(**extra):
        xk, Pk = xb.copy(), Pb.copy()
        out = BiasOutputs(np.empty(N), np.empty(N, np.int64), np.empty(N))
        kernels.bias_step(xk, Pk, FiducialBatch(xs, Ps, surveyed, X_sv, J_sv, P_survey, row_m, Pss, z, use, **extra),
                          frame.kernel_arrays, SensorState(Xs, Rs, Vs), R_MEAS[:2, :2], b_true, out, np.inf)
        return xk, Pk, out.nis

    for extra, S_road in (({}, Sm), ({"road_map_var": v_map}, Sm_map)):
        x_ref, P_ref, nis_ref, _ = compound_update(xb, Pb, y, db[..., :2, :], np.concatenate([Sg, S_road], 1), use)
        xk, Pk, nis = kernel(**extra)
        ok = use.any(axis=1)
        np.testing.assert_allclose(xk / SIG_B, x_ref / SIG_B, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Pk / np.outer(SIG_B, SIG_B), P_ref / np.outer(SIG_B, SIG_B), rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(nis[ok], nis_ref[ok], rtol=1e-7)
    assert not np.allclose(kernel(road_map_var=v_map)[1], kernel()[1])  # the share matters
    for a, b in zip(kernel(road_map_var=np.zeros((N, Tm))), kernel(), strict=True):
        assert np.array_equal(a, b)  # zero variances: the exact map's arithmetic


def _spy(monkeypatch):
    """Record the map variances road_predict and bias_step receive (the tracker calls
    road_predict from its compiled slot pass, ``pool._predict_active``, or with ``tracker.FUSED`` from
    its fused dwell, ``dwell.predict_gate_associate``: their noise argument)."""
    from core.tracking import pool, tracker

    seen = {"road": [], "fid": []}
    road_predict, bias_step, predict_active = kernels.road_predict, kernels.bias_step, pool._predict_active
    predict_gate_associate = tracker.predict_gate_associate

    def rp(*args):
        seen["road"].append(np.array(args[8].map_var))
        return road_predict(*args)

    def pa(*args):  # (..., noise, n_chunks)
        seen["road"].append(np.array(args[-2].map_var))
        return predict_active(*args)

    def bs(xb, Pb, fiducials, *args):
        seen["fid"].append((np.array(fiducials.road_map_var), fiducials.use.copy(), fiducials.road_row.shape[1]))
        return bias_step(xb, Pb, fiducials, *args)

    def pga(*args):  # the tracker's fused dwell: (leaves, static_slots, road_slots, biases, models, ...)
        seen["road"].append(np.array(args[4].map_var))
        return predict_gate_associate(*args)

    monkeypatch.setattr(kernels, "road_predict", rp)
    monkeypatch.setattr(pool, "_predict_active", pa)
    monkeypatch.setattr(tracker, "predict_gate_associate", pga)
    monkeypatch.setattr(kernels, "bias_step", bs)
    return seen


@pytest.mark.parametrize("association", ["oracle", "gnn", "consider"])
def test_every_association_passes_each_roads_variance(paper, monkeypatch, association):
    """Each road's sigma^2 reaches road_predict (oracle, gnn through pool.predict_slots, the
    consider filter) and, for the estimating modes, the road fiducials of bias_step (the
    oracle's road slots are its movers; the tracker's its slots, by each slot's road)."""
    scn = with_overrides(paper, **{"targets[0].map_error_sigma_m": 2.0, "targets[2].map_error_sigma_m": 5.0})
    want = np.array([4.0, 0.0, 25.0])
    seen = _spy(monkeypatch)
    if association == "consider":
        modes = ("consider",)
    else:
        scn = with_overrides(scn, **{"tracker.association": association})
        modes = ("bias_comp", "tracks")
    scn = with_overrides(scn, **{"time.end_s": 500.0})  # 4 minutes of tracking are enough
    api.run(scn, modes, runs=1, seed=2)
    assert seen["road"] and all(np.array_equal(v, want) for v in seen["road"])
    if association == "consider":
        return
    used = [(v, u, tm) for v, u, tm in seen["fid"] if u[:, -tm:].any()]
    assert used  # road fiducials were used
    for v, u, tm in used:
        assert v.shape == u[:, -tm:].shape
        assert set(np.unique(v[u[:, -tm:]])) <= {0.0, 4.0, 25.0}  # each road's own variance
        if association == "oracle":
            np.testing.assert_array_equal(v, np.broadcast_to(want, v.shape))
    assert any((v[u[:, -tm:]] > 0).any() for v, u, tm in used)  # fiducials on the roads with a map error


@pytest.mark.slow
def test_tracks_against_bias_comp_as_the_map_error_grows(paper):
    """Figure 4 (all movers, 30 runs, seed 1), map error 0, 2 and 5 m on every road. Since the
    road IMM describes the scripted motion (2026-12-24) the decoupled tracks-only filter does
    worse than no estimation at every map error, resolved: tracks over bias_comp 1.18 -> 1.16 ->
    1.12, the paired loss 1.07 -> 1.05 -> 0.98 m; no_bias takes the map's error (1.97 -> 3.09 ->
    6.00 m); measured with the IMM's entry rate 1.6e-9 (filters.target_filter.INFLOW_SHARE 0.3;
    at 5.6e-11: 1.20 -> 1.18 -> 1.13). (Before, with an underconfident mover filter, tracks
    gained 0.82 -> 0.89.)"""
    ratio, loss, no_bias = [], [], []
    for sigma in (0.0, 2.0, 5.0):
        res = api.run(all_targets(paper, map_error_sigma_m=sigma), ("no_bias", "bias_comp", "tracks"), runs=30, seed=1)
        ratio.append(res.mean_rms_htle("tracks") / res.mean_rms_htle("bias_comp"))
        r = res.rank_modes("tracks", "bias_comp")
        loss.append(r.difference_m)
        no_bias.append(res.mean_rms_htle("no_bias"))
        assert r.verdict == "tracks > bias_comp", sigma
    assert ratio[0] > ratio[1] > ratio[2] > 1.0, ratio
    assert ratio[0] == pytest.approx(1.176, abs=0.01) and ratio[2] == pytest.approx(1.118, abs=0.01)
    assert loss[2] < loss[0], loss
    assert no_bias[0] < no_bias[1] < no_bias[2] and no_bias[2] > 2 * no_bias[0], no_bias
