"""Helpers of the dashboard tests (tests/app/): a dashboard on a free port with its first
result, for each module's own ``dash`` fixture (the runs and seed differ), the wait for its
worker, and a stand-in for the GUI event a button's callback gets (``FakeEvent``: its client
keeps the files the page would send to the browser)."""
import contextlib


@contextlib.contextmanager
def running_dashboard(runs: int, seed: int, **kwargs):
    """A Dashboard on 127.0.0.1 (a free port) once its first result is there; stopped on exit."""
    import viser

    from app.dashboard import Dashboard

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = Dashboard(server, runs=runs, seed=seed, **kwargs)
    try:
        assert d.worker.wait_idle(180)
        yield d
    finally:
        d.close()
        server.stop()


def settle(d, timeout_s=180):
    """The dashboard's results once its worker is idle."""
    assert d.worker.wait_idle(timeout_s)
    return d.view.results


class FakeClient:
    """What a callback reads of viser's client: its id, and ``send_file_download`` (kept in ``files``)."""

    def __init__(self):
        self.files = {}
        self.client_id = -1

    def send_file_download(self, name, content, **kw):
        self.files[name] = content


class FakeEvent:
    """A GUI event of one ``FakeClient``."""

    def __init__(self):
        self.client = FakeClient()
        self.client_id = -1
