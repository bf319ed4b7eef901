"""``gmti-bias bench``: the speed and memory figures quoted in the README.

Prints, on the paper scenario:

1. the time per target measurement update at 50 runs: the engine's compiled target-filter
   steps over a whole run (5 modes x 50 runs x 8 targets per dwell, the movers' two IMM models
   included), divided by the number of target updates;
2. the wall time to recompute all five paper modes at 20 runs (simulation + estimation; what
   the dashboard does after a slider moves);
3. a straightforward per-target loop over filterpy's ExtendedKalmanFilter on the same
   measurements (no_bias, one run, the same road-constrained and static models and the same
   measurement function), per update, and its ratio to the engine's per-target cost;
4. the MHT's time per dwell on the dense road-grid scenario with 50, 100 and 200 movers,
   without and with clutter, its growth with the number of targets and how much faster than
   real time it runs; the measurement-driven tracker (gnn, mht; the coupled estimator with gnn)
   per target update on the clutter file, five modes at 20 runs, simulation included;
   the coupled estimator against the decoupled one, ``non_surveyed@coupled`` and ``non_surveyed``
   alone at 20 runs, with the oracle, gnn and mht association (``coupled_figures``; alone:
   ``python -m core.commands.bench coupled``);
5. the command line's fixed cost: ``gmti-bias run --runs 1`` of the five paper modes, whole
   process (start, imports, the cached kernels' loading, estimation, files, exit), with all
   files and with ``--outputs summary,htle``;
6. Stone Soup's extended Kalman predictor and updater in a per-target loop on the same
   measurements, against ``gmti-bias run --runs 50`` per target update, whole process; and Stone
   Soup's GNN tracker on the clutter file against the tracker's figures of item 4
   (``core.commands.bench_stonesoup``; alone: ``python -m core.commands.bench stonesoup_gnn``)
   (both when stonesoup is installed: ``pip install -e '.[bench]'``);
7. the peak resident memory of the process.
"""
from __future__ import annotations

import resource
import time

import numpy as np

from core import api
from core.commands.bench_measurement import stonesoup_measurement_class, target_measurement
from core.commands.plan import plan_bench
from core.estimation.parameters import filter_settings, road_table
from core.evaluation.files import OUTPUTS
from core.models.measurement import wrap_innovation


def target_update_us(res: api.Results) -> tuple[float, int]:
    """Time in the target-filter steps of a run, per target update (us), and updates per dwell.

    The steps (``kernels.road_predict``/``kernels.road_update``, ``kernels.static_predict``/
    ``kernels.static_update``) do, for every track: IMM interaction and time update, the
    bias-aware measurement prediction and its gradient, and the Joseph-form update; timed inside
    the engine around those calls.
    """
    L, R, T = len(res.mode_names), res.runs, res.world.n_targets
    K = res.world.dwell_t_s.size
    return res.est.seconds["target_steps"] / (K * L * R * T) * 1e6, L * R * T


def filterpy_loop_us(res: api.Results, max_dwells: int = 300) -> float:
    """Per-update time of a per-target loop over filterpy EKFs on the same measurements."""
    from filterpy.kalman import ExtendedKalmanFilter

    w, m, scn = res.world, res.meas, res.scenario
    table = road_table(w)
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    Rm = np.diag(sig**2)
    filters = []
    for j in range(w.n_targets):  # the per-target loop being measured
        f = ExtendedKalmanFilter(dim_x=2, dim_z=3)
        if w.is_static[j]:
            f.x = w.truth_en_m[0, j].copy()
        else:
            f.x = np.array([0.0, 0.0])
        f.P = np.eye(2) * 100.0
        f.R = Rm
        filters.append(f)
    mover_of = {int(t): i for i, t in enumerate(w.mover_index)}
    n_upd = 0
    t0 = time.perf_counter()
    t_prev = w.dwell_t_s[0]
    for k in range(min(max_dwells, w.dwell_t_s.size)):
        dt = w.dwell_t_s[k] - t_prev
        t_prev = w.dwell_t_s[k]
        for j, f in enumerate(filters):
            static = bool(w.is_static[j])
            if not static:
                f.F = np.array([[1.0, dt], [0.0, 1.0]])
                f.Q = scn.tracker.quiet_q_m2ps3 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
                f.predict()

            hx, hjac = target_measurement(w, table, mover_of, j, k)

            f.update(m.z_unbiased[k, 0, j], hjac, hx,
                     residual=lambda a, b: wrap_innovation(np.asarray(a, float)[None], np.asarray(b, float)[None])[0])
            n_upd += 1
    return (time.perf_counter() - t0) / n_upd * 1e6


