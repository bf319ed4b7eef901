"""The safety net of the refactors: every array the estimation returns, checked two ways.

``python tests/estimation_digest.py`` writes ``tests/data/estimation_digest.json`` (SHA-256 of
every array) and ``tests/data/estimation_reference.npz`` (the float arrays themselves, reduced)
from the code as it is, for the cases below (oracle, gnn and mht, on the paper file and its
clutter file, two runs each), and the paper files' simulated world. Rewrite them only for a
change that is meant to change the numbers, and say so in the commit.

``tests/estimation/test_estimation_digest.py`` recomputes the cases and compares them:

* **bit for bit** where the machine that wrote the files runs the test: same packages (Python,
  NumPy, SciPy, numba, llvmlite) and same processor (``processor()``: its model, the CPU name
  and feature flags numba compiles for, the OpenBLAS kernels NumPy and SciPy dispatch to, the
  SIMD extensions NumPy dispatches to). A change of one bit of one result fails.
* **within a measured tolerance** everywhere the packages are the same: every integer, boolean
  and text result exactly (counts, labels, track validity, association decisions), every float
  array at every ``SAMPLE_STRIDE``-th dwell (``sample``) and its RMS over all other axes at
  every dwell (``rms_t``), to ``TOLERANCE`` of its scale (``compare_float``).

Why two: the last bits of a float are the build's and the processor's. Between two x86-64
machines with the same packages the oracle's time-averaged RMS HTLE moved by 7e-9 relative
(issue 24: an Intel-made digest on an AMD EPYC). On this project's machine the causes were
measured by re-running the cases under emulated builds (``python tests/estimation_digest.py
--builds`` prints the figures): OpenBLAS's kernel (``OPENBLAS_CORETYPE``) and glibc's math
kernels (``GLIBC_TUNABLES`` masking AVX/FMA) move the float arrays by up to 2.4e-10 of their
scale; numba's target CPU (``NUMBA_CPU_NAME=generic``) and NumPy's SIMD dispatch
(``NPY_DISABLE_CPU_FEATURES``) moved nothing. ``TOLERANCE`` is 100 times the largest spread
measured, so that a machine whose kernels differ more than the emulated ones still passes.

What the tolerance still catches (``tests/estimation/test_estimation_digest.py``, the two
deliberate-change tests): a one-line change of a gate, and a change of an estimator constant
down to ~1e-6 relative. A change of one ulp of a constant moves the results by ~1e-16 of their
scale, below what two machines' builds already differ by: only the bit-for-bit check, on the
machine that wrote the files, sees it.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DIGEST_FILE = ROOT / "tests" / "data" / "estimation_digest.json"
REFERENCE_FILE = ROOT / "tests" / "data" / "estimation_reference.npz"
SCENARIOS = ("paper_eds1.toml", "paper_eds1_clutter.toml")
ASSOCIATIONS = ("oracle", "gnn", "mht")
RUNS, SEED = 2, 1
ARRAYS = ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "bias_est", "bias_sigma",
          "bias_P", "bias_nees", "bias_nis", "n_fiducials")
SKIP = {"seconds"}  # wall times
WORLD_ARRAYS = ("truth_en_m", "truth_ven_mps", "truth_ecef", "truth_vel_ecef", "truth_lla", "sensor_ecef",
                "dwell_t_s")
"""The simulated world's arrays (``World``) that the world checks cover."""

SAMPLE_STRIDE = 16
"""Every 16th dwell of each float array is stored whole (53 of 833 dwells; 1.4 MB in all)."""
TOLERANCE = 3e-8
"""Largest allowed |got - stored| / scale of a float array: the largest spread measured over the
emulated builds, 2.4e-10 (``--builds``, 2026-12-24: bias_nees, paper_eds1_clutter gnn, at every
OpenBLAS kernel other than Haswell's and with glibc's AVX/FMA masked), times 100, rounded up."""

BUILDS = {
    "openblas_nehalem": {"OPENBLAS_CORETYPE": "Nehalem"},
    "openblas_sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "openblas_zen": {"OPENBLAS_CORETYPE": "Zen"},
    "glibc_no_avx_fma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"},
    "numba_generic_cpu": {"NUMBA_CPU_NAME": "generic"},
    "numpy_no_simd_dispatch": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"},
    "all_baseline": {"OPENBLAS_CORETYPE": "Prescott", "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4",
                     "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX", "NUMBA_CPU_NAME": "generic"},
}
"""Emulated builds of the same packages on this machine (environment variables each sets)."""


