"""``gmti-bias plan``: where more surveyed reflectors help most (``api.reflector_map``,
``api.choose_reflectors``).

Writes into ``--out``:

* ``plan.csv``: one row per cell, ``east_km, north_km, rms_htle_m, weakest_bias_sigma`` -- the
  bound on the target's time-averaged RMS HTLE with one more surveyed reflector there, and the
  least-observable bias direction's posterior/prior sigma with it;
* ``plan.png``: that map, with the scenario's static movers (the used fiducials filled), the
  movers' paths, the sensors' directions and the chosen cells numbered;
* ``chosen.csv``: row 0 the scenario as it is, then the reflectors in the order placed
  (``order, east_km, north_km, predicted_rms_htle_m, bound_rms_htle_m``, and with ``--runs``
  the coupled estimator's Monte-Carlo figure and its 95 % interval);
* ``planned.toml``: the scenario with them added (it loads back to the same scenario).
"""
from __future__ import annotations

import argparse
import csv
import textwrap
import time
from pathlib import Path

import numpy as np

from core import api
from core.commands.arguments import int_in_range, out_dir


def _cells_cost(v: int) -> str:
    """What ``--cells v`` out of range would have cost (the refusal's second half)."""
    mb = v * v * 8 * (2 + 2 * 25 + 4) / 2**20
    return (f": {v}x{v} = {v * v} cells would need about {mb:.0f} MB for the map's arrays and its CSV about "
            f"{v * v * 40 / 2**20:.0f} MB (the bound itself is computed at {api.PLAN_NODES}x{api.PLAN_NODES} "
            "points, ~1 s, whatever the cells)")


class PlanCommand:
    """The ``plan`` subcommand (registered in core/commands/cli.py)."""

    name = "plan"
    help = ("where one more surveyed reflector helps most: a map of the bound (PCRLB) with a reflector at each "
            "cell, K reflectors chosen greedily, the planned scenario")

    def configure(self, p: argparse.ArgumentParser) -> None:
        p.description = ("Where one more surveyed reflector helps most: the bound (posterior CRLB) on the target's "
                         "time-averaged RMS HTLE with a reflector at each cell of the terrain square, K reflectors "
                         "placed one after another on it, and the planned scenario. Writes plan.csv, plan.png, "
                         "chosen.csv and planned.toml into --out (docs/planning.md).")
        p.add_argument("--scenario", default=str(api.DEFAULT_SCENARIO), help="scenario TOML (default: %(default)s)")
        p.add_argument("--mode", default="surveyed",
                       help="surveyed, surveyed@coupled (a union with surveyed), tracks or tracks@coupled "
                            "(with tracks the reflectors become the only fiducials); default %(default)s")
        p.add_argument("--target", default=None,
                       help="the moving target the map is for (default: all movers together)")
        p.add_argument("--add", type=int_in_range("--add", 0, api.PLAN_MAX_REFLECTORS, " (reflectors to place)"),
                       default=3, metavar="K", help="reflectors to place, greedily (default 3; 0: the map only)")
        p.add_argument("--cells", type=int_in_range("--cells", *api.PLAN_CELLS_RANGE, " (cells per axis)", _cells_cost),
                       default=40, help="cells per axis of the map (default 40)")
        p.add_argument("--runs", type=int_in_range("--runs", 0, 10000), default=0,
                       help=f"Monte-Carlo runs of {api.PLAN_MONTE_CARLO_MODE} per plan (default 0: the bound only)")
        p.add_argument("--seed", type=int_in_range("--seed", 0, 2**63 - 1), default=1,
                       help="the run the bound is linearised at, and the Monte Carlo's seed (default 1)")
        p.add_argument("--out", required=True, help="output folder (created)")

    def __call__(self, args) -> int:
        return plan(args.scenario, args.mode, args.target, args.add, args.cells, args.runs, args.seed, args.out)


COMMAND = PlanCommand()


def plan(scenario: str, mode: str, target: str | None, add: int, cells: int, runs: int, seed: int, out: str) -> int:
    """The command: compute, print, write the four files. Every check before any computation."""
    out_path = out_dir(out)
    scn = api.load_scenario(scenario)
    api.plan_kind(mode)  # one line naming the mode and the modes allowed
    t0 = time.perf_counter()
    maps: list = []
    choices = api.choose_reflectors(scn, mode, target, k=add, cells=cells, seed=seed, runs=runs, maps=maps,
                                    with_baseline=True)
    first = maps[0]
    planned = api.with_reflectors(scn, [(c.east_km, c.north_km) for c in choices if c.order], mode)
    text = api.scenario_to_toml(planned)
    if api.parse_scenario_text(text, "planned.toml", base_dir=Path(scenario).resolve().parent) != planned:
        raise ValueError("planned.toml: does not load back to the planned scenario")  # pragma: no cover
    out_path.mkdir(parents=True, exist_ok=True)
    _write_map_csv(out_path / "plan.csv", first)
    _write_chosen_csv(out_path / "chosen.csv", choices, runs)
    (out_path / "planned.toml").write_text(text)
    plot_plan(out_path / "plan.png", first, scn, [c for c in choices if c.order])
    print(first.statement)
    print(f"map: {cells}x{cells} cells in {first.seconds:.2f} s; bound without a reflector "
          f"{first.baseline_rms_htle_m:.3f} m, best cell {first.best()[2]:.3f} m, worst "
          f"{float(np.nanmax(first.rms_htle_m)):.3f} m")
    for c in choices:
        where = "as it is" if not c.order else f"#{c.order} at ({c.east_km:+.2f}, {c.north_km:+.2f}) km"
        mc = (f"; Monte Carlo {c.monte_carlo_rms_htle_m:.3f} m [{c.monte_carlo_lo_m:.3f}, {c.monte_carlo_hi_m:.3f}] "
              f"({c.runs} runs, {c.monte_carlo_mode})" if c.runs else "")
        print(f"  {where}: predicted {c.predicted_rms_htle_m:.3f} m, bound {c.bound_rms_htle_m:.3f} m{mc}")
    print(f"wrote plan.csv, plan.png, chosen.csv, planned.toml to {out_path} ({time.perf_counter() - t0:.1f} s)")
    return 0