def stonesoup_loop_us(res: api.Results, max_dwells: int = 300) -> float:
    """Per-update time of a per-target loop over Stone Soup's extended Kalman predictor and
    updater on the same measurements and models as ``filterpy_loop_us`` (static movers (e, n),
    movers (s, s_dot) on their roads with the quiet nearly-constant-speed model; the measurement
    model a Stone Soup ``NonLinearGaussianMeasurement`` with the same function and analytic
    Jacobian). Needs ``pip install -e '.[bench]'`` (stonesoup)."""
    import datetime

    from stonesoup.models.transition.linear import ConstantVelocity
    from stonesoup.predictor.kalman import ExtendedKalmanPredictor
    from stonesoup.types.array import CovarianceMatrix, StateVector
    from stonesoup.types.detection import Detection
    from stonesoup.types.hypothesis import SingleHypothesis
    from stonesoup.types.state import GaussianState
    from stonesoup.updater.kalman import ExtendedKalmanUpdater

    GMTIMeasurement = stonesoup_measurement_class()

    w, m, scn = res.world, res.meas, res.scenario
    table = road_table(w)
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    Rm = CovarianceMatrix(np.diag(sig**2))
    t0_s = datetime.datetime(2026, 1, 1)
    predictor = ExtendedKalmanPredictor(ConstantVelocity(scn.tracker.quiet_q_m2ps3))
    states = [GaussianState(StateVector(w.truth_en_m[0, j] if w.is_static[j] else [0.0, 0.0]),
                            CovarianceMatrix(np.eye(2) * 100.0), timestamp=t0_s) for j in range(w.n_targets)]
    mover_of = {int(t): i for i, t in enumerate(w.mover_index)}
    n_upd = 0
    t0 = time.perf_counter()
    for k in range(min(max_dwells, w.dwell_t_s.size)):
        when = t0_s + datetime.timedelta(seconds=float(w.dwell_t_s[k] - w.dwell_t_s[0]))
        for j in range(w.n_targets):  # the per-target loop being measured
            static = bool(w.is_static[j])

            hx, hjac = target_measurement(w, table, mover_of, j, k)

            model = GMTIMeasurement(ndim_state=2, mapping=(0, 1), noise_covar=Rm, hx=hx, hjac=hjac)
            prior = states[j]
            if static:
                prior = GaussianState(prior.state_vector, prior.covar, timestamp=when)
            else:
                prior = predictor.predict(prior, timestamp=when)
            detection = Detection(StateVector(m.z_unbiased[k, 0, j]), timestamp=when, measurement_model=model)
            states[j] = ExtendedKalmanUpdater(model).update(SingleHypothesis(prior, detection))
            n_upd += 1
    return (time.perf_counter() - t0) / n_upd * 1e6


COUPLED_ASSOCIATIONS = ("oracle", "gnn", "mht")


def coupled_figures(scenario_path=api.DEFAULT_SCENARIO, associations=COUPLED_ASSOCIATIONS, runs: int = 20,
                    repeats: int = 3) -> dict:
    """The coupled estimator at the engine's speed: ``api.run`` of ``non_surveyed@coupled`` and
    of the decoupled ``non_surveyed`` alone, ``runs`` runs on the scenario, with each association;
    the best of ``repeats`` wall times each (simulation included; the two interleaved, so that
    other work on the machine slows both alike), their ratio, and per target update (dwells x
    runs x targets): the whole ``api.run`` and its estimation alone (``Results.seconds``)."""
    scn0 = api.load_scenario(scenario_path)
    out = {}
    for assoc in associations:  # three associations
        scn = api.with_overrides(scn0, **{"tracker.association": assoc})
        api.run(scn, ("non_surveyed", "non_surveyed@coupled"), runs=1, seed=1)  # compile, build the world
        best: dict = {}
        for _ in range(repeats):
            for mode in ("non_surveyed@coupled", "non_surveyed"):
                t0 = time.perf_counter()
                res = api.run(scn, (mode,), runs=runs, seed=1)
                took = time.perf_counter() - t0
                if mode not in best or took < best[mode][0]:
                    best[mode] = (took, res.seconds["estimate"])
        K, T = res.world.dwell_t_s.size, res.world.n_targets
        n = K * runs * T
        (tc, ec), (td, ed) = best["non_surveyed@coupled"], best["non_surveyed"]
        fig = {"coupled_s": tc, "decoupled_s": td, "ratio": tc / td, "coupled_us": tc / n * 1e6,
               "decoupled_us": td / n * 1e6, "coupled_estimate_us": ec / n * 1e6, "decoupled_estimate_us": ed / n * 1e6}
        out[assoc] = fig
        print(f"coupled estimator, {assoc}, {runs} runs: non_surveyed@coupled {tc:.2f} s against non_surveyed "
              f"{td:.2f} s (x{fig['ratio']:.2f}; best of {repeats}, simulation included); per target update "
              f"({K} dwells x {runs} runs x {T} targets) {fig['coupled_us']:.2f} us against {fig['decoupled_us']:.2f} "
              f"us, the estimation alone {fig['coupled_estimate_us']:.2f} us against "
              f"{fig['decoupled_estimate_us']:.2f} us")
        if assoc == "oracle":
            steps, target_steps = coupled_steps_us(scn, runs, 2 * repeats)
            fig["coupled_steps_us"], fig["decoupled_target_steps_us"] = steps, target_steps
            print(f"  the coupled estimator's compiled steps (joint time update and sequential updates, biases "
                  f"included) {steps:.2f} us per target update (best of {2 * repeats}; goal <= 2 us) against the "
                  f"decoupled target-filter steps {target_steps:.2f} us")
    return out


DENSE_COUPLED_SCENARIO = "sweeps/variants/dense_100.toml"
DENSE_RATIO_RUNS = 8
"""Runs of the dense grid's all-movers / median-track ratio and its Monte-Carlo interval."""


