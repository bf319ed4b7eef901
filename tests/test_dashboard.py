"""The dashboard without a browser: GUI values set from Python drive the estimator as core predicts."""
import threading
import time

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app.cli import main as cli_main
from app.dashboard import PREVIEW_RUNS, Dashboard
from app.worker import LatestOnlyWorker
from core import api

RUNS = 4


class FakeClient:
    def __init__(self):
        self.files = {}
        self.client_id = -1

    def send_file_download(self, name, content, **kw):
        self.files[name] = content


class FakeEvent:
    def __init__(self):
        self.client = FakeClient()


@pytest.fixture(scope="module")
def dash():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = Dashboard(server, runs=RUNS, seed=2)
    assert d.worker.wait_idle(180)
    yield d
    d.close()
    server.stop()


def settle(d, timeout_s=180):
    assert d.worker.wait_idle(timeout_s)
    return d.view.results


def reset(d):
    d.apply_preset(("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"), ("surveyed",))
    return settle(d)


def test_first_result_is_the_default_scenario(dash):
    res = settle(dash)
    assert dash.base.source_path == str(api.DEFAULT_SCENARIO)
    assert res.runs == RUNS and res.seed == 2
    assert res.mode_names == ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks")
    assert dash.last_error is None
    assert "Ready" in dash.status.content
    # the table holds the same figures the facade gives
    for mode in res.mode_names:
        assert (f"| {mode} | {res.mean_rms_htle(mode, 'all_movers'):.2f} | {res.mean_gospa(mode):.2f} |"
                in dash.table.content)


def test_more_survey_error_raises_the_surveyed_htle(dash):
    """Core predicts it: surveyed fiducials placed 30 m (1 sigma) off their true spots pull the
    bias estimate, and every track with it, off by about as much."""
    before = reset(dash)
    dash.sliders["fiducials.survey_sigma_m"].value = 30.0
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
    dash.mode_boxes["ignore"].value = True
    for key in ("bias.range_sigma_m", "bias.azimuth_sigma_mrad", "bias.platform_sigma_m"):
        dash.sliders[key].value = 0.0
    res = settle(dash)
    assert res.scenario.bias.azimuth_sigma_rad == 0.0
    np.testing.assert_array_equal(res.htle[:, res.mode_names.index("ignore")],
                                  res.htle[:, res.mode_names.index("no_bias")])
    dash.mode_boxes["ignore"].value = False
    reset(dash)


def test_fiducial_union_is_the_estimator_mode(dash):
    reset(dash)
    dash.source_boxes["tracks"].value = True
    res = settle(dash)
    assert dash.focus_mode() == "surveyed+tracks"
    assert "surveyed+tracks" in res.mode_names
    assert dash.bias_mode.value == "surveyed+tracks"
    assert "surveyed+tracks" in dash.teaching.content
    dash.source_boxes["tracks"].value = False
    reset(dash)


def test_presets_choose_the_paper_cases(dash):
    dash.apply_preset(("no_bias", "bias_comp"), ("non_surveyed",))
    res = settle(dash)
    assert res.mode_names == ("no_bias", "bias_comp", "non_surveyed")
    assert dash.focus_mode() == "non_surveyed"
    reset(dash)


def test_broken_upload_is_refused_and_changes_nothing(dash):
    res = reset(dash)
    before = (dash.base, dash.overrides(), dash.scenario_dropdown.options, dash.results_shown)
    text = api.DEFAULT_SCENARIO.read_text().replace("azimuth_tau_s = 300.0", "azimuth_tau_s = -3.0")
    assert not dash.load_uploaded("broken.toml", text.encode())
    assert "bias.azimuth_tau_s" in dash.error_box.content and "> 0" in dash.error_box.content
    assert not dash.load_uploaded("garbage.toml", b"[bias\nrange = ")
    assert "not valid TOML" in dash.error_box.content
    assert dash.worker.idle
    assert (dash.base, dash.overrides(), dash.scenario_dropdown.options, dash.results_shown) == before
    assert dash.view.results is res


def test_good_upload_becomes_the_scenario(dash):
    text = api.DEFAULT_SCENARIO.read_text().replace("range_sigma_m = 6.0\nrange_tau_s",
                                                    "range_sigma_m = 12.0\nrange_tau_s")
    assert "range_sigma_m = 12.0" in text
    assert dash.load_uploaded("mine.toml", text.encode())
    res = settle(dash)
    assert dash.sliders["bias.range_sigma_m"].value == 12.0
    assert res.scenario.bias.range_sigma_m == 12.0
    assert dash.scenario_dropdown.value == "uploaded: mine.toml"
    assert dash.last_error is None
    dash.scenario_dropdown.value = "paper_eds1.toml"
    settle(dash)
    assert dash.sliders["bias.range_sigma_m"].value == 6.0


