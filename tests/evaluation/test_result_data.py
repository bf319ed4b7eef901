"""``Results`` is a container the evaluation modules read through ``result_data.ResultData``:
the protocol names only what ``Results`` has, with the same parameters, and no evaluation module
imports ``results`` (not even for type checking), so the import graph has no cycle there."""
from __future__ import annotations

import ast
import dataclasses
import inspect
from pathlib import Path

from core.evaluation.result_data import ResultData
from core.evaluation.results import Results

EVALUATION = Path(__file__).resolve().parents[2] / "core" / "evaluation"


def _protocol_members() -> tuple[set[str], dict[str, object]]:
    """(annotated data fields, {name: function or property}) the protocol declares."""
    fields = set(ResultData.__annotations__)
    members = {n: v for n, v in vars(ResultData).items()
               if not n.startswith("_") and (inspect.isfunction(v) or isinstance(v, property))}
    return fields, members


def test_the_protocol_declares_what_the_evaluation_modules_read():
    fields, members = _protocol_members()
    assert {"scenario", "world", "meas", "est", "runs", "seed"} <= fields
    assert {"htle", "pcrlb", "gospa", "rms_htle_bootstrap", "mean_rms_htle", "window"} <= set(members)


def test_results_has_every_member_of_the_protocol_with_its_parameters():
    fields, members = _protocol_members()
    assert fields <= {f.name for f in dataclasses.fields(Results)}
    for name, member in members.items():
        assert hasattr(Results, name), name
        ours = inspect.getattr_static(Results, name)
        if isinstance(member, property):
            assert not callable(ours) or isinstance(ours, property), name  # read as an attribute
            continue
        assert inspect.isfunction(ours), name
        assert list(inspect.signature(ours).parameters) == list(inspect.signature(member).parameters), name


def _imported_modules(path: Path) -> set[str]:
    """Modules a file imports anywhere, ``if TYPE_CHECKING:`` blocks included."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def test_no_evaluation_module_imports_results_and_the_protocol_imports_none():
    users = [p.name for p in sorted(EVALUATION.glob("*.py"))
             if p.name != "results.py" and "core.evaluation.results" in _imported_modules(p)]
    assert users == []
    assert not [m for m in _imported_modules(EVALUATION / "result_data.py") if m.startswith("core.evaluation")]