def dense_coupled_figure(scenario: str = DENSE_COUPLED_SCENARIO, repeats: int = 2,
                         ratio_runs: int = DENSE_RATIO_RUNS) -> dict:
    """``tracks@coupled`` on the 100-mover dense grid, one run (oracle; the goal: <= 10 s), the
    best of ``repeats`` wall times of ``api.run`` (the world built before), beside the decoupled
    ``tracks``; and, for each, the all-movers RMS HTLE against the median track's over
    ``ratio_runs`` runs (``Results.all_movers_over_median_track``, with its run-bootstrap 95 %
    interval; goal: within 1.5x) and run 0's worst track error with what the track claimed there
    and how long its target had gone without a report (``Results.worst_track_error``)."""
    scn = api.load_scenario(api.SCENARIO_DIR / scenario)
    api.run(scn, ("tracks", "tracks@coupled"), runs=1, seed=1)  # compile, build the world
    out = {}
    for mode in ("tracks@coupled", "tracks"):
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            api.run(scn, (mode,), runs=1, seed=1)
            best = min(best, time.perf_counter() - t0)
        res = api.run(scn, (mode,), runs=ratio_runs, seed=1)
        r, worst = res.all_movers_over_median_track(mode), res.worst_track_error(mode)
        out[mode] = {"seconds": best, "all_movers_m": r["all_movers_m"], "median_track_m": r["median_track_m"],
                     "ratio": r["ratio"], "ratio_lo": r["lo"], "ratio_hi": r["hi"], "worst": worst}
        print(f"dense grid ({len(scn.targets)} movers), {mode}, 1 run: {best:.2f} s (best of {repeats}; goal <= 10 s "
              f"for tracks@coupled); over {ratio_runs} runs the all-movers RMS HTLE {r['all_movers_m']:.2f} m against "
              f"the median track's {r['median_track_m']:.2f} m: x{r['ratio']:.2f} (95 % {r['lo']:.2f}-{r['hi']:.2f}; "
              f"runs alone {r['per_run'].min():.2f}-{r['per_run'].max():.2f}; goal <= 1.5); run 0's worst track "
              f"error {worst['error_m']:.0f} m ({worst['target']}, {worst['time_s']:.1f} s, "
              f"{worst['since_report_s']:.1f} s after its last report), claimed sigma {worst['claimed_m']:.1f} m")
    return out


def coupled_steps_us(scn, runs: int = 20, repeats: int = 3) -> tuple[float, float]:
    """The oracle coupled estimator's own time per target update (us; ``CoupledEstimator``'s
    ``target_steps``: the joint time update and the dwell's sequential updates, the biases' part
    of the joint state included, the record apart), non_surveyed@coupled at ``runs`` runs, the
    best of ``repeats``; and the decoupled non_surveyed's target-filter steps per target update
    (``target_update_us``, its bias filter apart)."""
    from core.estimation.loop import run_estimation
    from core.simulation import simulate
    from core.tracking.coupled import CoupledBias, CoupledEstimator

    world = api.prepare(scn)
    meas = simulate(world, scn, runs, np.random.default_rng(1))
    modes = api.parse_modes("non_surveyed@coupled")
    n = world.dwell_t_s.size * runs * world.n_targets
    best, decoupled = np.inf, np.inf
    for _ in range(repeats):  # interleaved: other work on the machine slows both alike
        joint = CoupledEstimator(world, meas, scn, filter_settings(scn, world), modes)
        run_estimation(world, modes, runs, joint, CoupledBias(joint))
        best = min(best, joint.seconds()["target_steps"] / n * 1e6)
        decoupled = min(decoupled, target_update_us(api.run(scn, ("non_surveyed",), runs=runs, seed=1))[0])
    return best, decoupled


MHT_DENSE_MOVERS = (50, 100, 200)


