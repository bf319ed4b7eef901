"""Report-to-track association.

The tracker receives the dwell's reports and, for every track, the predicted measurement and
gradient from the bias-aware measurement-prediction step; it returns, for every track, the
index of the report assigned to it (-1 for none). The filters then update with that report.
A multiple-hypothesis tracker plugs in here with the same signature.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackPredictions:
    """What the tracker sees of every track at a dwell, from the bias-aware measurement
    prediction step (paper Fig. 3). L modes, R runs, Ts static and Tm road tracks, Mo models.

    static_x (L, R, Ts, 2), static_P (L, R, Ts, 2, 2): static tracks' states;
    static_z (L, R, Ts, 3), static_H (L, R, Ts, 3, 2), static_R (L, R, Ts, 3, 3): their predicted
    measurement, its gradient and the measurement covariance (S = H P H' + R);
    road_x (L, R, Tm, Mo, 2), road_P, road_z (L, R, Tm, Mo, 3), road_H (L, R, Tm, Mo, 3, 2),
    road_R (L, R, Tm, Mo, 3, 3), road_c (L, R, Tm, Mo): the same per IMM model, with the
    predicted model probabilities;
    static_index (Ts,), mover_index (Tm,): the targets' track slots; valid (L, R, T) bool.
    """

    static_x: np.ndarray
    static_P: np.ndarray
    static_z: np.ndarray
    static_H: np.ndarray
    static_R: np.ndarray
    road_x: np.ndarray
    road_P: np.ndarray
    road_z: np.ndarray
    road_H: np.ndarray
    road_R: np.ndarray
    road_c: np.ndarray
    static_index: np.ndarray
    mover_index: np.ndarray
    valid: np.ndarray


def associate(method, report_z, report_valid, report_target, predictions: TrackPredictions, n_tracks):
    """Assign the dwell's reports to tracks.

    report_z : (L, R, N, 3) reports as each mode sees them; report_valid : (R, N) bool;
    report_target : (N,) true labels (used by ``oracle`` only); predictions : the tracks'
    predicted measurements and gradients (the engine passes None to ``oracle``, which reads
    labels only). Returns (L or 1, R, n_tracks) report index per track,
    -1 for none.
    """
    if method == "oracle":
        return associate_oracle(report_target, report_valid, n_tracks)[None]
    raise ValueError(f"association {method!r}: unknown; allowed: {', '.join(ASSOCIATORS)}")


ASSOCIATORS = ("oracle",)


def associate_oracle(report_target, report_valid, n_tracks):
    """Truth-label association ("oracle"): track j takes the report of target j.

    Parameters
    ----------
    report_target : (N,) int, true target index of each report (distinct labels)
    report_valid : (..., N) bool, report present in this dwell
    n_tracks : int

    Returns
    -------
    (..., n_tracks) int: report index for each track, -1 where the target was not reported.
    """
    report_target = np.asarray(report_target)
    out = np.full((*report_valid.shape[:-1], n_tracks), -1, dtype=np.int64)
    out[..., report_target] = np.where(report_valid, np.arange(report_target.size), -1)
    return out


def gnn_costs(z_pred, S, track_ok, z, report_ok, gate_prob: float = 0.99):
    """Global-nearest-neighbour costs of every (track, report) pair of a batch of dwells.

    z_pred : (B, T, m) predicted measurements [range_m, azimuth_rad, ...]; S : (B, T, m, m)
    innovation covariances (H P H' + R, bias-aware); track_ok (B, T), report_ok (B, N) bool;
    z : (B, N, m) reports. The innovation's azimuth (component 1) is wrapped.

    The cost of a pair is d^2 + ln det(2 pi S), the negative log-likelihood times two, with
    d^2 = y' S^-1 y; a pair outside the chi-square gate (d^2 > chi2_m(gate_prob)) is
    forbidden (+inf). Leaving a track without a report costs gate + ln det(2 pi S), so a
    pair is taken only when it beats the gate.
    Returns (cost (B, T, N), in_gate (B, T, N) bool, unassigned (B, T)).
    """
    from scipy.stats import chi2

    from .kalman import wrap_angle

    if not 0 < gate_prob < 1:
        raise ValueError(f"gate_prob = {gate_prob!r}: must be in (0, 1)")
    y = z[:, None, :, :] - z_pred[:, :, None, :]  # (B, T, N, m)
    y[..., 1] = wrap_angle(y[..., 1])
    Sinv = np.linalg.inv(S)
    d2 = np.einsum("btni,btij,btnj->btn", y, Sinv, y)
    m = z.shape[-1]
    gate = chi2.ppf(gate_prob, m)
    logdet = np.linalg.slogdet(2 * np.pi * S)[1]  # (B, T)
    ok = track_ok[:, :, None] & report_ok[:, None, :]
    in_gate = ok & (d2 <= gate)
    cost = np.where(in_gate, d2 + logdet[:, :, None], np.inf)
    return cost, in_gate, gate + logdet


def associate_gnn(z_pred, S, track_ok, z, report_ok, gate_prob: float = 0.99):
    """Global nearest neighbour: the minimum-cost assignment of reports to tracks per dwell.

    Arguments as :func:`gnn_costs`. All (mode, run) problems of a dwell are solved in one
    compiled call (``assignment.assign_batch``). Returns (assign (B, T) report index per
    track, -1 for none; in_gate (B, T, N) for the ambiguity rule).
    """
    from .assignment import assign_batch

    cost, in_gate, unassigned = gnn_costs(z_pred, S, track_ok, z, report_ok, gate_prob)
    return assign_batch(cost, track_ok, report_ok, unassigned_cost=unassigned), in_gate
