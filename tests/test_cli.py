"""Command line: errors are one line with exit status 2; run writes its files."""
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from checks import run_fresh
from core.commands import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("argv, needle", [
    (["run", "--runs", "0", "--out", "x"], "--runs: 0: must be an integer in [1, 10000]"),
    (["run", "--runs", "many", "--out", "x"], "--runs: 'many': must be an integer"),
    (["run", "--modes", "surveyd", "--out", "x"], "mode 'surveyd': unknown; allowed: no_bias"),
    (["run", "--scenario", "no/such.toml", "--out", "x"], "no/such.toml"),
    (["run"], "--out"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["run", "--association", "jpda", "--out", "x"], "invalid choice: 'jpda' (choose from 'oracle', 'gnn', 'mht')"),
    (["run", "--set", "bias.range_sigma_m", "--out", "x"], "expected KEY=VALUE"),
    (["run", "--outputs", "summary,bogus", "--out", "x"], "--outputs: outputs bogus: unknown; allowed: summary, htle"),
    (["run", "--set", "bias.range_sigma_m=[1,", "--out", "x"], "is not a TOML value"),
    (["run", "--set", "x=" + "9" * 5000, "--out", "x"], "at most 4000"),
])
def test_bad_arguments_give_one_line_and_status_2(argv, needle, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("gmti-bias: error:") and needle in err


def test_bad_scenario_file_names_the_key(tmp_path, capsys):
    text = (ROOT / "scenarios" / "paper_eds1.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("range_tau_s = 500.0", "range_tau_s = -5.0"))
    assert cli.main(["run", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "bias.range_tau_s = -5.0" in err and "must be > 0" in err
    assert not (tmp_path / "o").exists()  # nothing written


@pytest.mark.parametrize("setting, needle", [
    ("bias.range_sigma_mm=9", "bias.range_sigma_mm: unknown key (did you mean 'range_sigma_m'?)"),
    ("bias.range_sigma_m=-3", "bias.range_sigma_m = -3"),
    ("sensors[7].bearing_deg=170", "sensors[7]: no such entry"),
    ("tracker.association=jpda", "tracker.association"),
])
def test_bad_settings_are_one_line_naming_the_key(setting, needle, tmp_path, capsys):
    assert cli.main(["run", "--set", setting, "--runs", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "o").exists()


def test_settings_equal_the_overridden_scenario(tmp_path):
    """run --set gives the numbers of api.run on with_overrides of the same values (the later
    --set of one key wins; a bare word is a string)."""
    from core import api

    assert cli.setting("tracker.association=mht") == ("tracker.association", "mht")
    assert cli.setting("sensors[1].bearing_deg = 170") == ("sensors[1].bearing_deg", 170)
    assert cli.main(["run", "--modes", "surveyed", "--runs", "2", "--seed", "4", "--set", "bias.range_sigma_m=3",
                     "--set", "bias.range_sigma_m=9", "--set", "fiducials.survey_sigma_m=2.5",
                     "--out", str(tmp_path / "o")]) == 0
    got = pd.read_csv(tmp_path / "o" / "summary.csv")
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO),
                             **{"bias.range_sigma_m": 9.0, "fiducials.survey_sigma_m": 2.5})
    want = api.run(scn, ("surveyed",), runs=2, seed=4).summary()
    assert got["rms_htle_m"].round(6).tolist() == want["rms_htle_m"].round(6).tolist()


def test_outputs_writes_only_the_files_named(tmp_path):
    assert cli.main(["run", "--modes", "surveyed", "--runs", "1", "--outputs", "summary,png",
                     "--out", str(tmp_path / "o")]) == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["htle.png", "summary.csv"]


def test_run_writes_the_csv_files_and_no_figure_by_default(tmp_path):
    """Lean defaults (issue 28 item 4): ``run`` writes every CSV file of ``files.CSV_FILES`` and
    no htle.png, and imports none of matplotlib, pandas, dask or viser (read from the process's
    own ``-X importtime`` lines, one per module imported)."""
    from core.evaluation.files import CSV_FILES

    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "core", "run", "--modes", "no_bias,surveyed",
                        "--runs", "2", "--seed", "3", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(name for name, _ in CSV_FILES)
    s = pd.read_csv(out / "summary.csv")
    assert set(s["mode"]) == {"no_bias", "surveyed"} and (s["runs"] == 2).all()
    imported = {line.rsplit("|", 1)[1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")}
    assert "numpy" in imported and "core.commands.cli" in imported  # the lines are read
    heavy = sorted(m for m in imported if m.split(".")[0] in ("matplotlib", "pandas", "dask", "distributed", "viser"))
    assert heavy == [], heavy


def test_plot_adds_the_figure_and_help_names_report(tmp_path, capsys):
    assert cli.main(["run", "--modes", "surveyed", "--runs", "1", "--outputs", "summary", "--plot",
                     "--out", str(tmp_path / "o")]) == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["htle.png", "summary.csv"]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--plot" in text and "gmti-bias report" in text and "no png" in text


def test_run_with_the_mht_marks_every_report_with_its_track(tmp_path):
    """--association mht on the clutter file: summary.csv says mht and gives the purity;
    measurements.csv has each mode's track per report, false reports included (-1 where no
    track took one)."""
    out = tmp_path / "out"
    assert cli.main(["run", "--scenario", str(ROOT / "scenarios" / "paper_eds1_clutter.toml"), "--modes", "surveyed",
                     "--runs", "1", "--seed", "3", "--association", "mht", "--out", str(out)]) == 0
    s = pd.read_csv(out / "summary.csv")
    assert (s["association"] == "mht").all()
    agg = s[s["target"] == "all_movers"].iloc[0]
    assert 0.97 <= agg["track_purity"] <= 1.0 and agg["fiducials_from_false_tracks"] == 0
    m = pd.read_csv(out / "measurements.csv", keep_default_na=False)
    false = m["target"] == ""
    assert false.sum() > 100
    # a false report either updates no track or starts one of its own, which clutter alone
    # then feeds: the tracks false reports touched took (almost) no target report
    touched = set(m.loc[false & (m["track_surveyed"] >= 0), "track_surveyed"])
    assert touched
    on_touched = m[m["track_surveyed"].isin(touched)]
    assert (on_touched["target"] == "").mean() > 0.99
    movers = m["target"].str.startswith("target-")
    assert (m.loc[movers, "track_surveyed"] >= 0).mean() > 0.95


def test_the_command_keeps_its_exit_status_when_it_ends_the_process_itself(tmp_path):
    """``python -m core run`` ends with ``cli.exit_now`` (no interpreter teardown): a failure
    still gives status 2 and its one line, and a run its files and summary (stdout flushed)."""
    r = subprocess.run([sys.executable, "-m", "core", "run", "--modes", "surveyd", "--out", str(tmp_path / "x")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.strip().startswith("gmti-bias: error: mode 'surveyd'"), r.stderr
    r = subprocess.run([sys.executable, "-m", "core", "run", "--modes", "surveyed", "--runs", "1",
                        "--outputs", "summary,png", "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "all_movers" in r.stdout and r.stdout.rstrip().endswith("htle.png")
    table = [line for line in r.stdout.splitlines() if not line.startswith(("note: ", "wrote "))]
    assert table[0].split()[:3] == ["mode", "target", "rms_htle_m"] and max(map(len, table)) <= 100, table
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["htle.png", "summary.csv"]


def _paper_like_summary(runs: int) -> dict:
    """Summary columns laid out as ``tables.summary_columns`` makes them for the default modes
    (api.PAPER_MODES) on the paper file's targets plus all_movers, with figures as wide as
    a bad run gives (four digits before the point); the NEES shares only on the aggregate rows,
    the interval NaN with one run, as there."""
    import numpy as np

    from core import api

    targets = [t.name for t in api.load_scenario(api.DEFAULT_SCENARIO).targets] + ["all_movers"]
    rows = [(m, t) for m in api.PAPER_MODES for t in targets]
    n = len(rows)
    agg = np.array([t == "all_movers" for _, t in rows])
    rms = np.full(n, 1234.56)
    cols = {"mode": np.array([m for m, _ in rows]), "target": np.array([t for _, t in rows]),
            "rms_htle_m": rms, "rms_htle_lo_m": rms - 100.0 if runs > 1 else np.full(n, np.nan),
            "rms_htle_hi_m": rms + 1000.0 if runs > 1 else np.full(n, np.nan), "pcrlb_m": np.full(n, 999.99),
            "runs": np.full(n, runs), "gospa_m": np.where(agg, 5.0, np.nan),
            "track_nees_in_band": np.where(agg, 0.953, np.nan),
            "track_position_nees_in_band": np.where(agg, 0.9, np.nan),
            "bias_nees_in_band": np.where(agg, 1.0, np.nan), "tracked_share": np.ones(n)}
    cols["bias_nees_in_band"][cols["mode"] == "no_bias"] = np.nan  # no_bias estimates no bias
    return cols


@pytest.mark.parametrize("runs", [1, 300])
def test_the_run_table_fits_100_columns_with_the_headline_columns(runs):
    from core.commands.summary_table import LEGEND, headline_table

    summary = _paper_like_summary(runs)
    lines = headline_table(summary).split("\n")
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    header, body, legend = lines[0], lines[1:-len(LEGEND)], lines[-len(LEGEND):]
    assert header.split() == ["mode", "target", "rms_htle_m", "95", "%", "interval", "pcrlb_m",
                              "track", "NEES", "bias", "NEES", "tracked"]
    assert legend == list(LEGEND) and len(body) == len(summary["mode"])
    agg = body[len(body) // 5 - 1]  # no_bias, all_movers: the last row of the first mode
    assert agg.split()[:2] == ["no_bias", "all_movers"]
    interval = "–" if runs == 1 else "[1134.56, 2234.56]"
    assert agg.split()[2:] == ["1234.56", *interval.split(), "999.99", "95%", "–", "100%"]
    car = body[0].split()  # a per-target row: no NEES shares there (NaN in the summary)
    assert car[0] == "no_bias" and car[-3:] == ["–", "–", "100%"]
    assert "gospa_m" not in header and "runs" not in header  # the rest stays in summary.csv


def test_the_run_table_cuts_long_target_names():
    from core.commands.summary_table import headline_rows

    summary = _paper_like_summary(1)
    summary["target"] = summary["target"].astype(object)
    summary["target"][0] = "x" * 200
    _, rows = headline_rows(summary, max_target_chars=20)
    assert rows[0][1] == "x" * 19 + "…" and rows[1][1] == "target-2"


def test_the_process_command_line_freezes_the_imports_for_the_collector():
    """Called as the process's own command line (``argv`` None), ``main`` freezes the objects the
    imports made (``gc.freeze``: tens of thousands) and raises the collector's
    first threshold to ``GC_YOUNG_OBJECTS``, the collector still on; called with ``argv`` (as a
    library, the dashboard's tests) it leaves the collector as it was. A garbage cycle made
    after the freeze is still collected."""
    code = ("import gc, sys, weakref\nfrom core.commands import cli\n"
            "before = gc.get_threshold()\n"
            "try:\n    cli.main(['run', '--help'])\nexcept SystemExit:\n    pass\n"
            "assert gc.get_threshold() == before and gc.get_freeze_count() == 0, 'changed with argv'\n"
            "sys.argv = ['gmti-bias', 'run', '--help']\n"
            "try:\n    cli.main()\nexcept SystemExit:\n    pass\n"
            "assert gc.get_freeze_count() > 10_000, gc.get_freeze_count()\n"
            "assert gc.get_threshold() == (cli.GC_YOUNG_OBJECTS,) + before[1:] and gc.isenabled()\n"
            "class Node:\n    pass\n"
            "a, b = Node(), Node()\na.other, b.other = b, a\nalive = weakref.ref(a)\ndel a, b\n"
            "gc.collect()\nassert alive() is None, 'a cycle made after the freeze was not collected'\n")
    run_fresh(code, timeout=300)
