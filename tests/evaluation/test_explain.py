"""Tests for core.evaluation.explain and core.evaluation.spikes (the numbers the Teaching panel shows).

Where the expected values come from:
- the OU step: the closed form F = exp(-dt/tau), step sigma = sigma sqrt(1 - exp(-2 dt/tau)), by
  hand at the paper's values (exp(-3/300) = 0.990049834, 2 mrad sqrt(1 - exp(-0.02)) = 0.28143 mrad);
- bias_comp's sigmas: by hand (sqrt(6^2 + 6^2 + 2.5^2) = 8.8459 m, sqrt(2^2 + 2^2 + 0.025^2) =
  2.82854 mrad), and the filter's own inflation R + diag(H_b Sigma_b H_b') with H_b from
  ``core.models.measurement.measure`` at a point D away on the sensor's horizontal plane;
- one dwell of the bias EKF: the filter's stored posterior (core's information-form
  ``bias_step``), filterpy's ``predict`` / ``update`` (Joseph form) on the same prior, innovation
  and H, H_b and H_f against central differences of ``measure`` (over the bias, and over the
  fiducial's ground point through ``frame.ground``), the fiducial count against the filter's;
- the spike finder: a synthetic curve with planted spikes; the spikes of a result at the
  scenario's speed changes (a leg ends at length / speed after the start) and none in the same
  scenario at constant speed;
- the azimuth effect: a simulation with only an azimuth bias (ignore against no_bias).
"""
import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import predict as fp_predict
from filterpy.kalman import update as fp_update

from core import api
from core.estimation.parameters import bias_prior
from core.evaluation import explain as E
from core.evaluation import spikes as SP
from core.models.measurement import measure

CYCLE_MODES = ["no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks", "surveyed+tracks", "surveyed@coupled"]
RUNS = 5


@pytest.fixture(scope="module")
def scn():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def res(scn):
    return api.run(scn, CYCLE_MODES, runs=RUNS, seed=1)


def test_the_facade_exports_the_explanations():
    for name in ("bias_cycle", "BiasCycle", "cycle_modes", "settings_numbers", "SettingsNumbers", "bias_comp_sigmas",
                 "ground_displacement_m", "azimuth_effect", "AzimuthEffect", "detect_spikes", "Spike",
                 "SPIKE_MIN_RATIO", "added_in_quadrature_m", "REFERENCE_MODES"):
        assert name in api.__all__, name
    assert api.bias_cycle is E.bias_cycle and api.detect_spikes is SP.detect_spikes


# ----------------------------------------------------------------------------- the settings

def test_the_ou_steps_are_the_closed_form(scn):
    nums = E.settings_numbers(scn)
    assert nums.revisit_s == 3.0 and nums.standoff_m == 100e3
    step = {s.label: s for s in nums.ou}
    assert step["azimuth"].transition == pytest.approx(0.990049834, rel=1e-9)
    assert step["azimuth"].step_sigma == pytest.approx(0.28143e-3, rel=1e-4)
    for s in nums.ou:
        assert s.transition == pytest.approx(math.exp(-s.dt_s / s.tau_s), rel=1e-14)
        assert s.step_sigma == pytest.approx(s.sigma * math.sqrt(1 - math.exp(-2 * s.dt_s / s.tau_s)), rel=1e-12)
        assert s.revisits == pytest.approx(s.tau_s / 3.0)
    slower = E.settings_numbers(api.with_overrides(scn, **{"bias.azimuth_tau_s": 600.0}))
    assert {s.label: s for s in slower.ou}["azimuth"].transition == pytest.approx(math.exp(-3 / 600), rel=1e-14)


def test_bias_comp_sigmas_by_hand(scn):
    r, a = E.bias_comp_sigmas(scn)
    assert r == pytest.approx(math.sqrt(6**2 + 6**2 + 2.5**2), rel=1e-12)  # 8.8459 m
    assert a == pytest.approx(1e-3 * math.sqrt(2**2 + 2**2 + 0.025**2), rel=1e-12)  # 2.82854 mrad
    r0, _ = E.bias_comp_sigmas(api.with_overrides(scn, **{"bias.range_sigma_m": 0.0}))
    assert r0 == pytest.approx(math.sqrt(6**2 + 2.5**2), rel=1e-12)  # 6.5 m
    nums = E.settings_numbers(scn)
    assert (nums.bias_comp_range_sigma_m, nums.bias_comp_azimuth_sigma_rad) == (r, a)
    assert nums.platform_azimuth_sigma_rad == pytest.approx(2.5 / 100e3)
    assert nums.platform_sigma_3d_m == pytest.approx(math.sqrt(3 * 2.5**2))


