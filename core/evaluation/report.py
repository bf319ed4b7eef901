"""One self-contained HTML report of a result, to share: opens in any browser, without the server.

``report_html(res)`` returns the page, ``write_report(res, path)`` writes it:

* a title with the scenario's name, the runs, the seed, the association and the date;
* the table per mode and reported target (the aggregate and each mover, ``Results.summary``):
  the time-averaged RMS HTLE with its 95 % bootstrap interval, the posterior CRLB, the tracked
  share, the track and bias NEES in-band shares (and, with gnn / mht, the association's figures);
  under it, for each target, one line per pair of modes adjacent in its ordering saying
  whether the order is resolved at this run count (``Results.rank_modes``);
* the figures as PNG images inside the page (``data:`` URIs): the HTLE (``plots.plot_htle``),
  the biases of one run (``plots.plot_bias``), the NEES with its bands (``plots.plot_nees``)
  and a plan-view map (``plots.plot_map``);
* the observability report (``Results.observability_frame``) and the notes (``Results.notes``);
* the caller's sections (``extra_sections``: the dashboard's teaching text), shown as text;
* the settings: the scenario as TOML (``scenario_to_toml``).

No script, no style sheet or image from elsewhere, no link: the file is the whole report.
Every string that could come from a scenario file or a caller (names, the TOML, the extra
sections) is escaped (``html.escape``); the extra sections' markdown is rendered by
``text_html`` from the escaped text (paragraphs, lists, headings, code), so no tag of theirs
survives. The images are quantised to 256 colours (a third of their RGB size): the paper
scenario's report at its five modes is about 300 kB, 90 % of it the four figures (measured:
``gmti-bias report --runs 20 --seed 1`` wrote 297.7 kB, the images 268 kB of base64; at 5 runs
with gnn 307 kB). Drawing it takes about 3.5 s, most of it matplotlib.
"""
from __future__ import annotations

import base64
import datetime as dt
import html
import io
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.estimation.modes import mode_style
from core.evaluation import plots
from core.evaluation.tables import figure4_target
from core.scenario import scenario_to_toml

if TYPE_CHECKING:
    from core.evaluation.result_data import ResultData

MAX_SECTION_CHARS = 200_000
"""A caller's section is cut to this many characters."""
MAX_SECTIONS = 20
"""Most extra sections one report takes."""
PNG_COLOURS = 256
"""Colours of the quantised figures (a line plot needs few; a third of the RGB file's size)."""

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 1250px; margin: 1.5em auto;
       padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
