"""The command line on fuzzed scenarios and with bad flags: ``python -m core run`` exits 0 with
finite CSV files, or 2 with one stderr line ``gmti-bias: error: ...`` (tests/fuzz_driver.py's
``judge_cli``). A file of its own so that the test runners share the fuzz suite's time."""
from __future__ import annotations

import collections
import os
import random
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fuzz_driver import _CLI_FIXED, SEED, cli, fuzz_cases, judge_cli


@pytest.fixture(scope="module")
def cases():
    return fuzz_cases()


@pytest.mark.slow
def test_cli_on_fuzzed_scenarios(cases, tmp_path):
    """``run --runs 1 --modes no_bias,surveyed`` on ~16 cases, two at a time."""
    by_label = dict(cases)
    rng = random.Random(SEED + 11)
    rest = [label for label, _ in cases
            if label not in _CLI_FIXED and "/extreme/" not in label and len(by_label[label]) < 100_000]
    labels = [label for label in _CLI_FIXED if label in by_label] + rng.sample(rest, 4)

    def one(k_label):
        k, label = k_label
        f = tmp_path / f"scn_{k:02d}.toml"
        f.write_bytes(by_label[label])
        out = tmp_path / f"out_{k:02d}"
        rc, so, se, s = cli(["run", "--scenario", str(f), "--runs", "1", "--modes", "no_bias,surveyed",
                             "--out", str(out)], tmp_path)
        return label, rc, s, judge_cli(rc, so, se, s, out)

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, enumerate(labels)))
    counts = collections.Counter("FAIL" if why else f"exit {rc}" for _, rc, _, why in results)
    print(f"\nCLI on fuzzed scenarios: {len(results)} cases, seed {SEED}: {dict(counts)}")
    bad = [f"{label}: {'; '.join(why)} ({s:.0f} s)" for label, rc, s, why in results if why]
    for b in bad:
        print("  FAIL " + b)
    assert not bad, "\n".join(bad)


def test_cli_bad_arguments(tmp_path):
    """Bad --out, --runs, --modes and --scenario: exit 2 with one line (runs 10000: 0 or 2)."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cheap = ["--runs", "1", "--modes", "no_bias"]
    cases = [
        ("--out an existing file", ["run", *cheap, "--out", str(a_file)], "2"),
        ("--out below a file", ["run", *cheap, "--out", str(a_file / "sub")], "2"),
        ("--out /dev/null", ["run", *cheap, "--out", "/dev/null"], "2"),
        ("--out ''", ["run", *cheap, "--out", ""], "2"),
        ("--out /proc/x (read-only)", ["run", *cheap, "--out", "/proc/gmti-bias-fuzz"], "2"),
        ("--runs 0", ["run", "--runs", "0", "--out", str(tmp_path / "o0")], "2"),
        ("--runs 10000", ["run", "--runs", "10000", "--modes", "no_bias,surveyed", "--out", str(tmp_path / "o1")],
         "0|2"),
        ("--modes bogus", ["run", "--runs", "1", "--modes", "bogus", "--out", str(tmp_path / "o2")], "2"),
        ("--modes ''", ["run", "--runs", "1", "--modes", "", "--out", str(tmp_path / "o3")], "2"),
        ("--scenario a directory", ["run", *cheap, "--scenario", str(tmp_path), "--out", str(tmp_path / "o4")], "2"),
        ("--scenario missing", ["run", *cheap, "--scenario", str(tmp_path / "no.toml"), "--out", str(tmp_path / "o5")],
         "2"),
    ]
    if os.geteuid() != 0:  # root writes through a read-only mode
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        cases.append(("--out in a read-only folder", ["run", *cheap, "--out", str(ro / "sub")], "2"))

    def one(case):
        name, args, expect = case
        rc, so, se, s = cli(args, tmp_path)
        out = Path(args[args.index("--out") + 1]) if "--out" in args else None
        return name, rc, s, judge_cli(rc, so, se, s, out if out and out.is_dir() else None, expect)

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, cases))
    print(f"\nCLI bad arguments: {len(results)} cases")
    bad = [f"{name}: {'; '.join(why)} ({s:.0f} s)" for name, rc, s, why in results if why]
    for name, rc, s, why in results:
        print(f"  {'FAIL' if why else 'ok  '} {name}: exit {rc}, {s:.1f} s {'; '.join(why)}")
    assert not bad, "\n".join(bad)
    assert not (tmp_path / "summary.csv").exists(), "--out '' wrote into the working folder"
