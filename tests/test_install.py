"""A real (non-editable) install: the wheel built from this tree, installed into a fresh venv,
runs ``gmti-bias run``, ``reproduce`` and ``report`` from a folder outside the checkout, and
``serve``'s default scenario resolves. Before the scenarios shipped as package data this failed
with ``.../site-packages/scenarios/paper_eds1.toml: no such scenario file`` (issue 25, item 10).

No network: the wheel is built with ``--no-build-isolation`` (setuptools from the test extras),
installed with ``--no-deps --no-index``, and the venv finds the dependencies (numpy, numba, viser,
...) through a ``.pth`` line naming this environment's site-packages. A path added by a ``.pth``
line is not a site dir, so this environment's own editable-install hook (itself a ``.pth`` file)
does not run there: ``core`` and ``app`` come from the wheel, which the first test checks.

The installed package's numba cache is seeded from this checkout's (``_seed_numba_cache``): the
same sources, so the same compiled kernels; a cold cache would make the first command compile them
again (2-3.5 minutes on 2 cores), which is the fresh checkout's cost, paid once per clone and not
what these tests are about. A kernel the checkout has not cached compiles as in any install.
"""
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest

from core import api

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "core", "app", "scenarios")
"""What the build reads: a copy of these, so the build writes nothing into the checkout."""

pytestmark = pytest.mark.slow


