"""Comparison helpers shared by the tests: every comparison also asserts no NaN."""
import numpy as np


def assert_close(actual, expected, rtol=0.0, atol=0.0):
    actual = np.asarray(actual)
    assert not np.any(np.isnan(actual)), "result contains NaN"
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=atol)


def assert_close_scaled(actual, expected, rel):
    """|actual - expected| <= rel * max|expected| (entrywise, scale of the whole array)."""
    actual = np.asarray(actual)
    expected = np.asarray(expected)
    assert not np.any(np.isnan(actual)), "result contains NaN"
    scale = max(np.max(np.abs(expected)), 1e-300)
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=rel * scale)


def assert_est_arrays_match(fast, ref, rel) -> int:
    """Every array of ``ref.est`` (a dataclass of results) against ``fast.est``: integer and boolean
    arrays equal, float arrays NaN where the other is and within ``rel`` of the array's largest
    magnitude elsewhere. Returns the number of float arrays compared."""
    import dataclasses

    checked = 0
    for f in dataclasses.fields(ref.est):
        a, b = getattr(fast.est, f.name), getattr(ref.est, f.name)
        if not isinstance(b, np.ndarray):
            continue
        if b.dtype.kind in "biu":
            assert np.array_equal(a, b), f.name
            continue
        assert np.array_equal(np.isnan(a), np.isnan(b)), f.name
        ok = ~np.isnan(b)
        if not ok.any():
            continue
        scale = max(np.max(np.abs(b[ok])), 1e-300)
        assert np.max(np.abs(a[ok] - b[ok])) <= rel * scale, (f.name, np.max(np.abs(a[ok] - b[ok])) / scale)
        checked += 1
    return checked


def wrap(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def run_fresh(code: str, timeout: float = 300.0):
    """Run ``code`` in a fresh Python process (nothing imported yet) from the repository root;
    assert it exits 0 (the failure shows the tail of its stderr) and return the completed process."""
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1], capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def result_arrays(obj, prefix="est"):
    """Every array of a result, by dotted name: the arrays of ``obj`` and, recursively, of its
    dataclass fields and NamedTuple fields (for comparing two runs' whole results)."""
    import dataclasses

    out = {}
    if isinstance(obj, np.ndarray):
        out[prefix] = obj
    elif dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            out.update(result_arrays(getattr(obj, f.name), f"{prefix}.{f.name}"))
    elif isinstance(obj, tuple) and hasattr(obj, "_fields"):
        for f in obj._fields:
            out.update(result_arrays(getattr(obj, f), f"{prefix}.{f}"))
    return out
