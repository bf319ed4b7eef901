"""GMTI sensor-bias estimation: the library. Its facade is ``core.api``; the names it exports
are also reachable here (``core.run``, ``core.load_scenario``, ...), imported on first use so
that ``import core.scenario`` stays light."""
from __future__ import annotations

import importlib


def __getattr__(name: str):
    api = importlib.import_module("core.api")
    if name in api.__all__:
        return getattr(api, name)
    raise AttributeError(f"module 'core' has no attribute {name!r}")


def __dir__():
    api = importlib.import_module("core.api")
    return sorted(set(globals()) | set(api.__all__))