def environment() -> dict:
    """The builds the digests depend on: Python, the machine's architecture and the numeric packages."""
    from importlib.metadata import version

    out = {"python": platform.python_version(), "machine": platform.machine()}
    out.update({name: version(name) for name in ("numpy", "scipy", "numba", "llvmlite")})
    return out


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _openblas_cores() -> dict:
    """The OpenBLAS kernel set NumPy's and SciPy's bundled libraries chose on this processor."""
    import ctypes
    import glob

    import numpy
    import scipy

    out = {}
    for pkg in (numpy, scipy):
        libs = sorted(glob.glob(str(Path(pkg.__path__[0]).parent / f"{pkg.__name__}.libs" / "*openblas*")))
        for lib in libs:
            try:
                handle = ctypes.CDLL(lib)
            except OSError:
                continue
            for fn in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
                f = getattr(handle, fn, None)
                if f is not None:
                    f.restype = ctypes.c_char_p
                    out[pkg.__name__] = f().decode()
                    break
    return out


def processor() -> dict:
    """What the last bits depend on beyond the packages: the processor's model, the C library
    (its math kernels), the CPU and the feature flags numba compiles for, OpenBLAS's kernels and
    NumPy's SIMD dispatch."""
    import llvmlite.binding as ll
    from numpy._core._multiarray_umath import __cpu_features__

    features = ll.get_host_cpu_features().flatten()
    return {"model": _cpu_model(), "libc": "-".join(platform.libc_ver()), "numba_cpu": ll.get_host_cpu_name(),
            "numba_features_sha256": hashlib.sha256(features.encode()).hexdigest()[:16],
            "openblas": _openblas_cores(),
            "numpy_simd": sorted(k for k, v in __cpu_features__.items() if v)}


def flatten(prefix: str, value, out: dict) -> dict:
    """name -> array or text for every result under value (dataclasses and dicts by dotted names)."""
    if isinstance(value, np.ndarray):
        out[prefix] = np.ascontiguousarray(value)
    elif dataclasses.is_dataclass(value):
        flatten(prefix, {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}, out)
    elif isinstance(value, dict):
        for k, v in sorted(value.items()):
            if k not in SKIP:
                flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, (list, tuple)):
        out[prefix] = repr([v.item() if isinstance(v, np.generic) else v for v in value])
    elif isinstance(value, (np.generic, float, int, str, bool)) or value is None:
        out[prefix] = repr(value.item() if isinstance(value, np.generic) else value)
    else:
        raise TypeError(f"{prefix}: no digest for {type(value).__name__}")
    return out


def sha(value) -> str:
    if isinstance(value, np.ndarray):
        return f"{value.dtype.str}{list(value.shape)}:{hashlib.sha256(value.tobytes()).hexdigest()}"
    return value


def case_results(scenario: str, association: str) -> dict:
    """Every result of one case: name -> array (or text)."""
    from core import api

    scn = api.load_scenario(ROOT / "scenarios" / scenario)
    scn = api.with_overrides(scn, **{"tracker.association": association})
    est = api.run(scn, api.PAPER_MODES, runs=RUNS, seed=SEED).est
    out = flatten("", {name: getattr(est, name) for name in ARRAYS}, {})
    out["modes"] = repr([m.name for m in est.modes])
    return flatten("tracker", est.tracker, out)


def world_results(scenario: str) -> dict:
    from core import api

    w = api.prepare(api.load_scenario(ROOT / "scenarios" / scenario))
    return {name: np.ascontiguousarray(getattr(w, name)) for name in WORLD_ARRAYS}


def is_float(value) -> bool:
    return isinstance(value, np.ndarray) and value.dtype.kind in "fc"


def reduce_float(a: np.ndarray) -> dict:
    """What the tolerance check stores of a float array: every SAMPLE_STRIDE-th row along its
    first axis (dwells, for the estimation's arrays) and the RMS of each row over the finite
    entries of all other axes (NaN for a row with none)."""
    a = np.asarray(a, dtype=float)
    rows = a.reshape(a.shape[0], -1) if a.ndim else a.reshape(1, 1)
    finite = np.isfinite(rows)
    n = finite.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.where(finite, rows, 0.0).__pow__(2).sum(axis=1) / n)
    return {"sample": a[::SAMPLE_STRIDE] if a.ndim else a, "rms_t": np.where(n > 0, rms, np.nan)}


def component_scale(want: np.ndarray) -> np.ndarray:
    """The scale a difference is measured against: max |want| over every axis but the trailing
    component axes (those of size <= 5, at most two: e/n, the five biases, a 5x5 or 2x2
    covariance), so that metres and radians are each measured in their own units."""
    k = 0
    while k < min(2, want.ndim - 1) and want.shape[want.ndim - 1 - k] <= 5:
        k += 1
    lead = tuple(range(want.ndim - k))
    mag = np.where(np.isfinite(want), np.abs(want), 0.0)
    return mag.max(axis=lead, keepdims=True) if lead else mag


