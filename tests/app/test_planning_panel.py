"""The Plan folder without a browser: the map and the choices it draws are core's
(api.reflector_map, api.choose_reflectors on the scenario with the controls' values), computed
by the planner's worker, and "Apply" is one undoable edit. Small maps (10 cells a side) keep
it quick."""
import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app import drawing
from app.panels import planning
from core import api
from dashboards import running_dashboard, settle

CELLS = 10


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(2, 1) as d:
        d.apply_preset(("no_bias", "surveyed"), ("surveyed",))
        settle(d)
        d.planning.cells.value = CELLS
        yield d


def answer_of(d, timeout_s=120):
    """The planner's answer once its worker is idle."""
    assert d.planning.worker.wait_idle(timeout_s)
    ans = d.planning.answer
    assert ans is not None, d.status.error
    return ans


@pytest.mark.parametrize("mode", planning.PLAN_MODES)
def test_core_maps_every_plan_mode(mode):
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    m = api.reflector_map(scn, mode, cells=2)
    assert m.mode == mode and np.all(np.isfinite(m.rms_htle_m))


def test_the_map_is_cores_map_of_the_scenario_with_the_controls_values(dash):
    d = dash
    d.controls.sliders["fiducials.survey_sigma_m"].value = 5.0  # a control the bound depends on
    settle(d)
    ans = (d.planning.request_map(), answer_of(d))[1]
    want = api.reflector_map(d.current_scenario(), "surveyed", None, cells=CELLS, seed=int(d.scenario.seed.value))
    np.testing.assert_array_equal(ans.map.rms_htle_m, want.rms_htle_m)
    assert ans.map.survey_sigma_m == 5.0
    # drawn on the ground: one image over the map's cells, its colours those of the values
    node = d.server.scene.get_handle_by_name("/plan/map")
    assert node is not None and node.visible
    half = d.base.terrain.extent_m / 2000.0
    assert node.render_width == pytest.approx(2 * half) and node.render_height == pytest.approx(2 * half)
    # the statement is core's, on one line, and the colour bar gives the map's min and max
    assert want.statement.split(",")[0] in d.planning.statement.content.replace("\\", "")
    lo, hi = planning.range_text(float(want.rms_htle_m.min()), float(want.rms_htle_m.max()))
    assert lo != hi and lo in d.planning.bar.content and hi in d.planning.bar.content
    assert float(lo) == pytest.approx(float(want.rms_htle_m.min()), rel=1e-3)
    d.controls.sliders["fiducials.survey_sigma_m"].value = 0.5
    settle(d)


def test_the_map_legend_lists_the_plan_layers_while_they_are_shown(dash):
    d = dash
    (d.planning.request_map(), answer_of(d))
    m = d.planning.answer.map
    lo, hi = planning.range_text(float(m.rms_htle_m.min()), float(m.rms_htle_m.max()))
    assert "Plan: one more surveyed reflector" in d.map.legend.content
    assert f"{lo} (dark) to {hi} (light)" in d.map.legend.content
    d.planning.visible.value = False
    d.map.show_legend()
    assert "Plan: one more surveyed reflector" not in d.map.legend.content
    d.planning.visible.value = True


def test_the_toggle_shows_the_weakest_bias_sigma(dash):
    d = dash
    ans = (d.planning.request_map(), answer_of(d))[1]
    d.planning.layer.value = planning.SIGMA_LAYER
    lo, hi = planning.range_text(float(np.nanmin(ans.map.weakest_bias_sigma)),
                                 float(np.nanmax(ans.map.weakest_bias_sigma)))
    assert lo in d.planning.bar.content and hi in d.planning.bar.content and "weakest" in d.planning.bar.content
    d.planning.layer.value = planning.RMS_LAYER
    d.planning.visible.value = False
    assert not d.server.scene.get_handle_by_name("/plan/map").visible
    d.planning.visible.value = True


def test_choose_for_me_marks_k_cells_and_apply_adds_them_as_one_undoable_edit(dash):
    d = dash
    d.planning.k.value = 2
    ans = (d.planning.request_choice(), answer_of(d))[1]
    want = api.choose_reflectors(d.current_scenario(), "surveyed", None, k=2, cells=CELLS,
                                 seed=int(d.scenario.seed.value))
    assert [(c.east_km, c.north_km) for c in ans.choices] == [(c.east_km, c.north_km) for c in want]
    assert f"{want[1].bound_rms_htle_m:.3f}" in d.planning.table.content
    assert len(d.server.scene.get_handle_by_name("/plan/chosen").points) == 2
    before = d.base
    assert d.planning.apply_choices()
    settle(d)
    assert len(d.base.static_movers) == len(before.static_movers) + 2
    assert d.base.fiducials.static_movers_used == before.fiducials.static_movers_used + 2
    placed = d.base.static_movers[before.fiducials.static_movers_used:d.base.fiducials.static_movers_used]
    np.testing.assert_allclose([(s.east_m / 1000, s.north_m / 1000) for s in placed],
                               [(c.east_km, c.north_km) for c in want], rtol=0, atol=1e-9)
    assert d.editing.undo()
    settle(d)
    assert d.base == before


def test_a_map_says_when_the_scenario_changed_since(dash):
    d = dash
    (d.planning.request_map(), answer_of(d))
    assert planning.STALE_NOTE not in d.planning.statement.content
    d.controls.sliders["fiducials.survey_sigma_m"].value = 7.0  # the bound depends on it
    settle(d)
    assert planning.STALE_NOTE in d.planning.statement.content
    d.controls.sliders["fiducials.survey_sigma_m"].value = 0.5  # back: the map is of it again
    settle(d)
    assert planning.STALE_NOTE not in d.planning.statement.content


def test_a_refused_plan_is_one_line_and_changes_nothing(dash):
    d = dash
    shown = d.planning.answer
    d.planning.mode.options = (*d.planning.mode.options, "non_surveyed")  # a mode core cannot map
    d.planning.mode.value = "non_surveyed"
    d.planning.request_map()
    assert d.planning.worker.wait_idle(60)
    assert d.planning.answer is shown
    assert d.status.error.startswith("Plan refused") and "non_surveyed" in d.status.error
    d.planning.mode.options = planning.PLAN_MODES
    d.planning.mode.value = "surveyed"


def test_the_colour_bar_tells_min_and_max_apart():
    assert planning.range_text(0.80762, 0.80891) == ("0.808", "0.809")
    assert planning.range_text(0.80762, 0.80791) == ("0.8076", "0.8079")
    assert planning.range_text(2.0, 2.0) == ("2", "2")  # a flat map: equal, as they are


def test_heat_colours_are_ordered_and_grey_without_a_value():
    rgb = drawing.heat_rgb(np.array([0.0, 0.5, 1.0, np.nan]), 0.0, 1.0)
    assert tuple(rgb[0]) == drawing.HEAT_ANCHORS[0] and tuple(rgb[2]) == drawing.HEAT_ANCHORS[-1]
    assert tuple(rgb[3]) == drawing.NO_VALUE_COLOUR
    lum = rgb[:3] @ np.array([0.299, 0.587, 0.114])
    assert np.all(np.diff(lum) > 0)  # lighter as the value grows
    img = drawing.heat_image(np.array([[0.0, 1.0], [1.0, 1.0]]), 0.0, 1.0, pixels_per_cell=3)
    assert img.shape == (6, 6, 3)
    assert tuple(img[0, 0]) == drawing.HEAT_ANCHORS[0]  # the south-west cell in row 0 (viser's south edge)
    assert tuple(img[0, -1]) == tuple(img[-1, 0]) == drawing.HEAT_ANCHORS[-1]
