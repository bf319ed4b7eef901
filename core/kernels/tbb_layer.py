"""numba's threading layer: Intel TBB where the ``tbb`` package is installed.

numba runs its ``parallel=True`` kernels on the first threading layer it can load, in the order
TBB, OpenMP, its own workqueue. The ``tbb`` wheel from PyPI puts ``libtbb.so.12`` in the
environment's ``lib/`` folder, which the dynamic loader does not search, so numba's TBB layer
fails to load ("libtbb.so.12: cannot open shared object file") and numba takes GNU OpenMP.
``load_tbb`` loads the library by its path, once, before numba looks for a layer; numba's TBB
layer then finds it already loaded and numba takes it.

Why TBB: the tracker enters a parallel kernel several times per dwell, with serial Python
between. OpenMP's waiting threads either spin, which starves a second numba process on the same
cores (two test workers, the dashboard beside a command-line run: twenty-fold slower each,
``core/__init__.py``), or sleep (``OMP_WAIT_POLICY=passive``, the project's setting), and every
parallel kernel then pays for waking them. TBB's workers spin briefly, yield, then sleep: one
process runs about as fast as with spinning OpenMP threads, and two side by side do not starve
(``gmti-bias bench``, "two command-line runs at once"; docs/speed.md). Results do not depend on
the layer: every parallel kernel splits its items into a fixed number of chunks, each chunk its
own (``core/tracking/parallel.py``).

A user's ``NUMBA_THREADING_LAYER`` other than ``tbb`` or ``default`` is kept, and nothing is
loaded. Tests: tests/kernels/test_tbb_layer.py.
"""
from __future__ import annotations

import os
import site
import sys
from pathlib import Path

LIBRARY = "libtbb.so.12"
"""The TBB runtime numba's TBB layer links against (oneTBB 2021 and later, soname 12)."""


def tbb_library_candidates() -> list[Path]:
    """Where ``pip install tbb`` puts ``LIBRARY``: the environment's ``lib/`` (a venv, a
    system-wide install), then the user's (``pip install --user``)."""
    return [Path(sys.prefix) / "lib" / LIBRARY, Path(site.getuserbase()) / "lib" / LIBRARY]


def load_tbb() -> Path | None:
    """Load the TBB runtime (``ctypes``, globally) so that numba can take its TBB layer; the path
    loaded, or None where no candidate exists, it fails to load, the platform is not Linux, or
    the user chose another layer (``NUMBA_THREADING_LAYER``)."""
    if not sys.platform.startswith("linux"):
        return None
    if os.environ.get("NUMBA_THREADING_LAYER", "default").lower() not in ("default", "tbb"):
        return None
    for path in tbb_library_candidates():
        if path.is_file():
            import ctypes

            try:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
            except OSError:
                continue
            return path
    return None
