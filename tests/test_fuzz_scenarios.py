"""Seeded fuzz of scenario files: the loader, ``prepare``, a cheap ``run`` and the command line.

Every case (``fuzz_scenarios.mutated_scenarios``: deleted / unknown / mistyped keys,
boundary, non-finite and huge values, huge strings, deep nesting, garbage and truncated
files, extreme but valid settings) must either be accepted or refused with a
``ScenarioError`` (or ``ValueError``) whose message is one line of at most 500 characters
naming a key path or the file -- never another exception -- and must finish in well under a
minute. Accepted scenarios of a sample are run (``no_bias``, ``surveyed``, one run): their
summary has no inf, and NaN only where documented. The cases run in a worker process under
``RLIMIT_AS`` (``FUZZ_MEMORY_GB``, default 10) that is killed and restarted when a case
exceeds ``FUZZ_CASE_TIMEOUT`` seconds (default 60).

The extreme cases are in test_fuzz_extreme.py, the command line (``python -m core run`` on a
sample of the cases and with bad flags: exit status 0 with finite CSV files, or 2 with one
stderr line ``gmti-bias: error: ...``) in test_fuzz_cli.py, the driver in fuzz_driver.py: three
files, so that the test runners (``--dist loadfile``) share the fuzz suite's time.

``pytest -s tests/test_fuzz_*.py`` prints the counts per outcome;
``FUZZ_SEED`` changes the seed (default 20240613).
"""
from __future__ import annotations

import collections
import random

import pytest

import fuzz_scenarios as fz
from fuzz_driver import N_CASES, SEED, fuzz_cases, report, run_cases

RUN_FLAGGED = 72              # loader-test cases also run when accepted (a fifth or so are)


@pytest.fixture(scope="module")
def cases():
    return fuzz_cases()


# --------------------------------------------------------------------------------------
# The generator
# --------------------------------------------------------------------------------------


def test_generator_is_seeded_and_covers_every_category(cases):
    again = fz.mutated_scenarios(random.Random(SEED), N_CASES)
    assert [label for label, _ in again] == [label for label, _ in cases]
    assert all(a == b for (_, a), (_, b) in zip(again, cases, strict=True))
    assert len({label for label, _ in cases}) == len(cases) == N_CASES
    cats = collections.Counter(label.split("/")[1] for label, _ in cases)
    for c in ("file", "struct", "delete", "unknown", "type", "range", "nonfinite", "huge", "string", "dup",
              "extreme"):
        assert cats[c] > 0, c
    other = fz.mutated_scenarios(random.Random(SEED + 1), N_CASES)
    assert [label for label, _ in other] != [label for label, _ in cases]
    # the shipped files come back through the writer unchanged
    import tomllib
    for _raw, doc in fz.load_bases().values():
        assert tomllib.loads(fz.toml_dumps(doc)) == doc


# --------------------------------------------------------------------------------------
# The loader
# --------------------------------------------------------------------------------------


def _run_sample(cases, k: int) -> set[str]:
    """Labels to run when accepted: a seeded sample of the cases likely to be valid."""
    likely = [label for label, _ in cases if any(f"/{c}/" in label for c in ("range", "string", "dup", "type", "huge"))
              or label.endswith(("file/crlf", "file/huge_12MB_comment", "file/huge_long_float_1MB"))]
    rng = random.Random(SEED + 7)
    return set(rng.sample(likely, min(k, len(likely))))


def test_loader_accepts_or_refuses_with_one_line(cases, tmp_path):
    """parse_scenario_text and prepare on every non-extreme case; run on a sample."""
    sel = [c for c in cases if "/extreme/" not in c[0]]
    records = run_cases(sel, _run_sample(sel, RUN_FLAGGED), tmp_path)
    lines = report(records, "loader fuzz")
    assert not lines, f"{len(lines)} kinds of failure:\n" + "\n".join(lines)