def dense_scenario(movers: int):
    """The dense road-grid scenario with ``movers`` movers (scenarios/make_dense.py, seed 7)."""
    import importlib.util

    path = api.DEFAULT_SCENARIO.parent / "make_dense.py"
    spec = importlib.util.spec_from_file_location("make_dense", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.dense_scenario(movers)


DENSE_CLUTTER_PER_KM2 = 0.01
"""The clutter of the dense-grid figures with clutter: the clutter file's density
(scenarios/paper_eds1_clutter.toml)."""


def mht_dense_per_dwell(movers=MHT_DENSE_MOVERS, end_s: float = 500.0, clutter_per_km2: float = 0.0) -> dict:
    """The MHT's wall time per dwell on the dense scenario (one mode, ``tracks``, one run, dwells
    100 s to end_s), for each number of movers, and how much faster than real time it runs (the
    run's span over the estimation's wall time); prints it and the growth against the first."""
    out = {}
    for n in movers:  # three scenario sizes
        scn = api.with_overrides(dense_scenario(n), **{"tracker.association": "mht",
                                                       "detection.false_alarm_density_per_km2": clutter_per_km2,
                                                       "time.start_s": min(400.0, end_s - 50), "time.end_s": end_s})
        api.run(scn, ["tracks"], runs=1, seed=1) if not out else None  # compile once
        res = api.run(scn, ["tracks"], runs=1, seed=1)
        K = res.world.dwell_t_s.size
        ms = res.est.seconds["engine"] / K * 1e3
        span_s = float(res.world.dwell_t_s[-1] - res.world.dwell_t_s[0])
        out[n] = ms
        out[f"{n}_realtime_x"] = span_s / res.est.seconds["engine"]
        first = next(iter(out))
        goal = "; goal >= 100x" if n == 200 and clutter_per_km2 > 0 else ""  # issue 28 item 3
        print(f"MHT on the dense grid, {n} movers + {len(scn.static_movers)} static, clutter {clutter_per_km2:g} "
              f"per km^2 (mode tracks, 1 run, {K} dwells): {ms:.1f} ms per dwell ({ms / out[first]:.2f}x the "
              f"{first}-mover figure; {out[f'{n}_realtime_x']:.0f}x faster than real time{goal}; "
              f"{res.track_metrics('tracks')['track_purity']:.3f} mover-track purity)")
    return out


TRACKER_SCENARIO = "paper_eds1_clutter.toml"
TRACKER_GOALS_US = {"gnn_paper_us": 1.5, "mht_paper_us": 2.0}
"""Issue 28's goals per target update for the five paper modes, with two threads ..."""
TRACKER_SCALING_GOAL = 1.7
"""... and for the speed-up from one thread to two."""


def tracker_per_target_update(associations=("gnn", "mht"), runs: int = 20, repeats: int = 3) -> dict:
    """The measurement-driven tracker on the clutter file: the five paper modes at ``runs``
    runs, simulation and estimation (every phase) per target update (us), per association, the
    best of ``repeats``; and the three @coupled modes with gnn. Each case also once with one
    numba thread (``numba.set_num_threads(1)``): what the tracker's parallel phases
    (``core.tracking.parallel``) gain on this machine's cores."""
    import numba

    scn0 = api.load_scenario(api.SCENARIO_DIR / TRACKER_SCENARIO)
    out = {}
    cases = [(a, api.PAPER_MODES) for a in associations]
    cases.append(("gnn", ("surveyed@coupled", "non_surveyed@coupled", "tracks@coupled")))
    threads = numba.get_num_threads()
    print(f"numba threads: {threads}, threading layer: {threading_layer_name()}")
    for assoc, modes in cases:  # a few cases
        scn = api.with_overrides(scn0, **{"tracker.association": assoc})
        api.run(scn, modes, runs=1, seed=1)  # compile, build the world

        def seconds(scn=scn, modes=modes):
            res = api.run(scn, modes, runs=runs, seed=1)
            return res.seconds["simulate"] + res.seconds["estimate"], res

        secs, res = min((seconds() for _ in range(repeats)), key=lambda p: p[0])
        numba.set_num_threads(1)
        try:
            serial = seconds()[0]
        finally:
            numba.set_num_threads(threads)
        K, T = res.world.dwell_t_s.size, res.world.n_targets
        us = secs / (K * len(modes) * runs * T) * 1e6
        name = f"{assoc}_{'coupled' if modes[0].endswith('@coupled') else 'paper'}_us"
        out[name] = us
        out[name.removesuffix("_us") + "_one_thread_s"] = serial
        goal = TRACKER_GOALS_US.get(name)  # issue 28 item 1: the paper modes on two threads
        goals = f" (goal <= {goal} us)" if goal else ""
        scaling = f"; goal >= x{TRACKER_SCALING_GOAL}" if goal else ""
        print(f"{assoc} on {TRACKER_SCENARIO}, {len(modes)} modes ({', '.join(modes)}), {runs} runs: {secs:.2f} s "
              f"(best of {repeats}), {us:.1f} us per target update{goals}, simulation included; one thread "
              f"{serial:.2f} s (x{serial / secs:.2f} from {threads}{scaling})")
    return out


def cli_seconds(scenario_path=api.DEFAULT_SCENARIO, outputs: str | None = None, repeats: int = 5,
                runs: int = 1) -> float:
    """Median wall time (s) of the whole process ``python -m core run --runs RUNS --out DIR``
    (``cli_times``)."""
    return cli_times(scenario_path, outputs, repeats, runs)["wall_s"]


def cli_times(scenario_path=api.DEFAULT_SCENARIO, outputs: str | None = None, repeats: int = 5,
              runs: int = 1) -> dict:
    """Median wall time and median CPU time (user + system, the operating system's accounting of
    the finished child), in s, of the whole process ``python -m core run --runs RUNS --out DIR``
    (what ``gmti-bias run`` does), five paper modes, after one untimed call that fills the kernel
    cache and with the package's bytecode written (``warmup.compile_bytecode``, as Python's
    first import does unless ``PYTHONDONTWRITEBYTECODE`` is set); ``outputs``: its ``--outputs``.
    On a machine shared with other work the wall time grows with the load, the CPU time much less."""
    import sys
    import tempfile
    from pathlib import Path

    from core.commands.warmup import compile_bytecode

    compile_bytecode()
    with tempfile.TemporaryDirectory() as tmp:
        return _process_times(lambda i: [sys.executable, "-m", "core", "run", "--runs", str(runs), "--scenario",
                                         str(scenario_path), "--out", str(Path(tmp) / f"o{i}")]
                              + (["--outputs", outputs] if outputs else []), repeats)


START_FLOOR_CODE = "import core.commands.cli; from core.kernels import steps; steps.measure"
"""What every ``gmti-bias run`` does before its own work: start Python, import the command line
(numpy, numba, the project), and load one cached compiled kernel, which makes numba set up its
code generator and typing registries (numba.np.arraymath, which imports scipy.linalg to find
BLAS). ``start_floor_times`` times it."""


def start_floor_times(repeats: int = 5) -> dict:
    """``cli_times`` of ``python -c START_FLOOR_CODE``: the part of ``run --runs 1``'s whole process
    that no project code after the imports can remove."""
    import sys

    from core.commands.warmup import compile_bytecode

    compile_bytecode()
    return _process_times(lambda i: [sys.executable, "-c", START_FLOOR_CODE], repeats)


def _process_times(cmd, repeats: int) -> dict:
    """Median wall and CPU time (user + system of the finished child) of the processes cmd(i),
    i = 0 .. repeats, the first untimed (it fills the kernel cache)."""
    import subprocess
    from pathlib import Path

    walls, cpus = [], []
    for i in range(repeats + 1):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd(i), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       cwd=Path(__file__).resolve().parents[2])
        walls.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return {"wall_s": float(np.median(walls[1:])), "cpu_s": float(np.median(cpus[1:]))}


