"""The documentation site's measured tables, as Markdown, written by a command of the project
(``gmti-bias reproduce --docs-page FILE``), not kept by hand.

``figure4_markdown`` renders the table ``api.reproduce`` returns (``tables.figure4_table`` of the
Figure 4 target and of all movers, one row per mode and target) into the page fragment
``docs/generated/figure4.md``, which ``docs/figure4.md`` includes. The fragment names the
command that wrote it, so a reader can measure it again.
"""
from __future__ import annotations

import math

import pandas as pd

AGGREGATE_LABELS = {"all_movers": "all movers", "all_static": "all static movers"}
"""How the aggregate targets are spelt in a column heading."""


def _number(value: float, digits: int = 2) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _with_interval(value: float, lo: float, hi: float, unit: str = "") -> str:
    """``1.67 m [1.59, 1.77]``; the value alone where the interval is missing (one run) or is the
    value itself (a mode over itself)."""
    text = _number(value) + unit
    if not (math.isfinite(value) and math.isfinite(lo) and math.isfinite(hi)) or lo == hi == value:
        return text
    return f"{text} [{_number(lo)}, {_number(hi)}]"


def _band_cell(row: pd.Series) -> str:
    """Whether the mode meets its band and whether the interval decides it: ``yes, resolved in``;
    a band over bias_comp also shows that ratio (``yes (1.18), resolved in``)."""
    if not row["band"]:
        return "-"
    verdict = "yes" if row["in_band"] else "no"
    if row["band"].endswith("x bias_comp"):
        verdict += f" ({_number(row['ours_over_bias_comp'])})"
    return f"{verdict}, {row['band_check']}" if row["band_check"] else verdict


def figure4_markdown(table: pd.DataFrame, command: str) -> str:
    """The Figure 4 table as a Markdown fragment: per mode the paper's figure, then for each target
    of ``table`` (its order: the single target, then the aggregate) the time-averaged RMS HTLE
    with its 95 % interval over the runs and its ratio to no_bias with the paired interval, the
    band and, per target, whether the figure lies in it.

    table : ``api.reproduce``'s second value (``tables.FIGURE4_COLUMNS``, one row per mode and
    target). command : the command line that measured it, printed above the table.
    """
    targets = list(dict.fromkeys(table["target"]))
    modes = list(dict.fromkeys(table["mode"]))
    rows = {(r["mode"], r["target"]): r for _, r in table.iterrows()}
    labels = [AGGREGATE_LABELS.get(t, t) for t in targets]
    head = ["mode", "paper"]
    for label in labels:
        head += [label, "x no_bias"]
    head += ["band"] + [f"in band, {label}" for label in labels]
    lines = [f"*Written by `{command}`; measure again with the same command.*", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for mode in modes:
        first = rows[(mode, targets[0])]
        paper = first["paper_m"]
        cells = [mode, f"~{paper:g} m" if math.isfinite(paper) else "-"]
        for target in targets:
            r = rows[(mode, target)]
            cells.append(_with_interval(r["ours_m"], r["ours_lo_m"], r["ours_hi_m"], " m"))
            cells.append(_with_interval(r["ours_over_no_bias"], r["ours_over_no_bias_lo"], r["ours_over_no_bias_hi"]))
        cells.append(first["band"] or "-")
        cells += [_band_cell(rows[(mode, target)]) for target in targets]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


CONSISTENCY_HEAD = "| motion | mode | state | median / dof | in band | above 99.9 % |\n|---|---|---|---|---|---|\n"
"""The head of ``consistency_markdown``'s table (``gmti-bias consistency`` prints the same)."""


def consistency_markdown(scripted: dict, model: dict, command: str | None = None) -> str:
    """The movers' track-NEES figures as a Markdown table, a row per motion (the scenario's
    scripted paths, then model motion), mode and tracked state: the median of the run-averaged
    NEES over its dof, the share of the window's dwells in its 95 % band and above its 99.9 %
    bound.

    scripted, model : ``consistency.nees_figures`` of the scenario's runs and
    ``api.model_motion_consistency`` (mode -> state -> figures). command : the command line that
    measured them, printed above the table (None: the table alone).
    """
    lines = [f"*Written by `{command}`; measure again with the same command.*\n\n"] if command else []
    lines.append(CONSISTENCY_HEAD)
    for motion, figures in (("scripted", scripted), ("model", model)):
        for mode, row in figures.items():
            for state, f in row.items():
                lines.append(f"| {motion} | {mode} | {state} | {f['median_over_dof']:.2f} | {f['in_band']:.0%} | "
                             f"{f['above_999']:.0%} |\n")
    return "".join(lines)
