"""LatestOnlyWorker(present_in_background=True): results are shown on a presenter thread while the
job goes on, the newest only, and wait_idle waits for the showing too."""
import threading
import time

from app.worker import LatestOnlyWorker


def test_a_preview_is_shown_while_the_job_goes_on():
    shown, threads = [], {}
    preview_shown = threading.Event()

    def compute(req, check):
        threads["job"] = threading.current_thread()
        check.interim(("preview", req))
        # the job waits for the presenter to have shown the preview: inline, this would deadlock
        assert preview_shown.wait(5), "the preview was not shown while the job ran"
        return ("full", req)

    def show(serial, req, out):
        threads.setdefault(out[0], threading.current_thread())
        shown.append(out)
        if out[0] == "preview":
            preview_shown.set()

    w = LatestOnlyWorker(compute, show, lambda *a: shown.append(a), on_interim=show, present_in_background=True)
    w.submit("a")
    assert w.wait_idle(10)
    assert shown == [("preview", "a"), ("full", "a")]
    assert threads["preview"] is not threads["job"] and threads["full"] is threads["preview"]
    w.stop()


def test_the_presenter_shows_the_newest_result_and_says_when_one_is_stale():
    shown, stale_seen = [], []
    first_showing, go_on = threading.Event(), threading.Event()

    def compute(req, check):
        for i in range(3):
            check.interim(("interim", i))
            if i == 0:
                assert first_showing.wait(5)  # the presenter is busy with interim 0
        time.sleep(0.05)  # interims 1 and 2 handed on: 2 replaced 1
        go_on.set()
        return ("full", req)

    def show(serial, req, out):
        shown.append(out)
        if out == ("interim", 0):
            first_showing.set()
            assert go_on.wait(5)
            stale_seen.append(w.presentation_stale())  # the newest is waiting: this one is stale

    w = LatestOnlyWorker(compute, show, lambda *a: shown.append(a), on_interim=show, present_in_background=True)
    w.submit("a")
    assert w.wait_idle(10)
    assert stale_seen == [True]
    assert shown[0] == ("interim", 0) and shown[-1] == ("full", "a") and ("interim", 1) not in shown
    assert not w.presentation_stale()
    w.stop()


def test_wait_idle_waits_for_the_showing():
    shown = []

    def show(serial, req, out):
        time.sleep(0.2)
        shown.append(out)

    w = LatestOnlyWorker(lambda req, check: req, show, lambda *a: shown.append(a), present_in_background=True)
    w.submit("a")
    assert w.wait_idle(10)
    assert shown == ["a"] and w.idle
    w.stop()


def test_a_failure_while_showing_is_reported_and_the_worker_goes_on():
    errors, shown = [], []

    def show(serial, req, out):
        if out == "bad":
            raise RuntimeError("cannot show")
        shown.append(out)

    w = LatestOnlyWorker(lambda req, check: req, show, lambda s, r, e, tb: errors.append(str(e)),
                         present_in_background=True)
    w.submit("bad")
    assert w.wait_idle(10)
    w.submit("good")
    assert w.wait_idle(10)
    assert errors == ["cannot show"] and shown == ["good"]
    w.stop()
