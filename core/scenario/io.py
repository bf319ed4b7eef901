"""Scenario files read and written: TOML text with the loader's limits (``read_toml``,
``read_bounded``), a mapping in file units to a validated ``Scenario`` (``parse_scenario``,
``loads_scenario``, ``load_scenario``), back to file units (``scenario_to_dict``,
``scenario_to_toml``), overrides by dotted key path (``with_overrides``) and the KeySpec of such
a path (``key_spec``)."""

from __future__ import annotations

import dataclasses
import difflib
import os
import re
import tomllib
from typing import Any

from core.budget import check_counts
from core.errors import ScenarioError, cut
from core.errors import show_value as _show
from core.scenario.keys import KeySpec, _has_default, _specs, _to_file, _to_si
from core.scenario.schema import Scenario

#: Largest scenario file (bytes): the largest shipped one, scenarios/dense_grid.toml, is 100 KB.
MAX_SCENARIO_BYTES = 4 * 2**20
#: Deepest nesting of tables and arrays in a file (a target's legs are 4 deep).
MAX_NESTING_DEPTH = 8
#: Most characters of a key name.
MAX_KEY_CHARS = 100


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _parse_table(cls: type, data: Any, where: str, src: str, base_dir: str, **extra: Any):
    """File-unit mapping -> dataclass ``cls``, validating every key on the way."""
    if not isinstance(data, dict):
        raise ScenarioError(
            f"{src}: {where or '<top>'} = {_show(data)}: must be a table", source=src, key=where
        )
    specs = {spec.key: (f, spec) for f, spec in _specs(cls)}
    for key in data:
        if key not in specs:
            if len(str(key)) > MAX_KEY_CHARS:
                path = _join(where, _show(str(key)))
                raise ScenarioError(f"{src}: {path}: unknown key of {len(str(key))} characters (allowed: "
                                    + _allowed_keys(specs) + ")", source=src, key=path)
            path = _join(where, str(key))
            close = difflib.get_close_matches(str(key), list(specs), n=1, cutoff=0.6)
            hint = (
                f"did you mean {close[0]!r}?" if close else "allowed: " + _allowed_keys(specs)
            )
            raise ScenarioError(f"{src}: {path}: unknown key ({hint})", source=src, key=path)
    kwargs: dict[str, Any] = dict(extra)
    for key, (f, spec) in specs.items():
        path = _join(where, key)
        if key not in data:
            if _has_default(f):
                continue
            raise ScenarioError(
                f"{src}: missing key {path}{spec.missing_text()}", source=src, key=path
            )
        kwargs[f.name] = _parse_value(spec, data[key], path, src, base_dir)
    return cls(**kwargs)


ALLOWED_KEYS_CHARS = 300
"""The longest list of a table's keys an unknown-key message shows: a one-line message stays
within 500 characters however many keys the table has (the [tracker] table has 25)."""


def _allowed_keys(specs) -> str:
    """A table's keys, comma-separated, cut after ``ALLOWED_KEYS_CHARS`` characters with the count
    of the rest and where they are all listed."""
    keys = list(specs)
    text = ", ".join(keys)
    if len(text) <= ALLOWED_KEYS_CHARS:
        return text
    shown, n = [], 0
    for k in keys:
        if n + len(k) + 2 > ALLOWED_KEYS_CHARS:
            break
        shown.append(k)
        n += len(k) + 2
    return ", ".join(shown) + f", and {len(keys) - len(shown)} more (scenarios/paper_eds1.toml lists every key)"


