"""Seeded fuzz cases of scenario files, and a worker process that feeds them to the loader.

``mutated_scenarios(rng, n)`` gives ``n`` ``(label, bytes)`` pairs made from the shipped
scenarios (``scenarios/paper_eds1.toml``, ``scenarios/paper_eds1_clutter.toml``): parsed
with tomllib, mutated as a dict and written back with the small TOML writer below, or
edited as text / bytes. A label reads ``<base>/<category>/<what>``, e.g.
``eds1/range/bias.range_tau_s:lo-`` (just below the key's lower bound); the categories:

==========  =====================================================================
file        empty, truncated, binary garbage, non-UTF-8, BOM, NUL, huge file ...
struct      deep nesting, arrays / tables of the wrong shape, duplicate keys ...
delete      a key or a whole table deleted
unknown     an unknown key (plain, HTML, 1 MB long) in a table or at the top
type        a value of the wrong TOML type (string, bool, array, table, datetime)
range       boundary values: exactly on, just inside, just outside each bound
nonfinite   nan, inf, -inf
huge        1e300, 1e-300, 5e-324, 400- and 5000-digit integers, huge hex integers
string      1 MB, HTML, control characters, near-miss choices, empty strings
dup         duplicate names across sensors, static movers and targets
extreme     valid but extreme settings (tiny post spacing, dense clutter, ...)
==========  =====================================================================

The same ``rng`` seed gives the same cases, byte for byte. Always included (when ``n`` is
large enough): the special cases (``special_recipes``), every case of ``extreme_cases``, and
for every key of ``paper_eds1.toml`` (first array entries) the values just inside its bounds
and 5e-324; the rest is drawn from the per-key mutations of both files.

Run as a script (``python tests/fuzz_scenarios.py --worker MANIFEST START``) it is the
worker of ``tests/test_fuzz_scenarios.py``: it reads the cases named in the JSON manifest
from START on, and for each writes one JSON line on its standard output saying what
``core.api.parse_scenario_text`` / ``prepare`` / ``run`` did (under ``RLIMIT_AS``), so that
the test can kill it when a case hangs and start a new one on the next case.
"""
from __future__ import annotations

import copy
import datetime
import json
import math
import os
import random
import re
import sys
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "scenarios"
BASES = {"eds1": "paper_eds1.toml", "clutter": "paper_eds1_clutter.toml"}

#: Modes of the cheap runs of accepted scenarios.
RUN_MODES = ("no_bias", "surveyed")
#: Longest one-line error message accepted (characters).
MAX_MESSAGE = 500
#: Columns of ``Results.summary()`` filled on the ``all_movers`` rows only (NaN elsewhere).
AGGREGATE_ONLY = ("track_purity", "gospa_m", "ospa_m", "identity_switches", "false_tracks",
                  "missed_share", "fiducials_from_false_tracks", "dropped_tracks")
#: The interval of ``rms_htle_m`` over the runs: empty where it is, and with one run.
INTERVAL_COLUMNS = ("rms_htle_lo_m", "rms_htle_hi_m")
#: Empty where undefined (README): the bound where the information set holds no report of the
#: target (never detected; static movers in the movers-only set), the NEES shares where the mode
#: has no such NEES (no movers; a mode that estimates nothing) and off the all_movers rows.
MAY_BE_UNDEFINED = ("pcrlb_m", "track_nees_in_band", "track_position_nees_in_band", "bias_nees_in_band")


# --------------------------------------------------------------------------------------
# A small TOML writer
# --------------------------------------------------------------------------------------


class Raw(str):
    """A value written verbatim (numbers tomllib cannot give back, datetimes, deep nests)."""


_BARE = re.compile(r"[A-Za-z0-9_-]+")


