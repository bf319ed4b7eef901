"""The one-line error a scenario's reader and its resource budget raise, and how a value is
shown in it."""
from __future__ import annotations

from typing import Any


class ScenarioError(ValueError):
    """A scenario that cannot be read or is not valid.

    The message is one line: ``<source>: <key path> = <value>: <what is allowed>``.
    ``source`` and ``key`` are also kept as attributes (``key`` may be "").
    """

    def __init__(self, message: str, *, source: str = "", key: str = "") -> None:
        super().__init__(" ".join(message.split("\n")))
        self.source = source
        self.key = key


def show_value(value: Any) -> str:
    """repr of a value for a one-line message, cut when long; bools as TOML writes them.

    Never expensive: a long string or a large container is cut before it is printed, and a
    huge integer is shown by its number of digits."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int) and abs(value) > 10**60:
        return f"<an integer of about {int(abs(value).bit_length() * 0.30103) + 1} digits>"
    if isinstance(value, str) and len(value) > 60:
        value = value[:60]
    elif isinstance(value, (dict, list)):
        return f"<{'a table' if isinstance(value, dict) else 'an array'} of {len(value)} entries>" \
            if len(value) > 8 or not shallow(value) else cut(repr(value))
    return cut(repr(value))


def shallow(value: Any) -> bool:
    items = value.values() if isinstance(value, dict) else value
    return all(not isinstance(v, (dict, list)) and not (isinstance(v, str) and len(v) > 60) for v in items)


def cut(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= 60 else text[:57] + "..."
