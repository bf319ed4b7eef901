"""The road trackers' IMM derived from the scripted targets (filters.target_filter.road_motion_design).

Expected values by hand from the paper file's legs (scenarios/paper_eds1.toml): speed changes
10->12, 12->8 (target-1), 14->7, 7->11 (target-2), 10->12, 12->9 (target-3), all at 0.5 m/s^2,
so ramps of 4, 8, 14, 8, 4, 6 s (mean 44/6 s); two sensors at 3 s revisit, an update every 1.5 s.
The entry rate's share (0.3) is filters.target_filter.INFLOW_SHARE, a measured trade (its docstring).
The coasting rate: the six ramps over the legs' time, sum of length / speed over the nine legs.

The coasting noise's closed form (docs/consistency.md): ramps of acceleration a and duration T_r
starting at rate lambda at uniformly random times add, after T s without a report, the speed
variance lambda a^2 T^3 / 3 while T < T_r (lambda a^2 (T_r^3 / 3 + T_r^2 (T - T_r)) after); the
tests integrate the per-step PSD over a constructed gap and compare.
"""
import dataclasses

import numpy as np
import pytest

from core import api
from core.filters.target_filter import QUIET_Q_M2PS3, coast_psd, cv_predict, road_motion_design


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


def test_the_design_by_hand(paper):
    d = road_motion_design(paper.targets, 1.5)
    T = 44.0 / 6.0
    assert d["quiet_q_m2ps3"] == QUIET_Q_M2PS3
    assert d["manoeuvre_q_m2ps3"] == pytest.approx(0.25 * T, rel=1e-12)  # mean of a^2 T over the ramps
    assert d["manoeuvre_to_quiet_prob"] == pytest.approx(1.5 / T, rel=1e-12)
    assert d["quiet_to_manoeuvre_prob"] == pytest.approx(0.3 * QUIET_Q_M2PS3 / (0.25 * T), rel=1e-12)
    legs_s = ((5000 / 10 + 3500 / 12 + 8000 / 8) + (5500 / 14 + 3000 / 7 + 8000 / 11)
              + (6000 / 10 + 2500 / 12 + 8000 / 9))
    assert d["coast_ramp_rate_per_s"] == pytest.approx(6 / legs_s, rel=1e-12)  # 1.19e-3 per s
    assert d["coast_accel_mps2"] == 0.5
    assert d["coast_ramp_s"] == pytest.approx(T, rel=1e-12)


RATE, A, RAMP = 1.2e-3, 0.5, 7.3  # the paper file's coasting keys
"""The paper file's tracker.coast_* (scenarios/paper_eds1.toml)."""


def _gap(T_end, dt=1.5, t_report=0.0):
    """Steps of dt from a report at t_report to T_end: each step's coasting PSD."""
    t = np.arange(t_report, t_report + T_end + dt / 2, dt)
    q = [coast_psd(np.array([t_report]), t0, t1, RATE, A, RAMP)[0] for t0, t1 in zip(t[:-1], t[1:], strict=True)]
    return t, np.array(q)


@pytest.mark.parametrize("T_end", [3.0, 6.0, 7.5, 30.0, 96.0])
def test_the_speed_variance_over_a_gap_is_the_closed_form(T_end):
    """Integrated over the steps (q dt each), the speed variance from the first missed update at
    T_1 = 1.5 s to T is lambda a^2 (G(T) - G(T_1)), G(T) = T^3 / 3 below T_r and
    T_r^3 / 3 + T_r^2 (T - T_r) above: the closed form, less the first revisit's share (the step
    right after the report adds nothing). Through cv_predict the same: its speed variance
    grows by q dt per step whatever the covariance."""
    t, q = _gap(T_end)
    dt = np.diff(t)
    assert q[0] == 0.0  # the predict right after the report: the normal revisit

    def G(T):
        return T**3 / 3 if T < RAMP else RAMP**3 / 3 + RAMP**2 * (T - RAMP)

    want = RATE * A**2 * (G(T_end) - G(1.5))
    assert np.sum(q * dt) == pytest.approx(want, rel=1e-12)
    if T_end < RAMP:
        assert np.sum(q * dt) == pytest.approx(RATE * A**2 * (T_end**3 - 1.5**3) / 3, rel=1e-12)
    x, P = np.array([0.0, 10.0]), np.diag([25.0, 1.0])
    for step, qk in zip(dt, q, strict=True):
        x, P = cv_predict(x, P, step, qk)
    assert P[1, 1] - 1.0 == pytest.approx(want, rel=1e-9)


