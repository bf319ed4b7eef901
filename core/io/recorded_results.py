"""The result of estimating on a recorded mission: ``Results`` without truth.

A recorded mission (``core.io.mission``) has no truth: its world's truth arrays and its
``bias_true`` are NaN, so the HTLE, the NEES and GOSPA against truth come out NaN in the tables
and files ``Results`` writes, as they should. What differs is said, not computed: the bound
(``pcrlb``) is not computed (it needs the true paths and biases), and the notes are the
mission's (what was read, what was taken from the data, what is left empty and why) before
the ones of ``tables.notes`` that still hold.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from core.evaluation import tables
from core.evaluation.results import Results
from core.io.mission import RecordedMission

__all__ = ["RecordedResults"]


@dataclass
class RecordedResults(Results):
    """``Results`` of one recorded mission (runs = 1, seed = 0: nothing was drawn)."""

    mission: RecordedMission | None = None

    @cached_property
    def pcrlb(self):
        """None: the bound needs the true paths and biases, which recorded data do not have."""
        return None

    def mean_gospa(self, mode: str, metric: str = "gospa_m") -> float:
        """NaN: GOSPA measures tracks against the truth."""
        return float("nan")

    def notes(self) -> list[str]:
        """The mission's notes, then those of ``tables.notes`` that hold without truth (the
        dropped tracks; a target never tracked, with the oracle, where it has no labelled report)."""
        lines = list(self.mission.notes) if self.mission is not None else []
        oracle = self.est.tracker is None
        if not oracle:
            lines.append("the tracker's tracks are not assigned to scenario targets without truth: the per-target "
                         "columns (rms_htle_m, tracked_share, tracks.csv per target) are empty; the biases, their "
                         "sigmas, the NIS and the observability are the tracker's")
        for line in tables.notes(self):
            if line.startswith("pcrlb_m left empty") or (not oracle and "never tracked" in line):
                continue
            lines.append(line)
        return lines

    def reports_en(self, run: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Every report of each dwell where it lies on the ground (region frame, m): (K, T + F, 2)
        and (K, T + F) bool, the labelled reports in their target's column (T) first, then the
        unlabelled ones (F, ``false_reports_en``). A labelled report's point is its (r, theta)
        inverted without bias correction (``measurement.ground_from_measurement``, zero bias), as
        the platform located it; an unlabelled one's is the reported location itself."""
        from core.models.measurement import ground_from_measurement

        w, z = self.world, self.meas.z_biased[:, run]  # (K, T, 3)
        K, T = z.shape[:2]
        ok = self.meas.detected[:, run] & np.all(np.isfinite(z), axis=-1)
        en = np.full((K, T, 2), np.nan)
        k, j = np.nonzero(ok)
        if k.size:
            en[k, j] = ground_from_measurement(z[k, j], np.zeros((k.size, 5)), w.sensor_ecef[k],
                                               w.sensor_R_enu_ecef[k], w.frame, iterations=8)
        false_en, false_valid = self.false_reports_en(run)
        return np.concatenate([en, false_en], axis=1), np.concatenate([ok, false_valid], axis=1)

    def platform_paths(self) -> tuple[tuple[np.ndarray, ...], tuple[float, ...]]:
        """Each platform's path through its own dwells: per sensor (K_s, 2) region-frame east,
        north of its reported positions (m), in time order, and its median height (m)."""
        pos, _ = self.sensor_positions()
        w = self.world
        own = [w.dwell_sensor == s for s in range(w.n_sensors)]
        return (tuple(pos[o, s, :2] for s, o in enumerate(own)),
                tuple(float(np.median(pos[o, s, 2])) for s, o in enumerate(own)))
