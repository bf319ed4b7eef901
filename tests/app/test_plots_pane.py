"""The expanded plots pane: large copies of the HTLE, bias and NEES plots that show what the
control panel's plots show.

Expected values: the control panel's own plots (each large plot must hold the same series,
bands, axes, y range and data arrays: exact equality, NaN equal to NaN), anchored to core's
accessors (``htle_rms_movers``, ``bias_series``, ``nees_frame``) for one series of each plot;
the playback cursor's dwell from ``np.searchsorted`` on the plotted times. The browser test
reads the uPlot the page holds (``window.__viserTestpoints``) and its bounding box.
"""

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app import browser as br
from app.panels.plots_pane import PANE_WIDTH_PX
from app.panels.results import ALL_MOVERS
from dashboards import running_dashboard, settle

RUNS = 5  # the spread band of the focus mode shows from 5 runs
RANGE_SIGMA = "bias.range_sigma_m"


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, 1) as d:
        yield d




def pairs(d):
    """(name, control panel plot, large plot) of each plot the pane copies."""
    large = d.results.plots_pane.plots
    return [("htle", d.results.htle_plot, large["htle"]), ("bias", d.results.bias_plot, large["bias"]),
            ("nees", d.consistency.nees_plot, large["nees"])]


def assert_same_plot(small, large):
    assert large.series == small.series
    assert large.bands == small.bands
    assert large.axes == small.axes
    assert large.scales == small.scales
    assert len(large.data) == len(small.data) == len(small.series)
    for got, want in zip(large.data, small.data, strict=True):
        np.testing.assert_array_equal(got, want)  # NaN where the small plot has NaN


def column(plot, label):
    return plot.data[[s["label"] for s in plot.series].index(label)]


def window_mask(res):
    lo, hi = res.window()
    return (res.times_s >= lo) & (res.times_s <= hi)


def test_opening_gives_the_large_plots_the_small_plots_data_and_series(dash):
    res = settle(dash)
    pane = dash.results.plots_pane
    pane.close()
    pane.open()
    assert pane.is_open and pane.window.visible
    for _, small, large in pairs(dash):
        assert_same_plot(small, large)
    # the same data as core's: one series of each plot
    m = window_mask(res)
    large = pane.plots
    li = res.mode_names.index("surveyed")
    np.testing.assert_array_equal(column(large["htle"], "surveyed"), res.htle_rms_movers[m, li])
    mode = dash.results.bias_mode.value
    _, true, _, _ = res.bias_series(mode, dash.results.bias_sensor.value, "azimuth_rad", 0)
    np.testing.assert_array_equal(column(large["bias"], "true azimuth bias"), true * 1000.0)
    nf = res.nees_frame()
    nf = nf[nf["mode"] == dash.consistency.mode.value]
    np.testing.assert_array_equal(large["nees"].data[-2], nf["band_hi"].to_numpy()[m])
    # the mode colours of the small plots (api.mode_style through htle_series)
    for s_small, s_large in zip(dash.results.htle_plot.series, large["htle"].series, strict=True):
        assert s_small.get("stroke") == s_large.get("stroke")
    assert "all movers" in pane.captions["htle"].content
    pane.close()


