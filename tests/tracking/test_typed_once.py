"""``TypedOnce``: a kernel typed at its first call only (``core.tracking.typed_once``).

Expected values: the kernel called through numba's dispatcher on the same arguments; the
checked mode must refuse what the unchecked wrapper would misread (another dtype or rank)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from core.tracking.typed_once import TypedOnce


class Pair(NamedTuple):
    a: np.ndarray
    b: np.ndarray


@njit(cache=False)
def _weighted(pair, w, out):  # pragma: no cover - compiled
    """out = pair.a * w + pair.b; returns its sum."""
    for i in range(out.size):
        out[i] = pair.a[i] * w + pair.b[i]
    return out.sum()


def test_later_calls_take_the_first_calls_overload_and_give_the_dispatchers_results(monkeypatch):
    monkeypatch.setattr(TypedOnce, "CHECK", False)
    rng = np.random.default_rng(3)
    call = TypedOnce(_weighted)
    for _ in range(5):  # new arrays of the same types at every call, as the tracker's dwells
        pair, w = Pair(rng.normal(size=7), rng.normal(size=7)), float(rng.normal())
        out, ref = np.empty(7), np.empty(7)
        got = call(pair, w, out)
        assert got == _weighted(pair, w, ref) and np.array_equal(out, ref) and np.isfinite(out).all()
        assert call._entry is not None  # the wrapper, from the first call on
    assert call._entry is _weighted.overloads[call._types].entry_point


def test_the_checked_mode_refuses_another_type_that_the_wrapper_would_misread(monkeypatch):
    monkeypatch.setattr(TypedOnce, "CHECK", True)
    call = TypedOnce(_weighted)
    call(Pair(np.ones(3), np.ones(3)), 2.0, np.empty(3))
    assert call(Pair(np.ones(3), np.zeros(3)), 2.0, np.empty(3)) == 6.0  # the same types: fine
    with pytest.raises(TypeError, match=r"argument\(s\) \[0\]"):
        call(Pair(np.ones(3, np.int64), np.ones(3)), 2.0, np.empty(3))  # another dtype in the bundle
    with pytest.raises(TypeError, match=r"argument\(s\) \[2\]"):
        call(Pair(np.ones(3), np.ones(3)), 2.0, np.empty((3, 1)))  # another rank


def test_a_callee_that_is_not_a_dispatcher_is_called_as_it_is(monkeypatch):
    monkeypatch.setattr(TypedOnce, "CHECK", False)
    seen = []
    call = TypedOnce(lambda *args: seen.append(args) or len(seen))
    assert [call(1, "a"), call(2.0)] == [1, 2] and seen == [(1, "a"), (2.0,)]
