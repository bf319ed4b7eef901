"""The safety net of the architecture issue: a digest of every array the estimation returns.

``python tests/estimation_digest.py`` writes ``tests/data/estimation_digest.json`` from the
code as it is; ``tests/estimation/test_estimation_digest.py`` recomputes the digests and compares them,
so a refactor that changes one bit of one result (oracle, gnn or mht, on the paper file and
its clutter file, two runs each) fails. Rewrite the file only for a change that is meant to
change the numbers, and say so in the commit.

The digests hold to the bit only in the environment they were made in: another NumPy, SciPy,
numba or llvmlite build may round a sine or a sum differently in the last bit (seen: every float
array changed, no count or label did, between the packages of 2026-12-15 and 2026-12-22). The
file records that environment (``environment()``) and the test skips, naming both, where it
differs; to carry the net into a new environment, write the file again from the unchanged
commit it names.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DIGEST_FILE = ROOT / "tests" / "data" / "estimation_digest.json"
SCENARIOS = ("paper_eds1.toml", "paper_eds1_clutter.toml")
ASSOCIATIONS = ("oracle", "gnn", "mht")
RUNS, SEED = 2, 1
ARRAYS = ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "bias_est", "bias_sigma",
          "bias_P", "bias_nees", "bias_nis", "n_fiducials")
SKIP = {"seconds"}  # wall times


def environment() -> dict:
    """The builds the digests depend on: Python, the machine and the numeric packages."""
    from importlib.metadata import version

    out = {"python": platform.python_version(), "machine": platform.machine()}
    out.update({name: version(name) for name in ("numpy", "scipy", "numba", "llvmlite")})
    return out


def digest_value(value):
    """A JSON-able digest: arrays by dtype, shape and the SHA-256 of their bytes."""
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        return {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": hashlib.sha256(a.tobytes()).hexdigest()}
    if dataclasses.is_dataclass(value):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): digest_value(v) for k, v in sorted(value.items()) if k not in SKIP}
    if isinstance(value, (list, tuple)):
        return [digest_value(v) for v in value]
    if isinstance(value, (np.generic, float, int, str, bool)) or value is None:
        return repr(value.item() if isinstance(value, np.generic) else value)
    raise TypeError(f"no digest for {type(value).__name__}")


def digest_case(scenario: str, association: str) -> dict:
    from core import api

    scn = api.load_scenario(ROOT / "scenarios" / scenario)
    scn = api.with_overrides(scn, **{"tracker.association": association})
    est = api.run(scn, api.PAPER_MODES, runs=RUNS, seed=SEED).est
    out = {name: digest_value(getattr(est, name)) for name in ARRAYS}
    out["modes"] = [m.name for m in est.modes]
    out["tracker"] = digest_value(est.tracker)
    return out


def all_digests() -> dict:
    return {f"{s}:{a}": digest_case(s, a) for s in SCENARIOS for a in ASSOCIATIONS}


if __name__ == "__main__":
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    data = {"made_from_commit": commit, "runs": RUNS, "seed": SEED, "modes": "PAPER_MODES",
            "environment": environment(), "cases": all_digests()}
    DIGEST_FILE.parent.mkdir(parents=True, exist_ok=True)
    DIGEST_FILE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {DIGEST_FILE} ({len(data['cases'])} cases) from {commit}", file=sys.stderr)
