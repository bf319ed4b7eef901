"""The recorded-data commands: ``gmti-bias export-4607`` and ``gmti-bias run --dwells``.

``core.commands.cli`` parses the options and turns them into a scenario and an output folder;
these functions do the rest through the facade and print what a user reads.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from core import api
from core.commands.arguments import int_in_range, setting
from core.evaluation.tables import format_columns

__all__ = ["add_dwells_arguments", "add_export_arguments", "final_bias_columns", "export",
           "run_dwells"]


def add_dwells_arguments(r) -> None:
    """``run``'s options for recorded data."""
    r.add_argument("--dwells", nargs="+", default=None, metavar="FILE.4607",
                   help="estimate on recorded STANAG 4607 files instead of simulating (one run; --runs and --seed "
                        "are not used); --scenario gives the terrain, roads, bias prior and tracker")
    r.add_argument("--survey", default=None, metavar="SURVEY.toml",
                   help="with --dwells: surveyed points of the static movers (export-4607 writes FILE.survey.toml)")


def add_export_arguments(x) -> None:
    """``export-4607``'s options."""
    x.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO), help="scenario TOML (default: %(default)s)")
    x.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1,
                   help="random seed of the run (default 1): run 0 of `run --runs 1 --seed N`")
    x.add_argument("--set", dest="settings", action="append", type=setting, metavar="KEY=VALUE",
                   help="replace a scenario value (repeatable)")
    x.add_argument("--out", required=True, metavar="FILE.4607",
                   help="the STANAG 4607 file; FILE.4607.survey.toml is written beside it")


def export(scn, seed: int, out: Path) -> int:
    """``export-4607``: write the file and its survey, say what was written."""
    path, survey = api.export_4607(scn, seed, out)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB, run 0 of seed {seed}, "
          f"{len(scn.sensors)} platform{'s' * (len(scn.sensors) != 1)}) and {survey}")
    return 0


def final_bias_columns(res) -> dict[str, np.ndarray]:
    """Each estimating mode's and sensor's bias estimate and sigma after the sensor's last dwell
    (m, and mrad for the azimuth)."""
    rows: dict[str, list] = {"mode": [], "sensor": []}
    names = [c.replace("_rad", "_mrad") for c in api.BIAS_COMPONENTS]
    for c in names:
        rows[c] = []
        rows[f"sigma_{c}"] = []
    scale = np.array([1.0, 1.0, 1.0, 1.0, 1e3])
    for li, m in enumerate(res.est.modes):
        if not m.estimates_bias:
            continue
        for s, sensor in enumerate(res.world.sensor_names):
            k = int(np.flatnonzero(res.world.dwell_sensor == s)[-1])
            rows["mode"].append(m.name)
            rows["sensor"].append(sensor)
            for c, name in enumerate(names):
                rows[name].append(res.est.bias_est[k, li, 0, s, c] * scale[c])
                rows[f"sigma_{name}"].append(res.est.bias_sigma[k, li, 0, s, c] * scale[c])
    return {k: np.array(v, dtype=object if k in ("mode", "sensor") else float) for k, v in rows.items()}


def recorded_results(paths, scn, survey, modes, association, progress):
    """The mission of ``--dwells`` (and ``--survey``) estimated (``api.run_recorded``), for ``run``
    and ``report``."""
    mission = api.load_dwells(paths, scn, survey=survey)
    # NaN by design (the truth, the survey of static movers without a point, the target columns
    # of unlabelled dwells): no warnings about invalid values and empty means
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return mission, api.run_recorded(mission, modes, association=association, progress=progress)


def run_dwells(paths, scn, survey, modes, association, out: Path, outputs, progress) -> int:
    """``run --dwells``: load the mission, estimate, write the run's files, print the final biases."""
    mission, res = recorded_results(paths, scn, survey, modes, association, progress)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        written = res.write(out, outputs)
    print(f"Biases after each sensor's last dwell ({', '.join(mission.sources)}; association "
          f"{res.scenario.tracker.association}):")
    print(format_columns(final_bias_columns(res)))
    for note in res.notes():
        print(f"note: {note}")
    print(f"wrote {len(written)} files to {out}: " + ", ".join(p.name for p in written))
    return 0


ROUND_TRIP_MODES = "surveyed,non_surveyed,tracks,surveyed@coupled"
"""The modes the round trip of issue 26 item 4 compares."""


def round_trip(scn, seed: int, folder, modes: str = ROUND_TRIP_MODES):
    """``export-4607`` of run 0 of ``seed``, then ``run --dwells FILE --survey FILE.survey.toml
    --association oracle``, against the direct ``run --runs 1 --seed N``: returns (times_s (K,),
    mode names, (K, L, 5) max over the sensors of |recorded - direct| bias estimate / the direct
    run's bias sigma)."""
    path, survey = api.export_4607(scn, seed, Path(folder) / "round_trip.4607")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        recorded = api.run_recorded(api.load_dwells([path], scn, survey=survey), modes, association="oracle")
    direct = api.run(scn, modes, runs=1, seed=seed)
    rel = np.abs(recorded.est.bias_est - direct.est.bias_est)[:, :, 0] / direct.est.bias_sigma[:, :, 0]
    return direct.times_s, direct.mode_names, rel.max(axis=2)


def round_trip_figure(times_s, names, rel, path) -> None:
    """The round trip's differences against time, one panel per bias component (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 5, figsize=(15, 3.2), sharey=True)
    for c, ax in enumerate(axes):
        for li, name in enumerate(names):
            ax.plot(times_s, rel[:, li, c], lw=0.8, label=name)
        ax.set_title(api.BIAS_COMPONENTS[c])
        ax.set_xlabel("time (s)")
    axes[0].set_ylabel("|recorded - direct| / sigma")
    axes[-1].legend(fontsize=7)
    fig.suptitle("Bias estimates through STANAG 4607 (export-4607, run --dwells) against the direct run")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    """``python -m core.commands.dwells [--seed N] [--figure FILE.png]``: measure the round trip
    on the paper scenario, print the largest difference per mode and component (a Markdown table)
    and draw the figure."""
    import argparse
    import tempfile

    p = argparse.ArgumentParser(prog="python -m core.commands.dwells", description=main.__doc__)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO))
    p.add_argument("--figure", default=None, metavar="FILE.png")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        t, names, rel = round_trip(api.load_scenario(args.scenario), args.seed, folder)
    print("| mode | " + " | ".join(api.BIAS_COMPONENTS) + " |")
    print("|---" * (1 + len(api.BIAS_COMPONENTS)) + "|")
    for li, name in enumerate(names):
        print(f"| {name} | " + " | ".join(f"{v:.4f}" for v in rel[:, li].max(axis=0)) + " |")
    if args.figure:
        round_trip_figure(t, names, rel, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
