"""``gmti-bias report``: the options of ``run``, one HTML file holding the same numbers as
``api.run`` on the same settings, and a one-line refusal of an --out it cannot write."""
import re

import numpy as np
import pytest

from core import api
from core.commands import cli


def _options(name: str) -> set[str]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[name]
    return {s for a in sub._actions for s in a.option_strings}


def test_report_takes_the_options_of_run():
    """Every option of run but the two that choose run's files (--outputs, and --plot, which adds
    htle.png: a report always holds its figures)."""
    assert _options("report") == _options("run") - {"--outputs", "--plot"}


def test_report_writes_one_file_with_the_numbers_of_run(tmp_path, capsys):
    out = tmp_path / "r.html"
    argv = ["report", "--runs", "2", "--seed", "4", "--modes", "no_bias,surveyed", "--set",
            "bias.range_sigma_m=9", "--association", "oracle", "--out", str(out)]
    assert cli.main(argv) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    text = out.read_text("utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    # the oracle: the same settings through the facade
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"bias.range_sigma_m": 9})
    summary = api.run(scn, ["no_bias", "surveyed"], runs=2, seed=4).summary()
    table = text.split('<table class="summary">')[1].split("</table>")[0]
    cells = [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td[^>]*>(.*?)</td>", table)]
    assert len(cells) % len(summary) == 0
    rows = np.array(cells).reshape(len(summary), -1)
    for cells_row, (_, row) in zip(rows, summary.iterrows(), strict=True):
        assert list(cells_row[:3]) == [row["mode"], row["target"], f"{row['rms_htle_m']:.2f}"]
    assert "2 Monte-Carlo runs, seed 4, association oracle" in text
    assert "range_sigma_m = 9.0" in text  # the settings section holds the --set value


@pytest.mark.parametrize("where, needle", [
    ("missing/r.html", "the folder {tmp}/missing does not exist"),
    (".", "is a folder"),
])
def test_an_out_it_cannot_write_is_one_line_before_any_computation(where, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(api, "run", lambda *a, **k: pytest.fail("computed before checking --out"))
    assert cli.main(["report", "--runs", "2", "--out", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gmti-bias: error: --out ")
    assert needle.format(tmp=tmp_path) in err, err
    assert not (tmp_path / "missing").exists()


def test_report_of_a_recording_writes_its_biases(tmp_path, capsys):
    """``report --dwells``: a recorded mission (run 0 of seed 3, exported) as one HTML page; what it
    prints are the final biases ``run --dwells`` prints (the same function of the same result)."""
    path, survey = api.export_4607(api.load_scenario(api.DEFAULT_SCENARIO), 3, tmp_path / "m.4607")
    out = tmp_path / "r.html"
    argv = ["report", "--dwells", str(path), "--survey", str(survey), "--association", "oracle",
            "--modes", "surveyed", "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "sensor-1" in printed and "sigma_range_m" in printed and f"wrote {out}" in printed
    text = out.read_text("utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert cli.main(["report", "--survey", str(survey), "--out", str(tmp_path / "x.html")]) == 2
