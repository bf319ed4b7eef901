"""The Results table and plots and the Consistency panel: what they show is what core computes.

Every expected figure is read from core's own accessors on the result shown (``summary``,
``rank_modes``, ``pcrlb_curve``, ``pcrlb_bias``, ``track_nees_frame``, ``nees_frame``); the
browser tests check that the page holds them (the uPlot data, the rendered HTML table).
"""
import re

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app import browser as br
from app.panels.results import ALL_MOVERS, BOUND_DASH, NO_LEGEND, results_table
from core import api
from dashboards import running_dashboard, settle

RUNS = 5  # the spread band of the focus mode shows from 5 runs
AZIMUTH = "bias.azimuth_sigma_mrad"


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, 1) as d:
        yield d




def show_target(d, value):
    d.results.htle_target.value = value  # the dropdown's callback redraws the plot and the table
    return d.results.table.content


def table_rows(content: str) -> dict:
    """{mode: [cells]} of the markdown table in the panel's content."""
    rows = {}
    for line in content.splitlines():
        if line.startswith("| ") and not line.startswith("| mode "):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def header(content: str) -> list:
    line = next(x for x in content.splitlines() if x.startswith("| mode "))
    return [c.strip() for c in line.strip("|").split("|")]


def fmt(v, spec=".2f"):
    return "–" if not np.isfinite(v) else format(v, spec)


def share(v):
    return "–" if not np.isfinite(v) else f"{100 * v:.0f} %"


# ---------------------------------------------------------------------------- the table


@pytest.mark.parametrize("target", [ALL_MOVERS, "target-3"])
def test_table_shows_the_summary_intervals_bound_and_consistency(dash, target):
    res = settle(dash)
    content = show_target(dash, target)
    name = res.reported_targets[1] if target == ALL_MOVERS else target
    sm = res.summary()
    row, agg = sm[sm.target == name].set_index("mode"), sm[sm.target == res.reported_targets[1]].set_index("mode")
    rows = table_rows(content)
    assert set(rows) == set(res.mode_names)
    for mode in res.mode_names:
        r, a = row.loc[mode], agg.loc[mode]
        assert np.isfinite(r.rms_htle_lo_m) and r.rms_htle_lo_m < r.rms_htle_hi_m  # 5 runs: an interval
        assert rows[mode][:5] == [fmt(r.rms_htle_m), f"{fmt(r.rms_htle_lo_m)}–{fmt(r.rms_htle_hi_m)}",
                                  fmt(r.pcrlb_m), share(a.track_nees_in_band), share(a.bias_nees_in_band)]
    # lowest RMS HTLE first
    shown = [float(rows[m][0]) for m in rows]
    assert shown == sorted(shown)
    assert f"RMS HTLE of {name.replace('_', ' ')}" in content


def test_paper_column_only_on_the_paper_settings_and_its_target(dash):
    settle(dash)
    assert "paper Fig. 4" not in header(show_target(dash, ALL_MOVERS))  # the paper's figures are of target-3
    content = show_target(dash, "target-3")
    assert header(content)[-1] == "paper Fig. 4 (m)"
    for mode, cells in table_rows(content).items():
        p = api.PAPER_FIGURE4_M.get(mode)
        assert cells[-1] == (f"≈ {p:g}" if p else "–")
    # a bias moved away from the paper's value: the settings are not the paper's any more
    h = dash.controls.sliders[AZIMUTH]
    paper_value = h.value
    h.value = paper_value + 2.0
    res = settle(dash)
    assert res.scenario != api.load_scenario(api.DEFAULT_SCENARIO)
    assert "paper Fig. 4" not in dash.results.table.content
    assert "≈" not in dash.results.table.content
    h.value = paper_value  # back on the paper's value: the column is back
    settle(dash)
    assert header(dash.results.table.content)[-1] == "paper Fig. 4 (m)"
    show_target(dash, ALL_MOVERS)


def test_association_columns_hidden_under_the_oracle_shown_with_a_tracker(dash):
    res = settle(dash)
    assert res.scenario.tracker.association == "oracle"
    for col in ("GOSPA (m)", "purity", "ID switches"):
        assert col not in header(dash.results.table.content)
    # with a tracker they are figures of the association (1.000 / 0.0 no longer by construction)
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"tracker.association": "gnn"})
    gnn = api.run(scn, ("no_bias", "surveyed"), runs=2, seed=1)
    content = results_table(gnn, None, False)
    assert header(content)[6:9] == ["GOSPA (m)", "purity", "ID switches"]
    for mode, cells in table_rows(content).items():
        tm = gnn.track_metrics(mode)
        assert cells[5:8] == [fmt(gnn.mean_gospa(mode)), fmt(tm["track_purity"], ".3f"),
                              fmt(tm["identity_switches"], ".1f")]


