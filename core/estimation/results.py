"""Typed results of an estimation: what the loop returns and what the tracker adds.

K dwells, L modes, R runs, T targets, S sensors, J report slots of a dwell (T true targets
first, then the false-report slots), F track slots of a (mode, run).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def nees2(e, P):
    """(...) NEES e' P^-1 e of 2-vectors e (..., 2) with covariances P (..., 2, 2), by the 2x2
    inverse in closed form (NaN where P is not positive definite)."""
    a, b, c, d = P[..., 0, 0], P[..., 0, 1], P[..., 1, 0], P[..., 1, 1]
    det = a * d - b * c
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (d * e[..., 0] ** 2 - (b + c) * e[..., 0] * e[..., 1] + a * e[..., 1] ** 2) / det
    return np.where(det > 0, out, np.nan)


FREE, TENTATIVE, CONFIRMED = 0, 1, 2
"""Track slot states (``core.tracking.track_management`` applies them)."""


@dataclass(frozen=True)
class GospaSeries:
    """GOSPA of the confirmed road tracks against the movers at every dwell (K, L, R) each
    (``metrics.gospa_batch``)."""

    gospa_m: np.ndarray
    localisation_m: np.ndarray
    missed: np.ndarray
    false: np.ndarray
    ospa_m: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"gospa_m": self.gospa_m, "localisation_m": self.localisation_m, "missed": self.missed,
                "false": self.false, "ospa_m": self.ospa_m}


@dataclass(frozen=True)
class TrackView:
    """Run 0's tracks at every dwell, for the map: every slot, confirmed or not.

    en : (K, L, F, 2) float32 region-frame position (NaN: no track in the slot)
    status : (K, L, F) int8 track status (``track_management`` FREE, TENTATIVE, CONFIRMED)
    uid : (K, L, F) int32 track number (-1: none)
    """

    en: np.ndarray
    status: np.ndarray
    uid: np.ndarray

    def tentative_en(self, k: int, lane: int) -> np.ndarray:
        """(n, 2) the tentative (unconfirmed) tracks of a lane at dwell k, run 0."""
        return self.en[k, lane][self.status[k, lane] == TENTATIVE]

    def dwells_with_tentative(self, lane: int) -> np.ndarray:
        """The dwells at which a lane has at least one tentative track (run 0)."""
        return np.flatnonzero((self.status[:, lane] == TENTATIVE).any(axis=1))


@dataclass(frozen=True)
class TrackerResult:
    """The measurement-driven tracker's own results (gnn / mht), per mode.

    report_track : (K, L, R, J) the track (number per mode and run) each report updated in the
        best global hypothesis, -1 none
    report_label : (K, R, J) the report's true target (-1 false, -2 no report)
    target_track : (K, L, R, T) the track assigned to each target (-1 none)
    purity : (L, R) share of the reports of mover tracks (tracks whose most frequent source is
        a mover) from that mover (NaN: no such track)
    tracks_confirmed, false_tracks : (K, L, R) confirmed tracks, and those assigned to no target
    identity_switches : (L, R, T)
    gospa : GospaSeries
    fiducial_updates : (L,) fiducial uses; fiducials_from_false_reports (L,) of them on a false
        report; fiducials_from_false_tracks (L,) on a track whose most frequent source is clutter
    fiducial_log : (n, 5) int rows (dwell, problem = lane * R + run, track number, report label,
        static leaf 0/1)
    view : TrackView
    dropped : (L,) branches or tracks that found no free slot (``tracker.max_tracks``)
    seconds : wall time per tracker phase
    """

    association: str
    report_track: np.ndarray
    report_label: np.ndarray
    target_track: np.ndarray
    purity: np.ndarray
    tracks_confirmed: np.ndarray
    false_tracks: np.ndarray
    identity_switches: np.ndarray
    gospa: GospaSeries
    fiducial_updates: np.ndarray
    fiducials_from_false_reports: np.ndarray
    fiducials_from_false_tracks: np.ndarray
    fiducial_log: np.ndarray
    view: TrackView
    dropped: np.ndarray
    seconds: dict


@dataclass(frozen=True)
class EstimationResult:
    """Arrays from one estimation. K dwells, L modes, R runs, T targets, S sensors.

    Attributes
    ----------
    modes : tuple of L Mode
    track_en : (K, L, R, T, 2) track position estimate (region frame, m) after each dwell
    track_ven : (K, L, R, T, 2) velocity estimate (m/s; zero for static tracks)
    track_P_en : (K, L, Rc, T, 2, 2) horizontal covariance for the first Rc runs
    track_valid : (K, L, R, T) bool: the track exists (started from a report)
    manoeuvre_prob : (K, L, Rc, T) IMM probability of the manoeuvre model (NaN for static)
    bias_est : (K, L, R, S, 5) latest bias estimate of every sensor
    bias_sigma : (K, L, R, S, 5) its standard deviations
    bias_P : (K, L, Rc, S, 5, 5) full covariance for the first Rc runs
    bias_nees : (K, L, R) NEES of the dwell sensor's posterior (NaN: no estimation / no fiducial)
    bias_nis : (K, L, R) NIS of the dwell's compound bias update, 2 n_fiducials degrees of
        freedom (NaN: no estimation / no fiducial)
    n_fiducials : (K, L, R) fiducials used in the dwell's bias update
    track_nees : (K, L, R, T) NEES of each target's track against the truth, in the track's own
        state (2 dof: (s, s_dot) on the road for a mover, (e, n) for a static mover; NaN: no
        track, or with gnn / mht a mover track on another road than its target's)
    track_nees_position : (K, L, R, T) the same for the position alone: 1 dof (s) for a mover,
        2 dof (e, n) for a static mover
    seconds : dict of timings
    tracker : None for the oracle; for gnn / mht the tracker's own results. The per-target
        arrays above then come from a track-to-truth assignment at each dwell.
    """

    modes: tuple
    track_en: np.ndarray
    track_ven: np.ndarray
    track_P_en: np.ndarray
    track_valid: np.ndarray
    manoeuvre_prob: np.ndarray
    bias_est: np.ndarray
    bias_sigma: np.ndarray
    bias_P: np.ndarray
    bias_nees: np.ndarray
    bias_nis: np.ndarray
    n_fiducials: np.ndarray
    track_nees: np.ndarray
    track_nees_position: np.ndarray
    seconds: dict
    tracker: TrackerResult | None = None

    @property
    def dropped_tracks(self) -> np.ndarray:
        """(L,) branches or tracks dropped for want of a slot (zeros for the oracle)."""
        if self.tracker is None:
            return np.zeros(len(self.modes), np.int64)
        return self.tracker.dropped
