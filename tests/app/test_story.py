"""The fiducial control, the guided Figure 4 story and the background refinement, without a browser."""
import re

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app.dashboard import Dashboard
from app.panels.controls import FIDUCIAL_CHOICES, NO_ESTIMATOR, fiducial_choice
from app.panels.story import STEPS
from core import api
from dashboards import running_dashboard

RUNS = 4


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, 3) as d:
        yield d


def test_every_fiducial_choice_is_a_mode_core_runs():
    for label, mode in FIDUCIAL_CHOICES.items():
        if mode is None:
            assert label == NO_ESTIMATOR
            continue
        (m,) = api.parse_modes([mode])  # raises for a name core does not know
        assert m.estimates_bias and m.name == mode
        assert fiducial_choice(mode) == label
    assert fiducial_choice(("tracks", "surveyed")) == "surveyed + tracks"  # the sources' order is core's
    assert fiducial_choice(()) == NO_ESTIMATOR


def test_one_choice_is_one_request(dash):
    assert dash.worker.wait_idle(120)
    before = dash.worker.submitted
    dash.controls.fiducials.value = "coupled: non-surveyed"
    assert dash.worker.wait_idle(180)
    assert dash.worker.submitted == before + 1
    assert "non_surveyed@coupled" in dash.view.results.mode_names
    dash.controls.fiducials.value = "surveyed static movers"
    assert dash.worker.wait_idle(120)


def test_a_coupled_choice_runs_with_a_tracker(dash):
    """The coupled estimator runs with gnn too (``tracking.coupled_tracker``): the page shows
    its lane next to the curves, with the tracker's own figures, and no error."""
    dash.controls.fiducials.value = "coupled: surveyed"
    assert dash.worker.wait_idle(120)
    dash.controls.association.value = "gnn"
    assert dash.worker.wait_idle(240)
    assert dash.status.error is None
    res = dash.view.results
    assert dash.view.request.focus == "surveyed@coupled" and "surveyed@coupled" in res.mode_names
    assert res.est.tracker is not None and res.runs == RUNS
    assert np.isfinite(res.mean_rms_htle("surveyed@coupled"))
    dash.controls.association.value = "oracle"
    dash.controls.fiducials.value = "surveyed static movers"
    assert dash.worker.wait_idle(120)
    assert dash.status.error is None


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"\d+\.\d\d", text)]


@pytest.mark.parametrize("i", range(len(STEPS)))
def test_each_story_step_sets_the_controls_and_quotes_the_result(dash, i):
    step = STEPS[i]
    dash.story.go(i)
    assert dash.worker.wait_idle(180)
    res = dash.view.results
    assert dash.controls.focus_mode() == step.fiducials
    assert set(step.curves) <= set(res.mode_names)
    assert step.quoted in res.mode_names
    caption = dash.story.caption.content
    assert caption.startswith(f"**{i + 1}/{len(STEPS)} ")
    row = res.summary().query("mode == @step.quoted and target == 'all_movers'").iloc[0]
    # the quoted figure and its interval are the summary's (computed by core, not by the story)
    assert _numbers(caption)[:3] == [round(row.rms_htle_m, 2), round(row.rms_htle_lo_m, 2),
                                     round(row.rms_htle_hi_m, 2)]
    if step.against is not None:
        rk = res.rank_modes(step.quoted, step.against, "all_movers")
        assert ("not resolved" in caption) == (not rk.resolved)
    assert dash.story.back.disabled == (i == 0)
    assert dash.story.next.disabled == (i == len(STEPS) - 1)


def test_the_refinement_follows_the_first_answer():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = Dashboard(server, runs=2, seed=3, refine_runs=5)
    try:
        views, last = [], None
        import time
        deadline = time.time() + 180
        while time.time() < deadline:
            idle = d.worker.idle
            v = d.view
            if v is not None and v is not last:
                views.append(v)
                last = v
            if idle and v is not None:
                break
            time.sleep(0.005)
        runs = [v.results.runs for v in views]
        assert runs[0] == 2 and runs[-1] == 5  # the asked-for runs first, then the refinement
        assert views[0].refining == 5 and views[-1].refining == 0
        assert "5 runs (refined in the background from the 2 asked for)" in d.status.line.content
        assert np.isfinite(views[-1].results.mean_rms_htle("surveyed"))
    finally:
        d.close()
        server.stop()


class _Client:
    def __init__(self):
        self.files = {}

    def send_file_download(self, name, content, **kw):
        self.files[name] = content


class _Event:
    def __init__(self):
        self.client = _Client()


def test_the_report_button_sends_one_self_contained_file_with_the_table_and_the_teaching(dash):
    dash.story.go(3)  # surveyed
    assert dash.worker.wait_idle(180)
    ev = _Event()
    dash.results.download_report(ev)
    (name, data), = ev.client.files.items()
    assert name.endswith(".html")
    html = data.decode("utf-8")
    res = dash.view.results
    row = res.summary().query("mode == 'surveyed' and target == 'all_movers'").iloc[0]
    assert f"{row.rms_htle_m:.2f}" in html and "<table" in html
    assert "Teaching" in html  # the teaching panel's text is a section of the report
    assert "<script" not in html and "http://" not in html and "https://" not in html
