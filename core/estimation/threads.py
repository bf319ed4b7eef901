"""An estimation on more than one Python thread: its dwell loops side by side.

``core.api.estimate`` runs each estimator kind (the coupled estimator, the consider filter, the
paper's decoupled bias EKF) in a dwell loop of its own. With ``threads`` > 1 (the oracle
association only) those loops run at once, one job per thread, and when there are fewer kinds
than threads each kind's Monte-Carlo runs are cut into consecutive slices, one loop per slice.
The compiled steps release the GIL (``nogil=True``), so the jobs overlap where they compute;
their Python per dwell still takes turns.

Nothing changes a number: a run's measurements are drawn before the cut (``simulate`` draws
every run from one generator), no run reads another's arrays, and the slices' results are put
back in run order (``merge_runs``), bit for bit the serial result
(``tests/estimation/test_threads.py``).

Two threads must not enter numba's workqueue threading layer at once (``core.tracking.parallel``):
the jobs run side by side only under a layer that allows it (OpenMP or TBB, ``side_by_side_safe``),
else one after the other.
"""
from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

import numba
import numpy as np

from core.estimation.results import EstimationResult

RUN_AXIS = {"survey_en_m": 0}
"""The run axis of each field of the measurements (``core.simulation.Measurements``): 1, the
axis after the dwells, unless named here."""

COVARIANCE_FIELDS = ("track_P_en", "manoeuvre_prob", "bias_P")
"""The ``EstimationResult`` fields kept for the first Rc = min(covariance_runs, R) runs only."""

RUN_FIELDS = ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "bias_est", "bias_sigma",
              "bias_P", "bias_nees", "bias_nis", "n_fiducials", "track_nees", "track_nees_position")
"""The ``EstimationResult`` arrays, each (K, L, R or Rc, ...): run axis 2."""


def side_by_side_safe() -> bool:
    """True when numba's threading layer may be entered by two threads at once (OpenMP, TBB).
    Before any parallel kernel has run, numba has chosen no layer yet: False."""
    try:
        return numba.threading_layer() in ("omp", "tbb")
    except ValueError:
        return False


def run_slices(n_runs: int, parts: int) -> list[tuple[int, int]]:
    """[start, stop) of ``parts`` consecutive slices of the runs, as even as they go (at most
    one per run)."""
    parts = max(1, min(int(parts), int(n_runs)))
    edges = np.linspace(0, n_runs, parts + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def measurements_of_runs(meas, start: int, stop: int):
    """The measurements (``core.simulation.Measurements``) of runs [start, stop) (views, no copy)."""
    cut = {}
    for f in dataclasses.fields(meas):
        a = getattr(meas, f.name)
        axis = RUN_AXIS.get(f.name, 1)
        cut[f.name] = a[(slice(None),) * axis + (slice(start, stop),)]
    return dataclasses.replace(meas, **cut)


def merge_runs(parts: list[EstimationResult], covariance_runs: int) -> EstimationResult:
    """One result from the results of consecutive run slices (the same modes, in run order);
    the covariance fields of the first min(covariance_runs, R) runs."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    n_runs = sum(p.track_en.shape[2] for p in parts)
    Rc = min(covariance_runs, n_runs)
    arrays = {}
    for f in RUN_FIELDS:
        joined = np.concatenate([getattr(p, f) for p in parts], axis=2)
        arrays[f] = joined[:, :, :Rc] if f in COVARIANCE_FIELDS else joined
    seconds: dict = {}
    for p in parts:
        for key, v in p.seconds.items():
            seconds[key] = seconds.get(key, 0.0) + v
    return EstimationResult(modes=first.modes, seconds=seconds, tracker=None, **arrays)


class _Progress:
    """The jobs' progress callbacks, summed into the caller's ``progress(done, total)``; once
    one job fails (a Superseded from the caller's check included), every other stops at its
    next call."""

    def __init__(self, progress, n_jobs: int):
        self.progress, self.done, self.total = progress, [0] * n_jobs, [0] * n_jobs
        self.failed = threading.Event()
        self._lock = threading.Lock()

    def of(self, job: int):
        def report(done, total):
            if self.failed.is_set():
                raise _Stopped
            with self._lock:
                self.done[job], self.total[job] = done, total
                done_all, total_all = sum(self.done), sum(self.total)
            if self.progress is not None and all(self.total):
                self.progress(done_all, total_all)
        return report


class _Stopped(Exception):
    """A job stopped because another failed (the other's exception is the one raised)."""


def run_side_by_side(jobs: list[Callable], threads: int, progress=None) -> list:
    """Run ``job(progress)`` for each job, ``threads`` at a time, each on a thread with the
    caller's numba thread count; returns their results in order. The first exception a job
    raises is raised here, after every job has stopped."""
    n_numba = numba.get_num_threads()
    track = _Progress(progress, len(jobs))
    results: list = [None] * len(jobs)
    errors: list = []
    next_job = iter(range(len(jobs)))
    take = threading.Lock()

    def worker():
        numba.set_num_threads(n_numba)  # numba's setting is per thread
        while True:
            with take:
                i = next(next_job, None)
            if i is None or track.failed.is_set():
                return
            try:
                results[i] = jobs[i](track.of(i))
            except _Stopped:
                return
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                errors.append(exc)
                track.failed.set()
                return

    pool = [threading.Thread(target=worker, name=f"estimate-{i}", daemon=True)
            for i in range(max(1, min(threads, len(jobs))))]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    if errors:
        raise errors[0]
    return results
