"""The Sweeps folder without a browser: a sweep table read from a results directory or an
upload, refused in one line when it is not one; the plot's data are the table's rows; loading a
point's settings puts them in the controls."""
from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

viser = pytest.importorskip("viser")

from app.dashboard import Dashboard
from app.panels.sweep import MAX_SWEEP_UPLOAD_BYTES, UPLOADED, SweepTable, plot_data, plot_rows
from core import api

MODES = ("bias_comp", "surveyed")
SIGMAS = (0.5, 2.0, 8.0)
USED = (3, 5)


def sweep_frame() -> pd.DataFrame:
    """A table laid out as core.commands.sweep writes it (axis columns, then the summary's), with made-up
    figures that differ in every row, so a row shown in the wrong place is seen."""
    rows = []
    for i, (s, u, mode, target) in enumerate(
            (s, u, m, t) for s in SIGMAS for u in USED for m in MODES for t in ("all_movers", "target-3")):
        y = 10.0 + i
        rows.append({"fiducials.survey_sigma_m": s, "fiducials.static_movers_used": u, "mode": mode,
                     "target": target, "rms_htle_m": y, "rms_htle_lo_m": y - 0.5, "rms_htle_hi_m": y + 0.25,
                     "pcrlb_m": 1.0, "runs": 4})
    return pd.DataFrame(rows)


def parquet_bytes(frame: pd.DataFrame) -> bytes:
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    return buf.getvalue()


