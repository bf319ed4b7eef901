"""The Dask tasks of a sweep (``gmti-bias sweep``): a point in one task (``run_point``), or its
runs split over several (issue 28 item 5).

A point of R runs with R > ``runs_per_task`` runs as ``ceil(R / runs_per_task)`` chunk tasks of
near-equal size (``run_chunks``) and one merge task that takes their results. The numbers are
those of one task, ``api.run(scn, modes, runs=R, seed=seed)``:

* the seeds: ``api.run`` draws every run's random numbers at once from ``default_rng(seed)``
  (``core.simulation.simulate``; run r's draws depend on R, not only on r). A chunk therefore
  draws the point's R runs as ``api.run`` does (``simulation.draw``: the generator's part,
  0.6 s for 400 runs of the paper file) and computes the measurements of its runs [a, b) only
  (``simulation.measured``, the measurement function per (dwell, run, target): 1.4 s for the
  400 runs, now spread over the chunks): run r's measurements are the same whatever the split.
  The draw is kept in the worker (``_DRAWS``, the last few points), so a worker draws a point
  once for all its chunks and the merge;
* the estimation: every run is estimated on its own (the engine's and the tracker's arrays
  are per run; tests/test_sweep.py checks a chunk against the runs of the whole, bit for bit);
* the merge: the chunks' per-run arrays are put back side by side in run order
  (``merge_runs``), and the summary is computed from them as one task computes it
  (``core.evaluation.results.Results.summary``): the means over runs and the bootstrap
  intervals come from the merged per-run values, never from the chunks' own figures.

The chunks also compute the summary's per-run figures for their runs, which the merge would
otherwise compute alone while the other workers wait (``chunk_figures``): the HTLE (elementwise
per run, so the chunks' side by side are the whole's to the bit), the oracle's GOSPA (per run,
at the dwells the whole point's result evaluates it at) and, in the chunk of run 0, the bound
(``Results.pcrlb``: from the point's first ``PCRLB_MAX_RUNS`` runs of the one draw). The merge
presets them in its result (``preset_figures``) and computes the rest -- the means over runs,
the bootstrap, the consistency shares -- from the merged per-run values.

The chunks send the estimation's arrays that the summary reads (``CHUNK_FIELDS``); those it
does not read (``UNSENT_FIELDS``: the positions, whose HTLE is sent instead, velocities, bias
estimates and NIS, more than half of the bytes) stay in the worker and are NaN placeholders in
the merged result, which makes only the summary (tests/test_sweep.py compares it bit for bit
with one task's, so a summary that came to read one of them would fail there). Of the
per-target arrays the summary reads only some targets' columns (``TARGET_COLUMNS``: the track
NEES of the movers, the HTLE of the reported targets; 3 of the paper file's 8 targets): the
chunks send those columns, and the merge puts them back into arrays of every target, NaN in
the others. A chunk of 100 runs of the paper file's 4 modes pickles to 48 MB (was 88 MB): on
2 workers, 96 MB reach the merge from the other worker instead of 176 MB.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import threading
import time
from collections import OrderedDict

import numpy as np

from core import api
from core.budget import check_coupled
from core.estimation.results import EstimationResult, GospaSeries, TrackerResult, TrackView
from core.evaluation.result_metrics import reported_targets
from core.evaluation.results import Results
from core.simulation import Draws, Measurements, draw, measured

RUNS_AXIS = {"track_valid": 2, "bias_nees": 2, "n_fiducials": 2, "track_nees": 2,
             "track_nees_position": 2}
"""The estimation's per-run arrays a chunk sends, and their run axis (shapes (K, L, R, ...))."""
FIRST_RUNS = ("track_P_en", "manoeuvre_prob", "bias_P")
"""Arrays kept for the first ``covariance_runs`` runs only: taken from the first chunk."""
UNSENT_FIELDS = {"track_en": 2, "track_ven": 2, "bias_est": 2, "bias_sigma": 2, "bias_nis": 2}
"""Per-run arrays the summary does not read (the positions: through the HTLE, sent by
``chunk_figures``): not sent, NaN in the merged result (run axis)."""
CHUNK_FIELDS = tuple(RUNS_AXIS) + FIRST_RUNS
TARGET_COLUMNS = {"track_nees": "movers", "track_nees_position": "movers", "htle": "reported"}
"""Per-target arrays (target axis last) of which a chunk sends only the columns the summary
reads: the movers' track NEES (``consistency.consistency_shares``) and the reported targets'
HTLE (``result_metrics.reported_targets``: the RMS, the bootstrap, the tracked share's
curves); the merge fills the other targets' columns with NaN."""
TRACKER_RUNS_AXIS = {"report_track": 2, "report_label": 1, "target_track": 2, "purity": 1,
                     "tracks_confirmed": 2, "false_tracks": 2, "identity_switches": 1}
