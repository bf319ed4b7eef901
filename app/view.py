"""What the dashboard computes and shows: a Request (the controls at one moment) and a View
(a finished result and the arrays of run 0 that playback and the map read)."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from core import api


@dataclass(frozen=True)
class Request:
    """Everything one computation needs: the base scenario, GUI overrides and what to compute."""

    base: object
    overrides: tuple
    modes: tuple
    focus: str | None
    runs: int
    seed: int

    @property
    def static_movers_used(self) -> int:
        return int(dict(self.overrides).get("fiducials.static_movers_used", 0))


@dataclass
class View:
    """A finished result and the arrays playback reads (all run 0, metres)."""

    request: Request
    results: api.Results
    times_s: np.ndarray
    track_en_m: np.ndarray
    track_valid: np.ndarray
    sensor_pos_m: np.ndarray
    sensor_in_turn: np.ndarray
    truth_en_m: np.ndarray
    false_en_m: np.ndarray
    false_valid: np.ndarray
    geometry: api.SceneGeometry
    computed_s: float
    recomputed: tuple = field(default=())
    preview: bool = False
    """A tracker's quick result on PREVIEW_RUNS runs, shown while the full request computes."""
    refining: int = 0
    """The runs the dashboard is computing in the background to refine this result (0: none)."""

    # the map's arrays, computed when the map first needs them (after the plots are sent)
    @cached_property
    def track_cov_m2(self) -> np.ndarray:
        return self.results.track_covariances(0)

    @cached_property
    def footprint_mode(self) -> str:
        """The mode the map draws bias footprints (and, in a crowd, tracks) of: the estimator's
        mode, else the first."""
        names = self.results.mode_names
        return self.request.focus if self.request.focus in names else names[0]

    @cached_property
    def mover_index(self) -> np.ndarray:
        """Indices of the moving targets."""
        return np.flatnonzero(~self.results.is_static)

    def footprint_at(self, k: int) -> np.ndarray:
        """(S, T + 1, 2, 2) bias footprints of footprint_mode after dwell k (computed per frame)."""
        return self.results.bias_footprint_cov(0, [self.footprint_mode], [k])[0, 0]

    def offsets_at(self, k: int):
        """(true (S, 2), estimated (L, S, 2)) bias offsets at the region centre after dwell k."""
        true, est = self.results.bias_ground_offsets(0, [k])
        return true[0], est[0]


def make_view(req: Request, res: api.Results, computed_s: float, preview: bool = False, refining: int = 0) -> View:
    """The View of a result of a request."""
    track_en, valid = res.track_positions(0)
    pos, turn = res.sensor_positions()
    false_en, false_valid = res.false_reports_en(0)
    return View(
        request=req, results=res, times_s=res.times_s, track_en_m=track_en, track_valid=valid,
        sensor_pos_m=pos, sensor_in_turn=turn, truth_en_m=res.truth_en_m, false_en_m=false_en,
        false_valid=false_valid, geometry=api.scene_geometry(res.scenario), computed_s=computed_s,
        recomputed=res.recomputed, preview=preview, refining=refining,
    )
