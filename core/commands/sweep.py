"""Parameter sweeps (``gmti-bias sweep``): a grid of scenario settings, one Monte-Carlo run of
several modes per point, on Dask (a local cluster of worker processes, or an existing one).

A sweep file (TOML)::

    scenario = "../paper_eds1.toml"     # relative to the sweep file
    modes = ["bias_comp", "surveyed"]
    runs = 50
    seed = 1
    [[axes]]
    key = "fiducials.survey_sigma_m"    # any key path ``scenario.with_overrides`` takes
    values = [0.5, 2.0, 5.0]
    [[axes]]
    key = "bias.range_sigma_m"
    linspace = [0.0, 20.0, 5]           # lo, hi, number of values

An axis with ``key = "scenario"`` varies the scenario file itself: its ``values`` are scenario
files (relative to the sweep file, each loaded and validated like ``scenario``); every other
axis is then checked against each of them, and the top-level ``scenario`` may be left out (the
first file is then the base). A point with a scenario file equals ``gmti-bias run FILE --set ...``;
its column in the tables holds the file as written in the sweep::

    [[axes]]
    key = "scenario"
    values = ["variants/dense_003.toml", "variants/dense_010.toml"]

``target = "median_track"`` (default ``"all_movers"``) adds to every point, per mode, a row with
target ``median_track``: the median over runs and movers of each mover track's RMS HTLE over the
window (``Results.track_quality_frame``), its 95 % percentile-bootstrap interval over the runs,
and ``lost_share`` (tracks that left their target by over 50 m); the figure then plots it. With
many movers the all-movers RMS is ruled by the few lost tracks, the median is not.

or, instead of a grid, a Latin hypercube of ``samples`` points over ranges (every axis then has
``range = [lo, hi]``; the points are drawn from the sweep's seed, so they are reproducible)::

    samples = 40
    [[axes]]
    key = "fiducials.survey_sigma_m"
    range = [0.5, 10.0]

Every point runs ``api.run(scenario + the point's settings, modes, runs, seed)`` with the
sweep's seed, so a point equals ``gmti-bias run --set ... --seed S``, whatever the worker or the
order. A point of more runs than ``runs_per_task`` (default ``RUNS_PER_TASK``, 100) is split
into tasks of at most that many runs and a task that merges them (``core.commands.sweep_tasks``),
with the numbers of one task: run r's measurements and estimate do not depend on the split,
and the summary is computed from the merged per-run values::

    runs = 400
    runs_per_task = 100                 # four tasks of 100 runs, then the merge
 Each finished point is kept in ``DIR/points/<hash>.json`` (the hash covers the
settings, the scenario, the modes, runs and seed), so a second call skips it; the tables
``DIR/sweep.parquet`` / ``DIR/sweep.csv`` and the figure ``DIR/sweep.png`` are assembled from
those files. ``read_sweep_table`` (core.evaluation.sweep_table) reads such a table back, bounded and checked.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from core import api
from core.budget import MAX_BYTES, check_run, run_bytes
from core.commands.sweep_tasks import (
    ALL_MOVERS,
    MEDIAN_TRACK,
    median_track_rows,
    merge_point,
    point_rows,
    run_chunk,
    run_chunks,
    run_point,
)
from core.errors import ScenarioError, cut
from core.errors import show_value as _show
from core.evaluation.sweep_table import MAX_TABLE_BYTES, REQUIRED_COLUMNS, axis_columns, read_sweep_table
from core.scenario import key_spec, read_bounded, read_toml, scenario_to_toml, with_overrides

__all__ = ["MAX_POINTS", "MAX_TABLE_BYTES", "REQUIRED_COLUMNS", "SCENARIO_AXIS", "Axis", "Sweep", "SweepOutcome",
           "axis_columns", "grid", "load_sweep", "median_track_rows", "parse_sweep", "point_id", "point_rows",
           "read_sweep_table", "run_point", "run_sweep", "submit_point", "sweep_table", "write_outputs"]

#: Largest sweep file (bytes).
MAX_SWEEP_BYTES = 1 * 2**20
#: Most points of a sweep (the product of the axes' lengths).
MAX_POINTS = 5000
#: Most axes of a sweep.
MAX_AXES = 8
#: Keys of a sweep file and of one of its ``[[axes]]``.
SWEEP_KEYS = ("scenario", "modes", "runs", "seed", "axes", "samples", "target", "runs_per_task")
AXIS_KEYS = ("key", "values", "linspace", "range")
MAX_RUNS = 10000
RUNS_PER_TASK = 100
"""Most runs of a point in one Dask task (the sweep file's ``runs_per_task``); a point of more is
split into near-equal chunks (``sweep_tasks.run_chunks``: 400 runs in four tasks of 100). A
chunk of the paper file's four modes costs about 0.18 s of its own and 34 ms per run (its
thread's CPU, 10 / 50 / 100 runs: 0.52 / 1.78 / 3.61 s, 2026-12-25), so at 100 runs the fixed
part is 5 % and a 400-run point still spreads over four workers; a chunk of 100 runs sends
48 MB to the merge (``sweep_tasks.TARGET_COLUMNS``; 88 MB with every target's columns).
Smaller chunks pay the fixed part and the merge's transfers more often; the point's draw is
once per worker whatever the chunks."""
MAX_SEED = 2**63 - 1
SCENARIO_AXIS = "scenario"
"""The key of an axis whose values are scenario files."""
TARGETS = (ALL_MOVERS, MEDIAN_TRACK)
"""What a sweep's figure plots (the sweep file's ``target``)."""


@dataclass(frozen=True)
class Axis:
    key: str
    """A scenario key path in file keys and units, e.g. ``bias.range_sigma_m``."""
    values: tuple
    """Its values, in file units."""


@dataclass(frozen=True)
class Sweep:
    source: str
    scenario: object
    """The base scenario (core.scenario.Scenario)."""
    modes: tuple[str, ...]
    runs: int
    seed: int
    axes: tuple[Axis, ...]
    samples: int = 0
    """0: the grid of the axes; else the number of Latin-hypercube points (each axis's values
    are then its samples, in point order)."""
    target: str = ALL_MOVERS
    """The target row the figure plots; ``median_track`` also adds those rows to every point."""
    scenarios: dict = field(default_factory=dict, compare=False)
    """With a ``scenario`` axis: each of its values (a file as written) -> its Scenario."""
    runs_per_task: int = RUNS_PER_TASK
    """Most runs of a point in one task; a point of more is split (the numbers do not change)."""

    def base(self, settings: dict):
        """The scenario a point's other settings apply to: its scenario file's, else the sweep's."""
        return self.scenarios[settings[SCENARIO_AXIS]] if SCENARIO_AXIS in settings else self.scenario

    def point_scenario(self, settings: dict):
        """A point's scenario: its base with its other settings (``with_overrides``)."""
        return with_overrides(self.base(settings), **{k: v for k, v in settings.items() if k != SCENARIO_AXIS})

    def points(self) -> list[dict]:
        """The grid (one dict of settings, key path -> value, per point, first axis slowest), or
        the Latin-hypercube points."""
        if self.samples:
            return [dict(zip([a.key for a in self.axes], vals, strict=True))
                    for vals in zip(*(a.values for a in self.axes), strict=True)]
        return grid(self.axes)


def latin_hypercube(ranges, n: int, seed: int) -> np.ndarray:
    """(n, d) points of a Latin hypercube over the ranges [(lo, hi), ...]: each axis's range cut
    into n equal strata, one point in each at a uniform place, the strata paired at random
    (McKay, Beckman and Conover 1979); from ``np.random.default_rng([seed, 1])``."""
    rng = np.random.default_rng([seed, 1])
    d = len(ranges)
    u = (np.argsort(rng.random((d, n)), axis=1) + rng.random((d, n))) / n  # (d, n) in [0, 1)
    lo = np.array([r[0] for r in ranges], float)[:, None]
    hi = np.array([r[1] for r in ranges], float)[:, None]
    return (lo + u * (hi - lo)).T


def grid(axes) -> list[dict]:
    """Every combination of the axes' values, as settings dicts, in row-major order."""
    keys = [a.key for a in axes]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(a.values for a in axes))]


