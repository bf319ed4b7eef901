"""The files ``gmti-bias run`` writes: the fast CSV writer gives pandas' bytes, and writing the
tables imports neither scipy.stats nor matplotlib."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from checks import run_fresh
from core import api
from core.evaluation import files, tables
from core.evaluation.metrics import chi2_ppf

ROOT = Path(__file__).resolve().parents[2]


def test_chi2_ppf_is_scipy_stats_to_the_bit():
    """The expected values are scipy.stats.chi2.ppf's own, edges included (q = 0, 1, outside
    [0, 1], NaN; dof <= 0, fractional, large)."""
    from scipy.stats import chi2

    rng = np.random.default_rng(0)
    q = np.concatenate([[0.0, 1.0, 0.025, 0.975, 0.5, 1e-300, 1 - 1e-16, -0.1, 1.1, np.nan], rng.random(300)])
    dof = np.concatenate([[0, -1, 1, 2, 5, 100, 10000, 2 * 10**6], rng.integers(1, 100000, 40)])
    assert np.array_equal(chi2_ppf(q[:, None], dof[None]), chi2.ppf(q[:, None], dof[None]), equal_nan=True)
    assert np.array_equal(chi2_ppf(q[:, None], dof[None] + 0.5), chi2.ppf(q[:, None], dof[None] + 0.5),
                          equal_nan=True)
    assert chi2_ppf(0.975, 100) == chi2.ppf(0.975, 100) and np.ndim(chi2_ppf(0.975, 100)) == 0
    # the memo's path (at most metrics._PPF_MEMO_SIZE distinct pairs), twice: the looked-up values too
    from core.evaluation.metrics import _PPF_MEMO_SIZE

    for _ in range(2):
        for i in range(0, q.size, 7):
            qs, ds = q[i:i + 7, None], dof[None, i % 40:i % 40 + 8]
            assert qs.size * ds.size <= _PPF_MEMO_SIZE
            assert np.array_equal(chi2_ppf(qs, ds), chi2.ppf(qs, ds), equal_nan=True), i
            assert np.array_equal(chi2_ppf(qs, ds + 0.5), chi2.ppf(qs, ds + 0.5), equal_nan=True), i
        assert np.array_equal(chi2_ppf(q[:10], 3), chi2.ppf(q[:10], 3), equal_nan=True)
        assert chi2_ppf(np.nan, 2) != chi2_ppf(np.nan, 2)


FRAMES = {
    "empty": pd.DataFrame(columns=["a", "b"]),
    "no_columns": pd.DataFrame(),
    "one_column_empty_cells": pd.DataFrame({"a": ["", "x", ""]}),
    "one_float_column": pd.DataFrame({"a": [np.nan, 1.0, -0.0]}),
    "cells_to_quote": pd.DataFrame({"a": ['he said "hi"', "a,b", "line\nbreak", "cr\rx", " sp "],
                                    "b": [1.5, np.nan, 2, 3, 4]}),
    "float_edges": pd.DataFrame({"x": [-0.0, 0.0, np.inf, -np.inf, np.nan, 1e-300, 5e-324, 1.7976931348623157e308,
                                       1e16, 1e-5, 0.1, 123456789012345678.0, 1 / 3] * 3, "i": np.arange(39)}),
    "repeated_floats": pd.DataFrame({"t": np.repeat(np.random.default_rng(1).random(50), 20),
                                     "v": np.random.default_rng(2).random(1000)}),
    "bools_and_unicode": pd.DataFrame({"b": [True, False], "c": ["é", "ü"]}),
    "missing_strings": pd.DataFrame({"s": pd.array(["a", None, "c"], dtype="str"), "o": ["x", None, np.nan]}),
    "mixed_objects": pd.DataFrame({"o": np.array([1, "a", None], dtype=object), "t": [1, 2, 3]}),
    "float32_and_nullable": pd.DataFrame({"f": np.array([0.1, 0.2], dtype=np.float32),
                                          "i": pd.array([1, None], dtype="Int64")}),
    "uint8": pd.DataFrame({"u": np.array([1, 255], dtype=np.uint8), "t": [1.0, 2.0]}),
    "integer_column_names": pd.DataFrame({0: [1.0], 1: [2.0]}),
    "header_to_quote": pd.DataFrame({"a,b": [1.0], "c": [2.0]}),
}


@pytest.mark.parametrize("name", list(FRAMES))
def test_write_csv_gives_the_bytes_of_to_csv(name, tmp_path):
    frame = FRAMES[name]
    frame.to_csv(tmp_path / "pandas.csv", index=False)
    files.write_csv(frame, tmp_path / "fast.csv")
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()


def _float_values() -> np.ndarray:
    """Doubles for the float writer: random bit patterns over every exponent, others drawn
    into repr's positional range [1e-4, 1e16), its edges and their neighbours, integers, short
    decimals, signed zeros, subnormals, inf and NaN."""
    rng = np.random.default_rng(7)
    anywhere = rng.integers(0, 2**64, 100_000, dtype=np.uint64).view(np.float64)
    mantissa = np.frexp(rng.standard_normal(100_000))[0]
    positional = np.ldexp(mantissa, rng.integers(-14, 54, mantissa.size))
    tens = 10.0 ** np.arange(-6, 18)
    edges = np.concatenate([tens, np.nextafter(tens, 0), np.nextafter(tens, np.inf), -tens])
    decimals = np.concatenate([np.round(rng.standard_normal(2000) * 1e3, k) for k in range(15)])
    special = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
               2.0**53, 2.0**53 + 2, 0.1, 1 / 3, 123.0, -1.0]
    return np.concatenate([anywhere, positional, edges, decimals, np.arange(-5000.0, 5000.0), special])


def test_float_text_is_repr_with_nan_empty():
    """The float cells are Python's ``repr`` of each value ('' for NaN), the oracle pandas'
    writer uses too: on ~240 000 values (``_float_values``; ten million random bit patterns and
    positional-range values were compared once by hand, none differed)."""
    v = _float_values()
    expected = ["" if x != x else repr(x) for x in v.tolist()]
    assert files._float_text(v) == expected
    small = v[np.isfinite(v) & (np.abs(v) < 1e3) & ((np.abs(v) >= 1e-4) | (v == 0))]  # all positional: one encoding
    assert files._float_text(small) == list(map(repr, small.tolist()))


def test_integer_text_is_str():
    """Integer cells are ``str`` of each value (pandas' text)."""
    rng = np.random.default_rng(3)
    cols = [rng.integers(-2**63, 2**63 - 1, 1000, dtype=np.int64), np.array([0, 2**64 - 1, 7], dtype=np.uint64),
            np.array([-128, 0, 127], dtype=np.int8), np.array([], dtype=np.int64)]
    for a in cols:
        assert files._array_text(a) == list(map(str, a.tolist())), a.dtype


@pytest.fixture(scope="module")
def res():
    return api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("bias_comp", "surveyed"), runs=2, seed=5)


