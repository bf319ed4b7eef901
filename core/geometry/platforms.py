"""Sensor platforms flying racetrack orbits, and their dwell schedule.

A racetrack is two straight legs of length ``L`` joined by 180-degree turns of radius
``rho``. The inner leg is perpendicular to the bearing ``beta`` (clockwise from north) from
the region centre and passes ``standoff`` from it; the outer leg lies ``2 rho`` further out.
Horizontal geometry is laid out in the region's ENU tangent plane; the aircraft flies at a
constant height above the ellipsoid at the geodetic point below each tangent-plane point.
A sensor in a turn reports nothing (the paper's drop-out at 900-1000 s).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from core.geometry import geodesy


@dataclass(frozen=True)
class Racetrack:
    """Racetrack orbit in the region frame (all SI).

    Attributes: bearing_rad (clockwise from north, region centre to the inner leg's middle),
    standoff_m, altitude_m (above the ellipsoid), speed_mps, leg_length_m, turn_radius_m,
    clockwise (bool), mid_leg_time_s (time at the inner leg's middle).
    """

    bearing_rad: float
    standoff_m: float
    altitude_m: float
    speed_mps: float
    leg_length_m: float
    turn_radius_m: float
    clockwise: bool
    mid_leg_time_s: float

    @property
    def period_s(self) -> float:
        return (2 * self.leg_length_m + 2 * np.pi * self.turn_radius_m) / self.speed_mps

    def _axes(self):
        u_out = np.array([np.sin(self.bearing_rad), np.cos(self.bearing_rad)])
        d = np.array([-u_out[1], u_out[0]])  # u_out turned 90 deg counter-clockwise
        if not self.clockwise:
            d = -d
        return u_out, d

    def horizontal(self, t_s):
        """Region-frame horizontal position (..., 2) in m and an in-turn flag (...)."""
        t_s = np.asarray(t_s, dtype=float)
        L, rho = self.leg_length_m, self.turn_radius_m
        u_out, d = self._axes()
        c = self.standoff_m * u_out
        perim = 2 * L + 2 * np.pi * rho
        s = np.mod((t_s - self.mid_leg_time_s) * self.speed_mps + L / 2, perim)
        out = np.empty(s.shape + (2,))
        leg1 = s < L
        turn1 = (s >= L) & (s < L + np.pi * rho)
        leg2 = (s >= L + np.pi * rho) & (s < 2 * L + np.pi * rho)
        turn2 = s >= 2 * L + np.pi * rho
        a = c - d * L / 2  # start of the inner leg
        b = c + d * L / 2  # end of the inner leg
        out[leg1] = a + d * s[leg1, None]
        phi = (s[turn1] - L) / rho
        o1 = b + rho * u_out
        out[turn1] = o1 + rho * (-np.cos(phi)[:, None] * u_out + np.sin(phi)[:, None] * d)
        out[leg2] = b + 2 * rho * u_out - d * (s[leg2, None] - L - np.pi * rho)
        phi = (s[turn2] - 2 * L - np.pi * rho) / rho
        o2 = a + rho * u_out
        out[turn2] = o2 + rho * (np.cos(phi)[:, None] * u_out - np.sin(phi)[:, None] * d)
        return out, turn1 | turn2


@dataclass(frozen=True)
class PlatformTrack:
    """Reported platform states sampled at given times.

    Attributes
    ----------
    times_s : (K,)
    ecef : (K, 3) reported position; vel_ecef : (K, 3) velocity (m/s)
    lla : (K, 3) reported [lat_rad, lon_rad, alt_m]
    R_enu_ecef : (K, 3, 3) sensor ENU frame at the reported position
    in_turn : (K,) bool
    horizontal_m : (K, 2) region-frame horizontal position
    """

    times_s: np.ndarray
    ecef: np.ndarray
    vel_ecef: np.ndarray
    lla: np.ndarray
    R_enu_ecef: np.ndarray
    in_turn: np.ndarray
    horizontal_m: np.ndarray


def platform_ecef(orbit: Racetrack, origin_lla, t_s):
    """ECEF position (..., 3) of the platform at times t_s, plus lla and the turn flag.

    The racetrack is laid out on the ground and flown at ``altitude_m``: its ground track is
    traced at speed_mps * Rg / (Rg + altitude) (Rg the Gaussian radius of curvature at the
    region), so that the aircraft itself flies at speed_mps.
    """
    lat0 = origin_lla[0]
    Rg = np.sqrt(geodesy.meridian_radius_m(lat0) * geodesy.prime_vertical_radius_m(lat0))
    scale = Rg / (Rg + orbit.altitude_m)
    ground = dataclasses.replace(orbit, speed_mps=orbit.speed_mps * scale,
                                 leg_length_m=orbit.leg_length_m, turn_radius_m=orbit.turn_radius_m)
    en, in_turn = ground.horizontal(t_s)
    R0 = geodesy.R_enu_ecef(origin_lla[0], origin_lla[1])
    p = geodesy.lla2ecef(origin_lla) + en[..., 0, None] * R0[0] + en[..., 1, None] * R0[1]
    lla = geodesy.ecef2lla(p)
    lla[..., 2] = orbit.altitude_m
    return geodesy.lla2ecef(lla), lla, in_turn, en


def sample_platform(orbit: Racetrack, origin_lla, t_s) -> PlatformTrack:
    """Sample reported position, velocity (central difference, 0.05 s) and frame."""
    t_s = np.asarray(t_s, dtype=float)
    X, lla, in_turn, en = platform_ecef(orbit, origin_lla, t_s)
    h = 0.05
    Xp = platform_ecef(orbit, origin_lla, t_s + h)[0]
    Xm = platform_ecef(orbit, origin_lla, t_s - h)[0]
    V = (Xp - Xm) / (2 * h)
    return PlatformTrack(t_s, X, V, lla, geodesy.R_enu_ecef(lla[..., 0], lla[..., 1]), in_turn, en)


def dwell_schedule(first_dwell_s, revisit_s, t0_s, t1_s, in_turn_fn):
    """Dwell times of one sensor in [t0_s, t1_s], dropping those in a turn.

    in_turn_fn maps times (K,) -> bool (K,).
    """
    k0 = np.ceil((t0_s - first_dwell_s) / revisit_s - 1e-9)
    k1 = np.floor((t1_s - first_dwell_s) / revisit_s + 1e-9)
    t = first_dwell_s + revisit_s * np.arange(k0, k1 + 1)
    return t[~in_turn_fn(t)]


def sensor_ground_tracks(orbits, origin_lla, t_s):
    """Every sensor at times t_s (K,): (K, S, 3) region-frame east, north of its ground track
    and altitude (m), and (K, S) in-turn flags (a sensor in a turn reports nothing)."""
    K, S = np.size(t_s), len(orbits)
    pos = np.empty((K, S, 3))
    turn = np.empty((K, S), bool)
    for s, orb in enumerate(orbits):  # a few sensors
        _, lla, in_turn, en = platform_ecef(orb, origin_lla, t_s)
        pos[:, s, :2], pos[:, s, 2], turn[:, s] = en, lla[:, 2], in_turn
    return pos, turn
