"""``gmti-bias sweep``: the sweep file's refusals, the grid, a small sweep on a local Dask
cluster against ``api.run`` at the same settings and seed, and resuming."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from core import api
from core.commands.cli import main
from core.commands.sweep import (
    MAX_TABLE_BYTES,
    Axis,
    axis_columns,
    grid,
    latin_hypercube,
    load_sweep,
    median_track_rows,
    point_id,
    read_sweep_table,
    run_sweep,
)
from core.errors import ScenarioError

PAPER = api.SCENARIO_DIR / "paper_eds1.toml"

ACROSS_PROCESSES_RTOL = 1e-9
"""A sweep point computed on a worker against the same run in this process. Dask runs its
workers with OPENBLAS_NUM_THREADS=1, and OpenBLAS on one thread rounds some of the filters'
NumPy linear algebra differently (measured 2026-12-23, README *Sweep files*: the summary's RMS
HTLE up to 9e-12 relative apart); a real difference of settings or seeds shows at 1e-3 and
more."""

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
    (lambda t: t.replace("seed = 5", "seed = 5\nruns_per_task = 0"),
     "runs_per_task: 0: must be an integer in [1, 10000]"),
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


def test_local_workers_share_the_cores_for_numbas_threads():
    """The local cluster's n workers each get cores // n of numba's threads (at least one), so
    the tracker's parallel kernels (``core.tracking.parallel``) do not run n x cores threads;
    and the settings Dask gives its workers (OPENBLAS_NUM_THREADS=1 ...) do not stay in this
    process's environment, for the processes it starts later to inherit."""
    import os

    from core.commands import sweep as sweep_module

    environ = dict(os.environ)
    client = sweep_module._client(None, 2)
    try:
        assert dict(os.environ) == environ
        got = client.run(lambda: (os.environ.get("NUMBA_NUM_THREADS"), __import__("numba").get_num_threads(),
                                  os.environ.get("OPENBLAS_NUM_THREADS")))
    finally:
        sweep_module._close(client)
    want = max(1, (os.cpu_count() or 1) // 2)
    assert len(got) == 2 and all(v == (str(want), want, "1") for v in got.values()), got
    assert dict(os.environ) == environ


def test_workers_of_a_main_module_that_imports_numba_run_their_share_of_threads(tmp_path):
    """The same share of numba's threads when the main module imports numba (as the gmti-bias
    console script does, through app.cli): each spawned worker imports it again before Dask's
    ``env`` reaches it, so numba read the default count, ran that many threads, and its next
    compilation failed ("Cannot set NUMBA_NUM_THREADS ... once the threads have been launched",
    in gmti-bias compile). The expected count is the one ``_client`` documents."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "main_imports_numba.py"
    script.write_text(
        "import app.cli  # noqa: F401 - the console script's import, in every spawned worker too\n"
        "def probe():\n"
        "    import numba\n"
        "    from numba import njit\n"
        "    threads = (numba.config.NUMBA_NUM_THREADS, numba.get_num_threads())\n"
        "    njit(lambda x: x + 1)(1)  # a compilation after the threads run\n"
        "    return threads\n"
        "if __name__ == '__main__':\n"
        "    from core.commands.sweep import _client, _close\n"
        "    c = _client(None, 2)\n"
        "    try:\n"
        "        print(sorted(c.run(probe).values()))\n"
        "    finally:\n"
        "        _close(c)\n")
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(script)], cwd=root, capture_output=True, text=True, timeout=240,
                       env={**os.environ, "PYTHONPATH": str(root)})
    assert r.returncode == 0, r.stderr[-2000:]
    want = max(1, (os.cpu_count() or 1) // 2)
    assert r.stdout.strip().splitlines()[-1] == str([(want, want), (want, want)]), r.stdout


@pytest.fixture(scope="module")
def sweep_points():
    """SWEEP's two points (bias.range_sigma_m 3.0 and 9.0) computed by api.run in this process at
    the sweep's modes, runs and seed: value -> Results.summary(). Both sweep tests below compare
    their tables with these (computed once for the two)."""
    base = api.load_scenario(PAPER)
    return {value: api.run(api.with_overrides(base, **{"bias.range_sigma_m": value}), ["bias_comp", "surveyed"],
                           runs=2, seed=5).summary() for value in (3.0, 9.0)}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """SWEEP through the command line (``gmti-bias sweep --workers 2``) on a local cluster, each
    point's 2 runs split into two tasks of one run and merged: (the sweep file, its out folder,
    the exit status, what it printed). Computed once for the two tests that read it (the local
    cluster's start and the four runs were each test's own before); neither writes in it: the
    resuming test resumes a copy."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("local_sweep")
    path = _write(tmp, SWEEP.replace("seed = 5", "seed = 5\nruns_per_task = 1"))
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = main(["sweep", str(path), "--out", str(tmp / "out"), "--workers", "2"])
    return path, tmp / "out", status, printed.getvalue()


