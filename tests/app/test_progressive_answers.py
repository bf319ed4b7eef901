"""The dashboard's answers with a coupled mode among the curves (oracle): a preview of
ORACLE_PREVIEW_RUNS runs, the runs asked for, then the refinement; each the facade's own result
for the same settings (``api.run`` on one thread, nothing reused: the dashboard's threads and its
reuse of unchanged modes change no number), and the lesson of an answer being refined follows
with the refinement."""
import time

import pytest

viser = pytest.importorskip("viser")
pytestmark = pytest.mark.slow  # about 20 s on the loaded 2-core machine

from app.dashboard import ORACLE_PREVIEW_RUNS, Dashboard
from app.teaching import SECTION_TITLES
from core import api

RUNS, REFINE, SEED = ORACLE_PREVIEW_RUNS + 1, ORACLE_PREVIEW_RUNS + 2, 3
CYCLE = SECTION_TITLES[0]  # the section computed from the result (the joint dwell's replay)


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


def _change(d, handle, value) -> list:
    """Set a control (one request) and return the views shown until the worker is idle."""
    _views_until_idle(d)
    asked = d.worker.submitted
    handle.value = value
    deadline = time.time() + 10
    while d.worker.submitted == asked and time.time() < deadline:
        time.sleep(0.005)
    return _views_until_idle(d)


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
    assert f"{REFINE} runs (refined in the background from the {RUNS} asked for)" in dash.status.line.content


def test_a_bias_slider_reuses_no_bias_and_each_answer_is_the_facades(dash, monkeypatch):
    lessons = []
    show = dash.teaching.show

    def spy(view, *a, **k):
        lessons.append((view.results.runs, k.get("pending_runs", 0)))
        return show(view, *a, **k)

    monkeypatch.setattr(dash.teaching, "show", spy)
    slider = dash.controls.sliders["bias.azimuth_sigma_mrad"]
    new = slider.value + 0.5
    views = [v for v in _change(dash, slider, new)
             if abs(v.results.scenario.bias.azimuth_sigma_rad - new * 1e-3) < 1e-12]
    assert [(v.results.runs, v.preview) for v in views] == [(ORACLE_PREVIEW_RUNS, True), (RUNS, False),
                                                             (REFINE, False)]
    scn = dash.current_scenario()
    for v in views:
        assert "no_bias" in v.request.modes and "no_bias" not in v.recomputed and v.recomputed
        ref = api.run(scn, v.request.modes, runs=v.results.runs, seed=SEED)
        for mode in ref.mode_names:
            assert v.results.mean_rms_htle(mode) == ref.mean_rms_htle(mode), (v.results.runs, mode)
    # the preview has no lesson; the answer being refined only its settings' sections, the
    # refined one the sections computed from it (the joint filter's dwell of the coupled mode)
    assert lessons == [(RUNS, REFINE), (REFINE, 0)]
    cycle = dash.teaching.sections[CYCLE].content
    assert "joint (coupled) filter" in cycle and "Follows with the refined result" not in cycle
    dash.teaching.show(views[1], pending_runs=REFINE)
    assert f"Follows with the refined result ({REFINE} runs)" in dash.teaching.sections[CYCLE].content
    assert dash.teaching.sections[SECTION_TITLES[5]].content  # a settings section is there meanwhile


def test_a_change_that_leaves_the_coupled_mode_as_it_was_previews_only_what_it_computes(dash, monkeypatch):
    """Every computation anew is previewed first (``dashboard.ORACLE_PREVIEW_RUNS``: the five
    decoupled modes' 20 runs took 1.1-1.3 s of server CPU to the first curve, the preview about
    0.5 s, `gmti-bias bench-dashboard --trials 3 --fiducials surveyed`), the unchanged modes reused
    in both; a change that computes nothing (a curve turned off) answers at once, unpreviewed."""
    _views_until_idle(dash)
    monkeypatch.setattr(dash, "refine_runs", 0)  # the answer alone, after its preview
    box = dash.controls.mode_boxes["tracks"]
    for on in (False, True):  # tracks off (every mode kept), then on again (tracks alone anew)
        new = [v for v in _change(dash, box, on) if ("tracks" in v.request.modes) == on]
        want = [(ORACLE_PREVIEW_RUNS, True), (RUNS, False)] if on else [(RUNS, False)]
        assert [(v.results.runs, v.preview) for v in new] == want
        assert not any("@coupled" in m for m in new[-1].recomputed)
        assert new[-1].recomputed == (("tracks",) if on else ())
