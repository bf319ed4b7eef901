"""GOSPA and OSPA against values worked out by hand from their definitions (docstrings of
core.evaluation.metrics.gospa / ospa; c the cut-off, p = 2)."""
import numpy as np
import pytest

from core.evaluation.metrics import gospa, ospa


def test_gospa_one_pair_is_its_distance():
    # a 3-4-5 triangle, well inside the cut-off: d = (5^2)^(1/2) = 5
    g = gospa([[0, 0]], [[3, 4]], c_m=10.0)
    assert g == {"gospa_m": pytest.approx(5.0), "localisation_m": pytest.approx(5.0), "missed": 0, "false": 0}


def test_gospa_false_track_costs_c_squared_over_two():
    # pair at 1 m, plus a false estimate: d^2 = 1 + 10^2 / 2 = 51
    g = gospa([[0, 0], [100, 0]], [[0, 1]], c_m=10.0)
    assert g["gospa_m"] == pytest.approx(np.sqrt(51.0))
    assert (g["missed"], g["false"]) == (0, 1)


def test_gospa_pair_beyond_the_cutoff_is_a_miss_and_a_false_track():
    # 20 m apart with c = 10: d^2 = 10^2 / 2 + 10^2 / 2 = 100
    g = gospa([[0, 0]], [[20, 0]], c_m=10.0)
    assert g["gospa_m"] == pytest.approx(10.0)
    assert (g["missed"], g["false"], g["localisation_m"]) == (1, 1, 0.0)


def test_gospa_empty_sets():
    assert gospa(np.zeros((0, 2)), np.zeros((0, 2)), c_m=10.0)["gospa_m"] == 0.0
    # three missed truths: d^2 = 3 * 100 / 2 = 150
    g = gospa(np.zeros((0, 2)), [[0, 0], [1, 1], [2, 2]], c_m=10.0)
    assert g["gospa_m"] == pytest.approx(np.sqrt(150.0)) and g["missed"] == 3


def test_gospa_picks_the_best_assignment():
    # crossing labels: estimates (0,0),(10,0) and truths (9,0),(1,0): the best pairs are
    # (0,0)-(1,0) and (10,0)-(9,0), 1 m each: d^2 = 2; a greedy row-order pairing would give 9^2 * 2
    g = gospa([[0, 0], [10, 0]], [[9, 0], [1, 0]], c_m=50.0)
    assert g["gospa_m"] == pytest.approx(np.sqrt(2.0))


def test_ospa_values():
    # m = 1, n = 2: ((3-4-5 pair: 25) + 10^2 * (2 - 1)) / 2 = 62.5
    assert ospa([[0, 0]], [[3, 4], [50, 0]], c_m=10.0) == pytest.approx(np.sqrt(62.5))
    assert ospa(np.zeros((0, 2)), np.zeros((0, 2)), c_m=10.0) == 0.0
    assert ospa(np.zeros((0, 2)), [[1, 1]], c_m=10.0) == 10.0
    # a pair beyond the cut-off counts c: ((10^2) / 1)^(1/2) = 10
    assert ospa([[0, 0]], [[30, 0]], c_m=10.0) == pytest.approx(10.0)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="c_m"):
        gospa([[0, 0]], [[0, 0]], c_m=0.0)
    with pytest.raises(ValueError, match="p = 0.5"):
        ospa([[0, 0]], [[0, 0]], c_m=1.0, p=0.5)


def test_gospa_batch_equals_the_one_step_function():
    from core.evaluation.metrics import gospa_batch

    rng = np.random.default_rng(5)
    B, N, M = 300, 6, 5
    est = rng.uniform(0, 100, size=(B, N, 2))
    tru = rng.uniform(0, 100, size=(B, M, 2))
    est_ok = rng.random((B, N)) < 0.7
    tru_ok = rng.random((B, M)) < 0.8
    got = gospa_batch(est, est_ok, tru, tru_ok, c_m=30.0)  # both paths: matchings and assignments
    near = (np.linalg.norm(est[:, :, None] - tru[:, None], axis=-1) < 30.0) & est_ok[:, :, None] & tru_ok[:, None]
    matching = (near.sum(2) <= 1).all(1) & (near.sum(1) <= 1).all(1)
    assert 0 < matching.sum() < B
    for b in range(B):
        ref = gospa(est[b][est_ok[b]], tru[b][tru_ok[b]], c_m=30.0)
        assert got["gospa_m"][b] == pytest.approx(ref["gospa_m"], rel=1e-12)
        assert got["missed"][b] == ref["missed"] and got["false"][b] == ref["false"]


