"""Report-to-track association.

Truth-label association (the oracle engine's) and global-nearest-neighbour costs; the
measurement-driven GNN and MHT that use them are in ``core.tracking.tracker``.
"""
from __future__ import annotations

import numpy as np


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
    from core.evaluation.metrics import chi2_ppf
    from core.filters.kalman import wrap_angle

    if not 0 < gate_prob < 1:
        raise ValueError(f"gate_prob = {gate_prob!r}: must be in (0, 1)")
    y = z[:, None, :, :] - z_pred[:, :, None, :]  # (B, T, N, m)
    y[..., 1] = wrap_angle(y[..., 1])
    Sinv = np.linalg.inv(S)
    d2 = np.einsum("btni,btij,btnj->btn", y, Sinv, y)
    m = z.shape[-1]
    gate = chi2_ppf(gate_prob, m)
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
    from core.tracking.assignment import assign_batch

    cost, in_gate, unassigned = gnn_costs(z_pred, S, track_ok, z, report_ok, gate_prob)
    return assign_batch(cost, track_ok, report_ok, unassigned_cost=unassigned), in_gate
