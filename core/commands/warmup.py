"""Compile the kernels into numba's cache ahead of their first use, on several cores at once.

numba compiles each kernel when it is first called and keeps it in its cache (``__pycache__``
beside the source). On a fresh install the first run with a tracker therefore waits one to two
minutes, most of it compiling (the MHT's global hypotheses alone take about 20 s). The work
splits into groups that need different kernels (``WARMUP_GROUPS``), run in stages (``WARMUP_STAGES``):
``compile_kernels`` runs a stage's groups side by side, each in its own process of a local
Dask cluster, and the next stage after it. The first stage compiles what every later group calls
(the oracle engine's steps, the bias EKF, the simulation, the bound, the tables), and beside it,
on the second core, the oracle engine's parallel steps; the second stage's two groups then need
disjoint kernels (the measurement-driven tracker; the coupled and consider estimators), so the two
cores compile different code. A kernel
two groups running at once both need is compiled by both (numba writes its cache files whole,
so the second write replaces the first with the same code): with the two groups of an earlier
layout side by side, each process compiled nearly everything (from an empty cache, at load 5-8:
each about 270 s of CPU against 289 s for all of them in one process).

A group's computations are short (two runs, the first 500 s of the scenario) and cover what
the command line, the dashboard and the tests call: the oracle engine in every mode, GNN and
MHT with clutter, the coupled and consider estimators, the posterior CRLB, GOSPA and the
tables. A kernel they miss is compiled where it is first called, as without the warm-up.

``compile_bytecode`` writes the Python bytecode of a package's modules (``compileall``), which
Python itself does at the first import unless ``PYTHONDONTWRITEBYTECODE`` is set: where it is
(as on the project's CI machine), every process would compile ``core`` from its source again,
about 0.15 s of each ``gmti-bias run``. ``gmti-bias compile`` does both.
"""
from __future__ import annotations

import contextlib
import tempfile
import time
from pathlib import Path

WARMUP_GROUPS: dict[str, tuple[tuple[str, str, tuple[str, ...], str], ...]] = {
    "basics": (("paper_eds1.toml", "oracle", ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"),
                "fused"),),
    "threads": (("paper_eds1.toml", "oracle", ("bias_comp", "surveyed"), "threads"),),
    "tracker": (("paper_eds1_clutter.toml", "mht", ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"),
                 "fused"),
                ("paper_eds1_clutter.toml", "gnn", ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"),
                 "fused"),
                ("paper_eds1_clutter.toml", "mht", ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"),
                 "phases"),
                ("paper_eds1_clutter.toml", "gnn", ("bias_comp", "surveyed", "tracks"), "phases")),
    "coupled": (("paper_eds1.toml", "oracle", ("ignore", "consider", "surveyed@coupled",
                                               "non_surveyed+tracks@coupled"), "fused"),
                ("paper_eds1_clutter.toml", "mht", ("ignore", "consider", "surveyed@coupled"), "fused"),
                ("paper_eds1_clutter.toml", "gnn", ("consider", "surveyed@coupled"), "fused")),
}
"""Group name: (scenario file in scenarios/, association, modes, tracker path) of each computation
it runs. The tracker path is "fused" (the tracker's default, ``tracker.FUSED``: a dwell's phases in
two compiled calls) or "phases" (``FUSED`` off: each phase its own kernel, the path the tracking
tests check against their references and the fused dwell against; without these two runs each
test process compiled its kernels cold), or "threads": "fused" with the decoupled engine's steps
split in two chunks whatever their size (``split_steps``), so that their parallel kernels
(``core.kernels.threaded_steps``) are compiled too: a warm-up's two runs are below the sizes that
split, and its workers have one numba thread. The coupled group's runs with a tracker come last: by
then the tracker group has (mostly) cached the tracker's kernels, which they call too."""

WARMUP_STAGES: tuple[tuple[str, ...], ...] = (("basics", "threads"), ("tracker", "coupled"))
"""The groups of each stage, in order; a stage's groups run side by side, after the stage before. The
first stage's "threads" (the decoupled engine's parallel steps) runs beside "basics" on the second
core, which otherwise idles there; it compiles the serial steps its kernels call as basics does."""