def test_bias_comp_sigmas_are_the_filters_inflation_at_the_standoff(scn):
    """R + diag(H_b Sigma_b H_b') (kernels.steps._inflate_R) at a point D away in the sensor's
    horizontal plane, H_b from the measurement model: the closed form holds there exactly."""
    from core.geometry.geodesy import lla2ecef

    lat, lon, D = 0.6, 0.2, 70e3
    X_s = lla2ecef(np.array([lat, lon, 8000.0]))
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    R_s = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])  # ECEF -> ENU
    sigma_b, _ = bias_prior(scn.bias)
    for bearing in (0.3, 2.0, -1.2):
        X_t = X_s + R_s.T @ np.array([D * math.cos(bearing), D * math.sin(bearing), 0.0])
        _, _, _, db = measure(X_t, np.zeros(3), X_s, R_s, np.zeros(3), np.zeros(5), jacobian=True)
        infl = np.einsum("rc,c,rc->r", db[:2], sigma_b**2, db[:2])
        r, a = E.bias_comp_sigmas(scn, standoff_m=D)
        np.testing.assert_allclose(np.sqrt([scn.noise.range_sigma_m**2 + infl[0],
                                            scn.noise.azimuth_sigma_rad**2 + infl[1]]), [r, a], rtol=1e-9)


def test_ground_displacement_and_quadrature():
    assert E.ground_displacement_m(2e-3, 100e3) == pytest.approx(200.0)  # mrad x km = m
    assert E.ground_displacement_m(2e-3, 100e3) == pytest.approx(100e3 * math.tan(2e-3), rel=2e-6)  # small angle
    assert E.added_in_quadrature_m(3.0, 4.0) == pytest.approx(2.0)  # 3-4-5
    assert E.added_in_quadrature_m(5.0, 0.0) == 0.0


# ----------------------------------------------------------------------------- one dwell of the bias EKF

def test_cycle_modes_are_the_decoupled_estimating_ones(res):
    assert E.cycle_modes(res) == ["surveyed", "non_surveyed", "tracks", "surveyed+tracks"]
    with pytest.raises(ValueError, match="decoupled bias EKF"):
        E.bias_cycle(res, "bias_comp", 100)
    with pytest.raises(ValueError, match="decoupled bias EKF"):
        E.bias_cycle(res, "surveyed@coupled", 100)
    k = api.lesson_dwell(res, "surveyed")
    with pytest.raises(ValueError, match="run = "):
        E.bias_cycle(res, "surveyed", k, run=res.est.bias_P.shape[2])
    first = int(np.flatnonzero(res.world.dwell_sensor == res.world.dwell_sensor[k])[0])
    with pytest.raises(ValueError, match="first of its sensor"):
        E.bias_cycle(res, "surveyed", first)


@pytest.mark.parametrize("mode", ["surveyed", "non_surveyed", "tracks", "surveyed+tracks"])
def test_the_cycle_reproduces_the_filters_posterior(res, mode):
    """Recomputed from the result's stored prior, tracks and reports, the textbook Joseph form and
    the information form both land on the posterior the filter computed (kernels.bias_step)."""
    t = res.times_s
    li = res.mode_names.index(mode)
    for time_s in (450.0, 905.0, 1300.0):
        k = api.lesson_dwell(res, mode, time_s)
        c = E.bias_cycle(res, mode, k)
        assert abs(t[k] - time_s) < 3.1
        assert len(c.fiducials) == res.est.n_fiducials[k, li, 0]
        assert c.posterior_mismatch < 1e-9, c.posterior_mismatch
        sig = np.sqrt(np.diag(c.P_filter))
        assert np.max(np.abs(c.x_post - c.x_filter) / sig) < 1e-7
        assert np.max(np.abs(c.x_information - c.x_filter) / sig) < 1e-7
        np.testing.assert_allclose(c.P_information, c.P_post, rtol=0, atol=1e-9 * np.abs(c.P_post).max())
        assert c.nis == pytest.approx(c.nis_filter, rel=1e-7)
        assert np.linalg.eigvalsh(c.P_prior - c.P_post).max() > 0  # the update did something
        assert np.all(np.isfinite(c.S)) and np.all(np.isfinite(c.K))


