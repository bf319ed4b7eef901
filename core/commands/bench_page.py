"""``gmti-bias bench --docs-page FILE.md``: the bench's figures as the site's Markdown fragment
(docs/generated/bench.md, included by docs/speed.md), headed by the command that gives them
again and the machine and load they were measured on.

The figures are the bench's own printed lines, one bullet each (a line the bench indents is a
sub-bullet of the one before): the page says what the bench printed, nothing is retyped.
"""
from __future__ import annotations

import contextlib
import io
import os
import platform
import sys
from pathlib import Path


class _Tee(io.TextIOBase):
    """A text stream that writes to ``echo`` and keeps a copy."""

    def __init__(self, echo):
        self.echo, self.copy = echo, io.StringIO()

    def write(self, s: str) -> int:
        self.echo.write(s)
        return self.copy.write(s)

    def flush(self) -> None:
        self.echo.flush()


def _processor() -> str:
    """The processor's model name (/proc/cpuinfo; else ``platform.processor()``) and core count."""
    name = platform.processor() or "unknown processor"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def _load() -> str:
    try:
        return "/".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - no load average on this system
        return "unknown"


def run_with_page(fn, page: str | Path, command: str):
    """fn() with its printed lines also written to ``page`` as Markdown (``bench_markdown``);
    returns fn's result. The page is written only when fn returns."""
    load_before = _load()
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        result = fn()
    Path(page).write_text(bench_markdown(tee.copy.getvalue(), command, _processor(), load_before, _load()))
    print(f"wrote {page}")
    return result


def bench_markdown(text: str, command: str, processor: str, load_before: str, load_after: str) -> str:
    """The page: a header line naming the command, the processor and the load averages (1, 5,
    15 min) before and after, then one bullet per printed line (two leading spaces: a sub-bullet)."""
    out = [f"*Written by `{command}` on {processor}; load average (1/5/15 min) {load_before} before, "
           f"{load_after} after. Measure again with the same command; wall times grow with the load, "
           "which is why the bench prints CPU time beside several of them.*", ""]
    for line in text.splitlines():
        if not line.strip():
            continue
        indent = "    " if line.startswith("  ") else ""
        out.append(f"{indent}- {_escape(line.strip())}")
    return "\n".join(out) + "\n"


def _escape(line: str) -> str:
    """A printed line as Markdown text: characters Markdown would read as markup escaped."""
    for ch in "\\`*_[]<>|":
        line = line.replace(ch, "\\" + ch)
    return line
