"""The observability report (core/evaluation/observability.py): eigen-directions of the bias information."""
import numpy as np
import pandas as pd
import pytest

from core import api
from core.evaluation.observability import COLUMNS, bias_directions, line_of_sight_basis, observability_frame

LOS = np.array([0.0, 100e3, -10e3])  # looking north, 100 km, from 10 km up
ALONG, ACROSS, UP = line_of_sight_basis(LOS)[0]
PAPER_SIGMA = np.array([2.5, 2.5, 2.5, 6.0, 2e-3])


def _vec(platform=(0.0, 0.0, 0.0), r=0.0, theta=0.0):
    v = np.concatenate([platform, [r, theta]])
    return v / np.linalg.norm(v)


# five orthonormal directions of the whitened bias space and their posterior / prior ratios
CONSTRUCTED = [  # (ratio, vector, words the description must hold)
    (1.0, _vec(platform=UP), ["platform up offset"]),
    (0.8, _vec(platform=ALONG, r=1.0), ["range bias", " plus ", "along the line of sight"]),
    (0.5, _vec(platform=ACROSS), ["platform offset across the line of sight"]),
    (0.3, _vec(platform=-ALONG, r=1.0), ["range bias minus platform offset along the line of sight"]),
    (0.1, _vec(theta=1.0), ["azimuth bias"]),
]


def _posterior(sigma):
    Pw = sum(ratio**2 * np.outer(v, v) for ratio, v, _ in CONSTRUCTED)
    return Pw * np.outer(sigma, sigma)


def test_line_of_sight_basis_is_along_left_and_up():
    B, rho_h = line_of_sight_basis(LOS)
    assert np.allclose(B @ B.T, np.eye(3))
    assert rho_h == pytest.approx(100e3)
    assert np.allclose(ACROSS, [-1.0, 0.0, 0.0])  # left of a northward look: west
    assert UP[2] > 0.99 and UP[1] > 0  # mostly up, tilted towards the region by the depression


@pytest.mark.parametrize("sigma", [np.ones(5), PAPER_SIGMA])
def test_constructed_covariance_gives_its_ratios_and_directions(sigma):
    dirs = bias_directions(_posterior(sigma), sigma, LOS)
    assert [d.sigma_ratio for d in dirs] == pytest.approx([c[0] for c in CONSTRUCTED])
    for d, (_, v, _) in zip(dirs, CONSTRUCTED, strict=True):
        assert abs(d.vector @ v) == pytest.approx(1.0)
        assert np.linalg.norm(d.vector) == pytest.approx(1.0)
        assert d.weights[np.argmax(np.abs(d.weights))] > 0  # sign fixed: leading component positive


def test_descriptions_name_the_right_components():
    dirs = bias_directions(_posterior(np.ones(5)), np.ones(5), LOS)
    for d, (_, _, words) in zip(dirs, CONSTRUCTED, strict=True):
        for w in words:
            assert w in d.description, (w, d.description)
    assert dirs[0].description.startswith("platform up offset (normal to the line of sight) (+1.00)")
    assert "unobservable at this geometry" in dirs[0].description
    assert not any("unobservable" in d.description for d in dirs[1:])
    assert dirs[4].description.startswith("azimuth bias (+1.00)")
    assert "azimuth bias" not in dirs[1].description and "range bias" not in dirs[2].description
    # weights in the description components: range, azimuth, along, across, up
    assert np.allclose(dirs[1].weights, np.array([1, 0, 1, 0, 0]) / np.sqrt(2))
    assert np.allclose(dirs[3].weights, np.array([1, 0, -1, 0, 0]) / np.sqrt(2))
    assert np.allclose(dirs[2].weights, [0, 0, 0, 1, 0])


def test_report_shift_is_zero_where_range_and_azimuth_cannot_see_the_bias():
    sigma = PAPER_SIGMA
    # (range bias + LOS offset) with equal metres: the range does not change
    v = np.concatenate([ALONG * 6.0 / sigma[:3], [1.0, 0.0]])
    P = np.diag([1e-6] * 5) + 0.25 * np.outer(v, v) / (v @ v)  # one direction of ratio ~0.5, the rest ~0
    d = bias_directions(P * np.outer(sigma, sigma), sigma, LOS)[0]
    assert d.sigma_ratio == pytest.approx(0.5, abs=1e-5)
    assert np.allclose(d.report_shift_m, 0.0, atol=1e-9)
    assert "platform offset along the line of sight plus range bias" in d.description
    az = bias_directions(np.diag(sigma**2), sigma, LOS)  # the prior itself: every ratio 1
    assert [x.sigma_ratio for x in az] == pytest.approx([1.0] * 5)
    shifts = {x.description.split(" (")[0]: x.report_shift_m for x in az}
    assert shifts["azimuth bias"] == pytest.approx([0.0, 100e3 * 2e-3])