def threading_layer_name() -> str:
    """numba's threading layer here (``tbb``, ``omp``, ``workqueue``; core/kernels/tbb_layer.py)."""
    import numba
    from numba.np.ufunc.parallel import _launch_threads

    _launch_threads()
    return numba.threading_layer()


def side_by_side_seconds(association: str = "mht", wait_policy: str | None = None,
                         threading_layer: str | None = None) -> dict:
    """Whole-process wall time (s) of ``gmti-bias run`` on the clutter file (five paper modes, one
    run, ``--outputs summary``): alone (median of 2, after one untimed call that fills the kernel
    cache), and the slower of two started at once on the same cores. ``threading_layer``: the
    processes' ``NUMBA_THREADING_LAYER`` (None: numba's choice, TBB where ``core`` loads it,
    ``core/kernels/tbb_layer.py``; ``"omp"``: GNU OpenMP). ``wait_policy``: their
    ``OMP_WAIT_POLICY``, read by OpenMP only (None: ``passive``, set by ``core``; ``"active"``:
    OpenMP's spinning waiters, what two numba processes did to each other before). The package's
    bytecode is written first, as for ``cli_seconds``."""
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from core.commands.warmup import compile_bytecode

    compile_bytecode()

    env = dict(os.environ)
    for name, value in (("OMP_WAIT_POLICY", wait_policy), ("NUMBA_THREADING_LAYER", threading_layer)):
        env.pop(name, None)
        if value is not None:
            env[name] = value
    root = Path(__file__).resolve().parents[2]

    def cmd(out: Path) -> list[str]:
        return [sys.executable, "-m", "core", "run", "--runs", "1", "--association", association,
                "--scenario", str(api.SCENARIO_DIR / TRACKER_SCENARIO), "--outputs", "summary", "--out", str(out)]

    def start(out: Path):
        return subprocess.Popen(cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=root, env=env)

    with tempfile.TemporaryDirectory() as tmp:
        start(Path(tmp) / "warm").wait()
        alone = []
        for i in range(2):
            t0 = time.perf_counter()
            if start(Path(tmp) / f"a{i}").wait():
                raise RuntimeError(f"side-by-side benchmark: {' '.join(cmd(Path(tmp)))} failed")
            alone.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        procs = [start(Path(tmp) / f"b{i}") for i in range(2)]
        ends = []
        for p in procs:
            if p.wait():
                raise RuntimeError(f"side-by-side benchmark: {' '.join(cmd(Path(tmp)))} failed")
            ends.append(time.perf_counter() - t0)
    return {"alone_s": float(np.median(alone)), "two_at_once_s": max(ends)}


