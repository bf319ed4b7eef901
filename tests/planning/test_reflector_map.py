"""The reflector map (core/planning): its cells against the project's full bound (pcrlb on the
scenario with the reflector actually added), the interpolation against the map computed at every
cell, the greedy choice, the mode mapping and the refusals."""
from __future__ import annotations

import importlib

import numpy as np
import pytest

from core import api
from core.evaluation import pcrlb as pc
from core.evaluation.metrics import time_average
from core.evaluation.observability import bias_directions, weakest_sigma_ratio
from core.planning.reflector_map import barycentric_matrix, chebyshev_points
from core.simulation import simulate


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


def full_bound(scn, mode="surveyed", seed=1, target="all_movers"):
    """The project's bound (pcrlb, one run of ``seed``) time-averaged over the window as Results.mean_pcrlb."""
    w = api.prepare(scn)
    b = pc.pcrlb(w, simulate(w, scn, 1, np.random.default_rng(seed)), scn, [mode])
    curve = b.htle_reported_m[:, 0] if target == "all_movers" else b.htle_m[:, 0, w.target_names.index(target)]
    return float(time_average(curve, w.dwell_t_s, scn.time.start_s, scn.time.end_s))


def test_barycentric_interpolation_is_exact_for_polynomials_and_at_the_nodes():
    nodes = chebyshev_points(-3.0, 5.0, 6)
    assert nodes[0] == pytest.approx(-3.0) and nodes[-1] == pytest.approx(5.0)
    x = np.linspace(-3.0, 5.0, 37)
    M = barycentric_matrix(nodes, x)
    f = lambda t: 0.3 * t**5 - t**3 + 2.0 * t - 7.0  # noqa: E731 -- degree 5 = nodes - 1
    np.testing.assert_allclose(M @ f(nodes), f(x), rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(barycentric_matrix(nodes, nodes), np.eye(6), atol=1e-15)


def test_weakest_sigma_ratio_is_bias_directions_least_observable_one():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(3, 5, 5))
    P = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(5)
    sigma = np.array([2.5, 2.5, 2.5, 6.0, 2e-3])
    P = P * np.outer(sigma, sigma)
    want = [bias_directions(p, sigma, np.array([1e5, 2e4, -9e3]))[0].sigma_ratio for p in P]
    np.testing.assert_allclose(weakest_sigma_ratio(P, sigma), want, rtol=1e-12)


@pytest.mark.parametrize("mode, target", [("surveyed", None), ("tracks@coupled", "target-2")])
def test_cells_and_baseline_equal_the_full_bound_of_the_scenario_with_the_reflector_added(paper, mode, target):
    m = api.reflector_map(paper, mode, target, cells=2, exact=True)
    base_mode = "tracks" if mode.startswith("tracks") else "surveyed"
    assert m.baseline_rms_htle_m == pytest.approx(full_bound(paper, base_mode, target=target or "all_movers"),
                                                  rel=1e-9)
    for i, j in ((0, 0), (1, 0), (0, 1)):
        planned = api.with_reflectors(paper, [(m.east_km[j], m.north_km[i])], mode)
        # the reflector's noise draw shifts the others' (one more target): the truth and the
        # detections (Pd = 1) are the same, so only the rounding differs
        assert m.rms_htle_m[i, j] == pytest.approx(full_bound(planned, target=target or "all_movers"), rel=1e-6)
    assert (m.rms_htle_m < m.baseline_rms_htle_m).all()
    assert np.all((0 < m.weakest_bias_sigma) & (m.weakest_bias_sigma <= 1.0))


def test_the_interpolated_map_is_within_a_tenth_of_a_percent_of_the_map_computed_at_every_cell(paper):
    exact = api.reflector_map(paper, "tracks", cells=8, exact=True)
    fast = api.reflector_map(paper, "tracks", cells=8)
    assert exact.nodes == 0 and fast.nodes == api.PLAN_NODES
    np.testing.assert_allclose(fast.rms_htle_m, exact.rms_htle_m, rtol=1e-3)
    np.testing.assert_allclose(fast.weakest_bias_sigma, exact.weakest_bias_sigma, rtol=1e-3)
    assert fast.baseline_rms_htle_m == exact.baseline_rms_htle_m
    assert "Lower bound (posterior CRLB" in fast.statement and "survey sigma 0.5 m" in fast.statement
    assert "\n" not in fast.statement


