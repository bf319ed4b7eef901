"""Map edits of a scenario (core/scenario/edits.py): each edit, its refusals, and the TOML round
trip of an edited scenario giving back the same Scenario and the same numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from core import api
from core.scenario import ScenarioError, edits, loads_scenario, scenario_to_toml


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


def _names(scn):
    return [m.name for m in scn.static_movers]


def test_a_fiducial_goes_after_the_used_ones_and_a_plain_static_mover_after_all(paper):
    used = api.with_overrides(paper, **{"fiducials.static_movers_used": 3})
    a = edits.add_static_mover(used, 1.0, -2.0, fiducial=True)
    assert _names(a) == ["static-1", "static-2", "static-3", "reflector-1", "static-4", "static-5"]
    assert a.fiducials.static_movers_used == 4
    assert (a.static_movers[3].east_m, a.static_movers[3].north_m) == (1000.0, -2000.0)
    b = edits.add_static_mover(a, 0.5, 0.5, fiducial=False)
    assert _names(b)[-1] == "static-6" and b.fiducials.static_movers_used == 4
    c = edits.add_static_mover(b, 0.0, 0.0, fiducial=True, name="corner")
    assert _names(c)[4] == "corner" and c.fiducials.static_movers_used == 5
    assert used.static_movers == paper.static_movers  # the input is not changed


def test_move_keeps_the_rank_and_remove_keeps_static_movers_used_consistent(paper):
    used = api.with_overrides(paper, **{"fiducials.static_movers_used": 3})
    moved = edits.move_static_mover(used, "static-2", -1.5, 4.0)
    assert _names(moved) == _names(used) and moved.fiducials.static_movers_used == 3
    assert (moved.static_movers[1].east_m, moved.static_movers[1].north_m) == (-1500.0, 4000.0)
    gone_used = edits.remove_static_mover(used, "static-1")
    assert _names(gone_used) == ["static-2", "static-3", "static-4", "static-5"]
    assert gone_used.fiducials.static_movers_used == 2
    gone_other = edits.remove_static_mover(used, "static-5")
    assert gone_other.fiducials.static_movers_used == 3


def test_move_orbit(paper):
    new = edits.move_orbit(paper, "sensor-2", 185.0, 80.0)
    assert new.sensors[1].bearing_rad == pytest.approx(math.radians(185.0))
    assert new.sensors[1].standoff_m == 80000.0
    assert new.sensors[0] == paper.sensors[0]


@pytest.mark.parametrize("edit, words", [
    (lambda s: edits.add_static_mover(s, 9.5, 0.0, True), "static_movers[5].east_km = 9.5: must be in [-9, 9]"),
    (lambda s: edits.add_static_mover(s, 0.0, -20.0, False), "static_movers[5].north_km = -20.0: must be in [-9, 9]"),
    (lambda s: edits.add_static_mover(s, 0.0, float("nan"), False), "north_km = nan: must be a finite number"),
    (lambda s: edits.add_static_mover(s, 0.0, 0.0, True, name="target-2"), "'target-2': already used"),
    (lambda s: edits.add_static_mover(s, 0.0, 0.0, True, name=" "), "must be a non-empty string"),
    (lambda s: edits.move_static_mover(s, "nope", 0.0, 0.0), "'nope': no such static mover (the scenario has static-1"),
    (lambda s: edits.move_static_mover(s, "static-1", 0.0, 99.0), "static_movers[0].north_km = 99.0"),
    (lambda s: edits.remove_static_mover(s, "sensor-1"), "no such static mover"),
    (lambda s: edits.move_orbit(s, "sensor-9", 0.0, 100.0), "'sensor-9': no such sensor"),
    (lambda s: edits.move_orbit(s, "sensor-1", 400.0, 100.0), "sensors[0]: SensorSpec.bearing_rad"),
    (lambda s: edits.move_orbit(s, "sensor-1", 10.0, 0.2), "must be >= 1 and <= 1000 (km)"),
])
def test_refusals_are_one_line_and_name_the_field_value_and_range(paper, edit, words):
    with pytest.raises(ScenarioError) as err:
        edit(paper)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_budget_refuses_more_static_movers_than_it_allows(paper, monkeypatch):
    import core.budget as budget

    monkeypatch.setattr(budget, "MAX_TARGETS", len(paper.static_movers) + len(paper.targets))
    with pytest.raises(ScenarioError, match="static movers and targets together"):
        edits.add_static_mover(paper, 0.0, 0.0, True)


def test_removing_the_last_object_is_refused():
    lone = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), targets=[],
                              static_movers=[{"name": "only", "east_km": 0.0, "north_km": 0.0}],
                              **{"fiducials.static_movers_used": 1})
    with pytest.raises(ScenarioError, match="need at least one static mover or target"):
        edits.remove_static_mover(lone, "only")


def test_an_edited_scenario_round_trips_through_toml_to_the_same_numbers(paper):
    scn = edits.add_static_mover(edits.add_static_mover(paper, -4.25, 6.5, True), 7.0, -1.0, False)
    scn = edits.move_orbit(edits.move_static_mover(scn, "static-3", 1.0, 1.0), "sensor-1", 150.0, 95.0)
    back = loads_scenario(scenario_to_toml(scn), "<download>")
    assert back == scn
    a = api.run(scn, modes=["surveyed", "tracks"], runs=2, seed=4)
    b = api.run(back, modes=["surveyed", "tracks"], runs=2, seed=4)
    for name in ("htle", "bias_est", "bias_P"):
        x, y = getattr(a.est, name, None), getattr(b.est, name, None)
        if x is None:
            x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.meas.z_biased, b.meas.z_biased)