def run_bench(scenario_path=api.DEFAULT_SCENARIO) -> dict:
    scn = api.load_scenario(scenario_path)
    api.run(scn, api.PAPER_MODES, runs=2, seed=1)  # compile the kernels, build the world
    print(f"scenario: {scn.info.name}; {api.prepare(scn).dwell_t_s.size} dwells, "
          f"{api.prepare(scn).n_targets} targets, 2 sensors")
    out = {}
    res50 = api.run(scn, api.PAPER_MODES, runs=50, seed=1)
    us, n = target_update_us(res50)
    out["target_update_us"] = us
    print(f"target measurement update (IMM predict, bias-aware measurement prediction, Joseph update), "
          f"50 runs x 5 modes x 8 targets = {n} per dwell: {us:.3f} us per target update (goal <= 2 us)")
    times = []
    for seed in (1, 2, 3):
        t0 = time.perf_counter()
        api.run(scn, api.PAPER_MODES, runs=20, seed=seed)
        times.append(time.perf_counter() - t0)
    out["five_modes_20_runs_s"] = min(times)
    print(f"all five modes at 20 runs, recomputed: {min(times):.2f} s (best of 3; goal <= 1 s)")
    res20 = api.run(scn, api.PAPER_MODES, runs=20, seed=1)
    K, L, R, T = res20.world.dwell_t_s.size, 5, 20, res20.world.n_targets
    engine_us = res20.seconds["estimate"] / (K * L * R * T) * 1e6
    fp_us = filterpy_loop_us(res20)
    out["engine_per_target_dwell_us"] = engine_us
    out["filterpy_per_update_us"] = fp_us
    print(f"engine, everything per target and dwell (predict, measurement prediction, association, update, "
          f"bias filter): {engine_us:.2f} us")
    print(f"per-target loop over filterpy ExtendedKalmanFilter on the same measurements: {fp_us:.1f} us per update "
          f"-> {fp_us / engine_us:.0f}x the engine's per-target cost (goal >= 20x)")
    coupled = ("surveyed@coupled", "non_surveyed@coupled", "tracks@coupled")
    api.run(scn, coupled, runs=1, seed=1)  # warm
    t0 = time.perf_counter()
    resc = api.run(scn, api.PAPER_MODES + coupled, runs=20, seed=1)
    out["eight_modes_20_runs_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    api.run(scn, coupled, runs=20, seed=1)
    tc = time.perf_counter() - t0
    out["coupled_per_target_update_us"] = tc / (K * len(coupled) * R * T) * 1e6
    print(f"the five paper modes plus the three @coupled modes at 20 runs, recomputed: "
          f"{out['eight_modes_20_runs_s']:.2f} s; the coupled estimator alone {tc:.2f} s, "
          f"{out['coupled_per_target_update_us']:.1f} us per target update (simulation included)")
    del resc
    out["coupled_vs_decoupled"] = coupled_figures(scenario_path)
    out["dense_coupled"] = dense_coupled_figure()
    out["mht_dense"] = mht_dense_per_dwell()
    out["mht_dense_clutter"] = mht_dense_per_dwell(clutter_per_km2=DENSE_CLUTTER_PER_KM2)
    out["tracker"] = tracker_per_target_update()
    from core.commands.bench_stonesoup import gnn_side_by_side  # Stone Soup's GNN on the clutter file (issue 28)

    out.update(gnn_side_by_side(out["tracker"], TRACKER_SCENARIO))
    out["read_4607"] = read_4607_figures()
    run_1 = {"": cli_times(scenario_path), "_plot": cli_times(scenario_path, outputs=",".join(OUTPUTS)),
             "_summary": cli_times(scenario_path, outputs="summary,htle")}
    for key, t in run_1.items():
        out[f"cli_run_1{key}_s"], out[f"cli_run_1{key}_cpu_s"] = t["wall_s"], t["cpu_s"]
    floor = start_floor_times()
    out["start_floor_s"], out["start_floor_cpu_s"] = floor["wall_s"], floor["cpu_s"]
    print("command line, 5 paper modes, 1 run, whole process (median of 5; wall, and CPU user + system): "
          f"{out['cli_run_1_s']:.2f} s wall, {out['cli_run_1_cpu_s']:.2f} s CPU with the defaults, every CSV "
          f"file and no figure (goal < 1 s; of it, starting Python with the imports and numba's set-up at the "
          f"first cached kernel, START_FLOOR_CODE: {floor['wall_s']:.2f} s wall, {floor['cpu_s']:.2f} s CPU); "
          f"{out['cli_run_1_plot_s']:.2f} s wall, "
          f"{out['cli_run_1_plot_cpu_s']:.2f} s CPU with htle.png as well (--plot); "
          f"{out['cli_run_1_summary_s']:.2f} s wall, {out['cli_run_1_summary_cpu_s']:.2f} s CPU with "
          "--outputs summary,htle")
    out.update(stonesoup_side_by_side(scenario_path, res20))
    from core.commands.bench_split import split_point_figure  # a sweep point's runs on 2 workers (issue 28)

    out.update(split_point_figure())
    layer = side_by_side_seconds()
    sleeping = side_by_side_seconds(threading_layer="omp")
    spinning = side_by_side_seconds(threading_layer="omp", wait_policy="active")
    out["side_by_side"] = {"default": layer, "passive": sleeping, "active": spinning}
    print(f"two command-line runs at once (mht on {TRACKER_SCENARIO}, 5 modes, 1 run, --outputs summary): "
          f"{layer['two_at_once_s']:.2f} s against {layer['alone_s']:.2f} s alone on numba's {threading_layer_name()} "
          f"layer (the default); on OpenMP (NUMBA_THREADING_LAYER=omp) {sleeping['two_at_once_s']:.2f} s against "
          f"{sleeping['alone_s']:.2f} s with sleeping waiters (OMP_WAIT_POLICY=passive, core's setting), "
          f"{spinning['two_at_once_s']:.2f} s against {spinning['alone_s']:.2f} s with OMP_WAIT_POLICY=active")
    out.update(plan_bench(scenario_path))  # prints the reflector map's figure (issue 27)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["peak_rss_mb"] = peak_mb
    print(f"peak resident memory: {peak_mb:.0f} MB")
    return out


READ_4607_CLUTTER_PER_KM2 = 1.0
"""False-report density of the large file ``read_4607_figures`` writes: the clutter file's
scenario at 100 x its clutter, about 330 reports per dwell (8 MB)."""


def read_4607_figures(repeats: int = 3, clutter_per_km2: float = READ_4607_CLUTTER_PER_KM2) -> dict:
    """The STANAG 4607 reader's speed on a large file: ``api.export_4607`` writes run 0 of the
    clutter scenario with ``clutter_per_km2`` false reports per km^2 (every sensor, every dwell),
    then ``core.io.read_4607`` decodes it (best of ``repeats``) and ``api.load_dwells`` turns it
    into the estimator's measurements (reports to range, azimuth, range rate)."""
    import tempfile
    from pathlib import Path

    from core.io import read_4607

    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / TRACKER_SCENARIO),
                             **{"detection.false_alarm_density_per_km2": clutter_per_km2})
    with tempfile.TemporaryDirectory() as tmp:
        path, survey = api.export_4607(scn, 1, Path(tmp) / "mission.4607")
        size_mb = path.stat().st_size / 1e6
        reads, loads = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f = read_4607(path)
            reads.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            api.load_dwells(path, scn, survey)
            loads.append(time.perf_counter() - t0)
        reports, dwells = f.n_reports, f.n_dwells
    out = {"file_mb": size_mb, "reports": reports, "dwells": dwells, "read_s": min(reads), "load_s": min(loads),
           "read_reports_per_s": reports / min(reads), "load_reports_per_s": reports / min(loads)}
    print(f"STANAG 4607 reader: {size_mb:.1f} MB, {dwells} dwells, {reports} target reports: read in "
          f"{out['read_s']:.2f} s ({out['read_reports_per_s'] / 1e6:.2f} M reports/s, "
          f"{size_mb / out['read_s']:.0f} MB/s); "
          f"read and turned into measurements (api.load_dwells) in {out['load_s']:.2f} s "
          f"({out['load_reports_per_s'] / 1e6:.2f} M reports/s; best of {repeats})")
    return out