"""The tracker's per-run arrays and their run axis; its GOSPA series are (K, L, R) each."""
TRACKER_COUNTS = ("fiducial_updates", "fiducials_from_false_reports", "fiducials_from_false_tracks", "dropped")
"""The tracker's (L,) counts over all runs: summed over the chunks."""
DRAWS_KEPT = 3
"""Points whose draw a worker keeps (``_DRAWS``) ..."""
DRAWS_KEPT_BYTES = 2**30
"""... and the most bytes they may hold together: older draws go first, the newest is always kept
(400 runs of the paper file are 93 MB of draws; their measurements were 157 MB)."""
ALL_MOVERS, MEDIAN_TRACK = "all_movers", "median_track"
"""The targets a sweep's figure can plot (the sweep file's ``target``)."""


def run_point(scn, modes, runs: int, seed: int, target: str = ALL_MOVERS) -> dict:
    """A Dask task: one point's summary rows (and its median_track rows when that is the
    target), or its one-line error (never raises)."""
    try:
        return {"rows": point_rows(api.run(scn, modes, runs=runs, seed=seed), seed, target)}
    except Exception as exc:  # noqa: BLE001 -- a failed point is reported, the others go on
        return {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:400]}"}


def point_rows(res, seed: int, target: str = ALL_MOVERS) -> list[dict]:
    """A point's rows: the summary's, and its median_track rows when that is the target."""
    rows = res.summary().to_dict(orient="records")
    if target == MEDIAN_TRACK:
        rows += median_track_rows(res, seed)
    return rows


def median_track_rows(res, seed: int, resamples: int = 1000) -> list[dict]:
    """Per mode: the median over runs and movers of each mover track's time-averaged RMS HTLE
    (``Results.track_quality_frame``: NaN for a track never in the window, left out), its 95 %
    percentile interval from ``resamples`` bootstrap resamples of the runs (whole runs drawn
    with replacement from ``default_rng([0xB0075, seed, 2])``; none with one run), the runs and
    ``lost_share``, the share of (run, mover) tracks whose HTLE exceeded 50 m in the window."""
    from core.evaluation.intervals import percentile_interval

    q = res.track_quality_frame()
    R = res.runs
    rng = np.random.default_rng([0xB0075, int(seed), 2])
    pick = rng.integers(R, size=(resamples, R)) if R >= 2 else None
    rows = []
    for mode in res.mode_names:
        m = q[q["mode"] == mode].sort_values(["run", "target"])
        X = m["rms_htle_m"].to_numpy(float).reshape(R, -1)  # (runs, movers)
        point = float(np.nanmedian(X)) if np.isfinite(X).any() else float("nan")
        lo = hi = float("nan")
        if pick is not None and np.isfinite(X).any():
            samples = np.nanmedian(X[pick].reshape(resamples, -1), axis=1)  # (resamples,)
            lo, hi = (float(v) for v in percentile_interval(samples))
        rows.append({"mode": mode, "target": MEDIAN_TRACK, "rms_htle_m": point, "rms_htle_lo_m": lo,
                     "rms_htle_hi_m": hi, "runs": R, "lost_share": float(m["lost"].mean())})
    return rows


