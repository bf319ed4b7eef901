"""The numbers that explain a result: one dwell of the decoupled bias EKF, the settings' bias
dynamics and bias_comp inflation, and how far an azimuth bias moves a road-constrained track.

``bias_cycle(res, mode, k)`` recomputes one dwell of one sensor's bias EKF (paper Sec. 4, Eq.
11-12) from a result with core's own pieces: the bias prior (``estimation.parameters.bias_prior``),
the exact OU step (``models.bias_dynamics.ou_transition``, ``filters.bias_filter.bias_predict``),
the measurement model and its Jacobians (``models.measurement.measure``), the oracle's fiducial
choice (``tracking.oracle.fiducial_masks``), and the stacked update twice: in its textbook Joseph
form (``filters.kalman.update``) and in the information form the filter runs
(``filters.bias_filter.compound_update``). Both land on the filter's stored posterior.

``settings_numbers(scn)`` gives what the settings-only explanation quotes (OU transition and
step sigma per revisit, bias_comp's inflated sigmas, the ground displacement of the angles);
``azimuth_effect(res)`` the movers' along-road shift per mrad of azimuth bias, from the geometry.
The spikes of the HTLE curves and their causes are in ``core.evaluation.spikes``.

Units: SI throughout (m, rad, s); the callers convert for the page. ``res`` is a
``core.api.Results`` (duck-typed here: this module does not import it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.estimation.parameters import bias_prior, fiducial_gate
from core.filters import kalman
from core.filters.bias_filter import bias_predict, compound_update
from core.models.bias_dynamics import ou_transition
from core.models.measurement import measure, wrap_innovation
from core.tracking.oracle import fiducial_masks

BIAS_COMPONENT_GROUPS = (("range", (3,)), ("azimuth", (4,)), ("platform", (0, 1, 2)))
"""The three bias processes of the scenario's [bias] table and their state components."""


# ----------------------------------------------------------------------------- the settings

@dataclass(frozen=True)
class OUStep:
    """One bias process over one revisit (paper Eq. 8-10, exact discretisation).

    sigma : stationary 1-sigma (m or rad); tau_s : correlation time (s); dt_s : the step (s);
    transition : F = exp(-dt/tau); step_sigma : sqrt(Q) = sigma sqrt(1 - exp(-2 dt/tau)).
    """

    label: str
    sigma: float
    tau_s: float
    dt_s: float
    transition: float
    step_sigma: float

    @property
    def revisits(self) -> float:
        """tau over the step: how many revisits the process stays correlated for."""
        return self.tau_s / self.dt_s


@dataclass(frozen=True)
class SettingsNumbers:
    """What the settings-only explanation quotes, from a scenario (SI units).

    revisit_s, standoff_m : the sensors' mean revisit and standoff; ou : the range, azimuth and
    platform processes over one mean revisit; bias_comp_range_sigma_m, bias_comp_azimuth_sigma_rad :
    bias_comp's inflated sigmas at the mean standoff (``bias_comp_sigmas``), of which
    platform_azimuth_sigma_rad = sigma_p / D is the platform offset's share in azimuth;
    platform_sigma_3d_m : the platform offset's 3-D 1-sigma, sqrt(3) sigma_p;
    azimuth_bias_ground_m, azimuth_noise_ground_m : one sigma of the azimuth bias and of the white
    azimuth error across the line of sight at the mean standoff.
    """

    revisit_s: float
    standoff_m: float
    ou: tuple
    bias_comp_range_sigma_m: float
    bias_comp_azimuth_sigma_rad: float
    platform_azimuth_sigma_rad: float
    platform_sigma_3d_m: float
    azimuth_bias_ground_m: float
    azimuth_noise_ground_m: float


def ground_displacement_m(angle_rad: float, distance_m: float) -> float:
    """Displacement across the line of sight of an angle error at a distance (small angle)."""
    return angle_rad * distance_m


