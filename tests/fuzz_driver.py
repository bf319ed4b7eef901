"""The fuzz tests' driver (tests/test_fuzz_*.py): the seeded cases, the worker process that
parses, prepares and runs them under ``RLIMIT_AS`` and is restarted after a timeout, the
contract a record must meet, the printed counts, and ``python -m core`` under the same limit
with its judge. The generator and the worker's own loop are in fuzz_scenarios.py."""
from __future__ import annotations

import collections
import json
import os
import queue
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

import fuzz_scenarios as fz

ROOT = Path(__file__).resolve().parents[1]
SEED = int(os.environ.get("FUZZ_SEED", "20240613"))
N_CASES = 520                 # cases: the extreme ones go to the slow test, the rest to the loader test
CASE_SECONDS = 40.0           # every case must finish within this (measured in the worker; the slowest take
                              # about 5 s alone. CI on 2026-12-23 saw 41 s: OpenMP's waiting threads spun
                              # against the other test worker's; core/__init__.py makes them sleep)
HARD_TIMEOUT = float(os.environ.get("FUZZ_CASE_TIMEOUT", "60"))   # the worker is killed after this
CLI_TIMEOUT = 60.0
MEMORY_GB = float(os.environ.get("FUZZ_MEMORY_GB", "10"))


def fuzz_cases() -> list:
    """The seeded cases (``FUZZ_SEED``), the same list in every fuzz test file."""
    return fz.mutated_scenarios(random.Random(SEED), N_CASES)


# --------------------------------------------------------------------------------------
# The worker driver
# --------------------------------------------------------------------------------------


def _start_worker(manifest: Path, start: int, log: Path):
    env = dict(os.environ, FUZZ_MEMORY_GB=str(MEMORY_GB), PYTHONPATH=str(ROOT))
    with open(log, "ab") as err:  # the child keeps its own descriptor
        proc = subprocess.Popen([sys.executable, str(Path(fz.__file__)), "--worker", str(manifest), str(start)],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=err, env=env, text=True)
    lines: queue.Queue = queue.Queue()

    def pump():
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return proc, lines


def _stop(proc) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait()


def run_cases(cases, run_labels, tmp: Path) -> list[dict]:
    """One record per case from the worker(s): outcome, exception, message, seconds, RSS."""
    tmp.mkdir(parents=True, exist_ok=True)
    manifest = []
    for i, (label, data) in enumerate(cases):
        f = tmp / f"case_{i:04d}.toml"
        f.write_bytes(data)
        manifest.append({"label": label, "file": str(f), "run": label in run_labels})
    mpath = tmp / "manifest.json"
    mpath.write_text(json.dumps(manifest))
    log = tmp / "worker.log"
    records: dict[int, dict] = {}
    nxt = 0
    while nxt < len(cases):
        proc, lines = _start_worker(mpath, nxt, log)
        try:
            ready = lines.get(timeout=120)
        except queue.Empty:
            ready = None
        if not ready or not json.loads(ready).get("ready"):
            _stop(proc)
            raise AssertionError(f"the fuzz worker did not start: {log.read_text()[-2000:]}")
        stage, t0 = "parse", time.monotonic()
        while nxt < len(cases):
            try:
                line = lines.get(timeout=max(0.1, HARD_TIMEOUT - (time.monotonic() - t0)))
            except queue.Empty:
                line = "timeout"
            if line is None and proc.wait() == 3:  # the worker restarts itself after a MemoryError
                break
            if line == "timeout" or line is None:
                _stop(proc)
                tail = log.read_text(errors="replace").strip().splitlines()[-1:] if line is None else []
                records[nxt] = {"i": nxt, "label": cases[nxt][0], "stage": stage,
                                "outcome": "timeout" if line == "timeout" else "crash",
                                "seconds": round(time.monotonic() - t0, 1),
                                "exit": proc.returncode, "stderr_tail": tail}
                nxt += 1
                break
            rec = json.loads(line)
            if rec.get("done"):
                break
            if "outcome" not in rec:  # a stage mark
                if rec["i"] != nxt or rec["stage"] == "parse":
                    t0 = time.monotonic()
                stage = rec["stage"]
                continue
            records[rec["i"]] = rec
            nxt = rec["i"] + 1
            stage, t0 = "parse", time.monotonic()
        _stop(proc)
    return [records[i] for i in range(len(cases))]


def failures_of(rec: dict) -> list[str]:
    """Why a record fails the contract (empty: it passes)."""
    out = []
    if rec["outcome"] in ("timeout", "crash"):
        return [f"{rec['outcome']} in {rec['stage']}"
                + (f" (exit {rec.get('exit')}: {' '.join(rec.get('stderr_tail', []))[:200]})"
                   if rec["outcome"] == "crash" else "")]
    if rec["outcome"] == "error":
        if not rec["is_value_error"]:
            out.append(f"{rec['type']} in {rec['stage']}")
        else:
            out += [f"{'ScenarioError' if rec['is_scenario_error'] else rec['type']} in {rec['stage']}: {p}"
                    for p in rec["problems"]]
    if rec.get("summary_problems"):  # one reason per case, e.g. "summary: gospa_m: NaN; ospa_m: NaN"
        out.append("summary: " + "; ".join(p.split(" at ")[0] for p in rec["summary_problems"]))
    if rec.get("seconds", 0) > CASE_SECONDS:
        out.append(f"took {rec['seconds']:.1f} s in {rec['stage']}")
    return out


def category(rec: dict) -> str:
    if failures_of(rec):
        return "FAIL"
    if rec["outcome"] == "error":
        return "refused (ScenarioError)" if rec["is_scenario_error"] else f"refused ({rec['type']})"
    return {"accepted": "accepted (parsed + prepared)", "ran": "accepted and run"}[rec["outcome"]]


