"""The package list, beside pyproject.toml (which holds everything else): the packages that
``find_packages`` finds in core/ and app/, plus the top-level ``scenarios/`` folder shipped inside
the package as ``core/scenario_files`` (its ``*.toml`` files are package data, see pyproject.toml), so
that an installed wheel finds the default scenarios and the example sweeps through
``importlib.resources`` (``core.api.SCENARIO_DIR``). pyproject.toml alone cannot map a folder
outside core/ into it; the folder stays at the top for the checkout and the editable install.
"""
from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["core", "core.*", "app", "app.*"])
    + ["core.scenario_files", "core.scenario_files.sweeps", "core.scenario_files.sweeps.variants"],
    package_dir={"core.scenario_files": "scenarios"},
)
