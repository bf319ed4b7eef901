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


OUTPUTS = tuple(name.removesuffix(".csv") for name, _ in CSV_FILES) + ("png",)
"""The names ``write`` takes in ``outputs``: each CSV file without its suffix, and ``png``."""


def check_outputs(outputs) -> tuple[str, ...]:
    """The outputs asked for (all of them for None); ValueError naming an unknown one."""
    if outputs is None:
        return OUTPUTS
    outputs = tuple(dict.fromkeys(str(o).strip() for o in outputs))
    bad = [o for o in outputs if o not in OUTPUTS]
    if bad or not outputs:
        raise ValueError(f"outputs {','.join(bad) or '(none)'!s}: unknown; allowed: {', '.join(OUTPUTS)}")
    return outputs


def write(res: Results, out_dir, outputs=None) -> list[Path]:
    """Write the CSV files and htle.png into out_dir (created), or only the ``outputs`` named
    (``OUTPUTS``); returns the paths.

    The figure is of target-3 (the paper's) where the scenario has one, else of the
    aggregate of the reported targets."""
    want = check_outputs(outputs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, table in CSV_FILES:
        if name.removesuffix(".csv") not in want:
            continue
        p = out / name
        table(res).to_csv(p, index=False)
        paths.append(p)
    if "png" in want:
        p = out / PNG_FILE
        plots.plot_htle(res, p, "target-3" if "target-3" in res.world.target_names else res.reported_targets[1])
        paths.append(p)
    return paths
