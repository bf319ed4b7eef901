"""Simulation: the world built from a scenario, and Monte-Carlo GMTI measurements.

The world (terrain, orbits, roads, dwell schedule, truth at each dwell) is the same in every
Monte-Carlo run, as EDS1's recorded vehicle tracks and sensor trajectories were; the biases,
random errors, detections and survey errors differ per run. Runs are a leading array axis.

The road-map error (``targets[].map_error_sigma_m``) is part of the world: a mover's true
path lies beside its mapped road (its legs, which the tracker knows) by an offset drawn from
its own generator, seeded by its ``map_error_seed`` and its index (``map_error_offsets``); the
Monte-Carlo generator of ``simulate`` is not touched, and with ``map_error_sigma_m = 0``
nothing is drawn and the world is as without the keys.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.filters.kalman import wrap_angle
from core.geometry import geodesy
from core.geometry.ground_frame import GroundFrame
from core.geometry.platforms import Racetrack, dwell_schedule, platform_ecef, sample_platform
from core.geometry.targets import RoadPath, build_road_path, lateral_map_offsets, model_speed_profile
from core.geometry.terrain import ElevationGrid, load_elevation_file, synthetic_terrain
from core.models.bias_dynamics import N_BIAS, bias_sigmas, sample_ou_paths
from core.models.measurement import measure
from core.models.world import World


def build_terrain(scn) -> ElevationGrid:
    """The scenario's elevation grid: synthetic and seeded, or read from a file."""
    t, reg = scn.terrain, scn.region
    if t.source == "file":
        half_lat = t.extent_m / 2 / geodesy.meridian_radius_m(reg.center_lat_rad)
        half_lon = t.extent_m / 2 / (geodesy.prime_vertical_radius_m(reg.center_lat_rad) * np.cos(reg.center_lat_rad))
        bounds = (reg.center_lat_rad - half_lat, reg.center_lat_rad + half_lat,
                  reg.center_lon_rad - half_lon, reg.center_lon_rad + half_lon)
        try:
            return load_elevation_file(t.path, geoid_undulation_m=reg.geoid_undulation_m, bounds_rad=bounds)
        except (OSError, ValueError, ImportError) as exc:
            from core.scenario import ScenarioError

            src = scn.source_path or "<Scenario>"
            what = exc.strerror if isinstance(exc, OSError) and exc.strerror else " ".join(str(exc).split())
            raise ScenarioError(f"{src}: terrain.path = {t.path!r}: {what}", source=src, key="terrain.path") from None
    return synthetic_terrain(
        reg.center_lat_rad, reg.center_lon_rad, t.extent_m, t.relief_m, t.base_height_m, t.hills,
        np.random.default_rng(t.seed), post_spacing_arcsec=np.degrees(t.post_spacing_rad) * 3600.0,
        geoid_undulation_m=reg.geoid_undulation_m,
    )


def orbit_of(sensor) -> Racetrack:
    return Racetrack(
        bearing_rad=sensor.bearing_rad, standoff_m=sensor.standoff_m, altitude_m=sensor.altitude_m,
        speed_mps=sensor.speed_mps, leg_length_m=sensor.leg_length_m,
        turn_radius_m=sensor.turn_radius_m, clockwise=sensor.direction == "clockwise",
        mid_leg_time_s=sensor.mid_leg_time_s,
    )


def path_of(target) -> RoadPath:
    legs = [(leg.length_m, leg.speed_mps, leg.turn_rad) for leg in target.legs]
    return build_road_path((target.start_east_m, target.start_north_m), target.heading_rad, legs,
                           target.turn_radius_m, target.accel_mps2, t0_s=0.0)