WARMUP_END_S = 500.0
"""The warm-up's computations stop here (s): enough dwells for every phase of the trackers."""


def compile_bytecode(package_dir=None) -> bool:
    """Write the bytecode (``__pycache__/*.pyc``, checked against the sources' times as an
    import's own) of every module under package_dir (default: the ``core`` package), without
    printing; False where some could not be written (a read-only install, whose installer
    wrote them already), which is not an error: imports then compile from the source, as
    before."""
    import compileall

    root = Path(__file__).resolve().parents[1] if package_dir is None else Path(package_dir)
    return bool(compileall.compile_dir(str(root), quiet=2, workers=1))


def check_group(group: str) -> str:
    """The group's name; ValueError naming it and the groups there are where it is unknown."""
    if group not in WARMUP_GROUPS:
        raise ValueError(f"warm-up group {group!r}: unknown; allowed: {', '.join(WARMUP_GROUPS)}")
    return group


def warm_group(group: str) -> float:
    """Run one group's computations in this process (two runs each, to ``WARMUP_END_S``, and
    every CSV table of the result) and return their wall time (s) (``check_group`` first)."""
    from core import api
    from core.evaluation.files import OUTPUTS

    check_group(group)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i, (scenario, association, modes, path) in enumerate(WARMUP_GROUPS[group]):
            scn = api.load_scenario(api.SCENARIO_DIR / scenario)
            scn = api.with_overrides(scn, **{"tracker.association": association, "time.end_s": WARMUP_END_S})
            with tracker_path("fused" if path == "threads" else path), split_steps(path == "threads"):
                res = api.run(scn, modes, runs=2, seed=1)
            res.write(Path(tmp) / str(i), [o for o in OUTPUTS if o != "png"])
    return time.perf_counter() - t0


@contextlib.contextmanager
def tracker_path(path: str):
    """Run the block with the tracker's dwell on ``path`` ("fused": ``tracker.FUSED`` on, the
    default; "phases": off), and ``FUSED`` as it was afterwards; ValueError for another path."""
    if path not in ("fused", "phases"):
        raise ValueError(f"tracker path {path!r}: must be 'fused' or 'phases'")
    from core.tracking import tracker

    before = tracker.FUSED
    tracker.FUSED = path == "fused"
    try:
        yield
    finally:
        tracker.FUSED = before


@contextlib.contextmanager
def split_steps(on: bool):
    """Run the block with every step of the decoupled engine split in two chunks where on
    (``threaded_steps.step_chunks`` replaced for the block; restored afterwards), else as it is."""
    from core.kernels import threaded_steps

    before = threaded_steps.step_chunks
    if on:
        threaded_steps.step_chunks = lambda n_items, step: max(1, min(int(n_items), 2))
    try:
        yield
    finally:
        threaded_steps.step_chunks = before


def compile_kernels(workers: int | None = None, groups=None) -> dict[str, float]:
    """Run the warm-up groups (default all of ``WARMUP_GROUPS``) stage by stage (``WARMUP_STAGES``;
    groups named outside every stage run last), a stage's groups each in its own worker process
    of a local Dask cluster (``workers``, default one per group of the largest stage up to the
    number of cores); returns each group's wall time in its worker (s)."""
    import os

    from core.commands.sweep import _client, _close

    groups = tuple(check_group(g) for g in (WARMUP_GROUPS if groups is None else groups))
    staged = [tuple(g for g in stage if g in groups) for stage in WARMUP_STAGES]
    staged.append(tuple(g for g in groups if not any(g in stage for stage in WARMUP_STAGES)))
    staged = [stage for stage in staged if stage]
    widest = max(len(stage) for stage in staged)
    n = max(1, min(widest, os.cpu_count() or 1)) if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers {workers!r}: must be at least 1")
    client = _client(None, n)
    try:
        seconds: dict[str, float] = {}
        for stage in staged:
            futures = [client.submit(warm_group, g, key=f"warmup-{g}", pure=False) for g in stage]
            seconds.update(zip(stage, client.gather(futures), strict=True))
        return seconds
    finally:
        _close(client)