def test_a_sweep_on_a_local_cluster_equals_api_run_and_resumes(tmp_path, local_sweep, sweep_points):
    # each point's 2 runs split into two tasks of one run and merged (the resumed call below, in
    # one task per point, finds the same point files: the split is not part of a point's name)
    import shutil

    path, computed, status, printed = local_sweep
    assert load_sweep(path).runs_per_task == 1
    assert status == 0
    assert "2 points: 2 computed" in printed
    out = tmp_path / "out"  # a copy (file times kept) to resume in; the fixture's folder stays as computed
    shutil.copytree(computed, out)
    path = _write(tmp_path, path.read_text())
    table = pd.read_csv(out / "sweep.csv")
    assert (out / "sweep.png").exists()
    if (out / "sweep.parquet").exists():
        pd.testing.assert_frame_equal(pd.read_parquet(out / "sweep.parquet"), table, check_dtype=False)
    assert list(table.columns[:3]) == ["bias.range_sigma_m", "mode", "target"]
    for value in (3.0, 9.0):
        want = sweep_points[value]
        got = table[table["bias.range_sigma_m"] == value].drop(columns="bias.range_sigma_m").reset_index(drop=True)
        assert "all_movers" in set(got["target"]) and len(got) == len(want)
        for col in ("rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m", "pcrlb_m", "runs", "bias_nees_in_band"):
            np.testing.assert_allclose(got[col].to_numpy(float), want[col].to_numpy(float), rtol=ACROSS_PROCESSES_RTOL)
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