def test_the_cycle_against_filterpy(res, scn):
    """The OU prediction and the stacked update against filterpy's procedural predict / update."""
    mode = "surveyed+tracks"
    c = E.bias_cycle(res, mode, api.lesson_dwell(res, mode))
    sigma = np.maximum([2.5, 2.5, 2.5, 6.0, 2e-3], [1e-6] * 4 + [1e-9])  # the paper's [bias], floored
    tau = np.array([120.0, 120.0, 120.0, 500.0, 300.0])
    F = np.diag(np.exp(-c.dt_s / tau))
    Q = np.diag(sigma**2 * (1 - np.exp(-2 * c.dt_s / tau)))
    x_pred, P_pred = fp_predict(c.x_prev, c.P_prev, F, Q)
    np.testing.assert_allclose(c.x_prior, x_pred, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.P_prior, P_pred, rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(c.Phi, np.diag(F), rtol=1e-14)
    x, P, y, K, S, _ = fp_update(c.x_prior, c.P_prior, c.y + c.H_b @ c.x_prior, c.B, c.H_b, return_all=True)
    np.testing.assert_allclose(c.S, S, rtol=1e-10)
    np.testing.assert_allclose(c.K, K, rtol=1e-8, atol=1e-12 * np.abs(K).max())
    np.testing.assert_allclose(c.x_post, x, rtol=1e-9, atol=1e-9 * np.abs(x).max())
    np.testing.assert_allclose(c.P_post, P, rtol=1e-8, atol=1e-10 * np.abs(P).max())
    assert c.nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-9)


