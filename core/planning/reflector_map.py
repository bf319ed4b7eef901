"""Where one more surveyed reflector helps most: a map of the bound with a reflector at each cell.

What the map is
---------------
For a mode and a target of interest (one mover, or all movers together), each cell of a
``cells x cells`` grid over the terrain square holds the posterior CRLB (``core.evaluation.pcrlb``,
its ``surveyed`` information set) on the target's RMS horizontal position error, time-averaged
over the scenario's window as ``Results.mean_pcrlb`` averages it, *if one more surveyed
reflector stood at that cell*: a static mover with the scenario's survey prior
(``fiducials.survey_sigma_m``), detected with ``detection.static_probability``, whose reports
enter the bound like every used static mover's. It is the best any estimator could do with
it -- a lower bound, linearised at the true trajectory of one simulated run (seed ``seed``:
its true biases and detections), not a Monte-Carlo figure. Beside it, ``weakest_bias_sigma``:
the least-observable bias direction's posterior sigma over its prior sigma (dimensionless, in
the prior-whitened bias space of ``core.evaluation.observability``: 1 = nothing learned),
the worse of the sensors, from the bound's bias covariance averaged over the window.

Modes: a reflector is a *surveyed* fiducial.

* ``surveyed`` and its unions and ``@coupled`` variants (every mode whose bound is the
  ``surveyed`` set): the reflector is added after the scenario's used fiducials
  (``edits.add_static_mover(fiducial=True)``).
* ``tracks``, ``tracks@coupled``: the reflector becomes the only surveyed fiducial. The
  planned scenario is the scenario with ``static_movers_used = 0`` and the reflector inserted
  first (``static_movers_used = 1``), bounded in the ``surveyed`` set; the baseline (no
  reflector) is the ``tracks`` bound (the movers alone). The Monte Carlo of a plan runs
  ``surveyed@coupled`` on it.
* Refused: ``no_bias`` (biases known: nothing to gain), ``non_surveyed`` (no surveyed
  fiducial set) and the modes that estimate no bias.

How it is computed
------------------
The full bound's recursion (``pcrlb._advance``, the same compiled kernels and state layout:
both sensors' biases, the used static movers and the reflector, every mover's (s, s_dot)) is
run for many reflector positions at once, one per column of the kernel's run axis, against the
one run's measurements (the reflector's detections drawn from their own stream of the seed,
``reflector_detections``). A full recursion per cell (1600 for 40 x 40) takes 15-40 s, so the
recursion runs at ``nodes x nodes`` Chebyshev points (second kind, ``PLAN_NODES`` = 6) of the
grid's span and the cells are interpolated (barycentric Lagrange, tensor product): the bound
varies with the reflector's position only through its reports' geometry, smoothly. The
time-averaged RMS is interpolated as it is; the weakest direction from the interpolated
window-averaged bias covariances (whose entries are smooth; their largest eigenvalue need not
be). ``exact=True`` runs the recursion at every cell instead. Against it, over 40 x 40 cells:
at most 1e-5 relative (paper scenario, surveyed), 1.2e-4 (tracks), 9e-4 (the same over an 80 km
terrain); docs/planning.md, tests/planning/.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from core.budget import check_scenario
from core.estimation.modes import Mode, parse_mode
from core.evaluation import pcrlb as pc
from core.evaluation.observability import weakest_sigma_ratio
from core.evaluation.result_metrics import PCRLB_MAX_STATES
from core.models.bias_dynamics import N_BIAS, ou_transition
from core.models.measurement import measure
from core.scenario import Scenario
from core.scenario.edits import add_static_mover, inside_terrain_km
from core.simulation import World, bias_sigmas, build_world, simulate

PLAN_NODES = 6
"""Chebyshev points per axis at which the map's bound is computed in full (then interpolated)."""

CELLS_RANGE = (2, 200)
"""Allowed cells per axis of a map."""

PLAN_BLOCK_DWELLS = 16
"""Dwells per call of the compiled recursion; the bias covariance is sampled at each block's end."""

MAX_COLUMNS = 256
"""Reflector positions run through the recursion together (memory: ~0.4 MB each on the paper scenario)."""

PLAN_MAX_STATES = PCRLB_MAX_STATES + 2
"""Largest joint state of the map's bound: the project's bound's (``PCRLB_MAX_STATES``) and the reflector."""

REFLECTOR_DETECTION_STREAM = 0x5EF1
"""Mixed with the seed into the generator of the reflector's detections (its own stream)."""