def test_run_chunks_cover_every_run_once_in_near_equal_chunks():
    from core.commands.sweep_tasks import run_chunks

    assert run_chunks(400, 100) == [(0, 100), (100, 200), (200, 300), (300, 400)]
    assert run_chunks(100, 100) == [(0, 100)] and run_chunks(1, 100) == [(0, 1)]
    for runs in (1, 2, 7, 99, 101, 250, 1000):
        for per in (1, 3, 100):
            chunks = run_chunks(runs, per)
            assert chunks[0][0] == 0 and chunks[-1][1] == runs
            assert all(a[1] == b[0] for a, b in zip(chunks[:-1], chunks[1:], strict=True))
            sizes = [b - a for a, b in chunks]
            assert max(sizes) <= per and max(sizes) - min(sizes) <= 1 and len(chunks) == -(-runs // per)


def test_a_worker_keeps_a_points_draw_within_its_byte_limit(monkeypatch):
    """``point_draws`` is ``api.run``'s draw, drawn once per point and kept; the measurements of
    any of its runs are those runs of ``api.run``'s (the same arrays); over the byte limit the
    older draws go and the newest stays."""
    import dataclasses

    from core.commands import sweep_tasks
    from core.simulation import measured

    monkeypatch.setattr(sweep_tasks, "_DRAWS", type(sweep_tasks._DRAWS)())
    scn = api.load_scenario(PAPER)
    first = sweep_tasks.point_draws(scn, 3, 9)
    assert sweep_tasks.point_draws(api.load_scenario(PAPER), 3, 9) is first  # equal scenario: kept
    want = api.run(scn, ["bias_comp"], runs=3, seed=9)
    for runs in (slice(None), slice(1, 3)):
        part = measured(want.world, first, runs)
        for f in dataclasses.fields(part):
            whole = getattr(want.meas, f.name)
            assert np.array_equal(getattr(part, f.name), whole[runs] if f.name == "survey_en_m" else whole[:, runs])
    monkeypatch.setattr(sweep_tasks, "DRAWS_KEPT_BYTES", 1)
    second = sweep_tasks.point_draws(scn, 2, 9)
    kept = list(sweep_tasks._DRAWS.values())
    assert len(kept) == 1 and kept[0] is second


def _split_and_whole(scn, modes, runs, per, target="all_movers"):
    """A point's rows in one task (``run_point``) and split into chunks of at most ``per`` runs,
    merged (``sweep_tasks``), the chunks handed to the merge out of order; and the chunks (the
    merge reads them and leaves them as they were)."""
    from core.commands import sweep_tasks
    from core.commands.sweep import run_point

    whole = run_point(scn, modes, runs, 5, target)
    chunks = [sweep_tasks.run_chunk(scn, modes, runs, 5, a, b) for a, b in sweep_tasks.run_chunks(runs, per)]
    assert len(chunks) >= 2
    split = sweep_tasks.merge_point(scn, modes, runs, 5, target, *chunks[::-1])
    assert "error" not in whole, whole
    return pd.DataFrame(whole["rows"]), pd.DataFrame(split["rows"]), chunks


COUPLED_SPLIT_RTOL = 1e-10
"""The coupled lane of a split point against one task: its joint update's linear algebra rounds
by the batch of runs it is given (since the road IMM's entry rate 1.6e-9, 8c4515f: the
surveyed@coupled rows of runs split 2 / 1 / 2 are up to 5e-12 m off one task's, 2e-12 relative,
measured 2026-12-24). The decoupled lanes are equal bit for bit."""


def test_a_split_point_gives_the_numbers_of_one_task_bit_for_bit():
    """Issue 28 item 5: runs split 2 / 1 / 2 over three chunks (oracle, the paper file, a
    coupled lane among the modes, the median-track rows too) give one task's summary exactly:
    the same measurements per run (one draw, kept), the same estimates, and the means and the
    bootstrap intervals from the merged per-run values (the coupled lane to its rounding)."""
    whole, split, _ = _split_and_whole(api.load_scenario(PAPER),
                                       ["bias_comp", "surveyed", "tracks", "surveyed@coupled"], 5, 2,
                                       target="median_track")
    assert len(whole) and np.isfinite(whole["rms_htle_lo_m"]).any()  # intervals over the runs exist
    decoupled = ~whole["mode"].str.endswith("@coupled")
    pd.testing.assert_frame_equal(split[decoupled], whole[decoupled], check_exact=True)
    pd.testing.assert_frame_equal(split[~decoupled], whole[~decoupled], check_exact=False, rtol=COUPLED_SPLIT_RTOL,
                                  atol=0)


def test_a_chunk_sends_its_runs_figures_and_not_the_positions():
    """The chunks compute the summary's per-run figures (HTLE, the oracle's GOSPA; the bound in
    the chunk of run 0) so that the merge does not compute them alone: each equals the whole
    point's own figure over the chunk's runs, to the bit; the positions stay in the worker, and
    of the per-target arrays only the columns the summary reads are sent (the movers' NEES, the
    reported targets' HTLE), put back at their place in the merge with NaN in the others."""
    from core.commands import sweep_tasks
    from core.evaluation.results import Results

    scn, modes = api.load_scenario(PAPER), ["bias_comp", "surveyed"]
    whole = api.run(scn, modes, runs=3, seed=5)
    chunks = [sweep_tasks.run_chunk(scn, modes, 3, 5, a, b) for a, b in sweep_tasks.run_chunks(3, 2)]
    assert [(c["start"], c["stop"]) for c in chunks] == [(0, 2), (2, 3)]
    movers, reported = whole.world.mover_index, whole.reported_targets[0]
    assert 0 < movers.size < len(whole.world.target_names)  # the paper file: 3 movers of 8 targets
    for c in chunks:
        runs = slice(c["start"], c["stop"])
        assert "track_en" not in c["arrays"]
        assert np.array_equal(c["figures"]["htle"], whole.htle[:, :, runs][..., reported], equal_nan=True)
        for name in ("track_nees", "track_nees_position"):  # the movers' columns only
            assert np.array_equal(c["arrays"][name], getattr(whole.est, name)[:, :, runs][..., movers], equal_nan=True)
        for key, value in whole.gospa.items():
            assert np.array_equal(c["figures"]["gospa"][key], value[:, :, runs], equal_nan=True), key
    assert np.array_equal(chunks[0]["figures"]["pcrlb"].htle_m, whole.pcrlb.htle_m, equal_nan=True)
    assert "pcrlb" not in chunks[1]["figures"]
    merged = sweep_tasks.merge_runs(api.parse_modes(modes), chunks, 3)
    others = np.setdiff1d(np.arange(len(whole.world.target_names)), movers)
    for name in ("track_nees", "track_nees_position"):  # every target's shape; the others' columns NaN
        got, want = getattr(merged, name), getattr(whole.est, name)
        assert got.shape == want.shape and np.isnan(got[..., others]).all()
        assert np.array_equal(got[..., movers], want[..., movers], equal_nan=True)
    htle = sweep_tasks.merge_figures(chunks)["htle"]
    assert htle.shape == whole.htle.shape and np.isnan(htle[..., others]).all()
    cpu = sweep_tasks.merge_point(scn, modes, 3, 5, "all_movers", *chunks)["cpu_s"]  # what bench_split reads
    assert len(cpu["chunks"]) == 2 and cpu["merge"] > 0 and all(c["runs"] > 0 and c["draw"] >= 0 for c in cpu["chunks"])
    assert cpu["merge_wall"] > 0
    with pytest.raises(ValueError, match="'summary_columns' is not a figure Results computes once"):
        sweep_tasks.preset_figures(Results(scn, whole.world, whole.meas, whole.est, 3, 5), {"summary_columns": 0})


def test_the_split_bench_projects_two_cores_from_the_tasks_cpu():
    """bench_split.two_core_ratio on constructed task times: a draw of 2 s, four chunks of 4 s and
    a merge of 1.5 s take 19.5 s on one worker and 2 + 8 + 1.5 s on two (each draws once), x0.59;
    uneven chunks go longest first to the less loaded worker (5 + 2 against 4 + 3: 7 s)."""
    from core.commands.bench_split import two_core_ratio

    even = {"chunks": [{"draw": 2.0, "runs": 4.0}] + [{"draw": 0.0, "runs": 4.0}] * 3, "merge": 1.5}
    assert two_core_ratio(even) == pytest.approx(11.5 / 19.5)
    uneven = {"chunks": [{"draw": 0.0, "runs": r} for r in (2.0, 5.0, 3.0, 4.0)], "merge": 0.0}
    assert two_core_ratio(uneven) == pytest.approx(7.0 / 14.0)


def test_a_split_point_under_gnn_on_the_clutter_file_gives_one_tasks_numbers():
    """The same with the tracker (gnn, clutter): its per-run arrays, counts and fiducial log
    merged; the log (problems renumbered, sorted by dwell and problem) is the whole's."""
    from core.commands import sweep_tasks

    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                             **{"tracker.association": "gnn"})
    modes = ["bias_comp", "tracks"]
    whole, split, chunks = _split_and_whole(scn, modes, 3, 2)  # the chunks of run_chunks(3, 2), merged again below
    assert np.isfinite(whole["gospa_m"]).any()
    pd.testing.assert_frame_equal(split, whole, check_exact=True)
    one = api.run(scn, modes, runs=3, seed=5).est.tracker
    merged = sweep_tasks.merge_runs(api.parse_modes(modes), chunks, 3).tracker
    assert len(one.fiducial_log) > 100 and np.array_equal(merged.fiducial_log, one.fiducial_log)
    for name in (*sweep_tasks.TRACKER_RUNS_AXIS, *sweep_tasks.TRACKER_COUNTS):
        assert np.array_equal(getattr(merged, name), getattr(one, name), equal_nan=True), name