def test_settings_download_round_trips(dash):
    reset(dash)
    dash.sliders["bias.azimuth_tau_s"].value = 700.0
    ev = FakeEvent()
    dash._download_toml(ev)
    (name, content), = ev.client.files.items()
    assert name.endswith(".toml")
    back = api.parse_scenario_text(content, name)
    assert back == dash.current_scenario()
    assert back.bias.azimuth_tau_s == 700.0
    dash.sliders["bias.azimuth_tau_s"].value = 300.0
    settle(dash)


def test_results_download_holds_the_plotted_curves(dash):
    res = reset(dash)
    ev = FakeEvent()
    dash._download_csv(ev)
    text = ev.client.files["gmti_bias_results.csv"].decode()
    assert "time_avg_rms_htle_m" in text and "htle_rms_m" in text
    assert f"{res.mean_rms_htle('surveyed'):.4f}"[:5] in text
    ev = FakeEvent()
    dash._download_png(ev)
    assert ev.client.files["htle.png"][:8] == b"\x89PNG\r\n\x1a\n"


def test_playback_reads_the_arrays_of_the_last_result(dash):
    res = reset(dash)
    dash.time_slider.value = 950.0  # sensor-2 is in its turn 900-1000 s (scenario file)
    k = dash.frame_index
    assert res.times_s[k] <= 950.0 < res.times_s[min(k + 1, res.times_s.size - 1)] or k == res.times_s.size - 1
    assert dash.view.sensor_in_turn[k].tolist() == [False, True]
    t, curves, band = dash.htle_curves()
    assert set(curves) == set(res.mode_names)
    # the cursor series marks the playback time
    cursor = dash.htle_plot.data[-1]
    i = int(np.flatnonzero(np.isfinite(cursor))[0])
    assert abs(t[i] - 950.0) <= 1.5
    dash.time_slider.value = dash.time_slider.max


def test_bad_values_show_an_error_and_keep_the_results(dash):
    res = reset(dash)
    for box in (*dash.mode_boxes.values(), *dash.source_boxes.values()):
        box.value = False
    assert "at least one" in dash.last_error
    assert dash.view.results is res
    reset(dash)
    assert dash.last_error is None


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
    # only the last request's result is delivered, and no job per step piles up
    assert done[-1] == 390
    assert len(done) <= 3 and w.completed == len(done)
    assert w.superseded >= 10 and len(seen) <= 40
    w.stop()


def test_worker_hands_on_interim_results_until_a_newer_request_waits():
    """check.interim delivers a partial result on the worker thread before the job's result;
    once a newer request waits it raises Superseded, so a stale preview is never shown."""
    got, release = [], threading.Event()

    def compute(req, check):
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
    assert w.interims == 3 and w.superseded == 1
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
    h = dash.sliders["bias.platform_sigma_m"]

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
    from core.cli import build_parser

    args = build_parser(COMMANDS).parse_args(["serve"])
    assert args.host == "127.0.0.1" and args.port == 8080
    assert args.scenario == str(api.DEFAULT_SCENARIO)


def test_row_quantile_matches_numpy():
    from app.dashboard import row_quantile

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
    dash.time_slider.value = 700.0
    k = dash.frame_index
    short = len(dash._last_trail_points)
    dash.trail.value = "whole run"
    long = len(dash._last_trail_points)
    assert long > 2 * short
    li, j = res.mode_names.index("surveyed"), res.world.mover_index[0]
    truth = res.world.truth_en_m[k, j]
    drawn = truth + dash.magnify_tracks.value * (res.est.track_en[k, li, 0, j] - truth)
    assert np.min(np.linalg.norm(dash._last_trail_points[:, :2] * 1000.0 - drawn, axis=1)) < 1e-6  # m, same numbers
    dash.trail.value = "last 200 s"
    dash.time_slider.value = dash.time_slider.max


def test_clutter_scenario_from_the_dropdown(dash):
    """Switching files: the sliders show the file's detection values, and the map's false
    reports layer holds the dwell's false reports of run 0."""
    dash.scenario_dropdown.value = "paper_eds1_clutter.toml"
    res = settle(dash)
    assert res.scenario.info.name == "paper_eds1_clutter"
    assert dash.sliders["detection.probability"].value == 0.9
    assert dash.sliders["detection.false_alarm_density_per_km2"].value == 0.01
    dash.time_slider.value = 800.0
    k = dash.frame_index
    assert dash.view.false_valid[k].sum() == res.meas.false_valid[k, 0].sum()
    dash.scenario_dropdown.value = "paper_eds1.toml"
    res = settle(dash)
    assert res.meas.false_valid.sum() == 0
    dash.time_slider.value = dash.time_slider.max


