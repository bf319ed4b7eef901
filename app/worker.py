"""A background worker that computes only the latest request.

The dashboard submits a request on every change of an estimator input; a slider drag sends
many. The worker keeps at most one request waiting: a newer one replaces it, and a job in
progress is abandoned at its next progress check (``Superseded``) once a newer request is
waiting, so the result shown is always that of the last input, about one computation after
it arrived. Work never runs on viser's websocket thread or its callback pool.

With ``present_in_background`` the results are handed to a second thread, the presenter, which
calls ``on_interim`` / ``on_result`` while the job goes on computing (a preview is shown while
the full answer computes, the full answer while the refinement computes). The presenter, too,
keeps only the newest result: one handed on while another is being shown replaces any waiting,
and ``presentation_stale()`` tells the one being shown that a newer one waits (it may stop
early: the newer one is shown next).
"""
from __future__ import annotations

import sys
import threading
import traceback
from collections.abc import Callable
from typing import Any


class Superseded(Exception):
    """Raised inside a job when a newer request is waiting: the job's result would be stale."""


class _Check:
    """The ``check`` a job gets: ``check(done, total)`` reports progress, ``check.interim(result)``
    shows a partial result (a preview) before the job ends; both raise Superseded once a newer
    request is waiting."""

    def __init__(self, worker: LatestOnlyWorker, serial: int, request):
        self._worker, self._serial, self._request = worker, serial, request

    def __call__(self, done, total):
        w = self._worker
        if w._newer_waiting():
            raise Superseded
        if w._on_progress is not None and total:
            w._on_progress(self._serial, done / total)

    def interim(self, result):
        w = self._worker
        if w._newer_waiting():
            raise Superseded
        if w._present_in_background:
            w._hand_on(self._serial, self._request, result, interim=True)
        else:
            (w._on_interim or w._on_result)(self._serial, self._request, result)


class LatestOnlyWorker:
    """One thread running ``compute(request, check)`` for the newest submitted request.

    compute : (request, check) -> result. ``check(done, total)`` reports progress and raises
        Superseded when a newer request is waiting; call it often. ``check.interim(result)``
        hands a partial result to ``on_interim`` while the job goes on.
    on_result : (serial, request, result) -> None, on the worker thread.
    on_error : (serial, request, exception, traceback text) -> None, on the worker thread.
    on_progress : (serial, fraction 0..1) -> None, optional.
    on_interim : (serial, request, partial result) -> None, optional (default: on_result).
    present_in_background : on_interim and on_result on a presenter thread of their own, the
        newest result only (module docstring); else on the worker thread, in turn with the job.
    """

    def __init__(self, compute: Callable[[Any, Callable], Any], on_result, on_error, on_progress=None,
                 name: str = "estimator", on_interim=None, present_in_background: bool = False):
        self._compute = compute
        self._on_result = on_result
        self._on_error = on_error
        self._on_progress = on_progress
        self._on_interim = on_interim
        self._present_in_background = bool(present_in_background)
        self._cond = threading.Condition()
        self._pending: tuple[int, Any] | None = None
        self._serial = 0
        self._busy = False
        self._stopped = False
        self._to_present: tuple | None = None  # (serial, request, result, interim) waiting for the presenter
        self._presenting = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()
        if self._present_in_background:
            self._presenter = threading.Thread(target=self._present_loop, name=f"{name}-presenter", daemon=True)
            self._presenter.start()

    def submit(self, request) -> int:
        """Queue a request (replacing any waiting one); returns its serial number."""
        with self._cond:
            self._serial += 1
            self._pending = (self._serial, request)
            self._cond.notify_all()
            return self._serial

    @property
    def submitted(self) -> int:
        """Requests submitted so far (the serial number of the last)."""
        with self._cond:
            return self._serial

    def _idle(self) -> bool:
        return self._pending is None and not self._busy and self._to_present is None and not self._presenting

    @property
    def idle(self) -> bool:
        with self._cond:
            return self._idle()

    def wait_idle(self, timeout_s: float = 60.0) -> bool:
        """Block until nothing is waiting, running or being shown (for tests and the CLI); False
        on timeout."""
        with self._cond:
            return self._cond.wait_for(self._idle, timeout=timeout_s)

    def presentation_stale(self) -> bool:
        """True while a newer result waits for the presenter than the one it is showing."""
        with self._cond:
            return self._to_present is not None or self._stopped

    def _hand_on(self, serial, request, result, interim: bool) -> None:
        with self._cond:
            self._to_present = (serial, request, result, interim)
            self._cond.notify_all()

    def _present_loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._to_present is not None or self._stopped)
                if self._stopped:
                    return
                serial, request, result, interim = self._to_present
                self._to_present = None
                self._presenting = True
            try:
                show = (self._on_interim or self._on_result) if interim else self._on_result
                show(serial, request, result)
            except Exception as exc:  # noqa: BLE001 - showing failed: report it, keep serving
                self._report(serial, request, exc)
            finally:
                with self._cond:
                    self._presenting = False
                    self._cond.notify_all()

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._stopped = True
            self._pending = None
            self._cond.notify_all()
        self._thread.join(timeout_s)
        if self._present_in_background:
            self._presenter.join(timeout_s)

    def _newer_waiting(self) -> bool:
        with self._cond:
            return self._pending is not None or self._stopped

    def _report(self, serial, request, exc) -> None:
        """Hand a failure to on_error; one that fails itself (or a MemoryError while formatting
        the traceback) must not end the thread, so it goes to stderr in one line."""
        try:
            self._on_error(serial, request, exc, traceback.format_exc())
        except Exception as again:  # noqa: BLE001
            print(f"[{self._thread.name}] on_error failed: {type(again).__name__}: {again}; "
                  f"job error: {type(exc).__name__}: {exc}".replace("\n", " "), file=sys.stderr)

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._stopped)
                if self._stopped:
                    return
                serial, request = self._pending
                self._pending = None
                self._busy = True

            check = _Check(self, serial, request)
            try:
                result = self._compute(request, check)
                if self._newer_waiting():  # finished, but a newer input is waiting: skip the stale result
                    raise Superseded
                if self._present_in_background:
                    self._hand_on(serial, request, result, interim=False)
                else:
                    self._on_result(serial, request, result)
            except Superseded:
                pass  # a newer request is waiting: it is the next job
            except Exception as exc:  # noqa: BLE001 - the job failed: report it, keep serving
                self._report(serial, request, exc)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
