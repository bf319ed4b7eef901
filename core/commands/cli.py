"""Command line: ``gmti-bias run | report | reproduce | consistency | bench | sweep | compile |
export-4607`` (also ``python -m core``)."""
from __future__ import annotations

import argparse
import functools
import gc
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from core import api
from core.commands import dwells
from core.commands.arguments import MAX_SETTINGS, int_in_range, out_dir, out_file, outputs_list, setting
from core.commands.plan import COMMAND as PLAN_COMMAND
from core.commands.summary_table import headline_table
from core.evaluation.files import CSV_OUTPUTS, OUTPUTS
from core.scenario import ASSOCIATIONS

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message):  # noqa: D401
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def with_settings(scn, settings) -> object:
    """The scenario with the ``--set`` values applied (later ones win), validated."""
    settings = list(settings or ())
    if len(settings) > MAX_SETTINGS:
        raise api.ScenarioError(f"--set: {len(settings)} options; at most {MAX_SETTINGS}", key="--set")
    return api.with_overrides(scn, **dict(settings)) if settings else scn


def _progress_bar(desc):
    from tqdm import tqdm

    bar = {"b": None}

    def update(done, total):
        if bar["b"] is None:
            bar["b"] = tqdm(total=total, desc=desc, unit="dwell", file=sys.stderr, leave=False)
        bar["b"].update(done - bar["b"].n)
        if done >= total:
            bar["b"].close()
    return update


class Command:
    """A subcommand added from outside ``core`` (the dashboard's ``serve``): core never imports app."""

    name: str
    help: str

    def configure(self, parser: argparse.ArgumentParser) -> None:  # add the command's arguments
        raise NotImplementedError

    def __call__(self, args) -> int:  # run it; return the exit status
        raise NotImplementedError


def add_run_arguments(r: argparse.ArgumentParser) -> None:
    """The options of what to compute, shared by ``run`` and ``report``: scenario, modes, runs,
    seed, ``--set`` and association (``computed``)."""
    r.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO), help="scenario TOML (default: %(default)s)")
    r.add_argument("--modes", default=",".join(api.PAPER_MODES),
                   help="comma-separated: no_bias, bias_comp, ignore, surveyed, non_surveyed, tracks, or unions "
                        "like non_surveyed+tracks (default: %(default)s)")
    r.add_argument("--runs", type=int_in_range("--runs", 1, 10000), default=20, help="Monte-Carlo runs (default 20)")
    r.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1, help="random seed (default 1)")
    r.add_argument("--set", dest="settings", action="append", type=setting, metavar="KEY=VALUE",
                   help="replace a scenario value, in file keys and units (repeatable), e.g. "
                        "--set bias.range_sigma_m=9 --set sensors[1].bearing_deg=170")
    r.add_argument("--association", default=None, choices=list(ASSOCIATIONS),
                   help="report-to-track association: oracle (truth labels), gnn (global nearest neighbour) or "
                        "mht (track-oriented multiple hypotheses); default: the scenario's tracker.association")


def computed(args) -> api.Results:
    """The result the options of ``add_run_arguments`` ask for (scenario with its ``--set``
    values and association, then ``api.run`` with a progress bar)."""
    scn = with_settings(api.load_scenario(args.scenario), args.settings)
    if args.association and args.association != scn.tracker.association:
        scn = api.with_overrides(scn, **{"tracker.association": args.association})
    modes = api.parse_modes(args.modes)
    return api.run(scn, modes, runs=args.runs, seed=args.seed, progress=_progress_bar("estimating"))


