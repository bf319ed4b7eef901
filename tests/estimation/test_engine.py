"""Engine behaviour on the paper scenario with a few runs: modes, reproducibility, outputs."""
import warnings

import numpy as np
import pandas as pd
import pytest

from core import api
from core.estimation.modes import parse_mode
from core.tracking.association import associate_oracle


@pytest.fixture(scope="module")
def scn():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def small(scn):
    return api.run(scn, ["no_bias", "ignore", "bias_comp", "surveyed", "non_surveyed", "tracks",
                         "surveyed+tracks"], runs=3, seed=5)


def test_mode_names_and_unions():
    assert parse_mode("tracks+non_surveyed").name == "non_surveyed+tracks"
    assert parse_mode("no_bias").unbiased and not parse_mode("no_bias").estimates_bias
    assert parse_mode("bias_comp").inflate_R
    with pytest.raises(ValueError, match="allowed: no_bias"):
        parse_mode("surveyd")
    with pytest.raises(ValueError, match="given twice"):
        api.parse_modes("tracks,tracks")


def test_oracle_association_by_label():
    tgt = np.array([2, 0, 1])  # report 0 is of target 2, report 1 of target 0, report 2 of target 1
    valid = np.array([[True, True, False], [True, False, True]])
    out = associate_oracle(tgt, valid, 3)
    # track j gets the index of the report of target j, -1 if none
    assert out.tolist() == [[1, -1, 0], [-1, 2, 0]]


def test_same_seed_same_results(scn):
    a = api.run(scn, ["surveyed"], runs=2, seed=11)
    b = api.run(scn, ["surveyed"], runs=2, seed=11)
    c = api.run(scn, ["surveyed"], runs=2, seed=12)
    assert np.array_equal(a.est.track_en, b.est.track_en)
    assert not np.array_equal(a.est.track_en, c.est.track_en)


def test_every_mode_sees_the_same_biased_measurements(small):
    # no_bias differs from the biased set only by the biases: same random errors
    m = small.meas
    assert not np.allclose(m.z_biased[..., 0], m.z_unbiased[..., 0])
    d = m.z_biased[..., 0] - m.z_unbiased[..., 0]
    assert np.abs(d).max() < 60.0  # range bias (6 m sigma) + platform offsets (2.5 m)


def test_reference_modes_estimate_nothing(small):
    for mode in ("no_bias", "ignore", "bias_comp"):
        li = small.mode_names.index(mode)
        assert np.all(small.est.bias_est[:, li] == 0.0)
        assert np.isnan(small.est.bias_nees[:, li]).all()


def test_estimating_modes_use_their_fiducials(small):
    nf = small.est.n_fiducials
    w = small.world
    names = small.mode_names
    k = small.times_s >= 400
    assert nf[k, names.index("surveyed")].max() == w.static_index.size
    assert nf[k, names.index("tracks")].max() == w.mover_index.size
    assert nf[k, names.index("surveyed+tracks")].max() == w.n_targets


