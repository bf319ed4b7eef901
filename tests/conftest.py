"""Put the repository root and tests/ on sys.path, so that ``import core`` works from any
directory and the tests in the sub-folders (which mirror core/'s packages) find the helper
modules that sit in tests/ (checks, estimation_digest, fuzz_scenarios)."""
import sys
from pathlib import Path

import pytest

for _path in (Path(__file__).resolve().parents[1], Path(__file__).resolve().parent):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))


def pytest_sessionstart(session):
    """With ``-n N`` (pytest-xdist, the README's test command), before the N test workers start:
    compile the kernels into numba's cache in parallel processes (``core.commands.warmup``), so that the
    workers do not each compile the same kernels at once (from an empty cache the warm-up's
    stages are about 45 s of CPU on one core, then 135 s and 165 s on two: docs/cli.md), and write the bytecode of core
    and app (``warmup.compile_bytecode``: with ``PYTHONDONTWRITEBYTECODE`` set, each of the
    tests' subprocesses would compile them from source). ``GMTI_TEST_WARMUP=0`` skips it."""
    import os

    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return  # an xdist worker (the controller warmed up), or a run without workers
    if os.environ.get("GMTI_TEST_WARMUP", "1") == "0":
        return
    import time

    from core.commands import warmup

    t0 = time.perf_counter()
    for package in ("core", "app"):  # the subprocess tests then import bytecode, not sources
        warmup.compile_bytecode(Path(__file__).resolve().parents[1] / package)
    seconds = warmup.compile_kernels()
    print(f"\nkernels compiled ahead ({', '.join(f'{g} {s:.0f} s' for g, s in seconds.items())}; "
          f"{time.perf_counter() - t0:.0f} s in all)", flush=True)


LONG_FILES = {
    "app/test_browser.py": 352, "app/test_dashboard_security.py": 199, "test_sweep.py": 122,
    "test_install.py": 54, "app/test_dashboard.py": 95, "tracking/test_coupled_kernels.py": 84,
    "test_fuzz_extreme.py": 64, "estimation/test_track_consistency.py": 52,
    "tracking/test_coupled_reprocess.py": 52, "tracking/test_parallel.py": 46, "tracking/test_initiation.py": 45,
    "test_fuzz_scenarios.py": 44, "app/test_plots_pane.py": 41, "app/test_map_view.py": 37,
    "tracking/test_tracker.py": 36, "test_fuzz_cli.py": 34, "app/test_editing.py": 33,
    "app/test_upload_4607.py": 32, "app/test_teaching.py": 32, "app/test_planning_panel.py": 30,
}
"""The test files the xdist workers start first (``-n 2 --dist loadfile``), longest first, with
their seconds (setup, call and teardown of their tests: ``--durations=0`` of a ``-n 2 --dist
loadfile`` run with a warm cache on the loaded 2-core VM, 2026-12-25; every file of 30 s or more;
test_install.py alone after its cache seed was fixed).
A worker takes a whole file at a time, and xdist's own order (``--loadscope-reorder``, its
default: the files with the most tests first) put long files of few tests last (test_fuzz_extreme,
one test of 43-64 s, was the last but one), where one worker ran them alone while the other had
nothing left. The rest follow in xdist's order. Paths relative to tests/; a listed file that no
longer exists is left out; a new long file belongs here."""


def _by_file(config) -> bool:
    """Whether the run schedules whole files (``--dist loadfile`` or ``loadscope``). An xdist worker
    runs with ``dist`` "no": it reads the controller's mode from ``workerinput`` (``pytest_configure_node``)."""
    workerinput = getattr(config, "workerinput", None)
    dist = workerinput.get("gmti_dist", "no") if workerinput is not None else getattr(config.option, "dist", "no")
    return dist in ("loadfile", "loadscope")


def pytest_configure(config):
    """Under ``--dist loadfile`` (or ``loadscope``), keep the workers' order of the tests
    (``pytest_collection_modifyitems``: ``LONG_FILES`` first) in the scheduler: xdist's
    ``loadscopereorder`` off."""
    if _by_file(config):
        config.option.loadscopereorder = False


@pytest.hookimpl(optionalhook=True)  # a hook of xdist's: no error where it is not loaded (-p no:xdist)
def pytest_configure_node(node):
    """xdist's hook for each worker before it starts: hand it the controller's ``--dist`` mode."""
    node.workerinput["gmti_dist"] = node.config.option.dist


QUICK_TESTS = (
    "kernels/test_kernels.py", "kernels/test_kernel_arrays.py", "tracking/test_hypotheses_reference.py",
    "filters/test_kalman.py", "models/test_bias_dynamics.py", "models/test_measurement.py",
    "geometry/test_geodesy.py", "test_scenario.py",
)
"""The quick subset (marker ``quick``; ``python -m pytest -q -m quick``): the compiled kernels
against their NumPy / filterpy / Van Loan references, the geodesy, and the scenario loader.
Paths relative to tests/. The coupled and pool kernels' reference tests are left out (they run a
tracker: minutes with a cold cache)."""


def pytest_collection_modifyitems(config, items):
    """Mark the tests of ``QUICK_TESTS`` quick; with ``-m quick``, a listed file that no longer
    exists is an error (a renamed test file would otherwise drop out of the subset unseen). Under
    ``--dist loadfile`` the files are put in the order of ``scheduled_order``."""
    tests_dir = Path(__file__).resolve().parent
    quick = {tests_dir / name for name in QUICK_TESTS}
    if "quick" in (config.getoption("markexpr", "") or ""):
        missing = sorted(str(p.relative_to(tests_dir)) for p in quick if not p.is_file())
        if missing:
            raise pytest.UsageError(f"tests/conftest.py QUICK_TESTS: no such test file: {', '.join(missing)}")
    for item in items:
        if Path(str(item.fspath)).resolve() in quick:
            item.add_marker(pytest.mark.quick)
    if _by_file(config):
        items[:] = scheduled_order(items, tests_dir)


def scheduled_order(items, tests_dir: Path) -> list:
    """items with the files of ``LONG_FILES`` first (the longest first), then the other files by
    their number of tests, most first (xdist's default order), each file's tests in their own order."""
    import collections

    rank = {tests_dir / name: -seconds for name, seconds in LONG_FILES.items()}
    path = {id(item): Path(str(item.fspath)).resolve() for item in items}
    count = collections.Counter(path.values())
    first_seen = {p: i for i, p in reversed(list(enumerate(path[id(item)] for item in items)))}
    return sorted(items, key=lambda item: (0, rank[path[id(item)]], 0) if path[id(item)] in rank
                  else (1, -count[path[id(item)]], first_seen[path[id(item)]]))
