"""House rules of the architecture issue, checked on the source: no import cycle among the
modules of core/ and app/, core/ never imports app/, core/estimation imports nothing from
core/tracking (the facade hands the association to the loop), nothing below core/ imports the
facade except the entry points (core/commands, the facade's users), and no function outside
the compiled kernels is longer than MAX_FUNCTION_LINES."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "app")
MAX_FUNCTION_LINES = 150


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _imports(path: Path, name: str, modules) -> set[str]:
    """Project modules a module imports anywhere: top level, inside functions, and under
    ``if TYPE_CHECKING:`` (those never run, but a cycle through them is a cycle of the design)."""
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                pkg = pkg[:len(pkg) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in modules:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _graph():
    modules = _modules()
    return {name: _imports(path, name, modules) for name, path in modules.items()}


def _cycle(graph) -> list[str] | None:
    """A cycle of the import graph (a list of modules), or None. Package __init__ modules that
    only re-export are part of the graph like any other module."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


def test_the_cycle_finder_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle_in_core_or_app():
    graph = _graph()
    assert "core.api" in graph and "core.estimation.loop" in graph
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_layering():
    graph = _graph()
    bad = [(a, b) for a, deps in graph.items() for b in deps
           if (a.startswith("core") and b.startswith("app"))
           or (a.startswith("core.estimation") and b.startswith("core.tracking"))
           or (a.startswith("core.") and a.count(".") >= 2 and not a.startswith("core.commands.")
               and b == "core.api")
           # the library never imports its entry points (core.__main__ runs the command line)
           or (a.startswith("core") and not a.startswith("core.commands") and a != "core.__main__"
               and b.startswith("core.commands"))]
    assert not bad, bad


def _long_functions():
    out = []
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                compiled = any("njit" in ast.unparse(d) or "guvectorize" in ast.unparse(d)
                               for d in node.decorator_list)
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES and not compiled:
                    out.append(f"{name}.{node.name}: {n} lines")
    return out


def test_no_long_function_outside_the_compiled_kernels():
    assert not _long_functions(), _long_functions()


def test_core_reexports_the_facade_lazily():
    """``core.run`` is ``core.api.run``; importing a library module alone does not load the facade."""
    import subprocess
    import sys

    code = ("import sys, core.scenario; assert 'core.api' not in sys.modules; "
            "import core, core.api; assert core.run is core.api.run and core.Results is core.api.Results; "
            "assert set(core.api.__all__) <= set(dir(core))")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


MAX_CORE_TOP_MODULES = 6
"""Most .py files directly in core/ (issue 25: the library's own modules; the rest live in packages)."""
MAX_MODULE_LINES = 800
"""Longest module of core/ or app/ (issue 25), in lines."""


def test_core_keeps_at_most_six_modules_at_its_top():
    top = sorted(p.name for p in (ROOT / "core").glob("*.py"))
    assert "api.py" in top and "__init__.py" in top
    assert len(top) <= MAX_CORE_TOP_MODULES, top


def _long_modules(limit: int = MAX_MODULE_LINES) -> list[str]:
    out = []
    for path in _modules().values():
        rel = path.relative_to(ROOT).as_posix()
        n = len(path.read_text().splitlines())
        if n > limit:
            out.append(f"{rel}: {n} lines")
    return out


def test_no_module_longer_than_800_lines():
    # the counter itself: with a limit of 100 lines, core/api.py (hundreds of lines) is reported
    assert any(s.startswith("core/api.py: ") for s in _long_modules(limit=100))
    assert not _long_modules(), _long_modules()


MAX_KERNEL_ARGUMENTS = 12
MAX_KERNEL_LINES = 120


def _kernel_sizes(source: str) -> list[tuple[str, int, int]]:
    """(name, arguments, lines) of every compiled kernel (``njit`` or ``guvectorize`` decorator)
    in a module's source; arguments count every parameter (positional, keyword, * and **)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and any(
                "njit" in ast.unparse(d) or "guvectorize" in ast.unparse(d) for d in node.decorator_list):
            a = node.args
            n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)
            out.append((node.name, n, node.end_lineno - node.lineno + 1))
    return out


def test_the_kernel_size_finder_counts_a_planted_kernel():
    """A planted kernel of 13 arguments and 3 lines, and a plain function beside it: counted by hand."""
    planted = ("@njit(cache=True)\ndef k(a, b, c, d, e, f, g, h, i, j, k, l, *m):\n    x = a\n    return x\n\n"
               "def plain(a, b, c, d, e, f, g, h, i, j, k, l, m):\n    return a\n")
    assert _kernel_sizes(planted) == [("k", 13, 3)]


def test_compiled_kernels_take_few_arguments_and_fit_a_screen():
    """Every compiled kernel in core/ takes at most MAX_KERNEL_ARGUMENTS arguments (bundle the
    arrays of one concept in a NamedTuple: ``core.kernels.bundles``, ``core.tracking.bundles``)
    and has at most MAX_KERNEL_LINES lines (split it into phases)."""
    kernels = [(f"{name}.{k}", n, lines) for name, path in _modules().items() if name.startswith("core")
               for k, n, lines in _kernel_sizes(path.read_text())]
    assert len(kernels) > 80  # the finder sees core's kernels
    bad = [f"{k}: {n} arguments, {lines} lines" for k, n, lines in kernels
           if (n > MAX_KERNEL_ARGUMENTS or lines > MAX_KERNEL_LINES)]
    assert not bad, bad
