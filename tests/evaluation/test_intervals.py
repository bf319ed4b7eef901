"""The Monte-Carlo intervals (core/evaluation/intervals.py): the bootstrap over runs of the
time-averaged RMS HTLE, the paired ratios and differences of two modes, and the verdicts, on
constructed data whose answer is known."""
from types import SimpleNamespace

import numpy as np
import pytest

from core.evaluation import intervals as iv
from core.evaluation import tables
from core.evaluation.metrics import rms, time_average


def fake_result(htle, modes, times_s=None, window=None, seed=1):
    """What the bootstrap and the Figure 4 table read of a Results, from an HTLE array
    (K, L, R, T): every target a mover, the aggregate 'all_movers'."""
    K, L, R, T = htle.shape
    times_s = np.arange(K, dtype=float) if times_s is None else times_s
    window = (times_s[0], times_s[-1]) if window is None else window
    names = [f"target-{j + 1}" for j in range(T)]

    def mean_rms_htle(mode, target="all_movers"):  # as Results.mean_rms_htle
        li = modes.index(mode)
        if target == "all_movers":
            h = np.moveaxis(htle[:, li], 1, -1).reshape(K, -1)
            curve = rms(h, axis=-1)
        else:
            curve = rms(htle[:, li, :, names.index(target)], axis=1)
        return float(time_average(curve, times_s, *window))

    res = SimpleNamespace(htle=htle, mode_names=tuple(modes), runs=R, seed=seed, times_s=times_s,
                          window=lambda: window, reported_targets=(np.arange(T), "all_movers"),
                          world=SimpleNamespace(target_names=names), mean_rms_htle=mean_rms_htle)
    res.rms_htle_bootstrap = iv.bootstrap_rms_htle(res)
    return res


def one_dwell(values):
    """S, N (1, R, 1): one dwell, one target, run r's squared HTLE = values[r]."""
    v = np.asarray(values, float)
    return v.reshape(1, -1, 1), np.ones((1, v.size, 1))


def replicates(S, N, rng=None):
    """The Replicates of the time-averaged RMS of column 0 (float64 throughout)."""
    R = S.shape[1]
    w = iv.resample_weights(R, iv.RESAMPLES, rng or np.random.default_rng(0))
    exact = iv.time_averaged_rms(S, N, np.vstack([np.ones((1, R)), iv.jackknife_weights(R)]))[:, 0]
    return iv.Replicates(exact[0], iv.time_averaged_rms(S, N, w)[:, 0], exact[1:])


# -- the resampled figure is mean_rms_htle's

def test_all_weights_one_give_mean_rms_htle_with_and_without_missing_tracks():
    rng = np.random.default_rng(3)
    htle = rng.rayleigh(3.0, size=(60, 2, 7, 3))
    res = fake_result(htle, ["a", "b"], window=(10.0, 50.0))
    boot = res.rms_htle_bootstrap
    for mode in ("a", "b"):
        for tgt in boot.targets:
            assert float(boot.of(mode, tgt).point) == pytest.approx(res.mean_rms_htle(mode, tgt), rel=1e-12)
    holes = htle.copy()
    holes[rng.random(holes.shape) < 0.3] = np.nan  # runs differ in their tracks: the general path
    holes[:5, :, :, 0] = np.nan  # no run has a track of target-1 at the first dwells
    res = fake_result(holes, ["a", "b"])
    for mode in ("a", "b"):
        for tgt in res.rms_htle_bootstrap.targets:
            got = float(res.rms_htle_bootstrap.of(mode, tgt).point)
            assert got == pytest.approx(res.mean_rms_htle(mode, tgt), rel=1e-12)


def test_float32_products_and_blocks_change_nothing_that_matters(monkeypatch):
    rng = np.random.default_rng(4)
    S, N = rng.random((40, 9, 6)) * 30, np.ones((40, 9, 6))
    w = iv.resample_weights(9, 200, rng)
    ref = iv.time_averaged_rms(S, N, w)
    np.testing.assert_allclose(iv.time_averaged_rms(S, N, w, np.float32), ref, rtol=1e-5)
    monkeypatch.setattr(iv, "CHUNK_ELEMENTS", 1000)  # blocks of 5 dwells, one column
    np.testing.assert_allclose(iv.time_averaged_rms(S, N, w), ref, rtol=1e-12)


def test_resamples_are_reproducible_and_sum_to_the_runs():
    a = iv.resample_weights(12, 50, iv.bootstrap_rng(7))
    b = iv.resample_weights(12, 50, iv.bootstrap_rng(7))
    np.testing.assert_array_equal(a, b)
    assert (a.sum(axis=1) == 12).all()
    assert not np.array_equal(a, iv.resample_weights(12, 50, iv.bootstrap_rng(8)))
    assert iv.resample_weights(1, 50).shape == (0, 1)


