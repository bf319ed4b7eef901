"""Target filters: IMM-EKF banks, vectorised over leading axes (mode, run, target, model).

Two kinds of track (our choice, documented in the scenario file):

* **road-constrained movers** (paper Sec. 4 names road-constrained tracks among the
  well-located ones): state ``x = (s, s_dot)``, arc length along the track's known road and
  speed along it (m, m/s); the road table (``core.geometry.roads``) gives the ground point, so bends
  are followed exactly and the terrain height comes with it (paper Sec. 2, Fig. 3).
  Motion: an interacting multiple model (IMM, Blom & Bar-Shalom 1988) of two nearly-constant-
  speed models sharing the state, white-noise along-road acceleration with PSD ``q_quiet``
  (cruising) and ``q_manoeuvre`` (speed changes), Markov switching matrix ``Pi`` applied once
  per update.
* **static movers**: state ``(e, n)`` in the region frame, static model (no process noise).

The IMM functions below work for any state size.

One IMM cycle (per dwell, for every filter at once)::

    c_j      = sum_i Pi_ij mu_i                          predicted model probability
    mu_i|j   = Pi_ij mu_i / c_j                          mixing weights
    x0_j     = sum_i mu_i|j x_i ;  P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)')
    x_j, P_j = CV predict of (x0_j, P0_j) with q_j
    EKF update of each model with its own predicted measurement (Joseph form)
    mu_j     ∝ c_j N(y_j; 0, S_j)
    x, P     = moment-matched combination (reported estimate)
"""
from __future__ import annotations

import numpy as np

from core.filters import kalman


def imm_mix(x, P, mu, Pi):
    """IMM interaction step.

    x : (..., M, 4); P : (..., M, 4, 4); mu : (..., M); Pi : (M, M) rows sum to 1.
    Returns x0 (..., M, 4), P0 (..., M, 4, 4), c (..., M).
    """
    c = mu @ Pi  # (..., M)
    w = mu[..., :, None] * Pi / np.maximum(c[..., None, :], 1e-300)  # (..., i, j)
    wt = np.swapaxes(w, -1, -2)  # (..., j, i)
    x0 = wt @ x  # (..., j, n)
    dx = x[..., None, :, :] - x0[..., :, None, :]  # (..., j, i, n)
    n = x.shape[-1]
    P0 = (wt @ P.reshape(*P.shape[:-2], n * n)).reshape(*P.shape)
    P0 = P0 + ((wt[..., None] * dx)[..., :, None] * dx[..., None, :]).sum(axis=-3)
    return x0, P0, c


def imm_combine(x, P, mu):
    """Moment-matched mixture: x (..., M, n), P (..., M, n, n), mu (..., M) -> (..., n), (..., n, n)."""
    xc = (mu[..., None, :] @ x)[..., 0, :]
    dx = x - xc[..., None, :]
    Pc = (mu[..., None, None] * (P + dx[..., :, None] * dx[..., None, :])).sum(axis=-3)
    return xc, Pc


def imm_probabilities(c, loglik, mask):
    """Posterior model probabilities mu_j ∝ c_j exp(loglik_j); unchanged (= c) where mask is False."""
    ll = loglik - loglik.max(axis=-1, keepdims=True)
    mu = c * np.exp(ll)
    mu = mu / mu.sum(axis=-1, keepdims=True)
    return np.where(mask[..., None], mu, c)


QUIET_Q_M2PS3 = 1.0e-8
"""The quiet model's PSD where the targets cruise at constant speed (``road_motion_design``): a
floor that keeps the covariance positive and lets the filter forget slowly (a speed random walk
of 0.1 mm/s per root second). A nearly-constant-speed filter reaches its steady state, where this
process noise makes up most of its speed variance, after about (sigma_s^2 dt / q)^(1/4) s
(sigma_s ~ 6 m a report, dt 1.5 s): 270 s here (measured, 50 runs: at 1e-12, 2700 s, the
coupled tracks-only lane lost its biases in one run of 20; at 1e-4 the legs' NEES is half its dof)."""

