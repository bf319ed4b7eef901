"""What the dashboard computes and shows: a Request (the controls at one moment) and a View
(a finished result and the arrays of run 0 that playback and the map read); a Recording (an
uploaded STANAG 4607 file, decoded in the worker)."""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from core import api


class Recording:
    """An uploaded STANAG 4607 file: its (one-line) name and bytes, decoded once, in the worker
    (``decoded``), never on viser's callback pool. Compared by identity: one upload, one Recording."""

    def __init__(self, name: str, content: bytes):
        self.name = name
        self._content: bytes | None = bytes(content)
        self._decoded = None
        self._lock = threading.Lock()
        self.notice = None
        """(client id, transfer id) of the upload, whose notice a refusal replaces (None: unknown)."""

    def decoded(self):
        """The decoded file (``api.decode_dwells``; its refusal, a ValueError naming the file,
        is raised again on every call). The bytes are dropped once decoded."""
        with self._lock:
            if self._decoded is None:
                try:
                    self._decoded = api.decode_dwells(self._content, source=self.name)
                except Exception as exc:  # noqa: BLE001 - kept to raise again: the file stays refused
                    self._decoded = exc
                self._content = None
            if isinstance(self._decoded, BaseException):
                raise self._decoded
            return self._decoded


@dataclass(frozen=True)
class Request:
    """Everything one computation needs: the base scenario, GUI overrides and what to compute;
    with a recording, the estimation runs on it (``api.run_recorded``) instead of a simulation."""

    base: object
    overrides: tuple
    modes: tuple
    focus: str | None
    runs: int
    seed: int
    recording: Recording | None = None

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
    left_out: tuple = field(default=())
    """A recording's: why the modes asked for that ``api.run_recorded`` cannot run were left out."""

    @property
    def recorded(self) -> bool:
        """The result of a recording: no truth; ``false_en_m`` holds every report of a dwell."""
        return self.request.recording is not None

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


def make_view(req: Request, res: api.Results, computed_s: float, preview: bool = False, refining: int = 0,
              left_out: tuple = ()) -> View:
    """The View of a result of a request. A recording's: its reports (labelled and not) as the
    dwell's points, its platforms' paths and surveyed points as the map's geometry."""
    track_en, valid = res.track_positions(0)
    pos, turn = res.sensor_positions()
    if req.recording is None:
        false_en, false_valid = res.false_reports_en(0)
        geometry = api.scene_geometry(res.scenario)
    else:
        false_en, false_valid = res.reports_en(0)
        geometry = api.recorded_scene_geometry(res, api.with_overrides(req.base, **dict(req.overrides)))
    return View(
        request=req, results=res, times_s=res.times_s, track_en_m=track_en, track_valid=valid,
        sensor_pos_m=pos, sensor_in_turn=turn, truth_en_m=res.truth_en_m, false_en_m=false_en,
        false_valid=false_valid, geometry=geometry, computed_s=computed_s,
        recomputed=res.recomputed, preview=preview, refining=refining, left_out=tuple(left_out),
    )
