"""The dashboard without a browser: GUI values set from Python drive the estimator as core predicts."""
import threading
import time

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app.cli import main as cli_main
from app.dashboard import PREVIEW_RUNS
from app.worker import LatestOnlyWorker
from core import api
from dashboards import FakeEvent, running_dashboard, settle

RUNS = 4


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, 2) as d:
        yield d




def shown_views(d, timeout_s=180) -> list:
    """The Views the page shows one after the other (``Dashboard.view``, polled every 5 ms)
    until the worker is idle: the one shown at the call first."""
    seen, deadline = [], time.time() + timeout_s
    while time.time() < deadline:
        idle = d.worker.idle  # before the view: once idle, the view read is the last
        v = d.view
        if not seen or v is not seen[-1]:
            seen.append(v)
        if idle:
            return seen
        time.sleep(0.005)
    raise AssertionError(f"the worker is still busy after {timeout_s} s")


def scene_node(d, name):
    """A scene node as the server holds it (what every page is sent)."""
    node = d.server.scene.get_handle_by_name(name)
    assert node is not None, name
    return node


def reset(d):
    d.apply_preset(("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"), ("surveyed",))
    return settle(d)


def test_first_result_is_the_default_scenario(dash):
    res = settle(dash)
    assert dash.base.source_path == str(api.DEFAULT_SCENARIO)
    assert res.runs == RUNS and res.seed == 2
    # the page opens with the coupled estimator (surveyed@coupled) beside the paper's five curves
    assert res.mode_names == ("no_bias", "bias_comp", "surveyed@coupled", "surveyed", "non_surveyed", "tracks")
    assert dash.controls.focus_mode() == "surveyed@coupled"
    assert dash.status.error is None
    assert "Ready" in dash.status.line.content
    # the table holds the same figures the facade gives
    for mode in res.mode_names:
        assert f"| {mode} | {res.mean_rms_htle(mode, 'all_movers'):.2f} | " in dash.results.table.content


def test_more_survey_error_raises_the_surveyed_htle(dash):
    """Core predicts it: surveyed fiducials placed 30 m (1 sigma) off their true spots pull the
    bias estimate, and every track with it, off by about as much."""
    before = reset(dash)
    dash.controls.sliders["fiducials.survey_sigma_m"].value = 30.0
    after = settle(dash)
    assert after.scenario.fiducials.survey_sigma_m == 30.0
    assert after.mean_rms_htle("surveyed") > 2 * before.mean_rms_htle("surveyed")
    # only the surveyed lane was recomputed; the others are bit for bit as before
    assert after.recomputed == ("surveyed",)
    assert after.mean_rms_htle("non_surveyed") == before.mean_rms_htle("non_surveyed")
    reset(dash)


def test_without_biases_ignore_equals_no_bias(dash):
    """Zero bias sigmas make the biased and unbiased measurement sets equal (simulation.simulate
    adds the same noise to both), so 'ignore' must reproduce 'no_bias' exactly."""
    reset(dash)
    dash.controls.mode_boxes["ignore"].value = True
    for key in ("bias.range_sigma_m", "bias.azimuth_sigma_mrad", "bias.platform_sigma_m"):
        dash.controls.sliders[key].value = 0.0
    res = settle(dash)
    assert res.scenario.bias.azimuth_sigma_rad == 0.0
    np.testing.assert_array_equal(res.htle[:, res.mode_names.index("ignore")],
                                  res.htle[:, res.mode_names.index("no_bias")])
    dash.controls.mode_boxes["ignore"].value = False
    reset(dash)


def test_fiducial_union_is_the_estimator_mode(dash):
    reset(dash)
    dash.controls.fiducials.value = "surveyed + tracks"
    res = settle(dash)
    assert dash.controls.focus_mode() == "surveyed+tracks"
    assert "surveyed+tracks" in res.mode_names
    assert dash.results.bias_mode.value == "surveyed+tracks"
    assert "surveyed+tracks" in dash.teaching.html.content
    dash.controls.fiducials.value = "surveyed static movers"
    reset(dash)


def test_presets_choose_the_paper_cases(dash):
    dash.apply_preset(("no_bias", "bias_comp"), ("non_surveyed",))
    res = settle(dash)
    assert res.mode_names == ("no_bias", "bias_comp", "non_surveyed")
    assert dash.controls.focus_mode() == "non_surveyed"
    reset(dash)


