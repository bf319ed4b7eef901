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
