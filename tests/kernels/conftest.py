"""The kernel tests' shared world: the default scenario prepared once per test module."""
import pytest

from core import api


@pytest.fixture(scope="module")
def world():
    return api.prepare(api.load_scenario(api.DEFAULT_SCENARIO))
