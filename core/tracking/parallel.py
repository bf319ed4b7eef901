"""How the tracker's compiled phases split the problems (lane x run) over numba's threads.

Each phase that works problem by problem (gating, GNN assignment, MHT branching and global
hypotheses, the slots' predict and update) is a serial kernel over a range of problems
(``_..._problems(b0, b1, ...)``) and a ``parallel=True`` kernel that runs it on ``n_chunks``
chunks of consecutive problems with ``numba.prange``. No problem reads another's arrays, so
the results are the same, bit for bit, for any number of chunks and threads
(``tests/tracking/test_parallel.py``). ``n_chunks`` has no default: every caller passes it, so that each
kernel is compiled once (a compiled ``parallel=True`` kernel costs several seconds more to
compile than its serial body, and an omitted argument would be a second signature). The number of threads is numba's
(``NUMBA_NUM_THREADS``, ``numba.set_num_threads``; the machine's cores by default); the Dask
sweep's local workers run with one each. Initiation's ground location of the new reports
(``initiation.ground_in_chunks``) and their road search (``initiation_roads._near_in_chunks``,
``_rank_in_chunks``) are split the same way, by report.

numba picks its threading layer (TBB, OpenMP, else its own workqueue; ``numba -s`` shows which
are available). The workqueue layer must not be entered by two threads at once; the project
calls the parallel kernels from one thread at a time (the dashboard computes in its one worker
thread, on one numba thread by default: ``app.dashboard.COMPUTE_THREADS``).
"""
from __future__ import annotations

import numba


def thread_chunks(n_items: int) -> int:
    """Chunks to split n_items independent items (problems, reports) into: one per numba
    thread, at most one per item."""
    return max(1, min(int(n_items), numba.get_num_threads()))
