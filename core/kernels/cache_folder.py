"""Where numba keeps the compiled kernels: a cache folder keyed by every kernel source of ``core``.

numba's cache checks a kernel against its own file only (its modification time and size). A
kernel that calls a compiled function of another module keeps the machine code it was compiled
with when only that other module changed: after a ``git pull`` or an edit, the cached caller runs
the callee's old code, silently. (Found in this project: ``dwell.select_update_manage`` loaded
from the cache the global hypotheses of before a change to ``global_hypotheses.py``.)

So ``core`` points numba's cache (``NUMBA_CACHE_DIR``) at a folder named by a digest of the source
of every module of ``core`` that imports numba (``kernel_source_key``): any change to any kernel
source gives a new folder, and every kernel is compiled again, once, from the changed sources. A
change to other modules (the command line, the docs strings of the facade) keeps the folder. The
folder is ``core/__pycache__/numba-<key>`` where ``core`` is writable (a checkout, an editable
install), else ``~/.cache/gmti-bias/numba-<key>``; a user's own ``NUMBA_CACHE_DIR`` is kept.
``gmti-bias compile`` removes the folders of other keys beside the current one
(``remove_stale_caches``).

Tests: tests/kernels/test_cache_folder.py.
"""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

CORE = Path(__file__).resolve().parents[1]  # core/
PREFIX = "numba-"


def kernel_source_key(root: Path = CORE) -> str:
    """16 hex digits of the SHA-256 of every ``*.py`` under ``root`` that imports numba (its text
    holds ``import numba`` or ``from numba``: the modules whose kernels numba compiles; its path
    relative to root, then its bytes), in path order."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        data = path.read_bytes()
        if b"import numba" in data or b"from numba" in data:
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:16]


def cache_parent(root: Path = CORE) -> Path:
    """The folder that holds the ``numba-<key>`` folders (module docstring)."""
    local = root / "__pycache__"
    if os.access(local if local.exists() else root, os.W_OK):
        return local
    return Path.home() / ".cache" / "gmti-bias"


def kernel_cache_dir(root: Path = CORE) -> Path:
    """``cache_parent(root) / ("numba-" + kernel_source_key(root))``."""
    return cache_parent(root) / (PREFIX + kernel_source_key(root))


def use_kernel_cache(environ=os.environ) -> str:
    """Set ``NUMBA_CACHE_DIR`` to ``kernel_cache_dir()`` unless it is set; returns the value in
    force. Called by ``import core``, before anything of the project imports numba."""
    if not environ.get("NUMBA_CACHE_DIR"):
        environ["NUMBA_CACHE_DIR"] = str(kernel_cache_dir())
    return environ["NUMBA_CACHE_DIR"]


def remove_stale_caches(root: Path = CORE, environ=os.environ) -> list[Path]:
    """Remove the ``numba-*`` folders of ``cache_parent(root)`` other than ``kernel_cache_dir(root)``,
    when that is the cache in force (a user's own ``NUMBA_CACHE_DIR`` elsewhere: nothing is
    touched); returns what was removed."""
    current = kernel_cache_dir(root)
    if Path(environ.get("NUMBA_CACHE_DIR") or current) != current or not current.parent.is_dir():
        return []
    removed = []
    for p in sorted(current.parent.iterdir()):
        if p.is_dir() and p.name.startswith(PREFIX) and p.name != current.name:
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed
