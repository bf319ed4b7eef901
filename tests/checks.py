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


def wrap(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
