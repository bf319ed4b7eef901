"""The facade functions the dashboard calls: lane reuse, bias footprints, map geometry, uploads."""
import numpy as np
import pytest

from core import api
from core.estimation.modes import ignored_inputs, parse_mode
from core.geometry.platforms import sample_platform
from core.models.measurement import bias_ground_jacobian


@pytest.fixture(scope="module")
def scn():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def base(scn):
    return api.run(scn, ["no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"], runs=2, seed=3)


# One change per input family, and the modes whose lanes must NOT change under it
# (engine.ignored_inputs); every other mode must change.
CHANGES = [
    ({"bias.azimuth_sigma_mrad": 4.0}, {"no_bias"}),
    ({"fiducials.survey_sigma_m": 20.0}, {"no_bias", "bias_comp", "non_surveyed", "tracks"}),
    ({"fiducials.static_movers_used": 2}, {"no_bias", "bias_comp", "tracks"}),
    ({"noise.range_sigma_m": 9.0}, set()),
    ({"tracker.coupled_reprocess_dwells": 0}, {"no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"}),
]


@pytest.mark.parametrize("change,unchanged", CHANGES, ids=lambda v: str(v) if isinstance(v, dict) else "")
def test_ignored_inputs_are_really_ignored(scn, base, change, unchanged):
    """Recomputing every lane from scratch: lanes that ignore the change come out bit for bit
    the same (the claim lane reuse rests on); the others differ."""
    fresh = api.run(api.with_overrides(scn, **change), base.mode_names, runs=2, seed=3)
    for li, mode in enumerate(base.mode_names):
        same = np.array_equal(fresh.est.track_en[:, li], base.est.track_en[:, li], equal_nan=True)
        assert same == (mode in unchanged), (mode, change)
        ignored = ignored_inputs(parse_mode(mode))
        key = next(iter(change))
        assert (key in ignored or key.split(".")[0] in ignored) == (mode in unchanged)


@pytest.mark.parametrize("change,unchanged", CHANGES, ids=lambda v: str(v) if isinstance(v, dict) else "")
def test_reuse_gives_the_results_of_a_fresh_run(scn, base, change, unchanged):
    s2 = api.with_overrides(scn, **change)
    reused = api.run(s2, base.mode_names, runs=2, seed=3, reuse=base)
    fresh = api.run(s2, base.mode_names, runs=2, seed=3)
    assert set(reused.recomputed) == set(base.mode_names) - unchanged
    np.testing.assert_array_equal(reused.htle, fresh.htle)
    # a kept lane that estimates nothing holds the stationary prior; the engine's OU
    # time updates of it agree to rounding
    np.testing.assert_allclose(reused.est.bias_P, fresh.est.bias_P, rtol=1e-12, atol=0)
    assert reused.mode_names == fresh.mode_names


def test_reuse_needs_the_same_runs_and_seed(scn, base):
    assert set(api.run(scn, base.mode_names, runs=2, seed=4, reuse=base).recomputed) == set(base.mode_names)
    assert set(api.run(scn, base.mode_names, runs=1, seed=3, reuse=base).recomputed) == set(base.mode_names)
    assert api.run(scn, ["tracks", "no_bias"], runs=2, seed=3, reuse=base).recomputed == ()


def test_bias_ground_jacobian_matches_the_slant_geometry(scn):
    """Columns against first-order geometry: a range-bias estimate larger by 1 m pulls the
    located point toward the sensor by rho/rho_h along the horizontal line of sight (slant
    to ground range); an azimuth one turns it by rho_h per rad clockwise (azimuth is counter-
    clockwise from east); a platform offset moves it one for one horizontally. Terrain slope
    and earth curvature are left out of this check, hence the 2 % tolerance."""
    world = api.prepare(scn)
    k = 100
    s = int(world.dwell_sensor[k])
    pt = sample_platform(world.orbits[s], world.frame.origin_lla, world.dwell_t_s[k:k + 1])
    X_t = world.truth_ecef[k, 0]
    J = bias_ground_jacobian(X_t, pt.ecef[0], pt.R_enu_ecef[0], world.frame)
    d = pt.R_enu_ecef[0] @ (X_t - pt.ecef[0])  # sensor ENU
    rho, rho_h = np.linalg.norm(d), np.hypot(d[0], d[1])
    A = world.frame.R_enu_ecef[:2] @ pt.R_enu_ecef[0].T  # sensor ENU -> region (2, 3)
    u_los = A @ np.array([d[0], d[1], 0.0]) / rho_h
    u_ccw = A @ np.array([-d[1], d[0], 0.0]) / rho_h
    np.testing.assert_allclose(J[:, 3], -u_los * rho / rho_h, atol=0.02 * rho / rho_h)
    np.testing.assert_allclose(J[:, 4], -u_ccw * rho_h, atol=0.02 * rho_h)
    np.testing.assert_allclose(J[:, 0], A[:, 0], atol=0.02)
    np.testing.assert_allclose(J[:, 1], A[:, 1], atol=0.02)


