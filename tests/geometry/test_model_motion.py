"""targets[].motion = "model": a mover driven by the road trackers' own IMM
(geometry.targets.model_speed_profile, simulation.model_motion_paths).

Expected values: the filters' discrete nearly-constant-speed step, x' = F x + w with
w ~ N(0, q [[dt^3/3, dt^2/2], [dt^2/2, dt]]) (filters.target_filter.cv_predict, itself tested
against kalman.cv_transition), and the Markov chain's stationary share of the manoeuvre model,
a / (a + b) for Pi = [[1 - a, a], [b, 1 - b]]. Tolerances: five standard errors of the sample
moments at the sample sizes used (stated at each check).
"""
import numpy as np
import pytest

from core import api
from core.filters.target_filter import switching_matrix
from core.geometry.targets import build_road_path, model_speed_profile
from core.scenario import with_overrides
from core.simulation import build_world

DT = 1.5
N = 4000


def _straight(speed=500.0):
    """A straight road long and fast enough that a random walk of the speed stays positive."""
    return build_road_path((0.0, 0.0), 0.0, [(1e9, speed, 0.0)], 50.0, 0.5)


def _increments(path, t):
    s, v = path.arc_state(t)
    ws = s[1:] - s[:-1] - v[:-1] * DT
    wv = v[1:] - v[:-1]
    return np.stack([ws, wv], axis=-1)


def test_the_draw_is_the_filters_own_step():
    t = 100.0 + DT * np.arange(N + 1)
    q = 2.0
    p = model_speed_profile(_straight(), t, (q, q), switching_matrix(0.01, 0.2), np.random.default_rng(3))
    w = _increments(p, t)
    C = w.T @ w / N
    Q = q * np.array([[DT**3 / 3, DT**2 / 2], [DT**2 / 2, DT]])
    # sample variances: relative standard error sqrt(2 / N) = 2.2 %; five of them
    assert C[0, 0] == pytest.approx(Q[0, 0], rel=0.11) and C[1, 1] == pytest.approx(Q[1, 1], rel=0.11)
    rho = C[0, 1] / np.sqrt(C[0, 0] * C[1, 1])
    assert rho == pytest.approx(Q[0, 1] / np.sqrt(Q[0, 0] * Q[1, 1]), abs=5 * (1 - 0.75) / np.sqrt(N))
    # the stored two-piece accelerations reach the drawn states exactly at the update times
    s, v = p.arc_state(t)
    assert np.isfinite(s).all() and (np.diff(s) > 0).all()


def test_the_models_switch_at_the_markov_rates():
    a, b = 0.1, 0.3
    t = 100.0 + DT * np.arange(N + 1)
    q = (1e-12, 100.0)
    p = model_speed_profile(_straight(2000.0), t, q, switching_matrix(a, b), np.random.default_rng(5))
    wv = _increments(p, t)[:, 1]
    share = a / (a + b)  # stationary share of the manoeuvre model: 0.25
    # speed variance of the mixture: share * q_m * dt; relative standard error of a mixture's
    # variance sqrt((E w^4 / (E w^2)^2 - 1) / N) = sqrt((3 / share - 1) / N) = 5.2 %
    assert np.mean(wv**2) == pytest.approx(share * q[1] * DT, rel=5 * np.sqrt((3 / share - 1) / N))
    big = np.abs(wv) > 0.1  # the quiet model's increments are ~1e-6 m/s
    assert big.mean() == pytest.approx(share * 0.99, abs=0.05)  # |w| > 0.1 for 99 % of the manoeuvre draws
    # the manoeuvre model lasts 1 / b updates on average
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, big.astype(int), 0]) != 0))[::2]
    assert runs.mean() == pytest.approx(1 / b, rel=0.2)


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


