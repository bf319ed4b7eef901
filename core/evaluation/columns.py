"""Tables as plain NumPy columns (a mapping of column name to a 1-D array, all of one length),
with the dtypes pandas would give them, so that ``gmti-bias run`` can write its CSV files
without importing pandas (``files.write_csv``) and a frame is ``pandas.DataFrame(columns)``."""
from __future__ import annotations

import numpy as np


def columns_of_rows(rows: list[dict], names=()) -> dict[str, np.ndarray]:
    """The columns of rows of one set of keys, with the dtype pandas gives them
    (``DataFrame(rows)``): strings as str (object), integers as int64, booleans as bool, floats
    (and integers mixed with NaN) as float64. With no rows, ``names`` as empty object columns."""
    if not rows:
        return {name: np.empty(0, dtype=object) for name in names}
    out = {}
    for key in rows[0]:
        values = [row[key] for row in rows]
        if all(isinstance(v, str) for v in values):
            out[key] = np.array(values, dtype=object)
        elif all(isinstance(v, (bool, np.bool_)) for v in values):
            out[key] = np.array(values, dtype=bool)
        elif all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in values):
            out[key] = np.array(values, dtype=np.int64)
        else:
            out[key] = np.array(values, dtype=np.float64)
    return out


def _block_rows(block: dict) -> int:
    """The number of rows of a block: the length of its first array (a block of scalars only
    is refused: its length is not said)."""
    for value in block.values():
        if np.ndim(value):
            return len(value)
    raise ValueError(f"a block of columns {', '.join(block)} has no array to give its length")


def _block_column(value, n: int) -> np.ndarray:
    """One block's column: an array as it is (strings as object), a scalar repeated n times
    with the dtype pandas gives it (str: object, bool, int: int64, else float64)."""
    if np.ndim(value):
        a = np.asarray(value)
        return a.astype(object) if a.dtype.kind == "U" else a
    if isinstance(value, str):
        return np.full(n, value, dtype=object)
    if isinstance(value, (bool, np.bool_)):
        return np.full(n, bool(value))
    if isinstance(value, (int, np.integer)):
        return np.full(n, value, dtype=np.int64)
    return np.full(n, value, dtype=np.float64)


def stack_blocks(blocks: list[dict], names) -> dict[str, np.ndarray]:
    """The columns ``names`` of blocks of rows one after another, as
    ``pandas.concat([DataFrame(b) for b in blocks], ignore_index=True)`` gives them: each block
    maps every name to a 1-D array (all of one length) or to a scalar repeated over the block's
    rows. With no blocks, empty object columns (``DataFrame(columns=names)``)."""
    names = list(names)
    if not blocks:
        return {name: np.empty(0, dtype=object) for name in names}
    sizes = [_block_rows(b) for b in blocks]
    return {name: np.concatenate([_block_column(b[name], n) for b, n in zip(blocks, sizes, strict=True)])
            for name in names}


def take_rows(columns: dict[str, np.ndarray], order: np.ndarray) -> dict[str, np.ndarray]:
    """Every column's rows in the given order (an index array)."""
    return {name: a[order] for name, a in columns.items()}


def frame(columns: dict[str, np.ndarray]):
    """The columns as a pandas frame (pandas imported here)."""
    import pandas as pd

    return pd.DataFrame(columns)
