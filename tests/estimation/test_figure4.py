"""Figure 4 of the paper from the simulated EDS1-like scenario (issue 2's bands).

Expected values: the paper's Sec. 5 / Figure 4 (no bias ~2 m, bias comp ~8 m = 4x, surveyed
~2 m, non-surveyed ~5 m = 2.5x, tracks: no significant gain), as bands on ratios to the same
run's no_bias figure. 30 runs, seed 1 (deterministic). Since the road trackers' IMM describes the
scripted motion (filters.target_filter.road_motion_design, 2026-12-24) every band is met, each
beyond the Monte-Carlo noise (the paired intervals lie inside the band: band_check "resolved in");
before, bias_comp (2.40-2.46 x no_bias) and tracks (0.82 x bias_comp) missed theirs inside the
noise, with an underconfident target filter and a no_bias figure of 2.5 m.
"""
import numpy as np
import pytest

from core import api

pytestmark = pytest.mark.slow

RUNS = 30


@pytest.fixture(scope="module")
def fig4():
    res, _ = api.reproduce(runs=RUNS, seed=1)
    return res


@pytest.fixture(params=["target-3", "all_movers"])
def target(request):
    return request.param


def htle(res, mode, target):
    return res.mean_rms_htle(mode, target)


def test_no_bias_about_2_m(fig4, target):
    v = htle(fig4, "no_bias", target)
    assert np.isfinite(v) and 1.5 <= v <= 3.5


def test_surveyed_removes_the_bias(fig4, target):
    assert htle(fig4, "surveyed", target) / htle(fig4, "no_bias", target) <= 1.25


def test_order_surveyed_non_surveyed_bias_comp(fig4, target):
    s, n, c = (htle(fig4, m, target) for m in ("surveyed", "non_surveyed", "bias_comp"))
    assert s < n < c


def test_non_surveyed_band(fig4, target):
    r = htle(fig4, "non_surveyed", target) / htle(fig4, "no_bias", target)
    assert 1.5 <= r <= 3.5


def test_bias_comp_band(fig4, target):
    r = htle(fig4, "bias_comp", target) / htle(fig4, "no_bias", target)
    assert 2.5 <= r <= 6.0


def test_tracks_no_real_gain(fig4):
    for target in ("target-3", "all_movers"):
        assert htle(fig4, "tracks", target) / htle(fig4, "bias_comp", target) >= 0.85


def test_surveyed_bias_filter_nees_consistent(fig4):
    """Run-averaged NEES of the bias EKF (5 states) against its two-sided 95% chi-square band.

    For a consistent filter the run average of NEES is chi2(5 R) / R; about 95% of the dwells
    should fall inside the band (the dwells are correlated in time, so we ask for 85%), and the
    time average should sit near the chi-square mean of 5.
    """
    nees, (lo, hi) = fig4.bias_nees("surveyed")
    assert not np.isnan(nees).any()
    inside = np.mean((nees >= lo) & (nees <= hi))
    assert inside >= 0.85, (inside, lo, hi)
    assert 4.0 <= nees.mean() <= 6.5


def test_no_nan_anywhere_in_the_window(fig4):
    m = (fig4.times_s >= fig4.scenario.time.start_s)
    est = fig4.est
    for name in ("track_en", "track_ven", "track_P_en", "bias_est", "bias_sigma", "bias_P"):
        a = getattr(est, name)[m]
        assert np.isfinite(a).all(), name
    assert est.track_valid[m].all()
    assert np.isfinite(fig4.htle[m]).all()


def test_bias_corrected_static_tracks_drift_with_the_bias(fig4):
    """The design choice the README explains: static-mover tracks corrected by the bias they
    anchor (tracker.static_fiducial_tracks = "bias_corrected", the paper's Fig. 3 literally)
    drift with it, and non-surveyed bias estimation then does worse than no estimation at all
    (measured 10.6 m against bias_comp's 6.0 m, 30 runs); uncorrected they give 5.1 m."""
    from core.scenario import with_overrides

    scn = with_overrides(fig4.scenario, **{"tracker.static_fiducial_tracks": "bias_corrected"})
    fb = api.run(scn, ["non_surveyed"], runs=RUNS, seed=1)
    assert fb.mean_rms_htle("non_surveyed") > htle(fig4, "bias_comp", "all_movers")
    assert fb.mean_rms_htle("non_surveyed") > 1.5 * htle(fig4, "non_surveyed", "all_movers")