def test_result_tables_have_the_documented_columns(small, tmp_path):
    paths = small.write(tmp_path)
    assert [p.name for p in paths] == ["summary.csv", "htle.csv", "measurements.csv", "tracks.csv",
                                       "biases.csv", "bias_nees.csv", "track_nees.csv", "track_quality.csv",
                                       "observability.csv", "htle.png"]
    cols = {
        "summary.csv": ["mode", "target", "rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m", "pcrlb_m", "runs",
                        "association", "track_purity", "gospa_m", "ospa_m", "identity_switches", "false_tracks",
                        "missed_share", "fiducials_from_false_tracks", "dropped_tracks", "track_nees_in_band",
                        "track_position_nees_in_band", "bias_nees_in_band", "tracked_share"],
        "htle.csv": ["time_s", "mode", "target", "htle_rms_m", "pcrlb_m"],
        "measurements.csv": ["run", "time_s", "sensor", "target", "range_m", "azimuth_rad", "range_rate_mps",
                             "sensor_lat_deg", "sensor_lon_deg", "sensor_alt_m", "target_lat_deg", "target_lon_deg",
                             "target_alt_m", "bias_x_m", "bias_y_m", "bias_z_m", "bias_range_m", "bias_azimuth_rad"]
        + [f"track_{m}" for m in small.mode_names],
        "tracks.csv": ["run", "time_s", "mode", "target", "est_lat_deg", "est_lon_deg", "true_lat_deg",
                       "true_lon_deg", "htle_m"],
        "biases.csv": ["run", "time_s", "mode", "sensor", "component", "true", "estimate", "sigma"],
        "bias_nees.csv": ["time_s", "mode", "sensor", "nees_mean", "band_lo", "band_hi", "runs", "nis_mean",
                          "nis_dof", "nis_band_lo", "nis_band_hi"],
        "track_quality.csv": ["mode", "run", "target", "rms_htle_m", "max_htle_m", "lost"],
        "track_nees.csv": ["time_s", "mode", "targets", "state", "nees_mean", "dof", "band_lo", "band_hi", "samples"],
        "observability.csv": ["mode", "sensor", "direction", "sigma_ratio", "description", "error_ratio"],
    }
    for name, c in cols.items():
        df = pd.read_csv(tmp_path / name)
        assert list(df.columns) == c, name
        assert len(df) > 0
    s = pd.read_csv(tmp_path / "summary.csv")
    assert set(s["target"]) == {"target-1", "target-2", "target-3", "all_movers"}
    assert np.isfinite(s["rms_htle_m"]).all()
    assert (s["association"] == "oracle").all()
    agg = s["target"] == "all_movers"
    assert np.isfinite(s["gospa_m"][agg]).all() and s["gospa_m"][~agg].isna().all()
    assert np.isfinite(s["ospa_m"][agg]).all() and s["ospa_m"][~agg].isna().all()
    assert (tmp_path / "htle.png").stat().st_size > 10_000


def test_htle_png_draws_the_modes_in_the_dashboards_colours(small, tmp_path):
    """plot_htle takes each mode's colour from the one style table (``mode_style``)."""
    import matplotlib.image

    from core.estimation.modes import mode_style

    small.plot_htle(tmp_path / "h.png", "all_movers")
    rgb = np.round(matplotlib.image.imread(tmp_path / "h.png")[..., :3] * 255).astype(int).reshape(-1, 3)
    for mode in small.mode_names:
        assert (rgb == mode_style(mode).rgb).all(axis=1).any(), mode


def test_evaluation_and_models_import_neither_the_facade_nor_the_lazy_packages():
    """core.evaluation and core.models stand alone (no cycle through core.api), and matplotlib
    and scipy.stats load only when a figure or a NEES table is made; the facade re-exports."""
    import subprocess
    import sys

    from core.evaluation import results, tables
    from core.models import measurement

    assert api.Results is results.Results and api.figure4_table is tables.figure4_table
    assert api.bias_jacobians is measurement.bias_jacobians and api.PAPER_FIGURE4_M is tables.PAPER_FIGURE4_M
    for module in ("core.evaluation.metrics", "core.evaluation.tables", "core.evaluation.plots",
                   "core.evaluation.files", "core.evaluation.results", "core.models.measurement"):
        code = (f"import sys, {module}; loaded = [m for m in ('core.api', 'matplotlib', 'scipy.stats') "
                "if m in sys.modules]; assert not loaded, loaded")
        subprocess.run([sys.executable, "-c", code], check=True)


