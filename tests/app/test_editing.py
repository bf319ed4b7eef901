"""The Edit folder without a browser: edits made from Python (as the map's click and drag
callbacks make them) change the scenario through core.api's edits, rerun the estimator, and
undo, refuse and download as the page promises."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app.panels import editing
from core import api
from dashboards import FakeClient, running_dashboard, settle

RUNS, SEED = 2, 3
MODES = ("no_bias", "surveyed")


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, SEED) as d:
        d.apply_preset(MODES, ("surveyed",))
        settle(d)
        yield d


@pytest.fixture
def fresh(dash):
    """The dashboard on its opening scenario, Edit mode off, with no edits to undo."""
    dash._use_scenario(api.load_scenario(api.DEFAULT_SCENARIO), api.DEFAULT_SCENARIO.name)
    dash.editing.mode.value = editing.OFF
    dash.editing._stack.clear()
    settle(dash)
    return dash


def statics(scn) -> dict:
    return {s.name: (s.east_m / 1000.0, s.north_m / 1000.0) for s in scn.static_movers}


def test_the_ground_point_of_a_click_ray():
    # a ray from 10 km up, 45 degrees down towards +east, meets the ground 10 km east
    assert editing.ground_point_km((1.0, 2.0, 10.0), (math.sqrt(0.5), 0.0, -math.sqrt(0.5))) == pytest.approx((11.0,
                                                                                                              2.0))
    assert editing.ground_point_km((0.0, 0.0, 10.0), (0.0, 1.0, 0.0)) is None  # level: never meets it
    assert editing.ground_point_km((0.0, 0.0, 10.0), (0.0, 0.0, 1.0)) is None  # up


@pytest.mark.parametrize("bearing_deg, standoff_km", [(153.0, 100.0), (0.0, 5.0), (271.5, 40.0), (359.0, 1.0)])
def test_an_orbit_handle_round_trips_bearing_and_standoff(bearing_deg, standoff_km):
    s = SimpleNamespace(bearing_rad=math.radians(bearing_deg), standoff_m=1000.0 * standoff_km)
    b, d = editing.orbit_from_handle(*editing.orbit_handle_km(s))
    assert b == pytest.approx(bearing_deg, abs=1e-9) and d == pytest.approx(standoff_km, rel=1e-12)


def test_adding_a_surveyed_reflector_makes_one_more_fiducial_and_reruns(fresh):
    d = fresh
    before = d.base
    used = before.fiducials.static_movers_used
    submitted = d.worker.submitted
    d.editing.mode.value = editing.ADD_SURVEYED
    assert d.editing.click_at(1.5, -4.0)
    res = settle(d)
    assert d.worker.submitted > submitted  # the edit asked for a result, as an upload does
    scn = d.base
    assert len(scn.static_movers) == len(before.static_movers) + 1
    assert scn.fiducials.static_movers_used == used + 1
    added = set(statics(scn)) - set(statics(before))
    (name,) = added
    assert statics(scn)[name] == pytest.approx((1.5, -4.0))
    assert d.controls.static_used.value == used + 1  # the slider shows the new count
    assert res.scenario == d.current_scenario()
    assert d.editing.handle_of("static", name) is not None  # editing on: a drag handle for it


def test_a_static_mover_that_is_not_a_fiducial_keeps_the_count(fresh):
    d = fresh
    used = d.base.fiducials.static_movers_used
    d.editing.mode.value = editing.ADD_STATIC
    assert d.editing.click_at(-2.0, 5.0)
    settle(d)
    assert len(d.base.static_movers) == 6 and d.base.fiducials.static_movers_used == used


def test_moving_a_static_mover_by_its_handle_changes_the_estimate(fresh):
    d = fresh
    before = settle(d)
    d.editing.mode.value = editing.ADD_SURVEYED  # editing on: handles drawn
    name = d.base.static_movers[0].name
    h = d.editing.handle_of("static", name)
    assert h is not None
    h.position = (-1.0, 7.0, editing.HANDLE_Z_KM)  # where a drag left it
    d.editing._on_drag(SimpleNamespace(phase="update", target=h), "static", name)  # a drag goes on: nothing yet
    assert statics(d.base)[name] != pytest.approx((-1.0, 7.0))
    d.editing._on_drag(SimpleNamespace(phase="end", target=h), "static", name)  # released
    after = settle(d)
    assert statics(d.base)[name] == pytest.approx((-1.0, 7.0))
    # the surveyed fiducial moved: the movers' HTLE of the surveyed lane is another; no_bias
    # (no bias, no fiducials) tracks the movers as before
    assert not np.array_equal(after.htle_rms_movers[:, after.mode_names.index("surveyed")],
                              before.htle_rms_movers[:, before.mode_names.index("surveyed")])
    np.testing.assert_array_equal(after.htle_rms_movers[:, after.mode_names.index("no_bias")],
                                  before.htle_rms_movers[:, before.mode_names.index("no_bias")])


def test_delete_removes_the_static_mover_nearest_the_click(fresh):
    d = fresh
    first = d.base.static_movers[0]
    d.editing.mode.value = editing.DELETE
    assert d.editing.click_at(first.east_m / 1000.0 + 0.3, first.north_m / 1000.0 - 0.2)
    settle(d)
    assert first.name not in statics(d.base)
    assert d.base.fiducials.static_movers_used == 4
    # no static mover within reach: one line, nothing changes
    base = d.base
    assert not d.editing.click_at(8.5, 8.5)
    assert d.base is base and "no static mover within" in d.status.error


def test_moving_an_orbit_sets_its_bearing_and_standoff(fresh):
    d = fresh
    before = settle(d)
    d.editing.mode.value = editing.ADD_SURVEYED
    sensor = d.base.sensors[0]
    h = d.editing.handle_of("orbit", sensor.name)
    e, n = editing.orbit_handle_km(sensor)
    assert tuple(h.position[:2]) == pytest.approx((e, n))
    # dropped 20 km further out, 10 degrees clockwise
    b = sensor.bearing_rad + math.radians(10.0)
    r = sensor.standoff_m / 1000.0 + 20.0
    h.position = (r * math.sin(b), r * math.cos(b), editing.HANDLE_Z_KM)
    d.editing._on_drag(SimpleNamespace(phase="end", target=h), "orbit", sensor.name)
    after = settle(d)
    moved = d.base.sensors[0]
    assert math.degrees(moved.bearing_rad) % 360 == pytest.approx(math.degrees(b) % 360, abs=1e-9)
    assert moved.standoff_m == pytest.approx(1000.0 * r)
    assert after.mean_rms_htle("surveyed") != before.mean_rms_htle("surveyed")


def test_an_edit_outside_the_terrain_is_refused_in_one_line_and_keeps_the_scenario(fresh):
    d = fresh
    base, submitted = d.base, d.worker.submitted
    d.editing.mode.value = editing.ADD_SURVEYED
    assert not d.editing.click_at(40.0, 0.0)  # the paper terrain is 18 km a side
    assert d.base is base and d.worker.submitted == submitted
    assert d.status.error.startswith("Edit refused") and "\n" not in d.status.error
    assert not d.editing.edits  # nothing to undo


def test_undo_steps_back_one_edit_and_reruns(fresh):
    d = fresh
    start = d.base
    d.editing.mode.value = editing.ADD_SURVEYED
    assert d.editing.click_at(1.0, 1.0)
    one = d.base
    assert d.editing.click_at(-1.0, -1.0)
    settle(d)
    assert len(d.base.static_movers) == 7
    assert d.editing.undo()
    res = settle(d)
    assert d.base == one and res.scenario == one
    assert d.editing.undo()
    settle(d)
    assert d.base == start
    assert not d.editing.undo()  # nothing left: one line says so
    assert "Nothing to undo" in d.status.error


def test_the_edited_scenario_downloads_and_reloads_to_the_same_numbers(fresh):
    """The download is the edited scenario (api.scenario_to_toml); loaded back through the
    loader it is the same Scenario, and api.run on it with the same seed gives the same curves
    bit for bit (the simulation and the estimator are deterministic given the seed)."""
    d = fresh
    d.editing.mode.value = editing.ADD_SURVEYED
    assert d.editing.click_at(2.25, -1.75)
    d.editing.mode.value = editing.ADD_STATIC
    assert d.editing.click_at(-3.0, 4.0)
    sensor = d.base.sensors[1].name
    assert d.editing.move_orbit(sensor, -30.0, -90.0)
    shown = settle(d)
    ev = SimpleNamespace(client=FakeClient())
    d.scenario.download_toml(ev)
    (name, content), = ev.client.files.items()
    back = api.parse_scenario_text(content, name)
    assert back == d.current_scenario() == shown.scenario
    again = api.run(back, MODES, runs=RUNS, seed=SEED)
    np.testing.assert_array_equal(again.htle, shown.htle)
    # the report records the edits (a section listing them) and the edited scenario's TOML
    from app import report
    html = report.report_html(d.view, "").decode()
    assert "Edits on the map" in html and "added" in html and sensor in html


def test_the_map_legend_lists_the_handles_while_editing_is_on(fresh):
    d = fresh
    assert "drag handles" not in d.map.legend.content
    d.editing.mode.value = editing.DELETE
    assert "drag handles" in d.map.legend.content and editing.DELETE in d.map.legend.content
    d.editing.mode.value = editing.OFF
    assert "drag handles" not in d.map.legend.content


def test_edit_text_reaches_the_page_escaped(fresh):
    d = fresh
    d.editing.mode.value = editing.ADD_SURVEYED
    assert d.editing.apply("added <b>x</b> *y*", lambda s: api.add_static_mover(s, 0.5, 0.5, True))
    settle(d)
    assert "<b>" not in d.editing.log.content and "&lt;b>" in d.editing.log.content