def test_error_ratio_is_the_rms_error_along_each_direction():
    sigma = np.ones(5)
    vs = [c[1] for c in CONSTRUCTED]
    errors = np.stack([2 * vs[3], -2 * vs[3], 0.5 * vs[0], -0.5 * vs[0]])
    dirs = bias_directions(_posterior(sigma), sigma, LOS, errors)
    assert [d.error_ratio for d in dirs] == pytest.approx([np.sqrt(0.125), 0, 0, np.sqrt(2), 0], abs=1e-12)
    assert np.isnan(bias_directions(_posterior(sigma), sigma, LOS)[0].error_ratio)


@pytest.fixture(scope="module")
def paper():
    res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("surveyed", "non_surveyed", "tracks"), runs=2, seed=1)
    return observability_frame(res)


def _block(df, mode, sensor):
    return df[(df["mode"] == mode) & (df["sensor"] == sensor)].set_index("direction")


def test_paper_frame_has_one_block_per_mode_and_sensor(paper):
    assert list(paper.columns) == list(COLUMNS)
    assert len(paper) == 3 * 2 * 5
    for (_, _), b in paper.groupby(["mode", "sensor"]):
        assert list(b["direction"]) == [1, 2, 3, 4, 5]
        assert b["sigma_ratio"].is_monotonic_decreasing
        assert ((b["sigma_ratio"] > 0) & (b["sigma_ratio"] <= 1 + 1e-6)).all()


def test_only_estimating_modes_are_reported():
    res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("no_bias", "bias_comp", "surveyed"), runs=1, seed=1)
    df = res.observability_frame()
    assert set(df["mode"]) == {"surveyed"} and len(df) == 10
    pd.testing.assert_frame_equal(df, observability_frame(res))


def test_paper_two_learned_combinations_and_three_unobservable(paper):
    """Of the five biases a sensor's fiducials teach two combinations, in every mode: the range
    bias minus the line-of-sight platform offset, and the azimuth bias. The rest (platform up,
    platform across, range bias plus line-of-sight offset, which moves no report) stays at the prior."""
    for (_, _), b in paper.groupby(["mode", "sensor"]):
        b = b.set_index("direction")
        assert (b.loc[[1, 2, 3], "sigma_ratio"] >= 0.9).all()
        assert (b.loc[[4, 5], "sigma_ratio"] <= 0.3).all()
        assert b.loc[1, "description"].startswith("platform up offset")
        assert b.loc[2, "description"].startswith("platform offset across the line of sight")
        assert b.loc[3, "description"].startswith("platform offset along the line of sight plus range bias")
        learned = " | ".join(b.loc[[4, 5], "description"])
        assert "range bias minus platform offset along the line of sight" in learned
        assert "azimuth bias (+" in learned


def test_paper_non_surveyed_least_observable_direction(paper):
    """Expectation: the non-surveyed mode's least observable direction is the platform offset normal
    to the line of sight (up), ratio 1 (nothing learned): to first order it moves no report."""
    for sensor in ("sensor-1", "sensor-2"):
        d1 = _block(paper, "non_surveyed", sensor).loc[1]
        assert d1["sigma_ratio"] > 0.99
        assert d1["description"].startswith("platform up offset (normal to the line of sight) (+1.00)")
        assert "+0.0 m in range, +0.0 m across; unobservable" in d1["description"]


def test_paper_filter_covariance_does_not_see_the_survey(paper):
    """The filter's covariance is (nearly) the same surveyed or not: the non-surveyed fiducials'
    track covariance is as small as the survey's and carries no bias correlation. So the
    surveyed mode's smallest ratio is NOT below the non-surveyed mode's (sensor-2: 0.2179 against
    0.2176); the difference shows in the actual errors (next test)."""
    for sensor in ("sensor-1", "sensor-2"):
        s = _block(paper, "surveyed", sensor)["sigma_ratio"]
        n = _block(paper, "non_surveyed", sensor)["sigma_ratio"]
        assert np.allclose(s, n, rtol=0.02)


def test_paper_non_surveyed_does_not_learn_what_its_covariance_claims(paper):
    """Sensor-1's range combination: the non-surveyed covariance claims ~0.23 of the prior, the
    actual error stays near the prior (its fiducial tracks were located with this sensor's own
    biased ranges); with surveyed points the error is what the covariance says."""
    name = "range bias minus platform offset along the line of sight"
    for mode, lo, hi in (("surveyed", 0.0, 0.35), ("non_surveyed", 0.6, np.inf)):
        b = _block(paper, mode, "sensor-1")
        row = b[b["description"].str.startswith(name)].iloc[0]
        assert row["sigma_ratio"] < 0.3
        assert lo < row["error_ratio"] < hi, (mode, row["error_ratio"])