@pytest.fixture(scope="module")
def dash(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    for name in ("survey", "nested/used"):
        (root / name).mkdir(parents=True)
        sweep_frame().to_parquet(root / name / "sweep.parquet", index=False)
    (root / "bad").mkdir()
    sweep_frame().drop(columns="rms_htle_hi_m").to_parquet(root / "bad" / "sweep.parquet", index=False)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = Dashboard(server, runs=2, seed=1)
    assert d.worker.wait_idle(180)
    d.root = root
    yield d
    d.close()
    server.stop()


def test_the_results_directory_lists_its_sweep_tables_and_refuses_a_bad_one(dash):
    p = dash.sweeps
    assert p.set_results_dir(dash.root) == ["bad", "nested/used", "survey"]
    assert p.file.options[1:] == ("bad", "nested/used", "survey")
    assert not p.load_named("bad")
    assert dash.status.error.startswith("Sweep refused: bad: not a sweep table: missing column(s) rms_htle_hi_m")
    assert p.load_named("survey") and dash.status.error is None
    assert p.shown().axes == ("fiducials.survey_sigma_m", "fiducials.static_movers_used")
    assert p.shown().modes == MODES and p.x_axis.value == "fiducials.survey_sigma_m"


def test_the_plot_is_the_tables_rows_with_the_other_axis_fixed(dash):
    p = dash.sweeps
    p.set_results_dir(dash.root)
    assert p.load_named("survey")
    table = sweep_frame()
    for used_label, used in (("3", 3), ("5", 5)):
        p.fixed[0].value = used_label
        assert p.fixed[0].label == "fiducials.static_movers_used" and p.fixed[0].visible
        data = [np.asarray(d) for d in p.plot.data]
        np.testing.assert_array_equal(data[0], SIGMAS)
        for k, mode in enumerate(MODES):
            want = table[(table["mode"] == mode) & (table["target"] == "all_movers")
                         & (table["fiducials.static_movers_used"] == used)].sort_values("fiducials.survey_sigma_m")
            y, hi, lo = data[1 + 3 * k: 4 + 3 * k]
            np.testing.assert_array_equal(y, want["rms_htle_m"])
            np.testing.assert_array_equal(hi, want["rms_htle_hi_m"])
            np.testing.assert_array_equal(lo, want["rms_htle_lo_m"])
            assert p.plot.series[1 + 3 * k]["label"] == mode
            assert p.plot.bands[k]["series"] == (2 + 3 * k, 3 + 3 * k)  # the interval's two edges
    # another target, another x axis: still the table's rows
    p.target.value = "target-3"
    p.x_axis.value = "fiducials.static_movers_used"
    p.fixed[0].value = "8"
    data = [np.asarray(d) for d in p.plot.data]
    np.testing.assert_array_equal(data[0], USED)
    want = table[(table["mode"] == "surveyed") & (table["target"] == "target-3")
                 & (table["fiducials.survey_sigma_m"] == 8.0)]
    np.testing.assert_array_equal(data[4], want.sort_values("fiducials.static_movers_used")["rms_htle_m"])
    # a point's settings in the table's axis order
    assert p.point.options == ("fiducials.survey_sigma_m=8, fiducials.static_movers_used=3",
                               "fiducials.survey_sigma_m=8, fiducials.static_movers_used=5")


def test_plot_data_of_a_text_axis_uses_positions_and_leaves_gaps_for_missing_rows():
    frame = sweep_frame()
    frame["fiducials.survey_sigma_m"] = frame["fiducials.survey_sigma_m"].map({0.5: "a.toml", 2.0: "b.toml",
                                                                              8.0: "c.toml"})
    frame = frame.rename(columns={"fiducials.survey_sigma_m": "scenario"})
    frame = frame[~((frame["scenario"] == "b.toml") & (frame["mode"] == "surveyed"))]
    sw = SweepTable.of("t", frame)
    xs, series, data, bands, ymax = plot_data(sw, "scenario", {"fiducials.static_movers_used": 3}, "all_movers")
    np.testing.assert_array_equal(xs, [0, 1, 2])
    assert series[0]["label"] == "scenario (position)"
    rows = plot_rows(sw, "scenario", {"fiducials.static_movers_used": 3}, "all_movers")
    surveyed = data[4]
    assert np.isnan(surveyed[1]) and list(surveyed[[0, 2]]) == list(rows[rows["mode"] == "surveyed"]["rms_htle_m"])
    assert ymax == pytest.approx(np.nanmax(np.concatenate(data[1:])) * 1.08)


def test_an_upload_is_read_or_refused_in_one_line(dash):
    p = dash.sweeps
    assert p.load_uploaded("mine.parquet", parquet_bytes(sweep_frame()))
    assert p.file.value == UPLOADED + "mine.parquet" and p.shown().name == UPLOADED + "mine.parquet"
    for name, content, needle in [
        ("x.parquet", b"PAR1 not really", "Sweep refused: x.parquet: not a readable parquet file"),
        ("y.parquet", parquet_bytes(sweep_frame().drop(columns="runs")), "missing column(s) runs"),
        ("<b>z</b>\n.parquet", b"\0" * (MAX_SWEEP_UPLOAD_BYTES + 1), "is over the 16.0 MiB limit of a sweep table"),
    ]:
        assert not p.load_uploaded(name, content)
        assert needle in dash.status.error and "\n" not in dash.status.error
    assert "<b>z</b> .parquet" in dash.status.error  # one line; app.text escapes it in the error box
    assert "&lt;b>" in dash.status.error_box.content
    assert p.shown().name == UPLOADED + "mine.parquet"  # a refused upload changes nothing


def test_loading_a_point_sets_the_controls(dash):
    p = dash.sweeps
    assert p.load_uploaded("mine.parquet", parquet_bytes(sweep_frame()))
    p.x_axis.value = "fiducials.survey_sigma_m"
    p.fixed[0].value = "3"
    p.point.value = "fiducials.survey_sigma_m=8, fiducials.static_movers_used=3"
    assert p.point_settings() == {"fiducials.survey_sigma_m": 8.0, "fiducials.static_movers_used": 3}
    assert p.load_point()
    assert dash.controls.sliders["fiducials.survey_sigma_m"].value == 8.0
    assert dash.controls.static_used.value == 3
    assert dash.base.fiducials.survey_sigma_m == 8.0 and dash.base.fiducials.static_movers_used == 3
    assert dash.current_scenario() == api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO),
                                                         **p.point_settings())
    assert dash.worker.wait_idle(180)
    # a point the scenario cannot take: refused in one line, nothing changed
    bad = sweep_frame()
    bad = bad[bad["fiducials.static_movers_used"] == 3].assign(**{"fiducials.static_movers_used": 9})  # 5 exist
    assert p.load_uploaded("bad_point.parquet", parquet_bytes(bad))
    assert not p.load_point()
    assert dash.status.error.startswith("Sweep point not loaded:") and "static_movers_used" in dash.status.error
    assert dash.controls.static_used.value == 3
