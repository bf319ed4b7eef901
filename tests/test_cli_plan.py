"""``gmti-bias plan`` (core/commands/plan.py): its four files, what they hold, and the one-line
refusals of bad flags before anything is computed."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from core import api
from core.commands import cli


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_plan_writes_the_map_the_chosen_cells_and_a_planned_scenario_that_loads_back(tmp_path, capsys):
    out = tmp_path / "plan"
    assert cli.main(["plan", "--cells", "8", "--add", "2", "--mode", "tracks", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["chosen.csv", "plan.csv", "plan.png", "planned.toml"]
    cells = _rows(out / "plan.csv")
    assert list(cells[0]) == ["east_km", "north_km", "rms_htle_m", "weakest_bias_sigma"] and len(cells) == 64
    rms = np.array([float(r["rms_htle_m"]) for r in cells])
    chosen = _rows(out / "chosen.csv")
    assert [r["order"] for r in chosen] == ["0", "1", "2"] and "monte_carlo_rms_htle_m" not in chosen[0]
    best = cells[int(np.argmin(rms))]  # the first reflector goes to the map's best cell
    assert (float(chosen[1]["east_km"]), float(chosen[1]["north_km"])) == (float(best["east_km"]),
                                                                          float(best["north_km"]))
    assert float(chosen[1]["predicted_rms_htle_m"]) == pytest.approx(rms.min(), rel=1e-5)
    # the same numbers as the library's map
    m = api.reflector_map(api.load_scenario(api.DEFAULT_SCENARIO), "tracks", cells=8)
    np.testing.assert_allclose(rms.reshape(8, 8), m.rms_htle_m, rtol=1e-5)
    planned = api.load_scenario(out / "planned.toml")
    assert planned.fiducials.static_movers_used == 2 and planned.static_movers[0].name == "reflector-1"
    assert planned.static_movers[1].east_m == pytest.approx(1000 * float(chosen[2]["east_km"]))
    text = capsys.readouterr().out
    assert "Lower bound (posterior CRLB" in text and "#2 at" in text


def test_plan_with_runs_adds_the_monte_carlo_columns(tmp_path):
    out = tmp_path / "mc"
    assert cli.main(["plan", "--cells", "4", "--add", "1", "--runs", "2", "--out", str(out)]) == 0
    chosen = _rows(out / "chosen.csv")
    assert chosen[1]["monte_carlo_mode"] == "surveyed@coupled" and chosen[1]["runs"] == "2"
    lo, mc, hi = (float(chosen[1][k]) for k in ("monte_carlo_lo_m", "monte_carlo_rms_htle_m", "monte_carlo_hi_m"))
    assert 0 < lo <= mc <= hi + 1e-9


@pytest.mark.parametrize("argv, needle", [
    (["--mode", "no_bias"], "mode = 'no_bias': the reflector map cannot answer it"),
    (["--mode", "bogus"], "mode 'bogus': unknown"),
    (["--target", "static-2"], "target = 'static-2': not a moving target of the scenario; allowed: target-1"),
    (["--add", "21"], "argument --add: 21: must be an integer in [0, 20] (reflectors to place)"),
    (["--cells", "500"], "argument --cells: 500: must be an integer in [2, 200] (cells per axis): 500x500 = 250000 "
                         "cells would need about"),
    (["--cells", "x"], "argument --cells: 'x': must be an integer in [2, 200]"),
    (["--runs", "-1"], "argument --runs: -1: must be an integer in [0, 10000]"),
])
def test_bad_flags_give_one_line_and_status_2_and_write_nothing(argv, needle, tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["plan", "--cells", "2", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err
    assert not out.exists()


def test_plan_with_add_0_writes_the_map_and_the_scenario_as_it_is(tmp_path):
    out = tmp_path / "map"
    assert cli.main(["plan", "--cells", "3", "--add", "0", "--out", str(out)]) == 0
    assert [r["order"] for r in _rows(out / "chosen.csv")] == ["0"]
    assert api.load_scenario(out / "planned.toml") == api.load_scenario(api.DEFAULT_SCENARIO)