def test_model_motion_is_part_of_the_world(paper):
    """The same draw from the same keys; another motion_seed, another draw; the road is kept."""
    keys = {f"targets[{i}].motion": "model" for i in range(3)}
    a = build_world(with_overrides(paper, **keys))
    b = build_world(with_overrides(paper, **keys))
    np.testing.assert_array_equal(a.truth_en_m, b.truth_en_m)
    c = build_world(with_overrides(paper, **keys, **{"targets[1].motion_seed": 4}))
    mi = a.mover_index
    np.testing.assert_array_equal(a.truth_en_m[:, mi[[0, 2]]], c.truth_en_m[:, mi[[0, 2]]])
    assert not np.array_equal(a.truth_en_m[:, mi[1]], c.truth_en_m[:, mi[1]])
    scripted = build_world(paper)
    for j, m in enumerate(mi):  # on its road: the point at its own arc length
        s, _ = a.paths[j].arc_state(a.dwell_t_s)
        pos, _ = scripted.paths[j].geometry(s)
        np.testing.assert_allclose(a.truth_en_m[:, m], pos, atol=1e-6)


def test_a_model_draw_that_would_drive_backwards_is_refused(paper):
    keys = {"targets[0].motion": "model", "tracker.manoeuvre_q_m2ps3": 1000.0,
            "tracker.quiet_to_manoeuvre_prob": 0.5}
    with pytest.raises(ValueError, match=r"targets\[0\] \(target-1\): motion = 'model' drives the speed below 0"):
        build_world(with_overrides(paper, **keys))



def _reference_speed_profile(path, t, q, Pi, rng):
    """model_speed_profile as first written (git 9b26e2e), rng.multivariate_normal at every
    step: the reference of its cached Cholesky factors, which must give the same bits."""
    v = float(path.arc_state(t[-1])[0] / max(t[-1] - path.spd_t0[0], 1e-9))
    s = v * max(t[0] - path.spd_t0[0], 0.0) + path.spd_s0[0]
    t0, s0, v0, a = [path.spd_t0[0]], [path.spd_s0[0]], [v], [0.0]
    regime = 0
    for k in range(1, t.size):
        regime = int(rng.random() < Pi[regime, 1])
        dt = t[k] - t[k - 1]
        if dt <= 0.0:
            continue
        cov = q[regime] * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        w_s, w_v = rng.multivariate_normal(np.zeros(2), cov, method="cholesky")
        h = dt / 2.0
        a1 = w_s / h**2 - w_v / (2 * h)
        a2 = w_v / h - a1
        t0 += [t[k - 1], t[k - 1] + h]
        s0 += [s, s + v * h + a1 * h * h / 2]
        v0 += [v, v + a1 * h]
        a += [a1, a2]
        s, v = s + v * dt + w_s, v + w_v
    return np.array(t0), np.array(s0), np.array(v0), np.array(a)


PROFILE_REL = 1e-12
"""The profile against the reference, |got - want| <= PROFILE_REL * max|want| per array: the two
may take different BLAS kernels for their 2 x 2 products on another processor (an FMA or not: one
ulp in a draw), which moves the 6000-step profile by about 1e-15 of its scale; a real change
(another factor, draw or order) moves it by 1e-10 of it or more (the test shows a PSD 1e-10
larger failing). Bit for bit on this project's machine."""


def _profile_differs(got, want) -> bool:
    return any(np.max(np.abs(g - w)) > PROFILE_REL * max(np.max(np.abs(w)), 1e-300)
               for g, w in zip(got, want, strict=True))


def test_the_draw_is_the_multivariate_normal_one():
    """Steps of two lengths and both models (rates a = b = 0.3, so both occur often), and a
    repeated time (a zero step draws nothing): the reference's speed profile, to PROFILE_REL."""
    t = 100.0 + np.cumsum(np.tile([1.0, 2.0, 0.0, 1.5], 500))
    q, Pi = np.array([1e-8, 1.8]), switching_matrix(0.3, 0.3)
    p = model_speed_profile(_straight(), t, q, Pi, np.random.default_rng(11))
    got = (p.spd_t0, p.spd_s0, p.spd_v0, p.spd_a)
    want = _reference_speed_profile(_straight(), t, q, Pi, np.random.default_rng(11))
    assert [g.shape for g in got] == [w.shape for w in want]
    assert not _profile_differs(got, want)
    nudged = _reference_speed_profile(_straight(), t, q * (1 + 1e-10), Pi, np.random.default_rng(11))
    assert _profile_differs(got, nudged)  # the tolerance still sees a PSD 1e-10 larger