def stonesoup_side_by_side(scenario_path, res: api.Results, runs: int = 50) -> dict:
    """Stone Soup's EKF per update (``stonesoup_loop_us``) against the whole process of
    ``gmti-bias run --runs 50`` (five paper modes, every default file: the CSV files) per target
    update; skipped with a line when stonesoup is not installed."""
    try:
        import stonesoup  # noqa: F401
    except ImportError:
        print("Stone Soup side by side: skipped (pip install -e '.[bench]' installs stonesoup)")
        return {}
    ss_us = stonesoup_loop_us(res)
    secs = cli_seconds(scenario_path, repeats=3, runs=runs)
    K, T = res.world.dwell_t_s.size, res.world.n_targets
    cli_us = secs / (K * len(api.PAPER_MODES) * runs * T) * 1e6
    print(f"Stone Soup ExtendedKalmanPredictor/Updater loop on the same measurements: {ss_us:.0f} us per update; "
          f"gmti-bias run --runs {runs} (five modes, whole process, every default file): {secs:.2f} s, "
          f"{cli_us:.2f} us per target update -> {ss_us / cli_us:.0f}x (goal >= 500x)")
    return {"stonesoup_per_update_us": ss_us, "cli_run_50_s": secs, "cli_per_target_update_us": cli_us}


BUDGET_CASES = (("paper_eds1.toml", 300, "oracle"), ("dense_grid.toml", 20, "oracle"),
                ("paper_eds1_clutter.toml", 8, "gnn"), ("paper_eds1_clutter.toml", 8, "mht"))
"""(scenario, runs, association) of ``gmti-bias bench --budget``: five modes each."""


def budget_case(scenario: str, runs: int, association: str) -> dict:
    """One budget case in this process: the budget's estimates, then the peak resident memory
    growth (``ru_maxrss``, after the imports and a one-run warm-up that loads the compiled
    kernels) and the wall time of ``api.run`` with the summary and run 0's tables."""
    from core import budget

    scn = api.load_scenario(api.SCENARIO_DIR / scenario)
    scn = api.with_overrides(scn, **{"tracker.association": association})
    cost = budget.check_scenario(scn)
    api.run(scn, api.PAPER_MODES, runs=1, seed=1)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    t0 = time.perf_counter()
    res = api.run(scn, api.PAPER_MODES, runs=runs, seed=1)
    res.summary()
    res.measurements_frame()
    res.tracks_frame()
    took = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {"est_bytes": budget.run_bytes(cost, 5, runs), "peak_growth_bytes": peak - base,
            "est_s": budget.run_seconds(scn, cost, 5, runs), "took_s": took}