@pytest.fixture(scope="module")
def fig4_table(fig4):
    return {t: api.figure4_table(fig4, t).set_index("mode") for t in ("target-3", "all_movers")}


def test_figure4_table_carries_paired_intervals_and_band_checks(fig4, fig4_table, target):
    """Every figure and ratio with its 95 % interval over the runs; a band check the interval
    decides agrees with the figure's own in_band."""
    t = fig4_table[target]
    for mode in api.PAPER_MODES:
        row = t.loc[mode]
        assert row["ours_m"] == pytest.approx(htle(fig4, mode, target))
        assert row["ours_lo_m"] < row["ours_m"] < row["ours_hi_m"]
        assert row["ours_over_no_bias_lo"] <= row["ours_over_no_bias"] <= row["ours_over_no_bias_hi"]
        assert row["ours_over_bias_comp_lo"] <= row["ours_over_bias_comp"] <= row["ours_over_bias_comp_hi"]
        assert row["band_check"] in ("resolved in", "resolved out", "unresolved")
        if row["band_check"] != "unresolved":
            assert row["in_band"] == (row["band_check"] == "resolved in")
    assert t.loc["no_bias", "ours_over_no_bias_lo"] == t.loc["no_bias", "ours_over_no_bias_hi"] == 1.0


def test_every_band_is_met_beyond_the_noise_at_30_runs(fig4_table, target):
    """docs 'Figure 4': every mode's band is met, and its paired interval lies inside it
    (measured, 30 runs, seed 1: bias_comp 2.82-3.41 x no_bias for all movers, tracks
    1.18 x bias_comp; 2.78-3.35 and 1.20 with the road IMM's entry rate 5.6e-11)."""
    t = fig4_table[target]
    for mode in api.PAPER_MODES:
        assert t.loc[mode, "band_check"] == "resolved in", mode


def test_the_rankings_the_docs_state(fig4):
    """docs 'Figure 4': at 30 runs, seed 1, surveyed < non_surveyed and bias_comp < tracks are
    resolved for target-3 and all movers, non_surveyed < bias_comp for all movers only (target-3:
    -0.84 m [-1.62, +0.03], unresolved; -0.87 m [-1.64, +0.00] with the entry rate 5.6e-11). With
    honest mover covariances the decoupled tracks-only filter trusts its fiducial movers more and
    does worse than no estimation (the paper: 'no real gain')."""
    for target in ("target-3", "all_movers"):
        assert fig4.rank_modes("surveyed", "non_surveyed", target).verdict == "surveyed < non_surveyed"
        assert fig4.rank_modes("bias_comp", "tracks", target).verdict == "bias_comp < tracks"
    assert fig4.rank_modes("non_surveyed", "bias_comp", "all_movers").verdict == "non_surveyed < bias_comp"
    assert fig4.rank_modes("non_surveyed", "bias_comp", "target-3").verdict == "unresolved"


def test_the_coupled_rows_beside_the_paper(fig4):
    """reproduce carries the coupled estimator's rows (api.COUPLED_MODES): measured, 30 runs, seed 1,
    all movers: non_surveyed@coupled 2.86 m against 5.02 m decoupled, tracks@coupled 4.08 against
    7.14 m, both resolved; surveyed@coupled 2.17 against 2.21 m, better for all movers (-0.04 m
    [-0.07, -0.01]) and for target-3 (-0.04 m [-0.07, -0.01]), resolved, since the coupled
    estimator re-processes a recognised ramp from its onset (coupled.CoupledEstimator._reprocess;
    without: 2.18 m, level for all movers, -0.03 m [-0.06, +0.00]; with the road IMM's entry rate
    at 5.6e-11: 2.25 against 2.26 m, level for both; before the coupled lost gate took the smaller
    distance over the IMM models, 2.33 m, resolved worse: a mover's first report at a speed change
    updated nothing)."""
    assert set(api.COUPLED_MODES) <= set(fig4.mode_names)
    for target in ("target-3", "all_movers"):
        for m in ("non_surveyed", "tracks"):
            assert fig4.rank_modes(f"{m}@coupled", m, target).verdict == f"{m}@coupled < {m}"
    for target in ("target-3", "all_movers"):
        assert fig4.rank_modes("surveyed@coupled", "surveyed", target).verdict == "surveyed@coupled < surveyed"
