"""The command line's shared argument parsers (core/commands/arguments.py): one parser per kind
of flag for every command, each refusal one line naming the flag, the value and what is allowed.
The expected texts are the messages the parsers are written to give (the house's one-line error
rule: field, value, allowed range)."""
from __future__ import annotations

import argparse

import pytest

from core.commands import arguments, cli, dwells, plan


def test_int_in_range_takes_the_ends_and_refuses_outside_them_with_the_range():
    parse = arguments.int_in_range("--runs", 1, 10)
    assert parse("1") == 1 and parse("10") == 10
    for text, needle in (("0", "0: must be an integer in [1, 10]"), ("11", "11: must be an integer in [1, 10]"),
                         ("x", "'x': must be an integer in [1, 10]"), ("2.5", "'2.5': must be an integer")):
        with pytest.raises(argparse.ArgumentTypeError, match=r"^" + needle.replace("[", r"\[").replace("]", r"\]")):
            parse(text)


def test_int_in_range_adds_the_unit_and_the_cost_of_a_value_out_of_range_only():
    parse = arguments.int_in_range("--cells", 2, 5, " (cells per axis)", lambda v: f": {v * v} cells")
    with pytest.raises(argparse.ArgumentTypeError) as out_of_range:
        parse("9")
    assert str(out_of_range.value) == "9: must be an integer in [2, 5] (cells per axis): 81 cells"
    with pytest.raises(argparse.ArgumentTypeError) as not_a_number:
        parse("nine")
    assert str(not_a_number.value) == "'nine': must be an integer in [2, 5] (cells per axis)"


def test_the_commands_share_one_parser_per_kind_of_flag():
    # the modules that cannot import cli (cli imports them) take the parsers from arguments
    assert cli.int_in_range is arguments.int_in_range and cli.setting is arguments.setting
    assert dwells.int_in_range is arguments.int_in_range and dwells.setting is arguments.setting
    assert plan.int_in_range is arguments.int_in_range and plan.out_dir is arguments.out_dir


@pytest.mark.parametrize("name, needle", [
    ("", "--out '': give the file name, e.g. --out report.html"),
    (".", "is a folder; give a file name in it"),
    ("missing/r.html", "the folder {tmp}/missing does not exist"),
])
def test_out_file_refuses_before_any_computation(name, needle, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError) as e:
        arguments.out_file(name, "report.html")
    assert needle.format(tmp=tmp_path) in str(e.value) and "\n" not in str(e.value)
    assert arguments.out_file("r.html", "report.html").name == "r.html"


def test_plan_refuses_an_out_folder_that_is_a_file_in_one_line(tmp_path, capsys):
    # plan checks --out as run does (arguments.out_dir), before any computation
    f = tmp_path / "FILE"
    f.write_text("")
    assert cli.main(["plan", "--cells", "2", "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"gmti-bias: error: --out {f}: exists and is not a folder"