def report(records: list[dict], title: str) -> list[str]:
    """Print the counts per outcome; return one line per failing case (grouped)."""
    counts = collections.Counter(category(r) for r in records)
    print(f"\n{title}: {len(records)} cases, seed {SEED}")
    for k, v in sorted(counts.items()):
        print(f"  {v:5d}  {k}")
    by_cat = collections.Counter(r["label"].split("/")[1] for r in records)
    print("  by generator category: " + ", ".join(f"{k} {v}" for k, v in sorted(by_cat.items())))
    slow = sorted(records, key=lambda r: -r.get("seconds", 0))[:3]
    print("  slowest: " + "; ".join(f"{r['label']} {r.get('seconds', 0):.1f} s" for r in slow))
    peak = max((r.get("peak_rss_mb", 0) for r in records), default=0)
    print(f"  worker peak RSS: {peak:.0f} MB")
    groups: dict[tuple, list[dict]] = collections.defaultdict(list)
    for r in records:
        for why in failures_of(r):
            groups[(why, r.get("core") or r.get("top") or "")].append(r)
    lines = []
    for (why, where), rs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        ex = rs[0]
        msg = ex.get("message", "")
        lines.append(f"[{len(rs)}] {why} at {where or '?'}; e.g. {ex['label']}"
                     + (f": {msg[:160]!r}" if msg else "")
                     + (f" (also {', '.join(r['label'] for r in rs[1:4])}{' ...' if len(rs) > 4 else ''})"
                        if len(rs) > 1 else ""))
    if lines:
        print("  failures:\n    " + "\n    ".join(lines))
    return lines


# --------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------

_WRAP = (
    "import resource, runpy, sys\n"
    "lim = int(float(sys.argv.pop(1)) * 2**30)\n"
    "resource.setrlimit(resource.RLIMIT_AS, (lim, lim))\n"
    "sys.argv[0] = 'gmti-bias'\n"
    "runpy.run_module('core', run_name='__main__', alter_sys=True)\n"
)


def cli(args: list[str], cwd: Path, timeout: float = CLI_TIMEOUT):
    """``python -m core ARGS`` under RLIMIT_AS: (returncode or None on timeout, stdout, stderr, seconds)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.monotonic()
    try:
        r = subprocess.run([sys.executable, "-c", _WRAP, str(MEMORY_GB), *args], cwd=cwd, env=env, check=False,
                           capture_output=True, text=True, errors="replace", timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        return None, "", (exc.stderr or b"").decode(errors="replace") if isinstance(exc.stderr, bytes) else (
            exc.stderr or ""), time.monotonic() - t0
    return r.returncode, r.stdout, r.stderr, time.monotonic() - t0


def _shown_lines(stderr: str) -> list[str]:
    """stderr as a terminal shows it: a progress bar's carriage returns overwrite the line."""
    return [ln.split("\r")[-1].strip() for ln in stderr.split("\n") if ln.split("\r")[-1].strip()]


def _csv_problems(out: Path) -> list[str]:
    problems = []
    if not (out / "summary.csv").exists():
        return [f"no summary.csv in {out}"]
    for f in sorted(out.glob("*.csv")):
        try:
            df = pd.read_csv(f)
        except pd.errors.EmptyDataError:
            problems.append(f"{f.name}: empty file (no header)")
            continue
        num = df.select_dtypes("number")
        if np.isinf(num.to_numpy(dtype=float)).any():
            problems.append(f"{f.name}: inf")
        if f.name == "summary.csv":  # htle.csv has a row per dwell of the window: none when it is empty
            try:
                empty = pd.read_csv(out / "htle.csv").empty
            except (OSError, pd.errors.EmptyDataError):
                empty = False
            problems += [f"summary.csv: {p}" for p in fz.summary_problems(df, empty_window=empty)]
    return problems


def judge_cli(rc, stdout: str, stderr: str, seconds: float, out: Path | None, expect: str = "0|2") -> list[str]:
    """Failures of one command: exit 0 with finite CSVs or exit 2 with one error line."""
    shown = _shown_lines(stderr)
    last = shown[-1][:200] if shown else ""
    if rc is None:
        return [f"timeout after {seconds:.0f} s (last stderr: {last!r})"]
    if "Traceback" in stderr:
        return [f"exit {rc} with a traceback: {last!r}"]
    if rc == 0:
        if expect == "2":
            return ["exit 0, expected 2"]
        return _csv_problems(out) if out is not None else []
    if rc == 2:
        if expect == "0":
            return [f"exit 2, expected 0: {last!r}"]
        if len(shown) != 1 or not shown[0].startswith("gmti-bias: error:"):
            return [f"exit 2 with {len(shown)} stderr lines: {shown[:3]!r}"[:300]]
        if len(shown[0]) > fz.MAX_MESSAGE + 200:
            return [f"exit 2 with a {len(shown[0])}-character error line"]
        return []
    return [f"exit {rc}: {last!r}"]


_CLI_FIXED = (
    "eds1/file/latin1_in_name", "eds1/file/truncated@last_byte", "eds1/file/huge_5000digit_int",
    "eds1/file/huge_400digit_float_key", "eds1/file/huge_hex_seed", "eds1/struct/nested_inline_500_value",
    "eds1/unknown/1MB_key", "eds1/string/targets[0].name:html", "eds1/string/sensors[0].name:1MB",
    "eds1/extreme/latitude=90", "eds1/extreme/relief=100,hills=0", "eds1/extreme/first_dwell=1e6",
    "eds1/extreme/window=one_ulp", "clutter/extreme/false_alarm_density=1",
)


