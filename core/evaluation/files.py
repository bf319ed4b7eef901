"""The files ``gmti-bias run`` writes: the tables as CSV and the HTLE figure as PNG."""
from __future__ import annotations

import csv
import io
import operator
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from msgspec.json import encode as _json_encode  # the shortest round-trip float text, at C speed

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



_POSITIONAL_MIN, _POSITIONAL_MAX = 1e-4, 1e16
"""``repr`` writes a float in positional notation (no exponent) where 1e-4 <= |v| < 1e16 or v = 0,
and so does msgspec's JSON encoder, with the same digits (both the shortest that round-trip,
the closest of those to v; tests/evaluation/test_files.py compares them): there the
JSON text is ``repr``'s. Outside (exponents: repr '1e-05', JSON '1e-5'; inf, NaN) ``repr`` writes."""


def _json_list(values: list) -> list[str]:
    """The JSON texts of a list of numbers (finite floats or integers), one per value."""
    if not values:
        return []
    return _json_encode(values)[1:-1].decode("ascii").split(",")


def _float_text(v: np.ndarray) -> list[str]:
    """The CSV text of a float64 column as pandas writes it: the shortest round-trip repr, ''
    for NaN. The values in repr's positional range (``_POSITIONAL_MIN`` ...) are formatted in one
    JSON encoding, which gives repr's text ten times as fast; the others by repr."""
    v = np.ascontiguousarray(v, dtype=np.float64).reshape(-1)
    size = np.abs(v)
    positional = ((size >= _POSITIONAL_MIN) & (size < _POSITIONAL_MAX)) | (v == 0)
    if positional.all():
        return _json_list(v.tolist())
    text = np.empty(v.size, dtype=object)
    text[positional] = _json_list(v[positional].tolist())
    rest = np.flatnonzero(~positional)
    text[rest] = ["" if x != x else repr(x) for x in v[rest].tolist()]  # x != x: NaN
    return text.tolist()


def _array_text(a: np.ndarray) -> list[str] | None:
    """``_column_text`` of a 1-D NumPy column: float64, integers, booleans, and strings (str or
    object holding only str); None for another kind."""
    kind = a.dtype.kind
    if kind == "f" and a.dtype.itemsize == 8:
        return _float_text(a)
    if kind in "iu":
        return _json_list(a.tolist())
    if kind == "b":
        return list(map(str, a.tolist()))
    if kind in "UO":
        cells = a.tolist()
        return cells if set(map(type, cells)) <= {str} else None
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


def _csv_cell(word: str) -> str:
    """A cell as the csv module writes it in a row of several (pandas' dialect)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([word])
    return buf.getvalue()[:-1]


def _quoted(cells: list[str]) -> list[str]:
    """A text column with the cells the csv module quotes quoted as it quotes them (each distinct
    one formatted once: the text columns repeat a few words)."""
    quoted = {w: _csv_cell(w) for w in set(cells) if not _QUOTED.isdisjoint(w)}
    return list(map(quoted.get, cells, cells)) if quoted else cells


def write_csv(frame, path) -> None:
    """``frame.to_csv(path, index=False)``, the same bytes, in about a sixth of the time: the
    columns are formatted as whole lists (``_column_text``), the cells to quote quoted as the
    csv module does (``_quoted``), and the rows joined; a frame of one column (whose empty cells
    the csv module quotes) is written by the csv module with pandas' dialect; a frame with a
    column of another kind (dates, categories, nullable types, mixed objects) goes to pandas.
    frame: a pandas frame, or a mapping of column names to 1-D NumPy arrays of one length
    (written as ``DataFrame(frame)`` would be, without importing pandas where every column is
    of a kind ``_array_text`` formats)."""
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
    with open(path, "w", newline="", encoding="utf-8") as f:
        if len(header) == 1:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(header)
            w.writerows(zip(*cells, strict=True))
            return
        numeric = [isinstance(t, np.dtype) and t.kind in "fiub" for t in dtypes]  # cells never quoted
        cells = [col if num else _quoted(col) for col, num in zip(cells, numeric, strict=True)]
        f.write(",".join(_quoted(header)) + "\n")
        n = len(cells[0]) if cells else 0
        for i in range(0, n, _ROWS_PER_WRITE):  # one string per block: bounded memory
            block = zip(*(col[i:i + _ROWS_PER_WRITE] for col in cells), strict=True)
            f.write("\n".join(map(",".join, block)) + "\n")


_ROWS_PER_WRITE = 4096
"""Rows ``write_csv`` joins into one string and writes at once."""