def build_parser(extra_commands=()) -> argparse.ArgumentParser:
    p = _Parser(prog="gmti-bias", description="GMTI sensor bias estimation (paper: DARPA AMSTE / PFCT bias EKF).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="simulate a scenario and estimate in several modes; write the CSV files "
                                   "(htle.png with --plot; `gmti-bias report` draws every figure)",
                       description="Simulate a scenario, estimate in several modes and write the CSV files "
                                   "into --out. No figure by default (drawing one imports matplotlib): "
                                   "--plot adds htle.png, and `gmti-bias report` writes every figure, the "
                                   "map and the tables as one HTML file.")
    add_run_arguments(r)
    r.add_argument("--out", required=True, help="output folder (created)")
    r.add_argument("--outputs", type=outputs_list, default=None, metavar="NAME,...",
                   help="write only these files (default: every CSV file, no png): " + ",".join(OUTPUTS))
    r.add_argument("--plot", action="store_true",
                   help="also write htle.png (HTLE against time, as the paper's Figure 4); for every figure "
                        "use `gmti-bias report`")
    dwells.add_dwells_arguments(r)
    x = sub.add_parser("export-4607", help="write run 0 of a seed of a scenario as STANAG 4607 (every sensor one "
                                           "platform, truth tags) and its static movers' survey beside it")
    dwells.add_export_arguments(x)
    h = sub.add_parser("report", help="run as `run` does, then write one self-contained HTML report (table with "
                                      "intervals, figures, map, settings) that opens without the server")
    add_run_arguments(h)
    dwells.add_dwells_arguments(h)
    h.set_defaults(modes=",".join(api.PAPER_MODES + api.COUPLED_MODES))  # the paper's five and its future work
    h.add_argument("--out", required=True, metavar="FILE.html", help="the report file (its folder must exist)")
    q = sub.add_parser("reproduce", help="the paper's Figure 4: five curves on the paper scenario, against the bands, "
                                         "and the coupled estimator's rows for the same fiducials")
    q.add_argument("--runs", type=int_in_range("--runs", 1, 10000), default=30, help="Monte-Carlo runs (default 30)")
    q.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1)
    q.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO))
    q.add_argument("--out", default=None, help="also write the run's files here")
    q.add_argument("--no-coupled", dest="coupled", action="store_false",
                   help="the paper's five curves only (default: with surveyed@coupled, non_surveyed@coupled and "
                        "tracks@coupled beside them)")
    q.add_argument("--docs-page", default=None, metavar="FILE.md",
                   help="also write the table as the site's Markdown fragment (docs/generated/figure4.md), "
                        "headed by this command line")
    b = sub.add_parser("bench", help="print the speed and memory figures")
    b.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO))
    b.add_argument("--budget", action="store_true",
                   help="instead: the resource budget's memory and time estimates against measured runs")
    b.add_argument("--sweep", action="store_true",
                   help="instead: the Dask sweep's figures (per-task overhead, speed-up from 1 to 2 local workers, "
                        "the largest example sweep's per-point time and what a cluster would take)")
    b.add_argument("--docs-page", default=None, metavar="FILE.md",
                   help="also write the printed figures as the site's Markdown fragment (docs/generated/bench.md), "
                        "headed by this command line, the processor and the load average")
    w = sub.add_parser("sweep", help="a grid of scenario settings (a sweep file), each point a Monte-Carlo run, "
                                     "on Dask; write sweep.parquet / .csv / .png")
    w.add_argument("sweep", help="sweep TOML (see the README: Sweep files)")
    w.add_argument("--out", required=True, help="output folder (created; a second call resumes)")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://host:8786 (default: a local cluster)")
    w.add_argument("--workers", type=int_in_range("--workers", 1, 1024), default=None,
                   help="local worker processes (default: the number of cores; ignored with --scheduler)")
    c = sub.add_parser("compile", help="compile the kernels into numba's cache, and the package's bytecode, ahead of "
                                       "first use (a fresh install's first tracker run otherwise waits 1-2 minutes)")
    c.add_argument("--workers", type=int_in_range("--workers", 1, 64), default=None,
                   help="local worker processes compiling side by side (default: one per group, up to the cores)")
    k = sub.add_parser("consistency", help="the movers' track NEES against its chi-square bands: on the scenario's "
                                          "paths and where the filter's motion model holds (motion = 'model')")
    k.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO))
    k.add_argument("--modes", default="no_bias,surveyed@coupled,non_surveyed@coupled,tracks@coupled")
    k.add_argument("--runs", type=int_in_range("--runs", 1, 10000), default=50,
                   help="Monte-Carlo runs on the scenario's paths, and independent model-motion worlds (default 50)")
    k.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1)
    k.add_argument("--set", dest="settings", action="append", type=setting, metavar="KEY=VALUE",
                   help="replace a scenario value (repeatable), e.g. --set tracker.quiet_q_m2ps3=1e-4")
    k.add_argument("--docs-page", default=None, metavar="FILE.md",
                   help="also write the table as the site's Markdown fragment (docs/generated/consistency.md)")
    for cmd in (PLAN_COMMAND, *extra_commands):
        cmd.configure(sub.add_parser(cmd.name, help=cmd.help))
    return p