INFLOW_SHARE = 0.3
"""The quiet -> manoeuvre rate is INFLOW_SHARE q_quiet / q_manoeuvre (``road_motion_design``): the
share p_qm q_m dt that the IMM's interaction can mix into the quiet model at an update, against
the quiet model's own q dt. It trades the movers' NEES where the filter's model holds (a larger
share: underconfident, since the rare manoeuvre's variance is in every covariance while almost no
error has it) against the response to a speed ramp (a smaller share: the manoeuvre model believed
later, overconfident meanwhile, and in the coupled modes the movers' unexplained motion drags the
biases that every track shares). Measured (paper file, 50 runs or worlds; docs/consistency.md has
the whole trade), p_qm = share x 5.6e-9:

* model motion (``api.model_motion_consistency``, 50 worlds, seed 9101), the movers' (s, s_dot)
  in band: share 0.1: 91-97 % (no_bias, surveyed@coupled, non_surveyed@coupled); 0.2: 91-95 %;
  0.3: 87-96 %; 1: no_bias 64 %; 2: 39 % (median 0.69 of the dof): issue 24's 85 % rules out
  a share above ~0.3;
* scripted paths, seed 1: tracks@coupled's movers above the 99.9 % bound at 17 % of the (dwell,
  target) pairs at 0.01 (before), 9 % at 0.1, 8 % at 0.2, 6 % at 0.3, 4 % at 2;
  non_surveyed@coupled's static movers in band at 62, 69, 72, 73, 75 %.

The two-model IMM cannot have both on the scripted paths: a ramp is believed only when its
evidence outweighs log(1 / p_qm), which shrinks slowly with a larger rate, while the leg's speed
error grows linearly, so every rate that keeps the filter honest where its model holds lets the
first ~10 s of a ramp pass as quiet motion (the coupled estimator's static movers then: the
figures above; its re-processing on recognition, ``tracking.coupled.CoupledEstimator._reprocess``,
runs a recognised ramp again from its onset and brings them into band)."""


def road_motion_design(targets, update_interval_s: float, quiet_q_m2ps3: float = QUIET_Q_M2PS3) -> dict:
    """The two-model IMM that describes scripted road targets: legs at constant speed, speed
    changes ramping at ``accel_mps2`` between them (``scenario.TargetSpec``).

    * quiet model: ``quiet_q_m2ps3`` (the legs have no process noise; ``QUIET_Q_M2PS3``);
    * manoeuvre model: the PSD whose speed variance over a ramp equals the ramp's squared speed
      change, q = a^2 T (a the acceleration, T = |dv| / a the ramp's duration), averaged over
      the targets' ramps;
    * manoeuvre -> quiet: one update in the ramps' mean duration, dt / T;
    * quiet -> manoeuvre: ``INFLOW_SHARE`` q_quiet / q_manoeuvre. The IMM's interaction mixes a
      share of about p_qm of the manoeuvre model into the quiet one at every update: about
      p_qm q_m dt of speed variance, an effective process noise that constant-speed legs do not
      have (and that a target which manoeuvres at that rate has only rarely: the errors are then
      heavy-tailed, most of them smaller than the moment-matched covariance). This rate bounds
      it at ``INFLOW_SHARE`` times the quiet model's own q dt (the share measured against the
      ramp response there). The scenario's literal rate, one change per leg, ~1/330 updates on
      the paper file, makes the quiet model's speed variance four times its error on the legs
      (the (s, s_dot) NEES at half its dof); the cost of a low rate is a slower response to a
      speed change, whose first updates are overconfident.

    The coasting noise (``coast_psd``): where a track has no report nothing refutes a ramp, so
    it takes the scenario's own rate: ``coast_ramp_rate_per_s`` lambda, the ramps' count over
    the targets' constant-speed time (each leg's length / speed, legs at speed 0 left out),
    ``coast_accel_mps2`` a, the ramps' mean acceleration, and ``coast_ramp_s``, their mean
    duration |dv| / a.

    targets: ``scenario.TargetSpec``s; update_interval_s: the time between two updates of a
    track (the dwells of all sensors: revisit / number of sensors). Returns the seven
    ``[tracker]`` keys; ValueError where no target changes speed.
    """
    ramps, q_ramp, accel = [], [], []
    leg_time_s = 0.0
    for t in targets:
        leg_time_s += sum(leg.length_m / leg.speed_mps for leg in t.legs if leg.speed_mps > 0)
        for a, b in zip(t.legs[:-1], t.legs[1:], strict=True):
            if a.speed_mps != b.speed_mps:
                T = abs(b.speed_mps - a.speed_mps) / t.accel_mps2
                ramps.append(T)
                q_ramp.append(t.accel_mps2**2 * T)
                accel.append(t.accel_mps2)
    if not ramps:
        raise ValueError("no target changes speed between legs: nothing to derive a manoeuvre model from")
    q_m = float(np.mean(q_ramp))
    return {"quiet_q_m2ps3": quiet_q_m2ps3, "manoeuvre_q_m2ps3": q_m,
            "quiet_to_manoeuvre_prob": INFLOW_SHARE * quiet_q_m2ps3 / q_m,
            "manoeuvre_to_quiet_prob": min(update_interval_s / float(np.mean(ramps)), 0.999),
            "coast_ramp_rate_per_s": len(ramps) / leg_time_s, "coast_accel_mps2": float(np.mean(accel)),
            "coast_ramp_s": float(np.mean(ramps))}