def model_motion_paths(scn, paths: tuple[RoadPath, ...], t_s: np.ndarray) -> tuple[RoadPath, ...]:
    """The paths with ``motion = "model"`` targets' speed profiles drawn from the tracker's IMM
    (``targets.model_speed_profile`` with ``tracker.quiet_q_m2ps3`` / ``manoeuvre_q_m2ps3`` and
    the switching rates), each from its own generator ``SeedSequence(motion_seed, spawn_key=(target
    index,))``; per world, the same in every Monte-Carlo run, as the map error."""
    from core.filters.target_filter import switching_matrix

    trk = scn.tracker
    q = (trk.quiet_q_m2ps3, trk.manoeuvre_q_m2ps3)
    Pi = switching_matrix(trk.quiet_to_manoeuvre_prob, trk.manoeuvre_to_quiet_prob)
    out = []
    for j, (tg, p) in enumerate(zip(scn.targets, paths, strict=True)):  # once per road definition
        if tg.motion != "model":
            out.append(p)
            continue
        rng = np.random.default_rng(np.random.SeedSequence(tg.motion_seed, spawn_key=(j,)))
        try:
            out.append(model_speed_profile(p, t_s, q, Pi, rng))
        except ValueError as err:
            raise ValueError(f"targets[{j}] ({tg.name}): {err}; choose another targets[{j}].motion_seed "
                             "or a lower tracker.manoeuvre_q_m2ps3") from None
    return tuple(out)


def map_error_offsets(scn, paths: tuple[RoadPath, ...], t_s: np.ndarray) -> np.ndarray:
    """(K, Tm) each mover's lateral map error at times t_s: its offset from the mapped road
    along the left road normal (``RoadPath.normal``), at its arc length then
    (``targets.lateral_map_offsets`` with the target's ``map_error_sigma_m`` and
    ``map_error_correlation_m``, from its own generator
    ``SeedSequence(map_error_seed, spawn_key=(target index,))``, so that a mover's error does
    not depend on the other roads). Zero, with nothing drawn, where ``map_error_sigma_m`` is 0.

    Per world, not per run: the map is wrong by a fixed amount, and the Monte-Carlo runs (like
    EDS1's repeated passes) all drive the same roads beside the same map.
    """
    out = np.zeros((np.size(t_s), len(paths)))
    for j, (tg, p) in enumerate(zip(scn.targets, paths, strict=True)):  # once per road definition
        if tg.map_error_sigma_m <= 0:
            continue
        rng = np.random.default_rng(np.random.SeedSequence(tg.map_error_seed, spawn_key=(j,)))
        s_grid, d_grid = lateral_map_offsets(p.length_m, tg.map_error_sigma_m, tg.map_error_correlation_m, rng)
        out[:, j] = np.interp(p.arc_state(t_s)[0], s_grid, d_grid)
    return out