def test_gospa_of_oracle_tracks(small):
    """Once every mover has a track, an oracle track set misses nothing and has no false
    track, so GOSPA is its localisation error, below the cut-off; with every track far closer
    to its own target than to any other, the optimal pairs are the labels' and
    localisation^2 = the sum of the movers' squared HTLE (p = 2); with as many tracks as
    movers (n), OSPA^2 = GOSPA^2 / n."""
    from core.evaluation.metrics import GOSPA_CUTOFF_M

    g = small.gospa
    assert small.gospa_dwells.size == small.times_s.size  # the paper scenario: every dwell
    # dwells where every mover's track lies within the cut-off (the others: a track that lags a
    # speed change by more than the cut-off counts as a miss and a false track; measured: 4 of
    # the 4431 (dwell, mode, run) after 400 s, bias_comp, run 2, 811-816 s, up to 64 m)
    near = (small.htle[..., small.world.mover_index] < GOSPA_CUTOFF_M).all(axis=-1)  # (K, L, R)
    late = (small.times_s > 400)[:, None, None] & near
    assert late.sum() >= 0.99 * (small.times_s > 400).sum() * near.shape[1] * near.shape[2]
    assert (g["missed"][late] == 0).all() and (g["false"][late] == 0).all()
    n = small.world.mover_index.size
    assert (g["gospa_m"][late] < GOSPA_CUTOFF_M * np.sqrt(n)).all()  # each of the n pairs below the cut-off
    h2 = np.nansum(small.htle[late][..., small.world.mover_index] ** 2, axis=-1)  # (K, L, R) over the movers
    np.testing.assert_allclose(g["localisation_m"][late] ** 2, h2, rtol=1e-9)
    np.testing.assert_allclose(g["ospa_m"][late] ** 2 * n, g["gospa_m"][late] ** 2, rtol=1e-9)


def test_measurements_match_the_model(small):
    """measurements.csv: range minus range bias ~ geometric range from the true platform."""
    from core.geometry import geodesy
    df = small.measurements_frame()
    row = df.iloc[0]
    tgt = geodesy.lla2ecef(np.radians([row.target_lat_deg, row.target_lon_deg, 0.0]) + [0, 0, row.target_alt_m])
    lla_s = np.array([np.radians(row.sensor_lat_deg), np.radians(row.sensor_lon_deg), row.sensor_alt_m])
    X_s = geodesy.lla2ecef(lla_s)
    R = geodesy.R_enu_ecef(lla_s[0], lla_s[1])
    rel = R @ (tgt - X_s) - [row.bias_x_m, row.bias_y_m, row.bias_z_m]
    # difference = the range random error (sigma 6 m): well inside 5 sigma
    assert abs(row.range_m - (np.linalg.norm(rel) + row.bias_range_m)) < 30.0


def test_every_mode_has_finite_htle_and_surveyed_beats_ignore(small):
    """Sanity: all modes produce finite HTLE in the window; surveyed beats ignore."""
    for mode in small.mode_names:
        assert np.isfinite(small.mean_rms_htle(mode))
    assert small.mean_rms_htle("surveyed") < small.mean_rms_htle("ignore")