# --------------------------------------------------------------------------------------
# The sweep file
# --------------------------------------------------------------------------------------


def _fail(src: str, key: str, message: str):
    raise ScenarioError(f"{src}: {key}: {message}", source=src, key=key)


def _check_keys(data, allowed, where: str, src: str) -> None:
    import difflib

    if not isinstance(data, dict):
        _fail(src, where or "<top>", f"{_show(data)}: must be a table")
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}?" if close else "allowed: " + ", ".join(allowed)
            _fail(src, f"{where}.{key}" if where else str(cut(str(key))), f"unknown key ({hint})")


def _int(data, key: str, lo: int, hi: int, src: str, where: str | None = None) -> int:
    value = data.get(key) if isinstance(data, dict) else data
    where = where or key
    if value is None:
        _fail(src, where, f"missing (an integer in [{lo}, {hi}])")
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        _fail(src, where, f"{_show(value)}: must be an integer in [{lo}, {hi}]")
    return value


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file: its keys, its scenario, its modes, and every axis
    value applied to the scenario (``with_overrides``); a one-line ScenarioError otherwise."""
    src = os.fspath(path)
    content = read_bounded(src, MAX_SWEEP_BYTES, "sweep")
    return parse_sweep(read_toml(content, src), src, base_dir=os.path.dirname(os.path.abspath(src)))


def parse_sweep(data: dict, source: str = "<sweep>", base_dir: str | os.PathLike | None = None) -> Sweep:
    """A Sweep from the mapping of a sweep file; ``scenario`` resolves against ``base_dir``."""
    src = source
    _check_keys(data, SWEEP_KEYS, "", src)
    base_dir = os.fspath(base_dir or os.getcwd())
    axes = data.get("axes")
    if not isinstance(axes, list) or not axes or len(axes) > MAX_AXES:
        _fail(src, "axes", f"{_show(axes)}: must be 1 to {MAX_AXES} [[axes]] tables, each with key and values "
              "or linspace")
    files = _scenario_axis_files(axes, src, base_dir)
    scn_path = data.get("scenario")
    if scn_path is None and files:
        scn = next(iter(files.values()))
    else:
        if not isinstance(scn_path, str) or not scn_path.strip() or len(scn_path) > 4096:
            _fail(src, "scenario", f"{_show(scn_path)}: must be the path of a scenario file (relative to the "
                  "sweep file)")
        scn = api.load_scenario(os.path.join(base_dir, os.path.expanduser(scn_path)))
    modes = data.get("modes")
    if not isinstance(modes, list) or not modes or not all(isinstance(m, str) for m in modes) or len(modes) > 32:
        _fail(src, "modes", f"{_show(modes)}: must be a list of 1 to 32 mode names, e.g. [\"bias_comp\", \"surveyed\"]")
    try:
        names = tuple(m.name for m in api.parse_modes(modes))
    except ValueError as exc:
        _fail(src, "modes", str(exc))
    runs = _int(data, "runs", 1, MAX_RUNS, src)
    seed = _int(data, "seed", 0, MAX_SEED, src)
    samples = 0
    if "samples" in data:
        samples = _int(data, "samples", 1, MAX_POINTS, src)
        parsed = _lhs_axes(axes, samples, seed, src)
    else:
        parsed = tuple(_parse_axis(a, f"axes[{i}]", src) for i, a in enumerate(axes))
    keys = [a.key for a in parsed]
    if len(set(keys)) < len(keys):
        _fail(src, "axes", f"a key appears on two axes: {', '.join(sorted({k for k in keys if keys.count(k) > 1}))}")
    n = samples or math.prod(len(a.values) for a in parsed)
    if n > MAX_POINTS:
        _fail(src, "axes", f"{n} points (" + " x ".join(str(len(a.values)) for a in parsed)
              + f"): a sweep may have at most {MAX_POINTS}")
    for i, axis in enumerate(parsed):
        if axis.key != SCENARIO_AXIS:
            for base in (list(files.values()) or [scn]):
                _check_axis(base, axis, f"axes[{i}]", src)
    target = data.get("target", ALL_MOVERS)
    if target not in TARGETS:
        _fail(src, "target", f"{_show(target)}: must be one of " + ", ".join(f'"{t}"' for t in TARGETS))
    runs_per_task = _int(data, "runs_per_task", 1, MAX_RUNS, src) if "runs_per_task" in data else RUNS_PER_TASK
    return Sweep(src, scn, names, runs, seed, parsed, samples, target, files, runs_per_task)


def _scenario_axis_files(axes: list, src: str, base_dir: str) -> dict:
    """The scenario files of a ``key = "scenario"`` axis (file as written -> its Scenario), each
    loaded and validated; {} when there is no such axis."""
    out = {}
    for i, a in enumerate(axes):
        if not (isinstance(a, dict) and a.get("key") == SCENARIO_AXIS):
            continue
        where = f"axes[{i}]"
        _check_keys(a, ("key", "values"), where, src)
        values = a.get("values")
        if not isinstance(values, list) or not 1 <= len(values) <= 1000:
            _fail(src, f"{where}.values", f"{_show(values)}: a scenario axis needs values = [...], 1 to 1000 "
                  "scenario files (relative to the sweep file)")
        for j, v in enumerate(values):
            if not isinstance(v, str) or not v.strip() or len(v) > 4096:
                _fail(src, f"{where}.values[{j}]", f"{_show(v)}: must be the path of a scenario file")
            if v in out:
                _fail(src, f"{where}.values[{j}]", f"{_show(v)}: listed twice")
            try:
                out[v] = api.load_scenario(os.path.join(base_dir, os.path.expanduser(v)))
            except ScenarioError as exc:
                raise ScenarioError(f"{src}: {where}.values[{j}]: {exc}", source=src, key=SCENARIO_AXIS) from None
    return out


def _lhs_axes(axes, samples: int, seed: int, src: str) -> tuple[Axis, ...]:
    """The axes of a Latin-hypercube sweep: each with ``key`` and ``range = [lo, hi]``."""
    keys, ranges = [], []
    for i, a in enumerate(axes):
        where = f"axes[{i}]"
        if isinstance(a, dict) and ("values" in a or "linspace" in a):
            _fail(src, where, "with samples, every axis needs range = [lo, hi] (not values or linspace: "
                  "those make a grid)")
        _check_keys(a, ("key", "range"), where, src)
        key, rg = a.get("key"), a.get("range")
        if key == SCENARIO_AXIS:
            _fail(src, f"{where}.key", "a scenario axis has a list of files: it cannot be sampled (leave out samples)")
        if not isinstance(key, str) or not key or len(key) > 200:
            _fail(src, f"{where}.key", f"{_show(key)}: must be a scenario key path, e.g. \"bias.range_sigma_m\"")
        ok = isinstance(rg, list) and len(rg) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in rg) and rg[0] <= rg[1]
        if not ok:
            _fail(src, f"{where}.range", f"{_show(rg)}: with samples, every axis needs range = [lo, hi], lo <= hi")
        keys.append(key)
        ranges.append((float(rg[0]), float(rg[1])))
    pts = latin_hypercube(ranges, samples, seed)
    return tuple(Axis(k, tuple(float(v) for v in pts[:, j])) for j, k in enumerate(keys))


def _parse_axis(data, where: str, src: str) -> Axis:
    """One ``[[axes]]`` table: its key and its values (a list, or linspace = [lo, hi, n])."""
    _check_keys(data, AXIS_KEYS, where, src)
    key = data.get("key")
    if not isinstance(key, str) or not key or len(key) > 200:
        _fail(src, f"{where}.key", f"{_show(key)}: must be a scenario key path, e.g. \"bias.range_sigma_m\"")
    if ("values" in data) == ("linspace" in data):
        _fail(src, where, f"{key}: give either values = [...] or linspace = [lo, hi, n]"
              + (" (range = [lo, hi] needs samples = N at the top)" if "range" in data else ""))
    if "values" in data:
        values = data["values"]
        if not isinstance(values, list) or not 1 <= len(values) <= MAX_POINTS:
            _fail(src, f"{where}.values", f"{_show(values)}: must be a list of 1 to {MAX_POINTS} values")
        return Axis(key, tuple(values))
    if key == SCENARIO_AXIS:
        _fail(src, f"{where}.linspace", "a scenario axis needs values = [...] (scenario files)")
    lin = data["linspace"]
    ok = isinstance(lin, list) and len(lin) == 3 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in lin[:2])
    if not ok:
        _fail(src, f"{where}.linspace", f"{_show(lin)}: must be [lo, hi, n] with finite numbers lo, hi")
    n = _int(lin[2], "", 1, MAX_POINTS, src, where=f"{where}.linspace[2]")
    values = [float(v) for v in np.linspace(lin[0], lin[1], n)]
    try:
        if key_spec(key).kind == "int" and all(v.is_integer() for v in values):
            values = [int(v) for v in values]
    except KeyError:
        pass  # an unknown key: _check_axis names it
    return Axis(key, tuple(values))


def _check_axis(scn, axis: Axis, where: str, src: str) -> None:
    """Every value of the axis applied to the scenario alone, with the loader's one-line errors."""
    for j, value in enumerate(axis.values):
        try:
            with_overrides(scn, **{axis.key: value})
        except ScenarioError as exc:
            raise ScenarioError(f"{src}: {where} (values[{j}]): {exc}", source=src, key=axis.key) from None


