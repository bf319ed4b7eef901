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
(``_time_update1``, ``_update_block1``), so that known states (P = 0: biases in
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

Cost: compiled (numba). A dwell of one (set, run) is the sparse time update and, for each
detected target in turn, a 3-row Joseph update in the 7 columns its Jacobian touches (the
sensor's biases, the target's two states): O(n^2) a target, against O(n^3) for the batched
24-row update it replaces, to which it is equal up to round-off (the whitened reports are
independent; tests/evaluation/test_pcrlb.py keeps that NumPy recursion as the reference and
checks the two agree to 1e-10). Python loops over blocks of ``BLOCK_DWELLS`` dwells, whose
Jacobians it computes in one vectorised call. Paper scenario, the five paper modes (four
sets, 833 dwells, 26 states, 8 targets): 1 run 0.04 s (the NumPy recursion 0.32 s), 20 runs
0.65 s (2.0 s) on a 2-core machine; linear in the runs and the number of sets.
Serial on purpose: the dashboard calls it from worker threads, and numba's workqueue
threading layer (the one that needs neither TBB nor OpenMP) does not allow concurrent calls.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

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


# ----------------------------------------------------------------------------- compiled kernels
#
# One covariance P (n, n) per (set, run). The transition is sparse (F is the identity but for
# the biases' OU diagonal and the movers' s += dt s_dot) and so is each target's whitened
# Jacobian (its 3 rows are nonzero only in the dwell sensor's 5 bias columns and the target's 2
# columns), so a dwell is the sparse time update and one 3-row Joseph update per detected
# target in turn: the same posterior as one update with all rows at once (the whitened
# measurements are independent), in O(n^2) a target instead of O(n^3) a dwell.


@njit(cache=True, error_model="numpy")
def _time_update1(P, fd, qd, cv0, dt, q):  # pragma: no cover - compiled
    """P (n, n) <- F P F' + Q in place (the information filter's prediction,
    (F J^-1 F' + Q)^-1, in covariance form), for the state layout of the bound: the first nd
    states with diagonal F and Q, fd and qd (nd,) (the biases' OU); then fixed states
    (F = 1, Q = 0) up to cv0 (the static movers); from cv0 on (s, s_dot) pairs (the movers) with
    F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]."""
    n, nd = P.shape[0], fd.size
    for i in range(nd):  # F P
        fi = fd[i]
        for j in range(n):
            P[i, j] *= fi
    for c in range(cv0, n - 1, 2):
        for j in range(n):
            P[c, j] += dt * P[c + 1, j]
    for i in range(n):  # (F P) F'
        for j in range(nd):
            P[i, j] *= fd[j]
        for c in range(cv0, n - 1, 2):
            P[i, c] += dt * P[i, c + 1]
    for i in range(nd):
        P[i, i] += qd[i]
    q3, q2, q1 = q * dt**3 / 3, q * dt**2 / 2, q * dt
    for c in range(cv0, n - 1, 2):
        P[c, c] += q3
        P[c, c + 1] += q2
        P[c + 1, c] += q2
        P[c + 1, c + 1] += q1


@njit(cache=True, error_model="numpy")
def _update_block1(P, cols, H, HP, Kt, W, L):  # pragma: no cover - compiled
    """Joseph-form update of P (n, n) in place with 3 whitened measurements (noise I) whose
    Jacobian is nonzero only in the columns ``cols`` (a,): H (3, a), the full Jacobian's
    columns there (a zero row is no measurement). P <- A P A' + K K', A = I - K H,
    K = P H' S^-1, S = H P H' + I; needs no inverse of P (P may be singular: known states).
    Work arrays: HP, Kt (3, n), W (n, 3), L (3, 3)."""
    n, a = P.shape[0], cols.size
    for r in range(3):  # HP = H P (3, n): P's rows in cols
        for j in range(n):
            HP[r, j] = 0.0
        for b in range(a):
            h = H[r, b]
            cb = cols[b]
            for j in range(n):
                HP[r, j] += h * P[cb, j]
    for r in range(3):  # S = HP H' + I, and its Cholesky factor L (lower)
        for c in range(r + 1):
            s = 1.0 if r == c else 0.0
            for b in range(a):
                s += HP[r, cols[b]] * H[c, b]
            for e in range(c):
                s -= L[r, e] * L[c, e]
            L[r, c] = math.sqrt(s) if r == c else s / L[c, c]
    for r in range(3):  # K' = S^-1 HP: L y = HP, then L' K' = y
        for j in range(n):
            x = HP[r, j]
            for e in range(r):
                x -= L[r, e] * Kt[e, j]
            Kt[r, j] = x / L[r, r]
    for r in range(2, -1, -1):
        for j in range(n):
            x = Kt[r, j]
            for e in range(r + 1, 3):
                x -= L[e, r] * Kt[e, j]
            Kt[r, j] = x / L[r, r]
    # P <- A P A' + K K' as A P = P - K HP, then A P + W K' with W = K - (A P) H': the rounding
    # of each row of A P is carried through A', which shrinks it in a diffuse direction. The
    # expanded form, P - K HP - HP' K' + K S K', loses a diffuse prior's 1e12 (the bound then
    # moves by ~2e-6 relative from the batched reference on the paper scenario).
    for i in range(n):  # A P = P - K HP
        k0, k1, k2 = Kt[0, i], Kt[1, i], Kt[2, i]
        if k0 != 0.0 or k1 != 0.0 or k2 != 0.0:
            for j in range(n):
                P[i, j] -= k0 * HP[0, j] + k1 * HP[1, j] + k2 * HP[2, j]
    for i in range(n):  # W = K - (A P) H'
        for r in range(3):
            s = 0.0
            for b in range(a):
                s += P[i, cols[b]] * H[r, b]
            W[i, r] = Kt[r, i] - s
    for i in range(n):  # P <- (A P) A' + K K' = A P + (K - A P H') K', then symmetric
        w0, w1, w2 = W[i, 0], W[i, 1], W[i, 2]
        if w0 != 0.0 or w1 != 0.0 or w2 != 0.0:
            for j in range(n):
                P[i, j] += w0 * Kt[0, j] + w1 * Kt[1, j] + w2 * Kt[2, j]
    for i in range(n):
        for j in range(i):
            p = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = p
            P[j, i] = p


class BoundDwells(NamedTuple):
    """A block of Kc dwells for ``_advance``: dt (Kc,) the steps, fb and qb (Kc, 5) the OU
    diagonals, sensor (Kc,) the dwell sensor, H (Kc, 2 or 1, R, Tu, 3, 7) the whitened Jacobians
    at the true bias / at zero (columns the sensor's 5 biases then the target's 2), det (Kc, R,
    Tu) which used targets are detected."""

    dt: np.ndarray
    fb: np.ndarray
    qb: np.ndarray
    sensor: np.ndarray
    H: np.ndarray
    det: np.ndarray


class BoundSets(NamedTuple):
    """Per information set (G,): hsel which Jacobians of ``BoundDwells.H`` it takes, known
    whether it knows the biases, static_rep whether it holds the static movers' reports."""

    hsel: np.ndarray
    known: np.ndarray
    static_rep: np.ndarray


class BoundStates(NamedTuple):
    """The bound's state layout: nb bias states, then Tsu static movers' (e, n), then the movers'
    (s, s_dot) with the prior variances mover_prior (2,) of one not yet detected and the
    acceleration PSD q (m^2/s^3)."""

    nb: int
    Tsu: int
    mover_prior: np.ndarray
    q: float


@njit(cache=True, error_model="numpy")
def _advance(P, seen, dwells, sets, states, diag):  # pragma: no cover - compiled
    """Run the bound through a block of dwells (``BoundDwells``), in place.

    P (G, R, n, n) covariances per set (``BoundSets``) and run, in the layout ``BoundStates``;
    seen (R, Tu) targets detected so far. diag (Kc, G, R, n) <- P's diagonal after each dwell.
    One (set, run) at a time through the block, so that its P stays in cache.
    """
    dt, fb, qb, sensor, H, det = dwells
    hsel, known, static_rep = sets
    nb, Tsu, mover_prior, q = states
    G, R, n = P.shape[0], P.shape[1], P.shape[2]
    Tu = det.shape[2]
    cv0 = nb + 2 * Tsu
    fd = np.empty(nb)
    qd = np.empty(nb)
    HP = np.empty((3, n))
    Kt = np.empty((3, n))
    W = np.empty((n, 3))
    L = np.empty((3, 3))
    cols = np.empty(N_BIAS + 2, np.int64)
    seen_r = np.empty(Tu, np.bool_)
    for g in range(G):
        for r in range(R):
            Pgr = P[g, r]
            seen_r[:] = seen[r]
            for k in range(dt.size):
                for i in range(nb):
                    fd[i] = fb[k, i % N_BIAS]
                    qd[i] = 0.0 if known[g] else qb[k, i % N_BIAS]
                _time_update1(Pgr, fd, qd, cv0, dt[k], q)
                for u in range(Tsu, Tu):  # movers not yet detected: the prior, uncorrelated
                    if not seen_r[u]:
                        c = nb + 2 * u
                        for j in range(n):
                            Pgr[c, j] = Pgr[c + 1, j] = Pgr[j, c] = Pgr[j, c + 1] = 0.0
                        Pgr[c, c] = mover_prior[0]
                        Pgr[c + 1, c + 1] = mover_prior[1]
                for i in range(N_BIAS):
                    cols[i] = N_BIAS * sensor[k] + i
                for u in range(Tu):
                    if det[k, r, u] and (u >= Tsu or static_rep[g]):
                        cols[N_BIAS] = nb + 2 * u
                        cols[N_BIAS + 1] = nb + 2 * u + 1
                        _update_block1(Pgr, cols, H[k, hsel[g], r, u], HP, Kt, W, L)
                    seen_r[u] |= det[k, r, u]
                for j in range(n):
                    diag[k, g, r, j] = Pgr[j, j]
    for r in range(R):
        for u in range(Tu):
            for k in range(dt.size):
                seen[r, u] |= det[k, r, u]


def _dwell_jacobians(lay, ks, world, truth, bias, sig):
    """Whitened Jacobians (Kc, R', Tu, 3, 7) of dwells ks' (Kc,) reports of every used target,
    at bias (Kc, R', 5), in the columns where they are nonzero: the dwell sensor's 5 biases,
    then the target's 2 state columns ((e, n) or (s, s_dot))."""
    Xst, Jst, X, dX, d2X, v = truth
    Xs, Vs, Rs = world.sensor_ecef[ks], world.sensor_vel_ecef[ks], world.sensor_R_enu_ecef[ks]
    Kc, Tsu = ks.size, lay.static_used.size
    Xt = np.concatenate([np.broadcast_to(Xst, (Kc,) + Xst.shape), X[ks]], axis=1)  # (Kc, Tu, 3)
    Vt = np.concatenate([np.zeros((Kc,) + Xst.shape), dX[ks] * v[ks][..., None]], axis=1)
    _, dd, dv, db = measure(Xt[:, None], Vt[:, None], Xs[:, None, None], Rs[:, None, None],
                            Vs[:, None, None], bias[:, :, None], jacobian=True)  # (Kc, R', Tu, 3, .)
    H = np.empty(db.shape[:-1] + (N_BIAS + 2,))
    H[..., :N_BIAS] = db
    H[:, :, :Tsu, :, N_BIAS:] = dd[:, :, :Tsu] @ (Rs[:, None] @ Jst)[:, None]
    RdX, Rd2X = dX[ks] @ np.swapaxes(Rs, -1, -2), d2X[ks] @ np.swapaxes(Rs, -1, -2)  # (Kc, Tm, 3) sensor ENU
    H[:, :, Tsu:, :, N_BIAS] = (np.einsum("krtij,ktj->krti", dd[:, :, Tsu:], RdX)
                                + np.einsum("krtij,ktj->krti", dv[:, :, Tsu:], Rd2X) * v[ks][:, None, :, None])
    H[:, :, Tsu:, :, N_BIAS + 1] = np.einsum("krtij,ktj->krti", dv[:, :, Tsu:], RdX)
    return H / sig[:, None]


def _block_jacobians(lay, ks, world, meas, truth, known, sig):
    """Dwells ks' whitened Jacobians (Kc, 2 or 1, R, Tu, 3, 7) at each run's true bias and at
    zero bias (``no_bias`` is measured without biases), and which of the two each set uses (G,)."""
    R = meas.n_runs
    b_true = meas.bias_true[ks[:, None], np.arange(R), world.dwell_sensor[ks][:, None]]  # (Kc, R, 5)
    if known.all() or not known.any():
        b = np.zeros_like(b_true) if known.all() else b_true
        return _dwell_jacobians(lay, ks, world, truth, b, sig)[:, None], np.zeros(known.size, np.int64)
    H = _dwell_jacobians(lay, ks, world, truth, np.concatenate([b_true, np.zeros_like(b_true)], axis=1), sig)
    return H.reshape(ks.size, 2, R, *H.shape[2:]), known.astype(np.int64)


def _prior(lay, scn, sets, sigma_b, mover_prior) -> np.ndarray:
    """The diagonal (G, n) of the prior at the first dwell, per set."""
    d0 = np.zeros((len(sets), lay.n))
    known = np.array([g == "no_bias" for g in sets])
    d0[:, :lay.nb] = np.where(known[:, None], 0.0, np.tile(sigma_b**2, lay.S)[None])
    Tsu = lay.static_used.size
    for g, name in enumerate(sets):  # the few sets
        sv = scn.fiducials.survey_sigma_m if name == "surveyed" else DIFFUSE_SIGMA_M
        d0[g, lay.nb:lay.nb + 2 * Tsu] = sv**2
        d0[g, lay.nb + 2 * Tsu:] = np.tile(mover_prior, lay.movers.size)
    return d0


BLOCK_DWELLS = 64
"""Dwells per call of the compiled recursion (their Jacobians are computed together)."""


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
    mover_prior = np.array([DIFFUSE_SIGMA_M**2, scn.tracker.initial_speed_sigma_mps**2])
    P = np.zeros((G, R, n, n))
    P[..., np.arange(n), np.arange(n)] = _prior(lay, scn, sets, sigma_b, mover_prior)[:, None]
    use_rows = np.ones((G, Tu), bool)  # which report rows each set holds, per used target
    use_rows[:, :Tsu] = static_rep[:, None]
    truth = _truth(world, lay)
    det = np.ascontiguousarray(meas.detected[:, :, lay.targets])  # (K, R, Tu)
    seen_after = np.logical_or.accumulate(det, axis=0)  # (K, R, Tu) detected by dwell k
    dt = np.diff(world.dwell_t_s, prepend=world.dwell_t_s[:1]).astype(float)
    fb, qb = ou_transition(dt, tau_b, sigma_b)  # (K, 5)
    sensor = world.dwell_sensor.astype(np.int64)
    htle = np.full((K, G, T), np.nan)
    reported = np.full((K, G), np.nan)
    bias = np.zeros((K, G, lay.S, N_BIAS))
    rep_u = np.flatnonzero(np.isin(lay.targets, world.mover_index if world.mover_index.size
                                   else world.static_index))
    seen = np.zeros((R, Tu), bool)
    layout = BoundStates(lay.nb, Tsu, mover_prior, float(scn.tracker.quiet_q_m2ps3))
    for k0 in range(0, K, BLOCK_DWELLS):  # blocks of dwells
        ks = np.arange(k0, min(k0 + BLOCK_DWELLS, K))
        H, hsel = _block_jacobians(lay, ks, world, meas, truth, known, sig)
        diag = np.empty((ks.size, G, R, n))
        _advance(P, seen, BoundDwells(dt[ks], fb[ks], qb[ks], sensor[ks], np.ascontiguousarray(H), det[ks]),
                 BoundSets(hsel, known, static_rep), layout, diag)
        tr = diag[..., lay.col(np.arange(Tu))]  # (Kc, G, R, Tu)
        tr[..., :Tsu] += diag[..., lay.col(np.arange(Tsu)) + 1]
        tr = np.where(seen_after[ks][:, None] & use_rows[None, :, None], np.maximum(tr, 0.0), np.nan)
        htle[ks[:, None], :, lay.targets[None]] = np.moveaxis(np.sqrt(nanmean(tr, axis=2)), 1, 2)
        if rep_u.size:
            reported[ks] = np.sqrt(nanmean(tr[..., rep_u].reshape(ks.size, G, -1), axis=2))
        bias[ks] = np.sqrt(np.maximum(diag[..., :lay.nb], 0.0).mean(axis=2)).reshape(ks.size, G, lay.S, N_BIAS)
    return {"htle": htle, "reported": reported, "bias": bias}