def build_world(scn, terrain: ElevationGrid | None = None) -> World:
    """Lay out the scenario: terrain, orbits, roads, dwells, truth at every dwell."""
    origin = np.array([scn.region.center_lat_rad, scn.region.center_lon_rad, 0.0])
    frame = GroundFrame(origin, terrain if terrain is not None else build_terrain(scn))
    orbits = tuple(orbit_of(s) for s in scn.sensors)
    t0, t1 = scn.time.track_start_s, scn.time.end_s
    times, sensors = [], []
    for i, (s, orb) in enumerate(zip(scn.sensors, orbits, strict=True)):  # loop over a few sensors
        t = dwell_schedule(s.first_dwell_s, s.revisit_s, t0, t1,
                           lambda tt, o=orb: platform_ecef(o, origin, tt)[2])
        times.append(t)
        sensors.append(np.full(t.size, i))
    times = np.concatenate(times)
    sensors = np.concatenate(sensors)
    order = np.lexsort((sensors, times))
    dwell_t, dwell_s = times[order], sensors[order]
    K = dwell_t.size
    if K == 0:
        raise ValueError("the scenario has no dwells: every sensor is in a turn or the time window is empty "
                         "(see time.track_start_s, time.end_s, sensors[].first_dwell_s, sensors[].mid_leg_time_s)")
    X_s = np.empty((K, 3))
    V_s = np.empty((K, 3))
    lla_s = np.empty((K, 3))
    R_s = np.empty((K, 3, 3))
    for i, orb in enumerate(orbits):
        sel = dwell_s == i
        pt = sample_platform(orb, origin, dwell_t[sel])
        X_s[sel], V_s[sel], lla_s[sel], R_s[sel] = pt.ecef, pt.vel_ecef, pt.lla, pt.R_enu_ecef

    paths = tuple(path_of(t) for t in scn.targets)
    if any(t.motion == "model" for t in scn.targets):
        paths = model_motion_paths(scn, paths, dwell_t)
    n_static, n_mov = len(scn.static_movers), len(scn.targets)
    en = np.zeros((K, n_static + n_mov, 2))
    ven = np.zeros_like(en)
    en[:, :n_static] = np.array([[m.east_m, m.north_m] for m in scn.static_movers]).reshape(-1, 2)
    for j, p in enumerate(paths):  # loop over the scenario's road definitions, once
        en[:, n_static + j], ven[:, n_static + j] = p.sample(dwell_t)
    # the road-map error: the truth beside its mapped road; its velocity stays along the mapped
    # tangent (an OU offset has no derivative; a smooth offset of sigma over its correlation
    # length L turns the heading by about sigma / L, 1 % at 5 m / 500 m)
    offset = np.zeros((K, n_static + n_mov))
    if any(t.map_error_sigma_m > 0 for t in scn.targets):
        offset[:, n_static:] = map_error_offsets(scn, paths, dwell_t)
        for j, (tg, p) in enumerate(zip(scn.targets, paths, strict=True)):
            if tg.map_error_sigma_m > 0:
                en[:, n_static + j] += offset[:, n_static + j, None] * p.normal(p.arc_state(dwell_t)[0])
    X_t, lla_t, J = frame.ground(en, jacobian=True)
    V_t = np.einsum("...ij,...j->...i", J, ven)
    inside = frame.terrain.contains(lla_t[..., 0], lla_t[..., 1])
    names = tuple(m.name for m in scn.static_movers) + tuple(t.name for t in scn.targets)
    if not inside.all():
        j = int(np.argwhere(~inside)[0][1])
        raise ValueError(f"{names[j]} leaves the terrain grid (terrain.extent_km) during the run; "
                         "enlarge terrain.extent_km or move the target")
    return World(
        frame=frame, target_names=names,
        is_static=np.array([True] * n_static + [False] * n_mov),
        sensor_names=tuple(s.name for s in scn.sensors), orbits=orbits, paths=paths,
        dwell_t_s=dwell_t, dwell_sensor=dwell_s, sensor_ecef=X_s, sensor_vel_ecef=V_s,
        sensor_lla=lla_s, sensor_R_enu_ecef=R_s, truth_en_m=en, truth_ven_mps=ven,
        truth_ecef=X_t, truth_vel_ecef=V_t, truth_lla=lla_t, truth_map_offset_m=offset,
    )