# --------------------------------------------------------------------------------------
# Points and the Dask driver
# --------------------------------------------------------------------------------------


def point_id(sweep: Sweep, settings: dict) -> str:
    """The name of a point's file: a hash of its settings, the scenario, the modes, runs and seed."""
    what = {"settings": settings, "scenario": scenario_to_toml(sweep.base(settings)),
            "modes": list(sweep.modes), "runs": sweep.runs, "seed": sweep.seed}
    if sweep.target != ALL_MOVERS:
        what["target"] = sweep.target
    text = json.dumps(what, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _point_scenarios(sweep: Sweep, points: list[dict]) -> list:
    """Every point's scenario, validated, and its memory checked against the budget, before anything
    runs; a ScenarioError / ValueError naming the point otherwise."""
    scns = []
    for settings in points:
        try:
            scn = sweep.point_scenario(settings)
            check_run(scn, len(sweep.modes), sweep.runs)
        except ValueError as exc:
            raise ScenarioError(f"{sweep.source}: point {_fmt(settings)}: {exc}", source=sweep.source) from None
        scns.append(scn)
    return scns


def _fmt(settings: dict) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in settings.items())


def _client(scheduler: str | None, workers: int | None, numba_threads: int | None = None):
    """A dask.distributed Client: to ``scheduler`` if given, else to a new LocalCluster of worker
    processes (``workers``, default the number of cores; one thread each, and the cores shared
    out among them for numba's parallel kernels, ``NUMBA_NUM_THREADS``, so that n workers do
    not start n x cores threads; see ``core.tracking.parallel``; ``numba_threads`` sets that
    count instead, as the split-sweep bench does to compare clusters of one-thread workers)."""
    import logging

    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ValueError(f"--scheduler {scheduler}: cannot connect ({' '.join(str(exc).split())[:200]})") from None
    n = workers or os.cpu_count() or 1
    numba_threads = numba_threads or max(1, (os.cpu_count() or 1) // n)
    environ = dict(os.environ)
    # the workers inherit it at their start: Dask's own ``env`` reaches a worker only after its
    # main module's imports, and where those import numba (the gmti-bias console script imports
    # app.cli, so core and numba) numba had read the default thread count, ran that many threads,
    # and failed at its next compilation ("Cannot set NUMBA_NUM_THREADS to a different value once
    # the threads have been launched": gmti-bias compile)
    os.environ["NUMBA_NUM_THREADS"] = str(numba_threads)
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=logging.ERROR,
                               env={"NUMBA_NUM_THREADS": str(numba_threads)})
    finally:
        # Dask's nanny leaves its workers' settings (OMP_NUM_THREADS=1, OPENBLAS_NUM_THREADS=1,
        # PYTHONHASHSEED, ...) in this process's environment, where every process started
        # later (a test worker, a command) would inherit them; and OpenBLAS on one thread gives
        # other last bits (README, *Sweep files*). Put the caller's environment back.
        for key in set(os.environ) - set(environ):
            del os.environ[key]
        os.environ.update(environ)
    client = Client(cluster)
    client._sweep_cluster = cluster  # closed with the client (see _close)
    return client


