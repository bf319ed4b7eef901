"""The site's measured fragments (core.evaluation.docs_tables): every number in the Figure 4 one
is the table's number (``tables.figure4_table`` of a 2-run result of the paper modes), in the
table's row order, under the command that measured it; the consistency one is the figures of
``consistency.nees_figures`` of a 2-run result and of 2 model-motion worlds."""
import math
import re

import numpy as np
import pandas as pd
import pytest

from core import api
from core.evaluation.docs_tables import consistency_markdown, figure4_markdown

COMMAND = "gmti-bias reproduce --runs 2 --seed 1 --no-coupled"


@pytest.fixture(scope="module")
def table():
    res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), api.PAPER_MODES, runs=2, seed=1)
    return pd.concat([api.figure4_table(res, t) for t in ("target-3", "all_movers")], ignore_index=True)


def _rows(markdown: str) -> list[list[str]]:
    """The Markdown table's rows (header first, the |---| line left out) as lists of cells."""
    lines = [line for line in markdown.splitlines() if line.startswith("|") and not line.startswith("|---")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines]


def _numbers(cell: str) -> list[float]:
    return [float(x) for x in re.findall(r"[-+]?\d+\.\d+", cell)]


def test_every_number_is_the_tables(table):
    text = figure4_markdown(table, COMMAND)
    assert f"`{COMMAND}`" in text.splitlines()[0]
    head, *body = _rows(text)
    assert head == ["mode", "paper", "target-3", "x no_bias", "all movers", "x no_bias", "band",
                    "in band, target-3", "in band, all movers"]
    assert [row[0] for row in body] == list(api.PAPER_MODES)
    for row in body:
        for k, target in enumerate(("target-3", "all_movers")):
            r = table[(table["mode"] == row[0]) & (table["target"] == target)].iloc[0]
            value, lo, hi = _numbers(row[2 + 2 * k])
            np.testing.assert_allclose([value, lo, hi], [r["ours_m"], r["ours_lo_m"], r["ours_hi_m"]], atol=0.005)
            ratio = _numbers(row[3 + 2 * k])
            expected = [r["ours_over_no_bias"], r["ours_over_no_bias_lo"], r["ours_over_no_bias_hi"]]
            if row[0] == "no_bias":  # over itself: 1 with an empty interval, printed alone
                assert ratio == [1.0]
            else:
                np.testing.assert_allclose(ratio, expected, atol=0.005)
            band_cell = row[7 + k]
            assert band_cell.startswith("yes" if r["in_band"] else "no") and band_cell.endswith(r["band_check"])
        assert row[6] == table[table["mode"] == row[0]].iloc[0]["band"]
    tracks = body[[row[0] for row in body].index("tracks")]
    over_bias_comp = table[(table["mode"] == "tracks") & (table["target"] == "target-3")].iloc[0]
    assert f"({over_bias_comp['ours_over_bias_comp']:.2f})" in tracks[7]  # the band is over bias_comp


def test_one_run_prints_the_value_alone_and_a_mode_without_band_dashes(table):
    """With one run there is no interval (NaN bounds): the cell is the value alone; a mode without
    paper figure or band (a coupled one) shows '-' there."""
    one = table.copy()
    for col in ("ours_lo_m", "ours_hi_m", "ours_over_no_bias_lo", "ours_over_no_bias_hi"):
        one[col] = np.nan
    extra = one[one["mode"] == "surveyed"].copy()
    extra["mode"], extra["paper_m"], extra["band"], extra["in_band"], extra["band_check"] = (
        "surveyed@coupled", np.nan, "", None, "")
    head, *body = _rows(figure4_markdown(pd.concat([one, extra], ignore_index=True), COMMAND))
    surveyed = body[[row[0] for row in body].index("surveyed")]
    value = one.loc[(one["mode"] == "surveyed") & (one["target"] == "target-3"), "ours_m"].item()
    assert surveyed[2] == f"{value:.2f} m"
    coupled = body[-1]
    assert coupled[0] == "surveyed@coupled" and coupled[1] == "-" and coupled[6:] == ["-", "-", "-"]
    assert not math.isnan(_numbers(coupled[2])[0])


def test_reproduce_writes_the_page_it_prints(tmp_path, table, capsys):
    """``gmti-bias reproduce --docs-page FILE`` writes figure4_markdown of its own table, headed by
    the command line that gives the same page again."""
    from core.commands import cli

    page = tmp_path / "figure4.md"
    assert cli.main(["reproduce", "--runs", "2", "--seed", "1", "--no-coupled", "--docs-page", str(page)]) == 0
    assert f"wrote {page}" in capsys.readouterr().out
    command = f"gmti-bias reproduce --runs 2 --seed 1 --no-coupled --docs-page {page}"
    assert page.read_text() == figure4_markdown(table, command)


def test_the_consistency_rows_are_the_figures():
    from core.evaluation.consistency import nees_figures

    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    modes = api.parse_modes("no_bias,surveyed")
    scripted = nees_figures(api.run(scn, modes, runs=2, seed=1))
    model = api.model_motion_consistency(scn, modes, worlds=2, seed=1)
    text = consistency_markdown(scripted, model, "gmti-bias consistency --runs 2")
    assert text.splitlines()[0] == "*Written by `gmti-bias consistency --runs 2`; measure again with the same command.*"
    head, *body = _rows(text)
    assert head == ["motion", "mode", "state", "median / dof", "in band", "above 99.9 %"]
    expected = [(motion, mode, state, f) for motion, figures in (("scripted", scripted), ("model", model))
                for mode, row in figures.items() for state, f in row.items()]
    assert len(body) == len(expected) and {row[2] for row in body} >= {"movers (s)", "static_movers (e, n)"}
    for row, (motion, mode, state, f) in zip(body, expected, strict=True):
        assert row[:3] == [motion, mode, state]
        assert float(row[3]) == pytest.approx(f["median_over_dof"], abs=0.005)
        assert float(row[4].rstrip("%")) == pytest.approx(100 * f["in_band"], abs=0.5)
        assert float(row[5].rstrip("%")) == pytest.approx(100 * f["above_999"], abs=0.5)
    assert consistency_markdown(scripted, model).startswith("| motion |")  # what the command prints