def test_bias_comp_inflates_and_helps_consistency(scn):
    """bias_comp against ignore on the same 20 runs (seed 1), over the window's dwells.

    Inflates: the R inflation itself, R + diag(H_b Sigma_b H_b') on range and azimuth, is checked
    exactly in tests/kernels/test_kernels.py; here its effect, the track covariance: larger than
    ignore's for every static track at every dwell (their filter has no process noise, so P
    only depends on R and the geometry) and in trace for most road tracks (the IMM's mixing
    depends on the reports). Helps consistency: track NEES e' P^+ e (pseudo-inverse: a road
    track's covariance is rank one, ideal mean 1; a static track's ideal is 2) closer to ideal
    than ignore's, in the median of the single NEES (its chi-square median: 0.455 for 1 dof, 1.386
    for 2). no_bias is the control of the NEES computation.
    """
    res = api.run(scn, ["no_bias", "ignore", "bias_comp"], runs=20, seed=1, covariance_runs=20)
    w = res.world
    t0, t1 = res.window()
    win = (res.times_s >= t0) & (res.times_s <= t1)
    ig, bc = res.mode_names.index("ignore"), res.mode_names.index("bias_comp")
    valid = res.est.track_valid[win]  # (K, L, R, T)
    assert np.array_equal(valid[:, ig], valid[:, bc])
    P = res.est.track_P_en[win]
    for idx, dof in ((w.mover_index, 1), (w.static_index, 2)):
        ok = valid[:, ig][:, :, idx]
        P_ig, P_bc = P[:, ig][:, :, idx][ok], P[:, bc][:, :, idx][ok]
        grows = np.trace(P_bc, axis1=-2, axis2=-1) > np.trace(P_ig, axis1=-2, axis2=-1)
        if dof == 2:
            assert np.linalg.eigvalsh(P_bc - P_ig)[:, 0].min() > 0.0
        else:
            assert grows.mean() > 0.95
        nees = {}
        for li, mode in enumerate(res.mode_names):
            ok = valid[:, li][:, :, idx]
            e = (res.est.track_en[win, li] - w.truth_en_m[win][:, None])[:, :, idx][ok]
            Pi = np.linalg.pinv(P[:, li][:, :, idx][ok], rcond=1e-9, hermitian=True)
            nees[mode] = np.median(np.einsum("ni,nij,nj->n", e, Pi, e))
        # medians of the single NEES (chi2 median: 0.455 for 1 dof, 1.386 for 2): the mean is ruled
        # by the movers' speed changes, where the filter responds late (filters.target_filter)
        med = {1: 0.455, 2: 1.386}[dof]
        assert 0.7 * med < nees["no_bias"] < 1.3 * med, nees
        assert abs(nees["bias_comp"] - med) < abs(nees["ignore"] - med), nees


def test_run_rejects_bad_arguments(scn):
    with pytest.raises(ValueError, match=r"runs = 0: must be an integer in \[1, 10000\]"):
        api.run(scn, ["no_bias"], runs=0)
    with pytest.raises(ValueError, match="seed"):
        api.run(scn, ["no_bias"], runs=1, seed=-1)
    # a run that cannot fit in memory is refused before anything is allocated
    with pytest.raises(ValueError, match=r"runs = 9000: needs about .* GiB .* at most \d+ runs fit"):
        api.run(scn, api.PAPER_MODES, runs=9000)


@pytest.mark.parametrize("axes", [1, 2])
def test_cv_predict_equals_the_matrix_form(axes):
    """target_filter.cv_predict (block form) == kalman.predict with cv_transition's F, Q."""
    from core.filters import kalman
    from core.filters.target_filter import cv_predict
    rng = np.random.default_rng(4)
    x = rng.standard_normal((3, 4, 2 * axes))
    A = rng.standard_normal((3, 4, 2 * axes, 2 * axes))
    P = A @ np.swapaxes(A, -1, -2)
    q = rng.random((3, 4))
    x1, P1 = cv_predict(x, P, 2.5, q)
    x2, P2 = kalman.predict(x, P, *kalman.cv_transition(2.5, q, axes=axes))
    assert np.isfinite(P1).all()
    np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P1, P2, rtol=1e-12, atol=1e-12)


def test_scenario_on_a_real_elevation_file(scn, tmp_path):
    """terrain.source = "file": a GeoTIFF written with rasterio (EPSG:4326, 3 arc-second posts,
    a tilted plane h = 700 + 2000 * (lat - lat0) m/deg) runs end to end, and the targets sit
    on it: the truth heights equal the plane plus the geoid undulation (bilinear is exact on
    a plane)."""
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import Affine

    from core.scenario import with_overrides

    lat0, lon0 = np.degrees(scn.region.center_lat_rad), np.degrees(scn.region.center_lon_rad)
    step = 3.0 / 3600.0
    n = int(0.25 / step)
    lat_n, lon_w = lat0 + n / 2 * step, lon0 - n / 2 * step
    lats = lat_n - step * np.arange(n)  # row 0 = north
    heights = np.broadcast_to((700.0 + 2000.0 * (lats - lat0))[:, None], (n, n)).astype("float32")
    path = tmp_path / "plane.tif"
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs="EPSG:4326",
                       transform=Affine(step, 0.0, lon_w - step / 2, 0.0, -step, lat_n + step / 2)) as ds:
        ds.write(heights, 1)
    scn_f = with_overrides(scn, **{"terrain.source": "file", "terrain.path": str(path)})
    res = api.run(scn_f, ["no_bias", "surveyed"], runs=1, seed=2)
    lat = np.degrees(res.world.truth_lla[..., 0])
    expect = 700.0 + 2000.0 * (lat - lat0) + scn.region.geoid_undulation_m
    np.testing.assert_allclose(res.world.truth_lla[..., 2], expect, atol=0.05)
    assert np.isfinite(res.mean_rms_htle("no_bias"))