def test_a_failed_point_is_its_one_line_error_not_an_exception():
    from core.commands.sweep import run_point

    out = run_point(api.load_scenario(PAPER), ["bias_comp"], 0, 1)
    assert set(out) == {"error"} and out["error"].startswith("ValueError: runs = 0") and "\n" not in out["error"]


# --------------------------------------------------------------------------------------
# A scenario axis, the median-track target, reading a table back, a separate scheduler
# --------------------------------------------------------------------------------------

def _variant(tmp_path, name: str, **overrides) -> str:
    """A scenario file beside the sweep: the paper scenario with these settings."""
    scn = api.with_overrides(api.load_scenario(PAPER), **overrides)
    (tmp_path / name).write_text(api.scenario_to_toml(scn))
    return name


SCENARIO_AXIS_SWEEP = """
modes = ["bias_comp", "surveyed"]
runs = 2
seed = 3
[[axes]]
key = "scenario"
values = ["{a}", "{b}"]
[[axes]]
key = "fiducials.survey_sigma_m"
values = [0.5, 4.0]
"""


def test_a_scenario_axis_runs_each_file_with_the_other_settings(tmp_path):
    """Each point is api.run(file + the point's other settings) at the sweep's seed; the files'
    contents are in the points' hashes (an edited file is a new point)."""
    a = _variant(tmp_path, "a.toml", **{"bias.range_sigma_m": 3.0})
    b = _variant(tmp_path, "b.toml", **{"bias.range_sigma_m": 12.0})
    path = _write(tmp_path, SCENARIO_AXIS_SWEEP.format(a=a, b=b))
    sweep = load_sweep(path)
    assert sweep.axes[0].values == ("a.toml", "b.toml") and sweep.scenario.bias == sweep.scenarios["a.toml"].bias
    out = tmp_path / "out"
    res = run_sweep(sweep, out, workers=1, log=lambda line: None)
    assert (res.computed, res.failed) == (4, [])
    table = pd.read_parquet(out / "sweep.parquet")
    assert list(table.columns[:3]) == ["scenario", "fiducials.survey_sigma_m", "mode"]
    for name in (a, b):
        for sigma in (0.5, 4.0):
            scn = api.with_overrides(api.load_scenario(tmp_path / name), **{"fiducials.survey_sigma_m": sigma})
            want = api.run(scn, ["bias_comp", "surveyed"], runs=2, seed=3).summary()
            got = table[(table["scenario"] == name) & (table["fiducials.survey_sigma_m"] == sigma)]
            np.testing.assert_allclose(got["rms_htle_m"].to_numpy(float), want["rms_htle_m"].to_numpy(float),
                                       rtol=ACROSS_PROCESSES_RTOL)
    # the two files differ only in the range bias, and it shows (a difference the test can see)
    surveyed = table[(table["mode"] == "surveyed") & (table["target"] == "all_movers")]
    assert surveyed["rms_htle_m"].nunique() == 4
    ids = {s["scenario"]: point_id(sweep, s) for s in sweep.points() if s["fiducials.survey_sigma_m"] == 0.5}
    _variant(tmp_path, "b.toml", **{"bias.range_sigma_m": 13.0})
    again = load_sweep(path)
    new = {s["scenario"]: point_id(again, s) for s in again.points() if s["fiducials.survey_sigma_m"] == 0.5}
    assert new["a.toml"] == ids["a.toml"] and new["b.toml"] != ids["b.toml"]


