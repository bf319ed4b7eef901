"""Scenario files: the whole module, moved to ``core/scenario/schema.py`` on its way to a split
into ``keys``, ``schema`` and ``io`` (the next commit); every name of it is re-exported here, as
``core.scenario`` had them."""
from core.scenario import schema as _schema

globals().update({k: v for k, v in vars(_schema).items() if not k.startswith("__")})
__all__ = _schema.__all__