def _variant(scn, edit):
    from core.scenario import parse_scenario, scenario_to_dict
    d = scenario_to_dict(scn)
    edit(d)
    return parse_scenario(d, "variant")


MODES6 = ["no_bias", "bias_comp", "ignore", "surveyed", "non_surveyed", "tracks"]


def test_no_fiducial_means_no_estimation(scn):
    """static_movers_used = 0: surveyed and non_surveyed have no fiducial, so they equal ignore."""
    s = _variant(scn, lambda d: d["fiducials"].__setitem__("static_movers_used", 0))
    res = api.run(s, MODES6, runs=2, seed=3)
    li = res.mode_names.index
    assert (res.est.n_fiducials[:, li("surveyed")] == 0).all()
    for m in ("surveyed", "non_surveyed"):
        np.testing.assert_array_equal(res.est.track_en[:, li(m)], res.est.track_en[:, li("ignore")])


def test_without_biases_every_mode_agrees(scn):
    """All bias sigmas 0: the biased and unbiased reports coincide, so every mode tracks alike
    (to 1 mm; the bias filters still run with a 1 um / 1 nrad prior)."""
    s = _variant(scn, lambda d: d["bias"].update(range_sigma_m=0.0, azimuth_sigma_mrad=0.0, platform_sigma_m=0.0))
    res = api.run(s, MODES6, runs=2, seed=3)
    assert np.array_equal(res.meas.z_biased, res.meas.z_unbiased)
    ref = res.est.track_en[:, 0]
    for li in range(1, len(MODES6)):
        np.testing.assert_allclose(res.est.track_en[:, li], ref, atol=1e-3)


@pytest.mark.parametrize("edit, aggregate", [
    (lambda d: (d.__setitem__("static_movers", []), d["fiducials"].__setitem__("static_movers_used", 0)), "all_movers"),
    (lambda d: d.__setitem__("targets", []), "all_static"),
    (lambda d: d.__setitem__("sensors", d["sensors"][:1]), "all_movers"),
    (lambda d: d["detection"].__setitem__("probability", 0.7), "all_movers"),
])
def test_unusual_scenarios_run_to_finite_figures(scn, edit, aggregate):
    """No static movers, no movers, one sensor, Pd 0.7: every mode gives finite figures; with no
    movers the figures are about the static movers ('all_static')."""
    res = api.run(_variant(scn, edit), MODES6, runs=2, seed=3)
    summ = res.summary()
    assert aggregate in set(summ["target"])
    assert np.isfinite(summ["rms_htle_m"]).all()


def test_bias_nis_averages_to_its_degrees_of_freedom(small):
    """A consistent filter's NIS has mean equal to its degrees of freedom (2 per fiducial:
    range and azimuth); in the surveyed mode, over the window and the runs, within 10 %."""
    f = small.nees_frame()
    g = f[(f["mode"] == "surveyed") & (f["time_s"] >= 400) & f["nis_mean"].notna()]
    assert len(g) > 300
    assert abs(g["nis_mean"].mean() / g["nis_dof"].mean() - 1) < 0.1
    assert (g["nis_band_lo"] < g["nis_dof"]).all() and (g["nis_dof"] < g["nis_band_hi"]).all()
    ref = f[f["mode"] == "surveyed"]
    li = small.mode_names.index("surveyed")
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # dwells without a fiducial: all NaN
        expected = np.nanmean(small.est.bias_nis[:, li], axis=1)
    np.testing.assert_allclose(ref["nis_mean"].to_numpy(), expected, equal_nan=True)


