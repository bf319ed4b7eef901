"""A compiled kernel that the tracker calls at every dwell with arguments of the same types,
typed once.

numba's dispatcher types every argument of every call to pick the compiled overload: about
0.5 us per array inside a NamedTuple bundle, 20-45 us for each of the tracker's per-dwell calls,
which pass the pool's arrays in bundles (``dwell.predict_gate_associate``,
``dwell.select_update_manage``, ``initiation.initiate_reports``, ``fiducial_phase.fiducial_phase``,
``truth._record_dwell``); at one
run, as the dashboard's preview computes, that is as much as the kernels' own work.
``TypedOnce`` makes the first call through the dispatcher (typing, loading or compiling the
overload), then calls that overload's compiled wrapper directly (numba's ``entry_point``: it
unboxes the arguments as the overload's types say, and skips the typing); no-op kernels with
the tracker's arguments, dispatcher against wrapper: 20 -> 5 us, 31 -> 11 us, 55 -> 8 us and
44 -> 12 us.

The wrapper does not check the arguments: one of another type than at the first call (another
dtype, number of dimensions or layout) would be read as the first's. The tracker's arguments
cannot change type: each is one of the pool's arrays (allocated once), an array made the same
way at every dwell (``np.empty`` of a fixed dtype and rank, ``np.ascontiguousarray``), a view
of the same kind of the world's arrays, or a number of one kind. ``TypedOnce.CHECK`` (on in the
tracking tests, ``tests/tracking/conftest.py``) types every call as the dispatcher would and
raises TypeError where the types differ from the first call's. A callee that is not a numba
dispatcher (a test's wrapper), or an overload the dispatcher picked by converting a type, is
called as it is, every time.
"""
from __future__ import annotations


class TypedOnce:
    """``kernel(*args)``, typed at the first call only (module docstring); one per caller whose
    arguments keep their types (a tracker's per-dwell call)."""

    CHECK = False
    """Type every call and raise TypeError where its types differ from the first call's (tests)."""

    def __init__(self, kernel):
        self.kernel = kernel
        self._types = None  # the first call's numba types
        self._entry = None  # their overload's compiled wrapper; None: call the kernel itself

    def __call__(self, *args):
        if self._entry is not None and not TypedOnce.CHECK:
            return self._entry(*args)
        if self._types is None:  # the first call: through the dispatcher
            out = self.kernel(*args)
            typeof, overloads = getattr(self.kernel, "typeof_pyval", None), getattr(self.kernel, "overloads", None)
            if typeof is None or overloads is None:
                self._types = ()
                return out
            self._types = tuple(typeof(a) for a in args)
            compiled = overloads.get(self._types)
            self._entry = getattr(compiled, "entry_point", None)
            return out
        if self._entry is None:
            return self.kernel(*args)
        types = tuple(self.kernel.typeof_pyval(a) for a in args)
        if types != self._types:
            wrong = [i for i in range(max(len(types), len(self._types)))
                     if i >= min(len(types), len(self._types)) or types[i] != self._types[i]]
            raise TypeError(f"{self.kernel}: argument(s) {wrong} not of the first call's types "
                            f"({len(types)} arguments, the first call {len(self._types)})")
        return self._entry(*args)