def test_the_run_tables_are_written_as_pandas_writes_them(res, tmp_path):
    """Each table (NumPy columns) is written with the bytes of ``DataFrame(table).to_csv``; the
    columns make the frames ``Results`` gives."""
    for name, table in files.CSV_FILES:
        frame = table(res)
        pd.DataFrame(frame).to_csv(tmp_path / f"pandas_{name}", index=False)
        files.write_csv(frame, tmp_path / name)
        assert (tmp_path / name).read_bytes() == (tmp_path / f"pandas_{name}").read_bytes(), name
    pd.testing.assert_frame_equal(pd.DataFrame(res.summary_columns()), res.summary())
    pd.testing.assert_frame_equal(pd.DataFrame(tables.htle_columns(res)), res.htle_frame())
    assert res.summary()["mode"].dtype == "str" and res.summary()["runs"].dtype == np.int64


COLUMNS = {
    "mixed": {"mode": np.array(["a", "bbbbbbb", "c"], dtype=object), "v": np.array([1.234, np.nan, -0.0]),
              "n": np.array([3, 12, -4]), "b": np.array([True, False, True]), "allnan": np.full(3, np.nan),
              "long_header_name": np.array([0.005, 1e6, -2.5])},
    "unicode_and_quotes": {"s": np.array(["é,x", 'he said "hi"', "plain"]), "t": np.array([1.0, 2.0, 3.0])},
    "one_column": {"a": np.array(["", "x", ""], dtype=object)},
    "float32_goes_to_pandas": {"f": np.array([0.1, 0.2], dtype=np.float32), "i": np.array([1, 2])},
}


@pytest.mark.parametrize("name", list(COLUMNS))
def test_columns_are_written_as_pandas_writes_them(name, tmp_path):
    """A mapping of NumPy columns gives the CSV bytes of ``DataFrame(columns).to_csv`` (without
    pandas where every column is float64, an integer, a boolean or text)."""
    cols = COLUMNS[name]
    pd.DataFrame(cols).to_csv(tmp_path / "pandas.csv", index=False)
    files.write_csv(cols, tmp_path / "fast.csv")
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()