def toml_str(text: str) -> str:
    out = ['"']
    esc = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r", "\b": "\\b", "\f": "\\f"}
    for ch in text:
        if ch in esc:
            out.append(esc[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def toml_key(key: str) -> str:
    return key if _BARE.fullmatch(key) else toml_str(key)


def toml_value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return toml_str(v)
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r}")


def _is_aot(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def toml_dumps(doc: dict) -> str:
    """``doc`` as TOML: top-level scalars first, then ``[tables]`` and ``[[arrays]]``;
    anything deeper inline."""
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in doc.items()
             if not (isinstance(v, dict) and not isinstance(v, Raw)) and not _is_aot(v)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{toml_key(k)}]"] + [f"{toml_key(a)} = {toml_value(b)}" for a, b in v.items()]
        elif _is_aot(v):
            for item in v:
                lines += ["", f"[[{toml_key(k)}]]"] + [f"{toml_key(a)} = {toml_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# Dict helpers
# --------------------------------------------------------------------------------------

Step = str | int


def load_bases() -> dict[str, tuple[bytes, dict]]:
    out = {}
    for name, fname in BASES.items():
        raw = (SCENARIO_DIR / fname).read_bytes()
        out[name] = (raw, tomllib.loads(raw.decode("utf-8")))
    return out


def fmt_path(steps: list[Step]) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def leaf_paths(doc: Any, prefix: list[Step] | None = None) -> Iterator[list[Step]]:
    """Paths of every scalar in a parsed scenario, arrays of tables entered."""
    prefix = prefix or []
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from leaf_paths(v, prefix + [k])
    elif _is_aot(doc):
        for i, item in enumerate(doc):
            yield from leaf_paths(item, prefix + [i])
    else:
        yield prefix


def container_paths(doc: Any, prefix: list[Step] | None = None) -> Iterator[list[Step]]:
    """Paths of every table (top-level tables, array entries, legs)."""
    prefix = prefix or []
    if isinstance(doc, dict):
        if prefix:
            yield prefix
        for k, v in doc.items():
            yield from container_paths(v, prefix + [k])
    elif _is_aot(doc):
        for i, item in enumerate(doc):
            yield from container_paths(item, prefix + [i])


def get_in(doc: Any, steps: list[Step]) -> Any:
    for s in steps:
        doc = doc[s]
    return doc


def set_in(doc: Any, steps: list[Step], value: Any) -> None:
    get_in(doc, steps[:-1])[steps[-1]] = value


def del_in(doc: Any, steps: list[Step]) -> None:
    del get_in(doc, steps[:-1])[steps[-1]]


def spec_of(steps: list[Step]):
    from core.scenario import key_spec

    try:
        return key_spec(fmt_path(steps))
    except KeyError:
        return None


# --------------------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------------------

MB = 1 << 20
HTML = "<script>alert('x')</script><b onmouseover=\"alert(1)\">&amp;&lt;</b>"
DIGITS_5000 = Raw("1" * 5000)
DIGITS_400 = Raw("9" * 400)
NEG_DIGITS_400 = Raw("-" + "9" * 400)
HEX_HUGE = Raw("0x" + "f" * 5000)
DATETIME = Raw("1979-05-27T07:32:00Z")


def nested_inline(depth: int, leaf: str = "1") -> Raw:
    return Raw("{a = " * depth + leaf + "}" * depth)


def nested_array(depth: int, leaf: str = "1") -> Raw:
    return Raw("[" * depth + leaf + "]" * depth)


def _nudge(x: float, toward: float) -> float:
    return math.nextafter(float(x), toward)


def bound_values(spec) -> list[tuple[str, Any]]:
    """(what, value) on, just inside and just outside each bound of a numeric KeySpec."""
    out: list[tuple[str, Any]] = []
    is_int = spec.kind == "int"
    for side, b in (("lo", spec.lo), ("hi", spec.hi)):
        if b is None:
            if is_int and side == "hi":
                out += [("2**63", 2**63), ("2**64", 2**64), ("10**4000", Raw("1" + "0" * 4000))]
            continue
        sign = -1 if side == "lo" else 1
        if is_int:
            b = int(b)
            out += [(f"{side}", b), (f"{side}+" if side == "lo" else f"{side}-", b - sign),
                    (f"{side}" + ("-" if side == "lo" else "+"), b + sign)]
            continue
        outward = -math.inf if side == "lo" else math.inf
        out += [
            (f"{side}", float(b)),
            (f"{side}_int", int(b)) if float(b).is_integer() and abs(b) < 1e15 else (f"{side}_exact", float(b)),
            (f"{side}" + ("-" if side == "lo" else "+"), _nudge(b, outward)),
            (f"{side}" + ("+" if side == "lo" else "-"), _nudge(b, -outward)),
            (f"{side}_rel", float(b) * (1 - sign * 1e-12) if b else -sign * 1e-12),
        ]
    return out


def value_mutations(spec, v0: Any) -> list[tuple[str, str, Any]]:
    """(category, what, new value) for one leaf."""
    out: list[tuple[str, str, Any]] = []
    if spec is None:
        return out
    if spec.kind in ("float", "int"):
        out += [("type", "str", str(v0)), ("type", "bool", True), ("type", "array", [v0, v0]),
                ("type", "table", {"value": v0}), ("type", "datetime", DATETIME), ("type", "empty_str", "")]
        if spec.kind == "int":
            out += [("type", "float", float(v0) + 0.5), ("type", "float_integral", float(v0))]
        else:
            out += [("type", "int", int(v0))]
        out += [("nonfinite", "nan", math.nan), ("nonfinite", "inf", math.inf), ("nonfinite", "-inf", -math.inf)]
        out += [("huge", "1e300", 1e300), ("huge", "-1e300", -1e300), ("huge", "1e-300", 1e-300),
                ("huge", "-1e-300", -1e-300), ("huge", "5e-324", 5e-324), ("huge", "-0.0", -0.0), ("huge", "0", 0),
                ("huge", "5000digits", DIGITS_5000), ("huge", "400digits", DIGITS_400),
                ("huge", "-400digits", NEG_DIGITS_400), ("huge", "hex5000", HEX_HUGE),
                ("huge", "1.(1e5 zeros)", Raw("1." + "0" * 100_000))]
        out += [("range", what, val) for what, val in bound_values(spec)]
    elif spec.kind in ("str", "path"):
        out += [("type", "int", 5), ("type", "float", 1.5), ("type", "bool", False), ("type", "array", [v0]),
                ("type", "table", {"name": v0}), ("type", "datetime", DATETIME)]
        out += [("string", "empty", ""), ("string", "html", HTML), ("string", "1MB", "x" * MB),
                ("string", "ctrl", "a\u0000b\u0007\u001b[31mc\u202e"), ("string", "unicode", "名前-\U0001F680-é"),
                ("string", "newline", "line1\nline2"), ("string", "spaces", "   ")]
        if spec.choices:
            c = spec.choices[0]
            out += [("string", "upper", c.upper()), ("string", "padded", f" {c} "), ("string", "typo", c[:-1])]
    return out


# --------------------------------------------------------------------------------------
# The cases
# --------------------------------------------------------------------------------------

Recipe = tuple[str, Callable[[], bytes]]


def _dumped(doc: dict) -> bytes:
    return toml_dumps(doc).encode("utf-8")


def _with(doc: dict, edits: list[tuple[list[Step], Any]], deletes: list[list[Step]] = ()) -> bytes:
    d = copy.deepcopy(doc)
    for steps, value in edits:
        set_in(d, steps, value)
    for steps in deletes:
        del_in(d, steps)
    return _dumped(d)


def per_key_recipes(base: str, doc: dict) -> list[Recipe]:
    """Every single-key mutation of one base scenario (thousands; a sample is used)."""
    recipes: list[Recipe] = []
    for steps in leaf_paths(doc):
        path = fmt_path(steps)
        spec = spec_of(steps)
        v0 = get_in(doc, steps)
        recipes.append((f"{base}/delete/{path}", lambda s=steps: _with(doc, [], [s])))
        for cat, what, value in value_mutations(spec, v0):
            recipes.append((f"{base}/{cat}/{path}:{what}", lambda s=steps, v=value: _with(doc, [(s, v)])))
    for steps in container_paths(doc):
        path = fmt_path(steps)
        recipes.append((f"{base}/delete/{path}", lambda s=steps: _with(doc, [], [s])))
        recipes.append((f"{base}/unknown/{path}.zzz_fuzz",
                        lambda s=steps: _with(doc, [(s + ["zzz_fuzz"], 1)])))
        if isinstance(steps[-1], str):  # a named table: also replaced by a scalar / an array of it
            recipes.append((f"{base}/type/{path}:scalar", lambda s=steps: _with(doc, [(s, 5)])))
        last = steps[-1]
        if isinstance(last, str) and last not in ("sensors", "static_movers", "targets", "legs"):
            near = last[:-1] + ("x" if last[-1] != "x" else "y")
            recipes.append((f"{base}/unknown/{path}:typo_table", lambda s=steps, n=near: _rename(doc, s, n)))
    for arr in ("sensors", "static_movers", "targets"):
        recipes.append((f"{base}/struct/{arr}:empty", lambda a=arr: _with(doc, [([a], [])])))
        recipes.append((f"{base}/struct/{arr}:table", lambda a=arr: _with(doc, [([a], dict(doc[a][0]))])))
        recipes.append((f"{base}/struct/{arr}:string", lambda a=arr: _with(doc, [([a], "x")])))
        recipes.append((f"{base}/struct/{arr}:ints", lambda a=arr: _with(doc, [([a], [1, 2])])))
    return recipes


def _rename(doc: dict, steps: list[Step], new: str) -> bytes:
    d = copy.deepcopy(doc)
    parent = get_in(d, steps[:-1])
    parent[new] = parent.pop(steps[-1])
    return _dumped(d)


def _text_edit(raw: bytes, old: bytes, new: bytes) -> bytes:
    assert old in raw, old
    return raw.replace(old, new, 1)


def special_recipes(base: str, raw: bytes, doc: dict, rng: random.Random) -> list[Recipe]:
    """File-level, structural, string and duplicate cases (always included)."""
    r: list[Recipe] = []

    def add(label, fn):
        r.append((f"{base}/{label}", fn))

    add("file/empty", lambda: b"")
    add("file/whitespace", lambda: b" \n\t\r\n  \n")
    add("file/comments_only", lambda: b"# nothing here\n# [scenario]\n")
    add("file/crlf", lambda: raw.replace(b"\n", b"\r\n"))
    add("file/utf8_bom", lambda: b"\xef\xbb\xbf" + raw)
    add("file/utf16", lambda: raw.decode("utf-8").encode("utf-16"))
    add("file/latin1_e_in_comment", lambda: b"# caf\xe9\n" + raw)
    add("file/latin1_in_name", lambda: _text_edit(raw, b'name = "sensor-1"', b'name = "sensor-\xe9"'))
    add("file/lone_surrogate", lambda: _text_edit(raw, b'name = "sensor-1"', b'name = "s\xed\xa0\x80"'))
    add("file/overlong_utf8", lambda: _text_edit(raw, b'name = "sensor-1"', b'name = "s\xc0\xaf"'))
    add("file/ff_fe_prefix", lambda: b"\xff\xfe" + raw)
    add("file/nul_in_string", lambda: _text_edit(raw, b'name = "sensor-1"', b'name = "sen\x00sor"'))
    add("file/nul_line", lambda: b"\x00\n" + raw)
    add("file/nul_mid", lambda: raw[: len(raw) // 2] + b"\x00" + raw[len(raw) // 2:])
    multibyte = _text_edit(raw, b'name = "sensor-1"', "name = \"s\u00e9\u00e9\"".encode())
    cut = multibyte.index("\u00e9".encode()) + 1
    add("file/truncated_mid_utf8", lambda: multibyte[:cut])
    for _ in range(6):
        at = rng.randrange(1, len(raw))
        add(f"file/truncated@{at}", lambda a=at: raw[:a])
    add("file/truncated@last_byte", lambda: raw[:-1])
    add("file/truncated_inline_leg", lambda: raw[: raw.index(b"{ length_km") + 12])
    for k in range(3):
        seed = rng.randrange(2**32)
        size = (64, 4096, 65536)[k]
        add(f"file/garbage{size}", lambda s=seed, n=size: random.Random(s).randbytes(n))
    seed = rng.randrange(2**32)
    add("file/ascii_garbage",
        lambda s=seed: bytes(random.Random(s).choice(b"[]{}=\"'.,#\n abc123") for _ in range(4096)))
    flips = [rng.randrange(len(raw)) for _ in range(8)]
    add("file/bitflips", lambda f=tuple(flips): bytes(b ^ (0x55 if i in f else 0) for i, b in enumerate(raw)))
    add("file/dup_table_header", lambda: raw + b"\n[bias]\nrange_sigma_m = 1.0\n")
    add("file/dup_key", lambda: _text_edit(raw, b"range_tau_s = 500.0", b"range_tau_s = 500.0\nrange_tau_s = 5.0"))
    add("file/huge_12MB_comment", lambda: raw + (b"# " + b"x" * 1022 + b"\n") * (12 * 1024))
    add("file/huge_long_float_1MB", lambda: _text_edit(raw, b"range_tau_s = 500.0", b"range_tau_s = 5." + b"0" * MB))
    add("file/huge_5000digit_int", lambda: _text_edit(raw, b"hills = 12", b"hills = " + b"1" * 5000))
    add("file/huge_5000digit_float_key",
        lambda: _text_edit(raw, b"range_tau_s = 500.0", b"range_tau_s = " + b"1" * 5000))
    add("file/huge_hex_seed", lambda: _text_edit(raw, b"seed = 7", b"seed = 0x" + b"f" * 5000))
    add("file/huge_hex_4000digit_dec_seed", lambda: _text_edit(raw, b"seed = 7", b"seed = " + b"7" * 4000))
    add("file/huge_400digit_float_key", lambda: _text_edit(raw, b"range_tau_s = 500.0", b"range_tau_s = " + b"9" * 400))
    add("file/huge_400digit_static_movers_used",
        lambda: _text_edit(raw, b"static_movers_used = 5", b"static_movers_used = " + b"9" * 400))

    # structure
    for depth in (300, 500, 2000):
        add(f"struct/nested_inline_{depth}_value",
            lambda d=depth: _with(doc, [(["bias", "range_sigma_m"], nested_inline(d))]))
        add(f"struct/nested_array_{depth}_value",
            lambda d=depth: _with(doc, [(["bias", "range_sigma_m"], nested_array(d))]))
    add("struct/nested_inline_500_unknown", lambda: _with(doc, [(["bias", "deep"], nested_inline(500))]))
    add("struct/nested_inline_200_unknown", lambda: _with(doc, [(["bias", "deep"], nested_inline(200))]))
    add("struct/nested_inline_300_as_table", lambda: _with(doc, [(["noise"], nested_inline(300))]))
    add("struct/nested_inline_500_leg",
        lambda: _with(doc, [(["targets", 0, "legs"], Raw("[" + nested_inline(500) + "]"))]))
    add("struct/dotted_key_500",
        lambda: raw.replace(b"[tracker]\n", b"[tracker]\n" + b".".join([b"a"] * 500) + b" = 1\n", 1))
    add("struct/table_header_500", lambda: raw + b"\n[" + b".".join([b"a"] * 500) + b"]\nb = 1\n")
    add("struct/aot_header_500", lambda: raw + b"\n[[" + b".".join([b"a"] * 500) + b"]]\nb = 1\n")
    add("struct/legs_empty", lambda: _with(doc, [(["targets", 0, "legs"], [])]))
    add("struct/legs_table", lambda: _with(doc, [(["targets", 0, "legs"], dict(doc["targets"][0]["legs"][0]))]))
    add("struct/legs_ints", lambda: _with(doc, [(["targets", 0, "legs"], [1, 2, 3])]))
    add("struct/legs_nested_arrays", lambda: _with(doc, [(["targets", 0, "legs"], [[doc["targets"][0]["legs"][0]]])]))
    add("struct/legs_mixed", lambda: _with(doc, [(["targets", 0, "legs"], [doc["targets"][0]["legs"][0], "x"])]))
    add("struct/sensors_empty_entry", lambda: raw + b"\n[[sensors]]\n")
    add("struct/static_movers_strings", lambda: _with(doc, [(["static_movers"], Raw('["a", "b"]'))]))
    add("struct/top_scalar", lambda: b"foo = 1\n" + raw)
    add("struct/top_array_of_tables_unknown", lambda: raw + b"\n[[radars]]\nname = \"r\"\n")
    add("struct/all_tables_as_arrays", lambda: _dumped({k: [v] if isinstance(v, dict) else v for k, v in doc.items()}))
    add("struct/everything_empty_tables", lambda: _dumped({k: {} for k in doc}))
    add("struct/only_scenario", lambda: _dumped({"scenario": doc["scenario"]}))
    add("struct/1000_legs", lambda: _with(doc, [(["targets", 0, "legs"],
                                                  [{"length_km": 0.001, "speed_mps": 10.0, "turn_deg": 90.0}] * 1000)]))

    # unknown keys
    add("unknown/html_key", lambda: _with(doc, [(["bias", HTML], 1)]))
    add("unknown/html_table", lambda: _with(doc, [([HTML], {"x": 1})]))
    add("unknown/1MB_key", lambda: _with(doc, [(["bias", "k" * MB], 1)]))
    add("unknown/1MB_top_key", lambda: _with(doc, [(["k" * MB], 1)]))
    add("unknown/empty_key", lambda: _with(doc, [(["bias", ""], 1)]))
    add("unknown/newline_key", lambda: _with(doc, [(["bias", "a\nb"], 1)]))
    add("unknown/ctrl_key", lambda: _with(doc, [(["bias", "a\u001b[2Jb\u0000"], 1)]))
    add("unknown/unicode_key", lambda: _with(doc, [(["bias", "rängé_sigma_m"], 1)]))
    add("unknown/many_keys", lambda: _with(doc, [(["tracker", f"k{i}"], i) for i in range(5000)]))
    add("unknown/legs_key", lambda: _with(doc, [(["targets", 0, "legs", 0, "zzz"], 1)]))

    # strings
    for where in (["scenario", "name"], ["scenario", "description"], ["sensors", 0, "name"],
                  ["static_movers", 0, "name"], ["targets", 0, "name"]):
        p = fmt_path(where)
        add(f"string/{p}:1MB", lambda w=where: _with(doc, [(w, "n" * MB)]))
        add(f"string/{p}:html", lambda w=where: _with(doc, [(w, HTML)]))
    add("string/terrain.path:file_missing", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                                  (["terrain", "path"], "/nonexistent/x.dt1")]))
    add("string/terrain.path:file_is_text", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                                  (["terrain", "path"],
                                                                   str(SCENARIO_DIR / BASES["eds1"]))]))
    add("string/terrain.path:file_is_dir", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                                 (["terrain", "path"], "/")]))
    add("string/terrain.path:file_dev_null", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                                   (["terrain", "path"], "/dev/null")]))
    add("string/terrain.path:file_nul", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                              (["terrain", "path"], "a\u0000b")]))
    add("string/terrain.path:file_1MB", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                              (["terrain", "path"], "p" * MB)]))
    add("string/terrain.path:file_empty", lambda: _with(doc, [(["terrain", "source"], "file"),
                                                                (["terrain", "path"], "")]))

    # duplicate names
    add("dup/sensors", lambda: _with(doc, [(["sensors", 1, "name"], doc["sensors"][0]["name"])]))
    add("dup/target_static", lambda: _with(doc, [(["targets", 0, "name"], doc["static_movers"][0]["name"])]))
    add("dup/sensor_target", lambda: _with(doc, [(["targets", 2, "name"], doc["sensors"][0]["name"])]))
    add("dup/case_only", lambda: _with(doc, [(["targets", 0, "name"], doc["targets"][1]["name"].upper())]))
    add("dup/all_targets", lambda: _with(doc, [(["targets", i, "name"], "t") for i in range(len(doc["targets"]))]))
    return r


