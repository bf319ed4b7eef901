"""Ground truth: static movers and moving targets on road-like paths.

A path starts at a point with a heading (clockwise from north) and is a list of legs: drive
``length_m`` straight at ``speed_mps``, then bend by ``turn_rad`` (positive = right) on an arc
of ``turn_radius_m``. Speed changes between legs at a constant ``accel_mps2``, starting where
the previous leg's straight part ends (or, when the previous change is not over by then, right
after it). At the end of its path a target stops (and GMTI, which
needs motion, stops seeing it).

Sampling is analytic and vectorised over time: arc length s(t) from the piecewise-constant
acceleration profile, then position and heading from the piecewise straight/arc geometry.

A path is also the *mapped* road the tracker knows. With a road-map error (scenario
``targets[].map_error_sigma_m``) the true path lies beside it: ``lateral_map_offsets`` draws the
offset along the left road normal (``RoadPath.normal``) as an Ornstein-Uhlenbeck process in arc
length (``simulation.map_error_offsets`` applies it).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RoadPath:
    """Piecewise straight/arc path with a piecewise constant-acceleration speed profile.

    Geometry pieces (P of them): ``geo_s0`` (P,) start arc length, ``geo_p0`` (P, 2) start
    point, ``geo_psi0`` (P,) start heading (rad, counter-clockwise from east), ``geo_kappa`` (P,)
    curvature (1/m, + = left). Speed pieces (Q): ``spd_t0`` (Q,), ``spd_s0``, ``spd_v0``,
    ``spd_a`` (Q,): s(t) = s0 + v0 (t - t0) + a (t - t0)^2 / 2 on [t0, next t0).
    """

    geo_s0: np.ndarray
    geo_p0: np.ndarray
    geo_psi0: np.ndarray
    geo_kappa: np.ndarray
    length_m: float
    spd_t0: np.ndarray
    spd_s0: np.ndarray
    spd_v0: np.ndarray
    spd_a: np.ndarray

    def geometry(self, s, extend=None):
        """Point (..., 2) and unit tangent (..., 2) at arc lengths s in [0, length_m].

        extend : optional (...) distance beyond the end to continue straight (for tables).
        """
        s = np.asarray(s, dtype=float)
        g = np.clip(np.searchsorted(self.geo_s0, s, side="right") - 1, 0, self.geo_s0.size - 1)
        ds = s - self.geo_s0[g]
        k = self.geo_kappa[g]
        psi0 = self.geo_psi0[g]
        psi = psi0 + k * ds
        straight = np.abs(k) < 1e-15
        k_safe = np.where(straight, 1.0, k)
        dx = np.where(straight, ds * np.cos(psi0), (np.sin(psi) - np.sin(psi0)) / k_safe)
        dy = np.where(straight, ds * np.sin(psi0), -(np.cos(psi) - np.cos(psi0)) / k_safe)
        tangent = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        pos = self.geo_p0[g] + np.stack([dx, dy], axis=-1)
        if extend is not None:
            pos = pos + np.maximum(np.asarray(extend), 0.0)[..., None] * tangent
        return pos, tangent

    def normal(self, s):
        """Unit left normal (..., 2) of the path at arc lengths s: the tangent turned by +90 deg."""
        _, tangent = self.geometry(s)
        return np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)

    def arc_state(self, t_s):
        """Arc length s (m) and speed v (m/s) along the path at times t_s (s), each (...)."""
        t = np.asarray(t_s, dtype=float)
        q = np.clip(np.searchsorted(self.spd_t0, t, side="right") - 1, 0, self.spd_t0.size - 1)
        tau = np.maximum(t - self.spd_t0[q], 0.0)
        s = self.spd_s0[q] + self.spd_v0[q] * tau + 0.5 * self.spd_a[q] * tau**2
        v = self.spd_v0[q] + self.spd_a[q] * tau
        moving = s < self.length_m
        s = np.minimum(s, self.length_m)
        v = np.where(moving, np.maximum(v, 0.0), 0.0)
        return s, v

    def sample(self, t_s):
        """Position (..., 2) and velocity (..., 2) in the region frame at times t_s (s)."""
        s, v = self.arc_state(t_s)
        pos, tangent = self.geometry(s)
        vel = v[..., None] * tangent
        return pos, vel


def build_road_path(start_m, heading_rad, legs, turn_radius_m, accel_mps2, t0_s=0.0) -> RoadPath:
    """Build a :class:`RoadPath`.

    Parameters
    ----------
    start_m : (2,) start point (east, north) in the region frame.
    heading_rad : start heading, clockwise from north.
    legs : sequence of (length_m, speed_mps, turn_rad) with turn_rad positive to the right.
    turn_radius_m, accel_mps2 : road bend radius and speed-change acceleration.
    t0_s : time at which the target is at the start point, moving at the first leg's speed.
    """
    psi = np.pi / 2 - heading_rad  # counter-clockwise from east
    p = np.asarray(start_m, dtype=float)
    s = 0.0
    g_s0, g_p0, g_psi0, g_k = [], [], [], []
    leg_start_s = []  # arc length where each leg's straight part starts
    straight_end_s = []
    for length_m, _, turn_rad in legs:  # loop over a handful of legs, not targets
        leg_start_s.append(s)
        g_s0.append(s)
        g_p0.append(p.copy())
        g_psi0.append(psi)
        g_k.append(0.0)
        p = p + length_m * np.array([np.cos(psi), np.sin(psi)])
        s += length_m
        straight_end_s.append(s)
        if abs(turn_rad) > 0:
            kappa = -np.sign(turn_rad) / turn_radius_m  # right turn = clockwise = negative
            arc = turn_radius_m * abs(turn_rad)
            g_s0.append(s)
            g_p0.append(p.copy())
            g_psi0.append(psi)
            g_k.append(kappa)
            psi_end = psi + kappa * arc
            p = p + np.array([np.sin(psi_end) - np.sin(psi), -(np.cos(psi_end) - np.cos(psi))]) / kappa
            psi = psi_end
            s += arc
    # speed profile: constant on each leg, ramps at accel starting where a straight ends
    t_knots, s_knots, v_knots, a_knots = [t0_s], [0.0], [float(legs[0][1])], [0.0]
    for i in range(1, len(legs)):
        v_prev, v_new = float(legs[i - 1][1]), float(legs[i][1])
        # a speed change starts where the previous straight ends, or, if the previous speed
        # change is still going on there, as soon as it is over (they follow one another)
        s_ramp = max(straight_end_s[i - 1], s_knots[-1])
        t_ramp = t_knots[-1] + (s_ramp - s_knots[-1]) / max(v_knots[-1], 1e-9)
        if v_new != v_prev:
            a = np.sign(v_new - v_prev) * accel_mps2
            dt = abs(v_new - v_prev) / accel_mps2
            t_knots.append(t_ramp)
            s_knots.append(s_ramp)
            v_knots.append(v_prev)
            a_knots.append(a)
            t_knots.append(t_ramp + dt)
            s_knots.append(s_ramp + (v_prev + v_new) / 2 * dt)
            v_knots.append(v_new)
            a_knots.append(0.0)
    return RoadPath(
        np.array(g_s0), np.array(g_p0), np.array(g_psi0), np.array(g_k), s,
        np.array(t_knots), np.array(s_knots), np.array(v_knots), np.array(a_knots),
    )


def model_speed_profile(path: RoadPath, t_s: np.ndarray, q_m2ps3, Pi, rng: np.random.Generator) -> RoadPath:
    """The path with its speed profile replaced by a draw from the road trackers' motion model.

    The target starts at the path's mean speed over the scripted profile (the arc length that
    covers by ``t_s[-1]``, over the time), so that it drives as much of the road, and keeps it
    up to ``t_s[0]``; from there, at every update time
    ``t_s[k]`` (the dwells of all sensors, sorted: the filters' own steps), the model switches
    with the Markov matrix ``Pi`` (2, 2) (start: model 0, quiet) and (s, s_dot) moves by the
    nearly-constant-speed model of that model's PSD ``q_m2ps3[j]``: the exact discrete step
    F x + w, w ~ N(0, q [[dt^3/3, dt^2/2], [dt^2/2, dt]]), the filters' own ``cv_predict``.
    Between update times the step is stored as two constant accelerations over the two half
    intervals that reach the drawn (s, s_dot) exactly, so that ``arc_state`` returns it at the
    update times. ValueError where the draw's speed falls below 0 (the road would be driven
    backwards) before the path's end.
    """
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(q_m2ps3, dtype=float)
    v = float(path.arc_state(t[-1])[0] / max(t[-1] - path.spd_t0[0], 1e-9))  # covers the scripted road
    s = v * max(t[0] - path.spd_t0[0], 0.0) + path.spd_s0[0]
    n = t.size
    t0, s0, v0, a = [path.spd_t0[0]], [path.spd_s0[0]], [v], [0.0]
    regime = 0
    factors: dict = {}  # (regime, dt) -> the Cholesky factor of that step's covariance
    for k in range(1, n):  # the dwells: the draw is sequential (a Markov chain)
        regime = int(rng.random() < Pi[regime, 1])
        dt = t[k] - t[k - 1]
        if dt <= 0.0:
            continue
        L = factors.get((regime, dt))
        if L is None:  # a few distinct steps: each factor computed once
            cov = q[regime] * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            L = factors[(regime, dt)] = np.linalg.cholesky(cov)
        # rng.multivariate_normal(0, cov, method="cholesky") bit for bit, without its ~100 us of
        # checks a step: the same draws and the same product, a (1, 2) @ (2, 2) matmul as numpy
        # forms it (a 1-D @ 2-D product may take another BLAS kernel, whose rounding differs by
        # CPU), tests/geometry/test_model_motion.py (to 1e-12 of the scale elsewhere)
        w_s, w_v = (rng.standard_normal(2).reshape(1, 2) @ L.T)[0] + 0.0
        h = dt / 2.0
        a1 = w_s / h**2 - w_v / (2 * h)
        a2 = w_v / h - a1
        t0 += [t[k - 1], t[k - 1] + h]
        s0 += [s, s + v * h + a1 * h * h / 2]
        v0 += [v, v + a1 * h]
        a += [a1, a2]
        s, v = s + v * dt + w_s, v + w_v
        if v < 0.0 and s < path.length_m:
            raise ValueError(f"motion = 'model' drives the speed below 0 at {t[k]:.1f} s")
    return dataclasses.replace(path, spd_t0=np.array(t0), spd_s0=np.array(s0), spd_v0=np.array(v0),
                               spd_a=np.array(a))


MAP_ERROR_STEP_M = 1.0
"""Arc-length step of the map-error process; between its nodes the offset is interpolated
linearly, which lowers its variance by at most step / (3 correlation length) on average
(0.33 % at the shortest correlation length allowed, 100 m)."""


def lateral_map_offsets(length_m: float, sigma_m: float, correlation_m: float, rng: np.random.Generator,
                        step_m: float = MAP_ERROR_STEP_M) -> tuple[np.ndarray, np.ndarray]:
    """A road-map error: the lateral offset of the true road from the mapped one along its arc.

    A stationary Ornstein-Uhlenbeck process in arc length s, Cov(d(s), d(s')) =
    sigma^2 exp(-|s - s'| / correlation), sampled exactly at nodes ``step_m`` apart on
    [0, length_m] (the last node at or beyond the end): d_0 ~ N(0, sigma^2),
    d_(i+1) = a d_i + sigma sqrt(1 - a^2) w_i, a = exp(-step / correlation). Draws
    ceil(length / step) + 1 standard normals from ``rng``. Returns (s (n,), d (n,)); the offset
    at any arc length is ``np.interp(s_query, s, d)``.
    """
    from scipy.signal import lfilter

    n = int(np.ceil(length_m / step_m)) + 1
    a = np.exp(-step_m / correlation_m)
    w = rng.standard_normal(n)
    w[1:] *= np.sqrt(-np.expm1(-2.0 * step_m / correlation_m))  # sqrt(1 - a^2)
    return np.arange(n) * step_m, lfilter([sigma_m], [1.0, -a], w)
