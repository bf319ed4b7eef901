"""The summary as ``gmti-bias run`` prints it: the headline columns in an aligned table that fits
a terminal of 100 columns, instead of all of ``summary.csv``'s (``tables.summary_columns``: 20
columns, which the file keeps). Plain text, no pandas or rich: the command's start-up time is
measured (``bench.cli_seconds``)."""
from __future__ import annotations

import math

import numpy as np

MISSING = "–"
"""What a NaN cell shows (an en dash)."""
MAX_TARGET_CHARS = 20
"""Longest target name shown; longer ones are cut, ending in '…' (summary.csv has them whole)."""

LEGEND = (
    "rms_htle_m: RMS horizontal track location error over the window (m), its 95 % interval over the",
    "runs; pcrlb_m: its bound (posterior CRLB, m); track / bias NEES: share of the dwells in the 95 %",
    "band; tracked: share of the dwells with a track. Every column is in summary.csv.",
)
"""The lines under the table saying what its columns are."""


def _number(v: float) -> str:
    return MISSING if not math.isfinite(v) else f"{v:.2f}"


def _share(v: float) -> str:
    return MISSING if not math.isfinite(v) else f"{v:.0%}"


def _interval(lo: float, hi: float) -> str:
    return MISSING if not (math.isfinite(lo) and math.isfinite(hi)) else f"[{lo:.2f}, {hi:.2f}]"


def _name(text: str, most: int) -> str:
    return text if len(text) <= most else text[:most - 1] + "…"


def headline_rows(summary: dict[str, np.ndarray], max_target_chars: int = MAX_TARGET_CHARS
                  ) -> tuple[list[str], list[list[str]]]:
    """(header, rows of cells as text) of the summary's headline columns, one row per summary row:
    mode, target, rms_htle_m, its 95 % interval (rms_htle_lo_m .. rms_htle_hi_m), pcrlb_m,
    track_nees_in_band, bias_nees_in_band (as percentages) and tracked_share; NaN as '–'."""
    header = ["mode", "target", "rms_htle_m", "95 % interval", "pcrlb_m", "track NEES", "bias NEES", "tracked"]
    col = {k: np.asarray(v).tolist() for k, v in summary.items()}
    rows = []
    for i, mode in enumerate(col["mode"]):
        rows.append([str(mode), _name(str(col["target"][i]), max_target_chars), _number(col["rms_htle_m"][i]),
                     _interval(col["rms_htle_lo_m"][i], col["rms_htle_hi_m"][i]), _number(col["pcrlb_m"][i]),
                     _share(col["track_nees_in_band"][i]), _share(col["bias_nees_in_band"][i]),
                     _share(col["tracked_share"][i])])
    return header, rows


def headline_table(summary: dict[str, np.ndarray], max_target_chars: int = MAX_TARGET_CHARS) -> str:
    """``headline_rows`` as text: the names left-aligned, the figures right-aligned, each column
    as wide as its widest cell, two spaces between columns, then ``LEGEND``."""
    header, rows = headline_rows(summary, max_target_chars)
    widths = [max(len(c) for c in column) for column in zip(header, *rows, strict=True)]

    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if j < 2 else c.rjust(w)
                         for j, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()

    return "\n".join([line(header)] + [line(r) for r in rows] + list(LEGEND))