def test_track_quality_is_the_per_track_htle(small):
    q = small.track_quality_frame()
    assert len(q) == len(small.mode_names) * small.runs * small.world.mover_index.size
    row = q[(q["mode"] == "surveyed") & (q["run"] == 1) & (q["target"] == "target-2")].iloc[0]
    li, j = small.mode_names.index("surveyed"), small.world.target_names.index("target-2")
    m = (small.times_s >= 400) & (small.times_s <= 1400)
    h = small.htle[m, li, 1, j]
    assert row["rms_htle_m"] == pytest.approx(np.sqrt(np.mean(h**2)))
    assert row["max_htle_m"] == pytest.approx(h.max()) and row["lost"] == (h.max() > 50.0)


def test_filter_settings_hold_the_scenarios_numbers(scn):
    """``filter_settings`` against the paper file's [noise], [bias] and [tracker] (6 m, 2 mrad,
    2 m/s; the bias prior 2.5 m x 3, 6 m, 2 mrad with 120, 500, 300 s), the kernels' NoiseModel
    made of the same arrays, the world's road table; a bias switched off keeps the tiny prior
    (1 um, 1 nrad) that keeps the bias covariance invertible."""
    from core.estimation.parameters import filter_settings, road_table

    world = api.prepare(scn)
    fs = filter_settings(scn, world)
    np.testing.assert_array_equal(fs.meas_cov, np.diag([6.0**2, 2e-3**2, 2.0**2]))
    np.testing.assert_array_equal(fs.bias_sigma, [2.5, 2.5, 2.5, 6.0, 2e-3])
    np.testing.assert_array_equal(fs.bias_tau_s, [120.0, 120.0, 120.0, 500.0, 300.0])
    assert fs.noise.R_meas is fs.meas_cov and fs.noise.map_var is fs.map_var_m2
    np.testing.assert_array_equal(fs.noise.sig_b2, fs.bias_sigma**2)
    np.testing.assert_array_equal(fs.motion.Pi.sum(axis=1), [1.0, 1.0])
    assert fs.motion.q.tolist() == [scn.tracker.quiet_q_m2ps3, scn.tracker.manoeuvre_q_m2ps3]
    assert fs.road_table is road_table(world) and fs.map_var_m2.shape == (world.mover_index.size,)
    assert fs.fiducial_gate == np.inf  # the paper files' gate probability 1: no gate
    off = api.with_overrides(scn, **{"bias.range_sigma_m": 0.0, "bias.azimuth_sigma_mrad": 0.0})
    np.testing.assert_array_equal(filter_settings(off, world).bias_sigma, [2.5, 2.5, 2.5, 1e-6, 1e-9])


def test_one_estimation_builds_its_filter_settings_once(scn, monkeypatch):
    """The decoupled, consider and coupled lanes run in three loops (``api.estimate``); the
    settings are built once and every strategy gets that one object."""
    from core.estimation import bias_estimators
    from core.tracking import consider, coupled, oracle

    built, seen = [], []
    real = api.filter_settings
    monkeypatch.setattr(api, "filter_settings", lambda s, w: built.append(real(s, w)) or built[-1])
    for cls in (oracle.OracleAssociation, consider.ConsiderFilter, coupled.CoupledEstimator):
        init = cls.__init__
        monkeypatch.setattr(cls, "__init__", lambda self, *a, init=init: seen.append(a[3]) or init(self, *a))
    init = bias_estimators.DecoupledBiasEKF.__init__
    monkeypatch.setattr(bias_estimators.DecoupledBiasEKF, "__init__",
                        lambda self, *a, init=init: seen.append(a[2]) or init(self, *a))
    short = api.with_overrides(scn, **{"time.end_s": 500.0})
    api.run(short, ("bias_comp", "consider", "surveyed", "surveyed@coupled"), runs=1, seed=1)
    assert len(built) == 1 and len(seen) == 5 and all(s is built[0] for s in seen)