def compare_float(got: np.ndarray, want_reduced: dict) -> tuple[float, str]:
    """(largest |got - want| / scale over the sample and the per-dwell RMS, what it was), inf
    where shapes or the positions of NaN and inf differ."""
    have = reduce_float(got)
    worst, what = 0.0, "equal"
    for part in ("sample", "rms_t"):
        g, w = np.asarray(have[part]), np.asarray(want_reduced[part])
        if g.shape != w.shape:
            return np.inf, f"{part}: shape {g.shape}, stored {w.shape}"
        fin = np.isfinite(w)
        if not np.array_equal(fin, np.isfinite(g)) or not np.array_equal(g[~fin], w[~fin], equal_nan=True):
            return np.inf, f"{part}: NaN or inf at other places"
        scale = component_scale(w) if part == "sample" else np.nanmax(np.abs(w), initial=0.0)
        scale = np.broadcast_to(scale, w.shape)
        d = np.abs(np.where(fin, g - w, 0.0))
        if (d[scale == 0] > 0).any():
            return np.inf, f"{part}: nonzero where the stored array is zero throughout"
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(scale > 0, d / scale, 0.0)
        if r.size and r.max() > worst:
            i = np.unravel_index(int(np.argmax(r)), r.shape)
            worst, what = float(r.max()), f"{part}{list(map(int, i))}: {g[i]!r} vs stored {w[i]!r}"
    return worst, what


def compare(got: dict, want_sha: dict, want_reduced: dict, tolerance: float = TOLERANCE) -> list[str]:
    """What differs beyond the tolerance: names of results missing or added, non-float results
    not equal to the bit, float arrays beyond ``tolerance`` of their scale."""
    bad = [f"{k}: missing" for k in want_sha if k not in got] + [f"{k}: new" for k in got if k not in want_sha]
    for k, v in got.items():
        if k not in want_sha:
            continue
        if is_float(v) and k in want_reduced:
            err, what = compare_float(v, want_reduced[k])
            if not err <= tolerance:
                bad.append(f"{k}: {err:.2e} of its scale > {tolerance:.0e} ({what})")
        elif sha(v) != want_sha[k]:
            bad.append(f"{k}: {v if isinstance(v, str) else 'array'} changed")
    return bad


def changed_bits(got: dict, want_sha: dict) -> list[str]:
    return [k for k in sorted(set(got) | set(want_sha)) if k not in got or sha(got[k]) != want_sha.get(k)]


def load() -> tuple[dict, dict]:
    """The stored digest (JSON) and the reduced float arrays: {key: {name: {"sample", "rms_t"}}}."""
    data = json.loads(DIGEST_FILE.read_text())
    reduced: dict = {}
    with np.load(REFERENCE_FILE) as z:
        for name in z.files:
            key, result, part = name.split("|")
            reduced.setdefault(key, {}).setdefault(result, {})[part] = z[name]
    return data, reduced


def all_results() -> dict:
    out = {f"{s}:{a}": case_results(s, a) for s in SCENARIOS for a in ASSOCIATIONS}
    out.update({f"world:{s}": world_results(s) for s in SCENARIOS})
    return out


def write() -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    results = all_results()
    data = {"made_from_commit": commit, "runs": RUNS, "seed": SEED, "modes": "PAPER_MODES",
            "environment": environment(), "processor": processor(), "sample_stride": SAMPLE_STRIDE,
            "cases": {key: {k: sha(v) for k, v in res.items()} for key, res in results.items()}}
    arrays = {f"{key}|{k}|{part}": a for key, res in results.items() for k, v in res.items() if is_float(v)
              for part, a in reduce_float(v).items()}
    DIGEST_FILE.parent.mkdir(parents=True, exist_ok=True)
    DIGEST_FILE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    np.savez_compressed(REFERENCE_FILE, **arrays)
    print(f"wrote {DIGEST_FILE.name} and {REFERENCE_FILE.name} ({len(results)} cases) from {commit}", file=sys.stderr)


def builds_spread() -> dict:
    """Re-run every case under each emulated build (``BUILDS``) in a subprocess and measure the
    largest |build - this| / scale per result name (``compare_float``)."""
    import tempfile

    here = {key: {k: reduce_float(v) for k, v in res.items() if is_float(v)} for key, res in all_results().items()}
    spread: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for build, env in BUILDS.items():
            out = Path(tmp) / f"{build}.npz"
            subprocess.run([sys.executable, __file__, "--dump", str(out)], env={**os.environ, **env}, check=True,
                           cwd=ROOT)
            with np.load(out) as z:
                for name in z.files:
                    key, k = name.split("|")
                    err, what = compare_float(z[name], here[key][k])
                    top = spread.setdefault(k, (0.0, ""))
                    if err > top[0]:
                        spread[k] = (err, f"{key} {build}: {what}")
    return spread


def dump(path: str) -> None:
    """Every float result of every case, whole, into one .npz (``builds_spread``'s subprocesses)."""
    np.savez(path, **{f"{key}|{k}": v for key, res in all_results().items() for k, v in res.items() if is_float(v)})


if __name__ == "__main__":
    if sys.argv[1:2] == ["--dump"]:
        dump(sys.argv[2])
    elif "--builds" in sys.argv[1:]:
        for k, (err, what) in sorted(builds_spread().items(), key=lambda kv: -kv[1][0]):
            print(f"{err:9.2e}  {k:32s} {what}")
    else:
        write()