def test_the_paper_figures_of_the_design():
    """docs/consistency.md's figures: the PSD lambda a^2 T_r^2 = 0.016 m^2/s^3 once the gap is
    longer than a ramp (T_r), and a 95 s gap (mover-003's on the dense grid) ends at a position
    sigma of about 60 m from a track that was exact at its last report (here: the steps'
    cv_predict, 1.5 s apart, from a zero covariance)."""
    t, q = _gap(96.0)
    late = coast_psd(np.array([0.0]), 90.0, 91.5, RATE, A, RAMP)[0]
    assert late == pytest.approx(RATE * A**2 * RAMP**2, rel=1e-12)  # 0.016 m^2/s^3 beyond T_r
    x, P = np.array([0.0, 10.0]), np.zeros((2, 2))
    for t0, t1, qk in zip(t[:-1], t[1:], q, strict=True):
        x, P = cv_predict(x, P, t1 - t0, qk)
    assert 40.0 < np.sqrt(P[0, 0]) < 80.0


def test_no_coasting_right_after_a_report_nor_with_a_zero_key():
    """A step that starts at or before the track's last report adds nothing; nor does a zero rate,
    acceleration or ramp (the keys' default, off) or a zero step."""
    t_report = np.array([10.0, 11.5, 3.0])
    q = coast_psd(t_report, 11.5, 13.0, RATE, A, RAMP)
    assert q[0] > 0.0 and q[1] == 0.0 and q[2] > q[0]
    for keys in ((0.0, A, RAMP), (RATE, 0.0, RAMP), (RATE, A, 0.0)):
        assert not coast_psd(t_report, 11.5, 13.0, *keys).any()
    assert not coast_psd(t_report, 13.0, 13.0, RATE, A, RAMP).any()


@pytest.mark.parametrize("file", ["paper_eds1.toml", "paper_eds1_clutter.toml", "dense_grid.toml",
                                  "sweeps/variants/dense_010.toml", "sweeps/variants/paper_static10.toml"])
def test_the_shipped_files_carry_the_design_of_their_targets(file):
    """The files' four [tracker] values are the design's, to the two digits they are written with."""
    scn = api.load_scenario(api.DEFAULT_SCENARIO.parent / file)
    dt = min(s.revisit_s for s in scn.sensors) / len(scn.sensors)
    for key, value in road_motion_design(scn.targets, dt).items():
        assert getattr(scn.tracker, key) == pytest.approx(value, rel=0.05), key


def test_no_speed_change_is_refused(paper):
    flat = [dataclasses.replace(t, legs=t.legs[:1]) for t in paper.targets]
    with pytest.raises(ValueError, match="no target changes speed"):
        road_motion_design(flat, 1.5)


def test_a_track_reported_once_per_sensor_revisit_does_not_coast():
    """after_s = 3 s (the paper file's revisit, parameters.coast_after_s): a track reported every
    3 s (one sensor blind to it, dwells every 1.5 s) takes nothing; a longer gap takes the closed
    form from its first step that starts more than 3 s after the report (T_1 = 4.5 s here)."""
    t_report = 0.0
    assert coast_psd(np.array([t_report]), 1.5, 3.0, RATE, A, RAMP, 3.0)[0] == 0.0
    assert coast_psd(np.array([t_report]), 1.5, 3.0, RATE, A, RAMP)[0] > 0.0  # without after_s it would
    t = np.arange(0.0, 30.1, 1.5)
    q = np.array([coast_psd(np.array([t_report]), t0, t1, RATE, A, RAMP, 3.0)[0]
                  for t0, t1 in zip(t[:-1], t[1:], strict=True)])
    assert not q[:3].any() and q[3] > 0.0
    want = RATE * A**2 * ((RAMP**3 / 3 + RAMP**2 * (30.0 - RAMP)) - 4.5**3 / 3)
    assert np.sum(q * np.diff(t)) == pytest.approx(want, rel=1e-12)


def test_the_coasting_noise_starts_a_revisit_and_a_ramp_after_the_last_report(paper):
    """parameters.coast_after_s: the longest sensor revisit plus the ramps' mean duration, both
    from the file (paper: revisit 3 s, coast_ramp_s from road_motion_design)."""
    from core.estimation.parameters import coast_after_s

    revisit = max(s.revisit_s for s in paper.sensors)
    assert coast_after_s(paper) == pytest.approx(revisit + paper.tracker.coast_ramp_s, rel=1e-12)
    assert 10.0 < coast_after_s(paper) < 11.0  # 3 s + 7.3 s (docs/consistency.md)