def test_order_not_resolved_exactly_where_the_paired_bootstrap_says_so(dash):
    res = settle(dash)
    verdicts = []
    for target in (ALL_MOVERS, "target-3", "target-1"):
        content = show_target(dash, target)
        name = res.reported_targets[1] if target == ALL_MOVERS else target
        order = list(table_rows(content))
        for a, b in zip(order[:-1], order[1:], strict=True):
            r = res.rank_modes(a, b, name)
            said = f"{a} and {b}: order not resolved at {RUNS} runs" in content
            assert said == (not r.resolved), (target, a, b, str(r))
            verdicts.append(r.resolved)
        assert content.count("order not resolved") == sum(1 for a, b in zip(order[:-1], order[1:], strict=True)
                                                          if not res.rank_modes(a, b, name).resolved)
    # both cases occur at 5 runs of seed 1 (else this test could not fail either way)
    assert any(verdicts) and not all(verdicts)
    show_target(dash, ALL_MOVERS)


# ---------------------------------------------------------------------------- the plots (server side)


def test_htle_plot_draws_each_modes_bound_dashed(dash):
    res = settle(dash)
    plot = dash.results.htle_plot
    labels = [s["label"] for s in plot.series]
    lo, hi = res.window()
    m = (res.times_s >= lo) & (res.times_s <= hi)
    for mode in res.mode_names:
        i = labels.index(f"{mode} bound")
        s = plot.series[i]
        assert tuple(s["dash"]) == BOUND_DASH and s["stroke"] == api.mode_style(mode).css
        np.testing.assert_array_equal(plot.data[i], res.pcrlb_curve(mode)[m])
    # the p10-p90 band: two series, the second out of the legend
    band = [s for s in plot.series if "of runs" in s["label"]]
    assert len(band) == 2 and [s.get("class") for s in band] == [None, NO_LEGEND]
    assert plot.axes[0]["label"] == "time (s)" and plot.axes[1]["label"] == "HTLE (m)"