@pytest.mark.parametrize("axis, needle", [
    ('key = "scenario"\nvalues = ["missing.toml"]', "axes[0].values[0]: "),
    ('key = "scenario"\nvalues = [3]', "axes[0].values[0]: 3: must be the path of a scenario file"),
    ('key = "scenario"\nvalues = ["a.toml", "a.toml"]', "listed twice"),
    ('key = "scenario"\nlinspace = [1, 2, 3]', "axes[0].linspace: unknown key"),
    ('key = "scenario"\nvalues = ["a.toml"]\n[[axes]]\nkey = "fiducials.static_movers_used"\nvalues = [6]',
     "axes[1] (values[0]): "),
])
def test_a_bad_scenario_axis_is_refused_in_one_line(tmp_path, axis, needle):
    _variant(tmp_path, "a.toml")
    path = _write(tmp_path, 'modes = ["surveyed"]\nruns = 2\nseed = 1\n[[axes]]\n' + axis + "\n")
    with pytest.raises(ScenarioError) as exc:
        load_sweep(path)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    if "missing" in axis:
        assert "missing.toml: no such scenario file" in str(exc.value)
    if "static_movers_used" in axis:  # checked against the axis's scenario file (5 static movers)
        assert "static_movers_used" in str(exc.value)


def test_median_track_rows_are_the_median_of_the_track_quality_table(tmp_path):
    """Oracle: Results.track_quality_frame, the per-track table the README's dense-grid medians
    come from; np.nanmedian of its rms_htle_m per mode is the point, and the percentile interval
    of medians over whole-run resamples lies around it."""
    scn = api.load_scenario(PAPER)
    res = api.run(scn, ["bias_comp", "surveyed"], runs=4, seed=2)
    rows = median_track_rows(res, seed=2)
    q = res.track_quality_frame()
    assert [r["mode"] for r in rows] == ["bias_comp", "surveyed"]
    for r in rows:
        m = q[q["mode"] == r["mode"]]
        assert r["target"] == "median_track" and r["runs"] == 4
        assert r["rms_htle_m"] == pytest.approx(float(np.nanmedian(m["rms_htle_m"])), rel=1e-12)
        assert r["lost_share"] == pytest.approx(float(m["lost"].mean()))
        lo, hi = r["rms_htle_lo_m"], r["rms_htle_hi_m"]
        assert lo <= r["rms_htle_m"] <= hi and lo < hi
        # a pooled median of runs with equally many tracks lies between their own medians, so
        # every resample's median, and the interval, lies between the runs' extreme medians
        per_run = m.groupby("run")["rms_htle_m"].median()
        assert lo >= per_run.min() - 1e-9 and hi <= per_run.max() + 1e-9
    text = SWEEP.replace("seed = 5", 'seed = 5\ntarget = "median_track"').replace("values = [3.0, 9.0]",
                                                                              "values = [3.0]")
    sweep = load_sweep(_write(tmp_path, text))
    assert sweep.target == "median_track"
    run_sweep(sweep, tmp_path / "out", workers=1, log=lambda line: None)
    table = pd.read_parquet(tmp_path / "out" / "sweep.parquet")
    assert set(table["target"]) >= {"all_movers", "median_track"} and "lost_share" in table.columns
    with pytest.raises(ScenarioError, match="target: 'median': must be one of \"all_movers\", \"median_track\""):
        load_sweep(_write(tmp_path, SWEEP.replace("seed = 5", 'seed = 5\ntarget = "median"')))


