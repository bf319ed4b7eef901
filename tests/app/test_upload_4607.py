"""Uploading a recorded STANAG 4607 file in the dashboard (issue 26, item 5), without a browser:
the panels' own entry points, as tests/app/test_dashboard.py drives them.

Where the expected values come from: the file is ``api.export_4607`` of the paper scenario
(run 0 of seed 4, cut at 500 s), so the page must show what ``api.run_recorded`` of the same
file in the same scenario gives (its modes, its bias estimates); the refusals must be one line
naming the file (app.text's ``md_text`` escaping on the page), the oversized one at once.
"""
import time

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app.dashboard import RECORDED_APPLIES
from app.panels.results import RECORDED_HTLE_NOTE
from app.text import md_text, one_line
from app.uploads import MAX_RECORDING_BYTES
from core import api
from core.io import ReadLimits
from dashboards import FakeEvent, running_dashboard, settle

RUNS = 2
EVIL_NAME = "<img id=pwnr src=x onerror=window.__pwned=1>**b**[x](javascript:alert(1))\n# h.4607"


@pytest.fixture(scope="module")
def recorded_file(tmp_path_factory) -> bytes:
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"time.end_s": 500})
    path, _ = api.export_4607(scn, 4, tmp_path_factory.mktemp("rec") / "paper.4607")
    return path.read_bytes()


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, 1) as d:
        yield d


@pytest.fixture
def simulated(dash):
    """Each test starts from the default scenario's simulation and leaves the page there."""
    dash.scenario.dropdown.value = "paper_eds1_clutter.toml"
    dash.scenario.dropdown.value = api.DEFAULT_SCENARIO.name
    settle(dash)
    dash.status.clear_error()
    assert dash.recording is None and not dash.view.recorded
    yield dash
    dash.scenario.dropdown.value = "paper_eds1_clutter.toml"
    dash.scenario.dropdown.value = api.DEFAULT_SCENARIO.name
    settle(dash)


def assert_one_line_refusal(d, filename):
    content, msg = d.status.error_box.content, d.status.error
    assert d.status.error_box.visible and msg and msg.startswith("Upload refused: ")
    assert "\n" not in content and "\n" not in msg and "Traceback" not in content and len(msg) <= 400
    assert "<img" not in content and "[x](javascript" not in content
    assert one_line(filename, 80) in msg and md_text(one_line(filename, 80)) in content


def test_the_size_limit_is_the_readers():
    assert MAX_RECORDING_BYTES == api.MAX_DWELL_FILE_BYTES == ReadLimits().max_file_bytes


def test_a_written_file_uploads_and_computes_as_the_facade_does(simulated, recorded_file):
    d = simulated
    assert d.scenario.load_recording("paper.4607", recorded_file)
    res = settle(d)
    view = d.view
    assert view.recorded and d.status.error is None
    # the page's modes: the dashboard's curves (the paper's five and surveyed@coupled) without
    # those a recording without a survey cannot run, each left out with core's reason
    assert res.mode_names == ("bias_comp", "non_surveyed", "tracks")
    assert any(r.startswith("mode no_bias: needs the measurements without bias") for r in view.left_out)
    assert any(r.startswith("mode surveyed: needs a surveyed point") for r in view.left_out)
    assert "**Ready**: 3 modes on the recording paper.4607" in d.status.line.content
    assert "no_bias: needs the measurements without bias" in d.status.line.content
    # the same estimation as the facade's on the same file in the scenario with the controls' values
    scn = api.with_overrides(d.base, **d.controls.overrides())
    mission = api.load_dwells([api.decode_dwells(recorded_file, "paper.4607")], scn)
    direct = api.run_recorded(mission, res.mode_names, association=scn.tracker.association)
    np.testing.assert_allclose(res.est.bias_est, direct.est.bias_est, rtol=0, atol=1e-9)
    assert np.isfinite(res.est.bias_est[-1]).all() and np.isnan(res.htle_rms).all()
    # the page says what applies and that the HTLE curves are empty
    assert d.scenario.recording_note.visible and md_text(RECORDED_APPLIES) in d.scenario.recording_note.content
    assert d.results.recorded_note.visible and d.results.recorded_note.content == RECORDED_HTLE_NOTE
    assert "| bias_comp |" in d.results.table.content
    assert tuple(d.results.bias_sensor.options) == res.sensor_names  # the recording's platforms
    # the map: the platforms' paths through their dwells, the dwell's reports, the tracks
    assert view.geometry.sensor_names == ("sensor-1", "sensor-2") and view.geometry.mover_path_en_m == ()
    assert [len(p) for p in view.geometry.orbit_en_m] == [int((res.world.dwell_sensor == s).sum()) for s in (0, 1)]
    k = int(np.argmax(view.false_valid.sum(axis=1)))
    assert view.false_valid[k].sum() > 0 and np.isfinite(view.false_en_m[k][view.false_valid[k]]).all()
    d.playback.time_slider.value = float(view.times_s[k])
    d.render_frame()
    time.sleep(0.5)
    reports = d.server.scene.get_handle_by_name("/false_reports")
    heads = d.server.scene.get_handle_by_name("/tracks/heads")
    assert reports is not None and len(reports.points) == view.false_valid[k].sum()
    assert heads is not None and len(heads.points) > 0 and np.isfinite(heads.points).all()
    # the report of a recorded result is written (plot_nees of all-NaN NEES says "no data")
    event = FakeEvent()
    d.results.download_report(event)
    assert d.status.error is None and any(n.endswith(".html") for n in event.client.files)