def bias_comp_sigmas(scn, standoff_m: float | None = None) -> tuple[float, float]:
    """bias_comp's inflated (range m, azimuth rad) sigmas at a standoff (default the sensors' mean).

    The filter inflates R by diag(H_b Sigma_b H_b') per report (``kernels.steps._inflate_R``); with
    the platform rows of H_b a unit line of sight in range and the cross-range share over the
    horizontal range rho in azimuth, that is at rho = D:
    R' = R + diag(sigma_r^2 + sigma_p^2, sigma_theta^2 + (sigma_p / D)^2), sigma_p per ENU axis.
    """
    D = mean_standoff_m(scn) if standoff_m is None else standoff_m
    b, n = scn.bias, scn.noise
    range_m = math.sqrt(n.range_sigma_m**2 + b.range_sigma_m**2 + b.platform_sigma_m**2)
    azimuth_rad = math.sqrt(n.azimuth_sigma_rad**2 + b.azimuth_sigma_rad**2 + (b.platform_sigma_m / D) ** 2)
    return range_m, azimuth_rad


def added_in_quadrature_m(base_m: float, extra_m: float) -> float:
    """What an independent error of RMS extra_m adds to an RMS of base_m: sqrt(base^2 + extra^2) - base."""
    return math.hypot(base_m, extra_m) - base_m


def mean_revisit_s(scn) -> float:
    """The sensors' mean revisit interval (s)."""
    return float(np.mean([s.revisit_s for s in scn.sensors]))


def mean_standoff_m(scn) -> float:
    """The sensors' mean standoff from the region centre (m)."""
    return float(np.mean([s.standoff_m for s in scn.sensors]))


def settings_numbers(scn) -> SettingsNumbers:
    """``SettingsNumbers`` of a scenario. The OU steps use the scenario's sigmas as given (a
    sigma of 0 stays 0 here; the filter floors its prior, ``bias_prior``)."""
    dt, D = mean_revisit_s(scn), mean_standoff_m(scn)
    b = scn.bias
    steps = []
    for label, sigma, tau in (("range", b.range_sigma_m, b.range_tau_s),
                              ("azimuth", b.azimuth_sigma_rad, b.azimuth_tau_s),
                              ("platform", b.platform_sigma_m, b.platform_tau_s)):
        F, Q = ou_transition(dt, [tau], [sigma])
        steps.append(OUStep(label, float(sigma), float(tau), dt, float(F[0]), math.sqrt(float(Q[0]))))
    range_m, azimuth_rad = bias_comp_sigmas(scn, D)
    return SettingsNumbers(
        revisit_s=dt, standoff_m=D, ou=tuple(steps), bias_comp_range_sigma_m=range_m,
        bias_comp_azimuth_sigma_rad=azimuth_rad, platform_azimuth_sigma_rad=b.platform_sigma_m / D,
        platform_sigma_3d_m=math.sqrt(3.0) * b.platform_sigma_m,
        azimuth_bias_ground_m=ground_displacement_m(b.azimuth_sigma_rad, D),
        azimuth_noise_ground_m=ground_displacement_m(scn.noise.azimuth_sigma_rad, D))


# ----------------------------------------------------------------------------- one dwell of the bias EKF

