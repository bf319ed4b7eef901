"""NEES bands and in-band shares (core/evaluation/consistency.py) against scipy's chi-square and
constructed series; the track NEES the estimation records, on the paper scenario."""
import numpy as np
import pytest
from scipy.stats import chi2, norm

from core import api
from core.evaluation.consistency import (
    averaged_band,
    consistency_shares,
    nees_figures,
    per_target_shares,
    share_in_band,
    track_nees_frame,
)


def test_averaged_band_is_the_chi_square_of_the_sum_over_n():
    lo, hi = averaged_band(2, np.array([1, 20, 0]))
    assert lo[0] == pytest.approx(chi2.ppf(0.025, 2)) and hi[0] == pytest.approx(chi2.ppf(0.975, 2))
    assert lo[1] == pytest.approx(chi2.ppf(0.025, 40) / 20) and hi[1] == pytest.approx(chi2.ppf(0.975, 40) / 20)
    assert np.isnan(lo[2]) and np.isnan(hi[2])


def test_share_in_band_counts_only_defined_masked_steps():
    mean = np.array([1.0, 5.0, np.nan, 2.0, 0.1])
    lo, hi = np.full(5, 0.5), np.full(5, 2.0)
    mask = np.array([True, True, True, True, False])
    assert share_in_band(mean, lo, hi, mask) == pytest.approx(2 / 3)  # 1.0 and 2.0 in, 5.0 out; NaN, masked left out
    assert np.isnan(share_in_band(mean, lo, hi, np.zeros(5, bool)))


def test_a_consistent_estimator_is_in_band_about_95_percent_of_the_time():
    """NEES drawn from chi2(2), 30 samples per step: the averaged value lies in the band at
    95% of the steps (binomial: 2000 steps, 3 sigma is +-1.5%)."""
    rng = np.random.default_rng(3)
    nees = rng.chisquare(2, (2000, 30))
    lo, hi = averaged_band(2, np.full(2000, 30))
    assert share_in_band(nees.mean(axis=1), lo, hi, np.ones(2000, bool)) == pytest.approx(0.95, abs=0.015)


@pytest.fixture(scope="module")
def paper():
    return api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("no_bias", "surveyed", "non_surveyed"), runs=10, seed=1)


def test_track_nees_on_the_paper_scenario(paper):
    """Measured (10 runs, seed 1), and the reason each figure is what it is: without biases the
    road tracks' NEES has its median at its dof (position 0.89 of it, (s, s_dot) 0.78: the
    IMM describes the motion, filters.target_filter.road_motion_design); the surveyed bias EKF
    keeps it near (1.2-1.3); the non-surveyed one is overconfident (15: its bias posterior claims
    the absolute bias the static-mover tracks cannot give). The means are ruled by the speed
    changes, where the filter responds late: above the 99.9 % bound at 6-11 % of the dwells."""
    f = nees_figures(paper)
    assert 0.75 < f["no_bias"]["movers (s)"]["median_over_dof"] < 1.33
    assert 0.75 < f["no_bias"]["movers (s, s_dot)"]["median_over_dof"] < 1.33
    assert 0.75 < f["surveyed"]["movers (s)"]["median_over_dof"] < 1.5
    assert f["non_surveyed"]["movers (s)"]["median_over_dof"] > 3.0
    assert f["no_bias"]["movers (s)"]["above_999"] <= 0.10
    fr = track_nees_frame(paper)  # the file's frame (track_nees.csv) holds the same series
    assert {"movers", "static_movers"} <= set(fr.targets) and {"s", "s, s_dot", "e, n"} <= set(fr.state)
    shares = consistency_shares(paper)
    assert shares["no_bias"]["track_position_nees_in_band"] > 0.8
    assert shares["surveyed"]["bias_nees_in_band"] > 0.8
    assert shares["non_surveyed"]["bias_nees_in_band"] < 0.2  # the decoupled non-surveyed filter is overconfident
    assert np.isnan(shares["no_bias"]["bias_nees_in_band"])


@pytest.mark.parametrize("association", ["gnn", "mht"])
def test_the_tracker_records_track_nees_for_its_assigned_tracks(association):
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"tracker.association": association})
    res = api.run(scn, ("no_bias",), runs=2, seed=1)
    n = res.est.track_nees
    assert np.isfinite(n[res.est.track_valid]).mean() > 0.95  # assigned tracks on their target's road
    assert np.isnan(n[~res.est.track_valid]).all()
    # the median of the single NEES (chi2, 1 dof: 0.455); measured 0.39 for both (2 runs, seed 1)
    assert 0.3 < np.nanmedian(res.est.track_nees_position[:, 0][:, :, res.world.mover_index]) < 0.6


def test_correlated_targets_are_in_band_per_target_not_pooled():
    """Five targets per run whose errors share a common part (as tracks sharing one bias error):
    each NEES is still exactly chi2(2) (an honest covariance), but the targets of a run correlate.
    Per target over 30 runs the average lies in its band at 95 % of the steps (binomial, 2000 steps
    x 5 targets: 3 sigma is +-0.7 %); the pooled average over runs and targets against the band of
    150 independent samples falls short: with unit-variance axes correlated at rho across the n
    targets, cov(x_i^2, x_j^2) = 2 rho^2, so the pooled mean's variance is 1 + (n - 1) rho^2 = 2.44
    times what the band assumes, and (normal approximation of chi2(300)) it lies in the band with
    probability 2 Phi(1.96 / sqrt(2.44)) - 1 = 0.79 (measured 0.81, seed 11)."""
    rng = np.random.default_rng(11)
    steps, runs, targets, rho = 2000, 30, 5, 0.6
    common = rng.standard_normal((steps, runs, 1, 2))
    own = rng.standard_normal((steps, runs, targets, 2))
    err = np.sqrt(rho) * common + np.sqrt(1 - rho) * own  # unit variance per axis, correlation rho across targets
    nees = (err ** 2).sum(axis=-1)  # chi2(2) per target, correlated across targets
    mask = np.ones(steps, bool)
    assert per_target_shares(nees, 2, mask)["in_band"] == pytest.approx(0.95, abs=0.007)
    pooled = nees.reshape(steps, -1).mean(axis=1)
    lo, hi = averaged_band(2, np.full(steps, runs * targets))
    expected = 2 * norm.cdf(1.96 / np.sqrt(1 + (targets - 1) * rho ** 2)) - 1
    assert share_in_band(pooled, lo, hi, mask) == pytest.approx(expected, abs=0.03)


def test_per_target_shares_count_above_and_below():
    """An overconfident target (NEES 4x its dof) is above its 99.9 % bound at every step, a
    consistent one almost never; an underconfident one (a quarter) below its band."""
    rng = np.random.default_rng(5)
    nees = rng.chisquare(2, (500, 40, 3)) * np.array([1.0, 4.0, 0.25])
    f = per_target_shares(nees, 2, np.ones(500, bool))
    assert f["above_999"] == pytest.approx(1 / 3, abs=0.01)
    assert f["below"] == pytest.approx(1 / 3, abs=0.01)
    assert f["in_band"] == pytest.approx(0.95 / 3, abs=0.02)
