"""The extreme-but-valid fuzz cases (``fuzz_scenarios.extreme_cases``: tiny post spacing, dense
clutter, 200 000 static movers, poles, ...), each refused with one line or run with a finite
summary, in the worker of tests/fuzz_driver.py (the contract: tests/test_fuzz_scenarios.py's
docstring). A file of its own so that the test runners share the fuzz suite's time."""
from __future__ import annotations

import pytest

from fuzz_driver import fuzz_cases, report, run_cases


@pytest.fixture(scope="module")
def cases():
    return fuzz_cases()


@pytest.mark.slow
def test_extreme_but_valid_scenarios_are_refused_or_run(cases, tmp_path):
    """Every extreme case (tiny post spacing, dense clutter, 200 000 static movers, poles, ...)
    of both shipped scenarios: refused with one line, or run with a finite summary."""
    sel = [c for c in cases if "/extreme/" in c[0]]
    records = run_cases(sel, {label for label, _ in sel}, tmp_path)
    lines = report(records, "extreme scenarios")
    assert not lines, f"{len(lines)} kinds of failure:\n" + "\n".join(lines)
