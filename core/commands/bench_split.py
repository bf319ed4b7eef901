"""``gmti-bias bench`` (and ``bench --sweep``): a sweep point's runs split over Dask tasks
(``core.commands.sweep_tasks``), on 1 and 2 local workers (issue 28 item 5).
``python -m core.commands.bench split_point`` prints it alone."""
from __future__ import annotations

import resource
import time

from core import api
from core.commands.sweep import RUNS_PER_TASK, _client, _close, parse_sweep, run_point, submit_point


def _warm_cluster(n: int, numba_threads: int | None = None):
    """A local cluster of n one-thread workers, as ``gmti-bias sweep`` starts (numba's threads: the
    cores shared out, or ``numba_threads`` each), each worker's compiled kernels loaded by a tiny
    point (``bench._warm_cluster`` without its timing)."""
    client = _client(None, n, numba_threads)
    client.run(run_point, api.load_scenario(api.DEFAULT_SCENARIO), ["bias_comp"], 1, 1)  # on every worker
    return client


SPLIT_POINT_RUNS = 400
"""Runs of the one point of ``split_point_figure`` (the paper file)."""
SPLIT_POINT_MODES = ("bias_comp", "surveyed", "non_surveyed", "tracks")
"""Its modes: those of scenarios/sweeps/range_bias.toml."""


def _cpu_s() -> float:
    """This process's CPU seconds (user + system), for ``client.run`` on every worker."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def split_point_figure(out=print, runs: int = SPLIT_POINT_RUNS, workers=(1, 2)) -> dict:
    """A 1-point sweep of ``runs`` runs, split into tasks of ``sweep.RUNS_PER_TASK`` runs and merged
    (``sweep.submit_point``), on warm local clusters of 1 and 2 workers (goal: 2 workers <= 0.6 x
    the time on 1), and the same point in one task on 1 worker (what the split costs); with the
    workers' CPU seconds (on a shared machine the wall time also says how much of the cores the
    workers got) and the split's rows on 2 workers checked equal to those on 1."""
    import os

    import pandas as pd

    def sweep(runs_per_task):
        return parse_sweep({"scenario": str(api.DEFAULT_SCENARIO), "modes": list(SPLIT_POINT_MODES), "runs": runs,
                            "seed": 1, "runs_per_task": runs_per_task,
                            "axes": [{"key": "bias.range_sigma_m", "values": [6.0]}]})

    split, whole = sweep(RUNS_PER_TASK), sweep(runs)
    scn = split.point_scenario(split.points()[0])
    walls, cpus, rows, tasks = {}, {}, {}, {}
    for n, sw in [(n, split) for n in workers] + [(workers[0], whole)]:
        client = _warm_cluster(n)
        try:
            cpu0 = sum(client.run(_cpu_s).values())
            t0 = time.perf_counter()
            result = submit_point(client, sw, scn, f"bench-split-{n}-{sw.runs_per_task}").result()
            walls[(n, sw.runs_per_task)] = time.perf_counter() - t0
            cpus[(n, sw.runs_per_task)] = sum(client.run(_cpu_s).values()) - cpu0
        finally:
            _close(client)
        if "error" in result:
            raise RuntimeError(f"the split-point bench failed: {result['error']}")
        rows[(n, sw.runs_per_task)] = pd.DataFrame(result["rows"])
        tasks[(n, sw.runs_per_task)] = result.get("cpu_s")
    one, two = (walls[(n, RUNS_PER_TASK)] for n in (workers[0], workers[-1]))
    # the split alone: one worker of one numba thread, as each of the two-worker cluster's workers
    client = _warm_cluster(workers[0], numba_threads=1)
    try:
        t0 = time.perf_counter()
        submit_point(client, split, scn, "bench-split-one-thread").result()
        one_1t = time.perf_counter() - t0
    finally:
        _close(client)
    same = rows[(workers[0], RUNS_PER_TASK)].equals(rows[(workers[-1], RUNS_PER_TASK)])
    out(f"one point of {runs} runs ({len(SPLIT_POINT_MODES)} modes), split into tasks of {RUNS_PER_TASK} runs: "
        f"{one:.1f} s on {workers[0]} worker, {two:.1f} s on {workers[-1]} -> x{two / one:.2f} (goal <= 0.6); "
        f"in one task on {workers[0]} worker {walls[(workers[0], runs)]:.1f} s; the workers' CPU "
        + ", ".join(f"{cpus[k]:.1f} s" for k in walls) + f"; the same rows on both: {'yes' if same else 'NO'} "
        f"(load average {os.getloadavg()[0]:.2f})")
    got = {n: cpus[(n, RUNS_PER_TASK)] / walls[(n, RUNS_PER_TASK)] for n in workers}
    out("  the cores the workers got (their CPU over the wall): "
        + ", ".join(f"{got[n]:.2f} on {n}" for n in workers)
        + ("" if got[workers[-1]] >= 0.9 * workers[-1] else
           f" -- the {workers[-1]} workers did not get {workers[-1]} cores (other work on the machine), so the "
           "ratio above measures the machine's load, not the split; the line below is what the split allows"))
    out(f"  the split alone, against {workers[0]} worker of one numba thread as each of the {workers[-1]} has: "
        f"{one_1t:.1f} s -> x{two / one_1t:.2f} (a one-worker cluster gives its worker every core for numba's "
        "threads, sweep._client, and the decoupled engine's steps use them: core/kernels/threaded_steps.py)")
    allows = two_core_ratio(tasks[(workers[0], RUNS_PER_TASK)])
    task_cpu = tasks[(workers[0], RUNS_PER_TASK)]
    out(f"  the split's tasks on {workers[0]} worker, CPU of their own threads: the draw "
        f"{sum(c['draw'] for c in task_cpu['chunks']):.1f} s, the chunks' runs "
        + " / ".join(f"{c['runs']:.1f}" for c in task_cpu["chunks"]) + f" s, the merge {task_cpu['merge']:.1f} s "
        f"({task_cpu.get('merge_wall', float('nan')):.1f} s wall): "
        f"on two cores of their own they allow x{allows:.2f} (each worker draws once, the chunks shared out "
        "longest first, the merge after the last; without the transfer of the chunks' results)")
    return {"split_point_s": {n: walls[(n, RUNS_PER_TASK)] for n in workers},
            "split_point_two_core_ratio": allows,
            "split_point_one_task_s": walls[(workers[0], runs)], "split_point_ratio": two / one,
            "split_point_one_thread_s": one_1t, "split_point_one_thread_ratio": two / one_1t,
            "split_point_cpu_s": {f"{n} workers, {per} runs per task": c for (n, per), c in cpus.items()},
            "split_point_cores_got": got,
            "split_point_same_rows": same}



def two_core_ratio(cpu_s: dict) -> float:
    """What the split allows on two cores with nothing else to run, from its tasks' CPU seconds on
    one worker (``sweep_tasks.merge_point``'s ``cpu_s``): one worker takes the draw, every
    chunk's runs and the merge; two take the draw each (side by side), their share of the chunks
    (longest first to the less loaded) and then the merge. The time for the chunks' results to
    reach the merge is not in it (on one worker they stay in its memory)."""
    draw = sum(c["draw"] for c in cpu_s["chunks"])
    runs = sorted((c["runs"] for c in cpu_s["chunks"]), reverse=True)
    loads = [0.0, 0.0]
    for r in runs:
        loads[loads.index(min(loads))] += r
    return (draw + max(loads) + cpu_s["merge"]) / (draw + sum(runs) + cpu_s["merge"])