def test_ospa_from_the_gospa_batch_equals_its_definition():
    """The batch's OSPA (derived from GOSPA's assignment and set sizes) against OSPA's own
    definition: scipy's optimal assignment of the cut-off distances min(d, c)^p, plus c^p per
    unpaired element of the larger set, over its size (Schuhmacher, Vo, Vo 2008)."""
    from scipy.optimize import linear_sum_assignment

    from core.evaluation.metrics import gospa_batch

    rng = np.random.default_rng(11)
    B, N, M, c = 300, 6, 5, 30.0
    est = rng.uniform(0, 100, size=(B, N, 2))
    tru = rng.uniform(0, 100, size=(B, M, 2))
    est_ok = rng.random((B, N)) < 0.6
    tru_ok = rng.random((B, M)) < 0.7
    est_ok[0], tru_ok[0] = False, False  # both empty: 0
    est_ok[1] = False  # no estimates: c
    got = gospa_batch(est, est_ok, tru, tru_ok, c_m=c)["ospa_m"]
    for b in range(B):
        x, y = est[b][est_ok[b]], tru[b][tru_ok[b]]
        n = max(len(x), len(y))
        if n == 0:
            ref = 0.0
        else:
            cost = np.minimum(np.linalg.norm(x[:, None] - y[None], axis=-1), c) ** 2
            i, j = linear_sum_assignment(cost) if min(len(x), len(y)) else ([], [])
            ref = np.sqrt((cost[i, j].sum() + c**2 * abs(len(x) - len(y))) / n)
        assert got[b] == pytest.approx(ref, rel=1e-12, abs=1e-12)
        assert got[b] == pytest.approx(ospa(x, y, c_m=c), rel=1e-12, abs=1e-12)
    assert got[0] == 0.0 and got[1] == pytest.approx(c)


def test_track_purity_hand_worked():
    from core.evaluation.metrics import track_purity

    # 4 dwells, 3 report slots. Track 0 gets target 2, 2, 2 and a false report: purity 3/4.
    # Track 1 gets target 0, 1, 0: purity 2/3. Overall (3 + 2) / (4 + 3) = 5/7.
    label = np.array([[2, 0, -1], [2, 1, -1], [2, 0, -1], [-1, -1, 5]])
    track = np.array([[0, 1, -1], [0, 1, -1], [0, 1, -1], [0, -1, -1]])
    out = track_purity(label, track)
    np.testing.assert_allclose(out["purity"], [0.75, 2 / 3])
    assert out["overall"] == pytest.approx(5 / 7)
    # batched (two runs), and a track without reports is NaN
    b = track_purity(np.stack([label, label], axis=1), np.stack([track, np.where(track == 1, -1, track)], axis=1),
                     n_tracks=2)
    assert b["purity"].shape == (2, 2) and np.isnan(b["purity"][1, 1])
    assert b["overall"][1] == pytest.approx(3 / 4)


def test_identity_switches_hand_worked():
    from core.evaluation.metrics import identity_switches

    # target 0: tracks 4, 4, -, 7, 7, 4 -> switches at dwell 3 (4 -> 7) and 5 (7 -> 4): 2
    # target 1: tracks -, 2, 2, 2, -, 2 -> none
    a = np.array([[4, -1], [4, 2], [-1, 2], [7, 2], [7, -1], [4, 2]])
    assert identity_switches(a).tolist() == [2, 0]


def test_track_to_truth_assignment():
    from core.evaluation.metrics import assign_tracks_to_truth

    # truths at (0,0) and (100,0); tracks at (98,1), (2,0), (500,500): truth 0 -> track 1,
    # truth 1 -> track 0, the far track to nobody; a truth with no track within c -> -1
    est = np.array([[[98, 1], [2, 0], [500, 500]]], float)
    tru = np.array([[[0, 0], [100, 0], [-300, 0]]], float)
    out = assign_tracks_to_truth(est, np.ones((1, 3), bool), tru, np.ones((1, 3), bool), c_m=50.0)
    assert out.tolist() == [[1, 0, -1]]
