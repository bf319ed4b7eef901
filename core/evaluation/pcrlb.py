"""Posterior Cramer-Rao lower bound (PCRLB) of the joint bias and target state, per mode.

What is bounded
---------------
The mean square error of *any* estimator of the joint state of one Monte-Carlo run, given the
measurements a mode's information set holds, under the model below (Tichavsky, Muravchik and
Nehorai 1998). Every model part is linear-Gaussian except the measurement, so the recursion
is the information filter J_k = (F J_{k-1}^-1 F' + Q)^-1 + H_k' R^-1 H_k, with H_k, the
measurement Jacobian, evaluated at the truth (the usual PCRLB of a given trajectory: the
expectation of H' R^-1 H over the state is replaced by its value on the true path, which the
measurement's curvature, metres against 100 km, changes by ~1e-4). It is carried in
covariance form, P = J^-1, with a Joseph-form update on whitened measurements
(``time_update``, ``measurement_update``), so that known states (P = 0: biases in
``no_bias``, a survey of sigma 0) and diffuse priors need no inverse of P.

State of one run: both sensors' biases (x_b, y_b, z_b, r_b, theta_b) each, the ground
position (e, n) of each static mover the estimators may use (``fiducials.static_movers_used``,
the first N), and every mover's (s, s_dot) on its own road, as the filters have them:

* **Biases**: the OU model of the simulation, exact discretisation (``ou_transition``), with the
  stationary prior diag(sigma^2) at the first dwell -- exactly how ``simulate`` draws them, so
  this part of the bound is a genuine Bayesian bound. Sigma and tau as ``simulation.bias_sigmas``
  (tau floored at 1e-9 s as there); a bias of sigma 0 is known (P = 0).
* **Static movers**: fixed ground points, no process noise. Prior: the survey,
  N(survey point, survey_sigma_m^2 I), in the surveyed information set (a constant error per
  static mover, as ``simulate`` draws it), else diffuse (DIFFUSE_SIGMA_M per axis).
* **Movers**: the road-constrained nearly-constant-speed model of the filters' *quiet* IMM
  model: F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] with
  q = ``tracker.quiet_q_m2ps3``, dt from the previous dwell of any sensor (as the filters). A
  mover enters at its first detection in the run with a diffuse arc length and the filters'
  speed prior N(., initial_speed_sigma_mps^2), uncorrelated with the rest; before that its
  bound is NaN. Why the quiet PSD, and what it bounds: both IMM models are this model, the
  manoeuvre model with more process noise, and the bound only grows with Q (the Riccati
  recursion is monotone), so the quiet model's bound lies below that of the IMM's model set
  and of any mixture of the two: it is the floor of the filters' own motion model. It bounds
  the error of any estimator for targets whose along-road speed wanders as the quiet model's
  random walk. It is *not* a bound for an estimator that knows the truth's speed is piecewise
  constant (q = 0; the scenario's legs are), nor does it see the speed ramps between legs (the
  bound depends on the trajectory only through the linearisation point): there a
  quiet-model estimator lags, and the filters' error may lie well above the bound.

Measurements: (range, azimuth, range-rate) of every detected target (``meas.detected``, the
same detections as the Monte-Carlo run; the bound is conditional on them, and its RMS over
the runs bounds the runs' mean square error) at each dwell from the dwell's sensor, noise
diag(``scn.noise`` sigmas^2). Jacobians from ``models.measurement.measure`` at the truth
(true bias of the run; zero bias for ``no_bias``): w.r.t. a static mover dz_dd Rs J (J =
dX/d(e, n), ``GroundFrame.ground``), w.r.t. a mover's (s, s_dot) through the road table as
the filters' H_r = [dz_dd Rs dX + dz_dv Rs d2X s_dot, dz_dv Rs dX] at the true arc length
and speed (``RoadPath.arc_state``), w.r.t. the dwell sensor's bias dz_db (the range-rate row
too: the platform offset moves it, as in the filters). tests/evaluation/test_pcrlb.py checks
them against finite differences of the measurement through the exact road geometry.

Information sets (``INFO_SETS``; ``information_set`` maps a mode):

* ``no_bias``: biases known (zero); movers' and static movers' reports (the static movers
  decouple from the movers when the biases are known).
* ``surveyed``: biases estimated; movers' and static movers' reports; survey prior.
* ``non_surveyed``: the same reports; diffuse static prior.
* ``tracks``: biases estimated from the movers' reports only (static reports not used; the
  static movers' bound is NaN).
* a ``+`` union: the union of the measurements, which always hold the movers' reports (the
  target filters use them in every mode), so ``surveyed+...`` is ``surveyed``,
  ``non_surveyed+tracks`` is ``non_surveyed``. The bound is of the joint estimator, which uses
  the movers for the bias whether or not the mode's bias filter does.
* ``ignore``, ``bias_comp`` (nothing estimated): the movers-only set, ``tracks``.

The sets are nested (no_bias > surveyed > non_surveyed > tracks in information), so the
bounds order the other way at every dwell; ``no_bias`` differs also by its linearisation
point (zero bias), by ~1e-4 relative.

Cost: the Python loop runs over the dwells only; each dwell is a few batched matrix products
over (information set, run). Paper scenario, 20 runs, the five paper modes (four sets, 833
dwells, 26 states, 24 measurements a dwell): 2.0-2.2 s on a 2-core machine (2026-12-15),
about 40 % of it LAPACK's batched solve with the 24 x 24 innovation covariances; it grows
linearly with the runs and the number of distinct sets.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.estimation.modes import Mode, parse_mode
from core.estimation.parameters import road_table
from core.evaluation.metrics import nanmean
from core.models.bias_dynamics import N_BIAS, ou_transition
from core.models.measurement import measure
from core.simulation import Measurements, World, bias_sigmas

INFO_SETS = ("no_bias", "surveyed", "non_surveyed", "tracks")
"""The information sets a mode's bound is computed for, from the most to the least informed."""