def extreme_cases(base: str, doc: dict) -> list[Recipe]:
    """Valid (or nearly valid) but extreme settings: they must be refused with one line, or run."""
    r: list[Recipe] = []

    def add(what: str, edits: list[tuple[list[Step], Any]], deletes: list[list[Step]] = ()):
        r.append((f"{base}/extreme/{what}", lambda: _with(doc, edits, list(deletes))))

    S = range(len(doc["sensors"]))
    T = range(len(doc["targets"]))
    add("post_spacing_arcsec=0.01", [(["terrain", "post_spacing_arcsec"], 0.01)])
    add("post_spacing_arcsec=1e-6", [(["terrain", "post_spacing_arcsec"], 1e-6)])
    add("post_spacing_arcsec=3600", [(["terrain", "post_spacing_arcsec"], 3600.0)])
    add("extent_km=1000,post_spacing=0.3", [(["terrain", "extent_km"], 1000.0),
                                            (["terrain", "post_spacing_arcsec"], 0.3)])
    add("false_alarm_density=1,extent_km=1000", [(["detection", "false_alarm_density_per_km2"], 1.0),
                                                 (["terrain", "extent_km"], 1000.0),
                                                 (["terrain", "post_spacing_arcsec"], 60.0)])
    add("false_alarm_density=1", [(["detection", "false_alarm_density_per_km2"], 1.0)])
    add("false_alarm_density=1,gnn", [(["detection", "false_alarm_density_per_km2"], 1.0),
                                      (["tracker", "association"], "gnn")])
    add("false_alarm_density=0.1,mht", [(["detection", "false_alarm_density_per_km2"], 0.1),
                                        (["tracker", "association"], "mht")])
    add("revisit_s=0.01", [(["sensors", i, "revisit_s"], 0.01) for i in S])
    add("revisit_s=1e-9", [(["sensors", i, "revisit_s"], 1e-9) for i in S])
    add("revisit_s=5e-324", [(["sensors", i, "revisit_s"], 5e-324) for i in S])
    add("revisit_s=600", [(["sensors", i, "revisit_s"], 600.0) for i in S])
    add("revisit_s=0.1,run=10h", [(["sensors", i, "revisit_s"], 0.1) for i in S]
        + [(["sensors", i, "leg_length_km"], 10000.0) for i in S]
        + [(["time", "track_start_s"], 0.0), (["time", "start_s"], 0.0), (["time", "end_s"], 36000.0)])
    add("run=10h", [(["time", "track_start_s"], 0.0), (["time", "start_s"], 0.0), (["time", "end_s"], 36000.0)])
    def movers(n: int) -> list[dict]:
        return [{"name": f"sm{i}", "east_km": (i % 400) * 0.02 - 4.0, "north_km": (i // 400) * 0.016 - 4.0}
                for i in range(n)]

    r.append((f"{base}/extreme/static_movers=200000",
              lambda: _with(doc, [(["static_movers"], Raw(toml_value(movers(200_000))))])))
    r.append((f"{base}/extreme/static_movers=2000", lambda: _with(doc, [(["static_movers"], movers(2000))])))
    # the most that fit a 4 MiB file: short names, every one at the centre
    r.append((f"{base}/extreme/static_movers=100000,compact", lambda: _with(doc, [(["static_movers"], Raw(
        "[" + ",".join(f'{{name="{i:x}",east_km=0,north_km=0}}' for i in range(100_000)) + "]"))])))
    add("static_movers_used=0", [(["fiducials", "static_movers_used"], 0)])
    add("targets=100", [(["targets"], [dict(doc["targets"][j % len(T)], name=f"tg{j}") for j in range(100)])])
    add("no_static_movers", [(["fiducials", "static_movers_used"], 0)], [["static_movers"]])
    add("no_targets", [], [["targets"]])
    add("no_targets,no_static_movers", [(["fiducials", "static_movers_used"], 0)], [["targets"], ["static_movers"]])
    add("latitude=90", [(["region", "center_lat_deg"], 90.0)])
    add("latitude=-90,lon=180", [(["region", "center_lat_deg"], -90.0), (["region", "center_lon_deg"], 180.0)])
    add("latitude=89.9999", [(["region", "center_lat_deg"], 89.9999)])
    add("lon=-180", [(["region", "center_lon_deg"], -180.0)])
    add("relief=100,hills=0", [(["terrain", "hills"], 0)])
    add("relief=0,hills=0", [(["terrain", "hills"], 0), (["terrain", "relief_m"], 0.0)])
    add("relief=9000,hills=200", [(["terrain", "hills"], 200), (["terrain", "relief_m"], 9000.0)])
    add("relief=9000,base=-500,hills=1", [(["terrain", "hills"], 1), (["terrain", "relief_m"], 9000.0),
                                          (["terrain", "base_height_m"], -500.0)])
    add("extent_km=tiny", [(["terrain", "extent_km"], 1e-6)])
    add("extent_km=0.5", [(["terrain", "extent_km"], 0.5)])
    add("noise=5e-324", [(["noise", k], 5e-324)
                         for k in ("range_sigma_m", "azimuth_sigma_mrad", "range_rate_sigma_mps")])
    add("noise=1e-300", [(["noise", k], 1e-300)
                         for k in ("range_sigma_m", "azimuth_sigma_mrad", "range_rate_sigma_mps")])
    add("noise=max", [(["noise", "range_sigma_m"], 1000.0), (["noise", "azimuth_sigma_mrad"], 100.0),
                      (["noise", "range_rate_sigma_mps"], 50.0)])
    add("bias=0", [(["bias", k], 0.0) for k in ("range_sigma_m", "azimuth_sigma_mrad", "platform_sigma_m")])
    add("bias=max,tau=1e-300", [(["bias", "range_sigma_m"], 1000.0), (["bias", "azimuth_sigma_mrad"], 100.0),
                                (["bias", "platform_sigma_m"], 1000.0)]
        + [(["bias", k], 1e-300) for k in ("range_tau_s", "azimuth_tau_s", "platform_tau_s")])
    add("bias_tau=1e6", [(["bias", k], 1e6) for k in ("range_tau_s", "azimuth_tau_s", "platform_tau_s")])
    add("survey_sigma=0", [(["fiducials", "survey_sigma_m"], 0.0)])
    add("probability=5e-324", [(["detection", "probability"], 5e-324), (["detection", "static_probability"], 5e-324)])
    add("mdv=20", [(["detection", "mdv_mps"], 20.0)])
    add("speeds=0", [(["targets", j, "legs", k, "speed_mps"], 0.0)
                     for j in T for k in range(len(doc["targets"][j]["legs"]))])
    add("accel=5e-324", [(["targets", j, "accel_mps2"], 5e-324) for j in T])
    add("turn_radius_m=10000", [(["targets", j, "turn_radius_m"], 10000.0) for j in T])
    add("turn_deg=360", [(["targets", j, "legs", k, "turn_deg"], 360.0)
                         for j in T for k in range(len(doc["targets"][j]["legs"]))])
    add("target_outside_terrain", [(["targets", 0, "start_east_km"], 500.0)])
    add("static_outside_terrain", [(["static_movers", 0, "east_km"], -500.0)])
    add("legs=1000km@60", [(["targets", 0, "legs"], [{"length_km": 1000.0, "speed_mps": 60.0, "turn_deg": 0.0}])])
    add("standoff=1,altitude=30000", [(["sensors", i, "standoff_km"], 1.0) for i in S]
        + [(["sensors", i, "altitude_m"], 30000.0) for i in S])
    add("standoff=1000", [(["sensors", i, "standoff_km"], 1000.0) for i in S])
    add("altitude=100", [(["sensors", i, "altitude_m"], 100.0) for i in S])
    add("speed=400,leg=tiny", [(["sensors", i, "speed_mps"], 400.0) for i in S]
        + [(["sensors", i, "leg_length_km"], 1e-6) for i in S])
    add("turn_radius_km=100", [(["sensors", i, "turn_radius_km"], 100.0) for i in S])
    add("mid_leg_time=1e6", [(["sensors", i, "mid_leg_time_s"], 1e6) for i in S])
    add("first_dwell=1e6", [(["sensors", i, "first_dwell_s"], 1e6) for i in S])
    add("first_dwell=1e6,one_sensor", [(["sensors", 0, "first_dwell_s"], 1e6)])
    add("window=one_ulp", [(["time", "end_s"], math.nextafter(float(doc["time"]["start_s"]), math.inf))])
    add("window=tiny_from_0", [(["time", "track_start_s"], 0.0), (["time", "start_s"], 0.0), (["time", "end_s"], 1e-9)])
    add("track_start=start", [(["time", "track_start_s"], float(doc["time"]["start_s"]))])
    add("gnn,max_tracks=4096", [(["tracker", "association"], "gnn"), (["tracker", "max_tracks"], 4096)])
    add("mht,max", [(["tracker", "association"], "mht"), (["tracker", "mht_hypotheses"], 100),
                    (["tracker", "mht_max_leaves"], 16), (["tracker", "mht_n_scan"], 20),
                    (["tracker", "init_road_candidates"], 16)])
    add("gnn,confirm=63of63,window=63", [(["tracker", "association"], "gnn"), (["tracker", "confirm_m"], 63),
                                          (["tracker", "confirm_n"], 63), (["tracker", "static_window"], 63)])
    add("gnn,gate=1-ulp", [(["tracker", "association"], "gnn"),
                           (["tracker", "gate_probability"], math.nextafter(1.0, 0.0))])
    add("gnn,gate=5e-324", [(["tracker", "association"], "gnn"), (["tracker", "gate_probability"], 5e-324)])
    add("fiducial_gate=5e-324", [(["tracker", "fiducial_gate_probability"], 5e-324)])
    add("imm=extreme", [(["tracker", "quiet_q_m2ps3"], 5e-324), (["tracker", "manoeuvre_q_m2ps3"], 1000.0),
                        (["tracker", "quiet_to_manoeuvre_prob"], 5e-324),
                        (["tracker", "manoeuvre_to_quiet_prob"], math.nextafter(1.0, 0.0)),
                        (["tracker", "initial_speed_sigma_mps"], 5e-324)])
    add("new_target_density=5e-324,gnn", [(["tracker", "association"], "gnn"),
                                          (["tracker", "new_target_density_per_km2"], 5e-324)])
    return r


def all_recipes(rng: random.Random) -> tuple[list[Recipe], list[Recipe]]:
    """(always-included special and extreme recipes, per-key recipes to sample from)."""
    bases = load_bases()
    special: list[Recipe] = []
    per_key: list[Recipe] = []
    for name, (raw, doc) in bases.items():
        if name == "eds1":
            special += special_recipes(name, raw, doc, rng)
            special += extreme_cases(name, doc)
        else:  # the clutter file: its own copies of the cases where clutter matters
            special += [rc for rc in extreme_cases(name, doc)
                        if any(s in rc[0] for s in ("false_alarm", "probability", "noise", "revisit"))
                        and not any(s in rc[0] for s in ("gnn", "mht"))]
            special += [rc for rc in special_recipes(name, raw, doc, rng) if "/truncated@" in rc[0]]
        keyed = per_key_recipes(name, doc)
        if name == "eds1":  # every key just inside its bounds, and its smallest positive value
            always = re.compile(r"eds1/(range/[^:]+:(lo\+|hi-)|huge/[^:]+:5e-324)$")
            special += [rc for rc in keyed if always.match(rc[0]) and not re.search(r"\[[1-9]\d*\]", rc[0])]
        per_key += keyed
    return special, per_key


def mutated_scenarios(rng, n: int = 300) -> list[tuple[str, bytes]]:
    """``n`` seeded ``(label, bytes)`` fuzz cases (see the module docstring).

    rng : ``random.Random`` or ``numpy.random.Generator``; the same seed gives the same cases.
    """
    if not isinstance(rng, random.Random):
        rng = random.Random(int(rng.integers(0, 2**63)))
    special, per_key = all_recipes(rng)
    special = list({label: make for label, make in special}.items())  # distinct labels
    labels = {label for label, _ in special}
    pool = [rc for rc in per_key if rc[0] not in labels]
    if n <= len(special):
        chosen = rng.sample(special, n)
    else:
        chosen = special + rng.sample(pool, min(n - len(special), len(pool)))
    return [(label, make()) for label, make in chosen]


# --------------------------------------------------------------------------------------
# Checks shared by the worker and the test
# --------------------------------------------------------------------------------------

_KEY_TOKEN = re.compile(r"[A-Za-z_][\w-]*(?:\[\d+\])*(?:\.[A-Za-z_][\w-]*(?:\[\d+\])*)*")


def names_key_or_source(message: str, source: str) -> bool:
    """The message names the file (its source label) or a scenario key path."""
    if source and source in message:
        return True
    from core.scenario import key_spec

    for tok in _KEY_TOKEN.findall(message):
        if "." not in tok:
            continue
        try:
            key_spec(tok)
            return True
        except (KeyError, ValueError):
            continue
    return False


def message_problems(message: str, source: str | None) -> list[str]:
    """What is wrong with an error message: lines, length, naming (source None: not checked)."""
    out = []
    if "\n" in message or "\r" in message:
        out.append(f"{message.count(chr(10)) + 1} lines")
    if len(message) > MAX_MESSAGE:
        out.append(f"{len(message)} chars")
    if not message.strip():
        out.append("empty message")
    if source is not None and not names_key_or_source(message, source):
        out.append("names neither key nor file")
    return out


def summary_problems(df, empty_window: bool = False) -> list[str]:
    """inf anywhere; NaN where the summary documents none (README, ``summary.csv``): the
    association's columns (``AGGREGATE_ONLY``) are empty off the ``all_movers`` rows, and
    ``track_purity`` also where no track took a report; ``rms_htle_m`` is empty for a target never
    tracked in the window (``tracked_share`` 0, when the column is there), its interval
    (``INTERVAL_COLUMNS``) there too and with one run; every time average is empty when the
    window holds no dwell (``empty_window``)."""
    import numpy as np

    out = []
    if df.empty:
        return ["empty summary"]
    agg = df["target"].to_numpy() == "all_movers"
    rms = df["rms_htle_m"].to_numpy(dtype=float)
    share = df["tracked_share"].to_numpy(dtype=float) if "tracked_share" in df.columns else None
    never = np.isnan(rms) if share is None else (share == 0)
    for col in df.columns:
        s = df[col]
        if s.dtype.kind not in "fiub":
            if s.isna().any():
                out.append(f"{col}: missing values")
            continue
        v = s.to_numpy(dtype=float)
        if np.isinf(v).any():
            out.append(f"{col}: inf at {df.loc[np.isinf(v), ['mode', 'target']].values.tolist()[:3]}")
        nan = np.isnan(v)
        if (empty_window and col != "runs") or col in MAY_BE_UNDEFINED:
            continue
        if col == "rms_htle_m":
            bad = nan & ~never
        elif col in INTERVAL_COLUMNS:
            bad = nan & ~never & (df["runs"].to_numpy() > 1)
        elif col in AGGREGATE_ONLY:
            bad = nan & agg
            if col == "track_purity":
                bad &= ~never
        else:
            bad = nan
        if bad.any():
            out.append(f"{col}: NaN at {df.loc[bad, ['mode', 'target']].values.tolist()[:3]}")
    if share is not None and ((share < 0) | (share > 1)).any():
        out.append("tracked_share: outside [0, 1]")
    return out


# --------------------------------------------------------------------------------------
# The worker
# --------------------------------------------------------------------------------------


def _frames(tb) -> tuple[str, str]:
    """(innermost frame, innermost frame in core/) of a traceback, as ``file:line func``."""
    import traceback

    frames = traceback.extract_tb(tb)
    core_dir = str(ROOT / "core") + os.sep
    top = core = ""
    for fr in frames:
        inside = fr.filename.startswith(str(ROOT))
        where = os.path.relpath(fr.filename, ROOT) if inside else os.path.basename(fr.filename)
        here = f"{where}:{fr.lineno} {fr.name}"
        top = here
        if fr.filename.startswith(core_dir):
            core = here
    return top, core


def worker(manifest: str, start: int) -> int:
    import resource
    import time

    limit = int(float(os.environ.get("FUZZ_MEMORY_GB", "6")) * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    sys.path.insert(0, str(ROOT))
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # whatever core prints goes to stderr, not into the results
    import warnings

    warnings.simplefilter("ignore")
    from core import api

    cases = json.loads(Path(manifest).read_text())
    out.write(json.dumps({"ready": True}) + "\n")
    for i in range(start, len(cases)):
        case = cases[i]
        data = Path(case["file"]).read_bytes()
        label = case["label"]
        rec: dict[str, Any] = {"i": i, "label": label, "stage": "parse"}
        out.write(json.dumps({"i": i, "stage": "parse"}) + "\n")
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0 = time.perf_counter()
        fatal = False
        try:
            scn = api.parse_scenario_text(data, source=label)
            rec["stage"] = "prepare"
            out.write(json.dumps({"i": i, "stage": "prepare"}) + "\n")
            api.prepare(scn)
            rec["outcome"] = "accepted"
            if case.get("run"):
                rec["stage"] = "run"
                out.write(json.dumps({"i": i, "stage": "run"}) + "\n")
                res = api.run(scn, modes=RUN_MODES, runs=1, seed=1)
                lo, hi = res.window()
                empty = not ((res.times_s >= lo) & (res.times_s <= hi)).any()
                rec["summary_problems"] = summary_problems(res.summary(), empty_window=bool(empty))
                rec["outcome"] = "ran"
        except BaseException as exc:  # noqa: BLE001 - reporting every kind is the point
            rec["outcome"] = "error"
            rec["type"] = f"{type(exc).__module__}.{type(exc).__qualname__}".replace("builtins.", "")
            try:
                msg = str(exc)
            except BaseException as e2:  # noqa: BLE001
                msg = f"<str() raised {type(e2).__name__}: {e2}>"
            rec["message_len"] = len(msg)
            rec["message_lines"] = msg.count("\n") + 1
            rec["message"] = msg[:300]
            rec["is_value_error"] = isinstance(exc, ValueError)
            rec["is_scenario_error"] = isinstance(exc, api.ScenarioError)
            rec["problems"] = message_problems(msg, label if rec["stage"] != "run" else None)
            rec["top"], rec["core"] = _frames(exc.__traceback__)
            fatal = isinstance(exc, (MemoryError, KeyboardInterrupt, SystemExit))
            del exc
        rec["seconds"] = round(time.perf_counter() - t0, 3)
        rec["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        rec["rss_growth_mb"] = round((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024, 1)
        out.write(json.dumps(rec) + "\n")
        if fatal:  # a fresh process for the next case
            return 3
    out.write(json.dumps({"done": True}) + "\n")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--worker":
        sys.exit(worker(sys.argv[2], int(sys.argv[3])))
    print("usage: fuzz_scenarios.py --worker MANIFEST START", file=sys.stderr)
    sys.exit(2)
