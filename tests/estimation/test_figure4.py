"""Figure 4 of the paper from the simulated EDS1-like scenario (issue 2's bands).

Expected values: the paper's Sec. 5 / Figure 4 (no bias ~2 m, bias comp ~8 m = 4x, surveyed
~2 m, non-surveyed ~5 m = 2.5x, tracks: no significant gain), as bands on ratios to the same
run's no_bias figure. 30 runs, seed 1 (deterministic). Two bands are missed by the faithful
implementation; they are kept as strict xfails so that a change that meets them shows up.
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


@pytest.mark.xfail(strict=True, reason=(
    "measured 2.40-2.46 with 30 runs (band 2.5-6): road-constrained tracks keep movers on their "
    "roads, which removes the cross-road part of the bias effect; see README 'Figure 4'"))
def test_bias_comp_band(fig4, target):
    r = htle(fig4, "bias_comp", target) / htle(fig4, "no_bias", target)
    assert 2.5 <= r <= 6.0


@pytest.mark.xfail(strict=True, reason=(
    "measured 0.82 for target-3 and all movers (band >= 0.85): the cross-road residuals of road-constrained mover "
    "tracks carry bias information, so 3 movers already help a little; see README 'Figure 4'"))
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
