"""Racetrack orbits and the paper scenario's geometry (paper Sec. 5).

Expected values: the racetrack's own definition (constant speed, legs of leg_length_m joined
by half circles of turn_radius_m, period 2L/v + 2 pi rho / v) and the paper's description of
EDS1 (two sensors ~100 km stand-off, ~30 deg apart, 3 s updates, one in a turn 900-1000 s).
"""
import numpy as np
import pytest

from core import api
from core.geometry.platforms import Racetrack, dwell_schedule, sample_platform


def orbit(clockwise=True):
    return Racetrack(bearing_rad=np.radians(160.0), standoff_m=100e3, altitude_m=9000.0, speed_mps=100.0,
                     leg_length_m=50e3, turn_radius_m=3000.0, clockwise=clockwise, mid_leg_time_s=0.0)


@pytest.mark.parametrize("clockwise", [True, False])
def test_racetrack_is_flown_at_constant_speed_and_closes(clockwise):
    o = orbit(clockwise)
    t = np.arange(0.0, o.period_s, 0.05)
    en, turn = o.horizontal(t)
    assert np.isfinite(en).all()
    step = np.linalg.norm(np.diff(en, axis=0), axis=-1)
    # chord of an arc of 5 m at radius 3 km differs from the arc by ~1e-6 m
    np.testing.assert_allclose(step, 100.0 * 0.05, rtol=1e-6)
    np.testing.assert_allclose(o.horizontal(np.array([o.period_s]))[0][0], en[0], atol=1e-6)
    # in a turn for 2 * pi rho / v of every period
    np.testing.assert_allclose(turn.mean(), 2 * np.pi * 3000.0 / (2 * 50e3 + 2 * np.pi * 3000.0), atol=1e-3)


def test_inner_leg_is_perpendicular_to_the_bearing_at_the_standoff():
    o = orbit()
    en, turn = o.horizontal(np.array([0.0, 100.0]))
    assert not turn.any()
    u_out = np.array([np.sin(np.radians(160.0)), np.cos(np.radians(160.0))])
    np.testing.assert_allclose(en[0], 100e3 * u_out, atol=1e-6)  # mid-leg at t = mid_leg_time_s
    np.testing.assert_allclose((en[1] - en[0]) @ u_out, 0.0, atol=1e-6)
    # clockwise seen from above: the region (origin) is on the aircraft's left on the inner leg
    v = en[1] - en[0]
    to_region = -en[0]
    assert v[0] * to_region[1] - v[1] * to_region[0] > 0


def test_reported_velocity_is_the_derivative_of_position():
    o = orbit()
    origin = np.array([np.radians(35.6), np.radians(-117.6), 0.0])
    p = sample_platform(o, origin, np.array([10.0, 10.5]))
    # the aircraft flies at speed_mps; what is left (1e-4) is the tangent plane's own scale
    # 100 km from its origin, where it lies ~0.8 km above the ellipsoid
    np.testing.assert_allclose(np.linalg.norm(p.vel_ecef, axis=-1), 100.0, rtol=3e-4)
    np.testing.assert_allclose((p.ecef[1] - p.ecef[0]) / 0.5, 0.5 * (p.vel_ecef[0] + p.vel_ecef[1]), atol=1e-3)
    np.testing.assert_allclose(p.lla[:, 2], 9000.0)


def test_dwell_schedule_skips_turns():
    t = dwell_schedule(1.5, 3.0, 0.0, 30.0, lambda tt: (tt > 10) & (tt < 20))
    np.testing.assert_allclose(t, [1.5, 4.5, 7.5, 22.5, 25.5, 28.5])


def test_paper_scenario_geometry():
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    w = api.prepare(scn)
    # 3 s revisit per sensor, interleaved
    for s in (0, 1):
        dt = np.diff(w.dwell_t_s[w.dwell_sensor == s])
        assert np.isclose(dt.min(), 3.0)
    # sensor-2 (index 1) reports nothing in 900-1000 s and is in a turn then; sensor-1 never turns
    t2 = w.dwell_t_s[w.dwell_sensor == 1]
    gap = np.diff(t2).argmax()
    assert 895 <= t2[gap] <= 900 and 1000 <= t2[gap + 1] <= 1005
    t = np.arange(scn.time.track_start_s, scn.time.end_s, 1.0)
    assert not w.orbits[0].horizontal(t)[1].any()
    # stand-off ~100 km and the lines of sight ~30 deg apart while both report (100-900 s)
    tt = np.arange(100.0, 900.0, 10.0)
    (e1, _), (e2, _) = w.orbits[0].horizontal(tt), w.orbits[1].horizontal(tt)
    r1, r2 = np.linalg.norm(e1, axis=-1), np.linalg.norm(e2, axis=-1)
    assert 95e3 < r1.min() and r1.max() < 130e3 and 95e3 < r2.min() and r2.max() < 130e3
    sep = np.degrees(np.arccos(np.sum(e1 * e2, axis=-1) / (r1 * r2)))
    assert 25.0 < sep.min() and sep.max() < 40.0, (sep.min(), sep.max())
