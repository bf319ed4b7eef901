"""What a scenario file's key may hold: ``KeySpec`` (TOML key, file unit and its factor to SI,
allowed range, kind, choices, doc), the field helpers the scenario dataclasses declare their
fields with (``_float``, ``_int``, ``_str``, ``_path``, ``_table``, ``_array``), and the exact
conversion between file units and SI (``_to_si``, ``_to_file``). Knows nothing of the tables
themselves (core.scenario.schema) or of reading and writing files (core.scenario.io)."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterator
from dataclasses import MISSING, dataclass, fields
from typing import Any

#: Most characters of a string value (names, choices) unless its key says otherwise.
MAX_STRING_CHARS = 200

# File unit -> (internal unit, factor such that value_si = value_file * factor).
_UNIT_TO_SI: dict[str, tuple[str, float]] = {
    "deg": ("rad", math.pi / 180.0),
    "mrad": ("rad", 1e-3),
    "arcsec": ("rad", math.pi / (180.0 * 3600.0)),
    "km": ("m", 1e3),
}


# --------------------------------------------------------------------------------------
# Field metadata
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KeySpec:
    """How one dataclass field is written in a scenario file and what it may hold."""

    key: str
    """The TOML key, e.g. ``"bearing_deg"``."""
    kind: str
    """``"float"``, ``"int"``, ``"str"``, ``"path"``, ``"table"`` or ``"array"``."""
    doc: str
    """One line saying what the value is."""
    unit: str = ""
    """Unit in the file, e.g. ``"deg"`` ("" when dimensionless or not a number)."""
    si_unit: str = ""
    """Unit of the dataclass field, e.g. ``"rad"``."""
    factor: float = 1.0
    """``value_si = value_file * factor``."""
    lo: float | None = None
    """Lower bound in file units (None: unbounded)."""
    hi: float | None = None
    """Upper bound in file units (None: unbounded)."""
    lo_open: bool = False
    """True when the lower bound itself is excluded."""
    hi_open: bool = False
    """True when the upper bound itself is excluded."""
    choices: tuple[str, ...] = ()
    """Allowed strings (empty: any string)."""
    nonempty: bool = False
    """A string that must not be empty."""
    cls: type | None = None
    """Dataclass of a table, or of each element of an array."""
    min_len: int = 0
    """Fewest elements of an array."""
    max_len: int = 0
    """Most characters of a string (0: ``MAX_STRING_CHARS``)."""

    def range_text(self) -> str:
        """What is allowed, e.g. ``"must be > 0 and <= 1000000 (s)"``."""
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {_fmt_bound(self.lo)}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {_fmt_bound(self.hi)}")
        text = "must be " + " and ".join(parts) if parts else "any value"
        return text + (f" ({self.unit})" if self.unit else "")

    def interval_text(self) -> str:
        """The range in interval notation, e.g. ``"(0, 1000000] s"``."""
        lo = "-inf" if self.lo is None else _fmt_bound(self.lo)
        hi = "inf" if self.hi is None else _fmt_bound(self.hi)
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}" + (f" {self.unit}" if self.unit else "")

    def problem(self, value: Any) -> str | None:
        """What is wrong with a file-unit leaf value, or None when it is allowed."""
        if self.kind in ("float", "int"):
            if self.kind == "float":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    return "must be a number"
                if isinstance(value, int) and not _fits_float(value):
                    return "must be finite (this integer is beyond the float range)"
                if not math.isfinite(value):
                    return "must be finite"
            elif isinstance(value, bool) or not isinstance(value, int):
                return "must be an integer"
            elif abs(value) >= 2**63:
                return "must be an integer of magnitude below 2**63"
            too_low = self.lo is not None and (
                value <= self.lo if self.lo_open else value < self.lo
            )
            too_high = self.hi is not None and (
                value >= self.hi if self.hi_open else value > self.hi
            )
            return self.range_text() if (too_low or too_high) else None
        if self.kind in ("str", "path"):
            if not isinstance(value, str):
                return "must be a string"
            limit = self.max_len or MAX_STRING_CHARS
            if len(value) > limit:
                return f"{len(value)} characters: must be at most {limit} characters"
            if self.choices and value not in self.choices:
                return "must be one of " + ", ".join(repr(c) for c in self.choices)
            if self.nonempty and not value:
                return "must not be empty"
            return None
        raise AssertionError(f"not a leaf kind: {self.kind}")

    def missing_text(self) -> str:
        """Suffix of a 'missing key' message, e.g. ``" (s)"``."""
        if self.kind == "table":
            return " (table)"
        if self.kind == "array":
            return " (array of tables)"
        if self.choices:
            return " (one of " + ", ".join(repr(c) for c in self.choices) + ")"
        return f" ({self.unit})" if self.unit else ""


def _fits_float(value: int) -> bool:
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _fmt_bound(x: float) -> str:
    """Bounds as people write them: 1000000 rather than 1000000.0 or 1e+06."""
    if float(x).is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(float(x))




_INTERVAL = re.compile(r"^\s*([\[(])\s*([^,\s]+)\s*,\s*([^,\s]+)\s*([\])])\s*$")


def _interval(text: str) -> dict[str, Any]:
    """``"(0, 1000]"`` -> lo/hi/open flags; ``inf`` / ``-inf`` mean unbounded."""
    m = _INTERVAL.match(text)
    if m is None:
        raise ValueError(f"bad interval {text!r}")
    left, lo, hi, right = m.groups()
    lo_v = None if lo == "-inf" else float(lo)
    hi_v = None if hi == "inf" else float(hi)
    return dict(lo=lo_v, hi=hi_v, lo_open=left == "(", hi_open=right == ")")


def _field(spec: KeySpec, default: Any = MISSING) -> Any:
    return dataclasses.field(default=default, metadata={"toml": spec})


def _float(key: str, unit: str, interval: str, doc: str, default: Any = MISSING) -> Any:
    """A real number, ``unit`` in the file, converted to SI."""
    si_unit, factor = _UNIT_TO_SI.get(unit, (unit, 1.0))
    spec = KeySpec(key, "float", doc, unit, si_unit, factor, **_interval(interval))
    return _field(spec, default)


def _int(key: str, interval: str, doc: str, default: Any = MISSING) -> Any:
    """An integer (a count, a seed), kept as it is."""
    return _field(KeySpec(key, "int", doc, **_interval(interval)), default)


def _str(
    key: str,
    doc: str,
    *,
    choices: tuple[str, ...] = (),
    nonempty: bool = False,
    default: Any = MISSING,
    max_len: int = 0,
) -> Any:
    """A string, optionally one of ``choices``."""
    return _field(KeySpec(key, "str", doc, choices=choices, nonempty=nonempty, max_len=max_len), default)


def _path(key: str, doc: str, default: Any = MISSING) -> Any:
    """A file path, relative to the scenario file's folder; stored absolute."""
    return _field(KeySpec(key, "path", doc, max_len=4096), default)