def run_chunks(runs: int, runs_per_task: int) -> list[tuple[int, int]]:
    """The runs [a, b) of each task of a point: one task for runs <= runs_per_task, else
    ceil(runs / runs_per_task) chunks of near-equal size in run order (400 by 100: four of 100;
    250 by 100: 84, 83, 83)."""
    if runs < 1 or runs_per_task < 1:
        raise ValueError(f"runs = {runs}, runs_per_task = {runs_per_task}: both must be >= 1")
    n = math.ceil(runs / runs_per_task)
    edges = [round(i * runs / n) for i in range(n + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


_DRAWS: OrderedDict = OrderedDict()
_DRAWS_LOCK = threading.Lock()


def point_draws(scn, runs: int, seed: int) -> Draws:
    """The R runs' random draws of a point as ``api.run(scn, runs=R, seed=seed)`` draws them
    (``simulation.draw``), kept for the last ``DRAWS_KEPT`` points of this process, within
    ``DRAWS_KEPT_BYTES`` (scenarios compare by value)."""
    key = (scn, int(runs), int(seed))
    with _DRAWS_LOCK:
        draws = _DRAWS.get(key)
        if draws is not None:
            _DRAWS.move_to_end(key)
            return draws
    draws = draw(api.prepare(scn), scn, runs, np.random.default_rng(seed))
    with _DRAWS_LOCK:
        _DRAWS[key] = draws
        while len(_DRAWS) > 1 and (len(_DRAWS) > DRAWS_KEPT
                                   or sum(map(_nbytes, _DRAWS.values())) > DRAWS_KEPT_BYTES):
            _DRAWS.popitem(last=False)
    return draws


def _nbytes(draws: Draws) -> int:
    return sum(getattr(draws, f.name).nbytes for f in dataclasses.fields(draws))


def unmeasured(draws: Draws) -> Measurements:
    """The merge's measurements: every drawn array of the point, the measured values NaN
    placeholders (read-only, no memory): the summary reads none of them (the bound, which reads
    the detections and biases of the first runs, comes from run 0's chunk)."""
    nan = np.broadcast_to(np.float64(np.nan), draws.noise.shape)
    return Measurements(nan, nan, draws.detected, draws.bias_true, draws.survey_en_m, draws.false_z,
                        draws.false_valid, draws.false_en_m)


def run_chunk(scn, modes, runs: int, seed: int, start: int, stop: int) -> dict:
    """A Dask task: runs [start, stop) of a point of ``runs`` runs, estimated as ``api.run`` does
    (the same checks, the same association, ``covariance_runs`` 1); the arrays the merge needs
    (``CHUNK_FIELDS``, the tracker's result) and the run range. Raises on failure (the merge
    task then fails with the chunk's error)."""
    cpu0 = time.thread_time()
    modes = api.parse_modes(modes)
    check_coupled(scn, sum(m.coupled for m in modes), runs, scn.tracker.association)
    world = api.prepare(scn)
    draws = point_draws(scn, runs, seed)
    cpu1 = time.thread_time()
    meas = measured(world, draws, slice(start, stop))
    est = api.estimate(world, meas, scn, modes)
    shapes = {name: getattr(est, name).shape for name in UNSENT_FIELDS}
    figures = chunk_figures(scn, world, draws, meas, est, runs, seed, start)
    columns = target_columns(world)
    arrays = {name: getattr(est, name) for name in CHUNK_FIELDS}
    for group in (arrays, figures):
        for name in TARGET_COLUMNS.keys() & group.keys():
            group[name] = np.ascontiguousarray(group[name][..., columns[TARGET_COLUMNS[name]]])
    return {"start": start, "stop": stop, "arrays": arrays, "unsent_shapes": shapes, "columns": columns,
            "seconds": dict(est.seconds), "tracker": est.tracker, "figures": figures,
            "cpu_s": {"draw": cpu1 - cpu0, "runs": time.thread_time() - cpu1}}


def target_columns(world) -> dict:
    """The target columns a chunk sends of the arrays of ``TARGET_COLUMNS`` (``movers``,
    ``reported``) and the number of targets (``targets``)."""
    return {"movers": world.mover_index, "reported": reported_targets(world)[0], "targets": len(world.target_names)}


def spread_columns(parts: list[np.ndarray], chunks: list[dict], name: str, axis: int) -> np.ndarray:
    """An array of every run and target from the chunks' columns of ``name`` (``run_chunk``):
    each chunk's runs at their place along ``axis``, the columns it sent at theirs, NaN in the
    other targets' columns."""
    first = parts[0]
    shape = list(first.shape)
    shape[axis] = sum(p.shape[axis] for p in parts)
    shape[-1] = chunks[0]["columns"]["targets"]
    out = np.full(tuple(shape), np.nan, dtype=first.dtype)
    cols = chunks[0]["columns"][TARGET_COLUMNS[name]]
    at = 0
    for p in parts:
        where = [slice(None)] * p.ndim
        where[axis], where[-1] = slice(at, at + p.shape[axis]), cols
        out[tuple(where)] = p
        at += p.shape[axis]
    return out


RUN_FIGURES = {"htle": 2}
"""The summary's per-run figures a chunk computes for its runs (``chunk_figures``), and their
run axis; the oracle's ``gospa`` (a dict of (K', L, R) arrays) and run 0's chunk's ``pcrlb`` too."""


def chunk_figures(scn, world, draws: Draws, meas: Measurements, est: EstimationResult, runs: int,
                  seed: int, start: int) -> dict:
    """The summary's figures a chunk of runs [start, start + R_c) computes, as ``Results``
    computes them for the whole point: its runs' HTLE; the oracle's GOSPA of its runs at the
    whole point's dwells (``Results.gospa_dwells``, which depend on the point's run count; the
    tracker's GOSPA comes with its result); and, for the chunk of run 0, the point's bound
    (``Results.pcrlb``, from the measurements of the point's first ``PCRLB_MAX_RUNS`` runs)."""
    first = measured(world, draws, slice(0, min(runs, Results.PCRLB_MAX_RUNS))) if start == 0 else meas
    point = Results(scn, world, first, est, runs, seed)  # the point's run count (and first runs)
    chunk = Results(scn, world, meas, est, est.track_valid.shape[2], seed)
    figures = {name: getattr(chunk, name) for name in RUN_FIGURES}
    if est.tracker is None:
        preset_figures(chunk, {"gospa_dwells": point.gospa_dwells})
        figures["gospa"] = chunk.gospa
    if start == 0:
        figures["pcrlb"] = point.pcrlb
    return figures


def preset_figures(res: Results, figures: dict) -> Results:
    """``res`` with figures computed elsewhere in place of those it computes on first use: each
    a ``cached_property`` of ``Results``, which keeps its value in the instance's ``__dict__``."""
    for name, value in figures.items():
        if not isinstance(getattr(Results, name, None), functools.cached_property):
            raise ValueError(f"preset_figures: {name!r} is not a figure Results computes once")
        res.__dict__[name] = value
    return res


def merge_runs(modes, chunks: list[dict], runs: int) -> EstimationResult:
    """One estimation result of ``runs`` runs from the chunks of ``run_chunk`` (in any order):
    the per-run arrays side by side in run order, the first runs' covariances from the chunk
    that starts at run 0, the unsent arrays NaN (read-only, no memory), the tracker's result
    merged by ``merge_trackers``."""
    chunks = sorted(chunks, key=lambda c: c["start"])
    if chunks[0]["start"] != 0 or chunks[-1]["stop"] != runs or any(
            a["stop"] != b["start"] for a, b in zip(chunks[:-1], chunks[1:], strict=True)):
        raise ValueError("merge_runs: the chunks do not cover runs 0.." + str(runs) + " once each: "
                         + ", ".join(f"[{c['start']}, {c['stop']})" for c in chunks))
    arrays = {name: (spread_columns if name in TARGET_COLUMNS else _concatenate)(
        [c["arrays"][name] for c in chunks], chunks, name, axis) for name, axis in RUNS_AXIS.items()}
    arrays.update({name: chunks[0]["arrays"][name] for name in FIRST_RUNS})
    for name, axis in UNSENT_FIELDS.items():
        shape = list(chunks[0]["unsent_shapes"][name])
        shape[axis] = runs
        arrays[name] = np.broadcast_to(np.float64(np.nan), tuple(shape))
    seconds = {"engine": sum(c["seconds"].get("engine", 0.0) for c in chunks)}
    tracker = merge_trackers([c["tracker"] for c in chunks], [c["start"] for c in chunks], runs) \
        if chunks[0]["tracker"] is not None else None
    return EstimationResult(modes=tuple(modes), seconds=seconds, tracker=tracker, **arrays)


def _concatenate(parts: list[np.ndarray], chunks: list[dict], name: str, axis: int) -> np.ndarray:
    return np.concatenate(parts, axis=axis)


def merge_trackers(parts: list[TrackerResult], starts: list[int], runs: int) -> TrackerResult:
    """The tracker's results of consecutive chunks of runs (starting at ``starts``) as one:
    per-run arrays side by side, counts summed, run 0's track view from the first chunk, and the
    fiducial log's problems (lane * R + run) renumbered to the whole point's R and sorted by
    (dwell, problem) with each chunk's order kept within them."""
    first = parts[0]

    def cat(get, axis):
        return np.concatenate([get(p) for p in parts], axis=axis)

    logs = []
    for p, start in zip(parts, starts, strict=True):
        r_chunk = p.report_label.shape[1]
        rows = p.fiducial_log.copy()
        rows[:, 1] = rows[:, 1] // r_chunk * runs + start + rows[:, 1] % r_chunk
        logs.append(rows)
    log = np.concatenate(logs)
    log = log[np.lexsort((log[:, 1], log[:, 0]))] if len(log) else log
    seconds: dict = {}
    for p in parts:
        for key, v in p.seconds.items():
            seconds[key] = seconds.get(key, 0.0) + v
    merged = {name: cat(lambda p, name=name: getattr(p, name), axis) for name, axis in TRACKER_RUNS_AXIS.items()}
    merged.update({name: sum(getattr(p, name) for p in parts) for name in TRACKER_COUNTS})
    gospa = GospaSeries(**{f: cat(lambda p, f=f: getattr(p.gospa, f), 2) for f in GospaSeries.__dataclass_fields__})
    view = TrackView(en=first.view.en, status=first.view.status, uid=first.view.uid)
    return TrackerResult(association=first.association, gospa=gospa, fiducial_log=log, view=view,
                         seconds=seconds, **merged)


def merge_point(scn, modes, runs: int, seed: int, target: str, *chunks: dict) -> dict:
    """A Dask task: the point's rows (``sweep.point_rows``) from its chunks, as ``run_point``
    gives them for the whole point in one task; and ``cpu_s``, the CPU seconds of the tasks'
    own threads (``time.thread_time``: the chunks' draw -- 0 where the worker had it already --
    and runs (their measurements included), the merge's own), which ``bench_split`` reads,
    and ``merge_wall``, the merge's wall seconds (its CPU over its wall: the share of a core it
    got)."""
    t0, cpu0 = time.perf_counter(), time.thread_time()
    modes = api.parse_modes(modes)
    world = api.prepare(scn)
    est = merge_runs(modes, list(chunks), runs)
    res = Results(scn, world, unmeasured(point_draws(scn, runs, seed)), est, runs, seed,
                  recomputed=tuple(m.name for m in modes))
    rows = point_rows(preset_figures(res, merge_figures(list(chunks))), seed, target)
    return {"rows": rows, "cpu_s": {"chunks": [c["cpu_s"] for c in sorted(chunks, key=lambda c: c["start"])],
                                    "merge": time.thread_time() - cpu0, "merge_wall": time.perf_counter() - t0}}


def merge_figures(chunks: list[dict]) -> dict:
    """The point's figures from its chunks' (``chunk_figures``): the per-run ones side by side
    in run order (the HTLE's sent columns at their place, ``spread_columns``), the GOSPA's
    arrays likewise, the bound from the chunk of run 0."""
    chunks = sorted(chunks, key=lambda c: c["start"])
    figures = {name: (spread_columns if name in TARGET_COLUMNS else _concatenate)(
        [c["figures"][name] for c in chunks], chunks, name, axis) for name, axis in RUN_FIGURES.items()}
    if "gospa" in chunks[0]["figures"]:
        figures["gospa"] = {k: np.concatenate([c["figures"]["gospa"][k] for c in chunks], axis=2)
                            for k in chunks[0]["figures"]["gospa"]}
    figures["pcrlb"] = chunks[0]["figures"]["pcrlb"]
    return figures