@dataclass(frozen=True)
class Fiducial:
    """One fiducial of a compound bias update (SI units).

    H_b : (2, 5) d(r, theta)/d(x_b, y_b, z_b, r_b, theta_b) at the predicted bias
    H_f : (2, 2) d(r, theta)/d(e, n) of the fiducial's ground point (region frame)
    P_f : (2, 2) its location covariance (m^2); y : (2,) innovation (m, rad, wrapped)
    """

    name: str
    kind: str
    H_b: np.ndarray
    H_f: np.ndarray
    P_f: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class BiasCycle:
    """One dwell of one sensor's bias EKF in one mode and run, recomputed from a result (SI).

    Phi, Q : (5,) OU transition and process noise over dt_s; x_prev, P_prev : the posterior
    after the sensor's previous dwell; x_prior, P_prior : predicted; H_b (2F, 5), B (2F, 2F)
    = blockdiag(H_f P_f H_f' + R), S (2F, 2F), K (5, 2F), y (2F,): the stacked update;
    x_post, P_post, nis : its result in Joseph form (``filters.kalman.update``);
    x_information, P_information : the same update in information form
    (``filters.bias_filter.compound_update``, the filter's); x_filter, P_filter, nis_filter :
    what the filter stored at this dwell; x_true : the simulated bias.
    """

    mode: str
    k: int
    run: int
    sensor: str
    t_s: float
    dt_s: float
    Phi: np.ndarray
    Q: np.ndarray
    x_prev: np.ndarray
    P_prev: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    fiducials: tuple
    R2: np.ndarray
    H_b: np.ndarray
    B: np.ndarray
    S: np.ndarray
    K: np.ndarray
    y: np.ndarray
    x_post: np.ndarray
    P_post: np.ndarray
    nis: float
    x_information: np.ndarray
    P_information: np.ndarray
    x_filter: np.ndarray
    P_filter: np.ndarray
    nis_filter: float
    x_true: np.ndarray

    def sigmas(self, which: str) -> np.ndarray:
        """(5,) standard deviations sqrt(diag P) of the "prior" or "post" covariance (m, rad)."""
        P = {"prior": self.P_prior, "post": self.P_post}[which]
        return np.sqrt(np.clip(np.diag(P), 0.0, None))

    def innovation_sigmas(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(total, bias, fiducial, noise): the (range m, azimuth rad) standard deviations of fiducial
        i's (2, 2) block of S and of its three terms, the bias's H_b P_prior H_b', the fiducial
        position's H_f P_f H_f' and the white noise R (total^2 = bias^2 + fiducial^2 + noise^2)."""
        f = self.fiducials[i]
        blocks = (self.S[2 * i:2 * i + 2, 2 * i:2 * i + 2], f.H_b @ self.P_prior @ f.H_b.T, f.H_f @ f.P_f @ f.H_f.T,
                  self.R2)
        return tuple(np.sqrt(np.clip(np.diag(B), 0.0, None)) for B in blocks)

    @property
    def posterior_mismatch(self) -> float:
        """Largest difference between this P_post and the filter's, over the filter's largest entry."""
        return float(np.max(np.abs(self.P_post - self.P_filter)) / np.max(np.abs(self.P_filter)))


def cycle_modes(res) -> list[str]:
    """The modes of a result whose bias update ``bias_cycle`` recomputes: the decoupled bias EKF
    with the oracle association (not the coupled estimator, not a tracker's own fiducial choice)."""
    if res.scenario.tracker.association != "oracle" or res.est.tracker is not None:
        return []
    return [m.name for m in res.est.modes if m.estimates_bias and not m.coupled]


def _fiducials(res, li: int, k: int, run: int, x_prior: np.ndarray) -> list[Fiducial]:
    """The fiducials the oracle's bias update took at dwell k (``tracking.oracle``): the mode's
    fiducial targets with a report at k and a track before k; a surveyed static mover at its
    survey point (P_f = survey sigma^2 I), the others at their track after this dwell's update
    with its covariance. H_b, H_f and y at the predicted bias ``x_prior``."""
    w, meas, est, scn = res.world, res.meas, res.est, res.scenario
    fid, surveyed = fiducial_masks([est.modes[li]], w, scn.fiducials.static_movers_used)
    use = fid[0] & meas.detected[k, run] & est.track_valid[k - 1, li, run]
    X_s, R_s = w.sensor_ecef[k], w.sensor_R_enu_ecef[k]
    out = []
    for j in np.flatnonzero(use):
        if surveyed[0, j]:
            en, P_f, kind = meas.survey_en_m[run, j], np.eye(2) * scn.fiducials.survey_sigma_m**2, "surveyed"
        else:
            en, P_f = est.track_en[k, li, run, j], est.track_P_en[k, li, run, j]
            kind = "static-mover track" if w.is_static[j] else "moving-target track"
        X, _, J = w.frame.ground(np.asarray(en, float), jacobian=True)
        z_pred, dz_dd, _, dz_db = measure(X, np.zeros(3), X_s, R_s, np.zeros(3), x_prior, jacobian=True)
        y = wrap_innovation(np.array(meas.z_biased[k, run, j, :2], float), z_pred[:2])
        out.append(Fiducial(w.target_names[j], kind, dz_db[:2], dz_dd[:2] @ R_s @ J, np.asarray(P_f, float), y))
    return out


def bias_cycle(res, mode: str, k: int, run: int = 0) -> BiasCycle:
    """The bias EKF of dwell k's sensor in a mode, recomputed from the result (see ``BiasCycle``).

    The fiducials pass the filter's gate (``tracker.fiducial_gate_probability``). Not redone here:
    a road-map error's share in a mover fiducial's B_f (targets with ``map_error_sigma_m`` > 0,
    ``kernels.steps.bias_step``); ``posterior_mismatch`` shows what it leaves.

    Run 0 only by default (the covariances kept: ``est.bias_P`` holds the first runs). ValueError
    where there is no previous dwell of the sensor, no fiducial, the run's covariances are not
    kept, or the mode is not one of ``cycle_modes``.
    """
    if mode not in cycle_modes(res):
        raise ValueError(f"mode {mode!r}: the bias cycle is recomputed for the decoupled bias EKF with the "
                         f"oracle association only ({', '.join(cycle_modes(res)) or 'none here'})")
    w, meas, est, scn = res.world, res.meas, res.est, res.scenario
    if not 0 <= run < est.bias_P.shape[2]:
        raise ValueError(f"run = {run}: bias covariances are kept for runs 0..{est.bias_P.shape[2] - 1}")
    li = res.mode_names.index(mode)
    s = int(w.dwell_sensor[k])
    before = np.flatnonzero(w.dwell_sensor[:k] == s)
    if not before.size:
        raise ValueError(f"dwell {k}: the first of its sensor (no previous posterior)")
    sigma, tau = bias_prior(scn.bias)
    dt = float(w.dwell_t_s[k] - w.dwell_t_s[before[-1]])
    Phi, Q = ou_transition(dt, tau, sigma)
    x_prev, P_prev = est.bias_est[k - 1, li, run, s], est.bias_P[k - 1, li, run, s]
    x_prior, P_prior = bias_predict(x_prev, P_prev, dt, sigma, tau)
    R2 = np.diag([scn.noise.range_sigma_m**2, scn.noise.azimuth_sigma_rad**2])
    gate = fiducial_gate(scn.tracker.fiducial_gate_probability)
    fiducials = []
    for f in _fiducials(res, li, k, run, x_prior):   # the filter's gate: y' (B_f + H_b P H_b')^-1 y <= gate
        S_one = f.H_f @ f.P_f @ f.H_f.T + R2 + f.H_b @ P_prior @ f.H_b.T
        if f.y @ np.linalg.solve(S_one, f.y) <= gate:
            fiducials.append(f)
    if not fiducials:
        raise ValueError(f"dwell {k}: no fiducial in mode {mode!r}")
    F = len(fiducials)
    Sf = np.stack([f.H_f @ f.P_f @ f.H_f.T + R2 for f in fiducials])   # (F, 2, 2) the blocks of B
    B = np.zeros((2 * F, 2 * F))
    for i in range(F):
        B[2 * i:2 * i + 2, 2 * i:2 * i + 2] = Sf[i]
    H = np.vstack([f.H_b for f in fiducials])
    y = np.concatenate([f.y for f in fiducials])
    x_post, P_post, _, nis = kalman.update(x_prior, P_prior, y, H, B)   # Joseph form
    S = H @ P_prior @ H.T + B
    K = np.linalg.solve(S, H @ P_prior).T                                # P H' S^-1 (S symmetric)
    x_info, P_info, _, _ = compound_update(x_prior, P_prior, y.reshape(F, 2), H.reshape(F, 2, 5), Sf,
                                           np.ones(F, bool))
    return BiasCycle(
        mode=mode, k=int(k), run=run, sensor=w.sensor_names[s], t_s=float(w.dwell_t_s[k]), dt_s=dt, Phi=Phi, Q=Q,
        x_prev=x_prev, P_prev=P_prev, x_prior=x_prior, P_prior=P_prior, fiducials=tuple(fiducials), R2=R2,
        H_b=H, B=B, S=S, K=K, y=y, x_post=x_post, P_post=kalman.sym(P_post), nis=float(nis),
        x_information=x_info, P_information=P_info, x_filter=est.bias_est[k, li, run, s],
        P_filter=est.bias_P[k, li, run, s], nis_filter=float(est.bias_nis[k, li, run]),
        x_true=meas.bias_true[k, run, s])


# ----------------------------------------------------------------------------- the azimuth bias on a road track

@dataclass(frozen=True)
class AzimuthEffect:
    """How far an azimuth bias moves the movers' road-constrained tracks, from the geometry.

    A track's state is its arc length s on a known road; one sensor's report informs s by
    dr/ds = cos(eps) cos(alpha) in range and dtheta/ds = sin(alpha) / rho_h in azimuth (alpha
    the angle between the road and the horizontal line of sight, eps the depression, rho_h
    the horizontal range). Least squares over the sensors that report: I = sum (dr/ds)^2 /
    sr^2 + (dtheta/ds)^2 / st^2, and a sensor's azimuth offset b moves s by
    (dtheta/ds / st^2) b / I; both sensors' (independent) offsets together by the root sum
    of squares.

    m_per_mrad : that shift's RMS over the movers and the window's dwells (m per mrad);
    azimuth_share : median share of the azimuth in the information on s; alpha_median_deg,
    alpha_range_deg : the road / line-of-sight angles (median; min, max); range_m : median
    horizontal range; sigma_range_m, sigma_azimuth_mrad : the R used (white or inflated).
    """

    m_per_mrad: float
    azimuth_share: float
    alpha_median_deg: float
    alpha_range_deg: tuple
    range_m: float
    sigma_range_m: float
    sigma_azimuth_mrad: float

    def shift_m(self, azimuth_sigma_rad: float) -> float:
        """The RMS along-road shift of an azimuth bias of that 1-sigma (m; linear in it)."""
        return self.m_per_mrad * 1e3 * azimuth_sigma_rad


def truth_motion(res) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed (K, T) m/s, heading (K, T) rad unwrapped, unit tangent (K, T, 2)) of the truth,
    by central differences of the true ground positions over the dwell times."""
    v = np.gradient(res.truth_en_m, res.times_s, axis=0)
    speed = np.linalg.norm(v, axis=-1)
    tangent = v / np.maximum(speed, 1e-9)[..., None]
    return speed, np.unwrap(np.arctan2(v[..., 1], v[..., 0]), axis=0), tangent


def azimuth_effect(res, inflated: bool = False, stride: int = 5) -> AzimuthEffect | None:
    """``AzimuthEffect`` of a result's movers over its window (every stride-th dwell), with the
    white R (or bias_comp's inflated R at the mean standoff, ``inflated``); None without movers."""
    w, scn = res.world, res.scenario
    if not w.mover_index.size:
        return None
    t = res.times_s
    start, end = res.window()
    ks = np.flatnonzero((t >= start) & (t <= end))[::stride]
    if not ks.size:
        return None
    pos, turn = res.sensor_positions()
    _, _, tangent = truth_motion(res)
    if inflated:
        sr, st = bias_comp_sigmas(scn)
    else:
        sr, st = scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad
    sr2, st2 = sr**2, st**2
    shifts, shares, alphas, ranges = [], [], [], []
    for k in ks:
        for j in w.mover_index:
            on = ~turn[k]
            if not on.any():
                continue
            d = res.truth_en_m[k, j] - pos[k, on, :2]                # (S', 2) sensor -> target
            rho_h = np.linalg.norm(d, axis=-1)
            h = d / rho_h[:, None]
            tan = tangent[k, j]
            cos_eps = np.cos(np.arctan2(pos[k, on, 2], rho_h))
            drds = cos_eps * (h @ tan)
            dtds = (h[:, 0] * tan[1] - h[:, 1] * tan[0]) / rho_h
            info_r, info_t = drds**2 / sr2, dtds**2 / st2
            total = info_r.sum() + info_t.sum()
            shifts.append(np.sqrt(np.sum((dtds / st2) ** 2)) / total * 1e-3)
            shares.append(info_t.sum() / total)
            alphas += list(np.degrees(np.arccos(np.clip(np.abs(h @ tan), 0, 1))))
            ranges += list(rho_h)
    if not shifts:
        return None
    return AzimuthEffect(float(np.sqrt(np.mean(np.square(shifts)))), float(np.median(shares)),
                         float(np.median(alphas)), (float(np.min(alphas)), float(np.max(alphas))),
                         float(np.median(ranges)), float(sr), 1e3 * float(st))