@dataclass(frozen=True)
class Measurements:
    """Monte-Carlo measurements at every dwell (R runs).

    Attributes
    ----------
    z_biased, z_unbiased : (K, R, T, 3) [range_m, azimuth_rad, range_rate_mps]; the same
        random errors in both, so ``no_bias`` is "the same scenario measured without biases".
    detected : (K, R, T) bool: Pd draw (per class) and, for movers, radial speed above the MDV.
    bias_true : (K, R, S, 5) true bias of every sensor at every dwell time.
    survey_en_m : (R, T, 2) surveyed locations (truth + survey error; movers' rows unused).
    false_z : (K, R, F, 3) false reports of each dwell (F the most in any dwell; 0 without
        clutter), the same in the biased and unbiased sets; false_valid : (K, R, F) bool.
    false_en_m : (K, R, F, 2) where each false report lies on the ground (region frame).
    """

    z_biased: np.ndarray
    z_unbiased: np.ndarray
    detected: np.ndarray
    bias_true: np.ndarray
    survey_en_m: np.ndarray
    false_z: np.ndarray
    false_valid: np.ndarray
    false_en_m: np.ndarray

    @property
    def n_runs(self) -> int:
        return self.z_biased.shape[1]

    def dwell_reports(self, k: int, biased: bool = True):
        """The reports of dwell k as a tracker sees them, with the truth kept apart.

        Returns z (R, T + F, 3) [range_m, azimuth_rad, range_rate_mps], valid (R, T + F) bool
        (a report exists) and label (R, T + F) int: the target it came from, -1 for a false
        report (for scoring only: an association must not read it). Target reports come
        first, then false ones; a report's position in the list says nothing else.
        """
        zt = (self.z_biased if biased else self.z_unbiased)[k]
        R, T = zt.shape[:2]
        F = self.false_z.shape[2]
        z = np.concatenate([zt, self.false_z[k]], axis=1)
        valid = np.concatenate([self.detected[k], self.false_valid[k]], axis=1)
        label = np.concatenate([np.broadcast_to(np.arange(T), (R, T)), np.full((R, F), -1)], axis=1)
        return z, valid, np.where(valid, label, -1)


def simulate(world: World, scn, runs: int, rng: np.random.Generator) -> Measurements:
    """Draw biases, random errors, detections and survey errors for ``runs`` runs."""
    return measured(world, draw(world, scn, runs, rng))


@dataclass(frozen=True)
class Draws:
    """What ``simulate`` draws from its generator, before the measurement function: the true
    biases ``bias_true`` (K, R, S, 5), the random errors ``noise`` (K, R, T, 3) in range, azimuth
    and range rate, ``detected``, ``survey_en_m`` and the false reports as ``Measurements``
    holds them. ``measured`` turns any runs of them into those runs' measurements."""

    bias_true: np.ndarray
    noise: np.ndarray
    detected: np.ndarray
    survey_en_m: np.ndarray
    false_z: np.ndarray
    false_valid: np.ndarray
    false_en_m: np.ndarray

    @property
    def n_runs(self) -> int:
        return self.noise.shape[1]


def draw(world: World, scn, runs: int, rng: np.random.Generator) -> Draws:
    """``simulate``'s draws from ``rng``, in its order: the biases' paths, the random errors,
    the detections, the survey errors, then (only with clutter) the false reports."""
    K, T, S = world.dwell_t_s.size, world.n_targets, world.n_sensors
    sigma_b, tau_b = bias_sigmas(scn.bias)
    b_all = sample_ou_paths(world.dwell_t_s, np.maximum(tau_b, 1e-9), sigma_b, rng, (runs, S))
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    noise = rng.standard_normal((K, runs, T, 3)) * sig
    # GMTI sees a mover only when its radial ground speed exceeds the MDV.
    los = world.truth_ecef - world.sensor_ecef[:, None]
    los /= np.linalg.norm(los, axis=-1, keepdims=True)
    radial = np.abs(np.einsum("kti,kti->kt", los, world.truth_vel_ecef))
    visible = world.is_static[None, :] | (radial > scn.detection.mdv_mps)
    pd = np.where(world.is_static, scn.detection.static_probability, scn.detection.probability)
    detected = visible[:, None, :] & (rng.random((K, runs, T)) < pd)
    survey = world.truth_en_m[0][None] + rng.standard_normal((runs, T, 2)) * scn.fiducials.survey_sigma_m
    # drawn last, and only with clutter, so that a clean scenario's draws stay as they were
    fz, fvalid, fen = false_alarms(world, scn, runs, rng)
    return Draws(b_all, noise, detected, survey, fz, fvalid, fen)