def _write_map_csv(path: Path, m) -> None:
    E, N = np.meshgrid(m.east_km, m.north_km)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["east_km", "north_km", "rms_htle_m", "weakest_bias_sigma"])
        for e, n, r, s in zip(E.ravel(), N.ravel(), m.rms_htle_m.ravel(), m.weakest_bias_sigma.ravel(), strict=True):
            w.writerow([f"{e:.6g}", f"{n:.6g}", f"{r:.6g}", f"{s:.6g}"])


CHOSEN_COLUMNS = ("order", "name", "east_km", "north_km", "predicted_rms_htle_m", "bound_rms_htle_m")
MONTE_CARLO_COLUMNS = ("monte_carlo_mode", "runs", "monte_carlo_rms_htle_m", "monte_carlo_lo_m", "monte_carlo_hi_m")


def _write_chosen_csv(path: Path, choices, runs: int) -> None:
    cols = CHOSEN_COLUMNS + (MONTE_CARLO_COLUMNS if runs else ())
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for c in choices:
            w.writerow([v if isinstance(v, (int, str)) else f"{v:.6g}" for v in (getattr(c, k) for k in cols)])


def plot_plan(path, m, scn, chosen) -> None:
    """The map (PNG): the bound per cell, static movers, movers' paths, sensors' directions, chosen cells."""
    from matplotlib.figure import Figure

    geo = api.scene_geometry(scn)
    fig = Figure(figsize=(7.6, 6.6), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    h = (m.east_km[1] - m.east_km[0]) / 2
    im = ax.imshow(m.rms_htle_m, origin="lower", cmap="viridis_r", interpolation="nearest",
                   extent=(m.east_km[0] - h, m.east_km[-1] + h, m.north_km[0] - h, m.north_km[-1] + h))
    cb = fig.colorbar(im, ax=ax, shrink=0.85)
    cb.set_label(f"bound on the RMS HTLE with a reflector there (m); without: {m.baseline_rms_htle_m:.3f} m")
    for path_en in geo.mover_path_en_m:
        ax.plot(path_en[:, 0] / 1000, path_en[:, 1] / 1000, color="white", lw=1.0, alpha=0.8)
    used = 0 if api.plan_kind(m.mode) == "tracks" else scn.fiducials.static_movers_used  # tracks: none used
    st = geo.static_en_m / 1000
    if len(st):
        ax.scatter(st[:used, 0], st[:used, 1], marker="^", s=60, c="tab:red", edgecolors="white", zorder=3,
                   label="fiducials used")
        ax.scatter(st[used:, 0], st[used:, 1], marker="^", s=60, facecolors="none", edgecolors="tab:red",
                   zorder=3, label="static movers not used")
    for c in chosen:
        ax.scatter([c.east_km], [c.north_km], marker="*", s=220, c="gold", edgecolors="black", zorder=4)
        ax.annotate(str(c.order), (c.east_km, c.north_km), xytext=(6, 6), textcoords="offset points",
                    fontsize=11, weight="bold", color="black")
    half = float(m.east_km[-1] + h)
    for s in scn.sensors:  # an arrow towards each sensor, from the middle of the map to its edge
        u = np.array([np.sin(s.bearing_rad), np.cos(s.bearing_rad)])
        u = u / np.abs(u).max()
        ax.annotate("", xy=tuple(0.97 * half * u), xytext=tuple(0.55 * half * u),
                    arrowprops=dict(arrowstyle="->", color="tab:orange", lw=2))
        ax.annotate(f"to {s.name}\n({s.standoff_m / 1000:.0f} km)", tuple(0.5 * half * u), color="tab:orange",
                    fontsize=8, ha="center", va="center")
    ax.set_xlabel("east of the region centre (km)")
    ax.set_ylabel("north (km)")
    ax.set_title("\n".join(textwrap.wrap(m.statement, 95)), fontsize=7)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.09), ncol=2, fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(path)


def plan_bench(scenario=api.DEFAULT_SCENARIO, repeats: int = 5, out=print) -> dict:
    """Seconds for a 40x40 map of the scenario (surveyed), median of ``repeats`` after one warm
    call, printed with the load average (``gmti-bias bench``)."""
    import os

    scn = api.load_scenario(scenario)
    api.reflector_map(scn, "surveyed", cells=40)
    times = [api.reflector_map(scn, "surveyed", cells=40).seconds for _ in range(repeats)]
    fig = {"plan_40x40_s": float(np.median(times)), "plan_40x40_all_s": times}
    out(f"reflector map (gmti-bias plan), 40x40 cells, surveyed: {fig['plan_40x40_s']:.2f} s (median of {repeats}, "
        f"{min(times):.2f}-{max(times):.2f} s; goal < 2 s; load average {os.getloadavg()[0]:.1f})")
    return fig
