"""The top of the page: status line, progress bar and the red error box."""
from __future__ import annotations

import threading

from ..text import md_text, one_line
from ..view import View


class StatusPanel:
    """What the dashboard is doing, and the last error.

    The error shown (message and where it came from: "input" for a control or an upload,
    "compute" for a computation) is written by GUI callbacks, the worker and upload threads:
    guarded by the dashboard's lock.
    """

    def __init__(self, gui, lock: threading.RLock):
        self._lock = lock
        self._error: tuple[str, str] | None = None
        self.line = gui.add_markdown("**Starting…**")
        self.progress = gui.add_progress_bar(0.0, animated=True, visible=False)
        self.error_box = gui.add_markdown("", visible=False)

    @property
    def error(self) -> str | None:
        """The message in the error box (None when it is hidden)."""
        with self._lock:
            return None if self._error is None else self._error[0]

    def show_error(self, msg: str, source: str = "input"):
        """Show a message (plain, untrusted text: escaped here) in the red box of every page."""
        msg = one_line(msg)
        with self._lock:
            self._error = (msg, source)
            self.error_box.content = f"<span style='color:#c0392b'>⚠ {md_text(msg)}</span>"
            self.error_box.visible = True

    def clear_error(self, source: str | None = None):
        """Hide the error box (only if its message came from ``source``, when given)."""
        with self._lock:
            if self._error is not None and source in (None, self._error[1]):
                self._error = None
                self.error_box.visible = False

    def computing(self, first: bool = False):
        """A computation started; the first of the process also compiles the filters."""
        # measured on a 2-core machine with an empty numba cache: the first result after 11 s
        # (9 s of it compiling), 3 s once the compiled filters are cached (README, The dashboard)
        self.line.content = ("**Computing…** first start: compiling the filters (about 10 s, once per "
                             "installation; later starts load them in about a second)" if first else "**Computing…**")
        self.progress.value = 0.0
        self.progress.visible = True

    def set_progress(self, fraction: float):
        self.progress.value = float(100.0 * fraction)

    def not_computed(self):
        self.progress.visible = False
        self.line.content = "**Not computed** (see the error below); the last results stay shown."

    def show_result(self, view: View, notes: bool = True):
        """The status line of a result; with notes, the result's notes under it (they need the
        summary, whose bound takes about a second at 20 runs: the dashboard sends the curves
        first and the notes with the table)."""
        req, res = view.request, view.results
        if view.preview:
            self.line.content = (f"**Preview**: {len(req.modes)} modes × {res.runs} run "
                                 f"({md_text(res.scenario.tracker.association)}), seed {req.seed}, in "
                                 f"{view.computed_s:.2f} s; computing {req.runs} runs…")
            return
        self.progress.visible = bool(view.refining)
        self.progress.value = 0.0
        reused = len(req.modes) - len(view.recomputed)
        runs = (f"{res.runs} runs" if res.runs == req.runs else
                f"{res.runs} runs (refined in the background from the {req.runs} asked for)")
        if view.recorded:  # one recorded run, every mode computed; the modes left out are in the notes
            reused = 0
            what = f"{len(res.mode_names)} modes on the recording {md_text(req.recording.name)}"
        else:
            what = f"{len(req.modes)} modes × {runs}, seed {req.seed}"
        self.line.content = (f"**Ready**: {what}, "
                             f"in {view.computed_s:.2f} s" + (f" ({reused} reused)" if reused else "")
                             + (f"; refining to {view.refining} runs in the background…" if view.refining else "")
                             + ("".join(f"  \n*Note*: {md_text(one_line(n))}"
                                        for n in (*res.notes(), *view.left_out)) if notes else ""))