def _close(client) -> None:
    cluster = getattr(client, "_sweep_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _check_worker_memory(client, sweep: Sweep, scns: list) -> None:
    """Refuse up front when the largest point's estimated memory exceeds a worker's memory limit."""
    from core.budget import scenario_cost

    need = max(run_bytes(scenario_cost(s), len(sweep.modes), sweep.runs) for s in scns)
    limits = [w.get("memory_limit") or MAX_BYTES for w in client.scheduler_info()["workers"].values()]
    if limits and need > min(limits):
        raise ValueError(f"{sweep.source}: a point needs about {need / 2**30:.2f} GiB; a worker has "
                         f"{min(limits) / 2**30:.2f} GiB: use fewer runs or modes, or fewer, larger workers")


@dataclass
class SweepOutcome:
    points: int
    computed: int
    skipped: int
    failed: list
    """(settings, one-line error) of each failed point."""
    seconds: float
    workers: int


def run_sweep(sweep: Sweep, out: str | os.PathLike, scheduler: str | None = None, workers: int | None = None,
              log: Callable[[str], None] = print) -> SweepOutcome:
    """Run the points not yet in ``out/points/``, one Dask task each; keep each finished point's
    file; then write the tables and the figure (``write_outputs``)."""
    t0 = time.perf_counter()
    points = sweep.points()
    scns = _point_scenarios(sweep, points)
    pdir = Path(out) / "points"
    todo = [(s, scn) for s, scn in zip(points, scns, strict=True)
            if not (pdir / f"{point_id(sweep, s)}.json").exists()]
    failed, n_workers = [], 0
    if todo:
        client = _client(scheduler, workers)
        try:
            n_workers = len(client.scheduler_info()["workers"])
            _check_worker_memory(client, sweep, [scn for _, scn in todo])
            failed = _gather(client, sweep, todo, pdir, log, len(points) - len(todo), len(points))
        finally:
            _close(client)
    write_outputs(sweep, out, log)
    return SweepOutcome(len(points), len(todo) - len(failed), len(points) - len(todo), failed,
                        time.perf_counter() - t0, n_workers)


def submit_point(client, sweep: Sweep, scn, key: str):
    """Submit one point: one task (``run_point``) up to ``sweep.runs_per_task`` runs, else a task
    per chunk of runs (``sweep_tasks.run_chunk``) and the task that merges them
    (``sweep_tasks.merge_point``); the future of the point's result either way."""
    modes = list(sweep.modes)
    chunks = run_chunks(sweep.runs, sweep.runs_per_task)
    if len(chunks) == 1:
        return client.submit(run_point, scn, modes, sweep.runs, sweep.seed, sweep.target, key=key, pure=False)
    parts = [client.submit(run_chunk, scn, modes, sweep.runs, sweep.seed, a, b, key=f"{key}-runs-{a}-{b}",
                           pure=False) for a, b in chunks]
    return client.submit(merge_point, scn, modes, sweep.runs, sweep.seed, sweep.target, *parts, key=key, pure=False)


def _gather(client, sweep: Sweep, todo, pdir: Path, log, done: int, total: int) -> list:
    """Submit every point, write each one's file as it finishes, log a line per point with the
    progress (points done of all, elapsed time and the time left at the pace so far)."""
    from dask.distributed import as_completed

    pdir.mkdir(parents=True, exist_ok=True)
    t0, first = time.perf_counter(), done
    futures = {submit_point(client, sweep, scn, f"point-{point_id(sweep, settings)}"): settings
               for settings, scn in todo}
    failed = []
    for fut in as_completed(futures):
        settings = futures[fut]
        try:
            result = fut.result()
        except Exception as exc:  # noqa: BLE001 -- a lost worker, a task that could not run
            result = {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:400]}"}
        done += 1
        elapsed = time.perf_counter() - t0
        pace = f" ({elapsed:.0f} s, about {elapsed / (done - first) * (total - done):.0f} s left)"
        if "error" in result:
            failed.append((settings, result["error"]))
            log(f"[{done}/{total}] FAILED {_fmt(settings)}: {result['error']}{pace}")
            continue
        path = pdir / f"{point_id(sweep, settings)}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"settings": settings, "rows": result["rows"]}))
        os.replace(tmp, path)
        log(f"[{done}/{total}] {_fmt(settings)}{pace}")
    return failed