MONTE_CARLO_MODE = "surveyed@coupled"
"""The estimator whose Monte-Carlo RMS a plan reports: the coupled estimator with the surveyed fiducials."""


@dataclass(frozen=True)
class ReflectorMap:
    """The bound with one more surveyed reflector at each cell (module docstring).

    east_km : (nx,) cell centres east of the region centre; north_km : (ny,) north of it.
    rms_htle_m : (ny, nx) the time-averaged bound on the target's RMS HTLE with a reflector at
        (north_km[i], east_km[j]) (m).
    weakest_bias_sigma : (ny, nx) the least-observable bias direction's sigma with it,
        posterior over prior (dimensionless, prior-whitened; the worse of the sensors).
    baseline_rms_htle_m, baseline_weakest_bias_sigma : the same without a reflector.
    mode : the mode asked for; target : the mover (None: all movers); survey_sigma_m : the
    reflector's survey sigma (m); seconds : compute time; nodes : Chebyshev points per axis
    (0: every cell computed in full); statement : one line saying what the map is.
    """

    east_km: np.ndarray
    north_km: np.ndarray
    rms_htle_m: np.ndarray
    weakest_bias_sigma: np.ndarray
    baseline_rms_htle_m: float
    baseline_weakest_bias_sigma: float
    mode: str
    target: str | None
    survey_sigma_m: float
    seconds: float
    nodes: int
    statement: str

    def best(self) -> tuple[float, float, float]:
        """(east_km, north_km, rms_htle_m) of the cell with the lowest bound (the first if tied)."""
        i, j = np.unravel_index(int(np.nanargmin(self.rms_htle_m)), self.rms_htle_m.shape)
        return float(self.east_km[j]), float(self.north_km[i]), float(self.rms_htle_m[i, j])


# ----------------------------------------------------------------------------- modes


PLAN_MODES = ("surveyed", "surveyed@coupled", "tracks", "tracks@coupled")
"""The single modes the map answers, to offer in a choice (``plan_kind`` also takes a union with
surveyed, e.g. ``surveyed+tracks``); the others are refused in one line."""


def plan_kind(mode: Mode | str) -> str:
    """How a mode is planned: "surveyed" (reflectors join the used fiducials) or "tracks" (the
    reflectors are the only fiducials); a mode the map cannot answer raises ValueError."""
    m = parse_mode(mode) if isinstance(mode, str) else mode
    if not m.unbiased and "surveyed" in m.fiducials:
        return "surveyed"
    if m.fiducials == frozenset({"tracks"}):
        return "tracks"
    why = ("the biases are known: a reflector has nothing to add" if m.unbiased
           else "it uses no surveyed fiducial" if m.fiducials else "it estimates no bias")
    raise ValueError(f"mode = {m.name!r}: the reflector map cannot answer it ({why}); allowed: "
                     f"{', '.join(PLAN_MODES)} (or a union with surveyed)")


def planning_base(scn: Scenario, mode: Mode | str) -> Scenario:
    """The scenario reflectors are added to: ``scn`` itself for the surveyed modes; for tracks,
    ``scn`` with ``static_movers_used = 0`` (the reflectors become the only fiducials)."""
    if plan_kind(mode) == "tracks" and scn.fiducials.static_movers_used:
        from core.scenario import with_overrides

        return with_overrides(scn, **{"fiducials.static_movers_used": 0})
    return scn


def with_reflectors(scn: Scenario, positions, mode: Mode | str = "surveyed") -> Scenario:
    """The scenario with surveyed reflectors at ``positions`` ((east_km, north_km), ...) added as
    fiducials, in order (``edits.add_static_mover``), on ``planning_base(scn, mode)``."""
    out = planning_base(scn, mode)
    for e_km, n_km in positions:
        out = add_static_mover(out, float(e_km), float(n_km), fiducial=True)
    return out


def target_index(world: World, target: str | None) -> np.ndarray:
    """World indices of the movers the map is for: every mover, or the one named."""
    movers = world.mover_index
    if not movers.size:
        raise ValueError("targets: the scenario has no moving target; the reflector map predicts the movers' HTLE")
    if target is None or target == "all_movers":
        return movers
    names = [world.target_names[j] for j in movers]
    if target not in names:
        raise ValueError(f"target = {target!r}: not a moving target of the scenario; allowed: "
                         f"{', '.join(names)} (or none: all movers)")
    return movers[[names.index(target)]]