def _shipped_scenarios() -> set[str]:
    """Every scenario and sweep file of the top-level scenarios/ folder, as wheel paths."""
    return {"core/scenario_files/" + p.relative_to(ROOT / "scenarios").as_posix()
            for p in (ROOT / "scenarios").rglob("*.toml")}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(the wheel, the venv's bin folder, a work folder outside the checkout, the environment)."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp / "wheel")], check=True, capture_output=True, text=True)
    (wheel,) = (tmp / "wheel").glob("gmti_bias-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    (venv_site,) = venv.glob("lib/python*/site-packages")
    (venv_site / "test_environment.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    bin_dir = venv / "bin"
    subprocess.run([str(bin_dir / "python"), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
                   check=True, capture_output=True, text=True)
    _seed_numba_cache(venv_site)
    work = tmp / "elsewhere"
    work.mkdir()
    # NUMBA_CACHE_DIR: set by this process's ``import core`` to the checkout's cache; the installed
    # package chooses its own (``core.kernels.cache_folder``), seeded above
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "NUMBA_CACHE_DIR")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    return wheel, bin_dir, work, env


def _seed_numba_cache(venv_site: Path) -> int:
    """Copy the checkout's numba cache files (``*.nbi``, ``*.nbc``) into the installed package's
    cache folder and give each installed source this checkout's mtime; returns the files copied.

    ``import core`` points numba at a cache folder keyed by the kernel sources
    (``core.kernels.cache_folder``: ``core/__pycache__/numba-<key>``, the same key for the same
    sources), where numba keeps a source folder's kernels in a subfolder named by that folder's
    name and the SHA-1 of its absolute path (``UserProvidedCacheLocator.get_suitable_cache_subpath``),
    and finds an index valid for a source of the stamp (mtime, size) it was written for
    (``numba.core.caching``). The files are copied for the byte-equal sources only (a differing
    file keeps its cold cache). Before the cache moved to that folder, the files were beside each
    source (``__pycache__/*.nbi``) and this copied those; the old pattern then found none, and the
    installed commands compiled every kernel again (test_run_from_another_folder_writes_the_summary
    46 s in the fresh-clone CI)."""
    from numba.core.caching import UserProvidedCacheLocator

    from core.kernels import cache_folder

    subpath = UserProvidedCacheLocator.get_suitable_cache_subpath
    mine_cache = Path(os.environ.get("NUMBA_CACHE_DIR") or cache_folder.kernel_cache_dir(ROOT / "core"))
    theirs_cache = cache_folder.kernel_cache_dir(venv_site / "core")
    copied = 0
    for package in ("core", "app"):
        for mine in (ROOT / package).rglob("*.py"):
            cached = sorted((mine_cache / subpath(str(mine))).glob(f"{mine.stem}.*.nb[ic]"))
            theirs = venv_site / mine.relative_to(ROOT)
            if not cached or not theirs.is_file() or mine.read_bytes() != theirs.read_bytes():
                continue
            folder = theirs_cache / subpath(str(theirs))
            folder.mkdir(parents=True, exist_ok=True)
            for cache in cached:
                shutil.copy2(cache, folder / cache.name)
                copied += 1
            st = mine.stat()
            os.utime(theirs, ns=(st.st_atime_ns, st.st_mtime_ns))
    return copied


def _run(installed, *argv, timeout=600):
    _, bin_dir, work, env = installed
    r = subprocess.run([str(bin_dir / argv[0]), *argv[1:]], cwd=work, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def test_wheel_ships_every_scenario_and_the_code_comes_from_it(installed):
    wheel, bin_dir, *_ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = _shipped_scenarios() - names
    assert not missing, f"scenario files not in the wheel: {sorted(missing)}"
    r = _run(installed, "python", "-c", "import core, app, core.api as a; "
             "print(core.__file__); print(app.__file__); print(a.SCENARIO_DIR); print(a.DEFAULT_SCENARIO.is_file())")
    core_file, app_file, scenario_dir, default_exists = r.stdout.split()
    venv = bin_dir.parent
    for path in (core_file, app_file, scenario_dir):
        assert Path(path).is_relative_to(venv), f"{path}: not from the installed wheel in {venv}"
    assert Path(scenario_dir) == Path(core_file).parent / "scenario_files"
    assert default_exists == "True"


def test_run_from_another_folder_writes_the_summary(installed):
    *_, work, _ = installed
    _run(installed, "gmti-bias", "run", "--runs", "1", "--out", "X")
    summary = pd.read_csv(work / "X" / "summary.csv")
    # run's default modes (core.commands.cli: the paper's five) on the default scenario
    assert set(summary["mode"]) == set(api.PAPER_MODES)
    assert (summary["runs"] == 1).all()


def test_reproduce_and_report_from_another_folder(installed):
    *_, work, _ = installed
    # without the coupled rows and with two modes in the report: the coupled kernels would compile
    # for a minute more in the fresh install, and they are not what this test is about
    r = _run(installed, "gmti-bias", "reproduce", "--runs", "2", "--no-coupled", "--out", "R")
    assert "surveyed < non_surveyed" in r.stdout  # the paper's ranking line (core.evaluation.tables)
    assert (work / "R" / "summary.csv").is_file()
    _run(installed, "gmti-bias", "report", "--runs", "1", "--modes", "no_bias,surveyed", "--out", "report.html")
    assert (work / "report.html").read_text().lstrip().lower().startswith("<!doctype html")


def test_serve_finds_its_default_scenario(installed):
    """The scenario ``gmti-bias serve`` opens without --scenario (its parser's default, and
    app.dashboard.serve's), loaded in the installed venv; no server is started."""
    code = (
        "import argparse, inspect\n"
        "from app import cli, dashboard\n"
        "from core import api\n"
        "parser = argparse.ArgumentParser()\n"
        "cli.Serve().configure(parser)\n"
        "default = parser.parse_args([]).scenario\n"
        "assert str(inspect.signature(dashboard.serve).parameters['scenario_path'].default) == default\n"
        "print(api.load_scenario(default).source_path)\n"
        "print(len(api.list_scenarios()), len(list((api.SCENARIO_DIR / 'sweeps').glob('*.toml'))))\n"
    )
    r = _run(installed, "python", "-c", code)
    source, scenarios, sweeps = r.stdout.split()
    assert Path(source).name == "paper_eds1.toml" and Path(source).is_relative_to(installed[1].parent)
    assert int(scenarios) == len(list((ROOT / "scenarios").glob("*.toml")))
    assert int(sweeps) == len(list((ROOT / "scenarios" / "sweeps").glob("*.toml")))
