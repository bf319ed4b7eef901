"""Choose for me: k reflectors placed one after another, greedy on the reflector map.

The first goes to the best cell of ``reflector_map``; the map is then computed again on the
scenario with it added (``with_reflectors``), the second goes to that map's best cell, and so
on. Each choice carries what the map predicted for it (the bound at the chosen cell), the full
bound once it is placed (the next map's baseline: ``pcrlb`` of the planned scenario, no
interpolation) and, with ``runs > 0``, the Monte-Carlo RMS HTLE of the coupled estimator
(``MONTE_CARLO_MODE``) on the planned scenario with its 95 % BCa interval over the runs
(``core.evaluation.intervals``, ``Results.rms_htle_bootstrap``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.estimation.modes import Mode, parse_mode
from core.planning.reflector_map import (
    MONTE_CARLO_MODE,
    PLAN_NODES,
    plan_kind,
    reflector_map,
    with_reflectors,
)
from core.scenario import Scenario

MAX_REFLECTORS = 20
"""Most reflectors ``choose_reflectors`` places."""


@dataclass(frozen=True)
class ReflectorChoice:
    """The order-th reflector of a greedy plan (1-based; order 0: the scenario as it is).

    east_km, north_km : where it goes (a cell centre of the map it was chosen on; NaN for order 0).
    predicted_rms_htle_m : that map's bound at the cell (interpolated unless the map was exact;
        order 0: the bound without a reflector).
    bound_rms_htle_m : the full bound with reflectors 1..order placed (no interpolation).
    monte_carlo_rms_htle_m, monte_carlo_lo_m, monte_carlo_hi_m : the time-averaged RMS HTLE of
        ``monte_carlo_mode`` over ``runs`` Monte-Carlo runs with reflectors 1..order, and its
        95 % interval (NaN with runs = 0; the interval NaN with one run). The mode is
        ``MONTE_CARLO_MODE`` but for order 0 of a tracks plan (``tracks@coupled``).
    name : the reflector's name in the planned scenario ("" for order 0).
    """

    order: int
    east_km: float
    north_km: float
    predicted_rms_htle_m: float
    bound_rms_htle_m: float
    name: str
    runs: int = 0
    monte_carlo_rms_htle_m: float = np.nan
    monte_carlo_lo_m: float = np.nan
    monte_carlo_hi_m: float = np.nan
    monte_carlo_mode: str = ""


def monte_carlo_rms(scn: Scenario, mode: str, target: str | None, runs: int, seed: int,
                    run) -> tuple[float, float, float]:
    """(rms, lo, hi): the time-averaged RMS HTLE of ``mode`` on ``scn`` over ``runs`` Monte-Carlo
    runs of ``run`` (``api.run``) and its 95 % BCa interval (NaN with one run)."""
    res = run(scn, modes=[mode], runs=runs, seed=seed)
    name = res.mode_names[0]
    boot = res.rms_htle_bootstrap
    who = boot.targets[-1] if target is None or target == "all_movers" else target
    lo, hi = boot.interval(name, who)
    return float(res.mean_rms_htle(name, target or "all_movers")), lo, hi


def check_count(k, what: str = "k") -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= MAX_REFLECTORS:
        raise ValueError(f"{what} = {k!r}: must be an integer in [0, {MAX_REFLECTORS}] (reflectors to place)")
    return int(k)


def choose_reflectors(scn: Scenario, mode: Mode | str, target: str | None = None, k: int = 3, cells: int = 40,
                      seed: int = 1, runs: int = 0, nodes: int = PLAN_NODES,
                      maps: list | None = None, with_baseline: bool = False, prepare=None,
                      run=None) -> list[ReflectorChoice]:
    """k reflectors placed greedily (module docstring); ``maps``, if a list, receives the k + 1
    maps computed (the last one, with all k placed, gives the last choice's full bound);
    with_baseline: the first choice is order 0, the scenario as it is (its bound and Monte Carlo).
    prepare : scenario -> World (``reflector_map``); run : ``api.run``, needed when runs > 0."""
    m = parse_mode(mode) if isinstance(mode, str) else mode
    plan_kind(m)
    k = check_count(k)
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or not 0 <= runs <= 10000:
        raise ValueError(f"runs = {runs!r}: must be an integer in [0, 10000] (0: no Monte Carlo)")
    if runs and run is None:
        raise ValueError("runs > 0 needs run (api.run): call api.choose_reflectors")
    positions: list[tuple[float, float]] = []
    computed = [reflector_map(scn, m, target, cells, seed, nodes=nodes, prepare=prepare)]
    for _ in range(k):
        e, n, _ = computed[-1].best()
        positions.append((e, n))
        computed.append(reflector_map(with_reflectors(scn, positions, m), "surveyed", target, cells, seed,
                                      nodes=nodes, prepare=prepare))
    if maps is not None:
        maps.extend(computed)
    choices = []
    if with_baseline:
        mc_mode = "tracks@coupled" if plan_kind(m) == "tracks" else MONTE_CARLO_MODE
        mc = monte_carlo_rms(scn, mc_mode, target, runs, seed, run) if runs else (np.nan,) * 3
        b = computed[0].baseline_rms_htle_m
        choices.append(ReflectorChoice(0, np.nan, np.nan, b, b, "", runs, *mc, mc_mode if runs else ""))
    for i, (e, n) in enumerate(positions):
        planned = with_reflectors(scn, positions[:i + 1], m)
        name = planned.static_movers[planned.fiducials.static_movers_used - 1].name
        mc = monte_carlo_rms(planned, MONTE_CARLO_MODE, target, runs, seed, run) if runs else (np.nan,) * 3
        choices.append(ReflectorChoice(i + 1, e, n, computed[i].best()[2], computed[i + 1].baseline_rms_htle_m,
                                       name, runs, *mc, MONTE_CARLO_MODE if runs else ""))
    return choices