def _parse_value(spec: KeySpec, value: Any, path: str, src: str, base_dir: str) -> Any:
    if spec.kind == "table":
        return _parse_table(spec.cls, value, path, src, base_dir)
    if spec.kind == "array":
        if not isinstance(value, list):
            raise ScenarioError(
                f"{src}: {path} = {_show(value)}: must be an array of tables",
                source=src, key=path,
            )
        if len(value) < spec.min_len:
            raise ScenarioError(
                f"{src}: {path} = {_show(value)}: must have at least {spec.min_len} "
                f"entr{'y' if spec.min_len == 1 else 'ies'}",
                source=src, key=path,
            )
        return tuple(
            _parse_table(spec.cls, item, f"{path}[{i}]", src, base_dir)
            for i, item in enumerate(value)
        )
    problem = spec.problem(value)
    if problem:
        raise ScenarioError(f"{src}: {path} = {_show(value)}: {problem}", source=src, key=path)
    if spec.kind == "float":
        si = _to_si(value, spec)
        if si == 0.0 and value != 0 and spec.lo is not None and spec.lo_open and spec.lo >= 0:
            raise ScenarioError(f"{src}: {path} = {_show(value)}: too small: it is 0 in {spec.si_unit} "
                                f"({spec.range_text()})", source=src, key=path)
        return si
    if spec.kind == "path" and value:
        return os.path.normpath(os.path.join(base_dir, os.path.expanduser(value)))
    return value


def parse_scenario(
    data: dict, source: str = "<dict>", *, base_dir: str | os.PathLike | None = None
) -> Scenario:
    """A scenario from a mapping in file units (what ``tomllib`` gives for a file).

    Parameters
    ----------
    data
        Tables and arrays as in a scenario file; keys carry file units.
    source
        Name of where ``data`` came from; starts every error message.
    base_dir
        Folder that relative paths (terrain.path) are resolved against; default the
        current directory.

    Raises
    ------
    ScenarioError
        On the first unknown key, missing key, wrong type or value out of range.
    """
    base = os.path.abspath(os.fspath(base_dir) if base_dir is not None else os.getcwd())
    if isinstance(data, dict):  # the counts first: each entry's checks cost ~0.1 ms
        n = {k: len(v) if isinstance(v, list) else 0 for k in ("sensors", "static_movers", "targets")
             for v in [data.get(k)]}
        check_counts(source, n["sensors"], n["static_movers"], n["targets"])
    return _parse_table(Scenario, data, "", source, base, source_path=source)


def _nesting_problem(data: Any) -> str | None:
    """The key path of the first value nested deeper than MAX_NESTING_DEPTH, or None
    (walked with an explicit stack: no recursion on hostile input)."""
    stack = [(data, "", 0)]
    while stack:
        node, where, depth = stack.pop()
        if depth > MAX_NESTING_DEPTH:
            return where or "<top>"
        if isinstance(node, dict):
            stack.extend((v, _join(where, _show(str(k)) if len(str(k)) > 60 else str(k)), depth + 1)
                         for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(node))
    return None


def _big_integer_line(text: str) -> int | None:
    m = re.search(r"\d{4000,}", text)
    return None if m is None else text.count("\n", 0, m.start()) + 1


def read_toml(content: str | bytes, source: str) -> dict:
    """The mapping of a scenario file's text, with the loader's limits on size and nesting;
    every failure is a one-line ScenarioError naming ``source`` (and the key or line)."""
    if len(content) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{source}: {len(content)} bytes: a scenario file may have at most "
                            f"{MAX_SCENARIO_BYTES} bytes ({MAX_SCENARIO_BYTES // 2**20} MiB)", source=source)
    if isinstance(content, bytes):
        try:
            content = content.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"{source}: not valid TOML: not UTF-8 ({exc.reason} at byte {exc.start})",
                                source=source) from None
    try:
        data = tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}", source=source) from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML here: tables or arrays nested too deeply "
                            f"(a scenario file nests at most {MAX_NESTING_DEPTH} deep)", source=source) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        line = _big_integer_line(content)
        where = f" (line {line}: an integer of more than 4000 digits)" if line else ""
        raise ScenarioError(f"{source}: not valid TOML{where}: {' '.join(str(exc).split())[:200]}",
                            source=source) from None
    deep = _nesting_problem(data)
    if deep is not None:
        raise ScenarioError(f"{source}: {deep}: nested deeper than {MAX_NESTING_DEPTH} tables or arrays "
                            "(a scenario file has at most 4)", source=source, key=deep)
    return data