# --------------------------------------------------------------------------------------
# Tables and the figure
# --------------------------------------------------------------------------------------


def sweep_table(sweep: Sweep, out: str | os.PathLike) -> pd.DataFrame:
    """One row per finished point, mode and target: a column per axis (its key path), then the
    summary's columns; points in grid order."""
    pdir = Path(out) / "points"
    frames = []
    for settings in sweep.points():
        path = pdir / f"{point_id(sweep, settings)}.json"
        if not path.exists():
            continue
        rows = pd.DataFrame(json.loads(path.read_text())["rows"])
        for i, (key, value) in enumerate(settings.items()):
            rows.insert(i, key, [value] * len(rows))
        frames.append(rows)
    if not frames:
        return pd.DataFrame(columns=[a.key for a in sweep.axes])
    return pd.concat(frames, ignore_index=True)


def write_outputs(sweep: Sweep, out: str | os.PathLike, log: Callable[[str], None] = print) -> list[Path]:
    """``sweep.csv``, ``sweep.parquet`` (when pyarrow is installed) and ``sweep.png`` in ``out``."""
    out = Path(out)
    table = sweep_table(sweep, out)
    paths = [out / "sweep.csv"]
    table.to_csv(paths[0], index=False)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        log("note: pyarrow is not installed: wrote sweep.csv only, no sweep.parquet")
    else:
        table.to_parquet(out / "sweep.parquet", index=False)
        paths.append(out / "sweep.parquet")
    if len(table):
        paths.append(plot_sweep(sweep, table, out / "sweep.png"))
    return paths