def test_bias_footprint_is_the_mapped_bias_covariance(base):
    F = base.bias_footprint_cov()
    K, L, S = base.times_s.size, len(base.mode_names), base.world.n_sensors
    assert F.shape == (K, L, S, base.world.n_targets + 1, 2, 2)
    assert np.all(np.linalg.eigvalsh(F) > -1e-9)
    # a mode that estimates nothing shows the prior: at the centre, its major semi-axis is
    # about sigma_theta times the horizontal range, across the line of sight (2 mrad x
    # 100-141 km along the legs; the range (6 m) and platform (2.5 m) priors add < 1 %)
    li = base.mode_names.index("bias_comp")
    major = np.sqrt(np.linalg.eigvalsh(F[:, li, :, -1])[..., -1])
    pos, _ = api.sensor_positions(base.world)
    expected = base.scenario.bias.azimuth_sigma_rad * np.linalg.norm(pos[..., :2], axis=-1)
    assert np.all(np.abs(major / expected - 1) < 0.01)
    # estimation shrinks it by the end of the run
    ls = base.mode_names.index("surveyed")
    assert np.all(np.linalg.eigvalsh(F[-1, ls, :, -1])[..., -1] < np.linalg.eigvalsh(F[-1, li, :, -1])[..., -1])


def test_bias_offsets_follow_the_true_bias(base):
    true, est = base.bias_ground_offsets()
    assert true.shape == (base.times_s.size, base.world.n_sensors, 2)
    assert est.shape == (base.times_s.size, len(base.mode_names), base.world.n_sensors, 2)
    assert np.all(est[:, base.mode_names.index("no_bias")] == 0)
    ls = base.mode_names.index("surveyed")
    late = base.times_s > 600
    err = np.linalg.norm(est[late, ls] - true[late], axis=-1)
    assert np.median(err) < 0.5 * np.median(np.linalg.norm(true[late], axis=-1))


def test_scene_geometry_of_the_paper_scenario(scn):
    g = api.scene_geometry(scn)
    assert g.terrain_en_m.shape[:2] == g.terrain_height_m.shape
    half = scn.terrain.extent_m / 2
    assert abs(np.abs(g.terrain_en_m).max() - half) < 0.02 * half
    for en, turn, sensor in zip(g.orbit_en_m, g.orbit_in_turn, scn.sensors, strict=True):
        assert np.abs(np.linalg.norm(en, axis=1).min() - sensor.standoff_m) < 0.05 * sensor.standoff_m
        # turn share of a lap = 2 pi r / (2 L + 2 pi r)
        share = 2 * np.pi * sensor.turn_radius_m / (2 * sensor.leg_length_m + 2 * np.pi * sensor.turn_radius_m)
        assert abs(turn.mean() - share) < 0.01
    assert g.static_en_m.shape == (len(scn.static_movers), 2)
    assert len(g.mover_path_en_m) == len(scn.targets)


def test_parse_scenario_text_errors_name_the_problem():
    text = api.DEFAULT_SCENARIO.read_text()
    assert api.parse_scenario_text(text, "x.toml").sensors
    with pytest.raises(api.ScenarioError, match="not valid TOML"):
        api.parse_scenario_text("[bias\nrange_sigma_m = 1", "bad.toml")
    with pytest.raises(api.ScenarioError, match=r"bias\.range_tau_s"):
        api.parse_scenario_text(text.replace("range_tau_s = 500.0", "range_tau_s = -5.0"), "neg.toml")
    with pytest.raises(api.ScenarioError, match="UTF-8"):
        api.parse_scenario_text(b"\xff\xfe", "bin.toml")


def test_bias_footprint_of_chosen_modes(base):
    F = base.bias_footprint_cov()
    sub = base.bias_footprint_cov(0, ["tracks", "no_bias"])
    np.testing.assert_array_equal(sub[:, 0], F[:, base.mode_names.index("tracks")])
    np.testing.assert_array_equal(sub[:, 1], F[:, base.mode_names.index("no_bias")])


def test_footprints_and_offsets_of_chosen_dwells(base):
    ks = [5, 400, 5]
    F = base.bias_footprint_cov(0, ["surveyed"], ks)
    full = base.bias_footprint_cov(0, ["surveyed"])
    np.testing.assert_allclose(F, full[ks], rtol=1e-12)
    t, e = base.bias_ground_offsets(0, ks)
    T, E = base.bias_ground_offsets(0)
    np.testing.assert_allclose(t, T[ks], rtol=1e-12)
    np.testing.assert_allclose(e, E[ks], rtol=1e-12)


def test_a_coupled_mode_depends_on_its_re_processing_window(scn):
    """The re-processing window changes a coupled mode's lane (so reuse must recompute it) and
    no decoupled one (``CHANGES`` above)."""
    scn_short = api.with_overrides(scn, **{"time.end_s": 900.0})
    on = api.run(scn_short, ["tracks@coupled"], runs=2, seed=3)
    off = api.run(api.with_overrides(scn_short, **{"tracker.coupled_reprocess_dwells": 0}), ["tracks@coupled"],
                  runs=2, seed=3, reuse=on)
    assert "tracker.coupled_reprocess_dwells" not in ignored_inputs(parse_mode("tracks@coupled"))
    assert off.recomputed == ("tracks@coupled",)
    assert not np.array_equal(off.est.track_en, on.est.track_en, equal_nan=True)