def measured(world: World, draws: Draws, runs: slice = slice(None)) -> Measurements:
    """The measurements of the runs ``runs`` of ``draws``: the measurement function at the
    truth with each run's bias (and without it) plus its random errors. Every (dwell, run,
    target) is computed on its own, so runs [a, b) of these are runs [a, b) of the whole."""
    K = world.dwell_t_s.size
    b_all = draws.bias_true[:, runs]
    b_dwell = b_all[np.arange(K), :, world.dwell_sensor]  # (K, R, 5) bias of the dwell's sensor
    noise = draws.noise[:, runs]
    Xs = world.sensor_ecef[:, None, None]
    Vs = world.sensor_vel_ecef[:, None, None]
    Rs = world.sensor_R_enu_ecef[:, None, None]
    Xt = world.truth_ecef[:, None]
    Vt = world.truth_vel_ecef[:, None]
    z_b = measure(Xt, Vt, Xs, Rs, Vs, b_dwell[:, :, None, :])
    zero = np.zeros((1, 1, 1, N_BIAS))
    z_0 = measure(Xt, Vt, Xs, Rs, Vs, zero)
    z_b = z_b + noise
    z_0 = z_0 + noise
    for z in (z_b, z_0):
        z[..., 1] = wrap_angle(z[..., 1])
    return Measurements(z_b, z_0, draws.detected[:, runs], b_all, draws.survey_en_m[runs], draws.false_z[:, runs],
                        draws.false_valid[:, runs], draws.false_en_m[:, runs])


FALSE_ALARM_MAX_RANGE_RATE_MPS = 30.0
"""False reports' radial speeds over the ground are uniform over MDV < |speed| < this (a
clutter residue that passed the MDV notch)."""


def false_alarms(world: World, scn, runs: int, rng: np.random.Generator):
    """False reports: a Poisson number per dwell and run (mean density x the terrain square's
    area), placed uniformly over that square on the terrain, measured in range and azimuth
    from the dwell's sensor with the measurement noise, and given the range-rate of the ground
    there (the platform's motion) plus a radial speed uniform in
    MDV < |speed| < FALSE_ALARM_MAX_RANGE_RATE_MPS with a random sign: clutter residue that
    passed the MDV notch.

    Returns false_z (K, R, F, 3), false_valid (K, R, F), false_en_m (K, R, F, 2).
    """
    K = world.dwell_t_s.size
    density = scn.detection.false_alarm_density_per_km2
    if density <= 0:
        return np.zeros((K, runs, 0, 3)), np.zeros((K, runs, 0), bool), np.zeros((K, runs, 0, 2))
    side_m = scn.terrain.extent_m
    counts = rng.poisson(density * (side_m / 1000.0) ** 2, size=(K, runs))
    F = int(counts.max(initial=0))
    valid = np.arange(F)[None, None, :] < counts[..., None]
    en = rng.uniform(-side_m / 2, side_m / 2, size=(K, runs, F, 2)) * 0.999  # inside the grid
    X, _ = world.frame.ground(en)
    Xs = world.sensor_ecef[:, None, None]
    Rs = world.sensor_R_enu_ecef[:, None, None]
    Vs = world.sensor_vel_ecef[:, None, None]
    # range-rate of the ground there (the platform's motion), to which the residue's own adds
    z = measure(X, np.zeros_like(X), Xs, Rs, Vs, np.zeros((1, 1, 1, N_BIAS)))
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad])
    z[..., :2] += rng.standard_normal((K, runs, F, 2)) * sig
    z[..., 1] = wrap_angle(z[..., 1])
    lo = scn.detection.mdv_mps
    speed = rng.uniform(lo, max(FALSE_ALARM_MAX_RANGE_RATE_MPS, lo), size=(K, runs, F))
    z[..., 2] += np.where(rng.random((K, runs, F)) < 0.5, -speed, speed)
    return np.where(valid[..., None], z, np.nan), valid, np.where(valid[..., None], en, np.nan)
