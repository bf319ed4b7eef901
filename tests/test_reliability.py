"""Issue 9: hostile or extreme input gets one line naming the key and what would fit, before
anything large is allocated; the command line never shows a traceback.

Each case below is one the issue reports (or its neighbour); the expected numbers come from
the formulas in core/budget.py, stated beside each check.
"""
import re
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from core import api, budget
from core.commands import cli
from core.scenario import MAX_NESTING_DEPTH, MAX_SCENARIO_BYTES, ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "scenarios" / "paper_eds1.toml").read_text()


def _set(text: str, key: str, value: str, nth: int = 0) -> str:
    """The file with the nth line ``key = ...`` set to ``value``."""
    lines = text.splitlines()
    hits = [i for i, ln in enumerate(lines) if re.match(rf"^{re.escape(key)}\s*=", ln)]
    lines[hits[nth]] = f"{key} = {value}"
    return "\n".join(lines) + "\n"


def _refused(text: str, *needles: str) -> str:
    """Load ``text``; it must be refused within a second with one line holding every needle."""
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text, "case.toml")
    elapsed = time.perf_counter() - t0
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 700, msg
    assert msg.startswith("case.toml"), msg
    for n in needles:
        assert n in msg, (n, msg)
    assert elapsed < 2.0, f"refusal took {elapsed:.2f} s"
    return msg


# ---------------------------------------------------------------- the budget, key by key


def test_fine_terrain_posts_are_refused_with_the_spacing_that_fits():
    # issue: post_spacing_arcsec = 0.01 tried 31 GiB. 18 km at 0.01" is ~5.8e4 x 7.2e4 posts.
    msg = _refused(_set(PAPER, "post_spacing_arcsec", "0.01"), "terrain.post_spacing_arcsec = 0.01",
                   "posts", "post_spacing_arcsec >=")
    fit = float(re.search(r"post_spacing_arcsec >= ([0-9.e+-]+)", msg).group(1))
    # the suggested spacing must itself be accepted
    loads_scenario(_set(PAPER, "post_spacing_arcsec", f"{fit:.4g}"), "ok.toml")


def test_the_pole_is_refused_by_latitude():
    # issue: latitude 90 gave "array is too big" (longitude posts converge: cos(90 deg) = 0)
    _refused(_set(PAPER, "center_lat_deg", "90.0"), "region.center_lat_deg = 90.0", "89")
    loads_scenario(_set(PAPER, "center_lat_deg", "88.5"), "ok.toml")  # 9 km half-side stays below 89 deg


def test_dwells_are_counted_from_the_revisit():
    # issue: revisit_s = 0.01 was still computing at 60 s. Two sensors, 1300 s: 2 x 130001 dwells.
    text = PAPER.replace("revisit_s = 3.0", "revisit_s = 0.01")
    msg = _refused(text, "revisit_s = 0.01", "dwells", f"at most {budget.MAX_DWELLS}")
    assert "2.6e+05 dwells" in msg


def test_false_alarms_are_budgeted_for_every_association():
    # issue: 1 per km^2 over a 1000 km square tried 12.5 GiB; 1e6 false reports per dwell.
    text = _set(_set(_set(PAPER, "false_alarm_density_per_km2", "1.0"), "extent_km", "1000.0"),
                "post_spacing_arcsec", "60.0")
    _refused(text, "detection.false_alarm_density_per_km2 = 1.0", "false reports per dwell")


def test_many_static_movers_are_refused_before_the_world_is_built():
    """The counts are refused by the loader, before it parses the entries (``with_overrides``
    goes through it: ``budget.check_counts``), and by ``prepare`` for a scenario built otherwise
    (``dataclasses.replace``), from the counts, before any (K x T) array is built."""
    import dataclasses

    scn = api.load_scenario(ROOT / "scenarios" / "paper_eds1.toml")
    n = budget.MAX_TARGETS + 1
    message = rf"static_movers = '{n} entries': at most {budget.MAX_TARGETS}"
    movers = [{"name": f"s{i}", "east_km": 0.0, "north_km": 0.0} for i in range(n)]
    with pytest.raises(ScenarioError, match=message):
        api.with_overrides(scn, static_movers=movers)
    one = scn.static_movers[0]
    big = dataclasses.replace(scn, static_movers=tuple(dataclasses.replace(one, name=f"s{i}") for i in range(n)))
    tracemalloc.start()
    with pytest.raises(ScenarioError, match=rf"static_movers = '{n} entries': at most {budget.MAX_TARGETS}"):
        api.prepare(big)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50 * 2**20  # refused from the counts, not after building (K x T) arrays