def _cmd_consistency(args) -> int:
    from core.evaluation.consistency import nees_figures
    from core.evaluation.docs_tables import consistency_markdown

    scn = with_settings(api.load_scenario(args.scenario), args.settings)
    modes = api.parse_modes(args.modes)
    scripted = nees_figures(api.run(scn, modes, runs=args.runs, seed=args.seed, progress=_progress_bar("scripted")))
    model = api.model_motion_consistency(scn, modes, worlds=args.runs, seed=args.seed)
    print(f"Track NEES, {args.runs} runs (paths) / {args.runs} independent worlds (model motion), seed {args.seed}, "
          "window of the scenario: median of the run-averaged NEES over its dof; share of the dwells in its 95 % "
          "band; share above its 99.9 % bound")
    print(consistency_markdown(scripted, model), end="")
    if args.docs_page is not None:  # the site's fragment, headed by the command that gives it again
        default = Path(args.scenario).resolve() == api.DEFAULT_SCENARIO.resolve()
        scenario = "" if default else f" --scenario {args.scenario}"
        command = (f"gmti-bias consistency{scenario} --modes {args.modes} --runs {args.runs} --seed {args.seed}"
                   + "".join(f" --set {k}={v}" for k, v in (args.settings or ())) + f" --docs-page {args.docs_page}")
        Path(args.docs_page).write_text(consistency_markdown(scripted, model, command))
        print(f"wrote {args.docs_page}")
    return 0


def _cmd_compile(args) -> int:
    # as ``sweep``: a Dask job over the facade (core.commands.warmup uses core.api)
    from core.commands.warmup import compile_bytecode, compile_kernels
    from core.kernels.cache_folder import remove_stale_caches

    t0 = time.perf_counter()
    bytecode = compile_bytecode()
    for stale in remove_stale_caches():  # the kernels of sources changed since (core.kernels.cache_folder)
        print(f"removed the compiled kernels of older sources: {stale}")
    seconds = compile_kernels(args.workers)
    print("compiled: " + ", ".join(f"{group} {s:.1f} s" for group, s in seconds.items())
          + f"; {time.perf_counter() - t0:.1f} s in all (cached for later runs)"
          + ("" if bytecode else "; the package's bytecode could not be written (imports compile it)"))
    return 0


def _cmd_export(args) -> int:
    out = out_file(args.out, "mission.4607")
    return dwells.export(with_settings(api.load_scenario(args.scenario), args.settings), args.seed, out)


def _cmd_run(args) -> int:
    out = out_dir(args.out)
    if args.dwells or args.survey:
        if not args.dwells:
            raise ValueError("--survey: needs --dwells FILE.4607 (a survey goes with recorded data)")
        return dwells.run_dwells(args.dwells, with_settings(api.load_scenario(args.scenario), args.settings),
                                 args.survey, _recorded_modes(args), args.association, out, run_outputs(args),
                                 _progress_bar("estimating"))
    res = computed(args)
    paths = res.write(out, run_outputs(args))
    print(headline_table(res.summary_columns()))  # the headline columns; summary.csv has them all
    for note in res.notes():
        print(f"note: {note}")
    print(f"wrote {len(paths)} files to {out}: " + ", ".join(p.name for p in paths))
    return 0


def run_outputs(args) -> tuple[str, ...]:
    """The files ``run`` writes: ``--outputs`` (default ``CSV_OUTPUTS``: every CSV file, no
    figure), and ``png`` (htle.png) as well with ``--plot``."""
    outputs = CSV_OUTPUTS if args.outputs is None else args.outputs
    return outputs + ("png",) if args.plot and "png" not in outputs else outputs


def _recorded_modes(args):
    """The modes of ``--dwells``: those asked for, or None (``api.RECORDED_MODES``) for the default."""
    return None if args.modes in (",".join(api.PAPER_MODES), ",".join(api.PAPER_MODES + api.COUPLED_MODES)) \
        else args.modes


