"""The dashboard's report download: one self-contained HTML file of the shown result.

``report_html(view, teaching_markdown)`` gives the bytes of the file (``core.api.report_html``
with the teaching text as a section of its own); ``report_file_name(view)`` a file name for
it; ``teaching_markdown(fragment)`` turns the Teaching panel's HTML (``app.teaching``) into the
markdown-like text the report shows; ``map_edits(scn)`` lists what was edited on the map (static
movers added, moved or removed, orbits moved) against the file the scenario was loaded from, a
section of the report (the edited scenario itself is the report's Settings). The report is
drawn with matplotlib figures that use no pyplot state; it takes a few seconds (about 3.5 s
for the paper scenario's five modes), so a button's callback should build it outside the
dashboard's lock, from a View it already holds.
"""
from __future__ import annotations

import math
import re
from html.parser import HTMLParser
from pathlib import Path

from core import api

from .view import View

MAX_FILE_NAME_CHARS = 60
"""The scenario's name is cut to this many characters in the file name."""


def report_html(view: View, teaching_markdown: str, *, htle_target: str | None = None) -> bytes:
    """The report of a View's result as UTF-8 bytes: the table, the figures (the HTLE of
    ``htle_target``, default the paper's target; the biases and the map of the view's
    footprint mode), the teaching text as a section "Teaching" (shown as text: escaped,
    markdown paragraphs and lists rendered), the settings."""
    res = view.results
    sections = []
    if view.preview:
        sections.append(("About these numbers",
                         f"A quick preview on {res.runs} runs, shown while the full request was computing: "
                         "its intervals are wide and its orderings mostly unresolved."))
    if teaching_markdown and teaching_markdown.strip():
        sections.append(("Teaching", teaching_markdown))
    edits = map_edits(res.scenario)
    if edits:
        sections.append(("Edits on the map", f"Against {Path(res.scenario.source_path).name}, the scenario file the "
                                             "page loaded (the edited scenario is under Settings):\n\n"
                                             + "\n".join(f"- {e}" for e in edits)))
    mode = view.footprint_mode
    bias_mode = mode if any(m.name == mode and m.estimates_bias for m in res.est.modes) else None
    return api.report_html(res, sections, htle_target=htle_target, bias_mode=bias_mode).encode("utf-8")


def map_edits(scn) -> list[str]:
    """What differs in the static movers and orbits of ``scn`` from the scenario file it was
    loaded from (``scn.source_path``; none when that is not a readable file, as for an upload)."""
    path = Path(scn.source_path or "")
    try:
        original = api.load_scenario(path) if path.is_file() else None
    except Exception:  # noqa: BLE001 - the file changed or went since: nothing to compare with
        original = None
    return [] if original is None else scenario_edits(original, scn)


def scenario_edits(original, edited) -> list[str]:
    """One line per static mover added, removed or moved, and per orbit moved (bearing or
    stand-off), from ``original`` to ``edited`` (names are the files': the report escapes them)."""
    def where(s):
        return f"({s.east_m / 1000.0:.2f}, {s.north_m / 1000.0:.2f}) km"

    old = {s.name: s for s in original.static_movers}
    used = {s.name for s in edited.static_movers[:edited.fiducials.static_movers_used]}
    lines = []
    for s in edited.static_movers:
        role = "a fiducial of the estimator" if s.name in used else "not a fiducial"
        if s.name not in old:
            lines.append(f"added static mover {s.name} at {where(s)} ({role})")
        elif (s.east_m, s.north_m) != (old[s.name].east_m, old[s.name].north_m):
            lines.append(f"moved static mover {s.name} from {where(old[s.name])} to {where(s)} ({role})")
    kept = {s.name for s in edited.static_movers}
    lines += [f"removed static mover {name} (was at {where(s)})" for name, s in old.items() if name not in kept]
    before = {s.name: s for s in original.sensors}
    for s in edited.sensors:
        o = before.get(s.name)
        if o is not None and (o.bearing_rad, o.standoff_m) != (s.bearing_rad, s.standoff_m):
            lines.append(f"moved {s.name}'s orbit: bearing {math.degrees(o.bearing_rad) % 360:.1f}° to "
                         f"{math.degrees(s.bearing_rad) % 360:.1f}°, stand-off {o.standoff_m / 1000.0:.1f} km to "
                         f"{s.standoff_m / 1000.0:.1f} km")
    return lines