# -- the interval

def test_identical_runs_give_a_zero_width_interval_at_the_value():
    run = np.random.default_rng(5).rayleigh(2.0, size=(80, 1, 1, 2))
    res = fake_result(np.repeat(run, 10, axis=2), ["a"])
    for tgt in res.rms_htle_bootstrap.targets:
        lo, hi = res.rms_htle_bootstrap.interval("a", tgt)
        v = res.mean_rms_htle("a", tgt)
        assert lo == pytest.approx(v, rel=1e-6) and hi == pytest.approx(v, rel=1e-6)


def test_a_two_point_distribution_gives_the_binomial_interval():
    """Half the runs have HTLE 0, half 2 m (one dwell): the figure is 2 sqrt(p), p the share of
    2 m runs, whose resamples are Binomial(R, 1/2) / R: 95 % of them within 0.5 +- 1.96 / (2 sqrt R)."""
    R = 100
    S, N = one_dwell([0.0, 4.0] * (R // 2))
    rep = replicates(S, N)
    assert float(rep.point) == pytest.approx(np.sqrt(2.0))
    half = 1.96 * 0.5 / np.sqrt(R)
    lo, hi = rep.interval()
    assert lo == pytest.approx(2 * np.sqrt(0.5 - half), abs=0.04)
    assert hi == pytest.approx(2 * np.sqrt(0.5 + half), abs=0.04)
    plo, phi = iv.percentile_interval(rep.samples)
    assert plo == pytest.approx(2 * np.sqrt(0.5 - half), abs=0.04) and phi == pytest.approx(2 * np.sqrt(0.5 + half),
                                                                                          abs=0.04)


@pytest.mark.slow
def test_coverage_of_a_known_mean_over_many_seeds():
    """Runs' squared HTLE normal with mean 100 (one dwell): the figure is sqrt(mean); its 95 %
    interval must hold sqrt(100) in about 95 % of 400 independent samples of 30 runs (a
    bootstrap interval of a mean of 30 covers a little less: about 0.93-0.94)."""
    hits = []
    for seed in range(400):
        rng = np.random.default_rng(seed)
        rep = replicates(*one_dwell(rng.normal(100.0, 10.0, size=30)), rng)
        lo, hi = rep.interval()
        hits.append(lo <= 10.0 <= hi)
    assert 0.90 <= np.mean(hits) <= 0.98, np.mean(hits)


def test_one_run_gives_empty_intervals_and_no_verdict():
    res = fake_result(np.random.default_rng(6).rayleigh(2.0, size=(30, 2, 1, 2)), ["a", "b"])
    lo, hi = res.rms_htle_bootstrap.intervals()
    assert np.isnan(lo).all() and np.isnan(hi).all()
    r = iv.rank_modes(res, "a", "b")
    assert r.verdict == "unresolved" and np.isnan(r.lo_m) and np.isfinite(r.difference_m)


def test_a_target_never_tracked_has_an_empty_interval():
    htle = np.random.default_rng(7).rayleigh(2.0, size=(30, 1, 5, 2))
    htle[..., 1] = np.nan
    boot = fake_result(htle, ["a"]).rms_htle_bootstrap
    assert np.isnan(boot.interval("a", "target-2")).all()
    assert np.isfinite(boot.interval("a", "target-1")).all() and np.isfinite(boot.interval("a", "all_movers")).all()


# -- paired ratios and rankings

def test_a_ratio_fixed_in_every_run_has_a_zero_width_paired_interval():
    """Mode b's HTLE is twice mode a's in every run, the runs differ a lot: each mode's own
    interval is wide, the paired ratio's is [2, 2]."""
    rng = np.random.default_rng(8)
    a = rng.rayleigh(1.0, size=(50, 1, 20, 1)) * rng.uniform(1.0, 5.0, size=(1, 1, 20, 1))
    res = fake_result(np.concatenate([a, 2 * a], axis=1), ["a", "b"])
    boot = res.rms_htle_bootstrap
    lo, hi = boot.interval("b", "target-1")
    assert hi - lo > 0.2 * res.mean_rms_htle("b", "target-1")
    rlo, rhi = (boot.of("b", "target-1") / boot.of("a", "target-1")).interval()
    assert rlo == pytest.approx(2.0, rel=1e-6) and rhi == pytest.approx(2.0, rel=1e-6)


def test_paired_ratio_interval_is_that_of_the_run_shared_noise_removed():
    """b = 1.5 a + small independent noise: the ratio's interval is narrow around 1.5, much
    narrower than an unpaired one (b's resamples against a's resamples drawn apart)."""
    rng = np.random.default_rng(9)
    a = rng.rayleigh(1.0, size=(40, 1, 30, 1)) * rng.uniform(1.0, 4.0, size=(1, 1, 30, 1))
    b = 1.5 * a + rng.normal(0.0, 0.05, size=a.shape)
    boot = fake_result(np.concatenate([a, b], axis=1), ["a", "b"]).rms_htle_bootstrap
    ratio = boot.of("b", "target-1") / boot.of("a", "target-1")
    lo, hi = ratio.interval()
    assert lo < float(ratio.point) < hi and 1.45 < lo and hi < 1.55
    unpaired = boot.of("b", "target-1").samples / np.roll(boot.of("a", "target-1").samples, 1)
    ulo, uhi = iv.percentile_interval(unpaired)
    assert uhi - ulo > 5 * (hi - lo)


def test_rankings_separated_identical_and_reversed():
    rng = np.random.default_rng(10)
    base = rng.rayleigh(2.0, size=(60, 1, 15, 2)) * rng.uniform(1.0, 2.0, size=(1, 1, 15, 1))
    worse = base + 3.0 + rng.normal(0.0, 0.2, size=base.shape)
    res = fake_result(np.concatenate([base, worse, base], axis=1), ["a", "b", "c"])
    r = iv.rank_modes(res, "a", "b")
    assert r.verdict == "a < b" and r.resolved and r.hi_m < 0 and r.lo_m <= r.difference_m <= r.hi_m
    assert iv.rank_modes(res, "b", "a").verdict == "b > a"
    same = iv.rank_modes(res, "a", "c", "target-2")
    # identical runs: a zero interval up to the rounding of sums over differently aligned copies
    # (NumPy's vectorised sums; 8e-9 m seen with the packages of 2026-12-22)
    assert same.verdict == "unresolved" and not same.resolved and max(abs(same.lo_m), abs(same.hi_m)) < 1e-6
    assert "unresolved" in str(same) and "a < b" in str(r)


def test_rankings_inside_the_noise_are_unresolved():
    """Two modes whose runs are independent draws of one distribution: the difference's
    interval holds 0 (this seed; a 95 % interval misses it 1 time in 20)."""
    rng = np.random.default_rng(11)
    htle = rng.rayleigh(2.0, size=(60, 2, 20, 1)) * rng.uniform(0.5, 3.0, size=(1, 2, 20, 1))
    r = iv.rank_modes(fake_result(htle, ["a", "b"]), "a", "b")
    assert r.verdict == "unresolved" and r.lo_m < 0 < r.hi_m


def test_band_verdicts():
    assert iv.band_verdict(1.6, 2.0, 1.5, 3.5) == "in"
    assert iv.band_verdict(3.6, 4.0, 1.5, 3.5) == "out"
    assert iv.band_verdict(0.5, 1.4, 1.5, 3.5) == "out"
    assert iv.band_verdict(1.4, 1.6, 1.5, 3.5) == "unresolved"
    assert iv.band_verdict(0.9, 1.2, 0.85, np.inf) == "in"
    assert iv.band_verdict(np.nan, np.nan, 1.5, 3.5) == "unresolved"


def test_figure4_table_carries_the_paired_intervals_and_the_band_checks():
    """Constructed modes: bias_comp exactly 4 x no_bias (paired ratio [4, 4]: resolved in),
    tracks 0.5 x bias_comp (resolved out of >= 0.85), surveyed 1.25 x no_bias with run noise
    (straddles the 1.25 edge: unresolved)."""
    rng = np.random.default_rng(12)
    nb = rng.rayleigh(1.5, size=(80, 1, 20, 2)) * rng.uniform(1.0, 1.6, size=(1, 1, 20, 1))
    modes = ["no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"]
    surveyed = 1.25 * nb * rng.uniform(0.8, 1.2, size=(1, 1, 20, 1))
    htle = np.concatenate([nb, 4 * nb, surveyed, 2.2 * nb, 2 * nb], axis=1)
    res = fake_result(htle, modes)
    t = tables.figure4_table(res, "all_movers")
    assert list(t.columns) == list(tables.FIGURE4_COLUMNS)
    t = t.set_index("mode")
    assert t.loc["bias_comp", "ours_over_no_bias_lo"] == pytest.approx(4.0, rel=1e-6)
    assert t.loc["bias_comp", "band_check"] == "resolved in" and t.loc["bias_comp", "in_band"]
    assert t.loc["tracks", "ours_over_bias_comp"] == pytest.approx(0.5)
    assert t.loc["tracks", "band_check"] == "resolved out" and not t.loc["tracks", "in_band"]
    assert t.loc["surveyed", "band_check"] == "unresolved"
    assert t.loc["surveyed", "ours_over_no_bias_lo"] < 1.25 < t.loc["surveyed", "ours_over_no_bias_hi"]
    assert t.loc["no_bias", "band_check"] == "resolved in"
    for m in modes:
        assert t.loc[m, "ours_lo_m"] <= t.loc[m, "ours_m"] <= t.loc[m, "ours_hi_m"]


# -- how much the worst tracks rule the all-movers figure (result_metrics.all_movers_over_median_track)

def test_the_all_movers_over_median_track_ratio_is_its_two_figures_quotient():
    """Point: mean_rms_htle over the median of tables.track_quality_columns' rms_htle_m (two
    independent paths); the interval holds it; each run's ratio is that of the run alone."""
    from core.evaluation.result_metrics import all_movers_over_median_track

    rng = np.random.default_rng(11)
    htle = rng.rayleigh(3.0, size=(40, 2, 6, 5))
    htle[rng.random(htle.shape) < 0.1] = np.nan
    res = fake_result(htle, ["a", "b"], window=(5.0, 35.0))
    for mode in ("a", "b"):
        got = all_movers_over_median_track(res, mode, resamples=300)
        q = tables.track_quality_columns(res)
        median = np.nanmedian(q["rms_htle_m"][q["mode"] == mode])
        assert got["ratio"] == pytest.approx(res.mean_rms_htle(mode) / median, rel=1e-12)
        assert got["lo"] <= got["ratio"] <= got["hi"]
        one = fake_result(htle[:, :, 2:3], ["a", "b"], window=(5.0, 35.0))
        assert got["per_run"][2] == pytest.approx(all_movers_over_median_track(one, mode)["ratio"], rel=1e-12)


def test_one_lost_track_sets_the_ratio_to_its_closed_form():
    """N tracks at 1 m throughout and one at E m, in every run: all-movers RMS
    sqrt((N - 1 + E^2) / N), median 1 m (N odd > 2), a zero-width interval (identical runs)."""
    from core.evaluation.result_metrics import all_movers_over_median_track

    N, E = 5, 100.0
    htle = np.ones((20, 1, 4, N))
    htle[:, :, :, 3] = E
    got = all_movers_over_median_track(fake_result(htle, ["a"]), "a", resamples=200)
    want = np.sqrt((N - 1 + E**2) / N)
    assert got["ratio"] == pytest.approx(want, rel=1e-12)
    assert got["lo"] == pytest.approx(want, rel=1e-12) and got["hi"] == pytest.approx(want, rel=1e-12)
    assert got["all_movers_m"] == pytest.approx(want) and got["median_track_m"] == pytest.approx(1.0)


def test_the_worst_track_error_names_its_dwell_its_claim_and_the_time_without_reports():
    """Constructed: one track at 700 m at dwell 30 (window 10-40), its covariance diag(4, 5)
    there (claimed 3 m), the target last detected at dwell 12 (one dwell per second: 18 s)."""
    from types import SimpleNamespace

    from core.evaluation.result_metrics import worst_track_error

    K, T = 50, 3
    htle = np.ones((K, 1, 2, T))
    htle[30, 0, 0, 1] = 700.0
    htle[45, 0, 0, 2] = 900.0  # outside the window
    res = fake_result(htle, ["a"], window=(10.0, 40.0))
    P = np.zeros((K, 1, 2, T, 2, 2))
    P[30, 0, 0, 1] = np.diag([4.0, 5.0])
    detected = np.ones((K, 2, T), bool)
    detected[13:, 0, 1] = False
    res.est, res.meas = SimpleNamespace(track_P_en=P), SimpleNamespace(detected=detected)
    got = worst_track_error(res, "a")
    assert got == {"target": "target-2", "time_s": 30.0, "error_m": 700.0, "claimed_m": 3.0, "since_report_s": 18.0}


@pytest.mark.parametrize("runs", [1, 2, 9])
def test_the_closed_form_leave_one_out_equals_the_weighted_products(runs):
    """all_and_leave_one_out_rms against time_averaged_rms with the all-ones and jackknife
    weights (the matrix products it replaces), with missing tracks, dwells no run tracks, and
    errors spanning six decades (the differences of sums round): relative 1e-12."""
    rng = np.random.default_rng(runs)
    K, M = 40, 4
    S = (rng.random((K, runs, M)) * 10.0 ** rng.integers(-2, 4, size=(K, runs, M))) ** 2
    N = rng.integers(1, 4, size=(K, runs, M)).astype(float)
    gone = rng.random((K, runs, M)) < 0.3
    S[gone], N[gone] = 0.0, 0.0
    S[:3], N[:3] = 0.0, 0.0
    weights = np.vstack([np.ones((1, runs)), iv.jackknife_weights(runs)]) if runs > 1 else np.ones((1, runs))
    want = iv.time_averaged_rms(S, N, weights)
    got = iv.all_and_leave_one_out_rms(S, N)
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=1e-12)