DIFFUSE_SIGMA_M = 1.0e6
"""1-sigma (m) of a diffuse prior: a non-surveyed static mover's position, a new mover's arc
length. Its prior information, 1e-12 m^-2, changes a bound b by about (b / 1e6 m)^2 relative:
< 1e-7 even for a static mover's ~200 m after its first report (2 mrad at 100 km); with 1e4 m
the bound moves by at most 3e-4 there (tests/evaluation/test_pcrlb.py)."""


def information_set(mode: Mode | str) -> str:
    """The information set (one of ``INFO_SETS``) that bounds a mode (see the module docstring)."""
    m = parse_mode(mode) if isinstance(mode, str) else mode
    if m.unbiased:
        return "no_bias"
    if "surveyed" in m.fiducials:
        return "surveyed"
    if "non_surveyed" in m.fiducials:
        return "non_surveyed"
    return "tracks"


@dataclass(frozen=True)
class PCRLB:
    """The bound of each mode, at every dwell (K dwells, L modes, T targets, S sensors).

    htle_m : (K, L, T) bound on the RMS horizontal position error (m) of every target:
        sqrt(mean over the runs of the trace of the bound's horizontal position block), the
        runs where the target was not yet detected left out; NaN before its first detection
        in every run, for static movers not used (beyond ``static_movers_used``) and, in the
        ``tracks`` set, for all static movers (their reports are not in it).
    htle_reported_m : (K, L) the same over the runs and the reported targets together (the
        movers; the static movers in a scenario without movers), like
        ``Results.htle_rms_movers``.
    bias : (K, L, S, 5) bound on the RMS error of each bias component (m, m, m, m, rad) after
        dwell k, sqrt(mean over runs of the variance); 0 in ``no_bias`` (known).
    info_sets : (L,) the information set of each mode (``information_set``).
    """

    mode_names: tuple[str, ...]
    info_sets: tuple[str, ...]
    htle_m: np.ndarray
    htle_reported_m: np.ndarray
    bias: np.ndarray