def test_long_names_and_keys_are_refused_by_length():
    # issue: a 1 MB sensor name failed after the whole computation (24 GiB of <U1000000)
    text = PAPER.replace('name = "sensor-1"', 'name = "' + "x" * 1_000_000 + '"', 1)
    _refused(text, "sensors[0].name", "1000000 characters: must be at most 200 characters")
    _refused(PAPER + "\n[" + "k" * 5000 + "]\n", "unknown key of 5000 characters")


def test_deep_nesting_big_integers_and_size_are_one_line():
    # issue: 500 nested inline tables gave a RecursionError with a 3000-line traceback
    _refused(PAPER + "\nfoo = " + "{a = " * 500 + "1" + "}" * 500 + "\n", "nested too deeply")
    _refused(PAPER + "\nfoo = " + "[" * 20 + "1" + "]" * 20 + "\n", f"nested deeper than {MAX_NESTING_DEPTH}")
    # issue: "Exceeds the limit (4300 digits)" named no line
    _refused(_set(PAPER, "seed", "9" * 5000), "line 30", "more than 4000 digits")
    # 400-digit integers parse, but are beyond the float range: named by key
    _refused(_set(PAPER, "range_sigma_m", "9" * 400), "noise.range_sigma_m", "beyond the float range")
    _refused(PAPER + "#" * MAX_SCENARIO_BYTES, f"at most {MAX_SCENARIO_BYTES} bytes")
    _refused(b"\xff\xfe" + PAPER.encode(), "not UTF-8")


def test_relief_without_hills_names_the_key():
    # issue: "n_hills must be >= 1 for a non-zero relief_m" named no key
    _refused(_set(PAPER, "hills", "0"), "terrain.hills = 0", "terrain.relief_m")


@pytest.mark.parametrize("content, needle", [(b"\x00garbage" * 100, "not a readable elevation file"),
                                             (b"", "not a readable elevation file"), (None, "not found")])
def test_bad_terrain_files_name_terrain_path(tmp_path, content, needle):
    # issue: a garbage GeoTIFF or an empty .dt1 gave an uncaught RasterioIOError
    pytest.importorskip("rasterio")
    f = tmp_path / "dem.dt1"
    if content is not None:
        f.write_bytes(content)
    text = _set(_set(PAPER, "source", '"file"'), "path", f'"{f}"')
    scn = loads_scenario(text, "case.toml")  # the file is read when the world is built
    with pytest.raises(ScenarioError) as info:
        api.prepare(scn)
    msg = str(info.value)
    assert "\n" not in msg and "terrain.path" in msg and str(f) in msg and needle in msg


def test_the_memory_estimate_covers_what_a_run_allocates():
    """budget.run_bytes against the peak of numpy's allocations (tracemalloc traces them) in a
    run of the paper scenario with its tables: the estimate must not be below the peak, nor
    far above it (a factor of 3 would refuse runs that fit)."""
    scn = api.load_scenario(ROOT / "scenarios" / "paper_eds1.toml")
    runs = 40
    est = budget.run_bytes(budget.check_scenario(scn), len(api.PAPER_MODES), runs)
    api.run(scn, runs=1)  # compile / cache outside the measurement
    tracemalloc.start()
    res = api.run(scn, runs=runs)
    res.summary()
    res.measurements_frame()
    res.tracks_frame()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak <= est <= 3 * peak, (peak / 2**20, est / 2**20)


def test_runs_refused_with_what_fits():
    scn = api.load_scenario(ROOT / "scenarios" / "paper_eds1.toml")
    with pytest.raises(ValueError, match=r"runs = 10000: needs about .* GiB .* at most (\d+) runs fit") as info:
        api.run(scn, api.PAPER_MODES, runs=10000)
    fit = int(re.search(r"at most (\d+) runs", str(info.value)).group(1))
    assert budget.run_bytes(budget.check_scenario(scn), 5, fit) <= budget.MAX_BYTES
    assert budget.run_bytes(budget.check_scenario(scn), 5, fit + 1) > budget.MAX_BYTES \
        or budget.run_seconds(scn, budget.check_scenario(scn), 5, fit + 1) > budget.MAX_RUN_S