def test_the_large_plots_follow_the_choices_and_the_cursor(dash):
    res = settle(dash)
    pane = dash.results.plots_pane
    pane.open()
    r, c = dash.results, dash.consistency
    try:
        r.htle_target.value = "target-3"
        r.bias_sensor.value, r.bias_component.value, r.bias_mode.value = "sensor-2", "range bias", "non_surveyed"
        c.mode.value = "non_surveyed"
        for _, small, large in pairs(dash):
            assert_same_plot(small, large)
        j = res.target_names.index("target-3")
        li = res.mode_names.index("tracks")
        np.testing.assert_array_equal(column(pane.plots["htle"], "tracks"), res.htle_rms[window_mask(res), li, j])
        assert pane.plots["bias"].axes[1]["label"] == "range bias (m)"
        assert "target-3" in pane.captions["htle"].content and "sensor-2" in pane.captions["bias"].content
        # the cursor: both plots draw it at the dwell of the playback time
        t = pane.plots["htle"].data[0]
        t_s = float(t[t.size // 2]) + 0.5
        dash.playback.time_slider.value = t_s
        i = int(np.searchsorted(t, t_s))
        cursor = pane.plots["htle"].data[-1]
        assert np.isfinite(cursor).sum() == 2 and np.isfinite(cursor[[i, i + 1]]).all()
        np.testing.assert_array_equal(cursor, dash.results.htle_plot.data[-1])
    finally:
        r.htle_target.value = ALL_MOVERS
        r.bias_sensor.value, r.bias_component.value, r.bias_mode.value = "sensor-1", "azimuth bias", "surveyed"
        c.mode.value = "surveyed"
        dash.playback.time_slider.value = dash.playback.time_slider.max
        pane.close()


def test_a_new_result_updates_both_plots(dash):
    settle(dash)
    pane = dash.results.plots_pane
    pane.open()
    h = dash.controls.sliders[RANGE_SIGMA]
    before = [large.data for _, _, large in pairs(dash)]
    view = dash.view
    try:
        h.value = 14.0
        settle(dash)
        assert dash.view is not view
        for (name, small, large), old in zip(pairs(dash), before, strict=True):
            assert_same_plot(small, large)
            changed = len(old) != len(large.data) or any(
                not np.array_equal(a, b, equal_nan=True) for a, b in zip(large.data, old, strict=True))
            assert changed, name  # a new result: new curves, estimates and NEES
    finally:
        h.value = 6.0
        settle(dash)
        pane.close()


def test_a_closed_pane_is_not_sent_to(dash):
    settle(dash)
    pane = dash.results.plots_pane
    pane.open()
    pane.close()
    assert not pane.is_open and not pane.window.visible
    held = {name: (large.series, large.data) for name, _, large in pairs(dash)}
    h = dash.controls.sliders[RANGE_SIGMA]
    try:
        h.value = 14.0
        settle(dash)
        dash.playback.time_slider.value = float(dash.results.htle_plot.data[0][10])  # the cursor moves
        for name, _, large in pairs(dash):
            assert large.series is held[name][0] and large.data is held[name][1], name  # nothing sent
        # while the small plot shows the new result (bias_comp's R grows with the range bias sigma)
        assert not np.array_equal(column(dash.results.htle_plot, "bias_comp"), column(pane.plots["htle"], "bias_comp"))
        pane.open()  # opening sends the newest of each plot
        for _, small, large in pairs(dash):
            assert_same_plot(small, large)
    finally:
        pane.close()
        dash.playback.time_slider.value = dash.playback.time_slider.max
        h.value = 6.0
        settle(dash)


# ---------------------------------------------------------------------------- in the browser




BOX_JS = """(id) => { const p = window.__viserTestpoints.uplots[id]; if (!p) return null;
    const r = p.chart.root.getBoundingClientRect();
    return {x: r.x, y: r.y, width: r.width, height: r.height, rows: p.chart.data[0].length}; }"""


def test_expand_plots_shows_a_large_uplot_holding_the_data(dash, chromium, tmp_path):
    res = settle(dash)
    pane = dash.results.plots_pane
    pane.close()
    page = br.open_dashboard(chromium, f"http://127.0.0.1:{dash.server.get_port()}")
    try:
        page.set_viewport_size({"width": 1600, "height": 1000})
        large = pane.plots["htle"]
        uid = br.uuid_of(large)
        assert page.evaluate(BOX_JS, uid) is None  # not drawn while closed
        page.get_by_role("button", name="Expand plots", exact=True).click()
        # drawn with data, at the window's width (the floating window is sized as it mounts)
        page.wait_for_function(f"(id) => {{ const b = ({BOX_JS})(id); return b && b.rows > 10 && b.width >= 600; }}",
                               arg=uid, timeout=30000)
        page.wait_for_timeout(500)
        box = page.evaluate(BOX_JS, uid)
        assert box["width"] >= 600 and PANE_WIDTH_PX - 60 <= box["width"] <= PANE_WIDTH_PX, box
        # the page's large plot holds the facade's RMS curve of surveyed (all movers)
        labels, data = br.plot_labels(page, large), br.plot_data(page, large)
        want = res.htle_rms_movers[window_mask(res), res.mode_names.index("surveyed")]
        got = data[labels.index("surveyed")]
        assert len(got) == want.size
        assert abs(sum(v for v in got if v is not None) - float(np.nansum(want))) < 1e-6 * float(np.nansum(want))
        # beside the control panel, clear of the map's legend (lower left)
        legend = page.get_by_text("Tracks of run 0").first.locator("xpath=..").bounding_box()  # legend_html's box
        assert box["x"] > legend["x"] + legend["width"], (box, legend)
        small = page.evaluate(BOX_JS, br.uuid_of(dash.results.htle_plot))
        assert box["x"] + box["width"] < small["x"], (box, small)
        page.screenshot(path=str(tmp_path / "plots_pane.png"))
        page.get_by_role("button", name="Close plots", exact=True).click()
        page.wait_for_function(f"(id) => ({BOX_JS})(id) === null", arg=uid, timeout=30000)
        assert not pane.is_open
    finally:
        pane.close()
        page.close()
