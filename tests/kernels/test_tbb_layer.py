"""numba's threading layer: TBB where pyproject.toml installs the ``tbb`` package (Linux x86-64),
loaded by ``import core`` (core/kernels/tbb_layer.py); a user's own choice of layer is kept."""
from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

from core.kernels import tbb_layer

TBB_REQUIRED = sys.platform.startswith("linux") and platform.machine() == "x86_64"
"""pyproject.toml's dependency ``tbb; platform_system == 'Linux' and platform_machine == 'x86_64'``."""

LAYER = ("import core, numba; from numba.np.ufunc.parallel import _launch_threads; _launch_threads(); "
         "print(numba.threading_layer())")
"""A fresh process's layer: numba loads one at its first parallel launch (``_launch_threads``)."""


def _layer(**env_changes) -> str:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    env.update(env_changes)
    out = subprocess.run([sys.executable, "-c", LAYER], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


@pytest.mark.skipif(not TBB_REQUIRED, reason="the tbb package is a dependency on Linux x86-64 only")
def test_import_core_makes_numba_take_tbb():
    """Without ``load_tbb`` numba cannot find the wheel's libtbb.so.12 and takes OpenMP."""
    assert _layer() == "tbb"
    assert any(p.is_file() for p in tbb_layer.tbb_library_candidates())


def test_a_layer_the_user_chose_is_kept(monkeypatch):
    monkeypatch.setenv("NUMBA_THREADING_LAYER", "workqueue")
    assert tbb_layer.load_tbb() is None
    assert _layer(NUMBA_THREADING_LAYER="omp") == "omp"


def test_the_candidates_are_the_environments_lib_folders():
    assert tbb_layer.tbb_library_candidates()[0] == tbb_layer.Path(sys.prefix) / "lib" / tbb_layer.LIBRARY
