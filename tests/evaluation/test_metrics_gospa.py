"""The compiled GOSPA batch (core.evaluation.metrics.gospa_batch, its kernel gospa_pairs) against
the NumPy implementation it replaced (``gospa_batch_reference``, kept here as the reference):
the same bits on random problems of both kinds (near pairs that form a matching, and ones that
need the assignment), at several cut-offs and orders p (bit for bit at p = 1 and 2, where NumPy's
``**`` takes its fast paths x and x * x; to a few units in the last place otherwise, libm's pow
against NumPy's)."""
import numpy as np
import pytest

from core.evaluation.metrics import gospa_batch
from core.tracking.assignment import assign_batch


def gospa_batch_reference(est_en, est_ok, truth_en, truth_ok, c_m, p=2.0, chunk=512):
    """The NumPy gospa_batch as it was before the compiled kernel (git history of
    core/evaluation/metrics.py): distance matrices a chunk of problems at a time, every near
    pair of the matchings, assign_batch for the rest."""
    est_en = np.asarray(est_en, float)
    truth_en = np.asarray(truth_en, float)
    B = est_en.shape[0]
    loc = np.zeros(B)
    n_close = np.zeros(B, np.int64)
    for b0 in range(0, B, chunk):
        sl = slice(b0, min(b0 + chunk, B))
        eo, to = est_ok[sl], truth_ok[sl]
        d = np.linalg.norm(est_en[sl, :, None, :2] - truth_en[sl, None, :, :2], axis=-1)
        near = eo[:, :, None] & to[:, None, :] & (d < c_m)
        matching = (near.sum(axis=2) <= 1).all(axis=1) & (near.sum(axis=1) <= 1).all(axis=1)
        bb, ii, jj = np.nonzero(near & matching[:, None, None])
        nb = sl.stop - sl.start
        loc[sl] += np.bincount(bb, weights=d[bb, ii, jj] ** p, minlength=nb)
        n_close[sl] += np.bincount(bb, minlength=nb)
        hard = np.flatnonzero(~matching)
        if hard.size:
            dh = np.where(eo[hard][:, :, None] & to[hard][:, None, :], d[hard], c_m)
            col = assign_batch(np.minimum(dh, c_m) ** p, eo[hard], to[hard])
            hb, hi = np.nonzero(col >= 0)
            dp = dh[hb, hi, col[hb, hi]]
            close = dp < c_m
            np.add.at(loc, b0 + hard[hb[close]], dp[close] ** p)
            np.add.at(n_close, b0 + hard[hb[close]], 1)
    n_est, n_truth = est_ok.sum(axis=1), truth_ok.sum(axis=1)
    missed = n_truth - n_close
    false = n_est - n_close
    total = loc + c_m**p / 2.0 * (missed + false)
    n_max = np.maximum(n_est, n_truth)
    ospa_p = (total + c_m**p / 2.0 * np.abs(n_est - n_truth)) / np.maximum(n_max, 1)
    return {"gospa_m": total ** (1.0 / p), "localisation_m": loc ** (1.0 / p), "missed": missed, "false": false,
            "ospa_m": np.where(n_max > 0, ospa_p, 0.0) ** (1.0 / p)}


def _problems(seed, B, N, M, spread_m):
    """Random problems: estimates scattered around the truths (some near two, some far), NaN
    positions in some entries that do not take part, a few empty sets."""
    rng = np.random.default_rng(seed)
    tru = rng.uniform(0, spread_m, size=(B, M, 2))
    near = tru[np.arange(B)[:, None], rng.integers(0, M, size=(B, N))] if M else rng.uniform(0, spread_m, (B, N, 2))
    est = near + rng.normal(0, 15.0, size=(B, N, 2))
    est[rng.random((B, N)) < 0.2] = rng.uniform(0, spread_m, size=2)
    est_ok = rng.random((B, N)) < 0.7
    tru_ok = rng.random((B, M)) < 0.8
    est[~est_ok & (rng.random((B, N)) < 0.3)] = np.nan
    est_ok[:3], tru_ok[3:5] = False, False
    return est, est_ok, tru, tru_ok


@pytest.mark.parametrize("p", [1.0, 1.5, 2.0, 3.0])
@pytest.mark.parametrize("c_m", [10.0, 30.0, 50.0])
@pytest.mark.parametrize("shape", [(400, 6, 5), (200, 1, 4), (200, 9, 3), (50, 0, 3), (50, 4, 0)])
def test_compiled_gospa_equals_the_numpy_reference(shape, c_m, p):
    B, N, M = shape
    est, est_ok, tru, tru_ok = _problems(B * 7 + N + M, B, N, M, spread_m=200.0)
    got = gospa_batch(est, est_ok, tru, tru_ok, c_m=c_m, p=p)
    ref = gospa_batch_reference(est, est_ok, tru, tru_ok, c_m=c_m, p=p, chunk=64)
    assert got.keys() == ref.keys()
    for name in ref:
        assert got[name].dtype == ref[name].dtype, name
        if p in (1.0, 2.0):
            assert np.array_equal(got[name], ref[name]), name
        else:
            assert np.allclose(got[name], ref[name], rtol=1e-13, atol=0.0), name
        assert not np.isnan(got[name]).any(), name
    if N and M and c_m == 30.0:  # both kinds of problem are exercised
        d = np.linalg.norm(est[:, :, None] - tru[:, None], axis=-1)
        near = (d < c_m) & est_ok[:, :, None] & tru_ok[:, None]
        matching = (near.sum(2) <= 1).all(1) & (near.sum(1) <= 1).all(1)
        assert 0 < matching.sum() < B or N == 1


def test_compiled_gospa_on_broadcast_truth_and_extra_columns():
    """The tracker's call: one truth set broadcast over the problems, estimates with more
    columns than (e, n) (only the first two count)."""
    est, est_ok, tru, tru_ok = _problems(3, 300, 8, 3, spread_m=150.0)
    est3 = np.concatenate([est, np.ones(est.shape[:2] + (1,))], axis=2)
    tru_b = np.broadcast_to(tru[0], tru.shape)
    got = gospa_batch(est3, est_ok, tru_b, np.ones(tru_ok.shape, bool), c_m=50.0)
    ref = gospa_batch_reference(est3, est_ok, tru_b, np.ones(tru_ok.shape, bool), c_m=50.0)
    for name in ref:
        assert np.array_equal(got[name], ref[name]), name


def test_nan_distance_in_an_assignment_is_an_error_in_both():
    """A NaN position that takes part in a problem needing the assignment: both refuse it
    (assign_batch rejects NaN costs); where the near pairs form a matching it is no pair."""
    est = np.array([[[0.0, 0.0], [1.0, 0.0], [np.nan, 0.0]]])
    tru = np.array([[[0.5, 0.0]]])
    ok, tok = np.ones((1, 3), bool), np.ones((1, 1), bool)
    with pytest.raises(ValueError, match="NaN"):
        gospa_batch(est, ok, tru, tok, c_m=10.0)
    with pytest.raises(ValueError, match="NaN"):
        gospa_batch_reference(est, ok, tru, tok, c_m=10.0)
    ok[0, 1] = False
    got, ref = gospa_batch(est, ok, tru, tok, c_m=10.0), gospa_batch_reference(est, ok, tru, tok, c_m=10.0)
    assert got["gospa_m"][0] == ref["gospa_m"][0] == pytest.approx(np.sqrt(0.25 + 50.0))  # one pair, one false