def report_file_name(view: View) -> str:
    """``gmti-bias-report-<scenario>-<runs>runs.html``, the scenario's name reduced to letters,
    digits, "-" and "_" (it comes from a file anyone may upload)."""
    name = re.sub(r"[^A-Za-z0-9_-]+", "-", view.results.scenario.info.name).strip("-")[:MAX_FILE_NAME_CHARS]
    return f"gmti-bias-report-{name or 'scenario'}-{view.results.runs}runs.html"


class _TextOf(HTMLParser):
    """HTML to the report's markdown-like text: headings as "#### ", paragraphs apart, list
    items as "- ", monospace blocks (the equations) fenced, <code> as `code`, <b> as **bold**,
    subscripts and superscripts as in TeX (H<sub>b</sub> as H_b, e<sup>-t/τ</sup> as e^{-t/τ})."""

    _HEADINGS = {"h1": 1, "h2": 2, "h3": 3, "h4": 4, "h5": 5, "h6": 6}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.blocks: list[str] = []
        self.line: list[str] = []
        self.fenced = 0  # depth inside a monospace block
        self.scripts: list[tuple[str, int]] = []  # open <sub> / <sup>: (tag, where its text starts)

    def _end_block(self, prefix: str = ""):
        text = "".join(self.line)
        self.line = []
        text = text if self.fenced else " ".join(text.split())
        if text.strip():
            self.blocks.append(prefix + text)

    def handle_starttag(self, tag, attrs):
        style = dict(attrs).get("style") or ""
        if tag == "pre" or (tag == "div" and "monospace" in style):
            self._end_block()
            self.fenced += 1
        elif tag in self._HEADINGS or tag in ("p", "li", "div", "ul", "ol"):
            self._end_block()
        elif tag in ("sub", "sup"):
            self.scripts.append((tag, len(self.line)))
        elif tag == "br":
            self.line.append("\n" if self.fenced else " ")
        elif tag == "code" and not self.fenced:
            self.line.append("`")
        elif tag in ("b", "strong") and not self.fenced:
            self.line.append("**")

    def handle_endtag(self, tag):
        if tag in ("sub", "sup") and self.scripts and self.scripts[-1][0] == tag:
            _, start = self.scripts.pop()
            inner = "".join(self.line[start:])
            mark = "_" if tag == "sub" else "^"
            self.line[start:] = [mark + (inner if len(inner) == 1 else "{" + inner + "}")]
        elif tag == "pre" or (tag == "div" and self.fenced):
            text = "".join(self.line).strip("\n")
            self.line = []
            if text.strip():
                self.blocks.append("```\n" + text + "\n```")
            self.fenced = max(self.fenced - 1, 0)
        elif tag in self._HEADINGS:
            self._end_block("#" * self._HEADINGS[tag] + " ")
        elif tag == "li":
            self._end_block("- ")
        elif tag in ("p", "div", "ul", "ol"):
            self._end_block()
        elif tag == "code" and not self.fenced:
            self.line.append("`")
        elif tag in ("b", "strong") and not self.fenced:
            self.line.append("**")

    def handle_data(self, data):
        self.line.append(data)


def teaching_markdown(fragment: str) -> str:
    """The Teaching panel's HTML fragment as the report's text (list items of one list kept
    together, blocks apart)."""
    parser = _TextOf()
    parser.feed(fragment or "")
    parser.close()
    parser._end_block()
    out: list[str] = []
    for i, block in enumerate(parser.blocks):
        if i:
            out.append("\n" if block.startswith("- ") and parser.blocks[i - 1].startswith("- ") else "\n\n")
        out.append(block)
    return "".join(out)
