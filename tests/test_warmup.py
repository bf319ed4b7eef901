"""The warm-up compile (``core.commands.warmup``, ``gmti-bias compile``): each group reaches the kernels it
is there for, so that compiling the groups side by side leaves them in numba's cache; unknown
groups are refused by name. (``tests/conftest.py`` runs ``compile_kernels`` before the xdist
workers start, so the suite itself runs the cluster path.)"""
from pathlib import Path

import pytest

from checks import run_fresh
from core.commands import warmup

ROOT = Path(__file__).resolve().parents[1]

# the kernels a group is there for: (module, dispatcher); reached means compiled or loaded
REACHED = {
    "basics": [("core.kernels.steps", "bias_step"), ("core.kernels.steps", "road_update"),
               ("core.evaluation.pcrlb", "_advance")],
    # the decoupled engine's parallel steps (the "threads" path: split whatever the size)
    "threads": [("core.kernels.threaded_steps", f"_{step}_chunks")
                for step in ("road_predict", "road_update", "static_predict", "static_update", "bias_step")],
    "tracker": [("core.tracking.dwell", "select_update_manage"), ("core.tracking.dwell", "predict_gate_associate"),
                ("core.tracking.fiducial_phase", "fiducial_phase"), ("core.evaluation.metrics", "gospa_pairs"),
                # the phase-by-phase path's own kernels (tracker.FUSED off: tests/tracking/test_dwell.py and others)
                ("core.tracking.gating", "gate_reports"), ("core.tracking.track_management", "_manage"),
                ("core.tracking.hypotheses", "mht_branch"), ("core.tracking.hypotheses", "gnn_assign")],
    "coupled": [("core.kernels.coupled_steps", "joint_update"), ("core.kernels.coupled_steps", "tracker_updates"),
                ("core.tracking.coupled_fiducials", "coupled_fiducials")],
}


def test_each_group_reaches_its_kernels():
    """In a fresh process (nothing loaded yet), a group's computations give each of its kernels
    a compiled specialisation."""
    code = ("import importlib, json, sys\nfrom core.commands import warmup\n"
            f"reached = {REACHED!r}\nout = {{}}\n"
            "for group, kernels in reached.items():\n"
            "    warmup.warm_group(group)\n"
            "    out[group] = [len(getattr(importlib.import_module(m), f).signatures) for m, f in kernels]\n"
            "print(json.dumps(out))\n")
    r = run_fresh(code, timeout=600)
    import json

    counts = json.loads(r.stdout.strip().splitlines()[-1])
    for group, kernels in REACHED.items():
        assert all(n >= 1 for n in counts[group]), (group, list(zip(kernels, counts[group], strict=True)))


def test_tracker_path_sets_fused_for_the_block_and_restores_it():
    from core.tracking import tracker

    before = tracker.FUSED
    with warmup.tracker_path("phases"):
        assert tracker.FUSED is False
    assert tracker.FUSED is before
    with pytest.raises(RuntimeError), warmup.tracker_path("fused"):  # restored after an error too
        assert tracker.FUSED is True
        tracker.FUSED = "changed"
        raise RuntimeError
    assert tracker.FUSED is before
    with pytest.raises(ValueError, match=r"tracker path 'phase': must be 'fused' or 'phases'"), \
            warmup.tracker_path("phase"):
        pass
    assert tracker.FUSED is before


def test_unknown_groups_are_refused_by_name():
    allowed = "basics, threads, tracker, coupled"
    with pytest.raises(ValueError, match=rf"warm-up group 'tracks': unknown; allowed: {allowed}"):
        warmup.warm_group("tracks")
    with pytest.raises(ValueError, match=r"warm-up group 'x': unknown"):
        warmup.compile_kernels(groups=["tracker", "x"])


def test_no_workers_is_refused_before_a_cluster_starts():
    with pytest.raises(ValueError, match=r"workers 0: must be at least 1"):
        warmup.compile_kernels(workers=0)


def test_compile_bytecode_writes_what_an_import_then_reads(tmp_path):
    """Each module's bytecode lands where Python's import looks for it
    (``importlib.util.cache_from_source``), as an import would write it; a module that does
    not compile gives False and leaves the others written."""
    import importlib.util

    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    for name, text in (("__init__.py", ""), ("a.py", "X = 1\n"), ("sub/__init__.py", ""), ("sub/b.py", "Y = 2\n")):
        (pkg / name).write_text(text)
    assert warmup.compile_bytecode(pkg) is True
    for name in ("__init__.py", "a.py", "sub/b.py"):
        assert Path(importlib.util.cache_from_source(str(pkg / name))).is_file(), name
    (pkg / "bad.py").write_text("def (:\n")
    assert warmup.compile_bytecode(pkg) is False
    assert not Path(importlib.util.cache_from_source(str(pkg / "bad.py"))).exists()
    assert Path(importlib.util.cache_from_source(str(pkg / "a.py"))).is_file()


def test_every_group_runs_in_exactly_one_stage():
    """compile_kernels runs the stages in order; a group in no stage (or in two) would run last (or twice)."""
    staged = [g for stage in warmup.WARMUP_STAGES for g in stage]
    assert sorted(staged) == sorted(warmup.WARMUP_GROUPS)
