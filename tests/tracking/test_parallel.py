"""The tracker's phases split over numba's threads (``core.tracking.parallel``) give the same
results, bit for bit, however the problems are chunked, and their kernels are cached on disk.

Expected values: the same run with every phase serial (one chunk). The chunked run uses more
chunks than problems allow evenly (uneven chunks, more chunks than this machine's threads), so
a phase that read or wrote another chunk's problem would differ.
"""
from __future__ import annotations

import numpy as np
import pytest

from checks import result_arrays
from core import api
from core.tracking import (
    dwell,
    gating,
    hypotheses,
    initiation,
    initiation_roads,
    pool,
    track_management,
    tracker,
    truth,
)

MODULES = (gating, hypotheses, initiation, pool, track_management, tracker, truth)
"""The modules whose compiled phases take ``thread_chunks``'s split."""

PARALLEL_KERNELS = (dwell.predict_gate_associate, dwell.select_update_manage, initiation.locate, truth._record_dwell)
"""The kernels with a parallel loop the tracker's runs call (``initiation.locate`` calls
``ground_in_chunks``; with ``tracker.FUSED`` the dwell's phases 1-6 are the two of ``dwell``)."""
PHASE_KERNELS = (gating.gate_reports, hypotheses.gnn_assign, hypotheses.mht_branch, hypotheses.mht_select,
                 initiation_roads.nearest_roads, initiation_roads.rank_roads,
                 pool._predict_active, pool._update_active, hypotheses.copy_branches, track_management._manage)
"""The parallel kernels of the phase-by-phase path (``tracker.FUSED`` off)."""


def _run(monkeypatch, chunks, association):
    for module in MODULES:
        monkeypatch.setattr(module, "thread_chunks", chunks)
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                             **{"tracker.association": association, "time.end_s": 600.0})
    return result_arrays(api.run(scn, ("bias_comp", "surveyed", "tracks"), runs=3, seed=2).est)


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("association", ["gnn", "mht"])
def test_chunked_phases_give_the_serial_result_bit_for_bit(monkeypatch, association, fused):
    monkeypatch.setattr(tracker, "FUSED", fused)
    serial = _run(monkeypatch, lambda n: 1, association)
    chunked = _run(monkeypatch, lambda n: max(1, min(int(n), 4)), association)  # 9 problems: 2, 2, 2, 3
    assert serial.keys() == chunked.keys() and len(serial) > 30
    differ = [k for k in serial if not np.array_equal(serial[k], chunked[k], equal_nan=True)]
    assert not differ, differ
    assert np.isfinite(serial["est.track_en"]).any()  # the run did track


@pytest.mark.parametrize("fused", [True, False])
def test_parallel_kernels_are_cached_on_disk(monkeypatch, fused):
    """Each parallel kernel's compiled code loads from numba's cache (a kernel that cannot be
    cached, e.g. one calling ``numba.get_num_threads`` inside, would be compiled again by every
    process: seconds at each start of the command line or the dashboard)."""
    monkeypatch.setattr(tracker, "FUSED", fused)
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                             **{"tracker.association": "mht", "time.end_s": 500.0})
    api.run(scn, ("bias_comp",), runs=1, seed=1)
    gnn = api.with_overrides(scn, **{"tracker.association": "gnn"})
    api.run(gnn, ("bias_comp",), runs=1, seed=1)
    for kernel in PARALLEL_KERNELS if fused else PHASE_KERNELS:
        assert kernel.overloads, f"{kernel.__name__}: not called by the runs"
        for sig in kernel.overloads:
            assert kernel._cache.load_overload(sig, kernel.targetctx) is not None, \
                f"{kernel.__name__}{sig}: not in numba's cache"


@pytest.mark.parametrize("given, expected", [(None, "passive"), ("active", "active")])
def test_openmp_waiters_sleep_unless_the_user_chose(given, expected):
    """``import core`` sets OMP_WAIT_POLICY=passive before numba's OpenMP layer loads, and keeps a
    value the user gave. Why (``gmti-bias bench``, "two command-line runs at once"): with spinning
    waiters two mht runs side by side took 37 s where one alone took 2 s; sleeping, 2.5 s."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if given is not None:
        env["OMP_WAIT_POLICY"] = given
    code = "import os, core; print(os.environ['OMP_WAIT_POLICY'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == expected