.meta { color: #555; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.6em 0; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; } td.text { white-space: nowrap; }
td.wrap { white-space: normal; text-align: left; }
details > summary { cursor: pointer; color: #333; margin: 0.4em 0; }
tr.agg td { font-weight: 600; background: #fafafa; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; margin-right: 0.35em; vertical-align: -0.1em;
          border-radius: 2px; }
img { max-width: 100%; height: auto; border: 1px solid #eee; }
pre { background: #f6f6f6; padding: 0.7em; overflow-x: auto; font-size: 0.85em; }
.resolved { color: #1a6e1a; } .unresolved { color: #8a5a00; }
"""


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def number(v, digits: int = 2) -> str:
    """A figure as the table shows it: ``digits`` decimals, "–" for NaN (empty)."""
    return f"{v:.{digits}f}" if v is not None and np.isfinite(v) else "–"


def share(v) -> str:
    """A share in [0, 1] as a percentage, "–" for NaN."""
    return f"{100 * v:.0f} %" if v is not None and np.isfinite(v) else "–"


# -- the caller's text: escaped, then a few markdown blocks rendered from the escaped text

_INLINE = ((re.compile(r"`([^`\n]+)`"), r"<code>\1</code>"),
           (re.compile(r"\*\*([^*\n]+)\*\*"), r"<strong>\1</strong>"))
_BULLET = re.compile(r"^\s*[-*+]\s+(.*)$")
_NUMBERED = re.compile(r"^\s*\d{1,9}[.)]\s+(.*)$")
_HEADING = re.compile(r"^(#{1,6})\s+(.*)$")


def _inline(text: str) -> str:
    """Escaped text with `code` and **bold** marked up (the escaped text holds no tag)."""
    out = _e(text)
    for pattern, repl in _INLINE:
        out = pattern.sub(repl, out)
    return out


def text_html(text: str) -> str:
    """Markdown-like plain text as HTML: blank-line separated paragraphs, "- " / "1. " lists,
    "#" headings (h3 and below: the section's own title is an h2), ``` fenced blocks (as
    <pre>), `code` and **bold**; everything else literal
    (escaped: a "<script>" in the text is shown as text, never a tag)."""
    lines = str(text)[:MAX_SECTION_CHARS].replace("\r\n", "\n").split("\n")
    out: list[str] = []
    para: list[str] = []
    items: list[str] = []
    kind = ""

    def flush():
        nonlocal kind
        if para:
            out.append("<p>" + " ".join(_inline(p) for p in para) + "</p>")
            para.clear()
        if items:
            out.append(f"<{kind}>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + f"</{kind}>")
            items.clear()
        kind = ""

    i = 0
    while i < len(lines):
        line = lines[i]
        if line.strip().startswith("```"):
            flush()
            j = next((j for j in range(i + 1, len(lines)) if lines[j].strip().startswith("```")), len(lines))
            out.append("<pre>" + _e("\n".join(lines[i + 1:j])) + "</pre>")
            i = j + 1
            continue
        bullet, numbered, heading = _BULLET.match(line), _NUMBERED.match(line), _HEADING.match(line)
        if not line.strip():
            flush()
        elif heading:
            flush()
            level = max(len(heading.group(1)), 3)  # under the section's <h2>
            out.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
        elif bullet or numbered:
            new = "ul" if bullet else "ol"
            if para or (kind and kind != new):
                flush()
            kind = new
            items.append((bullet or numbered).group(1))
        elif items:  # a continuation line of the last item
            items[-1] += " " + line.strip()
        else:
            para.append(line.strip())
        i += 1
    flush()
    return "\n".join(out)


# -- the figures

def png_bytes(draw: Callable) -> bytes:
    """The PNG a ``plots`` function draws into a buffer, quantised to ``PNG_COLOURS`` colours."""
    from PIL import Image

    raw = io.BytesIO()
    draw(raw)
    img = Image.open(io.BytesIO(raw.getvalue())).convert("RGB")
    out = io.BytesIO()
    img.quantize(PNG_COLOURS, method=Image.Quantize.MEDIANCUT).save(out, format="PNG", optimize=True)
    return out.getvalue()


def _img(png: bytes, alt: str) -> str:
    return (f'<img alt="{_e(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}">')


def figures_html(res: ResultData, htle_target: str, bias_mode: str | None) -> str:
    """The four figures, each under a heading, as inline PNG images."""
    figs = [
        ("HTLE", f"Horizontal target location error of {htle_target}, RMS over the runs, and its bound",
         lambda buf: res.plot_htle(buf, htle_target)),
        ("Biases", f"True and estimated sensor biases of run 0, {bias_mode or 'no estimating mode'}: the estimate "
                   "with its ±2σ band",
         lambda buf: plots.plot_bias(res, buf, bias_mode)),
        ("Consistency (NEES)", "Track and bias NEES averaged over the runs, with the 95% chi-square bands",
         lambda buf: plots.plot_nees(res, buf)),
        ("Map", "Plan view: sensors, lines of sight, roads, static movers (their roles in "
                f"{bias_mode or 'no estimating mode'}) and targets",
         lambda buf: plots.plot_map(res, buf, bias_mode)),
    ]
    return "\n".join(f"<h3>{_e(title)}</h3>\n<p>{_e(alt)}.</p>\n{_img(png_bytes(draw), alt)}"
                     for title, alt, draw in figs)


# -- the tables

def _columns(res: ResultData) -> list[tuple[str, str, Callable]]:
    """(summary column, header, formatter) of the table; the association's figures only where
    they vary (gnn / mht: under the oracle purity is 1 and there are no switches or false tracks)."""
    cols = [("rms_htle_m", "RMS HTLE (m)", number), ("rms_htle_lo_m", "95% lo (m)", number),
            ("rms_htle_hi_m", "95% hi (m)", number), ("pcrlb_m", "bound PCRLB (m)", number),
            ("tracked_share", "tracked", share), ("track_nees_in_band", "track NEES in band", share),
            ("track_position_nees_in_band", "position NEES in band", share),
            ("bias_nees_in_band", "bias NEES in band", share)]
    if res.scenario.tracker.association != "oracle":
        cols += [("track_purity", "purity", lambda v: number(v, 3)),
                 ("identity_switches", "ID switches", lambda v: number(v, 1)),
                 ("false_tracks", "false tracks", lambda v: number(v, 1)), ("gospa_m", "GOSPA (m)", number)]
    return cols


def summary_table_html(res: ResultData) -> str:
    """The summary as an HTML table: one row per mode and target (the aggregate row bold)."""
    table = res.summary()
    agg = res.reported_targets[1]
    cols = _columns(res)
    head = "".join(f"<th>{_e(h)}</th>" for _, h, _ in cols)
    rows = []
    for rec in table.to_dict("records"):
        style = mode_style(rec["mode"])
        mode_cell = (f'<td class="text" title="{_e(style.label)}"><span class="swatch" '
                     f'style="background:{style.css}"></span>{_e(rec["mode"])}</td>')
        cells = "".join(f"<td>{_e(fmt(rec[c]))}</td>" for c, _, fmt in cols)
        cls = ' class="agg"' if rec["target"] == agg else ""
        rows.append(f"<tr{cls}>{mode_cell}<td class=\"text\">{_e(rec['target'])}</td>{cells}</tr>")
    return (f'<table class="summary"><thead><tr><th class="text">mode</th><th class="text">target</th>{head}'
            f"</tr></thead><tbody>{''.join(rows)}</tbody></table>")


def rankings_html(res: ResultData) -> str:
    """Per target (the aggregate first), the modes in order of their RMS HTLE and, for each
    adjacent pair, whether the order is resolved (the paired 95 % interval of the difference
    excludes 0) at this run count."""
    idx, agg = res.reported_targets
    blocks = []
    for target in [agg] + [res.world.target_names[j] for j in idx]:
        value = {m: res.mean_rms_htle(m, target) for m in res.mode_names}
        order = sorted((m for m in res.mode_names if np.isfinite(value[m])), key=value.get)
        lines = []
        for a, b in zip(order, order[1:], strict=False):
            r = res.rank_modes(a, b, target)
            interval = (f"95% [{r.lo_m:+.2f}, {r.hi_m:+.2f}] m" if np.isfinite(r.lo_m) and np.isfinite(r.hi_m)
                        else "no interval")
            what = f"{a} - {b} = {r.difference_m:+.2f} m, {interval}"
            if r.resolved:
                lines.append(f'<li>{_e(r.verdict)}: <span class="resolved">resolved</span> ({_e(what)})</li>')
            else:
                lines.append(f'<li>{_e(a)} vs {_e(b)}: <span class="unresolved">not resolved at {res.runs} '
                             f"run{'' if res.runs == 1 else 's'}</span> ({_e(what)})</li>")
        if lines:
            blocks.append(f"<h4>{_e(target)}: {_e(' < '.join(order))}</h4><ul>{''.join(lines)}</ul>")
    return "\n".join(blocks) or "<p>Fewer than two modes with a figure: nothing to rank.</p>"


def observability_html(res: ResultData) -> str:
    """The observability report as a table (one block per estimating mode and sensor)."""
    frame = res.observability_frame()
    if frame.empty:
        return "<p>No mode estimates the biases.</p>"
    rows = "".join(
        f'<tr><td class="text">{_e(r["mode"])}</td><td class="text">{_e(r["sensor"])}</td><td>{int(r["direction"])}'
        f'</td><td>{number(r["sigma_ratio"])}</td><td>{number(r["error_ratio"])}</td>'
        f'<td class="wrap">{_e(r["description"])}</td></tr>' for r in frame.to_dict("records"))
    return (f"<details><summary>{len(frame)} directions (show)</summary>"
            '<table class="observability"><thead><tr><th class="text">mode</th><th class="text">sensor</th>'
            "<th>direction</th><th>posterior / prior σ</th><th>actual error / prior σ</th>"
            f'<th class="text">what it is</th></tr></thead><tbody>{rows}</tbody></table></details>')


def _checked_sections(extra_sections) -> list[tuple[str, str]]:
    sections = list(extra_sections or ())
    if len(sections) > MAX_SECTIONS:
        raise ValueError(f"extra_sections: {len(sections)} sections; at most {MAX_SECTIONS}")
    for item in sections:
        if not (isinstance(item, tuple) and len(item) == 2 and all(isinstance(x, str) for x in item)):
            raise TypeError("extra_sections: expected (title, text) pairs of strings")
    return sections


def report_html(res: ResultData, extra_sections: Iterable[tuple[str, str]] = (), *, htle_target: str | None = None,
                bias_mode: str | None = None, now: dt.datetime | None = None) -> str:
    """The report of a result as one HTML page (see the module's docstring).

    extra_sections : (title, text) pairs, shown after the figures as text (``text_html``).
    htle_target : the target of the HTLE figure (default ``figure4_target``: the paper's target-3).
    bias_mode : the mode whose bias estimate the bias figure shows and whose fiducial roles the
    map colours (default the first estimating mode).
    now : the date written in the title (default the current local time)."""
    sections = _checked_sections(extra_sections)
    scn = res.scenario
    htle_target = htle_target or figure4_target(res)
    if bias_mode is None or bias_mode not in res.mode_names:
        bias_mode = plots.first_estimating_mode(res)
    now = now or dt.datetime.now().astimezone()
    start, end = res.window()
    title = f"GMTI bias estimation report: {scn.info.name}"
    meta = (f"{res.runs} Monte-Carlo run{'' if res.runs == 1 else 's'}, seed {res.seed}, association "
            f"{scn.tracker.association}, modes {', '.join(res.mode_names)}; figures time-averaged over "
            f"{start:g}-{end:g} s; written {now:%Y-%m-%d %H:%M %Z}".rstrip())
    notes = res.notes()
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>", f'<p class="meta">{_e(meta)}</p>',
        f"<p>{_e(scn.info.description)}</p>" if scn.info.description else "",
        "<h2>Results</h2>",
        "<p>RMS HTLE: the horizontal target location error, RMS over the runs at every dwell, averaged over the "
        "window; its 95% interval is a bootstrap over the runs. The bound is the posterior Cramér-Rao bound of the "
        "mode's information. NEES in band: the share of the window's dwells at which the run-averaged NEES lies "
        "in its 95% chi-square band (about 95% for an honest filter; far less: its covariance claims too "
        "much or too little).</p>",
        summary_table_html(res),
        "<h3>Which orderings hold at this run count</h3>", rankings_html(res),
        "<h2>Figures</h2>", figures_html(res, htle_target, bias_mode),
        "<h2>Observability of the biases</h2>",
        "<p>Per estimating mode and sensor, the directions of the five-bias space from least to most learned: "
        "the filter's posterior-over-prior sigma along each, and the actual error over the runs along it "
        "(near the first where the filter is honest, near 1 where the direction was not learned).</p>",
        observability_html(res),
        "<h2>Notes</h2>",
        ("<ul>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>") if notes else "<p>None.</p>",
    ]
    for heading, text in sections:
        parts += [f"<h2>{_e(heading)}</h2>", f'<div class="section">{text_html(text)}</div>']
    parts += ["<h2>Settings</h2>", "<p>The scenario, as a file <code>gmti-bias run --scenario</code> reads:</p>",
              f"<pre>{_e(scenario_to_toml(scn))}</pre>", "</body></html>"]
    return "\n".join(p for p in parts if p) + "\n"


def write_report(res: ResultData, path_or_buffer, *, extra_sections: Iterable[tuple[str, str]] = (),
                 **options) -> int:
    """Write ``report_html(res, extra_sections, **options)`` (UTF-8) to a path or a file object
    (a text buffer gets the text, any other the bytes); returns the bytes written."""
    text = report_html(res, extra_sections, **options)
    data = text.encode("utf-8")
    if isinstance(path_or_buffer, (str, Path)):
        Path(path_or_buffer).write_bytes(data)
    elif isinstance(path_or_buffer, io.TextIOBase):
        path_or_buffer.write(text)
    else:
        path_or_buffer.write(data)
    return len(data)
