"""The two gufuncs of ``core.kernels.steps`` (``measure``, ``ground_point``) are built on first
use: importing the command line starts no numba code generator, so ``gmti-bias run --help``
and a usage error answer without it, and the first use builds each once, as a module
attribute. Their arithmetic is tested in tests/kernels/test_kernels.py."""
from pathlib import Path

import numpy as np
import pytest

from checks import run_fresh

ROOT = Path(__file__).resolve().parents[2]

GENERATOR = "numba.np.arraymath"
"""A module numba imports when its code generator starts (its first compile or cache load,
``BaseContext.refresh``), and not at ``import numba``."""


def test_the_command_line_starts_no_code_generator_until_it_computes(tmp_path):
    """In a fresh process: importing ``core.commands.cli`` and asking for ``run --help`` build
    neither gufunc and leave numba's code generator unstarted; one run then builds both."""
    code = ("import sys\nfrom core.commands import cli\nfrom core.kernels import steps\n"
            f"assert {GENERATOR!r} not in sys.modules, 'started at import'\n"
            "assert 'measure' not in vars(steps) and 'ground_point' not in vars(steps)\n"
            "try:\n    cli.main(['run', '--help'])\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
            f"assert {GENERATOR!r} not in sys.modules, 'started by --help'\n"
            f"assert cli.main(['run', '--runs', '1', '--modes', 'no_bias', '--out', {str(tmp_path)!r}, "
            "'--outputs', 'summary']) == 0\n"
            f"assert {GENERATOR!r} in sys.modules\n"
            "assert 'measure' in vars(steps) and 'ground_point' in vars(steps), 'not built by the run'\n")
    run_fresh(code, timeout=600)


def test_each_gufunc_is_built_once_and_unknown_names_fail():
    """The built gufunc is kept (the same object at every access, a NumPy-style gufunc with the
    layout of ``_GUFUNCS``); another missing name is an AttributeError."""
    from core.kernels import steps

    for name, (_, _, layout) in steps._GUFUNCS.items():
        first = getattr(steps, name)
        assert getattr(steps, name) is first and vars(steps)[name] is first
        assert first.signature == layout.replace(" ", "")
    with pytest.raises(AttributeError, match="no attribute 'measures'"):
        steps.measures  # noqa: B018


def test_the_built_gufunc_is_its_element_function_over_leading_axes():
    """``measure`` over a (4, 3) batch equals its element function (``_measure1``, compiled)
    called row by row: the lazy build changes how the gufunc is made, not what it computes."""
    from core.kernels import steps

    rng = np.random.default_rng(11)
    X_t = rng.normal(0.0, 1e4, (4, 3)) + [4.0e6, 1.0e6, 4.8e6]
    V_t = rng.normal(0.0, 10.0, (4, 3))
    X_s, V_s = np.array([4.05e6, 1.02e6, 4.85e6]), np.array([100.0, -50.0, 0.0])
    R_s = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    bias = rng.normal(0.0, 1.0, 5) * [5.0, 5.0, 5.0, 10.0, 1e-3]
    z, dd, dv, db = steps.measure(X_t, V_t, X_s, R_s, V_s, bias)
    for i in range(4):
        out = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 5))
        steps._measure1(X_t[i], V_t[i], X_s, R_s, V_s, bias, *out)
        for got, want in zip((z[i], dd[i], dv[i], db[i]), out, strict=True):
            assert np.array_equal(got, want) and not np.isnan(got).any()