def _small_table() -> pd.DataFrame:
    return pd.DataFrame({"bias.range_sigma_m": [3.0, 3.0, 9.0, 9.0], "mode": ["bias_comp", "surveyed"] * 2,
                         "target": ["all_movers"] * 4, "rms_htle_m": [10.0, 5.0, 12.0, 6.0],
                         "rms_htle_lo_m": [9.0, 4.5, 11.0, 5.5], "rms_htle_hi_m": [11.0, 5.5, 13.0, 6.5],
                         "runs": [2] * 4})


def test_read_sweep_table_reads_a_table_back_and_refuses_others_in_one_line(tmp_path):
    table = _small_table()
    table.to_parquet(tmp_path / "sweep.parquet", index=False)
    got = read_sweep_table(tmp_path / "sweep.parquet")
    pd.testing.assert_frame_equal(got, table)
    assert axis_columns(got.columns) == ["bias.range_sigma_m"]
    pd.testing.assert_frame_equal(read_sweep_table((tmp_path / "sweep.parquet").read_bytes(), name="up.parquet"), table)
    cases = [
        (table.drop(columns="rms_htle_lo_m"), "missing column(s) rms_htle_lo_m"),
        (table.drop(columns="bias.range_sigma_m"), "no axis column before 'mode'"),
        (table.assign(rms_htle_m=["a", "b", "c", "d"]), "column rms_htle_m is not numeric"),
        (table.assign(mode=[1, 2, 3, 4]), "column mode is not text"),
    ]
    for bad, needle in cases:
        buf = __import__("io").BytesIO()
        bad.to_parquet(buf, index=False)
        with pytest.raises(ValueError) as exc:
            read_sweep_table(buf.getvalue(), name="up.parquet")
        assert str(exc.value).startswith("up.parquet: ") and needle in str(exc.value) and "\n" not in str(exc.value)
    for data, needle in [(b"not parquet", "not a readable parquet file"),
                         (b"\0" * (MAX_TABLE_BYTES + 1), f"a sweep table may have at most {MAX_TABLE_BYTES} bytes")]:
        with pytest.raises(ValueError, match="^up.parquet: ") as exc:
            read_sweep_table(data, name="up.parquet")
        assert needle in str(exc.value)
    with pytest.raises(ValueError, match="no such file"):
        read_sweep_table(tmp_path / "none.parquet")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_sweep_on_a_separate_scheduler_and_two_workers_gives_the_local_table(tmp_path, local_sweep,
                                                                               sweep_points):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1 (as a cluster of other
    machines would run them): the same sweep gives the same table as a local cluster, and each
    point equals api.run at the same settings and seed."""
    import subprocess
    import sys
    import time

    from dask.distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                           "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while True:  # the scheduler takes a moment to listen
            try:
                with Client(address, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=60)
                    assert len(c.scheduler_info()["workers"]) == 2
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        path = _write(tmp_path, SWEEP)
        sweep = load_sweep(path)
        remote = run_sweep(sweep, tmp_path / "remote", scheduler=address, log=lambda line: None)
        assert (remote.computed, remote.failed, remote.workers) == (2, [], 2)
        # the local cluster's table of the same sweep: local_sweep's (its runs split in tasks of one
        # run, which gives one task's numbers bit for bit for these decoupled modes:
        # test_a_split_point_gives_the_numbers_of_one_task_bit_for_bit)
        _, local_out, status, _ = local_sweep
        assert status == 0
        got = pd.read_parquet(tmp_path / "remote" / "sweep.parquet")
        pd.testing.assert_frame_equal(got, pd.read_parquet(local_out / "sweep.parquet"))
        for value in (3.0, 9.0):
            want = sweep_points[value]
            rows = got[got["bias.range_sigma_m"] == value].reset_index(drop=True)
            np.testing.assert_allclose(rows["rms_htle_m"].to_numpy(float), want["rms_htle_m"].to_numpy(float),
                                       rtol=ACROSS_PROCESSES_RTOL)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
