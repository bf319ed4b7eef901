"""The Teaching folder: app/teaching.py's sections about the result on screen, each a folder
of its own (the EKF cycle with numbers and what to look for open, the rest collapsed). With a
coupled mode in focus the first section walks through one dwell of the joint filter
(``core.api.joint_dwell``, replayed once per result, mode and dwell, then cached). The sections
computed from a result are the page's costliest part (the joint replay: 1.5-1.9 s of CPU at 100
runs, 0.6 s at 20; ``Dashboard._on_result``): the dashboard shows them last, and for an
answer that is being refined only once the refinement is there (``show(view, pending_runs=...)``)."""
from __future__ import annotations

from ..teaching import NEEDS_RESULT, SECTION_TITLES, mode_summary, teaching_sections
from ..text import MAX_SHOWN_CHARS, html_text
from ..view import View


class TeachingPanel:
    """The mode's one-line summary (``html``), then one folder per section of app.teaching."""

    def __init__(self, gui):
        with gui.add_folder("Teaching", expand_by_default=False):
            self.html = gui.add_html("")
            self.sections = {}
            for i, title in enumerate(SECTION_TITLES):
                with gui.add_folder(title, expand_by_default=i in (0, 1)):
                    self.sections[title] = gui.add_html("")

    def text(self) -> str:
        """The panel's HTML as shown: the summary, then each section under its title."""
        parts = [self.html.content]
        for title, h in self.sections.items():
            if h.content:
                parts.append(f"<h3>{html_text(title)}</h3>{h.content}")
        return "\n".join(parts)

    def show(self, view: View, scn=None, time_s: float | None = None, pending_runs: int = 0):
        """The sections of the view's estimator mode (or its first curve) at the settings of the
        scenario scn (default: the one the view's result ran), the EKF cycle at the dwell nearest
        time_s (default: the middle of the averaging window). With ``pending_runs`` (the view is
        being refined to that many runs) only the sections of the settings; those computed from
        a result say that they follow with the refined one."""
        mode = view.request.focus or view.request.modes[0]
        try:
            head = mode_summary(mode)
            scn = view.results.scenario if scn is None else scn
            results = None if pending_runs else view.results
            sections = {s.title: s.html for s in teaching_sections(mode, scn, results, time_s)}
        except ValueError as exc:
            self.html.content = f"<p>{html_text(exc, MAX_SHOWN_CHARS)}</p>"
            return
        missing = (f"<p>Follows with the refined result ({pending_runs} runs), in a few seconds.</p>" if pending_runs
                   else "<p>Needs a result.</p>")
        self.html.content = head
        for i, title in enumerate(SECTION_TITLES):
            self.sections[title].content = sections.get(title, missing if i in NEEDS_RESULT else "")