def pcrlb_htle(world: World, meas: Measurements, scn, modes: Sequence[Mode | str]) -> np.ndarray:
    """(K, L, T) bound on the RMS horizontal position error of every target (``PCRLB.htle_m``)."""
    return pcrlb(world, meas, scn, modes).htle_m


def pcrlb(world: World, meas: Measurements, scn, modes: Sequence[Mode | str]) -> PCRLB:
    """The PCRLB of every mode's information set over the runs of ``meas`` (module docstring)."""
    modes = tuple(parse_mode(m) if isinstance(m, str) else m for m in modes)
    sets = tuple(information_set(m) for m in modes)
    need = tuple(s for s in INFO_SETS if s in sets)
    per_set = _recursion(world, meas, scn, need)
    gi = np.array([need.index(s) for s in sets], int)
    return PCRLB(tuple(m.name for m in modes), sets, per_set["htle"][:, gi],
                 per_set["reported"][:, gi], per_set["bias"][:, gi])


# ----------------------------------------------------------------------------- the recursion


def time_update(P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """P <- F P F' + Q over any leading axes (the information filter's prediction,
    (F J^-1 F' + Q)^-1, in covariance form)."""
    return F @ P @ np.swapaxes(F, -1, -2) + Q


def measurement_update(P: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Joseph-form update with whitened measurements (noise covariance I): P <- (P^-1 + H'H)^-1.

    P (..., n, n); H (..., m, n) the Jacobian divided row-wise by the noise sigmas; a zero
    row is no measurement. Needs no inverse of P (P may be singular: known states).
    """
    PHt = P @ np.swapaxes(H, -1, -2)
    S = H @ PHt
    S += np.eye(H.shape[-2])
    Kt = np.linalg.solve(S, np.swapaxes(PHt, -1, -2))  # (..., m, n) = K'
    K = np.swapaxes(Kt, -1, -2)
    A = np.eye(P.shape[-1]) - K @ H
    P = A @ P @ np.swapaxes(A, -1, -2) + K @ Kt
    return 0.5 * (P + np.swapaxes(P, -1, -2))


@dataclass(frozen=True)
class _Layout:
    """Where each part of the state sits: biases 5 per sensor, then per used target (static
    movers used, then movers) 2 columns: (e, n) or (s, s_dot)."""

    S: int
    static_used: np.ndarray  # (Tsu,) world target indices
    movers: np.ndarray       # (Tm,)

    @property
    def nb(self) -> int:
        return N_BIAS * self.S

    @property
    def targets(self) -> np.ndarray:
        return np.concatenate([self.static_used, self.movers])

    @property
    def n(self) -> int:
        return self.nb + 2 * self.targets.size

    def col(self, u) -> np.ndarray:
        """First state column of used target u."""
        return self.nb + 2 * np.asarray(u)


def _truth(world: World, lay: _Layout):
    """Linearisation points: static (X, J) (Tsu, 3), (Tsu, 3, 2); movers' road rows X, dX, d2X
    (K, Tm, 3) at the true arc length and the true speed (K, Tm)."""
    Xst, _, Jst = world.frame.ground(world.truth_en_m[0, lay.static_used], jacobian=True)
    t = world.dwell_t_s
    K, Tm = t.size, lay.movers.size
    s_true = np.zeros((K, Tm))
    v_true = np.zeros((K, Tm))
    for j in range(Tm):  # a few roads
        s_true[:, j], v_true[:, j] = world.paths[j].arc_state(t)
    if not Tm:
        X = dX = d2X = np.zeros((K, 0, 3))
    else:
        X, dX, d2X, _, _ = road_table(world).evaluate(np.broadcast_to(np.arange(Tm), (K, Tm)), s_true)
    return Xst, Jst, X, dX, d2X, v_true


def _dwell_jacobian(lay, k, world, truth, bias, sig):
    """Whitened Jacobian (R', Tu, 3, n) of dwell k's reports of every used target w.r.t. the
    state, at bias (R', 5)."""
    Xst, Jst, X, dX, d2X, v = truth
    s = int(world.dwell_sensor[k])
    Xs, Vs, Rs = world.sensor_ecef[k], world.sensor_vel_ecef[k], world.sensor_R_enu_ecef[k]
    Xt = np.concatenate([Xst, X[k]])  # (Tu, 3)
    Vt = np.concatenate([np.zeros_like(Xst), dX[k] * v[k][:, None]])
    _, dd, dv, db = measure(Xt[None], Vt[None], Xs, Rs, Vs, bias[:, None], jacobian=True)
    Tsu = lay.static_used.size
    Ht = np.empty(dd.shape[:-1] + (2,))  # (R', Tu, 3, 2)
    Ht[:, :Tsu] = dd[:, :Tsu] @ (Rs @ Jst)
    RdX, Rd2X = dX[k] @ Rs.T, d2X[k] @ Rs.T  # (Tm, 3) in sensor ENU
    Ht[:, Tsu:, :, 0] = (np.einsum("rtij,tj->rti", dd[:, Tsu:], RdX)
                         + np.einsum("rtij,tj->rti", dv[:, Tsu:], Rd2X) * v[k][None, :, None])
    Ht[:, Tsu:, :, 1] = np.einsum("rtij,tj->rti", dv[:, Tsu:], RdX)
    H = np.zeros(Ht.shape[:-1] + (lay.n,))
    H[..., N_BIAS * s:N_BIAS * (s + 1)] = db
    Tu = Xt.shape[0]
    c = lay.col(np.arange(Tu))
    u = np.arange(Tu)
    H[:, u, :, c] = np.moveaxis(Ht[..., 0], 1, 0)
    H[:, u, :, c + 1] = np.moveaxis(Ht[..., 1], 1, 0)
    return H / sig[:, None]


def _set_jacobians(lay, k, world, meas, truth, known, sig):
    """Dwell k's whitened Jacobians per set: at each run's true bias, or at zero bias in the
    known-bias set (``no_bias`` is measured without biases). (G or 1, R, Tu, 3, n)."""
    b_true = meas.bias_true[k, :, int(world.dwell_sensor[k])]  # (R, 5)
    if known.all():
        return _dwell_jacobian(lay, k, world, truth, np.zeros_like(b_true), sig)[None]
    if not known.any():
        return _dwell_jacobian(lay, k, world, truth, b_true, sig)[None]
    R = b_true.shape[0]
    H = _dwell_jacobian(lay, k, world, truth, np.concatenate([b_true, np.zeros_like(b_true)]), sig)
    return np.where(known[:, None, None, None, None], H[None, R:], H[None, :R])


def _transition(lay, dt, sigma_b, tau_b, q, known):
    """F (n, n) and Q (G, n, n) of a step dt; the known-bias sets' bias Q is 0."""
    n, nb = lay.n, lay.nb
    fb, qb = ou_transition(dt, tau_b, sigma_b)
    F = np.eye(n)
    Q = np.zeros((n, n))
    ib = np.arange(nb)
    F[ib, ib] = np.tile(fb, lay.S)
    Q[ib, ib] = np.tile(qb, lay.S)
    cm = lay.col(np.arange(lay.static_used.size, lay.targets.size))
    F[cm, cm + 1] = dt
    Q[cm, cm] = q * dt**3 / 3
    Q[cm, cm + 1] = Q[cm + 1, cm] = q * dt**2 / 2
    Q[cm + 1, cm + 1] = q * dt
    Qg = np.broadcast_to(Q, (known.size, n, n)).copy()
    Qg[known, :nb, :nb] = 0.0
    return F, Qg


def _recursion(world: World, meas: Measurements, scn, sets: tuple[str, ...]) -> dict:
    """Run the bound for the information sets ``sets`` over all runs; per set (axis 1):
    htle (K, G, T), reported (K, G), bias (K, G, S, 5)."""
    lay = _Layout(world.n_sensors, world.static_index[:scn.fiducials.static_movers_used], world.mover_index)
    K, R, G, T, Tsu, Tu, n = world.dwell_t_s.size, meas.n_runs, len(sets), world.n_targets, \
        lay.static_used.size, lay.targets.size, lay.n
    sigma_b, tau_b = bias_sigmas(scn.bias)
    tau_b = np.maximum(tau_b, 1e-9)
    known = np.array([g == "no_bias" for g in sets])
    static_rep = np.array([g != "tracks" for g in sets])
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    q = scn.tracker.quiet_q_m2ps3
    mover_prior = np.array([DIFFUSE_SIGMA_M**2, scn.tracker.initial_speed_sigma_mps**2])
    # prior at the first dwell
    P = np.zeros((G, R, n, n))
    d0 = np.zeros((G, n))
    d0[:, :lay.nb] = np.where(known[:, None], 0.0, np.tile(sigma_b**2, lay.S)[None])
    for g, name in enumerate(sets):  # the few sets
        sv = scn.fiducials.survey_sigma_m if name == "surveyed" else DIFFUSE_SIGMA_M
        d0[g, lay.nb:lay.nb + 2 * Tsu] = sv**2
        d0[g, lay.nb + 2 * Tsu:] = np.tile(mover_prior, lay.movers.size)
    P[..., np.arange(n), np.arange(n)] = d0[:, None]
    # which report rows each set holds, per used target (G, Tu)
    use_rows = np.ones((G, Tu), bool)
    use_rows[:, :Tsu] = static_rep[:, None]
    truth = _truth(world, lay)
    mcols = lay.col(np.arange(Tsu, Tu))
    mcols2 = np.stack([mcols, mcols + 1], axis=-1).reshape(-1)
    seen = np.zeros((R, Tu), bool)
    det = meas.detected[:, :, lay.targets]  # (K, R, Tu)
    htle = np.full((K, G, T), np.nan)
    reported = np.full((K, G), np.nan)
    bias = np.zeros((K, G, lay.S, N_BIAS))
    rep_u = np.flatnonzero(np.isin(lay.targets, world.mover_index if world.mover_index.size
                                   else world.static_index))
    for k in range(K):  # the dwells
        dt = float(world.dwell_t_s[k] - world.dwell_t_s[k - 1]) if k else 0.0
        F, Q = _transition(lay, dt, sigma_b, tau_b, q, known)
        P = time_update(P, F, Q[:, None])
        fresh = ~seen[:, Tsu:]  # movers not yet detected: the prior, uncorrelated
        if fresh.any():
            fc = np.repeat(fresh, 2, axis=1)  # (R, 2 Tm) over mcols2
            keep = np.ones((R, n))
            keep[:, mcols2] = ~fc
            P *= keep[:, :, None] * keep[:, None, :]
            P[..., mcols2, mcols2] += fc * np.tile(mover_prior, lay.movers.size)
        if Tu:
            H = _set_jacobians(lay, k, world, meas, truth, known, sig)  # (G or 1, R, Tu, 3, n)
            mask = det[k][None] & use_rows[:, None]  # (G, R, Tu)
            P = measurement_update(P, (H * mask[..., None, None]).reshape(G, R, 3 * Tu, n))
        seen |= det[k]
        diag = np.diagonal(P, axis1=-2, axis2=-1)  # (G, R, n)
        tr = diag[..., lay.col(np.arange(Tu))]
        tr[..., :Tsu] += diag[..., lay.col(np.arange(Tsu)) + 1]
        tr = np.where(seen[None] & use_rows[:, None], np.maximum(tr, 0.0), np.nan)
        htle[k][:, lay.targets] = np.sqrt(nanmean(tr, axis=1))
        if rep_u.size:
            reported[k] = np.sqrt(nanmean(tr[..., rep_u].reshape(G, -1), axis=1))
        bias[k] = np.sqrt(np.maximum(diag[..., :lay.nb], 0.0).mean(axis=1)).reshape(G, lay.S, N_BIAS)
    return {"htle": htle, "reported": reported, "bias": bias}
