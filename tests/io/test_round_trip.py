"""The round trip of issue 26 item 4: ``export-4607`` then ``run --dwells FILE --survey
FILE.survey.toml --association oracle`` gives the bias estimates of the direct
``run --runs 1 --seed N``, to within what the format's quantisation explains.

Where the expected values come from: the direct run (``api.run``) is the oracle. The file
changes the measurements only by its quantisation (measured here, seed 3, paper scenario: range
0.041 m, azimuth 7.7e-8 rad, range rate 0.0096 m/s per report; the sensor position 4 mm, its
velocity 4 mm/s). The range step dominates: D32.6 sends the report's height in whole metres,
seen along a line of sight at a 4-6 deg depression, so up to 0.5 m x sin(6 deg) = 0.05 m, 0.9 %
of the 6 m range sigma. Through filters whose gains are below one the bias estimates move by a
fraction of that: measured, max over dwells, modes, sensors and components of |difference| /
bias sigma = 0.0060 at seed 3 (0.0087 at seed 1, 0.0121 at seed 2; always ``tracks``' range bias;
``python -m core.commands.dwells --seed N``). The tolerance, 0.02, is that
0.9 % range step twice over, with room: a quantisation-sized change, far below the 1-sigma
changes a wrong mapping (a sign, a frame, a time offset) makes.
"""
from __future__ import annotations

import numpy as np
import pytest

from core import api
from core.io import read_4607
from core.scenario import scenario_to_dict
from core.simulation import simulate

MODES = "surveyed,non_surveyed,tracks,surveyed@coupled"
SEED = 3
TOLERANCE_SIGMA = 0.02
"""Largest |recorded - direct| bias estimate, in units of the direct run's bias sigma (module docstring)."""


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def exported(paper, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "paper.4607"
    path, survey = api.export_4607(paper, SEED, out)
    return path, survey


def _bias_difference_sigma(recorded, direct) -> np.ndarray:
    """(L, 5) max over dwells and sensors of |recorded - direct| / direct sigma."""
    rel = np.abs(recorded.est.bias_est - direct.est.bias_est) / direct.est.bias_sigma
    assert not np.isnan(rel).any()
    return rel[:, :, 0].max(axis=(0, 2))


def test_the_file_holds_the_run_within_the_quantisation(paper, exported):
    path, survey = exported
    world = api.prepare(paper)
    meas = simulate(world, paper, 1, np.random.default_rng(SEED))
    mission = api.load_dwells([path], paper, survey=survey)
    w, m = mission.world, mission.meas
    np.testing.assert_array_equal(w.dwell_t_s, world.dwell_t_s)  # 1 ms steps; the dwells are at multiples of 1.5 s
    np.testing.assert_array_equal(w.dwell_sensor, world.dwell_sensor)
    np.testing.assert_array_equal(m.detected, meas.detected)
    assert np.max(np.abs(w.sensor_ecef - world.sensor_ecef)) < 0.01  # SA32/BA32 5 mm, altitude 1 cm
    dz = np.where(meas.detected[..., None], m.z_biased - meas.z_biased, 0.0)
    dz[..., 1] = np.angle(np.exp(1j * dz[..., 1]))
    worst = np.abs(dz).reshape(-1, 3).max(axis=0)
    assert worst[0] < 0.5 * np.sin(np.radians(6.0)) + 0.02  # D32.6's 1 m height step along the line of sight
    assert worst[1] < 2 * 5.2e-3 / 90e3  # the SA32/BA32 half steps at both ends, over ~100 km
    assert worst[2] < 0.005 + 100 * np.pi / 2**16 + 0.0005 + 0.05 * np.sin(np.radians(6.0))  # D32.7, D15, D16, D17
    assert worst[0] > 0.01  # the height step is seen: the test measures something
    si = world.static_index  # surveyed: the static movers; the movers' rows are NaN
    np.testing.assert_allclose(m.survey_en_m[:, si], meas.survey_en_m[:, si], atol=1e-6)
    assert np.all(np.isnan(m.survey_en_m[:, world.mover_index]))
    assert np.all(np.isnan(m.z_unbiased)) and np.all(np.isnan(m.bias_true))
    assert mission.scenario.noise == paper.noise  # the reports' sigmas agree with the scenario's to the field steps


def test_round_trip_gives_the_direct_run_s_bias_estimates(paper, exported):
    path, survey = exported
    recorded = api.run_recorded(api.load_dwells([path], paper, survey=survey), MODES, association="oracle")
    direct = api.run(paper, MODES, runs=1, seed=SEED)
    rel = _bias_difference_sigma(recorded, direct)
    assert rel.max() < TOLERANCE_SIGMA, dict(zip(recorded.mode_names, rel.max(axis=1), strict=True))
    assert rel.max() > 0  # quantised: not the same measurements


def test_a_single_platform_file_estimates_its_sensor_s_biases_from_its_surveyed_points(paper, tmp_path):
    data = scenario_to_dict(paper)
    one = api.with_overrides(paper, sensors=data["sensors"][:1])
    path, survey = api.export_4607(one, SEED, tmp_path / "one.4607")
    assert list(read_4607(path).platforms) == ["sensor-1"]
    mission = api.load_dwells([path], paper, survey=survey)  # the two-sensor scenario: the file says one
    assert mission.world.sensor_names == ("sensor-1",)
    recorded = api.run_recorded(mission, "surveyed", association="oracle")
    direct = api.run(one, "surveyed", runs=1, seed=SEED)
    assert recorded.est.bias_est.shape[3] == 1
    assert _bias_difference_sigma(recorded, direct).max() < TOLERANCE_SIGMA