def loads_scenario(content: str | bytes, source: str = "<text>", *, base_dir: str | os.PathLike | None = None
                   ) -> Scenario:
    """A validated scenario from a file's text (e.g. an upload); relative paths resolve
    against ``base_dir`` (default the current folder)."""
    source = cut(source) if len(source) > 200 else source
    return _checked(parse_scenario(read_toml(content, source), source, base_dir=base_dir))


def _checked(scn: Scenario) -> Scenario:
    """The scenario, once its resource budget (``core.budget.check_scenario``: terrain posts,
    dwells, targets, roads, false reports, one run's memory) fits."""
    from core.budget import check_scenario

    check_scenario(scn)
    return scn


def read_bounded(path: str | os.PathLike, max_bytes: int, kind: str = "scenario") -> bytes:
    """The bytes of a ``kind`` file (scenario, sweep) of at most ``max_bytes``, refused before it
    is read when larger; every failure a one-line ScenarioError naming the file."""
    src = os.fspath(path)
    try:
        size = os.path.getsize(src)
        if size > max_bytes:
            raise ScenarioError(f"{src}: {size} bytes: a {kind} file may have at most {max_bytes} "
                                f"bytes ({max_bytes // 2**20} MiB)", source=src)
        with open(src, "rb") as fh:
            return fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ScenarioError(f"{src}: no such {kind} file", source=src) from None
    except IsADirectoryError:
        raise ScenarioError(f"{src}: is a directory, not a {kind} file", source=src) from None
    except OSError as exc:
        raise ScenarioError(f"{src}: cannot read ({exc.strerror or exc})", source=src) from None


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario TOML file; see the module docstring."""
    src = os.fspath(path)
    content = read_bounded(src, MAX_SCENARIO_BYTES)
    return _checked(parse_scenario(read_toml(content, src), src, base_dir=os.path.dirname(os.path.abspath(src))))


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------


def _to_dict(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f, spec in _specs(type(obj)):
        value = getattr(obj, f.name)
        if spec.kind == "table":
            out[spec.key] = _to_dict(value)
        elif spec.kind == "array":
            out[spec.key] = [_to_dict(item) for item in value]
        elif spec.kind == "float":
            out[spec.key] = _to_file(value, spec)
        else:
            out[spec.key] = value
    return out


def scenario_to_dict(scn: Scenario) -> dict[str, Any]:
    """The scenario in file units: the mapping ``parse_scenario`` accepts.

    Every key is present, optional ones included; terrain.path is absolute.
    """
    return _to_dict(scn)


def _toml_str(text: str) -> str:
    out = ['"']
    escapes = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r",
               "\b": "\\b", "\f": "\\f"}
    for ch in text:
        if ch in escapes:
            out.append(escapes[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # finite: validated; repr is valid TOML and round-trips
    if isinstance(value, str):
        return _toml_str(value)
    raise TypeError(f"cannot write {value!r} as a TOML value")


def _leaf_lines(obj: Any) -> list[str]:
    """``key = value  # doc (unit)`` lines of a table; nested arrays as inline tables."""
    lines = []
    for f, spec in _specs(type(obj)):
        value = getattr(obj, f.name)
        if spec.kind == "array":
            lines.append(f"{spec.key} = [")
            for item in value:
                cells = ", ".join(f"{k} = {_toml_value(v)}" for k, v in _to_dict(item).items())
                lines.append(f"  {{ {cells} }},")
            lines.append("]")
            continue
        if spec.kind == "table":
            raise AssertionError("tables nested in tables are not part of the format")
        file_value = _to_file(value, spec) if spec.kind == "float" else value
        unit = f" ({spec.unit})" if spec.unit else ""
        lines.append(f"{spec.key} = {_toml_value(file_value)}  # {spec.doc}{unit}")
    return lines


