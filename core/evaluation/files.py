"""The files ``gmti-bias run`` writes: the tables as CSV and the HTLE figure as PNG."""
from __future__ import annotations

import csv
import operator
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.evaluation import consistency, observability, plots, tables

if TYPE_CHECKING:
    from core.evaluation.result_data import ResultData

CSV_FILES = (
    ("summary.csv", operator.methodcaller("summary_columns")),  # ``Results.summary_columns``: no pandas
    ("htle.csv", tables.htle_columns),
    ("measurements.csv", tables.measurements_columns),
    ("tracks.csv", tables.tracks_columns),
    ("biases.csv", tables.biases_columns),
    ("bias_nees.csv", tables.nees_columns),
    ("track_nees.csv", consistency.track_nees_columns),
    ("track_quality.csv", tables.track_quality_columns),
    ("observability.csv", observability.observability_columns),
)
"""File name and the table it holds (every table with its defaults: run 0, lost_m 50 m), as NumPy
columns (``core.evaluation.columns``): the same columns as the result's frames
(``Results.measurements_frame`` ...), written without importing pandas."""

PNG_FILE = "htle.png"


OUTPUTS = tuple(name.removesuffix(".csv") for name, _ in CSV_FILES) + ("png",)
"""The names ``write`` takes in ``outputs``: each CSV file without its suffix, and ``png``."""
CSV_OUTPUTS = tuple(o for o in OUTPUTS if o != "png")
"""What ``gmti-bias run`` writes by default: every CSV file and no figure (``htle.png`` only when
asked, ``--plot`` or ``--outputs ...,png``: drawing it imports matplotlib, 0.5-0.7 s of a one-run
command; ``gmti-bias report`` is the command for figures)."""


def check_outputs(outputs) -> tuple[str, ...]:
    """The outputs asked for (all of them for None); ValueError naming an unknown one."""
    if outputs is None:
        return OUTPUTS
    outputs = tuple(dict.fromkeys(str(o).strip() for o in outputs))
    bad = [o for o in outputs if o not in OUTPUTS]
    if bad or not outputs:
        raise ValueError(f"outputs {','.join(bad) or '(none)'!s}: unknown; allowed: {', '.join(OUTPUTS)}")
    return outputs


def write(res: ResultData, out_dir, outputs=None) -> list[Path]:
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
        write_csv(table(res), p)
        paths.append(p)
    if "png" in want:
        p = out / PNG_FILE
        plots.plot_htle(res, p, "target-3" if "target-3" in res.world.target_names else res.reported_targets[1])
        paths.append(p)
    return paths


def _float_text(v: np.ndarray) -> list[str]:
    """The CSV text of a float64 column as pandas writes it: the shortest round-trip repr, ''
    for NaN. Each distinct value (by its bits, so -0.0 stays '-0.0') is formatted once: the
    tables repeat times, truths and bands across modes, and formatting is the writer's cost."""
    bits = np.ascontiguousarray(v).view(np.int64)
    uniq, inverse = np.unique(bits, return_inverse=True)
    if uniq.size > 0.8 * v.size:  # mostly distinct: the sort would cost more than it saves
        text = list(map(repr, v.tolist()))
    else:
        words = np.array(list(map(repr, uniq.view(np.float64).tolist())), dtype=object)
        text = words[inverse.reshape(-1)].tolist()
    for i in np.flatnonzero(np.isnan(v)).tolist():
        text[i] = ""
    return text


def _array_text(a: np.ndarray) -> list[str] | None:
    """``_column_text`` of a 1-D NumPy column: float64, integers, booleans, and strings (str or
    object holding only str); None for another kind."""
    kind = a.dtype.kind
    if kind == "f" and a.dtype.itemsize == 8:
        return _float_text(a)
    if kind in "iub":
        return list(map(str, a.tolist()))
    if kind in "UO":
        cells = a.tolist()
        return cells if all(type(c) is str for c in cells) else None
    return None


def _column_text(col) -> list[str] | None:
    """A column's cells as ``DataFrame.to_csv`` writes them (floats in shortest repr and NaN as
    '', integers and booleans as ``str`` gives them, strings as they are, missing ones ''); None
    for a column of another kind."""
    if isinstance(col.dtype, np.dtype) and col.dtype.kind in "fiub":
        return _array_text(col.to_numpy())
    if col.dtype == object or str(col.dtype) == "str":
        cells = col.to_numpy(dtype=object, na_value="").tolist()
        return cells if all(type(c) is str for c in cells) else None
    return None


_QUOTED = frozenset(',"\r\n')
"""Characters that make the csv module quote a cell (pandas' dialect: minimal quoting)."""


def write_csv(frame, path) -> None:
    """``frame.to_csv(path, index=False)``, the same bytes, in about a third of the time: the
    columns are formatted as whole lists (``_column_text``) and joined; where a cell needs
    quoting (or the frame has one column, whose empty cells the csv module quotes) the
    standard csv module writes them with pandas' dialect; a frame with a column of another
    kind (dates, categories, nullable types, mixed objects) goes to pandas. frame: a pandas
    frame, or a mapping of column names to 1-D NumPy arrays of one length (written as
    ``DataFrame(frame)`` would be, without importing pandas where every column is of a kind
    ``_array_text`` formats)."""
    if isinstance(frame, Mapping):
        header = list(frame)
        arrays = [np.asarray(frame[h]) for h in header]
        dtypes = [a.dtype for a in arrays]
        cells = [_array_text(a) for a in arrays]
    else:
        header = list(frame.columns)
        dtypes = list(frame.dtypes)
        cells = [_column_text(frame.iloc[:, i]) for i in range(frame.shape[1])]
    if any(c is None for c in cells) or not all(type(h) is str for h in header):
        if isinstance(frame, Mapping):
            import pandas as pd

            frame = pd.DataFrame(frame)
        frame.to_csv(path, index=False)
        return
    numeric = [isinstance(t, np.dtype) and t.kind in "fiub" for t in dtypes]  # cells never quoted
    words = set(header).union(*(col for col, num in zip(cells, numeric, strict=True) if not num))
    plain = len(header) > 1 and all(_QUOTED.isdisjoint(w) for w in words)
    with open(path, "w", newline="", encoding="utf-8") as f:
        if plain:
            f.write(",".join(header) + "\n")
            f.writelines(",".join(row) + "\n" for row in zip(*cells, strict=True))
        else:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(header)
            w.writerows(zip(*cells, strict=True))