def test_greedy_choice_places_each_reflector_at_its_maps_best_cell(paper):
    maps = []
    got = api.choose_reflectors(paper, "tracks", k=2, cells=6, maps=maps, with_baseline=True)
    assert [c.order for c in got] == [0, 1, 2] and len(maps) == 3
    assert got[0].bound_rms_htle_m == maps[0].baseline_rms_htle_m
    for c, m, after in zip(got[1:], maps[:-1], maps[1:], strict=True):
        assert (c.east_km, c.north_km, c.predicted_rms_htle_m) == m.best()
        assert c.bound_rms_htle_m == after.baseline_rms_htle_m
    planned = api.with_reflectors(paper, [(c.east_km, c.north_km) for c in got[1:]], "tracks")
    # tracks: the reflectors are the only fiducials, first in the list
    assert planned.fiducials.static_movers_used == 2
    assert [s.name for s in planned.static_movers[:2]] == ["reflector-1", "reflector-2"] == [c.name for c in got[1:]]
    assert got[2].bound_rms_htle_m == pytest.approx(full_bound(planned), rel=1e-6)
    assert got[2].bound_rms_htle_m < got[1].bound_rms_htle_m < got[0].bound_rms_htle_m
    surveyed = api.with_reflectors(paper, [(1.0, 1.0)], "surveyed@coupled")
    assert surveyed.fiducials.static_movers_used == 6 and surveyed.static_movers[5].name == "reflector-1"


@pytest.mark.parametrize("mode, words", [
    ("no_bias", "mode = 'no_bias': the reflector map cannot answer it (the biases are known"),
    ("non_surveyed", "mode = 'non_surveyed': the reflector map cannot answer it (it uses no surveyed fiducial)"),
    ("non_surveyed+tracks", "it uses no surveyed fiducial"),
    ("ignore", "it estimates no bias"),
])
def test_modes_the_map_cannot_answer_are_refused_naming_the_allowed_ones(paper, mode, words):
    with pytest.raises(ValueError) as err:
        api.reflector_map(paper, mode, cells=2)
    assert words in str(err.value) and "allowed: surveyed, surveyed@coupled" in str(err.value)


def test_bad_target_cells_and_counts_are_refused_in_one_line(paper):
    with pytest.raises(ValueError, match=r"target = 'static-1': not a moving target .* allowed: target-1, target-2"):
        api.reflector_map(paper, "surveyed", "static-1", cells=2)
    with pytest.raises(ValueError, match=r"cells = 1: must be an integer in \[2, 200\]"):
        api.reflector_map(paper, "surveyed", cells=1)
    with pytest.raises(ValueError, match=r"k = 21: must be an integer in \[0, 20\]"):
        api.choose_reflectors(paper, "surveyed", k=21)
    with pytest.raises(ValueError, match=r"runs = -1"):
        api.choose_reflectors(paper, "surveyed", k=1, runs=-1)


def test_positions_in_chunks_give_the_same_map(paper, monkeypatch):
    rm = importlib.import_module("core.planning.reflector_map")  # the module (the package exports the function)

    whole = api.reflector_map(paper, "tracks", cells=3, exact=True)
    monkeypatch.setattr(rm, "MAX_COLUMNS", 4)  # 9 cells and the baseline in chunks of 4, 4, 2
    chunked = api.reflector_map(paper, "tracks", cells=3, exact=True)
    np.testing.assert_array_equal(chunked.rms_htle_m, whole.rms_htle_m)
    np.testing.assert_array_equal(chunked.weakest_bias_sigma, whole.weakest_bias_sigma)
    assert chunked.baseline_rms_htle_m == whole.baseline_rms_htle_m


def test_a_bound_beyond_the_state_limit_is_refused(paper, monkeypatch):
    rm = importlib.import_module("core.planning.reflector_map")  # the module (the package exports the function)

    monkeypatch.setattr(rm, "PLAN_MAX_STATES", 27)  # the paper's surveyed map has 10 + 2 x 6 + 2 x 3 = 28
    with pytest.raises(ValueError, match=r"the map's bound would have 28 states .* at most 27"):
        api.reflector_map(paper, "surveyed", cells=2)
    assert api.reflector_map(paper, "tracks", cells=2).nodes == 0  # 10 + 2 + 6 = 18


def test_every_offered_mode_is_answered():
    """api.PLAN_MODES, the modes the page offers, are each planned ("surveyed" or "tracks" as
    plan_kind's rule says: a surveyed fiducial set, or tracks alone)."""
    from core.planning import plan_kind

    assert {m: plan_kind(m) for m in api.PLAN_MODES} == {
        "surveyed": "surveyed", "surveyed@coupled": "surveyed", "tracks": "tracks", "tracks@coupled": "tracks"}
