"""The dashboard's computations run on ``compute_threads`` numba threads (``api.set_compute_threads``,
thread-local): by default one, so that the browser and the server keep the other cores (the
measurement behind the default: ``app.dashboard.COMPUTE_THREADS``)."""
import threading

import numba
import pytest

pytest.importorskip("viser")

from app import cli as app_cli
from app import dashboard
from core import api
from dashboards import running_dashboard


def test_the_command_lines_default_is_the_dashboards():
    assert app_cli.COMPUTE_THREADS == dashboard.COMPUTE_THREADS == 1


def test_set_compute_threads_checks_its_value_and_is_per_thread():
    most = int(numba.config.NUMBA_NUM_THREADS)
    for bad in (0, most + 1, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"compute threads = .*\[1, "):
            api.set_compute_threads(bad)
    before = numba.get_num_threads()
    seen = {}

    def other():
        seen["set"] = api.set_compute_threads(1)
        seen["now"] = numba.get_num_threads()

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert seen == {"set": 1, "now": 1}
    assert numba.get_num_threads() == before  # the setting is the calling thread's
    assert api.set_compute_threads(None) == most


def test_the_worker_computes_on_the_threads_asked_for(monkeypatch):
    calls = []
    real = api.set_compute_threads

    def spy(n=None):
        calls.append((threading.current_thread().name, n, real(n)))
        return calls[-1][2]

    monkeypatch.setattr(api, "set_compute_threads", spy)
    with running_dashboard(runs=2, seed=3) as d:
        assert d.compute_threads == 1
    assert calls and all(name == "estimator" and n == 1 and got == 1 for name, n, got in calls), calls


@pytest.mark.parametrize(("text", "want"), [("1", 1), ("all", None), (" ALL ", None)])
def test_the_threads_option(text, want):
    assert app_cli.threads_option(text) == want


@pytest.mark.parametrize("text", ["0", "x", "1.5", "100000"])
def test_a_bad_threads_option_names_the_range(text):
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match=r"\[1, \d+\]"):
        app_cli.threads_option(text)