def test_time_budget_refuses_hours_of_tracker_work(monkeypatch):
    """The dense grid (105 targets) with the MHT: about 26 s a run by budget.run_seconds (the
    README measured 50 s for 2 runs), so about 140 runs fit the hour. Memory would bind first
    (about 74 runs fit 8 GiB); with the memory budget lifted the time refuses."""
    monkeypatch.setattr(budget, "MAX_BYTES", 2**50)
    scn = api.load_scenario(ROOT / "scenarios" / "dense_grid.toml")
    mht = api.with_overrides(scn, **{"tracker.association": "mht"})
    cost = budget.check_scenario(mht)
    fit = budget.max_runs(mht, cost, 5)
    assert 100 < fit < 200
    assert budget.run_seconds(mht, cost, 5, fit) <= budget.MAX_RUN_S < budget.run_seconds(mht, cost, 5, fit + 1)
    with pytest.raises(ValueError, match=rf"runs = {fit + 1}: would take about .* min .* at most {fit} runs fit"):
        api.run(mht, runs=fit + 1)


# ---------------------------------------------------------------- the command line


@pytest.mark.parametrize("out, needle", [
    ("", "--out '': give a folder"),
    ("/dev/null", "exists and is not a folder"),
    ("FILE", "exists and is not a folder"),
    ("FILE/sub", "is not a folder, so it cannot be created"),
    ("/proc/gmti-bias-test", "cannot write there"),
])
def test_out_is_checked_before_computing(out, needle, tmp_path, capsys, monkeypatch):
    (tmp_path / "FILE").write_text("x")
    monkeypatch.chdir(tmp_path)
    called = []
    monkeypatch.setattr(api, "run", lambda *a, **k: called.append(1))
    assert cli.main(["run", "--runs", "1", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gmti-bias: error:") and needle in err, err
    assert not called  # refused before any computation
    assert not list(tmp_path.glob("*.csv"))


@pytest.mark.parametrize("exc, needle", [
    (MemoryError("Unable to allocate 249. GiB"), "out of memory"),
    (RecursionError("maximum recursion depth exceeded"), "nested too deeply"),
    (PermissionError(13, "Permission denied", "/x/summary.csv"), "cannot read or write /x/summary.csv"),
    (KeyError("boom"), "KeyError"),
])
def test_every_other_failure_is_one_line(exc, needle, tmp_path, capsys, monkeypatch):
    def fail(*a, **k):
        raise exc
    monkeypatch.setattr(api, "run", fail)
    assert cli.main(["run", "--runs", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err, err
    assert "paper_eds1.toml" in err  # names the scenario


def test_reproduce_works_on_a_scenario_without_target_3(tmp_path):
    """issue: reproduce on dense_grid failed with "tuple.index(x): x not in tuple". The paper
    file with its movers renamed: the table is about the first mover and all movers."""
    f = tmp_path / "renamed.toml"
    f.write_text(PAPER.replace('"target-', '"car-'))
    r = subprocess.run([sys.executable, "-m", "core", "reproduce", "--scenario", str(f), "--runs", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "car-1: surveyed < non_surveyed < bias_comp" in r.stdout
    assert "all_movers: surveyed < non_surveyed < bias_comp" in r.stdout


def test_budget_counts_match_the_built_world():
    """The counts the budget makes without building anything against the world's arrays."""
    scn = api.load_scenario(ROOT / "scenarios" / "paper_eds1.toml")
    cost = budget.scenario_cost(scn)
    w = api.prepare(scn)
    assert cost.terrain_posts == w.frame.terrain.heights_m.size
    assert cost.targets == w.n_targets
    assert cost.dwells >= w.dwell_t_s.size  # an upper bound: dwells in turns are dropped later
    # the platforms' schedule with no dwell dropped for a turn
    from core.geometry.platforms import dwell_schedule
    t0, t1 = scn.time.track_start_s, scn.time.end_s
    assert cost.dwells == sum(dwell_schedule(s.first_dwell_s, s.revisit_s, t0, t1, lambda t: t < -1e300).size
                              for s in scn.sensors)
    from core.geometry.roads import tabulate_roads
    table = tabulate_roads(w.paths, w.frame)
    assert abs(cost.road_samples - table.en.shape[0]) <= 2 * len(w.paths)
    assert np.isfinite(cost.world_bytes)
