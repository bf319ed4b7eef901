"""The road-map error: the truth beside its mapped road (core.geometry.targets.lateral_map_offsets,
core.simulation.map_error_offsets / build_world) and the road table's cross-road derivative.

Where the expected numbers come from:
- the offset is a stationary Ornstein-Uhlenbeck process in arc length: variance sigma^2,
  autocorrelation exp(-lag / L) (L the correlation length);
- the sampling tolerances from the sample statistics of such a process over a length T:
  the sample variance has a relative standard deviation of about sqrt(2 L / T) (the integral of
  the squared autocorrelation is L), so sigma's is half that; the sample autocorrelation at lag
  k samples of an AR(1) with coefficient phi has Bartlett's variance
  [(1 + phi^2)(1 - phi^2k) / (1 - phi^2) - 2 k phi^2k] / n. Each tolerance below is about 4 of
  those standard deviations (the draws are seeded, so the tests are deterministic; the tolerance
  says how far an honest realisation may stray);
- dX/dn: the exact Jacobian of GroundFrame.ground times the road's left normal.
"""
import numpy as np

from core import api
from core.geometry.roads import tabulate_roads
from core.geometry.targets import build_road_path, lateral_map_offsets
from core.scenario import parse_scenario, scenario_to_dict
from core.simulation import build_world


def bartlett_sd(phi, k, n):
    """Standard deviation of an AR(1)'s sample autocorrelation at lag k over n samples."""
    p2k = phi ** (2 * k)
    return np.sqrt(((1 + phi**2) * (1 - p2k) / (1 - phi**2) - 2 * k * p2k) / n)


