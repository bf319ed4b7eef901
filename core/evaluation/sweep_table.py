"""A sweep's table (``sweep.parquet``, written by core.commands.sweep) read back, bounded and checked.

Part of the library, apart from core.commands.sweep, which runs sweeps through the facade:
``core.api`` re-exports ``read_sweep_table`` for the dashboard (this module imports no other
module of core but core.errors).

The table has one row per point, mode and target: first a column per axis (named by its key
path, e.g. ``bias.range_sigma_m``, or ``scenario``), then ``mode``, ``target``, ``rms_htle_m``
and the other ``summary.csv`` columns, ``runs`` among them. ``axis_columns`` are the columns
before ``mode``.
"""
from __future__ import annotations

import io
import os
from typing import TYPE_CHECKING

from core.errors import cut

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["MAX_TABLE_BYTES", "MAX_TABLE_ROWS", "REQUIRED_COLUMNS", "axis_columns", "read_sweep_table"]

MAX_TABLE_BYTES = 16 * 2**20
"""Largest sweep table read (bytes of the parquet file)."""
MAX_TABLE_ROWS = 1_000_000
"""Most rows of a sweep table read."""
MAX_TABLE_COLUMNS = 200
MAX_UNCOMPRESSED_BYTES = 256 * 2**20
"""Most bytes the table's columns may take once decompressed (the file's own metadata says)."""
REQUIRED_COLUMNS = ("mode", "target", "rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m", "runs")
NUMERIC_COLUMNS = ("rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m", "runs")


def axis_columns(columns) -> list[str]:
    """The axis columns of a sweep table: those before ``mode``."""
    columns = list(columns)
    return columns[:columns.index("mode")] if "mode" in columns else []


def read_sweep_table(source: str | os.PathLike | bytes, name: str | None = None) -> pd.DataFrame:
    """A sweep table from a parquet file's path or bytes: at most MAX_TABLE_BYTES, its
    metadata checked (rows, columns, decompressed size) before its data is read, then its
    columns (REQUIRED_COLUMNS, at least one axis column before ``mode``, numbers where numbers
    belong). Any refusal is one ValueError line starting with ``name`` (the file's name)."""

    import pyarrow as pa
    import pyarrow.parquet as pq

    if isinstance(source, (bytes, bytearray, memoryview)):
        name = name or "<upload>"
        data = bytes(source)
    else:
        name = name or os.fspath(source)
        data = _read_bytes(source, name)
    if len(data) > MAX_TABLE_BYTES:
        raise ValueError(f"{name}: {len(data)} bytes: a sweep table may have at most {MAX_TABLE_BYTES} bytes "
                         f"({MAX_TABLE_BYTES // 2**20} MiB)")
    unreadable = (pa.ArrowException, ValueError, OSError, TypeError, KeyError, IndexError)  # ArrowInvalid: a ValueError
    try:
        pf = pq.ParquetFile(io.BytesIO(data))
        meta = pf.metadata
        unpacked = sum(meta.row_group(i).total_byte_size for i in range(meta.num_row_groups))
    except unreadable as exc:
        raise ValueError(f"{name}: not a readable parquet file ({cut(str(exc))})") from None
    if meta.num_rows > MAX_TABLE_ROWS or meta.num_columns > MAX_TABLE_COLUMNS or unpacked > MAX_UNCOMPRESSED_BYTES:
        raise ValueError(f"{name}: {meta.num_rows} rows, {meta.num_columns} columns, {unpacked} bytes unpacked: "
                         f"a sweep table may have at most {MAX_TABLE_ROWS} rows, {MAX_TABLE_COLUMNS} columns "
                         f"and {MAX_UNCOMPRESSED_BYTES // 2**20} MiB")
    try:
        table = pf.read().to_pandas()
    except unreadable as exc:
        raise ValueError(f"{name}: not a readable parquet file ({cut(str(exc))})") from None
    return _checked(table, name)


def _read_bytes(path, name: str) -> bytes:
    try:
        size = os.path.getsize(path)
        if size > MAX_TABLE_BYTES:
            raise ValueError(f"{name}: {size} bytes: a sweep table may have at most {MAX_TABLE_BYTES} bytes "
                             f"({MAX_TABLE_BYTES // 2**20} MiB)")
        with open(path, "rb") as fh:
            return fh.read(MAX_TABLE_BYTES + 1)
    except FileNotFoundError:
        raise ValueError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{name}: is a directory, not a sweep table") from None
    except OSError as exc:
        raise ValueError(f"{name}: cannot read ({exc.strerror or exc})") from None


def _checked(table: pd.DataFrame, name: str) -> pd.DataFrame:
    import pandas as pd

    columns = [str(c) for c in table.columns]
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"{name}: not a sweep table: missing column(s) {', '.join(missing)} "
                         f"(a sweep table has {', '.join(REQUIRED_COLUMNS)})")
    if len(set(columns)) < len(columns):
        raise ValueError(f"{name}: not a sweep table: a column name appears twice")
    if not axis_columns(columns):
        raise ValueError(f"{name}: not a sweep table: no axis column before 'mode'")
    for c in NUMERIC_COLUMNS:
        if not pd.api.types.is_numeric_dtype(table[c]) or pd.api.types.is_bool_dtype(table[c]):
            raise ValueError(f"{name}: not a sweep table: column {c} is not numeric")
    for c in ("mode", "target"):
        if not all(isinstance(v, str) for v in table[c]):
            raise ValueError(f"{name}: not a sweep table: column {c} is not text")
    table.columns = columns
    return table.reset_index(drop=True)