def test_association_control_drives_the_tracker(dash):
    """The association dropdown: mht on the clutter file gives the tracker's results (the same
    figures as the facade on the same settings), its purity in the table, and the map's
    tentative-track layer holds the estimator mode's tentative tracks of run 0 at the dwell."""
    dash.scenario_dropdown.value = "paper_eds1_clutter.toml"
    settle(dash)
    previews = dash.previews_shown
    dash.association.value = "mht"
    res = settle(dash)
    assert res.scenario.tracker.association == "mht" and res.est.tracker is not None
    # a tracker answers first with a one-run preview of the same settings, then the full result
    assert dash.previews_shown == previews + 1 and not dash.view.preview and res.runs == RUNS
    pre = dash.last_preview.results
    assert pre.runs == PREVIEW_RUNS < RUNS and pre.scenario == res.scenario and pre.est.tracker is not None
    assert "Ready" in dash.status.content
    ref = api.run(dash.current_scenario(), res.mode_names, runs=RUNS, seed=2)
    for mode in res.mode_names:
        assert res.mean_rms_htle(mode) == ref.mean_rms_htle(mode)
        tm = res.track_metrics(mode)
        assert f"| {tm['track_purity']:.3f} | {tm['identity_switches']:.1f} |" in dash.table.content
    tr = res.est.tracker
    li = res.mode_names.index("surveyed")
    ks = tr.view.dwells_with_tentative(li)
    assert ks.size > 10  # false reports start tentative tracks that die
    dash.time_slider.value = float(res.times_s[ks[len(ks) // 2]])
    k = dash.frame_index
    drawn = dash._tentative_tracks(dash.view, k)
    assert drawn.shape[0] == (tr.view.status[k, li] == api.TENTATIVE).sum() > 0
    assert "tentative" in dash.legend.content
    dash.association.value = "oracle"
    dash.scenario_dropdown.value = "paper_eds1.toml"
    settle(dash)
    dash.time_slider.value = dash.time_slider.max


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
    assert dash.load_uploaded("variant.toml", _variant_toml(edit))
    res = settle(dash)
    assert dash.last_error is None, dash.last_error
    assert "Ready" in dash.status.content
    dash.time_slider.value = 800.0
    assert dash.last_error is None
    assert res.reported_targets[1].replace("_", " ") in dash.table.content
    dash.scenario_dropdown.value = "paper_eds1.toml"
    settle(dash)
    dash.time_slider.value = dash.time_slider.max


def test_zip_download_holds_the_run_files_and_the_settings(dash):
    import io
    import zipfile

    res = reset(dash)
    ev = FakeEvent()
    dash._download_zip(ev)
    zf = zipfile.ZipFile(io.BytesIO(ev.client.files["gmti_bias_results.zip"]))
    assert set(zf.namelist()) == {"summary.csv", "htle.csv", "measurements.csv", "tracks.csv", "biases.csv",
                                  "bias_nees.csv", "track_quality.csv", "htle.png", "settings.toml"}
    assert api.parse_scenario_text(zf.read("settings.toml"), "settings.toml") == res.scenario
    assert zf.read("summary.csv").decode().splitlines()[0] == (
        "mode,target,rms_htle_m,runs,association,track_purity,gospa_m,ospa_m,identity_switches,false_tracks,missed_share,"
        "fiducials_from_false_tracks,dropped_tracks,tracked_share")


def test_a_crowded_scenario_draws_only_the_estimators_tracks(dash):
    """The dense scenario (100 movers) computes and draws; the map's trails are the
    estimator's mode only: as many segments as that mode's trails alone give."""
    dash.scenario_dropdown.value = "dense_grid.toml"
    res = settle(dash, 600)
    assert dash.last_error is None, dash.last_error
    dash.time_slider.value = 900.0
    k = dash.frame_index
    n_tracks = int(res.est.track_valid[k, res.mode_names.index(dash.view.footprint_mode), 0,
                                       res.world.mover_index].sum())
    assert n_tracks > 50
    t = res.times_s
    k0 = int(np.searchsorted(t, t[k] - 200.0))  # TRAIL_S, every other dwell (app.dashboard)
    steps = np.unique(np.append(np.arange(k, k0 - 1, -2)[::-1], k))
    ok = res.est.track_valid[steps, res.mode_names.index(dash.view.footprint_mode), 0][:, res.world.mover_index]
    assert len(dash._last_trail_points) == 2 * int((ok[:-1] & ok[1:]).sum())
    dash.scenario_dropdown.value = "paper_eds1.toml"
    settle(dash)
    dash.time_slider.value = dash.time_slider.max
