"""GMTI sensor-bias estimation: the library. Its facade is ``core.api``; the names it exports
are also reachable here (``core.run``, ``core.load_scenario``, ...), imported on first use so
that ``import core.scenario`` stays light."""
from __future__ import annotations

import importlib
import os

from core.kernels import cache_folder as _kernel_cache
from core.kernels import tbb_layer as _tbb_layer

# numba runs its parallel kernels on GNU OpenMP here (its "omp" threading layer), whose waiting
# threads spin. Two processes spinning on the same cores (the dashboard beside a command-line run,
# two test workers, Dask workers) slowed each other twenty-fold: one mht run of the fuzz suite's
# dense-clutter case took 1.2-1.5 s alone and 39 s each with two at once, 1.5 s each with sleeping
# waiters (README, "Speed"). Waiting threads sleep unless the user chose otherwise; libgomp reads
# this when it loads, at numba's first parallel kernel, so it is set before anything imports numba.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

# Where the tbb package is installed (a dependency on Linux x86-64), numba takes Intel TBB as its
# threading layer instead: its workers spin briefly, then sleep, so one process runs its parallel
# kernels without waking sleeping threads each time and two processes do not starve each other
# (core/kernels/tbb_layer.py). The waiting policy above is then for OpenMP where TBB is missing.
_tbb_layer.load_tbb()

# numba checks a cached kernel against its own file only, so a kernel keeps a changed callee's old
# code; the cache folder is keyed by every kernel source instead (core/kernels/cache_folder.py).
# Set before anything of the project imports numba (numba reads it at its import; a process that
# imported numba before core keeps numba's per-file cache). numba's configuration is not reloaded
# here: a reload also re-reads NUMBA_NUM_THREADS, which a Dask worker receives after its import of
# numba, and numba refuses a new thread count once its threads run ("Cannot set
# NUMBA_NUM_THREADS to a different value once the threads have been launched", measured in
# gmti-bias compile's workers).
_kernel_cache.use_kernel_cache()


def __getattr__(name: str):
    api = importlib.import_module("core.api")
    if name in api.__all__:
        return getattr(api, name)
    raise AttributeError(f"module 'core' has no attribute {name!r}")


def __dir__():
    api = importlib.import_module("core.api")
    return sorted(set(globals()) | set(api.__all__))