def _cmd_report(args) -> int:
    out = out_file(args.out, "report.html")
    if args.dwells or args.survey:
        if not args.dwells:
            raise ValueError("--survey: needs --dwells FILE.4607 (a survey goes with recorded data)")
        _, res = dwells.recorded_results(args.dwells, with_settings(api.load_scenario(args.scenario), args.settings),
                                         args.survey, _recorded_modes(args), args.association,
                                         _progress_bar("estimating"))
    else:
        res = computed(args)
    with warnings.catch_warnings():  # a recording's truth-based columns are NaN by design
        warnings.simplefilter("ignore", RuntimeWarning)
        n_bytes = api.write_report(res, out)
    if args.dwells:  # no truth, no HTLE: the biases the recording gives
        print(dwells.format_columns(dwells.final_bias_columns(res)))
    else:
        print(res.summary()[["mode", "target", "rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m"]]
              .to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    for note in res.notes():
        print(f"note: {note}")
    print(f"wrote {out} ({n_bytes / 1024:.0f} KiB)")
    return 0


def _cmd_reproduce(args) -> int:
    out = out_dir(args.out) if args.out is not None else None
    res, table = api.reproduce(runs=args.runs, seed=args.seed, scenario_path=args.scenario,
                               progress=_progress_bar("estimating"), coupled=args.coupled)
    print(f"Figure 4, {args.runs} runs, seed {args.seed}: "
          f"time-averaged RMS HTLE {res.window()[0]:g}-{res.window()[1]:g} s; [95% bootstrap interval over the "
          "runs; ratios paired]")
    print(_figure4_text(table))
    for tgt in table["target"].unique():
        o = {m: res.mean_rms_htle(m, tgt) for m in res.mode_names}
        ok = o["surveyed"] < o["non_surveyed"] < o["bias_comp"]
        print(f"{tgt}: surveyed < non_surveyed < bias_comp: {'yes' if ok else 'NO'}")
        pairs = [("surveyed", "non_surveyed"), ("non_surveyed", "bias_comp"), ("tracks", "bias_comp")]
        pairs += [(f"{m}@coupled", m) for m in ("surveyed", "non_surveyed", "tracks") if f"{m}@coupled" in o]
        for a, b in pairs:
            print(f"  {res.rank_modes(a, b, tgt)}")
    for note in res.notes():
        print(f"note: {note}")
    if out is not None:
        res.write(out)
        print(f"wrote the run's files to {out}")
    if args.docs_page is not None:
        _write_figure4_page(args, table)
    return 0


def _write_figure4_page(args, table) -> None:
    """``reproduce --docs-page FILE``: the table as the site's fragment, headed by the command."""
    from core.evaluation.docs_tables import figure4_markdown

    command = f"gmti-bias reproduce --runs {args.runs} --seed {args.seed}"
    if Path(args.scenario).resolve() != api.DEFAULT_SCENARIO.resolve():
        command += f" --scenario {args.scenario}"
    command += ("" if args.coupled else " --no-coupled") + f" --docs-page {args.docs_page}"
    Path(args.docs_page).write_text(figure4_markdown(table, command))
    print(f"wrote {args.docs_page}")


def _figure4_text(table) -> str:
    """The Figure 4 table as text: every figure with its interval in brackets."""
    def cell(v, lo, hi):
        if not np.isfinite(v):
            return "-"
        return f"{v:.2f}" + (f" [{lo:.2f}, {hi:.2f}]" if np.isfinite(lo) and np.isfinite(hi) else "")

    import pandas as pd

    fmt = pd.DataFrame({
        "target": table["target"], "mode": table["mode"], "paper_m": table["paper_m"].map(lambda v: f"{v:g}" if np.isfinite(v) else "-"),  # noqa: E501
        "ours_m": [cell(*r) for r in table[["ours_m", "ours_lo_m", "ours_hi_m"]].to_numpy()],
        "over_no_bias": [cell(*r) for r in table[["ours_over_no_bias", "ours_over_no_bias_lo",
                                                   "ours_over_no_bias_hi"]].to_numpy()],
        "over_bias_comp": [cell(*r) for r in table[["ours_over_bias_comp", "ours_over_bias_comp_lo",
                                                     "ours_over_bias_comp_hi"]].to_numpy()],
        "band": table["band"], "in_band": table["in_band"].map(lambda v: {True: "yes", False: "NO"}.get(v, "-")),
        "band_check": table["band_check"]})
    return fmt.to_string(index=False)


def _cmd_sweep(args) -> int:
    from core.commands.sweep import load_sweep, run_sweep

    out = out_dir(args.out)
    sweep = load_sweep(args.sweep)
    res = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers,
                    log=lambda line: print(line, flush=True))
    where = args.scheduler or f"a local cluster of {res.workers} workers"
    print(f"{res.points} points: {res.computed} computed, {res.skipped} already done, {len(res.failed)} failed; "
          f"{res.seconds:.1f} s" + (f" on {where}" if res.computed or res.failed else ""))
    for settings, error in res.failed:
        print("failed: " + ", ".join(f"{k}={v!r}" for k, v in settings.items()) + f": {error}", file=sys.stderr)
    print(f"wrote {out / 'sweep.csv'}" + (f", {out / 'sweep.parquet'}" if (out / 'sweep.parquet').exists() else "")
          + (f", {out / 'sweep.png'}" if (out / 'sweep.png').exists() else ""))
    return 1 if res.failed else 0


def _cmd_bench(args) -> int:
    from core.commands.bench import budget_bench, run_bench, sweep_figures

    if args.sweep:
        figures, flag = sweep_figures, " --sweep"
    elif args.budget:
        figures, flag = budget_bench, " --budget"
    else:
        figures = functools.partial(run_bench, args.scenario)
        flag = "" if args.scenario == str(api.DEFAULT_SCENARIO) else f" --scenario {args.scenario}"
    if args.docs_page is None:
        figures()
    else:
        from core.commands.bench_page import run_with_page

        run_with_page(figures, args.docs_page, f"gmti-bias bench{flag} --docs-page {args.docs_page}")
    return 0