def test_broken_upload_is_refused_and_changes_nothing(dash):
    res = reset(dash)
    before, shown = (dash.base, dash.controls.overrides(), dash.scenario.dropdown.options), dash.view
    text = api.DEFAULT_SCENARIO.read_text().replace("azimuth_tau_s = 300.0", "azimuth_tau_s = -3.0")
    assert not dash.scenario.load_uploaded("broken.toml", text.encode())
    assert "bias.azimuth_tau_s" in dash.status.error_box.content and "> 0" in dash.status.error_box.content
    assert not dash.scenario.load_uploaded("garbage.toml", b"[bias\nrange = ")
    assert "not valid TOML" in dash.status.error_box.content
    assert dash.worker.idle
    assert (dash.base, dash.controls.overrides(), dash.scenario.dropdown.options) == before
    assert dash.view is shown and dash.view.results is res


def test_good_upload_becomes_the_scenario(dash):
    text = api.DEFAULT_SCENARIO.read_text().replace("range_sigma_m = 6.0\nrange_tau_s",
                                                    "range_sigma_m = 12.0\nrange_tau_s")
    assert "range_sigma_m = 12.0" in text
    assert dash.scenario.load_uploaded("mine.toml", text.encode())
    res = settle(dash)
    assert dash.controls.sliders["bias.range_sigma_m"].value == 12.0
    assert res.scenario.bias.range_sigma_m == 12.0
    assert dash.scenario.dropdown.value == "uploaded: mine.toml"
    assert dash.status.error is None
    dash.scenario.dropdown.value = "paper_eds1.toml"
    settle(dash)
    assert dash.controls.sliders["bias.range_sigma_m"].value == 6.0


def test_settings_download_round_trips(dash):
    reset(dash)
    dash.controls.sliders["bias.azimuth_tau_s"].value = 700.0
    ev = FakeEvent()
    dash.scenario.download_toml(ev)
    (name, content), = ev.client.files.items()
    assert name.endswith(".toml")
    back = api.parse_scenario_text(content, name)
    assert back == dash.current_scenario()
    assert back.bias.azimuth_tau_s == 700.0
    dash.controls.sliders["bias.azimuth_tau_s"].value = 300.0
    settle(dash)


def test_results_download_holds_the_plotted_curves(dash):
    res = reset(dash)
    ev = FakeEvent()
    dash.results.download_csv(ev)
    text = ev.client.files["gmti_bias_results.csv"].decode()
    assert "time_avg_rms_htle_m" in text and "htle_rms_m" in text
    assert f"{res.mean_rms_htle('surveyed'):.4f}"[:5] in text
    ev = FakeEvent()
    dash.results.download_png(ev)
    assert ev.client.files["htle.png"][:8] == b"\x89PNG\r\n\x1a\n"


def test_playback_reads_the_arrays_of_the_last_result(dash):
    res = reset(dash)
    dash.playback.time_slider.value = 950.0  # sensor-2 is in its turn 900-1000 s (scenario file)
    k = dash.playback.dwell(dash.view.times_s)
    assert res.times_s[k] <= 950.0 < res.times_s[min(k + 1, res.times_s.size - 1)] or k == res.times_s.size - 1
    assert dash.view.sensor_in_turn[k].tolist() == [False, True]
    assert [scene_node(dash, f"/labels/sensor-{s}").text.endswith(" (turn)") for s in (0, 1)] == [False, True]
    plot = dash.results.htle_plot
    labels = [s["label"] for s in plot.series]
    assert set(res.mode_names) <= set(labels) and labels[-1] == "playback time"
    # the cursor series marks the playback time
    t, cursor = plot.data[0], plot.data[-1]
    i = int(np.flatnonzero(np.isfinite(cursor))[0])
    assert abs(t[i] - 950.0) <= 1.5
    dash.playback.time_slider.value = dash.playback.time_slider.max


def test_bad_values_show_an_error_and_keep_the_results(dash):
    res = reset(dash)
    for box in dash.controls.mode_boxes.values():
        box.value = False
    dash.controls.fiducials.value = "none (no bias estimation)"
    assert "Nothing to compute" in dash.status.error
    assert dash.view.results is res
    reset(dash)
    assert dash.status.error is None


