"""Untrusted text on the page: every string that came from a scenario file or an upload.

Scenario keys, values, file names and the names inside a scenario come from whoever uploads a
file and are shown in every connected page. They reach the page only through ``md_text``
(markdown: viser's markdown renders raw HTML), ``html_text`` (``add_html``) or as plain text
(dropdown options, notifications, scene labels: React / canvas text, never HTML), each on one
line (``one_line``).
"""
from __future__ import annotations

import html
import re
import unicodedata

from core import api

MAX_SHOWN_CHARS = 400
"""A message shown in the page is cut to this many characters (one line)."""
MAX_NAME_CHARS = 80
"""An uploaded file's name is cut to this many characters where it is shown."""

_BIDI_CONTROLS = dict.fromkeys([*range(0x202A, 0x202F), *range(0x2066, 0x206A)], " ")
_MD_ALWAYS = frozenset("\\`*[]|~")  # code, emphasis, links / images, table cells, strike-through
_MD_LINE_START = re.compile(r"(\d{1,9})([.)])|[#>+=-]")  # a list, heading, quote or rule starts a line


def one_line(text, limit: int | None = MAX_SHOWN_CHARS) -> str:
    """str(text) on one line: control, line-separator and bidi-override characters become
    spaces, runs of white space one space; cut to ``limit`` characters (with "…")."""
    s = str(text).translate(_BIDI_CONTROLS)
    s = "".join(" " if unicodedata.category(c) in ("Cc", "Zl", "Zp") else c for c in s)
    s = " ".join(s.split())
    if limit is not None and len(s) > limit:
        s = s[:max(limit - 1, 0)].rstrip() + "…"
    return s


def html_text(text, limit: int | None = None) -> str:
    """Untrusted text for an HTML context (``add_html``): one line, shown literally."""
    return html.escape(one_line(text, limit), quote=True)


def md_text(text, limit: int | None = None) -> str:
    """Untrusted text for markdown text (``add_markdown``, also inside its inline HTML and in
    table cells; not in an attribute): one line, shown literally.

    viser's markdown renders raw HTML, so "<" and "&" become entities (no tag, comment or
    entity survives); markdown's inline syntax is backslash-escaped (code, emphasis, links and
    images, table cells, strike-through; "_" unless inside a word, where it is inert, so that
    ``bias.range_tau_s`` stays as it is), and so is block syntax at the start.
    """
    s = one_line(text, limit)
    out = []
    for i, c in enumerate(s):
        if c == "&":
            out.append("&amp;")
        elif c == "<":
            out.append("&lt;")
        elif c in _MD_ALWAYS or (c == "_" and not (0 < i < len(s) - 1 and s[i - 1].isalnum()
                                                   and s[i + 1].isalnum())):
            out.append("\\" + c)
        else:
            out.append(c)
    md = "".join(out)
    m = _MD_LINE_START.match(md)
    if m is not None:
        cut = m.start(2) if m.group(2) else 0
        md = md[:cut] + "\\" + md[cut:]
    return md


def size_text(n_bytes: int) -> str:
    """A byte count for people: 512 B, 100.0 KiB, 60.0 MiB."""
    if n_bytes < 1024:
        return f"{n_bytes} B"
    for unit in ("KiB", "MiB", "GiB", "TiB"):
        n_bytes /= 1024.0
        if n_bytes < 1024 or unit == "TiB":
            return f"{n_bytes:.1f} {unit}"


def describe(exc: BaseException) -> str:
    """An exception in one line, without a traceback: its message (a ScenarioError / ValueError
    says what is wrong), else its type and message."""
    text = str(exc)
    if isinstance(exc, (api.ScenarioError, ValueError)) and not isinstance(exc, UnicodeError) and text:
        return one_line(text)
    if isinstance(exc, RecursionError):
        return "RecursionError: nested too deeply"
    return one_line(f"{type(exc).__name__}: {text}" if text else type(exc).__name__)
