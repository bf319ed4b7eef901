"""Command line: ``gmti-bias run | reproduce | bench`` (also ``python -m core``)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import api
from .scenario import ASSOCIATIONS

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message):  # noqa: D401
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def int_in_range(name, lo, hi):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: must be an integer in [{lo}, {hi}]") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v}: must be an integer in [{lo}, {hi}]")
        return v
    return parse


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


def build_parser(extra_commands=()) -> argparse.ArgumentParser:
    p = _Parser(prog="gmti-bias", description="GMTI sensor bias estimation (paper: DARPA AMSTE / PFCT bias EKF).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="simulate a scenario and estimate in several modes; write CSV files and htle.png")
    r.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO), help="scenario TOML (default: %(default)s)")
    r.add_argument("--modes", default=",".join(api.PAPER_MODES),
                   help="comma-separated: no_bias, bias_comp, ignore, surveyed, non_surveyed, tracks, or unions "
                        "like non_surveyed+tracks (default: %(default)s)")
    r.add_argument("--runs", type=int_in_range("--runs", 1, 10000), default=20, help="Monte-Carlo runs (default 20)")
    r.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1, help="random seed (default 1)")
    r.add_argument("--out", required=True, help="output folder (created)")
    r.add_argument("--association", default=None, choices=list(ASSOCIATIONS),
                   help="report-to-track association: oracle (truth labels), gnn (global nearest neighbour) or "
                        "mht (track-oriented multiple hypotheses); default: the scenario's tracker.association")
    q = sub.add_parser("reproduce", help="the paper's Figure 4: five curves on the paper scenario, against the bands")
    q.add_argument("--runs", type=int_in_range("--runs", 1, 10000), default=30, help="Monte-Carlo runs (default 30)")
    q.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1)
    q.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO))
    q.add_argument("--out", default=None, help="also write the run's files here")
    b = sub.add_parser("bench", help="print the speed and memory figures")
    b.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO))
    for cmd in extra_commands:
        cmd.configure(sub.add_parser(cmd.name, help=cmd.help))
    return p


def _cmd_run(args) -> int:
    scn = api.load_scenario(args.scenario)
    if args.association and args.association != scn.tracker.association:
        scn = api.with_overrides(scn, **{"tracker.association": args.association})
    modes = api.parse_modes(args.modes)
    res = api.run(scn, modes, runs=args.runs, seed=args.seed, progress=_progress_bar("estimating"))
    paths = res.write(args.out)
    print(res.summary().to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    print(f"wrote {len(paths)} files to {Path(args.out)}: " + ", ".join(p.name for p in paths))
    return 0


def _cmd_reproduce(args) -> int:
    res, table = api.reproduce(runs=args.runs, seed=args.seed, scenario_path=args.scenario,
                               progress=_progress_bar("estimating"))
    fmt = table.copy()
    fmt["in_band"] = fmt["in_band"].map({True: "yes", False: "NO"})
    print(f"Figure 4, {args.runs} runs, seed {args.seed}: time-averaged RMS HTLE {res.window()[0]:g}-{res.window()[1]:g} s")
    print(fmt.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    for tgt in ("target-3", "all_movers"):
        o = {m: res.mean_rms_htle(m, tgt) for m in res.mode_names}
        ok = o["surveyed"] < o["non_surveyed"] < o["bias_comp"]
        print(f"{tgt}: surveyed < non_surveyed < bias_comp: {'yes' if ok else 'NO'}")
    if args.out:
        res.write(args.out)
        print(f"wrote the run's files to {args.out}")
    return 0


def _cmd_bench(args) -> int:
    from .bench import run_bench

    run_bench(args.scenario)
    return 0


def main(argv=None, extra_commands=()) -> int:
    parser = build_parser(extra_commands)
    handlers = {"run": _cmd_run, "reproduce": _cmd_reproduce, "bench": _cmd_bench}
    handlers.update({cmd.name: cmd for cmd in extra_commands})
    try:
        args = parser.parse_args(argv)
        return handlers[args.command](args)
    except _UsageError as e:
        print(f"gmti-bias: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (api.ScenarioError, ValueError, FileNotFoundError) as e:
        print(f"gmti-bias: error: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
