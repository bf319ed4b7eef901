"""Put the repository root and tests/ on sys.path, so that ``import core`` works from any
directory and the tests in the sub-folders (which mirror core/'s packages) find the helper
modules that sit in tests/ (checks, estimation_digest, fuzz_scenarios)."""
import sys
from pathlib import Path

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
    exists is an error (a renamed test file would otherwise drop out of the subset unseen)."""
    import pytest

    tests_dir = Path(__file__).resolve().parent
    quick = {tests_dir / name for name in QUICK_TESTS}
    if "quick" in (config.getoption("markexpr", "") or ""):
        missing = sorted(str(p.relative_to(tests_dir)) for p in quick if not p.is_file())
        if missing:
            raise pytest.UsageError(f"tests/conftest.py QUICK_TESTS: no such test file: {', '.join(missing)}")
    for item in items:
        if Path(str(item.fspath)).resolve() in quick:
            item.add_marker(pytest.mark.quick)
