"""The command line's argument parsers, shared by its commands (``core.commands.cli``,
``core.commands.plan``, ``core.commands.dwells`` and the dashboard's ``serve``): whole numbers
in a range, ``--set KEY=VALUE``, ``--outputs``, and the ``--out`` folder or file checked before
any computation. Each refusal is one line naming the flag, the value and what is allowed.

A module of its own because ``cli`` imports the commands: they cannot import ``cli``.
"""
from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path

from core.evaluation.files import check_outputs

__all__ = ["int_in_range", "setting", "outputs_list", "out_dir", "out_file", "MAX_SETTINGS", "MAX_SETTING_CHARS"]


def int_in_range(name: str, lo: int, hi: int, unit: str = "",
                 explain: Callable[[int], str] | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for the flag ``name``: a whole number in [lo, hi]. ``unit`` follows
    the range in the refusal (``" (cells per axis)"``); ``explain(v)``, when given, adds to the
    refusal of a whole number out of range (what it would have cost). argparse names the flag
    before the message (``argument --runs: 0: must be an integer in [1, 10000]``)."""
    allowed = f"must be an integer in [{lo}, {hi}]{unit}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {allowed}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v}: {allowed}" + (explain(v) if explain else ""))
        return v
    parse.__name__ = f"integer {name}"  # argparse names the type in some messages
    return parse


MAX_SETTINGS = 64
"""Most ``--set`` options one command takes."""
MAX_SETTING_CHARS = 4000
"""Longest ``--set KEY=VALUE`` (characters)."""


def setting(text: str) -> tuple[str, object]:
    """``--set KEY=VALUE``: a dotted scenario key path in file keys and units
    (``bias.range_sigma_m=9``, ``sensors[1].bearing_deg=170``, ``tracker.association=mht``) and a
    TOML value (a number, true / false, a quoted string, an array, an inline table); a bare word
    that is no TOML value is taken as a string. The key and the value are checked by
    ``scenario.with_overrides`` with the loader's one-line errors."""
    import tomllib

    if len(text) > MAX_SETTING_CHARS:
        raise argparse.ArgumentTypeError(f"--set: {len(text)} characters; at most {MAX_SETTING_CHARS}")
    key, eq, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not eq or not key or not value:
        raise argparse.ArgumentTypeError(f"--set {text!r}: expected KEY=VALUE, e.g. bias.range_sigma_m=9")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if value.replace("_", "").replace("-", "").replace(".", "").isalnum() and not value[0].isdigit():
            return key, value  # a bare word: a string
        raise argparse.ArgumentTypeError(f"--set {key}: {value[:60]!r} is not a TOML value "
                                         "(a number, true / false, \"a string\", [an, array])") from None


def outputs_list(text: str) -> tuple[str, ...]:
    """``--outputs summary,htle,png``: the files ``run`` writes (``evaluation.files.OUTPUTS``)."""
    try:
        return check_outputs(text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--outputs: {exc}") from None


def out_dir(text: str) -> Path:
    """The ``--out`` folder, checked before any computation and without creating anything:
    not empty, not an existing file, and writable -- the folder itself if it exists, else the
    nearest folder above it that does (a probe file is created there and removed at once)."""
    if not text or not text.strip():
        raise ValueError("--out '': give a folder to write into (it is created if missing)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {text}: exists and is not a folder")
    probe_dir = path.absolute()
    while not probe_dir.exists():
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise ValueError(f"--out {text}: {probe_dir} is not a folder, so it cannot be created")
    probe = probe_dir / f".gmti-bias-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        where = "" if probe_dir == path.absolute() else f" (in {probe_dir})"
        raise ValueError(f"--out {text}: cannot write there{where}: {exc.strerror or exc}") from None
    return path


def out_file(text: str, example: str) -> Path:
    """An ``--out`` file (``report``'s FILE.html, ``export-4607``'s FILE.4607), checked before
    any computation: not empty, not a folder, in a folder that exists (it is not created) and
    can be written. ``example``: the file name the refusals suggest (``report.html``)."""
    if not text or not text.strip():
        raise ValueError(f"--out '': give the file name, e.g. --out {example}")
    path = Path(text)
    if path.is_dir():
        raise ValueError(f"--out {text}: is a folder; give a file name in it, e.g. {path / example}")
    parent = path.absolute().parent
    if not parent.exists():
        raise ValueError(f"--out {text}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise ValueError(f"--out {text}: {parent} is not a folder")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"--out {text}: cannot write in {parent}")
    return path
