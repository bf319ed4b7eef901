"""``gmti-bias sweep``: the sweep file's refusals, the grid, a small sweep on a local Dask
cluster against ``api.run`` at the same settings and seed, and resuming."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from core import api
from core.cli import main
from core.errors import ScenarioError
from core.sweep import Axis, grid, latin_hypercube, load_sweep, run_sweep

PAPER = api.SCENARIO_DIR / "paper_eds1.toml"

SWEEP = f"""
scenario = "{PAPER}"
modes = ["bias_comp", "surveyed"]
runs = 2
seed = 5
[[axes]]
key = "bias.range_sigma_m"
values = [3.0, 9.0]
"""


def _write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace("runs = 2", "runz = 2"), "runz: unknown key (did you mean 'runs'?)"),
    (lambda t: t.replace('key = "bias.range_sigma_m"', 'key = "bias.range_sigma"'),
     "bias.range_sigma: unknown key (did you mean 'range_sigma_m'?)"),
    (lambda t: t.replace("values = [3.0, 9.0]", "values = [3.0, -1.0]"), "bias.range_sigma_m = -1"),
    (lambda t: t.replace("values = [3.0, 9.0]", "linspace = [0.0, 9.0, 5001]"),
     "linspace[2]: 5001: must be an integer in [1, 5000]"),
    (lambda t: t.replace("values = [3.0, 9.0]", "linspace = [0.0, 9.0, 80]")
     + '[[axes]]\nkey = "noise.range_sigma_m"\nlinspace = [1.0, 9.0, 80]\n', "6400 points (80 x 80)"),
    (lambda t: t.replace("runs = 2", "runs = 0"), "runs: 0: must be an integer in [1, 10000]"),
    (lambda t: t.replace('"surveyed"', '"survey"'), "modes:"),
    (lambda t: t.replace("values = [3.0, 9.0]", "vals = [3.0]"), "did you mean 'values'?"),
    (lambda t: "samples = 4\n" + t, "with samples, every axis needs range = [lo, hi]"),
    (lambda t: "samples = 4\n" + t.replace("values = [3.0, 9.0]", "range = [9.0, 3.0]"), "lo <= hi"),
])
def test_bad_sweep_files_are_refused_in_one_line(tmp_path, edit, needle, capsys):
    path = _write(tmp_path, edit(SWEEP))
    with pytest.raises(ScenarioError) as exc:
        load_sweep(path)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()  # refused before anything ran or was written


def test_latin_hypercube_puts_one_point_in_every_stratum_of_every_axis(tmp_path):
    """McKay, Beckman and Conover's construction: n points, each axis's range cut into n equal
    strata, exactly one point in each; reproducible from the seed."""
    pts = latin_hypercube([(0.0, 10.0), (2.0, 4.0)], 25, seed=3)
    assert pts.shape == (25, 2)
    for j, (lo, hi) in enumerate([(0.0, 10.0), (2.0, 4.0)]):
        strata = np.floor((pts[:, j] - lo) / (hi - lo) * 25).astype(int)
        assert sorted(strata.tolist()) == list(range(25))
    assert np.array_equal(pts, latin_hypercube([(0.0, 10.0), (2.0, 4.0)], 25, seed=3))
    assert not np.array_equal(pts, latin_hypercube([(0.0, 10.0), (2.0, 4.0)], 25, seed=4))
    text = "samples = 6\n" + SWEEP.replace("values = [3.0, 9.0]", "range = [3.0, 9.0]") + \
        '[[axes]]\nkey = "fiducials.survey_sigma_m"\nrange = [0.5, 5.0]\n'
    sweep = load_sweep(_write(tmp_path, text))
    pts = sweep.points()
    assert len(pts) == 6 and all(3.0 <= p["bias.range_sigma_m"] <= 9.0 and 0.5 <= p["fiducials.survey_sigma_m"] <= 5.0
                                 for p in pts)


def test_the_grid_is_every_combination_first_axis_slowest(tmp_path):
    axes = (Axis("a", (1, 2)), Axis("b", ("x", "y", "z")))
    assert grid(axes) == [{"a": a, "b": b} for a in (1, 2) for b in ("x", "y", "z")]
    text = SWEEP.replace("values = [3.0, 9.0]", "linspace = [0.0, 10.0, 3]") + \
        '[[axes]]\nkey = "terrain.hills"\nlinspace = [2, 4, 2]\n'
    sweep = load_sweep(_write(tmp_path, text))
    assert sweep.axes[0].values == (0.0, 5.0, 10.0) and sweep.axes[1].values == (2, 4)  # ints for an int key
    assert len(sweep.points()) == 6


def test_a_sweep_on_a_local_cluster_equals_api_run_and_resumes(tmp_path, capsys):
    path = _write(tmp_path, SWEEP)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2"]) == 0
    assert "2 points: 2 computed" in capsys.readouterr().out
    table = pd.read_csv(out / "sweep.csv")
    assert (out / "sweep.png").exists()
    if (out / "sweep.parquet").exists():
        pd.testing.assert_frame_equal(pd.read_parquet(out / "sweep.parquet"), table, check_dtype=False)
    assert list(table.columns[:3]) == ["bias.range_sigma_m", "mode", "target"]
    base = api.load_scenario(PAPER)
    for value in (3.0, 9.0):
        res = api.run(api.with_overrides(base, **{"bias.range_sigma_m": value}), ["bias_comp", "surveyed"],
                      runs=2, seed=5)
        want = res.summary()
        got = table[table["bias.range_sigma_m"] == value].drop(columns="bias.range_sigma_m").reset_index(drop=True)
        assert "all_movers" in set(got["target"]) and len(got) == len(want)
        for col in ("rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m", "pcrlb_m", "runs", "bias_nees_in_band"):
            np.testing.assert_allclose(got[col].to_numpy(float), want[col].to_numpy(float), rtol=1e-12)
        assert list(got["mode"]) == list(want["mode"]) and list(got["target"]) == list(want["target"])

    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "points").iterdir()}
    assert len(mtimes) == 2
    # a third point: the resumed sweep computes only it
    path.write_text(SWEEP.replace("values = [3.0, 9.0]", "values = [3.0, 9.0, 12.0]"))
    sweep = load_sweep(path)
    lines = []
    res = run_sweep(sweep, out, workers=1, log=lines.append)
    assert (res.computed, res.skipped, res.failed) == (1, 2, [])
    progress = [line for line in lines if line.startswith("[")]
    assert len(progress) == 1 and progress[0].startswith("[3/3] bias.range_sigma_m=12.0 (")
    assert progress[0].endswith(" s left)")  # elapsed and the time left at the pace so far
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").iterdir() if p.name in mtimes} == mtimes
    # and a second identical call computes nothing (no cluster is even started)
    again = run_sweep(sweep, out, log=lines.append)
    assert (again.computed, again.skipped, again.workers) == (0, 3, 0)
    assert len(pd.read_csv(out / "sweep.csv")) == 3 * len(table) // 2


def test_a_failed_point_is_its_one_line_error_not_an_exception():
    out = __import__("core.sweep", fromlist=["run_point"]).run_point(api.load_scenario(PAPER), ["bias_comp"], 0, 1)
    assert set(out) == {"error"} and out["error"].startswith("ValueError: runs = 0") and "\n" not in out["error"]