def test_worker_keeps_only_the_latest_request():
    done, seen = [], []

    def compute(req, check):
        seen.append(req)
        for i in range(20):  # 20 steps of 5 ms, checking for newer requests
            time.sleep(0.005)
            check(i, 20)
        return req * 10

    w = LatestOnlyWorker(compute, lambda s, r, out: done.append(out), lambda *a: done.append(a))
    for i in range(40):  # a slider drag: 40 values, 2 ms apart
        w.submit(i)
        time.sleep(0.002)
    assert w.wait_idle(10)
    # every job takes 100 ms, longer than the 2 ms between requests: each is abandoned at its
    # next check once a newer request waits, so (on a machine that is not stalled for 100 ms)
    # only the last request's result is delivered, and no job per step piles up: most jobs
    # started are abandoned
    assert done[-1] == 390
    assert len(done) <= 3
    assert len(seen) - len(done) >= 10 and len(seen) <= 40
    w.stop()


def test_worker_hands_on_interim_results_until_a_newer_request_waits():
    """check.interim delivers a partial result on the worker thread before the job's result;
    once a newer request waits it raises Superseded, so a stale preview is never shown."""
    got, started, release = [], [], threading.Event()

    def compute(req, check):
        started.append(req)
        check.interim(("preview", req))
        if req == "slow":
            release.wait(5)
            check.interim(("late preview", req))  # the newer request is waiting by now
        return ("full", req)

    w = LatestOnlyWorker(compute, lambda s, r, out: got.append(out), lambda *a: got.append(a),
                         on_interim=lambda s, r, out: got.append(("interim",) + out))
    w.submit("fast")
    assert w.wait_idle(5)
    assert got == [("interim", "preview", "fast"), ("full", "fast")]
    got.clear()
    w.submit("slow")
    time.sleep(0.05)
    w.submit("next")
    release.set()
    assert w.wait_idle(5)
    assert got == [("interim", "preview", "slow"), ("interim", "preview", "next"), ("full", "next")]
    assert started == ["fast", "slow", "next"]  # "slow" was abandoned: no result of it
    w.stop()


def test_worker_reports_a_failure_and_keeps_serving():
    errors, done = [], []

    def compute(req, check):
        if req == "bad":
            raise ValueError("bias.range_sigma_m = -1.0: must be >= 0")
        return req

    w = LatestOnlyWorker(compute, lambda s, r, out: done.append(out), lambda s, r, e, tb: errors.append(str(e)))
    w.submit("bad")
    assert w.wait_idle(5)
    w.submit("good")
    assert w.wait_idle(5)
    assert errors == ["bias.range_sigma_m = -1.0: must be >= 0"] and done == ["good"]
    w.stop()


def test_two_threads_of_slider_changes_end_with_the_last_value(dash):
    reset(dash)
    h = dash.controls.sliders["bias.platform_sigma_m"]

    def drag(values):
        for v in values:
            h.value = v
            time.sleep(0.01)

    t = threading.Thread(target=drag, args=([1.0, 2.0, 3.0, 4.0],))
    t.start()
    t.join()
    res = settle(dash)
    assert res.scenario.bias.platform_sigma_m == 4.0
    h.value = 2.5
    settle(dash)


