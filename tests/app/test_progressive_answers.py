"""The dashboard's answers with a coupled mode among the curves (oracle): a preview of
ORACLE_PREVIEW_RUNS runs, the runs asked for, then the refinement; each the facade's own result
for the same settings (``api.run`` on one thread: the dashboard's threads change no number),
and the refinement reuses the modes a slider leaves unchanged."""
import time

import pytest

viser = pytest.importorskip("viser")
pytestmark = pytest.mark.slow  # about 30 s on the loaded 2-core machine (15 s of CPU)

from app.dashboard import ORACLE_PREVIEW_RUNS, Dashboard
from core import api

RUNS, REFINE, SEED = ORACLE_PREVIEW_RUNS + 1, ORACLE_PREVIEW_RUNS + 2, 3


def _views_until_idle(d, timeout_s=180) -> list:
    views, deadline = [], time.time() + timeout_s
    while time.time() < deadline:
        idle = d.worker.idle  # before the view: once idle, the view read is the last
        v = d.view
        if v is not None and (not views or v is not views[-1]):
            views.append(v)
        if idle and v is not None:
            return views
        time.sleep(0.005)
    raise AssertionError(f"the worker is still busy after {timeout_s} s")


@pytest.fixture(scope="module")
def dash():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = Dashboard(server, runs=RUNS, seed=SEED, refine_runs=REFINE)
    try:
        yield d
    finally:
        d.close()
        server.stop()


def test_a_preview_then_the_runs_asked_for_then_the_refinement(dash):
    views = _views_until_idle(dash)
    assert any("@coupled" in m for m in views[-1].request.modes)
    assert [(v.results.runs, v.preview, v.refining) for v in views] == [
        (ORACLE_PREVIEW_RUNS, True, 0), (RUNS, False, REFINE), (REFINE, False, 0)]
    scn = dash.current_scenario()
    for v in views:
        ref = api.run(scn, v.request.modes, runs=v.results.runs, seed=SEED)
        for mode in ref.mode_names:
            assert v.results.mean_rms_htle(mode) == ref.mean_rms_htle(mode), (v.results.runs, mode)
    assert f"{REFINE} runs (refined in the background from the {RUNS} asked for)" in dash.status.line.content


def test_a_bias_slider_reuses_no_bias_in_every_answer(dash):
    _views_until_idle(dash)
    slider = dash.controls.sliders["bias.azimuth_sigma_mrad"]
    new = slider.value + 0.5
    asked = dash.worker.submitted
    slider.value = new
    deadline = time.time() + 10
    while dash.worker.submitted == asked and time.time() < deadline:
        time.sleep(0.005)
    views = _views_until_idle(dash)
    assert [v.results.runs for v in views if abs(v.results.scenario.bias.azimuth_sigma_rad - new * 1e-3) < 1e-12] == [
        ORACLE_PREVIEW_RUNS, RUNS, REFINE]
    for v in views[-3:]:
        assert "no_bias" in v.request.modes and "no_bias" not in v.recomputed and v.recomputed


def test_a_change_that_leaves_the_coupled_mode_as_it_was_has_no_preview(dash):
    _views_until_idle(dash)
    box = dash.controls.mode_boxes["tracks"]
    for on in (False, True):  # tracks off (every mode kept), then on again (tracks alone anew)
        asked = dash.worker.submitted
        box.value = on
        deadline = time.time() + 10
        while dash.worker.submitted == asked and time.time() < deadline:
            time.sleep(0.005)
        views = _views_until_idle(dash)
        new = [v for v in views if ("tracks" in v.request.modes) == on]
        assert [(v.results.runs, v.preview) for v in new] == [(RUNS, False), (REFINE, False)]
        assert not any("@coupled" in m for m in new[0].recomputed)
