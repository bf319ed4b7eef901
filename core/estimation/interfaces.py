"""What the dwell loop hands its two strategies, and what they hand back.

The loop (``core.estimation.loop``) owns the sequence of the paper's Fig. 3; two strategies,
picked by the facade, fill it in:

* an **association** (``Association``: oracle truth labels, GNN or MHT, in ``core.tracking``)
  owns the target tracks: it predicts them with the predicted bias, assigns the dwell's
  reports, updates the tracks, manages them, names the fiducials and records the tracks;
* a **bias estimator** (``BiasEstimator``: today the paper's per-sensor decoupled EKF,
  ``core.estimation.bias_estimators.DecoupledBiasEKF``) owns the bias state: its time update,
  its compound update from the fiducials, its record.

They meet in two small types. ``BiasPrediction`` is the bias estimate every target filter
uses at the dwell (zero in lanes that estimate nothing). ``FiducialBatch`` is everything a
compound update needs about the dwell's fiducials, per estimating (lane, run) problem: the
static fiducials (track or survey), the road fiducials, their reports and which are used
(defined with the compiled steps' bundles, ``core.kernels.bundles``).
An estimator that keeps the tracks' cross-covariance with the bias (a coupled or a consider
filter) reads the same batch; the track and fiducial states are the batch's arrays.

Shapes: L lanes (modes), R runs, S sensors, n = (estimating lanes) x R problems, Ts static
slots and Tm road slots per problem (targets for the oracle, track slots for a tracker).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from core.kernels.bundles import FiducialBatch, SensorState
from core.models.bias_dynamics import N_BIAS

__all__ = ["Association", "BiasEstimator", "BiasPrediction", "Dwell", "FiducialBatch", "Record"]


class Dwell(NamedTuple):
    """One dwell: its index, sensor, time, step from the previous dwell and the sensor's
    ECEF position (3,), velocity (3,) and ENU-to-ECEF rotation (3, 3)."""

    k: int
    sensor: int
    t_s: float
    dt_s: float
    X_s: np.ndarray
    V_s: np.ndarray
    R_s: np.ndarray

    @classmethod
    def of(cls, world, k: int, t_prev_s: float) -> Dwell:
        t = float(world.dwell_t_s[k])
        return cls(k, int(world.dwell_sensor[k]), t, t - t_prev_s, world.sensor_ecef[k], world.sensor_vel_ecef[k],
                   world.sensor_R_enu_ecef[k])

    @property
    def sensor_state(self) -> SensorState:
        """The sensor as the compiled steps take it (``kernels.bundles.SensorState``)."""
        return SensorState(self.X_s, self.R_s, self.V_s)


class BiasPrediction(NamedTuple):
    """The dwell sensor's predicted bias in every lane and run.

    x : (L, R, 5) and P : (L, R, 5, 5) the bias filter's prediction (the prior in lanes that
    estimate nothing); used : (L, R, 5) the bias the target filters subtract (x where the lane
    estimates, else 0); estimating : (L,) bool.
    """

    x: np.ndarray
    P: np.ndarray
    used: np.ndarray
    estimating: np.ndarray

    def P_used(self) -> np.ndarray:
        """(L, R, 5, 5) the covariance of ``used`` (0 where the lane estimates nothing)."""
        return np.where(self.estimating[:, None, None, None], self.P, 0.0)


@dataclass
class Record:
    """The loop's output arrays (``EstimationResult`` documents them); strategies write their
    rows at each dwell. Track arrays start as "no track" (NaN, False)."""

    track_en: np.ndarray
    track_ven: np.ndarray
    track_P_en: np.ndarray
    track_valid: np.ndarray
    manoeuvre_prob: np.ndarray
    bias_est: np.ndarray
    bias_sigma: np.ndarray  # variances until the loop's end
    bias_P: np.ndarray
    bias_nees: np.ndarray
    bias_nis: np.ndarray
    n_fiducials: np.ndarray
    track_nees: np.ndarray
    track_nees_position: np.ndarray

    @classmethod
    def allocate(cls, K: int, L: int, R: int, Rc: int, T: int, S: int) -> Record:
        return cls(track_en=np.full((K, L, R, T, 2), np.nan), track_ven=np.zeros((K, L, R, T, 2)),
                   track_P_en=np.full((K, L, Rc, T, 2, 2), np.nan), track_valid=np.zeros((K, L, R, T), bool),
                   manoeuvre_prob=np.full((K, L, Rc, T), np.nan), bias_est=np.empty((K, L, R, S, N_BIAS)),
                   bias_sigma=np.empty((K, L, R, S, N_BIAS)), bias_P=np.empty((K, L, Rc, S, N_BIAS, N_BIAS)),
                   bias_nees=np.full((K, L, R), np.nan), bias_nis=np.full((K, L, R), np.nan),
                   n_fiducials=np.zeros((K, L, R), int), track_nees=np.full((K, L, R, T), np.nan),
                   track_nees_position=np.full((K, L, R, T), np.nan))


class Association(Protocol):
    """Reports to tracks, and the tracks themselves (see the module docstring)."""

    def predict(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """Time update of every track and its bias-aware predicted measurement."""

    def associate(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """Assign the dwell's reports to the predicted tracks."""

    def update(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """Update the tracks with their reports; confirm, delete and start tracks."""

    def fiducials(self, dwell: Dwell) -> FiducialBatch | None:
        """The dwell's fiducials for the estimating lanes (None: no lane estimates)."""

    def record(self, dwell: Dwell, out: Record) -> None:
        """Write the dwell's track rows of ``out``."""

    def seconds(self) -> dict:
        """Wall time per phase."""

    def result(self):
        """The association's own results (``TrackerResult``), or None."""


class BiasEstimator(Protocol):
    """The bias state of every lane, run and sensor (see the module docstring)."""

    def predict(self, dwell: Dwell) -> BiasPrediction:
        """Time update of the dwell sensor's bias."""

    def update(self, dwell: Dwell, prediction: BiasPrediction, fiducials: FiducialBatch | None,
               out: Record) -> None:
        """Compound update from the fiducials (none: the prediction stands); writes the
        dwell's NEES, NIS and fiducial count rows of ``out``."""

    def record(self, k: int, out: Record) -> None:
        """Write the dwell's bias rows of ``out``."""
