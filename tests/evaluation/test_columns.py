"""Tables as NumPy columns (``core.evaluation.columns``): blocks stacked as ``pandas.concat``
stacks their frames, with pandas' dtypes, so that ``gmti-bias run`` writes its CSV files
without pandas. The expected values are pandas' own (``concat``, ``DataFrame``)."""
import numpy as np
import pandas as pd
import pytest

from core.evaluation import columns

BLOCKS = [
    {"t": np.arange(3.0), "mode": "a", "run": 0, "flag": True, "x": np.array([1, 2, 3]),
     "s": np.array(["p", "q", "r"])},
    {"t": np.arange(2.0), "mode": "bb", "run": 4, "flag": False, "x": np.array([0.5, np.nan]),
     "s": np.array(["é", ""], dtype=object)},
    {"t": np.empty(0), "mode": "c", "run": 1, "flag": True, "x": np.empty(0, dtype=np.int64),
     "s": np.empty(0, dtype="U1")},
]


def test_stacked_blocks_are_the_concatenated_frames():
    names = list(BLOCKS[0])
    expected = pd.concat([pd.DataFrame(b) for b in BLOCKS if b["t"].size], ignore_index=True)
    got = columns.stack_blocks(BLOCKS, names)
    assert list(got) == names
    pd.testing.assert_frame_equal(pd.DataFrame(got), expected)
    assert got["run"].dtype == np.int64 and got["mode"].dtype == object and got["x"].dtype == np.float64


def test_no_blocks_and_no_rows_give_the_empty_frame_of_the_names():
    pd.testing.assert_frame_equal(pd.DataFrame(columns.stack_blocks([], ["a", "b"])), pd.DataFrame(columns=["a", "b"]))
    pd.testing.assert_frame_equal(pd.DataFrame(columns.columns_of_rows([], ["a", "b"])),
                                  pd.DataFrame(columns=["a", "b"]))


def test_rows_become_the_columns_pandas_makes_of_them():
    rows = [{"m": "a", "n": 1, "v": 0.5, "b": True}, {"m": "b", "n": 2, "v": np.nan, "b": False},
            {"m": "c", "n": 3, "v": 2, "b": np.True_}]
    pd.testing.assert_frame_equal(pd.DataFrame(columns.columns_of_rows(rows)), pd.DataFrame(rows))


def test_a_block_of_scalars_only_is_refused_naming_its_columns():
    with pytest.raises(ValueError, match="a block of columns mode, run has no array"):
        columns.stack_blocks([{"mode": "a", "run": 0}], ["mode", "run"])


def test_rows_taken_in_an_order_are_sort_values_stable():
    cols = columns.stack_blocks(BLOCKS[:2], list(BLOCKS[0]))
    order = np.argsort(cols["x"], kind="stable")
    expected = pd.DataFrame(cols).sort_values("x", kind="stable", ignore_index=True)
    pd.testing.assert_frame_equal(pd.DataFrame(columns.take_rows(cols, order)), expected)