def test_the_fiducials_jacobians_are_central_differences(res):
    """H_b = dz/d(bias) and H_f = dz/d(e, n) of each fiducial, by central differences of measure."""
    mode = "surveyed+tracks"
    k = api.lesson_dwell(res, mode)
    c = E.bias_cycle(res, mode, k)
    w, meas, est = res.world, res.meas, res.est
    li = res.mode_names.index(mode)
    X_s, R_s = w.sensor_ecef[k], w.sensor_R_enu_ecef[k]

    def z(X, bias):
        return measure(X, np.zeros(3), X_s, R_s, np.zeros(3), bias)[:2]

    kinds = set()
    for f in c.fiducials:
        j = w.target_names.index(f.name)
        en = meas.survey_en_m[0, j] if f.kind == "surveyed" else est.track_en[k, li, 0, j]
        kinds.add(f.kind)
        X = w.frame.ground(np.asarray(en, float))[0]
        steps = np.array([1e-3, 1e-3, 1e-3, 1e-3, 1e-8])
        Hb = np.stack([(z(X, c.x_prior + h * e) - z(X, c.x_prior - h * e)) / (2 * h)
                       for h, e in zip(steps, np.eye(5), strict=True)], axis=-1)
        np.testing.assert_allclose(f.H_b, Hb, rtol=1e-6, atol=1e-9)
        Hf = np.stack([(z(w.frame.ground(en + 0.01 * e)[0], c.x_prior) - z(w.frame.ground(en - 0.01 * e)[0], c.x_prior))
                       / 0.02 for e in np.eye(2)], axis=-1)
        np.testing.assert_allclose(f.H_f, Hf, rtol=1e-5, atol=1e-10)
        zb = meas.z_biased[k, 0, j, :2]
        y_ref = zb - z(X, c.x_prior)
        y_ref[1] = (y_ref[1] + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(f.y, y_ref, rtol=0, atol=1e-9)
    assert kinds == {"surveyed", "moving-target track"}


def test_the_innovation_sigmas_split_S(res):
    c = E.bias_cycle(res, "surveyed", api.lesson_dwell(res, "surveyed"))
    for i in range(len(c.fiducials)):
        total, bias, fid, noise = c.innovation_sigmas(i)
        np.testing.assert_allclose(total**2, np.diag(c.S)[2 * i:2 * i + 2], rtol=1e-12)
        np.testing.assert_allclose(total**2, bias**2 + fid**2 + noise**2, rtol=1e-12)
        np.testing.assert_allclose(noise, [6.0, 2e-3], rtol=1e-12)  # the scenario's white noise
        np.testing.assert_allclose(fid, [0.5, 0.5 / 100e3], rtol=0.2)  # 0.5 m survey: ~0.5 m, ~0.5 m / rho
    np.testing.assert_allclose(c.sigmas("prior") ** 2, np.diag(c.P_prior), rtol=1e-12)


# ----------------------------------------------------------------------------- spikes

def test_spike_indices_finds_planted_spikes():
    """A flat curve (1 m +- 2 %) with spikes planted at 200 s (5x) and 206 s (4x, merged into the
    first), 600 s (3x), a bump of 1.5x at 800 s (below 2x the median: not a spike) and NaN gaps."""
    t = np.arange(0.0, 1000.0, 3.0)
    rng = np.random.default_rng(4)
    curve = 1.0 + 0.02 * rng.standard_normal(t.size)
    i200, i206, i600, i800 = (int(np.argmin(np.abs(t - x))) for x in (200.0, 206.0, 600.0, 800.0))
    curve[i200], curve[i206], curve[i600], curve[i800] = 5.0, 4.0, 3.0, 1.5
    curve[10:20] = np.nan
    assert SP.spike_indices(curve, t) == [i200, i600]
    assert SP.spike_indices(np.full(4, 1.0), t[:4]) == []  # too few samples
    assert SP.spike_indices(1.0 + 0.02 * rng.standard_normal(t.size), t) == []  # noise alone


def test_heading_change_is_the_integral_of_the_rate():
    t = np.linspace(0.0, 10.0, 11)
    assert SP.heading_change_rad(np.full(11, 0.01), t, 0, 10) == pytest.approx(0.1)
    assert SP.heading_change_rad(0.01 * t, t, 0, 10) == pytest.approx(0.5)  # trapezoid exact for a line
    assert SP.heading_change_rad(np.ones(11), t, 5, 5) == 0.0


def leg_end_times_s(target) -> list[float]:
    """When a target finishes each leg but the last, from the scenario (start at 0 s, each leg
    length / speed; the speed ramps and bends take a few seconds, ignored here)."""
    t, out = 0.0, []
    for leg in target.legs[:-1]:
        t += leg.length_m / leg.speed_mps
        out.append(t)
    return out


def test_spikes_are_found_at_the_speed_changes_and_named_so(res, scn):
    spikes = SP.detect_spikes(res)
    assert [s.t_s for s in spikes] == sorted(s.t_s for s in spikes)
    t3 = [tg for tg in scn.targets if tg.name == "target-3"][0]
    ends = leg_end_times_s(t3)  # 600 s and 808.3 s
    assert ends == pytest.approx([600.0, 600.0 + 2500.0 / 12.0])
    for end in ends:
        near = [s for s in spikes if s.target == "target-3" and 0 <= s.t_s - end <= 20]
        assert len(near) == 1, (end, spikes)
        sp = near[0]
        assert sp.cause == "speed change" and sp.peak_m > 2 * sp.median_m and sp.reference_mode == "no_bias"
        assert abs(sp.along_mean_m) > 3 and sp.across_rms_m < 0.1  # along the road only
        # in every mode, no_bias included: at least half the reference's rise above its median
        assert min(sp.excess_m.values()) > max(0.5 * sp.excess_m["no_bias"], 2.0), sp.excess_m
        assert sp.manoeuvre[0] <= sp.t_s and sp.speed_before_mps != pytest.approx(sp.speed_after_mps, abs=0.5)


def test_a_target_at_constant_speed_has_no_spike(scn):
    """The counterfactual: the same roads and bends at 10 m/s throughout give no spike."""
    targets = tuple(dataclasses.replace(tg, legs=tuple(dataclasses.replace(leg, speed_mps=10.0) for leg in tg.legs))
                    for tg in scn.targets)
    flat = api.run(dataclasses.replace(scn, targets=targets), ["no_bias"], runs=RUNS, seed=1)
    assert SP.detect_spikes(flat) == []


# ----------------------------------------------------------------------------- the azimuth bias on a road track

def test_the_azimuth_sensitivity_matches_a_simulation(scn):
    """Only an azimuth bias (20 mrad), ignore against no_bias: the tracks move by the shift the
    geometry predicts per mrad of the true azimuth bias (within 30 %: linearised, two sensors)."""
    only_az = api.with_overrides(scn, **{"bias.range_sigma_m": 0.0, "bias.platform_sigma_m": 0.0,
                                        "bias.azimuth_sigma_mrad": 20.0})
    r = api.run(only_az, ["no_bias", "ignore"], runs=RUNS, seed=1)
    t, mi = r.times_s, r.world.mover_index
    win = (t >= r.window()[0]) & (t <= r.window()[1])
    moved = np.linalg.norm(r.est.track_en[win][:, 1][:, :, mi] - r.est.track_en[win][:, 0][:, :, mi], axis=-1)
    theta_mrad = 1e3 * np.sqrt(np.mean(r.meas.bias_true[win][..., 4] ** 2))
    measured = np.sqrt(np.nanmean(moved**2)) / theta_mrad
    effect = E.azimuth_effect(r)
    assert effect.m_per_mrad == pytest.approx(measured, rel=0.3), (effect.m_per_mrad, measured)
    assert effect.m_per_mrad < 0.5  # m per mrad, against 100 m per mrad across the line of sight
    assert effect.shift_m(2e-3) == pytest.approx(2 * effect.m_per_mrad)
    assert effect.sigma_range_m == 6.0 and effect.sigma_azimuth_mrad == pytest.approx(2.0)
    inflated = E.azimuth_effect(r, inflated=True)
    assert inflated.sigma_range_m == pytest.approx(E.bias_comp_sigmas(only_az)[0])
    assert 0 <= effect.azimuth_share <= 1 and 0 <= effect.alpha_range_deg[0] <= effect.alpha_median_deg <= 90
