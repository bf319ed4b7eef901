"""The viser dashboard: the bias estimator driven live from a browser.

    gmti-bias serve [--scenario PATH] [--host 127.0.0.1] [--port 8080] [--refine-runs 100] [--sweeps DIR]

Layout
------
GUI, top to bottom, one panel each (app/panels/): Status, Story, Playback, Results (HTLE plot,
bias plot, table, downloads, report), Consistency (NEES plot, observability), Teaching,
Scenario, Presets, Biases, Detection, Fiducials, Modes, Map, Sweeps; over the map a floating
window with the legend and the view buttons (app/panels/map.py).
Scene: app/scene.py (terrain, racetracks, aircraft, static movers, true paths, every computed
mode's tracks of run 0 up to the playback time, magnified 2-sigma ellipses, bias arrows).

Live behaviour: any estimator input submits a request to a LatestOnlyWorker (app.worker);
the websocket thread and viser's callback pool never compute. Unchanged modes are reused
(core.api.run(reuse=...)). With a measurement-driven tracker (gnn / mht), whose 20 runs take
a few seconds, a preview of PREVIEW_RUNS run(s) is shown first, then the full result; with the
oracle and modes to compute anew, a preview of ORACLE_PREVIEW_RUNS runs (its curves only).
The worker's presenter thread shows each answer while the next computes.
Playback reads the arrays of the last result only.

Recorded data: an uploaded STANAG 4607 file (Scenario folder, at most MAX_RECORDING_BYTES) is
the input instead of the simulation until a scenario is chosen: the worker decodes it once
(app.view.Recording), loads it in the scenario with the controls' values and runs
``api.run_recorded``; a file it refuses is one line naming it and the page keeps what it showed.

Untrusted text (scenario keys, values, file names and names inside an uploaded scenario)
reaches the page only through app.text (``md_text``, ``html_text``, ``one_line``). Uploads over
MAX_UPLOAD_BYTES are refused at their first (metadata) message, before viser buffers any of
the file (app.uploads).

The dashboard calls ``core.api`` and nothing else of ``core``.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from core import api

from .host import HostError, check_host
from .panels import Quiet
from .panels.consistency import ConsistencyPanel
from .panels.controls import ControlsPanel
from .panels.editing import EditPanel
from .panels.map import MapPanel
from .panels.planning import PlanPanel
from .panels.playback import PLAY_TICK_S, PlaybackPanel
from .panels.results import ALL_MOVERS, ResultsPanel
from .panels.scenario import ScenarioPanel
from .panels.status import StatusPanel
from .panels.story import StoryPanel, StoryStep
from .panels.sweep import SweepPanel
from .panels.teaching import TeachingPanel
from .text import describe
from .uploads import MAX_UPLOAD_BYTES
from .view import Recording, Request, View, make_view
from .worker import LatestOnlyWorker

__all__ = ["ANSWER_THREADS", "COMPUTE_THREADS", "Dashboard", "HostError", "MAX_UPLOAD_BYTES", "ORACLE_PREVIEW_RUNS",
           "PREVIEW_RUNS", "REFINE_RUNS", "check_host",
           "serve"]

REFINE_RUNS = 100
"""Runs the served dashboard refines each oracle answer to while nothing changes (the first
answer, at the Monte-Carlo runs asked for, is not delayed: a change abandons the refinement)."""

CURVES_FIRST_S = 0.3
"""Pause between sending a result's curves and computing the rest of the page (the table's
summary: the bootstrap intervals and the bound, about a second of Python at 20 runs). Without it
that work holds the interpreter and a core while viser sends the curves and the browser draws
them: the curve reached the browser 2.0-2.5 s after a slider release (median of 8) instead of
0.8-0.9 s (`gmti-bias bench-dashboard`)."""

COMPUTE_THREADS = 1
"""numba threads of the dashboard's computations (``gmti-bias serve --threads``). One: the browser
and the server share the cores with the computation, and the tracker's parallel phases waiting
on a core the browser holds made the answers slower: `gmti-bias bench-dashboard --association
mht --trials 4` on this 2-core machine, one thread: the first curve 0.67-0.68 s
after a release and the full 20 runs after 5.3 s (medians); two threads: 1.01-1.05 s and
6.7-7.1 s. With the browser on another machine, more may pay (``--threads``)."""

PREVIEW_RUNS = 1
"""Runs of the quick first answer with a gnn / mht tracker (one run: `api.run` of the six modes
a bias slider recomputes but no_bias, surveyed@coupled among them, paper scenario, mht, one thread,
0.73-0.76 s; the browser's first curve about 1.2 s after a release, the 20 runs 8-9 s: `gmti-bias
bench-dashboard --association mht`, docs/dashboard.md)."""

ORACLE_PREVIEW_RUNS = 2
"""Runs of the quick first answer with the oracle whenever modes are to be computed anew
(``api.modes_to_compute``; 20 runs of a coupled mode with the decoupled ones: 1.2-1.6 s of CPU on
this machine, of the five decoupled modes alone 1.1-1.3 s to the first curve). Most of a preview is the
per-dwell cost of the two dwell loops, nearly the same at
any runs: ``api.run`` of the five modes a bias slider recomputes (non_surveyed@coupled among them),
CPU time of one thread, medians of 5 at load average 9-11: 0.40-0.42 s at 1 run, 0.47-0.56 s at 2,
0.53-0.58 s at 4. Two runs, then: less than four, and still a spread over runs in the plot. The
preview says so (*Preview* and its runs in the status line, its wider spread in the plot) and
shows only those (``_on_result``); the full answer follows, then the refinement. Decoupled
modes alone are previewed too: `gmti-bias bench-dashboard --trials 3 --fiducials surveyed` (five
decoupled modes), in turn on one state of the machine, without -> with their preview: the first
new curve after a slider 1.25 -> 0.62 s (medians of 6), a preset click 1.28 -> 0.53 s (of 3),
the 100-run curves 6.54 -> 7.99 s (the preview's CPU comes before them)."""

ANSWER_THREADS = 1
"""Python threads of an oracle answer's dwell loops when it computes coupled and decoupled modes
(``api.run(threads=...)``: the two loops side by side; the same numbers). One: on this 2-core
machine, shared with the browser and other work, two did not pay: ``api.run`` of the six modes
(non_surveyed@coupled among them), in turn in one process at load average 4, 1.80 s at 20 runs
and 6.93 s at 100 on one thread, 1.94 s and 7.60 s on two (medians of 3 and 2); only with the
machine loaded twice as much did two threads finish sooner (5.9 s against 9.0 s at 20 runs), by
taking a larger share of the cores. The compiled steps release the interpreter, so the loops
overlap where they compute, but their Python per dwell takes turns. Decoupled modes alone
always run on one thread: with their runs cut in two slices (the Python per dwell once per
slice, under one interpreter lock) the preset buttons' computations took 1.4-1.7 s against
0.8-1.0 s on one thread in an A-B pair of `gmti-bias bench-dashboard` (load average 2-4)."""


class RecordingRefused(ValueError):
    """An uploaded STANAG 4607 file the worker could not decode or load (one line naming it)."""


RECORDED_APPLIES = ("Recorded data: the estimator's prior (Biases: σ and τ), the association, the fiducials, "
                    "the static movers used and the curves apply; the truth's settings do not (the biases "
                    "and random errors the simulation draws, Detection's rates, seed and Monte-Carlo runs: "
                    "a recording is one run). The measurement σ's are the reports' own where they carry "
                    "them (the notes say so).")
"""What the page says about the controls while a recording is the input."""


class Dashboard:
    """The dashboard on a viser server. ``Dashboard(server, scenario_path)``; ``close()`` stops it.

    Composes the panels (``status``, ``playback``, ``results``, ``scenario``, ``controls``,
    ``map``, ``teaching``), wires one panel's events to the others, and turns the controls into
    requests for the worker and the worker's results into what the panels show.

    Threads and shared state
    ------------------------
    viser's callback pool (GUI callbacks, connects, uploads; many at once), the compute worker
    (``worker``) and its presenter thread (``_on_result``), the playback thread and upload-refusal
    threads all touch the page. ONE lock, ``_lock`` (re-entrant), guards every piece of state more
    than one of them reads or writes:

    ============  ===================================================  ==========================
    owner         state                                                written by
    ============  ===================================================  ==========================
    Dashboard     ``base`` / ``_scenario_name``: the scenario edited   scenario / upload callbacks
                  ``view``: the result shown                           the worker
                  ``_quiet``: controls being set from code             whoever sets them
    StatusPanel   the error shown and its source                       any thread
    ResultsPanel  the HTLE plot's curves and cursor dwell              the worker; playback moves
    MapPanel      static layers' handles, follow table, frame flags    the worker; callbacks
    PlotsPane     the newest PlotSpec of each plot, the open flag      the worker, playback, open/close
    PlaybackPanel playing                                              the play button
    ScenarioPanel the dropdown's table of files and uploads            upload callbacks
    ============  ===================================================  ==========================

    GUI values themselves are viser's (handles are safe to read and set from any thread). Under
    the lock code may set handles and scene nodes (viser only queues messages) but never
    computes a result, parses an upload, waits for the worker or sleeps: the worker computes
    outside it (reading ``view`` once, for reuse), a result's panels are computed outside it
    and sent under it only while that result is still the one shown, uploads are parsed outside
    it, and a map frame is drawn from a copy taken under it (by the thread that asked, unless
    that thread holds the lock already, as when a new scenario moves the time slider). viser's
    event loop never takes it (app.uploads).
    """

    def __init__(self, server, scenario_path=api.DEFAULT_SCENARIO, runs: int = 20, seed: int = 1,
                 refine_runs: int = 0, sweeps_dir=None, compute_threads: int | None = COMPUTE_THREADS):
        self.server = server
        self.compute_threads = compute_threads
        """numba threads of the worker's computations (``api.set_compute_threads``; None: all)."""
        self._lock = threading.RLock()
        self._quiet = Quiet(self._lock)
        scenario_path = Path(scenario_path)
        self._base = api.load_scenario(scenario_path)
        self._scenario_name = scenario_path.name
        self._view: View | None = None
        self._recording: Recording | None = None  # an uploaded .4607 file: the input instead of a simulation
        self.refine_runs = int(refine_runs)
        """Runs computed in the background after each answer while nothing changes (0: none)."""
        self._reuse: dict[int, api.Results] = {}  # runs -> the worker's last result at those runs (modes reused)
        self._computed = 0  # computations finished (the first compiles the filters)
        self._stop = threading.Event()
        self.worker = LatestOnlyWorker(self._compute, self._on_result, self._on_error, self._on_progress,
                                       on_interim=self._on_result, present_in_background=True)

        server.scene.set_up_direction("+z")
        server.gui.configure_theme(control_width="large")
        gui, lock, scn = server.gui, self._lock, self._base
        self.status = StatusPanel(gui, lock)
        self.story = StoryPanel(gui, self.apply_story_step, on_camera=self._every_camera)
        self.playback = PlaybackPanel(gui, lock, scn)
        self.results = ResultsPanel(gui, server, lock, scn, lambda: self.view, lambda: self.playback.time_s,
                                    report_text=lambda: self.teaching.text())
        self.consistency = ConsistencyPanel(gui, server, lock, lambda: self.view)
        self.consistency.use_pane(self.results.plots_pane)  # its NEES plot in the expanded plots pane too
        self.teaching = TeachingPanel(gui)  # beside the plots it explains
        self.scenario = ScenarioPanel(gui, server, lock, self._quiet, self.status, scenario_path, runs, seed,
                                      on_scenario=self._use_scenario, on_preset=self.apply_preset,
                                      settings=self._settings, on_recording=self.use_recording)
        self.controls = ControlsPanel(gui, scn)
        self.map = MapPanel(gui, server, lock, lambda: self.view, self.playback)
        self.editing = EditPanel(gui, server, lock, self.status, scenario=self.current_scenario, base=lambda: self.base,
                                 use=lambda scn: self._use_scenario(scn, self._scenario_name), legend=self.map)
        self.planning = PlanPanel(gui, server, lock, self.status, scenario=self.current_scenario, edits=self.editing,
                                  seed=lambda: int(self.scenario.seed.value), legend=self.map)
        self.sweeps = SweepPanel(gui, lock, self._quiet, self.status, self.load_point, results_dir=sweeps_dir)
        self._wire()
        self._player = threading.Thread(target=self._play_loop, name="playback", daemon=True)
        self._player.start()
        self.submit()

    def _wire(self):
        """What one panel's controls do to the others."""
        for h in (*self.controls.inputs(), self.scenario.seed, self.scenario.runs):
            h.on_update(lambda e: self.submit())
        self.playback.time_slider.on_update(lambda e: self.render_frame())
        self.server.on_client_connect(self.map.on_connect)
        self.server.on_client_disconnect(self.map.on_disconnect)

    # ------------------------------------------------------------------ shared state

    @property
    def base(self):
        """The scenario the controls edit (a file's or an upload's, as loaded)."""
        with self._lock:
            return self._base

    @property
    def view(self) -> View | None:
        """The result the page shows (None before the first)."""
        with self._lock:
            return self._view

    def current_scenario(self):
        """The scenario with the controls' values."""
        with self._lock:
            return api.with_overrides(self._base, **self.controls.overrides())

    def _settings(self):
        """(the scenario with the controls' values, the name of the scenario edited)"""
        with self._lock:
            return self.current_scenario(), self._scenario_name

    @property
    def recording(self) -> Recording | None:
        """The uploaded STANAG 4607 file the estimation runs on (None: the scenario's simulation)."""
        with self._lock:
            return self._recording

    def use_recording(self, recording: Recording | None):
        """Estimate on this recording from now on (decoded by the worker, in the scenario
        edited: its terrain, prior, taus and tracker); None: back to the simulation. One request."""
        with self._lock:
            self._recording = recording
            self.status.clear_error()
            self.scenario.show_recording(recording, RECORDED_APPLIES)
            self.submit()

    def _use_scenario(self, scn, name: str):
        """Edit this scenario from now on: its values in the controls, then one request (a
        recording shown so far is left: the simulation of this scenario is the input again)."""
        with self._lock:
            self._base, self._scenario_name = scn, name
            self._recording = None
            self.scenario.show_recording(None, "")
            self.status.clear_error()
            with self._quiet:
                self._show_scenario(scn)
            self.submit()

    def _show_scenario(self, scn):
        self.controls.set_from(scn)
        self.playback.set_span(scn)
        self.results.set_scenario(scn)

    def apply_preset(self, curves, sources):
        """Paper Fig. 4 case: the scenario's own bias and noise values, these curves and fiducials."""
        with self._lock:
            with self._quiet:
                self.controls.set_curves(curves, sources)
                self._show_scenario(self._base)
            self.submit()

    def _every_camera(self, which: str):
        """Every browser's map to a view ("region" or "theatre"), as a story step asks."""
        for client in self.server.get_clients().values():
            self.map.set_camera(client, which)

    def apply_story_step(self, step: StoryStep):
        """A story step: the scenario's own values, the step's curves and fiducials, one request."""
        self.apply_preset(step.curves, step.fiducials or ())

    # ------------------------------------------------------------------ requests and results

    def submit(self) -> int | None:
        """Ask the worker for the results of the current controls (latest request wins)."""
        with self._lock:
            if self._quiet.on:
                return None
            modes = self.controls.curve_modes()
            if not modes:
                self.status.show_error("Nothing to compute: choose the estimator's fiducials (Fiducials) or at "
                                       "least one curve (Modes).", "compute")
                return None
            self.status.clear_error("input")  # a refused upload's message stays until the next change
            req = Request(self._base, tuple(sorted(self.controls.overrides().items())), modes,
                          self.controls.focus_mode(), int(self.scenario.runs.value), int(self.scenario.seed.value),
                          recording=self._recording)
            self.status.computing(first=self._computed == 0)
            return self.worker.submit(req)

    def _compute(self, req: Request, check) -> View:
        """The worker's job (its thread, no lock held): a preview first where the full answer
        takes seconds (a tracker's, or the oracle's with a coupled mode), then the result; with
        ``refine_runs``, that result is shown and more runs follow while nothing changes (oracle
        association only: a tracker's 20 runs take seconds). The presenter shows each answer
        while the next computes (``LatestOnlyWorker(present_in_background=True)``); every answer
        reuses the modes that did not change since the last answer at its runs."""
        t0 = time.perf_counter()
        api.set_compute_threads(self.compute_threads)  # this (the worker's) thread's, see COMPUTE_THREADS
        scn = api.with_overrides(req.base, **dict(req.overrides))
        if req.recording is not None:
            return self._compute_recorded(req, scn, check, t0)
        oracle = scn.tracker.association == "oracle"
        todo = (api.modes_to_compute(scn, req.modes, req.runs, req.seed, reuse=self._reuse.get(req.runs))
                if oracle else ())
        coupled = {m.coupled for m in todo}
        # two threads only for the coupled and the decoupled loops side by side: a loop's runs cut
        # in two slices run its Python per dwell twice, one slice after the other (see ANSWER_THREADS)
        threads = ANSWER_THREADS if coupled == {True, False} else 1
        if not oracle:
            preview_runs = PREVIEW_RUNS
        elif todo:
            preview_runs = ORACLE_PREVIEW_RUNS  # modes to compute anew: a preview first
        else:
            preview_runs = req.runs
        full = check
        if preview_runs < req.runs:
            # the full answer takes seconds: answer with a preview of fewer runs first
            share = preview_runs / (preview_runs + req.runs)
            res = self._run(scn, req, preview_runs, threads, lambda done, total: check(share * done, total))
            check.interim(make_view(req, res, time.perf_counter() - t0, preview=True))

            def full(done, total):
                return check(share * total + (1 - share) * done, total)

        res = self._run(scn, req, req.runs, threads, full)
        check(0, 0)
        refine = self.refine_runs if oracle and self.refine_runs > req.runs else 0
        view = make_view(req, res, time.perf_counter() - t0, refining=refine)
        if not refine:
            return view
        check.interim(view)  # the first answer; then refine_runs runs drawn from the same seed (a new set)
        t1 = time.perf_counter()
        more = self._run(scn, req, refine, threads, check)
        check(0, 0)
        return make_view(req, more, time.perf_counter() - t1)

    def _run(self, scn, req: Request, runs: int, threads: int, progress) -> api.Results:
        """``api.run`` of the request at these runs, reusing the unchanged modes of the last
        result at the same runs (kept for the next request)."""
        res = api.run(scn, req.modes, runs=runs, seed=req.seed, progress=progress, reuse=self._reuse.get(runs),
                      threads=threads)
        self._reuse[runs] = res
        return res

    def _compute_recorded(self, req: Request, scn, check, t0: float) -> View:
        """A recording's job (the worker's thread): decode the upload (once), load it in the
        scenario with the controls' values, run the modes a recording allows (the others left
        out with core's one-line reason, shown on the page)."""
        try:
            mission = api.load_dwells([req.recording.decoded()], scn)
        except Exception as exc:  # noqa: BLE001 - the file is refused in one line naming it
            msg = describe(exc)
            name = req.recording.name
            raise RecordingRefused(f"Upload refused: {msg if msg.startswith(name) else f'{name}: {msg}'}") from None
        check(0, 1)
        modes, left_out = api.recorded_modes(mission, req.modes)
        if not modes:
            raise ValueError("Nothing to compute on the recording: " + "; ".join(left_out))
        res = api.run_recorded(mission, modes, association=scn.tracker.association, progress=check)
        check(0, 0)
        return make_view(req, res, time.perf_counter() - t0, left_out=left_out)

    def _on_progress(self, serial, fraction):
        self.status.set_progress(fraction)

    def _on_error(self, serial, req, exc, tb):
        # the page shows one line; the server log keeps the traceback for whoever runs it
        if not isinstance(exc, (api.ScenarioError, ValueError)) and tb:
            print(f"[gmti-bias] computation failed:\n{tb}", file=sys.stderr, flush=True)
        if isinstance(exc, RecordingRefused):
            with self._lock:  # a refused file is no input: the page goes back to what it showed
                if req is not None and self._recording is req.recording:
                    self._recording = None
                    self.scenario.show_recording(None, "")
            self.status.show_error(describe(exc), "input")
            self.status.not_computed()
            if req is not None:
                self.scenario.refused_later(req.recording, self.status.error or describe(exc))
            return
        self.status.show_error(describe(exc), "compute")
        self.status.not_computed()

    def _on_result(self, serial, req, view: View):
        """A result (or a preview) from the worker, on its presenter thread: show it in every
        panel. When a newer answer waits to be shown (``worker.presentation_stale``), the panels
        not yet shown are left to it: it is shown next, in full. An oracle preview shows its
        curves (their spread over its runs) and the status line (its runs) only: the rest of the
        page, whose bound and intervals cost about a second of Python, waits for the full answer
        that follows it, as it waited for the answer before previews."""
        with self._lock:
            self._view = view
            self._computed += 1
        stale = self.worker.presentation_stale
        # the curves first, in their own batch, so that the browser draws them before it
        # rebuilds the map's layers; the panels compute outside the lock and take it to send
        with self.server.atomic():
            self.results.show_options(view)
            self.map.show_follow_options(view)
            self.results.show_curves(view)
            self.status.show_result(view, notes=False)  # the notes need the summary: with the table
        self.server.flush()
        if self.server.get_clients():
            time.sleep(CURVES_FIRST_S)  # let viser send the curves and the browser draw them first
        if stale() or (view.preview and view.results.scenario.tracker.association == "oracle"):
            return  # an oracle preview: its curves and status only, the full answer follows in a second
        with self.server.atomic():
            self.results.show_bias(view)
            if stale():
                return
            self.results.show_table(view)
            if stale():
                return
            self.consistency.show(view)
            if stale():
                return
            shown_target = self.results.htle_target.value
            self.story.show(view, None if shown_target == ALL_MOVERS else shown_target)
            self.map.show_static(view)
            self.editing.show(self.base)  # the drag handles follow the scenario edited
            self.planning.show(self.base)  # its movers as the Plan folder's targets
            self.status.show_result(view)  # now with its notes
        self.render_frame()
        if stale():
            return
        # the lesson last, the costliest part of the page (the joint replay, core.api.joint_dwell);
        # of an answer being refined, only its settings' sections: the refinement computes in the
        # meantime and the rest follows with it (the CPU numbers in docs/dashboard.md)
        with self.server.atomic():
            self.teaching.show(view, pending_runs=view.refining)  # at the settings of the result shown
        if serial == self.worker.submitted:  # not when a newer request has failed since
            self.status.clear_error("compute")  # the inputs are good again

    def load_point(self, settings: dict):
        """A sweep point's settings (key path -> file value) applied to the scenario edited
        (``api.with_overrides``; a ScenarioError names a bad one): it becomes the scenario edited,
        its values shown in the controls, then one request."""
        with self._lock:
            base, name = self._base, self._scenario_name
        self._use_scenario(api.with_overrides(base, **settings), name)

    # ------------------------------------------------------------------ playback

    def render_frame(self):
        """The playback time moved (or a new result came): the HTLE cursor and the map's frame."""
        self.results.move_cursor(self.playback.time_s)
        self.map.request_frame()

    def _play_loop(self):
        while not self._stop.wait(PLAY_TICK_S):
            if self.view is not None:
                self.playback.step(PLAY_TICK_S)

    def close(self):
        self._stop.set()
        self.worker.stop()
        self.planning.close()


def serve(scenario_path=api.DEFAULT_SCENARIO, host: str = "127.0.0.1", port: int = 8080, runs: int = 20,
          seed: int = 1, block: bool = True, refine_runs: int = REFINE_RUNS, sweeps_dir=None,
          compute_threads: int | None = COMPUTE_THREADS):
    """Start the dashboard; print its address; with block, serve until interrupted.

    Raises HostError (a ValueError) at once for an address that cannot be served on, and
    ScenarioError for a bad scenario file, both before a server starts.
    """
    import viser

    check_host(host)
    scn_path = Path(scenario_path)
    api.load_scenario(scn_path)  # a bad file fails here, before a server starts
    server = viser.ViserServer(host=host, port=port, label="gmti-bias")
    dash = Dashboard(server, scn_path, runs=runs, seed=seed, refine_runs=refine_runs, sweeps_dir=sweeps_dir,
                     compute_threads=compute_threads)
    shown = "127.0.0.1" if host in ("0.0.0.0", "", "::") else host
    if ":" in shown:
        shown = f"[{shown}]"  # an IPv6 address in a URL
    print(f"gmti-bias dashboard on http://{shown}:{server.get_port()}  (scenario {scn_path}; Ctrl-C stops)",
          flush=True)
    if not block:
        return server, dash
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        dash.close()
        server.stop()
    return server, dash