def test_an_oversized_file_is_refused_at_once_naming_it(simulated):
    d = simulated
    shown = d.view
    t0 = time.perf_counter()
    assert not d.scenario.load_recording("big.4607", b"\0" * (MAX_RECORDING_BYTES + 1))
    assert time.perf_counter() - t0 < 5.0
    assert_one_line_refusal(d, "big.4607")
    assert "64.0 MiB limit of a STANAG 4607 file" in d.status.error
    assert d.recording is None and d.view is shown and d.worker.idle


@pytest.mark.parametrize("name, content", [
    ("garbage.4607", bytes(range(256)) * 64),
    ("empty.4607", b""),
    (EVIL_NAME, b"\x01" * 100),
], ids=["garbage", "empty", "hostile-name"])
def test_a_file_the_reader_refuses_is_one_line_naming_it(simulated, monkeypatch, name, content):
    d = simulated
    shown = d.view
    replaced = []
    monkeypatch.setattr(d.scenario._guard_4607, "replace_notice", lambda *a: replaced.append(a))
    assert d.scenario.load_recording(name, content, notice=(7, "t7"))  # accepted for the worker to decode
    settle(d)
    assert_one_line_refusal(d, name)
    deadline = time.time() + 5  # the uploading page's notice becomes the refusal (a thread of its own)
    while not replaced and time.time() < deadline:
        time.sleep(0.02)
    assert replaced == [(7, "t7", d.status.error)]
    assert d.recording is None and not d.scenario.recording_note.visible
    assert d.view is shown  # the page keeps what it showed
    d.submit()  # the next change computes the simulation again, and clears the refusal
    settle(d)
    assert d.status.error is None and not d.view.recorded


def test_a_hostile_file_name_is_escaped_where_the_recording_is_named(simulated, recorded_file):
    d = simulated
    assert d.scenario.load_recording(EVIL_NAME, recorded_file)
    settle(d)
    assert d.status.error is None and d.view.recorded
    for content in (d.scenario.recording_note.content, d.status.line.content):
        assert md_text(one_line(EVIL_NAME, 80)) in content
        assert "<img" not in content and "[x](javascript" not in content and "\n#" not in content


def test_the_websocket_upload_of_the_4607_button_is_refused_at_its_first_message(dash):
    """As tests/app/test_dashboard_security.py drives the scenario button: a declared size over
    the 64 MiB limit opens no transfer."""
    from viser import _messages

    from app import browser as br

    ws, gui = dash.server._websock_server, dash.server.gui
    uid = br.uuid_of(dash.scenario.upload_4607)
    dash.status.clear_error()
    msg = _messages.FileTransferStartUpload(uid, "big4607", "big.4607", "application/octet-stream", 200,
                                            MAX_RECORDING_BYTES + 1)
    for cb in list(ws._incoming_handlers[type(msg)]):
        cb(12345, msg)
    assert "big4607" not in gui._current_file_upload_states
    deadline = time.time() + 5
    while dash.status.error is None and time.time() < deadline:
        time.sleep(0.02)
    assert "big.4607: 64.0 MiB is over the 64.0 MiB limit of a STANAG 4607 file" in dash.status.error
    dash.status.clear_error()
