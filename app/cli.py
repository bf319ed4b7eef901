"""The ``gmti-bias`` command: core's commands (run, reproduce, bench) plus ``serve``, the dashboard."""
from __future__ import annotations

import sys

from core import api
from core.commands.cli import Command, int_in_range
from core.commands.cli import main as core_main

COMPUTE_THREADS = 1
"""Default of ``--threads`` (``app.dashboard.COMPUTE_THREADS``, kept equal by a test; not imported
here so that the command line starts without the dashboard's imports)."""


def threads_option(text: str) -> int | None:
    """``--threads N`` (1 .. NUMBA_NUM_THREADS) or ``all`` (None: every numba thread)."""
    import argparse

    if text.strip().lower() == "all":
        return None
    import numba  # the dashboard imports it anyway

    most = int(numba.config.NUMBA_NUM_THREADS)
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: an integer in [1, {most}] or 'all'") from None
    if not 1 <= n <= most:
        raise argparse.ArgumentTypeError(f"{n}: must be an integer in [1, {most}] (NUMBA_NUM_THREADS) or 'all'")
    return n


class Serve(Command):
    name = "serve"
    help = "start the browser dashboard (viser) on a scenario"

    def configure(self, parser):
        parser.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO),
                            help="scenario TOML (default: %(default)s)")
        parser.add_argument("--host", default="127.0.0.1",
                            help="address to bind (default %(default)s: this machine only; 0.0.0.0 for all)")
        parser.add_argument("--port", type=int_in_range("--port", 1, 65535), default=8080,
                            help="port (default %(default)s; if busy, the next free one)")
        parser.add_argument("--runs", type=int_in_range("--runs", 1, 100), default=20,
                            help="Monte-Carlo runs at start (default 20)")
        parser.add_argument("--seed", type=int_in_range("--seed", 0, 2**31 - 1), default=1,
                            help="random seed at start (default 1)")
        parser.add_argument("--refine-runs", type=int_in_range("--refine-runs", 0, 1000), default=100,
                            help="after each answer, recompute with this many runs in the background while "
                                 "nothing changes (oracle association; 0: off; default %(default)s)")
        parser.add_argument("--threads", type=threads_option, default=COMPUTE_THREADS, metavar="N",
                            help="numba threads for the dashboard's computations (default %(default)s: the "
                                 "browser and the server keep the other cores; 'all': every core)")
        parser.add_argument("--sweeps", default=None, metavar="DIR",
                            help="a folder of sweep results (gmti-bias sweep --out): its sweep.parquet files "
                                 "are offered in the Sweeps panel")

    def __call__(self, args) -> int:
        from pathlib import Path

        from .dashboard import HostError, serve

        if args.sweeps is not None and not Path(args.sweeps).is_dir():
            print(f"gmti-bias: error: --sweeps {args.sweeps}: not a folder (give the --out folder of "
                  "gmti-bias sweep, or a folder holding several)", file=sys.stderr)
            return 2
        try:
            serve(args.scenario, host=args.host, port=args.port, runs=args.runs, seed=args.seed,
                  refine_runs=args.refine_runs, sweeps_dir=args.sweeps, compute_threads=args.threads)
        except HostError as exc:  # an address no server can listen on: say so at once
            print(f"gmti-bias: error: --host {exc}", file=sys.stderr)
            return 2
        return 0


class BenchDashboard(Command):
    name = "bench-dashboard"
    help = "measure slider-release to new HTLE curve in headless Chromium (needs the test extras)"

    def configure(self, parser):
        parser.add_argument("--runs", type=int_in_range("--runs", 1, 100), default=20,
                            help="Monte-Carlo runs (default 20)")
        parser.add_argument("--trials", type=int, choices=range(1, 9), default=5, metavar="1..8",
                            help="slider releases per slider (default 5)")
        parser.add_argument("--association", choices=api.ASSOCIATIONS, default="oracle",
                            help="association in the dashboard (default %(default)s; gnn / mht show a preview first)")
        parser.add_argument("--threads", type=threads_option, default=COMPUTE_THREADS, metavar="N",
                            help="numba threads for the dashboard's computations (default %(default)s; 'all')")
        parser.add_argument("--fiducials", default=None,
                            help="the estimator's mode in the dashboard (default: the one the page opens with, "
                                 "surveyed@coupled; e.g. non_surveyed@coupled, surveyed)")

    def __call__(self, args) -> int:
        from .latency import measure

        try:
            measure(runs=args.runs, trials=args.trials, association=args.association, fiducials=args.fiducials,
                    compute_threads=args.threads)
        except RuntimeError as exc:
            print(f"gmti-bias: error: {exc}", file=sys.stderr)
            return 2
        return 0


COMMANDS = (Serve(), BenchDashboard())


def main(argv=None) -> int:
    return core_main(argv, extra_commands=COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