def _table(key: str, cls: type, doc: str) -> Any:
    """A TOML table held as one nested dataclass."""
    return _field(KeySpec(key, "table", doc, cls=cls))


def _array(key: str, cls: type, doc: str, *, min_len: int = 0, default: Any = MISSING) -> Any:
    """A TOML array of tables held as a tuple of dataclasses."""
    return _field(KeySpec(key, "array", doc, cls=cls, min_len=min_len), default)


def _specs(cls: type) -> Iterator[tuple[dataclasses.Field, KeySpec]]:
    """(field, KeySpec) of the fields of ``cls`` that come from the file, in order."""
    for f in fields(cls):
        spec = f.metadata.get("toml")
        if spec is not None:
            yield f, spec


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not MISSING or f.default_factory is not MISSING


# --------------------------------------------------------------------------------------
# Exact unit conversion
# --------------------------------------------------------------------------------------


def _to_si(value_file: float, spec: KeySpec) -> float:
    return float(value_file) * spec.factor


def _to_file(value_si: float, spec: KeySpec) -> float:
    """The shortest file-unit number that converts back to exactly ``value_si``.

    ``value_si / factor`` does not always multiply back to the same float (188 deg ->
    rad -> deg gives 188.00000000000003); the search below returns 188.0, which
    ``_to_si`` maps to the very same radians, so files written back read back equal.
    Falls back to ``value_si / factor`` for an SI value no file number maps to.
    """
    if spec.factor == 1.0:
        return float(value_si)
    guess = value_si / spec.factor
    candidates = [guess]
    up = down = guess
    for _ in range(4):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        candidates += [up, down]
    for candidate in candidates:
        for digits in range(1, 18):
            short = float(f"{candidate:.{digits}g}")
            if short * spec.factor == value_si:
                return short
    return guess