def test_bias_plot_draws_truth_estimate_two_sigma_and_the_bound(dash):
    res = settle(dash)
    r = dash.results
    r.bias_mode.value, r.bias_sensor.value, r.bias_component.value = "non_surveyed", "sensor-1", "range bias"
    t, true, est, sig = res.bias_series("non_surveyed", "sensor-1", "range_m", 0)
    bound = res.pcrlb_bias("non_surveyed", "sensor-1", "range_m")
    assert np.isfinite(bound).all() and (bound > 0).all()
    # the bound is the PCRLB's bias block (core.evaluation.pcrlb.PCRLB.bias)
    li = res.mode_names.index("non_surveyed")
    np.testing.assert_array_equal(bound, res.pcrlb.bias[:, li, 0, api.BIAS_COMPONENTS.index("range_m")])
    expected = (t, true, est, est + 2 * sig, est - 2 * sig, true + 2 * bound, true - 2 * bound)
    for got, want in zip(r.bias_plot.data, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    assert r.bias_plot.axes[1]["label"] == "range bias (m)"
    r.bias_mode.value, r.bias_component.value = "surveyed", "azimuth bias"


def test_nees_plot_holds_the_modes_track_and_bias_nees(dash):
    res = settle(dash)
    c = dash.consistency
    assert c.mode.value == "surveyed@coupled"  # the estimator's mode, the one the page opens with
    c.mode.value = "non_surveyed"
    lo, hi = res.window()
    m = (res.times_s >= lo) & (res.times_s <= hi)
    tf = res.track_nees_frame()
    tf = tf[(tf["mode"] == "non_surveyed") & (tf["targets"] == "movers") & (tf["state"] == "s, s_dot")]
    nf = res.nees_frame()
    nf = nf[nf["mode"] == "non_surveyed"]
    labels = [s["label"] for s in c.nees_plot.series]
    data = c.nees_plot.data
    np.testing.assert_array_equal(data[labels.index("track NEES (movers, s, s_dot)")], tf["nees_mean"].to_numpy()[m])
    for sensor in res.sensor_names:
        want = np.where(nf["sensor"].to_numpy() == sensor, nf["nees_mean"].to_numpy(), np.nan)[m]
        np.testing.assert_array_equal(data[labels.index(f"bias NEES, {sensor}")], want)
    # each band is a (hi, lo) pair of series, filled
    assert [b["series"] for b in c.nees_plot.bands] == [(2, 3), (len(labels) - 2, len(labels) - 1)]
    np.testing.assert_array_equal(data[len(labels) - 2], nf["band_hi"].to_numpy()[m])
    # the observability bars: one row per sensor and direction of the report
    obs = res.observability_frame()
    obs = obs[obs["mode"] == "non_surveyed"]
    assert len(obs) == 5 * len(res.sensor_names)
    for ratio in obs.sigma_ratio:
        assert f"width:{100 * min(ratio, 1.0):.1f}%" in c.observability.content
    c.mode.value = "bias_comp"  # estimates nothing: the track NEES only, and a word instead of bars
    assert not any(s["label"].startswith("bias NEES") for s in c.nees_plot.series)
    assert "estimates no bias" in c.observability.content
    c.mode.value = "surveyed"


# ---------------------------------------------------------------------------- in the browser




@pytest.fixture(scope="module")
def page(dash, chromium):
    """One page for the module's browser tests (opening one takes 5-6 s on 2 cores)."""
    settle(dash)
    pg = br.open_dashboard(chromium, f"http://127.0.0.1:{dash.server.get_port()}")
    yield pg
    pg.close()


def test_page_renders_the_table_as_a_table_with_interval_cells(dash, page):
    res = settle(dash)
    sm = res.summary()
    agg = sm[sm.target == res.reported_targets[1]].set_index("mode")
    page.wait_for_selector(".gmti-table table td")
    cells = page.evaluate("""() => Array.from(document.querySelectorAll('.gmti-table table tr'))
        .map(tr => Array.from(tr.cells).map(c => c.innerText.trim()))""")
    assert cells[0][:3] == ["mode", "RMS HTLE (m)", "95 % interval (m)"]
    body = {row[0]: row[1:] for row in cells[1:]}
    assert set(body) == set(res.mode_names)
    for mode in res.mode_names:
        r = agg.loc[mode]
        assert body[mode][:2] == [f"{r.rms_htle_m:.2f}", f"{r.rms_htle_lo_m:.2f}–{r.rms_htle_hi_m:.2f}"]
    # the cells are apart: padded and bordered (the issue saw "non_surveyed6.05")
    style = page.evaluate("""() => { const td = document.querySelector('.gmti-table table td + td');
        const s = getComputedStyle(td); return [s.paddingLeft, s.borderLeftWidth]; }""")
    assert style[0] != "0px" and style[1] != "0px"


def test_page_htle_plot_has_the_dashed_bounds_and_one_band_entry(dash, page):
    res = settle(dash)
    plot = dash.results.htle_plot
    series = page.evaluate("(id) => window.__viserTestpoints.uplots[id].chart.series.map(s => [s.label, s.dash])",
                           br.uuid_of(plot))
    labels = [s[0] for s in series]
    data = br.plot_data(page, plot)
    lo, hi = res.window()
    m = (res.times_s >= lo) & (res.times_s <= hi)
    for mode in res.mode_names:
        i = labels.index(f"{mode} bound")
        assert series[i][1] == list(BOUND_DASH)
        want = res.pcrlb_curve(mode)[m]
        assert len(data[i]) == want.size
        assert abs(sum(v for v in data[i] if v is not None) - float(np.nansum(want))) < 1e-6 * np.nansum(want)
    shown = page.evaluate("""(id) => { const u = window.__viserTestpoints.uplots[id].chart;
        return Array.from(u.root.querySelectorAll('.u-legend .u-series'))
            .filter(e => getComputedStyle(e).display !== 'none').map(e => e.innerText.trim()); }""",
                          br.uuid_of(plot))
    assert sum("of runs" in s for s in shown) == 1  # the band: one legend entry
    assert all(re.search(r"--", s) is None for s in shown)  # no live values ("--") in the legend


def test_page_nees_plot_holds_data(dash, page):
    res = settle(dash)
    c = dash.consistency
    data = br.plot_data(page, c.nees_plot)
    labels = br.plot_labels(page, c.nees_plot)
    lo, hi = res.window()
    m = (res.times_s >= lo) & (res.times_s <= hi)
    assert len(data[0]) == m.sum()
    tf = res.track_nees_frame()
    mode = c.mode.value
    tf = tf[(tf["mode"] == mode) & (tf["targets"] == "movers") & (tf["state"] == "s, s_dot")]
    want = tf["nees_mean"].to_numpy()[m]
    got = data[labels.index("track NEES (movers, s, s_dot)")]
    assert sum(v is not None for v in got) == np.isfinite(want).sum() > 100
    assert abs(sum(v for v in got if v is not None) - float(np.nansum(want))) < 1e-6 * np.nansum(want)
    for sensor in res.sensor_names:
        assert sum(v is not None for v in data[labels.index(f"bias NEES, {sensor}")]) > 100


def test_the_consistency_folder_states_the_track_nees_figures(dash):
    """The figures under the NEES plot are core's (api.track_nees_figures) for the mode shown,
    with the note on the speed changes."""
    res = settle(dash)
    c = dash.consistency
    c.mode.value = "no_bias"
    text = c.figures.content
    for state, f in api.track_nees_figures(res)["no_bias"].items():
        assert (f"{state}: median {f['median_over_dof']:.2f} x its dof, in band at {f['in_band']:.0%} of the dwells, "
                f"above the 99.9 % bound at {f['above_999']:.0%}") in text.replace("\\_", "_")
    assert "changes speed" in text