def budget_bench() -> list[dict]:
    """``gmti-bias bench --budget``: the resource budget's memory and time estimates against
    what a run takes, each case in a fresh process (so that peaks do not mix)."""
    import json
    import subprocess
    import sys

    rows = []
    for scenario, runs, association in BUDGET_CASES:
        out = subprocess.run([sys.executable, "-m", "core.commands.bench", scenario, str(runs), association],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append({"scenario": scenario, "runs": runs, "association": association, **r})
        print(f"{scenario}, {runs} runs, {association}, five modes: memory estimated "
              f"{r['est_bytes'] / 2**20:.0f} MiB, peak growth {r['peak_growth_bytes'] / 2**20:.0f} MiB; "
              f"time estimated {r['est_s']:.1f} s, taken {r['took_s']:.1f} s", flush=True)
    return rows


SWEEP_TINY_TASKS = 20
"""Tiny points (bias_comp, 1 run, the paper scenario) per worker count in the overhead figure."""
SWEEP_SMALL = ("range_bias.toml", 50)
"""The small sweep of the speed-up figure (scenarios/sweeps/, at this many runs)."""
SWEEP_LARGEST = "survey.toml"
"""The largest example sweep (the most compute of scenarios/sweeps/: 7 points of four modes,
the coupled estimator among them, at 50 runs)."""


def _warm_cluster(n: int):
    """A local cluster of n one-thread worker processes (as ``gmti-bias sweep`` starts), each
    worker's compiled kernels loaded by a tiny point; (client, seconds to start and warm)."""
    from core.commands.sweep import _client, run_point

    t0 = time.perf_counter()
    client = _client(None, n)
    client.run(run_point, api.load_scenario(api.DEFAULT_SCENARIO), ["bias_comp"], 1, 1)  # on every worker
    return client, time.perf_counter() - t0


def _timed_points(client, scns, modes, runs: int, seed: int) -> float:
    """Wall time of every point submitted at once and gathered (one task each)."""
    from core.commands.sweep import run_point

    t0 = time.perf_counter()
    futures = [client.submit(run_point, scn, list(modes), runs, seed, pure=False) for scn in scns]
    results = client.gather(futures)
    took = time.perf_counter() - t0
    bad = [r["error"] for r in results if "error" in r]
    if bad:
        raise RuntimeError(f"a bench point failed: {bad[0]}")
    return took


def sweep_figures(out=print, workers=(1, 2), largest: str = SWEEP_LARGEST) -> dict:
    """``gmti-bias bench --sweep``: the Dask sweep's figures on this machine.

    1. Per-task overhead: SWEEP_TINY_TASKS tiny points (bias_comp, 1 run) submitted at once to
       a warm one-worker local cluster, per point, minus the same point's time in this process
       (best of 5): pickling the scenario, scheduling, the result's trip back.
    2. Speed-up: the points of SWEEP_SMALL on warm local clusters of ``workers`` workers; the
       start of a cluster (processes, kernels loaded) is given apart.
    3. The per-point time of the largest example sweep, each point run once in this process,
       and what a cluster of W = N machines x c cores (one worker per core) would take for it
       and for 100 times as many points: ``T = startup + ceil(P / W) x (t_point + overhead)``.
    """
    import os

    from core.commands.sweep import load_sweep, run_point

    fig: dict = {}
    out(f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} (other work on the machine slows the "
        "workers and flattens the speed-up)")
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    run_point(scn, ["bias_comp"], 1, 1)  # compile here too
    inproc = min(_timed(lambda: run_point(scn, ["bias_comp"], 1, 1)) for _ in range(5))
    client, start_s = _warm_cluster(1)
    try:
        per = _timed_points(client, [scn] * SWEEP_TINY_TASKS, ["bias_comp"], 1, 1) / SWEEP_TINY_TASKS
    finally:
        _close_client(client)
    fig["tiny_point_in_process_s"], fig["tiny_point_on_cluster_s"] = inproc, per
    fig["task_overhead_s"] = per - inproc
    out(f"per-task overhead: a tiny point (paper scenario, bias_comp, 1 run) takes {inproc * 1e3:.0f} ms in "
        f"process, {per * 1e3:.0f} ms per task on a warm 1-worker local cluster ({SWEEP_TINY_TASKS} tasks at once): "
        f"{(per - inproc) * 1e3:.0f} ms overhead per task")
    name, runs = SWEEP_SMALL
    small = load_sweep(api.SCENARIO_DIR / "sweeps" / name)
    scns = [small.point_scenario(s) for s in small.points()]
    walls = {}
    for n in workers:
        client, start_s = _warm_cluster(n)
        try:
            walls[n] = _timed_points(client, scns, small.modes, runs, small.seed)
        finally:
            _close_client(client)
        out(f"{name} at {runs} runs ({len(scns)} points, {len(small.modes)} modes) on {n} local worker(s): "
            f"{walls[n]:.1f} s (+ {start_s:.1f} s to start the cluster and load the kernels)")
    first = workers[0]
    fig["small_sweep_s"] = walls
    fig["speedup"] = {n: walls[first] / walls[n] for n in workers}
    out("speed-up over " + f"{first} worker: " + ", ".join(f"{n} workers x{walls[first] / walls[n]:.2f}"
                                                         for n in workers[1:]))
    fig.update(_largest_sweep(largest, fig["task_overhead_s"], start_s, out))
    from core.commands.bench_split import split_point_figure

    fig.update(split_point_figure(out))
    out(f"load average at the end: {os.getloadavg()[0]:.2f}")
    return fig


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _close_client(client) -> None:
    from core.commands.sweep import _close

    _close(client)


def _largest_sweep(name: str, overhead_s: float, start_s: float, out) -> dict:
    """The largest example sweep's per-point time in this process and the cluster estimates."""
    import math

    from core.commands.sweep import load_sweep, run_point

    sweep = load_sweep(api.SCENARIO_DIR / "sweeps" / name)
    times = []
    for settings in sweep.points():  # each point once, as a worker runs it
        scn = sweep.point_scenario(settings)
        times.append(_timed(lambda scn=scn: run_point(scn, list(sweep.modes), sweep.runs, sweep.seed, sweep.target)))
    P, t = len(times), float(np.mean(times))
    out(f"largest example sweep, {name} ({P} points, {len(sweep.modes)} modes, {sweep.runs} runs): "
        f"{t:.1f} s per point in one process (min {min(times):.1f}, max {max(times):.1f}), {sum(times):.0f} s in all")
    est = {}
    for machines, cores in ((1, 2), (4, 8), (16, 8), (64, 16)):
        W = machines * cores
        for points in (P, 100 * P):
            est[(machines, cores, points)] = start_s + math.ceil(points / W) * (t + overhead_s)
        out(f"  a cluster of {machines} machine(s) x {cores} cores (W = {W} workers): {P} points "
            f"~{est[(machines, cores, P)]:.0f} s, {100 * P} points ~{est[(machines, cores, 100 * P)]:.0f} s")
    out("  (T = startup + ceil(P / W) x (t_point + overhead); startup measured here for a local cluster)")
    return {"largest_points": P, "largest_point_s": t, "largest_total_s": sum(times), "cluster_estimates_s": est}


if __name__ == "__main__":  # a budget case in a fresh process (budget_bench), or the coupled figures alone
    import json
    import sys

    if sys.argv[1:] == ["coupled"]:
        coupled_figures()
    elif sys.argv[1:] == ["dense"]:
        dense_coupled_figure()
    elif sys.argv[1:] == ["read_4607"]:
        read_4607_figures()
    elif sys.argv[1:] == ["stonesoup_gnn"]:
        from core.commands.bench_stonesoup import gnn_side_by_side

        gnn_side_by_side(tracker_per_target_update(), TRACKER_SCENARIO)
    elif sys.argv[1:] == ["split_point"]:
        from core.commands.bench_split import split_point_figure

        split_point_figure()
    else:
        print(json.dumps(budget_case(sys.argv[1], int(sys.argv[2]), sys.argv[3])))