def check_cells(cells) -> int:
    """``cells`` as an int in ``CELLS_RANGE``, else ValueError saying what the range means."""
    lo, hi = CELLS_RANGE
    if isinstance(cells, bool) or not isinstance(cells, (int, np.integer)) or not lo <= cells <= hi:
        raise ValueError(f"cells = {cells!r}: must be an integer in [{lo}, {hi}] per axis ({hi}: "
                         f"{hi * hi} cells, a few MB; the bound itself is computed at {PLAN_NODES}x{PLAN_NODES} "
                         "points whatever the cells)")
    return int(cells)


# ----------------------------------------------------------------------------- interpolation


def chebyshev_points(a: float, b: float, n: int) -> np.ndarray:
    """(n,) Chebyshev points of the second kind on [a, b], from a to b (both ends included)."""
    j = np.arange(n)
    return 0.5 * (a + b) - 0.5 * (b - a) * np.cos(np.pi * j / (n - 1))


def barycentric_matrix(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(x.size, n) matrix M with M @ f = the polynomial through (nodes, f) at x (Berrut and
    Trefethen 2004, second-kind Chebyshev weights (-1)^j, halved at the ends)."""
    n = nodes.size
    w = (-1.0) ** np.arange(n)
    w[[0, -1]] *= 0.5
    d = x[:, None] - nodes[None]
    hit = np.isclose(d, 0.0, rtol=0.0, atol=1e-12 * max(1.0, float(np.ptp(nodes))))
    with np.errstate(divide="ignore", invalid="ignore"):
        M = w / d
    M = np.where(hit.any(axis=1, keepdims=True), hit.astype(float), M)
    return M / M.sum(axis=1, keepdims=True)


# ----------------------------------------------------------------------------- the recursion


def _reflector_jacobians(world, ks, X, J, bias, sig):
    """Whitened Jacobians (Kc, C, 3, 7) of dwells ks' reports of reflectors at X (C, 3) ECEF
    (J (C, 3, 2) = dX/d(e, n)), at the dwell sensor's bias (Kc, 1, 5): its 5 bias columns, then (e, n)."""
    Xs, Vs, Rs = world.sensor_ecef[ks], world.sensor_vel_ecef[ks], world.sensor_R_enu_ecef[ks]
    _, dd, _, db = measure(X[None], np.zeros_like(X)[None], Xs[:, None], Rs[:, None], Vs[:, None], bias,
                           jacobian=True)
    H = np.empty(db.shape[:-1] + (N_BIAS + 2,))
    H[..., :N_BIAS] = db
    H[..., N_BIAS:] = dd @ (Rs[:, None] @ J[None])
    return H / sig[:, None]


def cell_bounds(world: World, meas, scn: Scenario, reflector_en_m: np.ndarray, reflector_seen: np.ndarray,
                movers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The surveyed-set bound of ``scn`` (run 0 of ``meas``) with one more surveyed static
    mover at each of ``reflector_en_m`` (C, 2) (m), detected at the dwells where
    ``reflector_seen`` (K, C) holds (a column never detected: the bound without it).

    Returns the time-averaged bound on the RMS HTLE of ``movers`` (world indices) over the
    window (C,) (m) and the window-averaged bias covariance (C, S, 5, 5), sampled at the end of
    each block of ``PLAN_BLOCK_DWELLS`` dwells in the window.
    """
    U = min(scn.fiducials.static_movers_used, world.static_index.size)
    lay = pc._Layout(world.n_sensors, world.static_index[:U], world.mover_index)
    C, K, Tm, nb = reflector_en_m.shape[0], world.dwell_t_s.size, lay.movers.size, lay.nb
    Tu, n = U + 1 + Tm, lay.n + 2
    sigma_b, tau_b = bias_sigmas(scn.bias)
    fb, qb = ou_transition(np.diff(world.dwell_t_s, prepend=world.dwell_t_s[:1]), np.maximum(tau_b, 1e-9), sigma_b)
    dt = np.diff(world.dwell_t_s, prepend=world.dwell_t_s[:1]).astype(float)
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    mover_prior = np.array([pc.DIFFUSE_SIGMA_M**2, scn.tracker.initial_speed_sigma_mps**2])
    P = np.zeros((1, C, n, n))
    d0 = np.concatenate([np.tile(sigma_b**2, lay.S), np.full(2 * (U + 1), scn.fiducials.survey_sigma_m**2),
                         np.tile(mover_prior, Tm)])
    P[..., np.arange(n), np.arange(n)] = d0
    truth = pc._truth(world, lay)
    Xr, _, Jr = world.frame.ground(reflector_en_m, jacobian=True)
    det0 = meas.detected[:, 0, lay.targets]  # (K, U + Tm)
    det = np.empty((K, C, Tu), bool)
    det[:, :, :U], det[:, :, U], det[:, :, U + 1:] = det0[:, None, :U], reflector_seen, det0[:, None, U:]
    pick = np.isin(lay.movers, movers)
    seen_movers = np.logical_or.accumulate(det0[:, U:], axis=0)[:, pick]  # (K, Tp), the same in every column
    start, end = scn.time.start_s, scn.time.end_s
    in_win = (world.dwell_t_s >= start) & (world.dwell_t_s <= end)
    sets = pc.BoundSets(np.zeros(1, np.int64), np.zeros(1, bool), np.ones(1, bool))
    states = pc.BoundStates(nb, U + 1, mover_prior, float(scn.tracker.quiet_q_m2ps3))
    seen = np.zeros((C, Tu), bool)
    mcols = nb + 2 * (U + 1) + 2 * np.flatnonzero(pick)  # the picked movers' arc-length columns
    htle_sum, htle_n = np.zeros(C), 0
    bias_sum, bias_n = np.zeros((C, nb, nb)), 0
    bias_true = meas.bias_true[:, 0]  # (K, S, 5)
    for k0 in range(0, K, PLAN_BLOCK_DWELLS):
        ks = np.arange(k0, min(k0 + PLAN_BLOCK_DWELLS, K))
        b = bias_true[ks, world.dwell_sensor[ks]][:, None]  # (Kc, 1, 5)
        H0 = pc._dwell_jacobians(lay, ks, world, truth, b, sig)[:, 0]  # (Kc, U + Tm, 3, 7)
        H = np.empty((ks.size, 1, C, Tu, 3, N_BIAS + 2))
        H[:, 0, :, :U] = H0[:, None, :U]
        H[:, 0, :, U] = _reflector_jacobians(world, ks, Xr, Jr, b, sig)
        H[:, 0, :, U + 1:] = H0[:, None, U:]
        diag = np.empty((ks.size, 1, C, n))
        pc._advance(P, seen, pc.BoundDwells(dt[ks], fb[ks], qb[ks], world.dwell_sensor[ks].astype(np.int64), H,
                                            np.ascontiguousarray(det[ks])), sets, states, diag)
        w = in_win[ks]
        if w.any():
            tr = np.where(seen_movers[ks][w][:, None], np.maximum(diag[w, 0][..., mcols], 0.0), np.nan)
            ok = seen_movers[ks][w].any(axis=1)  # (Kw,) some picked mover seen (the same in every column)
            htle_sum += np.sqrt(_nanmean2(tr[ok])).sum(axis=0)
            htle_n += int(ok.sum())
        if in_win[ks[-1]]:
            bias_sum += P[0, :, :nb, :nb]
            bias_n += 1
    rms = htle_sum / htle_n if htle_n else np.full(C, np.nan)
    bias = bias_sum / max(bias_n, 1)
    S = lay.S
    blocks = np.stack([bias[:, N_BIAS * s:N_BIAS * (s + 1), N_BIAS * s:N_BIAS * (s + 1)] for s in range(S)], axis=1)
    return rms, (blocks if bias_n else np.full((C, S, N_BIAS, N_BIAS), np.nan))


def _nanmean2(tr: np.ndarray) -> np.ndarray:
    """Mean over the last axis ignoring NaN (0 where all are NaN), without a warning."""
    ok = ~np.isnan(tr)
    return np.where(ok, tr, 0.0).sum(axis=-1) / np.maximum(ok.sum(axis=-1), 1)


def reflector_detections(world: World, scn: Scenario, seed: int) -> np.ndarray:
    """(K,) the dwells at which a reflector is detected: ``detection.static_probability``, from
    its own stream of the seed (every cell the same draw)."""
    rng = np.random.default_rng([REFLECTOR_DETECTION_STREAM, int(seed)])
    return rng.random(world.dwell_t_s.size) < scn.detection.static_probability


# ----------------------------------------------------------------------------- the map


def cell_centres_km(scn: Scenario, cells: int) -> np.ndarray:
    """(cells,) cell centres along one axis of the terrain square (km from the region centre)."""
    half = inside_terrain_km(scn)
    return -half + (np.arange(cells) + 0.5) * (2 * half / cells)


def _build(scn: Scenario) -> World:
    check_scenario(scn)
    return build_world(scn)


def reflector_map(scn: Scenario, mode: Mode | str, target: str | None = None, cells: int = 40, seed: int = 1,
                  exact: bool = False, nodes: int = PLAN_NODES, prepare=None) -> ReflectorMap:
    """The map of the bound with one more surveyed reflector at each cell (module docstring).

    mode : a surveyed or tracks mode (``plan_kind``); target : a mover's name, or None for all
    movers; cells : per axis (``CELLS_RANGE``); seed : the simulated run the bound is linearised
    at; exact : compute every cell in full instead of interpolating from ``nodes x nodes`` points;
    prepare : scenario -> World (``api.prepare``, its cache; default ``build_world`` after the
    budget check).
    """
    t0 = time.perf_counter()
    m = parse_mode(mode) if isinstance(mode, str) else mode
    kind = plan_kind(m)
    cells = check_cells(cells)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    base = planning_base(scn, m)
    world = (prepare or _build)(base)
    movers = target_index(world, target)
    n_states = 5 * world.n_sensors + 2 * (min(base.fiducials.static_movers_used, world.static_index.size) + 1) \
        + 2 * world.mover_index.size
    if n_states > PLAN_MAX_STATES:
        raise ValueError(f"targets: the map's bound would have {n_states} states (biases, fiducials, the reflector, "
                         f"2 per mover); at most {PLAN_MAX_STATES} (its cost grows as the cube of the states)")
    meas = simulate(world, base, 1, np.random.default_rng(seed))
    axis = cell_centres_km(base, cells)
    pts = axis if exact or cells <= nodes else chebyshev_points(axis[0], axis[-1], nodes)
    E, N = np.meshgrid(pts, pts)  # (ny, nx) node grid: rows north, columns east
    en = 1000.0 * np.concatenate([np.stack([E.ravel(), N.ravel()], axis=1), np.zeros((1, 2))])
    seen = np.repeat(reflector_detections(world, base, seed)[:, None], en.shape[0], axis=1)
    seen[:, -1] = False  # the last column: no reflector, the baseline
    parts = [cell_bounds(world, meas, base, en[c:c + MAX_COLUMNS], seen[:, c:c + MAX_COLUMNS], movers)
             for c in range(0, en.shape[0], MAX_COLUMNS)]
    rms, cov = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    sigma = bias_sigmas(base.bias)[0]
    g = pts.size
    if pts is axis:
        rms_map, cov_map = rms[:-1].reshape(g, g), cov[:-1].reshape(g, g, *cov.shape[1:])
    else:
        M = barycentric_matrix(pts, axis)
        rms_map = M @ rms[:-1].reshape(g, g) @ M.T
        cov_map = np.einsum("ia,abskl,jb->ijskl", M, cov[:-1].reshape(g, g, *cov.shape[1:]), M)
    weakest = weakest_sigma_ratio(cov_map, sigma).max(axis=-1)
    base_weakest = float(weakest_sigma_ratio(cov[-1], sigma).max())
    who = "all movers" if target is None or target == "all_movers" else target
    how = "every cell in full" if pts is axis else f"{g}x{g} Chebyshev points, interpolated"
    statement = (f"Lower bound (posterior CRLB, linearised at run seed {seed}'s truth) on the RMS HTLE of {who}, "
                 f"time-averaged over {base.time.start_s:g}-{base.time.end_s:g} s, with one more surveyed reflector "
                 f"(survey sigma {base.fiducials.survey_sigma_m:g} m) at the cell, mode {m.name} "
                 f"({'beside the used fiducials' if kind == 'surveyed' else 'as the only fiducial'}); {how}")
    return ReflectorMap(axis.copy(), axis.copy(), rms_map, weakest, float(rms[-1]), base_weakest, m.name,
                        None if target == "all_movers" else target, float(base.fiducials.survey_sigma_m),
                        time.perf_counter() - t0, 0 if pts is axis else g, statement)


__all__ = ["ReflectorMap", "reflector_map", "with_reflectors", "planning_base", "plan_kind", "cell_bounds",
           "chebyshev_points", "barycentric_matrix", "cell_centres_km", "check_cells", "target_index",
           "PLAN_NODES", "CELLS_RANGE", "MONTE_CARLO_MODE", "reflector_detections"]