def coast_speed_variance_m2ps2(gap_s, rate_per_s, accel_mps2, ramp_s):
    """The speed variance a ramp may have added after gap_s (array) seconds without a report:
    for ramps of acceleration a and duration T_r = |dv| / a starting at rate lambda at uniformly
    random times, lambda a^2 G(T) with G(T) = int_0^T min(u, T_r)^2 du: T^3 / 3 while T < T_r,
    then T_r^3 / 3 + T_r^2 (T - T_r) (a ramp that began earlier has ended: its speed change
    |dv| is bounded). The integral of the coasting PSD lambda a^2 min(T, T_r)^2 (``coast_psd``)."""
    T = np.maximum(np.asarray(gap_s, dtype=float), 0.0)
    Tc = np.minimum(T, ramp_s)
    return rate_per_s * accel_mps2**2 * (Tc**3 / 3.0 + ramp_s**2 * (T - Tc))


def coast_psd(t_report_s, t0_s, t1_s, rate_per_s, accel_mps2, ramp_s, after_s=0.0):
    """Each track's extra along-road acceleration PSD (m^2/s^3) for the time step t0_s -> t1_s,
    on top of the IMM models' own (``road_motion_design``'s coasting noise).

    Non-zero only for a step that starts later than after_s after the track's last report
    t_report_s (array): with after_s the longest revisit of one sensor plus the ramps' duration
    (``parameters.coast_after_s``: 10.3 s on the paper file), a track still reported once per
    revisit of some sensor (the other one blind to it below its MDV, or in its turn) adds
    nothing, nor does a predict right after an update (the normal revisit), nor a gap short
    enough that a ramp in it is still running when the reports return (the IMM answers that):
    the legs with reports are as without it.
    There it is the mean over the step of lambda a^2 min(T, T_r)^2, T the time since the last
    report, so that the speed variance it adds, q dt, is the closed form's increase over the step
    exactly (``coast_speed_variance_m2ps2`` at t1 - t_report less at t0 - t_report). Summed over
    a gap from its first noisy step, which starts T_1 > after_s after the report, to T s:
    lambda a^2 (G(T) - G(T_1)), i.e. lambda a^2 (T^3 - T_1^3) / 3 for T < T_r: the closed form
    less what the first T_1 s would have added (the steps that precede a miss cannot know it).
    Zero where lambda, a or T_r is 0 (the scenario keys' default: off) or dt <= 0."""
    t_report_s = np.asarray(t_report_s, dtype=float)
    dt = t1_s - t0_s
    if not (rate_per_s > 0.0 and accel_mps2 > 0.0 and ramp_s > 0.0 and dt > 0.0):
        return np.zeros(t_report_s.shape)
    gap = t0_s > t_report_s + after_s
    if not gap.any():  # the common step: every track reported recently (two array operations)
        return np.zeros(t_report_s.shape)
    dv2 = (coast_speed_variance_m2ps2(t1_s - t_report_s, rate_per_s, accel_mps2, ramp_s)
           - coast_speed_variance_m2ps2(t0_s - t_report_s, rate_per_s, accel_mps2, ramp_s))
    return np.where(gap, dv2 / dt, 0.0)


def switching_matrix(p_quiet_to_manoeuvre, p_manoeuvre_to_quiet):
    """2x2 Markov matrix Pi[i, j] = P(model j at k | model i at k-1); model 0 quiet, 1 manoeuvre."""
    a, b = p_quiet_to_manoeuvre, p_manoeuvre_to_quiet
    return np.array([[1 - a, a], [b, 1 - b]])


def cv_predict(x, P, dt_s, q):
    """CV predict of every model: x (..., 2a), P (..., 2a, 2a), q broadcastable to x[..., 0].

    Same as ``kalman.predict(x, P, *kalman.cv_transition(dt_s, q, a))`` (tested), written with
    the blocks of F = [[I, dt I], [0, I]] so that no stack of matrix products is formed:
    F P F' = [[Ppp + dt (Ppv + Pvp) + dt^2 Pvv, Ppv + dt Pvv], [Pvp + dt Pvv, Pvv]].
    """
    a = x.shape[-1] // 2
    x_new = x.copy()
    x_new[..., :a] += dt_s * x[..., a:]
    Pvv = P[..., a:, a:]
    P_new = P.copy()
    P_new[..., :a, a:] += dt_s * Pvv
    P_new[..., a:, :a] += dt_s * Pvv
    P_new[..., :a, :a] += dt_s * (P[..., :a, a:] + P[..., a:, :a]) + dt_s**2 * Pvv
    _, Q = kalman.cv_transition(dt_s, 1.0, axes=a)
    P_new += np.asarray(q, dtype=float)[..., None, None] * Q
    return x_new, P_new