def scenario_to_toml(scn: Scenario) -> str:
    """The scenario as a TOML file in file units; ``load`` of it gives back ``scn``.

    Floats are written as the shortest number that converts back to exactly the same
    internal value, so 188 deg is written ``188.0``. Empty arrays are left out (an
    absent array is empty).
    """
    lines = [f"# Scenario written by core.scenario (read from {scn.source_path or 'memory'})."]
    for f, spec in _specs(Scenario):
        value = getattr(scn, f.name)
        if spec.kind == "table":
            lines += ["", f"[{spec.key}]", *_leaf_lines(value)]
        else:
            for item in value:
                lines += ["", f"[[{spec.key}]]", *_leaf_lines(item)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# Overrides (dashboard sliders, CLI)
# --------------------------------------------------------------------------------------

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")


def _split_key(dotted: str, src: str) -> list[str | int]:
    """``"targets[1].legs[0].speed_mps"`` -> ``["targets", 1, "legs", 0, "speed_mps"]``."""
    steps: list[str | int] = []
    for part in dotted.split("."):
        m = _STEP.fullmatch(part)
        if m is None:
            raise ScenarioError(
                f"{src}: {dotted!r}: not a key path (like 'bias.range_sigma_m' or "
                "'sensors[0].speed_mps')",
                source=src, key=dotted,
            )
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return steps


def _fmt_steps(steps: list[str | int]) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def with_overrides(scn: Scenario, /, **overrides: Any) -> Scenario:
    """A new, validated scenario with some values replaced.

    Keys are dotted key paths with FILE keys and units, values in file units::

        with_overrides(scn, **{"bias.range_sigma_m": 3.0,
                               "noise.azimuth_sigma_mrad": 1.0,
                               "sensors[1].bearing_deg": 170.0,
                               "targets[0].legs[2].speed_mps": 5.0})

    A whole table or array may be replaced too (``"targets": [...]``). Raises
    ``ScenarioError`` (source ``"<source_path> + overrides"``) for an unknown key path or
    a value the loader would refuse, including cross-field rules.
    """
    src = f"{scn.source_path or '<Scenario>'} + overrides"
    data = scenario_to_dict(scn)
    for dotted, value in overrides.items():
        steps = _split_key(dotted, src)
        node: Any = data
        for depth, step in enumerate(steps):
            here = _fmt_steps(steps[: depth + 1])
            last = depth == len(steps) - 1
            if isinstance(step, int):
                if not isinstance(node, list) or not 0 <= step < len(node):
                    n = len(node) if isinstance(node, list) else 0
                    raise ScenarioError(
                        f"{src}: {here}: no such entry ({_fmt_steps(steps[:depth])} has {n})",
                        source=src, key=here,
                    )
            else:
                if not isinstance(node, dict) or step not in node:
                    allowed = list(node) if isinstance(node, dict) else []
                    close = difflib.get_close_matches(step, allowed, n=1, cutoff=0.6)
                    if close:
                        hint = f"did you mean {close[0]!r}?"
                    elif isinstance(node, list):
                        hint = "an array: give an index like [0]"
                    else:
                        hint = "allowed: " + _allowed_keys(allowed)
                    raise ScenarioError(
                        f"{src}: {here}: unknown key ({hint})", source=src, key=here
                    )
            if last:
                node[step] = value
            else:
                node = node[step]
    # terrain.path is already absolute in ``data``; a relative override resolves against
    # the folder of the scenario file, as in the file itself.
    base = os.path.dirname(os.path.abspath(scn.source_path)) if scn.source_path else None
    new = parse_scenario(data, src, base_dir=base)
    return dataclasses.replace(new, source_path=scn.source_path)


def key_spec(dotted: str) -> KeySpec:
    """The KeySpec of a dotted file key path, e.g. for a slider's range and unit.

    Array indices are optional: ``"sensors[0].speed_mps"`` and ``"sensors.speed_mps"``
    give the same KeySpec.
    """
    cls: type = Scenario
    spec: KeySpec | None = None
    for step in _split_key(dotted, "key_spec"):
        if isinstance(step, int):
            continue
        if cls is None:
            raise KeyError(dotted)
        by_key = {s.key: s for _, s in _specs(cls)}
        if step not in by_key:
            raise KeyError(dotted)
        spec = by_key[step]
        cls = spec.cls
    if spec is None:
        raise KeyError(dotted)
    return spec