def autocorrelation(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_lateral_map_offsets_have_the_requested_sigma_and_correlation():
    """2000 km of road, sigma 5 m, L 500 m, 1 m nodes (4000 correlation lengths): sigma within
    4 % (its relative sd is sqrt(2 L / T) / 2 = 1.1 %); the autocorrelation at 250, 500 and
    1000 m within 4 Bartlett sd of exp(-lag / L) (0.035, 0.049, 0.060), at 1 m within 2e-4
    (sd 4.5e-5). Same seed, same offsets."""
    sigma, L, length = 5.0, 500.0, 2.0e6
    s, d = lateral_map_offsets(length, sigma, L, np.random.default_rng(11))
    assert s[0] == 0.0 and s[-1] >= length and np.allclose(np.diff(s), 1.0)
    n = d.size
    assert abs(d.std() / sigma - 1.0) < 0.04, d.std()
    phi = np.exp(-1.0 / L)
    for lag in (250, 500, 1000):
        tol = 4 * bartlett_sd(phi, lag, n)  # 0.035, 0.049, 0.060
        assert tol < 0.061
        assert abs(autocorrelation(d, lag) - np.exp(-lag / L)) < tol, (lag, autocorrelation(d, lag))
    assert abs(autocorrelation(d, 1) - phi) < 2e-4
    _, again = lateral_map_offsets(length, sigma, L, np.random.default_rng(11))
    assert np.array_equal(d, again)


def _long_road_scenario(sigma_m, corr_m=500.0):
    """One mover on a 1800 km road winding inside a flat 100 km square (20 legs of 90 km joined
    by U-turns), 60 m/s; one sensor with a dwell every second on a 10 000 km leg (never in a
    turn): 30 000 truth points 60 m apart along the road."""
    d = scenario_to_dict(api.load_scenario(api.DEFAULT_SCENARIO))
    d["terrain"].update(extent_km=100.0, post_spacing_arcsec=30.0, relief_m=0.0, hills=0)
    d["time"].update(track_start_s=0.0, start_s=0.0, end_s=30000.0)
    d["sensors"] = [dict(d["sensors"][0], leg_length_km=10000.0, speed_mps=300.0, revisit_s=1.0,
                         first_dwell_s=0.0, mid_leg_time_s=15000.0)]
    d["static_movers"] = []
    d["fiducials"]["static_movers_used"] = 0
    legs = [{"length_km": 90.0, "speed_mps": 60.0, "turn_deg": 180.0 if i % 2 == 0 else -180.0} for i in range(20)]
    d["targets"] = [{"name": "long", "start_east_km": -45.0, "start_north_km": -45.0, "heading_deg": 0.0,
                     "turn_radius_m": 200.0, "accel_mps2": 0.5, "map_error_sigma_m": sigma_m,
                     "map_error_correlation_m": corr_m, "map_error_seed": 3, "legs": legs}]
    return parse_scenario(d, "long-road", base_dir=api.DEFAULT_SCENARIO.parent)


def test_the_truth_lies_beside_its_mapped_road_with_the_requested_statistics():
    """build_world on the long road, sigma 4 m, L 500 m: the truth's offset from the mapped
    point (the mapped path at the true arc length) is along the road normal only (along-road
    part < 1e-9 m) and equals World.truth_map_offset_m; over the 30 000 points (T / L = 3600)
    its sd is within 5 % of sigma (relative sd 1.2 %), its autocorrelation at 60 m within 0.012
    of exp(-60 / 500) (Bartlett sd 0.0027) and at 480 m within 0.05 of exp(-480 / 500) (sd
    0.013). The mapped roads (world.paths, hence the tracker's table) are those of an exact map,
    and so is the world with sigma 0."""
    sigma, L = 4.0, 500.0
    w = build_world(_long_road_scenario(sigma, L))
    exact = build_world(_long_road_scenario(0.0, L))
    path = w.paths[0]
    s_true = w.truth_road_state[:, 0, 0]
    mapped, tangent = path.geometry(s_true)
    off = w.truth_en_m[:, 0] - mapped
    along = np.einsum("ki,ki->k", off, tangent)
    lateral = np.einsum("ki,ki->k", off, path.normal(s_true))
    assert np.abs(along).max() < 1e-9
    np.testing.assert_allclose(lateral, w.truth_map_offset_m[:, 0], rtol=0, atol=1e-9)
    moving = np.flatnonzero(np.diff(s_true) > 0)  # every dwell: the target drives to the end
    assert moving.size == s_true.size - 1 and np.allclose(np.diff(s_true), 60.0)
    n = lateral.size
    assert abs(lateral.std() / sigma - 1.0) < 0.05, lateral.std()
    phi = np.exp(-60.0 / L)
    assert 4 * bartlett_sd(phi, 1, n) < 0.012 and 4 * bartlett_sd(phi, 8, n) < 0.055
    assert abs(autocorrelation(lateral, 1) - phi) < 0.012, autocorrelation(lateral, 1)
    assert abs(autocorrelation(lateral, 8) - np.exp(-480.0 / L)) < 0.05, autocorrelation(lateral, 8)
    # the map is the same; the truth velocity stays along the mapped tangent
    np.testing.assert_array_equal(exact.truth_ven_mps, w.truth_ven_mps)
    np.testing.assert_array_equal(exact.truth_road_state, w.truth_road_state)
    assert not exact.truth_map_offset_m.any()
    np.testing.assert_array_equal(exact.truth_en_m[:, 0], mapped)


def test_table_cross_road_derivative_is_the_ground_jacobian_times_the_normal():
    """RoadTable.dX_dn at every sample == J (-t_n, t_e) with J = GroundFrame.ground's Jacobian
    there (hilly terrain, two roads with bends), to 1e-12 m/m; the normal is unit and
    perpendicular to the tangent; ``lateral`` interpolates it like ``evaluate``."""
    frame = api.prepare(api.load_scenario(api.DEFAULT_SCENARIO)).frame
    paths = (build_road_path((-3000.0, -2000.0), np.radians(30.0),
                             [(1500.0, 15.0, np.pi / 2), (800.0, 20.0, -2.0), (1200.0, 10.0, 0.0)], 50.0, 1.5),
             build_road_path((2000.0, 3000.0), np.radians(200.0),
                             [(600.0, 8.0, -np.pi / 3), (900.0, 12.0, np.pi), (700.0, 12.0, 0.0)], 120.0, 0.8))
    table = tabulate_roads(paths, frame, ds_m=2.0)
    _, _, J = frame.ground(table.en, jacobian=True)
    t = table.tangent_en
    np.testing.assert_allclose(table.dX_dn, np.einsum("nij,nj->ni", J, np.stack([-t[:, 1], t[:, 0]], -1)),
                               rtol=0, atol=1e-12)
    for p in paths:
        s = np.linspace(0.0, p.length_m, 101)
        nrm, tan = p.normal(s), p.geometry(s)[1]
        np.testing.assert_allclose(np.linalg.norm(nrm, axis=-1), 1.0, atol=1e-14)
        np.testing.assert_allclose(np.einsum("ki,ki->k", nrm, tan), 0.0, atol=1e-14)
    assert table.stacked.shape[1] == 16
    np.testing.assert_array_equal(table.stacked[:, 13:16], table.dX_dn)
    road = np.array([0, 1, 1])
    s = np.array([101.0, 7.3, 5000.0])  # the last beyond the end: clipped
    g = table.offset[road] + np.minimum(np.floor(np.minimum(s, table.length_m[road]) / 2.0).astype(int),
                                        table.count[road] - 2)
    f = (np.minimum(s, table.length_m[road]) / 2.0 - (g - table.offset[road]))[:, None]
    np.testing.assert_allclose(table.lateral(road, s), table.dX_dn[g] + f * (table.dX_dn[g + 1] - table.dX_dn[g]),
                               rtol=1e-14, atol=1e-15)