def test_serve_rejects_a_bad_scenario_with_one_line(capsys, tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_text("[bias]\nrange_sigma_m = 'a'\n")
    assert cli_main(["serve", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gmti-bias: error:") and "\n" not in err
    assert cli_main(["serve", "--port", "70000"]) == 2
    assert "[1, 65535]" in capsys.readouterr().err


def test_serve_binds_to_localhost_by_default():
    from app.cli import COMMANDS
    from core.commands.cli import build_parser

    args = build_parser(COMMANDS).parse_args(["serve"])
    assert args.host == "127.0.0.1" and args.port == 8080
    assert args.scenario == str(api.DEFAULT_SCENARIO)


def test_row_quantile_matches_numpy():
    from app.panels.results import row_quantile

    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 7))
    a[rng.random(a.shape) < 0.2] = np.nan
    a[3] = np.nan
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        expected = np.nanpercentile(a, [10, 90], axis=1)
    np.testing.assert_allclose(row_quantile(a, 0.1), expected[0], equal_nan=True)
    np.testing.assert_allclose(row_quantile(a, 0.9), expected[1], equal_nan=True)


def test_trails_follow_the_playback_time(dash):
    """The trail layer ends at the playback time: its last points are the drawn track positions
    of the current dwell, truth + magnification x (estimate - truth)."""
    res = reset(dash)
    dash.playback.time_slider.value = 700.0
    k = dash.playback.dwell(dash.view.times_s)
    assert res.times_s[k] <= 700.0 < res.times_s[k + 1]
    short = len(scene_node(dash, "/tracks/trails").points)  # segments
    dash.map.trail.value = "whole run"
    long = len(scene_node(dash, "/tracks/trails").points)
    assert long > 2 * short
    li, j = res.mode_names.index("surveyed"), np.flatnonzero(~res.is_static)[0]
    truth = res.truth_en_m[k, j]
    drawn = truth + dash.map.magnify_tracks.value * (res.track_positions(0)[0][k, li, j] - truth)
    ends = scene_node(dash, "/tracks/trails").points.reshape(-1, 3)[:, :2]  # km, float32
    assert np.all(ends == (drawn / 1000.0).astype(np.float32), axis=1).any()  # the same numbers
    dash.map.trail.value = "last 200 s"
    dash.playback.time_slider.value = dash.playback.time_slider.max


def test_clutter_scenario_from_the_dropdown(dash):
    """Switching files: the sliders show the file's detection values, and the map's false
    reports layer holds the dwell's false reports of run 0."""
    dash.scenario.dropdown.value = "paper_eds1_clutter.toml"
    res = settle(dash)
    assert res.scenario.info.name == "paper_eds1_clutter"
    assert dash.controls.sliders["detection.probability"].value == 0.9
    assert dash.controls.sliders["detection.false_alarm_density_per_km2"].value == 0.01
    dash.playback.time_slider.value = 800.0
    k = dash.playback.dwell(dash.view.times_s)
    false_en, false_valid = res.false_reports_en(0)
    drawn = scene_node(dash, "/false_reports").points  # km, float32
    assert false_valid[k].sum() > 0
    np.testing.assert_array_equal(drawn[:, :2], (false_en[k][false_valid[k]] / 1000.0).astype(np.float32))
    dash.scenario.dropdown.value = "paper_eds1.toml"
    res = settle(dash)
    assert res.false_reports_en(0)[1].sum() == 0
    assert len(scene_node(dash, "/false_reports").points) == 0
    dash.playback.time_slider.value = dash.playback.time_slider.max


def test_association_control_drives_the_tracker(dash):
    """The association dropdown: mht on the clutter file gives the tracker's results (the same
    figures as the facade on the same settings), its purity in the table, and the map's
    tentative-track layer holds the estimator mode's tentative tracks of run 0 at the dwell."""
    dash.scenario.dropdown.value = "paper_eds1_clutter.toml"
    before = settle(dash)
    dash.controls.association.value = "mht"
    views = [v for v in shown_views(dash) if v.results is not before]
    res = dash.view.results
    assert res.scenario.tracker.association == "mht" and res.est.tracker is not None
    # a tracker answers first with a one-run preview of the same settings, then the full result
    assert [v.preview for v in views] == [True, False] and views[-1] is dash.view and res.runs == RUNS
    pre = views[0].results
    assert pre.runs == PREVIEW_RUNS < RUNS and pre.scenario == res.scenario and pre.est.tracker is not None
    assert "Ready" in dash.status.line.content
    ref = api.run(dash.current_scenario(), res.mode_names, runs=RUNS, seed=2)
    for mode in res.mode_names:
        assert res.mean_rms_htle(mode) == ref.mean_rms_htle(mode)
        tm = res.track_metrics(mode)
        assert f"| {tm['track_purity']:.3f} | {tm['identity_switches']:.1f} |" in dash.results.table.content
    tr = res.est.tracker
    li = res.mode_names.index("surveyed")
    ks = tr.view.dwells_with_tentative(li)
    assert ks.size > 10  # false reports start tentative tracks that die
    dash.playback.time_slider.value = float(res.times_s[ks[len(ks) // 2]])
    k = dash.playback.dwell(dash.view.times_s)
    assert dash.view.footprint_mode == "surveyed"
    drawn = scene_node(dash, "/tracks/tentative").points
    assert drawn.shape[0] == (tr.view.status[k, li] == api.TENTATIVE).sum() > 0
    np.testing.assert_array_equal(drawn[:, :2], (tr.view.tentative_en(k, li) / 1000.0).astype(np.float32))
    assert "tentative" in dash.map.legend.content
    dash.controls.association.value = "oracle"
    dash.scenario.dropdown.value = "paper_eds1.toml"
    settle(dash)
    dash.playback.time_slider.value = dash.playback.time_slider.max


def _variant_toml(edit) -> bytes:
    from core.scenario import parse_scenario, scenario_to_dict

    d = scenario_to_dict(api.load_scenario(api.DEFAULT_SCENARIO))
    edit(d)
    return api.scenario_to_toml(parse_scenario(d, "variant")).encode()


@pytest.mark.parametrize("edit", [
    lambda d: (d.__setitem__("static_movers", []), d["fiducials"].__setitem__("static_movers_used", 0)),
    lambda d: d.__setitem__("targets", []),
    lambda d: d.__setitem__("sensors", d["sensors"][:1]),
], ids=["no static movers", "no movers", "one sensor"])
def test_unusual_uploads_are_drawn_without_error(dash, edit):
    """The same unusual scenarios the engine tests run: the dashboard computes, fills its
    panels and draws a frame at mid-run without an error."""
    assert dash.scenario.load_uploaded("variant.toml", _variant_toml(edit))
    res = settle(dash)
    assert dash.status.error is None, dash.status.error
    assert "Ready" in dash.status.line.content
    dash.playback.time_slider.value = 800.0
    assert dash.status.error is None
    assert res.reported_targets[1].replace("_", " ") in dash.results.table.content
    dash.scenario.dropdown.value = "paper_eds1.toml"
    settle(dash)
    dash.playback.time_slider.value = dash.playback.time_slider.max


def test_zip_download_holds_the_run_files_and_the_settings(dash):
    import io
    import zipfile

    res = reset(dash)
    ev = FakeEvent()
    dash.results.download_zip(ev)
    zf = zipfile.ZipFile(io.BytesIO(ev.client.files["gmti_bias_results.zip"]))
    assert set(zf.namelist()) == {"summary.csv", "htle.csv", "measurements.csv", "tracks.csv", "biases.csv",
                                  "bias_nees.csv", "track_nees.csv", "track_quality.csv", "observability.csv",
                                  "htle.png", "settings.toml"}
    assert api.parse_scenario_text(zf.read("settings.toml"), "settings.toml") == res.scenario
    assert zf.read("summary.csv").decode().splitlines()[0] == (
        "mode,target,rms_htle_m,rms_htle_lo_m,rms_htle_hi_m,pcrlb_m,runs,association,track_purity,gospa_m,ospa_m,"
        "identity_switches,false_tracks,missed_share,fiducials_from_false_tracks,dropped_tracks,track_nees_in_band,"
        "track_position_nees_in_band,bias_nees_in_band,tracked_share")


def test_a_crowded_scenario_draws_only_the_estimators_tracks(dash):
    """The dense scenario (100 movers) computes and draws; the map's trails are the
    estimator's mode only: as many segments as that mode's trails alone give."""
    dash.scenario.dropdown.value = "dense_grid.toml"
    res = settle(dash, 600)
    assert dash.status.error is None, dash.status.error
    dash.playback.time_slider.value = 900.0
    k = dash.playback.dwell(dash.view.times_s)
    valid = res.track_positions(0)[1][:, res.mode_names.index(dash.view.footprint_mode)][:, ~res.is_static]
    assert int(valid[k].sum()) > 50
    t = res.times_s
    k0 = int(np.searchsorted(t, t[k] - 200.0))  # TRAIL_S, every other dwell (app.scene)
    steps = np.unique(np.append(np.arange(k, k0 - 1, -2)[::-1], k))
    ok = valid[steps]
    assert len(scene_node(dash, "/tracks/trails").points) == int((ok[:-1] & ok[1:]).sum())  # segments
    dash.scenario.dropdown.value = "paper_eds1.toml"
    settle(dash)
    dash.playback.time_slider.value = dash.playback.time_slider.max
