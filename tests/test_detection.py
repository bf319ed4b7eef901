"""Detection realism in the simulation: Pd per class, Poisson false alarms, unlabelled reports."""
import numpy as np
import pytest

from core import api
from core.models.measurement import measure
from core.simulation import FALSE_ALARM_MAX_RANGE_RATE_MPS, simulate

CLUTTER = api.SCENARIO_DIR / "paper_eds1_clutter.toml"
RUNS = 6


@pytest.fixture(scope="module")
def clean():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def clutter():
    return api.load_scenario(CLUTTER)


def sim(scn, seed=4):
    return simulate(api.prepare(scn), scn, RUNS, np.random.default_rng(seed))


def test_clean_scenario_has_no_false_reports(clean):
    m = sim(clean)
    assert m.false_z.shape[2] == 0 and not m.false_valid.any()
    assert m.detected[:, :, api.prepare(clean).static_index].all()  # static Pd 1 (file)


def test_clutter_is_drawn_after_everything_else(clean):
    """False alarms come last from the generator: switching them on changes no target report,
    bias or survey draw (so the clean figures stay as they were)."""
    noisy = api.with_overrides(clean, **{"detection.false_alarm_density_per_km2": 0.02})
    a, b = sim(clean), sim(noisy)
    for name in ("z_biased", "z_unbiased", "detected", "bias_true", "survey_en_m"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert b.false_valid.any()


def test_false_alarm_count_is_poisson_with_the_set_density(clutter):
    m = sim(clutter)
    lam = clutter.detection.false_alarm_density_per_km2 * (clutter.terrain.extent_m / 1000.0) ** 2
    counts = m.false_valid.sum(axis=-1).ravel()
    # mean within 5 standard errors of lam; Poisson: variance = mean (within 10 %)
    assert abs(counts.mean() - lam) < 5 * np.sqrt(lam / counts.size)
    assert abs(counts.var() / counts.mean() - 1) < 0.1


def test_false_reports_lie_in_the_region_and_pass_the_notch(clutter):
    m = sim(clutter)
    v = m.false_valid
    half = clutter.terrain.extent_m / 2
    assert np.all(np.abs(m.false_en_m[v]) <= half)
    # the radial speed over the ground: the range-rate less that of the ground point (the
    # platform's motion), from the measurement model
    world = api.prepare(clutter)
    K, R, F = v.shape
    X, _ = world.frame.ground(m.false_en_m)
    ground_rr = measure(X, np.zeros_like(X), world.sensor_ecef[:, None, None], world.sensor_R_enu_ecef[:, None, None],
                        world.sensor_vel_ecef[:, None, None], np.zeros(5))[..., 2]
    rr = np.abs(m.false_z[..., 2] - ground_rr)[v]
    assert np.all((rr >= clutter.detection.mdv_mps) & (rr <= FALSE_ALARM_MAX_RANGE_RATE_MPS))
    assert np.abs(ground_rr[v]).max() > 10.0  # the platform's motion is in it
    assert np.isnan(m.false_z[~v]).all()
    # the range of a false report is the distance from the sensor to its ground point, ~100 km
    assert 8e4 < np.median(m.false_z[..., 0][v]) < 1.5e5


def test_probability_of_detection_per_class(clean):
    scn = api.with_overrides(clean, **{"detection.static_probability": 0.5, "detection.probability": 0.8})
    world = api.prepare(scn)
    m = sim(scn)
    n_static = m.detected[:, :, world.static_index].size
    rate_static = m.detected[:, :, world.static_index].mean()
    assert abs(rate_static - 0.5) < 5 * np.sqrt(0.25 / n_static)
    # movers: Pd times the share of dwells they are outside the MDV notch (the clean file's
    # detections, with Pd 1, are exactly the visible ones)
    visible = sim(clean).detected[:, :, world.mover_index]
    rate_movers = m.detected[:, :, world.mover_index][visible].mean()
    assert abs(rate_movers - 0.8) < 5 * np.sqrt(0.16 / visible.sum())


def test_reports_as_the_tracker_sees_them(clutter):
    m = sim(clutter)
    k = 200
    z, valid, label = m.dwell_reports(k)
    T = m.detected.shape[2]
    assert z.shape[1] == T + m.false_z.shape[2]
    assert ((label == -1) & valid).sum() == m.false_valid[k].sum()
    t_rep = valid & (label >= 0)
    np.testing.assert_array_equal(t_rep[:, :T], m.detected[k])
    np.testing.assert_array_equal(z[:, :T][m.detected[k]], m.z_biased[k][m.detected[k]])


def test_measurements_csv_marks_false_reports(clutter):
    res = api.run(clutter, ["no_bias"], runs=1, seed=2)
    df = res.measurements_frame(0)
    false = df[df["target"] == ""]
    assert len(false) == res.meas.false_valid[:, 0].sum() > 0
    assert false["target_lat_deg"].isna().all() and false["range_m"].notna().all()
    assert (df["time_s"].diff().dropna() >= 0).all()


def test_detection_values_are_checked(clean):
    with pytest.raises(api.ScenarioError, match=r"detection\.false_alarm_density_per_km2 = -1.0"):
        api.with_overrides(clean, **{"detection.false_alarm_density_per_km2": -1.0})
    with pytest.raises(api.ScenarioError, match=r"detection\.static_probability"):
        api.with_overrides(clean, **{"detection.static_probability": 0.0})
