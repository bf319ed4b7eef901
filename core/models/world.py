"""The world built from a scenario: everything deterministic about it, sampled at the dwells.

``core.simulation.build_world`` builds it; the measurement model (``core.models.measurement``)
and the simulation both read it, so it lives here, below both (``core.simulation`` re-exports it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.geometry.ground_frame import GroundFrame


@dataclass(frozen=True)
class World:
    """Everything deterministic about a scenario, sampled at the dwells.

    K dwells, T targets (static movers first, then moving targets), S sensors.

    Attributes
    ----------
    frame : GroundFrame
    target_names : tuple of T str; is_static : (T,) bool
    sensor_names : tuple of S str; orbits : tuple of S Racetrack
    paths : tuple of RoadPath (one per moving target)
    dwell_t_s : (K,); dwell_sensor : (K,) int
    sensor_ecef, sensor_vel_ecef : (K, 3) reported platform position / velocity at each dwell
    sensor_lla : (K, 3); sensor_R_enu_ecef : (K, 3, 3)
    truth_en_m, truth_ven_mps : (K, T, 2) region-frame truth position / velocity
    truth_ecef, truth_vel_ecef : (K, T, 3); truth_lla : (K, T, 3)
    truth_map_offset_m : (K, T) the truth's offset from its mapped road along the road's left
        normal (``RoadPath.normal``): the road-map error (0 for static movers and an exact map)
    """

    frame: GroundFrame
    target_names: tuple
    is_static: np.ndarray
    sensor_names: tuple
    orbits: tuple
    paths: tuple
    dwell_t_s: np.ndarray
    dwell_sensor: np.ndarray
    sensor_ecef: np.ndarray
    sensor_vel_ecef: np.ndarray
    sensor_lla: np.ndarray
    sensor_R_enu_ecef: np.ndarray
    truth_en_m: np.ndarray
    truth_ven_mps: np.ndarray
    truth_ecef: np.ndarray
    truth_vel_ecef: np.ndarray
    truth_lla: np.ndarray
    truth_map_offset_m: np.ndarray

    @property
    def n_targets(self) -> int:
        return len(self.target_names)

    def derived(self, name: str, build):
        """A table derived from the world, built once by ``build()`` and kept beside it (the
        world is frozen, so derived tables live in its instance dict, not in fields)."""
        store = self.__dict__.setdefault("_derived", {})
        if name not in store:
            store[name] = build()
        return store[name]

    @property
    def truth_road_state(self) -> np.ndarray:
        """(K, Tm, 2) every mover's true arc length (m) and speed (m/s) along its road."""
        def build():
            out = np.zeros((self.dwell_t_s.size, len(self.paths), 2))
            for j, p in enumerate(self.paths):  # one per road definition
                out[:, j, 0], out[:, j, 1] = p.arc_state(self.dwell_t_s)
            return out

        return self.derived("truth_road_state", build)

    @property
    def n_sensors(self) -> int:
        return len(self.sensor_names)

    @property
    def mover_index(self) -> np.ndarray:
        return np.flatnonzero(~self.is_static)

    @property
    def static_index(self) -> np.ndarray:
        return np.flatnonzero(self.is_static)
