"""The road trackers' IMM derived from the scripted targets (filters.target_filter.road_motion_design).

Expected values by hand from the paper file's legs (scenarios/paper_eds1.toml): speed changes
10->12, 12->8 (target-1), 14->7, 7->11 (target-2), 10->12, 12->9 (target-3), all at 0.5 m/s^2,
so ramps of 4, 8, 14, 8, 4, 6 s (mean 44/6 s); two sensors at 3 s revisit, an update every 1.5 s.
The entry rate's share (0.3) is filters.target_filter.INFLOW_SHARE, a measured trade (its docstring).
"""
import dataclasses

import pytest

from core import api
from core.filters.target_filter import QUIET_Q_M2PS3, road_motion_design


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
