"""The files ``gmti-bias run`` writes: the tables as CSV and the HTLE figure as PNG."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from core.evaluation import consistency, observability, plots, tables

if TYPE_CHECKING:
    from core.evaluation.results import Results

CSV_FILES = (
    ("summary.csv", tables.summary),
    ("htle.csv", tables.htle_frame),
    ("measurements.csv", tables.measurements_frame),
    ("tracks.csv", tables.tracks_frame),
    ("biases.csv", tables.biases_frame),
    ("bias_nees.csv", tables.nees_frame),
    ("track_nees.csv", consistency.track_nees_frame),
    ("track_quality.csv", tables.track_quality_frame),
    ("observability.csv", observability.observability_frame),
)
"""File name and the table it holds (every table with its defaults: run 0, lost_m 50 m)."""

PNG_FILE = "htle.png"


def write(res: Results, out_dir) -> list[Path]:
    """Write the CSV files and htle.png into out_dir (created); returns the paths.

    The figure is of target-3 (the paper's) where the scenario has one, else of the
    aggregate of the reported targets."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, table in CSV_FILES:
        p = out / name
        table(res).to_csv(p, index=False)
        paths.append(p)
    p = out / PNG_FILE
    plots.plot_htle(res, p, "target-3" if "target-3" in res.world.target_names else res.reported_targets[1])
    paths.append(p)
    return paths