def test_the_printed_table_reads_back_as_its_columns():
    """``tables.format_columns`` (the summary ``gmti-bias run`` prints): one header line with
    the names, one line per row, columns aligned (every line as long, each column's cells
    ending at the same place as its name), floats to two decimals, NaN as 'NaN'."""
    cols = COLUMNS["mixed"]
    lines = tables.format_columns(cols).split("\n")
    assert len(lines) == 4 and len({len(line) for line in lines}) == 1
    assert lines[0].split() == list(cols)
    ends = [lines[0].index(name) + len(name) for name in cols]
    for r, line in enumerate(lines[1:]):
        cells = line.split()
        assert [line[:e].rstrip()[-len(c):] == c for e, c in zip(ends, cells, strict=True)] == [True] * len(cols)
        for (name, a), c in zip(cols.items(), cells, strict=True):
            v = a[r]
            if a.dtype.kind == "f":
                assert c == ("NaN" if np.isnan(v) else f"{v:.2f}"), (name, c)
            else:
                assert c == str(v), (name, c)


def test_the_tables_need_neither_scipy_stats_nor_matplotlib(tmp_path):
    """The chi-square bands come from scipy.special, the figure alone imports matplotlib (and
    not pyplot): ``--outputs summary,htle`` pays for neither."""
    code = ("import sys\nfrom core import api\nfrom core.evaluation.files import OUTPUTS\n"
            "res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), api.PAPER_MODES, runs=1, seed=1)\n"
            f"res.write({str(tmp_path / 'a')!r}, [o for o in OUTPUTS if o != 'png'])\n"
            "assert 'scipy.stats' not in sys.modules and 'matplotlib' not in sys.modules, 'imported'\n"
            f"res.write({str(tmp_path / 'b')!r}, ['png'])\n"
            "assert 'matplotlib.pyplot' not in sys.modules and 'scipy.stats' not in sys.modules, 'pyplot'\n")
    run_fresh(code, timeout=300)


def test_the_command_line_writes_its_tables_without_pandas(tmp_path):
    """``gmti-bias run`` without the figure: every CSV file and the printed summary come from
    NumPy columns (``core.evaluation.columns``); pandas (about 0.3 s of import) is left out, and
    with ``--outputs summary,htle`` the other tables are not made. The files are those pandas
    writes (the tests above)."""
    csvs = ",".join(o for o in files.OUTPUTS if o != "png")
    code = ("import sys\nfrom core.commands import cli\n"
            f"for out, outputs in (({str(tmp_path / 'a')!r}, 'summary,htle'), ({str(tmp_path / 'b')!r}, {csvs!r})):\n"
            "    status = cli.main(['run', '--runs', '1', '--out', out, '--outputs', outputs])\n"
            "    assert status == 0, status\n"
            "    assert 'pandas' not in sys.modules and 'matplotlib' not in sys.modules, 'imported'\n")
    r = run_fresh(code, timeout=300)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["htle.csv", "summary.csv"]
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == sorted(name for name, _ in files.CSV_FILES)
    assert "all_movers" in r.stdout and "rms_htle_m" in r.stdout


def test_an_oracle_run_loads_neither_the_tracker_nor_the_report(tmp_path):
    """``core.api`` imports the measurement tracker, the coupled and consider estimators and the
    HTML report where they are used (about 0.2 s of a one-run command): a truth-label run with
    its files loads none of them, and each loads when asked for (the report by
    ``api.report_html``, the tracker by ``association="mht"``, the coupled filter by its mode)."""
    code = ("import sys\nfrom core import api\n"
            "apart = ('core.tracking.tracker', 'core.tracking.coupled_tracker', 'core.tracking.coupled', "
            "'core.tracking.consider', 'core.evaluation.report')\n"
            "scn = api.load_scenario(api.DEFAULT_SCENARIO)\n"
            "res = api.run(scn, api.PAPER_MODES, runs=1, seed=1)\n"
            f"res.write({str(tmp_path / 'a')!r}, ['summary', 'htle'])\n"
            "loaded = [m for m in apart if m in sys.modules]; assert not loaded, loaded\n"
            "assert api.report_html(res).startswith('<!DOCTYPE html>') and 'core.evaluation.report' in sys.modules\n"
            "api.run(scn, ('surveyed',), runs=1, seed=1, covariance_runs=1)\n"
            "assert 'core.tracking.tracker' not in sys.modules\n"
            "api.run(api.with_overrides(scn, **{'tracker.association': 'mht'}), ('surveyed',), runs=1, seed=1)\n"
            "assert 'core.tracking.tracker' in sys.modules\n"
            "api.run(scn, ('surveyed@coupled',), runs=1, seed=1)\n"
            "assert 'core.tracking.coupled' in sys.modules\n")
    run_fresh(code, timeout=300)