def plot_sweep(sweep: Sweep, table: pd.DataFrame, path: Path) -> Path:
    """HTLE (all_movers) against the first axis, a line per mode in its colour with its 95 %
    interval as a band; one panel per value of the second axis; further axes at their first value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from core.estimation.modes import mode_style

    rows = table[table["target"] == sweep.target]
    for axis in sweep.axes[2:]:
        rows = rows[rows[axis.key] == axis.values[0]]
    x_key = sweep.axes[0].key
    panels = list(sweep.axes[1].values) if len(sweep.axes) > 1 else [None]
    fig, axs = plt.subplots(1, len(panels), figsize=(4.5 * len(panels) + 1, 4), squeeze=False, sharey=True)
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in sweep.axes[0].values)
    for ax, pv in zip(axs[0], panels, strict=True):
        sub = rows if pv is None else rows[rows[sweep.axes[1].key] == pv]
        for mode in sweep.modes:
            m = sub[sub["mode"] == mode]
            x = m[x_key].to_numpy() if numeric else [list(sweep.axes[0].values).index(v) for v in m[x_key]]
            st = mode_style(mode)
            ax.plot(x, m["rms_htle_m"], marker="o", color=st.mpl, linestyle=st.line, label=mode)
            ax.fill_between(x, m["rms_htle_lo_m"].astype(float), m["rms_htle_hi_m"].astype(float),
                            color=st.mpl, alpha=0.2, linewidth=0)
        if not numeric:
            ax.set_xticks(range(len(sweep.axes[0].values)), [_label(x_key, v) for v in sweep.axes[0].values],
                          rotation=30 if x_key == SCENARIO_AXIS else 0, fontsize=8)
        ax.set_xlabel(x_key)
        ax.set_title("" if pv is None else f"{sweep.axes[1].key} = {_label(sweep.axes[1].key, pv)}", fontsize=9)
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("time-averaged RMS HTLE, all movers (m)" if sweep.target == ALL_MOVERS
                         else "median track RMS HTLE (m)")
    axs[0][-1].legend(fontsize=8)
    extra = "; " + ", ".join(f"{a.key}={a.values[0]}" for a in sweep.axes[2:]) if len(sweep.axes) > 2 else ""
    fig.suptitle(f"{Path(sweep.source).name}: {sweep.runs} runs, seed {sweep.seed}{extra}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _label(key: str, value) -> str:
    """An axis value on the figure: a scenario file by its stem, anything else as it is."""
    return Path(value).stem if key == SCENARIO_AXIS else str(value)
