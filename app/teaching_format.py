"""The Teaching panel's building blocks: numbers as text and the HTML fragments the sections are
made of (paragraphs, lists, monospace equation blocks, small tables).

viser 1.1.1's markdown and HTML have no KaTeX: equations are Unicode text in monospace blocks.
Untrusted names (targets, sensors, modes from an uploaded scenario) go through ``name``
(``app.text.html_text``); every other string here is the project's own.
"""
from __future__ import annotations

import math

import numpy as np

from .text import html_text

EQ_STYLE = "font-family:monospace;font-size:12px;margin:4px 0 4px 8px;white-space:pre-wrap"
PANEL_STYLE = "font-size:13px;line-height:1.35"
LIST_STYLE = "margin:2px 0 4px 0;padding-left:18px"
_CELL = "padding:1px 6px;text-align:right;white-space:nowrap"
_FIRST = "padding:1px 6px;text-align:left;white-space:nowrap"
_HEAD = "padding:1px 6px;text-align:left;border-bottom:1px solid #999"

BIAS_DISPLAY_SCALE = np.array([1.0, 1.0, 1.0, 1.0, 1e3])
"""SI -> display units of the bias state (x_b, y_b, z_b, r_b m; theta_b mrad)."""
Z_DISPLAY_SCALE = np.array([1.0, 1e3])
"""SI -> display units of a fiducial's (r m, theta mrad)."""
BIAS_SYMBOLS = ("x_b", "y_b", "z_b", "r_b", "θ_b")
BIAS_UNITS = ("m", "m", "m", "m", "mrad")


def format_number(x: float, min_decimals: int = 0, significant: int = 3) -> str:
    """x to `significant` figures without exponent or trailing zeros, but at least
    `min_decimals` decimals: 6.0 -> '6', 500 -> '500', (2.0, 1) -> '2.0', 0.2814 -> '0.281'."""
    if not math.isfinite(x):
        return "–"
    if x == 0:
        decimals = min_decimals
    else:
        decimals = max(min_decimals, significant - 1 - math.floor(math.log10(abs(x))))
    text = f"{x:.{decimals}f}"
    if "." in text:
        whole, frac = text.split(".")
        frac = frac.rstrip("0").ljust(min_decimals, "0")
        text = whole + ("." + frac if frac else "")
    return "0" if text in ("-0", "-0.0") else text


def fixed(x: float, decimals: int = 2) -> str:
    """x with a fixed number of decimals and a sign column (for matrices): ' 0.12', '-3.40'."""
    return "–" if not math.isfinite(x) else f"{x:+.{decimals}f}".replace("+", " ")


def m(x: float) -> str:
    """A length in metres."""
    return f"{format_number(x)} m"


def s(x: float) -> str:
    """A time in seconds."""
    return f"{format_number(x)} s"


def mrad(x: float) -> str:
    """An angle given in mrad."""
    return f"{format_number(x, min_decimals=1)} mrad"


def rad(x: float) -> str:
    """An angle given in rad, shown in mrad."""
    return mrad(1e3 * x)


def km(x_m: float) -> str:
    """A distance given in metres, shown in km."""
    return f"{format_number(x_m / 1000.0)} km"


def eq(*lines: str) -> str:
    """A monospace block of equation lines."""
    return f'<div style="{EQ_STYLE}">' + "<br>".join(lines) + "</div>"


def ul(*items: str) -> str:
    return f'<ul style="{LIST_STYLE}">' + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def p(text: str) -> str:
    return f'<p style="margin:3px 0">{text}</p>'


def name(text) -> str:
    """An untrusted name (target, sensor, mode) for the page."""
    return html_text(text, 80)


def vec(x: np.ndarray, decimals: int = 2) -> str:
    return "(" + ", ".join(fixed(v, decimals) for v in x) + ")"


def matrix(rows: np.ndarray, decimals: int = 3) -> list[str]:
    return ["[" + " ".join(fixed(v, decimals).rjust(decimals + 4) for v in row) + " ]" for row in rows]


def table(head: list[str], rows: list[list[str]]) -> str:
    """A small HTML table (cells already HTML); the first column left-aligned."""
    top = "".join(f'<th style="{_HEAD}">{c}</th>' for c in head)
    body = "".join("<tr>" + "".join(f'<td style="{_FIRST if i == 0 else _CELL}">{c}</td>' for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f'<table style="border-collapse:collapse;font-size:12px;margin:4px 0 4px 8px"><tr>{top}</tr>{body}</table>'