def _one_line(exc: BaseException, limit: int = 600) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def describe_failure(exc: BaseException, scenario: str | None = None) -> str:
    """One line for a failure no check caught: what it was, and the scenario it came from."""
    where = f"{scenario}: " if scenario else ""
    if isinstance(exc, MemoryError):
        return (f"{where}out of memory ({_one_line(exc) or 'MemoryError'}); use fewer --runs or modes, "
                "or a smaller scenario (terrain, dwells, targets)")
    if isinstance(exc, RecursionError):
        return f"{where}input nested too deeply to process"
    if isinstance(exc, OSError):
        name = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        return f"{where}cannot read or write{name} ({exc.strerror or _one_line(exc)})"
    return f"{where}{type(exc).__name__}: {_one_line(exc)}"


FAST_EXIT_COMMANDS = ("run", "report", "reproduce")
"""Commands that, run as the process's own command line (``argv`` None), end it with
``exit_now``: their files are closed and their output flushed when they return."""


def exit_now(status: int):
    """End the process at once with ``status``: flush the standard streams and run the atexit
    functions, then ``os._exit``, skipping the interpreter's teardown of the numba, pandas and
    matplotlib modules (about 0.25 s of ``gmti-bias run``, freeing memory the system takes
    back anyway). Status 120, as Python's own exit gives, when the output cannot be flushed."""
    import atexit

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            status = status or 120
    atexit._run_exitfuncs()
    os._exit(status)


GC_YOUNG_OBJECTS = 20_000
"""The collector's first threshold for a process's own command line (Python's default: 700)."""


def lean_collector() -> None:
    """Set the garbage collector for a process the command line owns: the objects the imports
    made (tens of thousands) are never garbage, so ``gc.freeze`` puts them out of the
    collector's reach and its full passes stop rescanning them; and a young generation of
    ``GC_YOUNG_OBJECTS`` lets most temporaries (numba's code generator makes hundreds of
    thousands of objects when it starts) die by reference count or age before a full pass. The
    collector still runs, so memory stays bounded. Of ``gmti-bias run --runs 1``, the
    collections after the imports took 0.09-0.14 s of CPU, and 0.02-0.04 s so (one full pass
    fewer, 5 young ones instead of 137)."""
    gc.freeze()
    gc.set_threshold(GC_YOUNG_OBJECTS, *gc.get_threshold()[1:])


def main(argv=None, extra_commands=()) -> int:
    """The command line: parse ``argv`` (default ``sys.argv[1:]``), run the command and
    return its exit status. Called without ``argv`` (as ``gmti-bias`` and ``python -m core``
    do), the process is the command's: its collector is set so (``lean_collector``), and a
    command of ``FAST_EXIT_COMMANDS`` ends the process itself (``exit_now``)."""
    if argv is None:
        lean_collector()
    status, command = _main(argv, extra_commands)
    if argv is None and command in FAST_EXIT_COMMANDS:
        exit_now(status)
    return status


def _main(argv, extra_commands) -> tuple[int, str | None]:
    """(exit status, the command's name or None where the arguments did not parse)."""
    parser = build_parser(extra_commands)
    handlers = {"run": _cmd_run, "report": _cmd_report, "reproduce": _cmd_reproduce, "bench": _cmd_bench,
                "consistency": _cmd_consistency, "export-4607": _cmd_export,
                "sweep": _cmd_sweep, "compile": _cmd_compile}
    handlers.update({cmd.name: cmd for cmd in (PLAN_COMMAND, *extra_commands)})
    args = None
    try:
        args = parser.parse_args(argv)
        return handlers[args.command](args), args.command
    except _UsageError as e:
        print(f"gmti-bias: error: {e}", file=sys.stderr)
        status = EXIT_USAGE
    except (api.ScenarioError, ValueError, FileNotFoundError) as e:
        print(f"gmti-bias: error: {_one_line(e)}", file=sys.stderr)
        status = EXIT_USAGE
    except KeyboardInterrupt:
        print("gmti-bias: interrupted", file=sys.stderr)
        status = 130
    except Exception as e:  # noqa: BLE001 -- every other failure: one line, never a traceback
        print(f"gmti-bias: error: {describe_failure(e, getattr(args, 'scenario', None))}",
              file=sys.stderr)
        status = EXIT_USAGE
    return status, getattr(args, "command", None)


if __name__ == "__main__":
    sys.exit(main())
