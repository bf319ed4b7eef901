"""The viser dashboard: the bias estimator driven live from a browser.

    gmti-bias serve [--scenario PATH] [--host 127.0.0.1] [--port 8080]

Layout
------
Scene (km, region frame: x east, y north, z up; north-up top view): terrain (shaded relief
or contours), sensor racetracks (legs in the sensor's colour, turns grey, where it reports
nothing), each aircraft and its line of sight to the region centre, static movers (marked as
surveyed / non-surveyed fiducials or unused), the movers' true paths, every computed mode's
tracks (run 0) up to the playback time, 2-sigma ellipses of the tracks and of each sensor's
bias uncertainty mapped to the ground, and optional bias arrows. Errors of a few metres are
invisible on a 200 km map, so track errors and ellipses are drawn magnified (sliders, shown
in the map folder).

GUI: Status, Scenario, Presets, Biases, Fiducials, Modes, Playback, Results (HTLE plot,
bias plot, table, export), Map, Teaching.

Live behaviour: any estimator input submits a request to a LatestOnlyWorker (app.worker);
the websocket thread and viser's callback pool never compute. Unchanged modes are reused
(core.api.run(reuse=...)). With a measurement-driven tracker (gnn / mht), whose runs take
about a second each, a preview of PREVIEW_RUNS run(s) is shown first, then the full result.
Playback reads the arrays of the last result only.

Untrusted text: scenario keys, values, file names and the names inside a scenario come from
whoever uploads a file and are shown in every connected page. They reach the page only through
``md_text`` (markdown: viser's markdown renders raw HTML), ``html_text`` (``add_html``) or as
plain text (dropdown options, notifications, scene labels: React / canvas text, never HTML).
Uploads over MAX_UPLOAD_BYTES are refused at their first (metadata) message, before viser
buffers any of the file (``Dashboard._guard_uploads``).

The dashboard calls ``core.api`` and nothing else of ``core``.
"""
from __future__ import annotations

import html
import io
import re
import socket
import sys
import threading
import time
import unicodedata
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from core import api

from . import drawing
from .teaching import teaching_html
from .worker import LatestOnlyWorker

REFERENCE = ("no_bias", "bias_comp", "ignore")
SOURCES = ("surveyed", "non_surveyed", "tracks")
ALL_CURVES = ("no_bias", "bias_comp", "ignore", "surveyed", "non_surveyed", "tracks")
# (core.api.BIAS_COMPONENTS name, label, display unit, factor from SI)
COMPONENT_LABELS = (("x_m", "platform east bias", "m", 1.0), ("y_m", "platform north bias", "m", 1.0),
                    ("z_m", "platform up bias", "m", 1.0), ("range_m", "range bias", "m", 1.0),
                    ("azimuth_rad", "azimuth bias", "mrad", 1000.0))
assert tuple(c[0] for c in COMPONENT_LABELS) == api.BIAS_COMPONENTS


@dataclass(frozen=True)
class SliderSpec:
    """A GUI slider bound to a scenario key (file units)."""

    key: str
    label: str
    lo: float
    hi: float
    step: float


BIAS_SLIDERS = (
    SliderSpec("bias.range_sigma_m", "range σ (m)", 0.0, 30.0, 0.5),
    SliderSpec("bias.range_tau_s", "range τ (s)", 10.0, 5000.0, 10.0),
    SliderSpec("bias.azimuth_sigma_mrad", "azimuth σ (mrad)", 0.0, 10.0, 0.1),
    SliderSpec("bias.azimuth_tau_s", "azimuth τ (s)", 10.0, 5000.0, 10.0),
    SliderSpec("bias.platform_sigma_m", "platform σ (m)", 0.0, 30.0, 0.5),
    SliderSpec("bias.platform_tau_s", "platform τ (s)", 10.0, 5000.0, 10.0),
)
NOISE_SLIDERS = (
    SliderSpec("noise.range_sigma_m", "range noise σ (m)", 0.5, 30.0, 0.5),
    SliderSpec("noise.azimuth_sigma_mrad", "azimuth noise σ (mrad)", 0.3, 10.0, 0.1),
    SliderSpec("noise.range_rate_sigma_mps", "range-rate noise σ (m/s)", 0.1, 10.0, 0.1),
)
SURVEY_SLIDER = SliderSpec("fiducials.survey_sigma_m", "survey accuracy σ (m)", 0.0, 50.0, 0.5)
DETECTION_SLIDERS = (
    SliderSpec("detection.probability", "Pd, moving targets", 0.05, 1.0, 0.05),
    SliderSpec("detection.static_probability", "Pd, static movers", 0.05, 1.0, 0.05),
    SliderSpec("detection.mdv_mps", "MDV (m/s)", 0.0, 10.0, 0.5),
    SliderSpec("detection.false_alarm_density_per_km2", "false alarms per km² and dwell", 0.0, 0.05, 0.005),
)

# Scene budget: software WebGL (no GPU, as on the CI machines) redraws ~3000 thick line
# segments in ~0.1 s, and a redraw in progress delays the plots; so trails are short and
# decimated, ellipses coarse, paths and orbits sampled at a few hundred points.
TRAIL_S = 200
PREVIEW_RUNS = 1
"""Runs of the quick first answer with a gnn / mht tracker (one run: about 1.05 s for five modes
of the paper scenario with mht; `gmti-bias bench-dashboard --association mht` measures it)."""
TENTATIVE_COLOUR = (255, 159, 0)
CROWDED_MOVERS = 20  # above this many movers the map draws the estimator's mode only, unlabelled
MAP_LABEL_KM = 0.3  # labels inside the region scale with the map: unreadable in the theatre view, clear in the region
TRACK_ELLIPSE_SIDES = 20
FOOTPRINT_SIDES = 32

PRESETS = {
    # the paper's Figure 4 cases: the curves to compute and the fiducial source of the estimator
    "No bias vs inflated noise": (("no_bias", "bias_comp"), ()),
    "Surveyed static movers": (("no_bias", "bias_comp"), ("surveyed",)),
    "Non-surveyed static movers": (("no_bias", "bias_comp"), ("non_surveyed",)),
    "Moving targets only": (("no_bias", "bias_comp"), ("tracks",)),
}


MAX_UPLOAD_BYTES = api.MAX_SCENARIO_BYTES
"""Largest scenario upload accepted: the loader's own limit on a scenario file (4 MiB)."""
MAX_SHOWN_CHARS = 400
"""A message shown in the page is cut to this many characters (one line)."""
MAX_NAME_CHARS = 80
"""An uploaded file's name is cut to this many characters where it is shown."""

# ------------------------------------------------------------------ untrusted text

_BIDI_CONTROLS = dict.fromkeys([*range(0x202A, 0x202F), *range(0x2066, 0x206A)], " ")
_MD_ALWAYS = frozenset("\\`*[]|~")  # code, emphasis, links / images, table cells, strike-through
_MD_LINE_START = re.compile(r"(\d{1,9})([.)])|[#>+=-]")  # a list, heading, quote or rule starts a line


def one_line(text, limit: int | None = MAX_SHOWN_CHARS) -> str:
    """str(text) on one line: control, line-separator and bidi-override characters become
    spaces, runs of white space one space; cut to ``limit`` characters (with "…")."""
    s = str(text).translate(_BIDI_CONTROLS)
    s = "".join(" " if unicodedata.category(c) in ("Cc", "Zl", "Zp") else c for c in s)
    s = " ".join(s.split())
    if limit is not None and len(s) > limit:
        s = s[:max(limit - 1, 0)].rstrip() + "…"
    return s


def html_text(text, limit: int | None = None) -> str:
    """Untrusted text for an HTML context (``add_html``): one line, shown literally."""
    return html.escape(one_line(text, limit), quote=True)


def md_text(text, limit: int | None = None) -> str:
    """Untrusted text for markdown text (``add_markdown``, also inside its inline HTML and in
    table cells; not in an attribute): one line, shown literally.

    viser's markdown renders raw HTML, so "<" and "&" become entities (no tag, comment or
    entity survives); markdown's inline syntax is backslash-escaped (code, emphasis, links and
    images, table cells, strike-through; "_" unless inside a word, where it is inert, so that
    ``bias.range_tau_s`` stays as it is), and so is block syntax at the start.
    """
    s = one_line(text, limit)
    out = []
    for i, c in enumerate(s):
        if c == "&":
            out.append("&amp;")
        elif c == "<":
            out.append("&lt;")
        elif c in _MD_ALWAYS or (c == "_" and not (0 < i < len(s) - 1 and s[i - 1].isalnum()
                                                   and s[i + 1].isalnum())):
            out.append("\\" + c)
        else:
            out.append(c)
    md = "".join(out)
    m = _MD_LINE_START.match(md)
    if m is not None:
        cut = m.start(2) if m.group(2) else 0
        md = md[:cut] + "\\" + md[cut:]
    return md


def size_text(n_bytes: int) -> str:
    """A byte count for people: 512 B, 100.0 KiB, 60.0 MiB."""
    if n_bytes < 1024:
        return f"{n_bytes} B"
    for unit in ("KiB", "MiB", "GiB", "TiB"):
        n_bytes /= 1024.0
        if n_bytes < 1024 or unit == "TiB":
            return f"{n_bytes:.1f} {unit}"


def _too_big(filename, size: int) -> str:
    return (f"Upload refused: {one_line(filename, MAX_NAME_CHARS)}: {size_text(size)} is over the "
            f"{size_text(MAX_UPLOAD_BYTES)} limit of a scenario file")


def _describe(exc: BaseException) -> str:
    """An exception in one line, without a traceback: its message (a ScenarioError / ValueError
    says what is wrong), else its type and message."""
    text = str(exc)
    if isinstance(exc, (api.ScenarioError, ValueError)) and not isinstance(exc, UnicodeError) and text:
        return one_line(text)
    if isinstance(exc, RecursionError):
        return "RecursionError: nested too deeply"
    return one_line(f"{type(exc).__name__}: {text}" if text else type(exc).__name__)


@dataclass(frozen=True)
class Request:
    """Everything one computation needs: the base scenario, GUI overrides and what to compute."""

    base: object
    overrides: tuple
    modes: tuple
    focus: str | None
    runs: int
    seed: int


@dataclass
class View:
    """A finished result and the arrays playback reads (all run 0, km where named)."""

    request: Request
    results: object
    times_s: np.ndarray
    track_en_m: np.ndarray
    track_valid: np.ndarray
    sensor_pos_m: np.ndarray
    sensor_in_turn: np.ndarray
    truth_en_m: np.ndarray
    false_en_m: np.ndarray
    false_valid: np.ndarray
    geometry: object
    computed_s: float
    recomputed: tuple = field(default=())
    preview: bool = False
    """A tracker's quick result on PREVIEW_RUNS runs, shown while the full request computes."""

    # the map's arrays, computed when the map first needs them (after the plots are sent)
    @cached_property
    def track_cov_m2(self) -> np.ndarray:
        return self.results.track_covariances(0)

    @cached_property
    def footprint_mode(self) -> str:
        names = self.results.mode_names
        return self.request.focus if self.request.focus in names else names[0]

    def footprint_at(self, k: int) -> np.ndarray:
        """(S, T + 1, 2, 2) bias footprints of footprint_mode after dwell k (computed per frame)."""
        return self.results.bias_footprint_cov(0, [self.footprint_mode], [k])[0, 0]

    def offsets_at(self, k: int):
        """(true (S, 2), estimated (L, S, 2)) bias offsets at the region centre after dwell k."""
        true, est = self.results.bias_ground_offsets(0, [k])
        return true[0], est[0]


def row_quantile(a: np.ndarray, q: float) -> np.ndarray:
    """Quantile q of each row of a 2-D array, ignoring NaN (NaN for an all-NaN row).

    Linear interpolation between order statistics, as numpy's default; vectorised, unlike
    np.nanpercentile, which loops over rows when any NaN is present.
    """
    srt = np.sort(a, axis=1)  # NaN sort last
    n = np.sum(np.isfinite(a), axis=1)
    pos = np.clip((n - 1) * q, 0, None)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
    rows = np.arange(a.shape[0])
    frac = pos - lo
    out = srt[rows, lo] * (1 - frac) + srt[rows, hi] * frac
    return np.where(n > 0, out, np.nan)


class Dashboard:
    """The dashboard on a viser server. ``Dashboard(server, scenario_path)``; ``close()`` stops it."""

    def __init__(self, server, scenario_path=api.DEFAULT_SCENARIO, runs: int = 20, seed: int = 1):
        self.server = server
        self._lock = threading.RLock()
        self._render_lock = threading.Lock()
        self._suspend = 0
        self._scenarios = {p.name: p for p in api.list_scenarios()}
        scenario_path = Path(scenario_path)
        self.base = api.load_scenario(scenario_path)
        if (scenario_path.name not in self._scenarios
                or self._scenarios[scenario_path.name].resolve() != scenario_path.resolve()):
            self._scenarios[scenario_path.name] = scenario_path
        self._scenario_name = scenario_path.name
        self.view: View | None = None
        self.last_error: str | None = None
        self._error_from = None
        self.frame_index = 0
        self._playing = False
        self._follow: dict[int, str | None] = {}
        self._geometry_key = None
        self._stop = threading.Event()
        self.results_shown = 0
        """How many (full) results reached the GUI (tests wait on it)."""
        self.previews_shown = 0
        """How many previews reached the GUI."""
        self.last_preview: View | None = None
        """The last preview shown (a tracker's PREVIEW_RUNS-run result)."""
        self._upload_lock = threading.Lock()
        self._uploaded: dict[str, object] = {}  # "uploaded: name" -> its scenario
        self.uploads_refused_early = 0
        """Uploads refused at their first message (over MAX_UPLOAD_BYTES; tests read it)."""
        # state filled in later by the GUI and the scene (every attribute is created here)
        self._transfers: dict[int, str] = {}  # client id -> its last upload's transfer id
        self._viser_messages = None  # viser's message module, once the upload guard is in
        self._htle_data: tuple | None = None  # the HTLE plot's data (time, curves, cursor)
        self._htle_series: tuple = ()
        self._htle_ymax = 1.0
        self._htle_now_index = 0
        self._cursor_i: int | None = None  # the dwell the playback cursor of the plot is at
        self._relief = None  # terrain scene nodes and the scale bar, once the map is drawn
        self._contours = None
        self._scale_label = None
        self._bar_km = 1.0
        self._last_trail_points = np.zeros((0, 3))  # the trails' points last drawn (km)

        server.scene.set_up_direction("+z")
        server.gui.configure_theme(control_width="large")
        self._build_gui(runs, seed)
        self.upload_guarded = self._guard_uploads()
        """True when oversized uploads are refused before viser buffers them (else after)."""
        self.worker = LatestOnlyWorker(self._compute, self._on_result, self._on_error, self._on_progress,
                                       on_interim=self._on_result)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(lambda client: self._follow.pop(client.client_id, None))
        self._player = threading.Thread(target=self._play_loop, name="playback", daemon=True)
        self._player.start()
        self.submit()

    # ------------------------------------------------------------------ GUI

    def _build_gui(self, runs, seed):
        gui = self.server.gui
        scn = self.base
        self.status = gui.add_markdown("**Starting…**")
        self.progress = gui.add_progress_bar(0.0, animated=True, visible=False)
        self.error_box = gui.add_markdown("", visible=False)

        with gui.add_folder("Playback"):
            t0, t1 = scn.time.track_start_s, scn.time.end_s
            self.time_slider = gui.add_slider("time (s)", t0, t1, 1.5, t1)
            self.time_slider.on_update(lambda e: self.render_frame())
            self.play_button = gui.add_button("Play", icon=None)
            self.play_button.on_click(lambda e: self.toggle_play())
            self.speed = gui.add_dropdown("speed", ("10x", "30x", "100x"), initial_value="30x")

        with gui.add_folder("Results"):
            self.htle_target = gui.add_dropdown("HTLE of", ("all movers",))
            self.htle_target.on_update(lambda e: self._update_plots())
            self.htle_plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2)), ({"label": "time (s)"}, {"label": "-", "stroke": "#999"}),
                title="HTLE (m), RMS over runs", scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}},
                aspect=1.4)
            self.bias_sensor = gui.add_dropdown("bias of sensor", tuple(s.name for s in scn.sensors))
            self.bias_component = gui.add_dropdown("component", tuple(c[1] for c in COMPONENT_LABELS),
                                                   initial_value="azimuth bias")
            self.bias_mode = gui.add_dropdown("estimated in mode", ("-",))
            for h in (self.bias_sensor, self.bias_component, self.bias_mode):
                h.on_update(lambda e: self._update_bias_plot())
            self.bias_plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2)), ({"label": "time (s)"}, {"label": "-", "stroke": "#999"}),
                title="bias: truth, estimate ± 2σ (run 0)",
                scales={"x": {"time": False}, "y": {"auto": False, "range": (0, 1)}}, aspect=1.4)
            self.table = gui.add_markdown("")
            gui.add_button("Download results (CSV)").on_click(self._download_csv)
            gui.add_button("Download HTLE plot (PNG)").on_click(self._download_png)
            gui.add_button("Download all result files (zip)").on_click(self._download_zip)

        with gui.add_folder("Scenario", expand_by_default=False):
            self.scenario_dropdown = gui.add_dropdown("scenario", tuple(self._scenarios),
                                                      initial_value=self._scenario_name)
            self.scenario_dropdown.on_update(lambda e: self._load_named(self.scenario_dropdown.value))
            self.upload = gui.add_upload_button(
                "Upload scenario TOML", mime_type=".toml,text/plain,application/toml",
                hint=f"at most {size_text(MAX_UPLOAD_BYTES)}")
            self.upload.on_upload(self._on_upload)
            gui.add_button("Download settings (TOML)").on_click(self._download_toml)
            self.seed = gui.add_number("seed", int(seed), min=0, max=2**31 - 1, step=1)
            self.runs = gui.add_slider("Monte-Carlo runs", 1, 100, 1, int(runs))
            for h in (self.seed, self.runs):
                h.on_update(lambda e: self.submit())

        with gui.add_folder("Presets (paper Fig. 4)"):
            for name, (curves, sources) in PRESETS.items():
                gui.add_button(name).on_click(lambda e, c=curves, s=sources: self.apply_preset(c, s))
            gui.add_button("All five Fig. 4 curves").on_click(
                lambda e: self.apply_preset(("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"),
                                            ("surveyed",)))

        self.sliders = {}
        with gui.add_folder("Biases"):
            for spec in BIAS_SLIDERS:
                self.sliders[spec.key] = self._slider(spec, scn)
            with gui.add_folder("Random errors", expand_by_default=False):
                for spec in NOISE_SLIDERS:
                    self.sliders[spec.key] = self._slider(spec, scn)

        with gui.add_folder("Detection", expand_by_default=False):
            for spec in DETECTION_SLIDERS:
                self.sliders[spec.key] = self._slider(spec, scn)
            self.association = gui.add_dropdown(
                "association", api.ASSOCIATIONS, initial_value=scn.tracker.association,
                hint="oracle: truth labels, false reports left out; gnn: global nearest neighbour; "
                     "mht: track-oriented multiple hypotheses (both pick their own fiducials)")
            self.association.on_update(lambda e: self.submit())
            gui.add_markdown("`gnn` and `mht` track from the unlabelled reports: a result takes several "
                             "seconds (about 1.1 s per run of five modes on the paper scenario), not under one.")

        with gui.add_folder("Fiducials"):
            gui.add_markdown("The estimator's fiducials (any union):")
            labels = {"surveyed": "surveyed static movers", "non_surveyed": "non-surveyed static movers",
                      "tracks": "moving-target tracks"}
            self.source_boxes = {s: gui.add_checkbox(labels[s], s == "surveyed") for s in SOURCES}
            n_static = len(scn.static_movers)
            self.static_used = gui.add_slider("static movers used", 0, max(n_static, 1), 1,
                                              min(scn.fiducials.static_movers_used, n_static), disabled=n_static == 0)
            self.sliders[SURVEY_SLIDER.key] = self._slider(SURVEY_SLIDER, scn)
            for h in (*self.source_boxes.values(), self.static_used):
                h.on_update(lambda e: self.submit())

        with gui.add_folder("Modes (curves)"):
            self.mode_boxes = {m: gui.add_checkbox(m, m in api.PAPER_MODES) for m in ALL_CURVES}
            for h in self.mode_boxes.values():
                h.on_update(lambda e: self.submit())

        with gui.add_folder("Map", expand_by_default=False):
            self.terrain_style = gui.add_dropdown("terrain", ("shaded relief", "contours", "off"),
                                                  initial_value="shaded relief")
            self.terrain_style.on_update(lambda e: self._apply_terrain_style())
            self.magnify_tracks = gui.add_slider("magnify track errors ×", 1, 500, 1, 100)
            self.magnify_bias = gui.add_slider("magnify bias footprints ×", 1, 100, 1, 10)
            self.show_arrows = gui.add_checkbox("bias arrows (true / estimated)", True)
            self.trail = gui.add_dropdown("track trails", ("last 200 s", "whole run"), initial_value="last 200 s",
                                          hint="the whole run draws several thousand segments: slow in software WebGL")
            for h in (self.magnify_tracks, self.magnify_bias, self.show_arrows, self.trail):
                h.on_update(lambda e: self.render_frame())
            self.legend = gui.add_html("")
            gui.add_button("View: whole theatre").on_click(lambda e: self._set_camera(e.client, "theatre"))
            gui.add_button("View: surveillance region").on_click(lambda e: self._set_camera(e.client, "region"))
            self.follow_target = gui.add_dropdown("follow", ("-",))
            gui.add_button("Follow target").on_click(lambda e: self._follow_client(e.client))

        with gui.add_folder("Teaching", expand_by_default=False):
            self.teaching = gui.add_html("")

    def _slider(self, spec: SliderSpec, scn):
        value = self._value_of(scn, spec.key)
        h = self.server.gui.add_slider(spec.label, min(spec.lo, value), max(spec.hi, value), spec.step, value,
                                       hint=f"{api.key_spec(spec.key).doc} ({spec.key})")
        h.on_update(lambda e: self.submit())
        return h

    @staticmethod
    def _value_of(scn, dotted):
        table, key = dotted.split(".")
        return float(api.scenario_values(scn)[table][key])

    def _set_controls_from(self, scn):
        """Show a scenario's values in the controls without a recomputation per control."""
        with self._suspended():
            for key, h in self.sliders.items():
                v = self._value_of(scn, key)
                h.min, h.max = min(h.min, v), max(h.max, v)
                h.value = v
            n_static = len(scn.static_movers)
            self.static_used.max = max(n_static, 1)
            self.static_used.disabled = n_static == 0
            self.static_used.value = min(scn.fiducials.static_movers_used, n_static)
            self.association.value = scn.tracker.association
            self.time_slider.min, self.time_slider.max = scn.time.track_start_s, scn.time.end_s
            self.time_slider.value = scn.time.end_s
            self.bias_sensor.options = tuple(s.name for s in scn.sensors)

    @contextmanager
    def _suspended(self):
        """Set controls from code without a recomputation per control."""
        with self._lock:
            self._suspend += 1
        try:
            yield
        finally:
            with self._lock:
                self._suspend -= 1

    # ------------------------------------------------------------------ requests

    def overrides(self) -> dict:
        out = {key: float(h.value) for key, h in self.sliders.items()}
        out["fiducials.static_movers_used"] = int(self.static_used.value)
        out["tracker.association"] = str(self.association.value)
        return out

    def focus_mode(self) -> str | None:
        chosen = [s for s in SOURCES if self.source_boxes[s].value]
        return "+".join(chosen) if chosen else None

    def curve_modes(self) -> tuple[str, ...]:
        modes = [m for m in ALL_CURVES if self.mode_boxes[m].value and m in REFERENCE]
        focus = self.focus_mode()
        if focus:
            modes.append(focus)
        modes += [m for m in SOURCES if self.mode_boxes[m].value and m != focus]
        return tuple(modes)

    def submit(self) -> int | None:
        """Ask the worker for the results of the current controls (latest request wins)."""
        with self._lock:
            if self._suspend:
                return None
            modes = self.curve_modes()
            if not modes:
                self._show_error("Choose at least one curve (Modes) or fiducial source.", "compute")
                return None
            if self.last_error is not None and self._error_from == "input":
                self._clear_error()  # a refused upload's message stays until the next change
            req = Request(self.base, tuple(sorted(self.overrides().items())), modes, self.focus_mode(),
                          int(self.runs.value), int(self.seed.value))
            self.status.content = "**Computing…**"
            self.progress.value = 0.0
            self.progress.visible = True
            return self.worker.submit(req)

    def _compute(self, req: Request, check) -> View:
        t0 = time.perf_counter()
        scn = api.with_overrides(req.base, **dict(req.overrides))
        previous = self.view.results if self.view is not None and not self.view.preview else None
        full = check
        if scn.tracker.association != "oracle" and req.runs > PREVIEW_RUNS:
            # a tracker takes about a second per run: answer with a preview first
            share = PREVIEW_RUNS / (PREVIEW_RUNS + req.runs)
            res = api.run(scn, req.modes, runs=PREVIEW_RUNS, seed=req.seed,
                          progress=lambda done, total: check(share * done, total))
            check.interim(self._view(req, res, t0, preview=True))

            def full(done, total):
                return check(share * total + (1 - share) * done, total)

        res = api.run(scn, req.modes, runs=req.runs, seed=req.seed, progress=full, reuse=previous)
        check(0, 0)
        return self._view(req, res, t0)

    def _view(self, req: Request, res, t0: float, preview: bool = False) -> View:
        track_en, valid = res.track_positions(0)
        pos, turn = api.sensor_positions(res.world)
        return View(
            request=req, results=res, times_s=res.times_s, track_en_m=track_en, track_valid=valid,
            sensor_pos_m=pos, sensor_in_turn=turn,
            truth_en_m=res.world.truth_en_m, false_en_m=res.meas.false_en_m[:, 0],
            false_valid=res.meas.false_valid[:, 0], geometry=api.scene_geometry(res.scenario),
            computed_s=time.perf_counter() - t0, recomputed=res.recomputed, preview=preview,
        )

    def _on_progress(self, serial, fraction):
        self.progress.value = float(100.0 * fraction)

    def _on_error(self, serial, req, exc, tb):
        # the page shows one line; the server log keeps the traceback for whoever runs it
        if not isinstance(exc, (api.ScenarioError, ValueError)) and tb:
            print(f"[gmti-bias] computation failed:\n{tb}", file=sys.stderr, flush=True)
        self._show_error(_describe(exc), "compute")
        self.progress.visible = False
        self.status.content = "**Not computed** (see the error below); the last results stay shown."

    def _show_error(self, msg: str, source: str = "input"):
        """Show a message (plain, untrusted text: escaped here) in the red box of every page."""
        msg = one_line(msg)
        self.last_error = msg
        self._error_from = source
        self.error_box.content = f"<span style='color:#c0392b'>⚠ {md_text(msg)}</span>"
        self.error_box.visible = True

    def _clear_error(self):
        self.last_error = None
        self.error_box.visible = False

    def _on_result(self, serial, req, view: View):
        with self._lock:
            self.view = view
        # the curves first, in their own batch, so that the browser draws them before it
        # rebuilds the map's layers
        with self.server.atomic():
            self._sync_options(view)
            self._update_plots()
            reused = len(req.modes) - len(view.recomputed)
            if view.preview:
                self.status.content = (f"**Preview**: {len(req.modes)} modes × {view.results.runs} run "
                                       f"({md_text(view.results.scenario.tracker.association)}), seed {req.seed}, in "
                                       f"{view.computed_s:.2f} s; computing {req.runs} runs…")
            else:
                self.progress.visible = False
                notes = view.results.notes()
                self.status.content = (f"**Ready**: {len(req.modes)} modes × {req.runs} runs, seed {req.seed}, "
                                       f"in {view.computed_s:.2f} s" + (f" ({reused} reused)" if reused else "")
                                       + "".join(f"  \n*Note*: {md_text(one_line(n))}" for n in notes))
        self.server.flush()
        with self.server.atomic():
            self._update_bias_plot()
            self._update_table()
            self._update_teaching()
            self._update_static_layers(view)
        self.render_frame()
        if self._error_from == "compute":  # the inputs are good again
            self._clear_error()
        if view.preview:
            self.last_preview = view
            self.previews_shown += 1
        else:
            self.results_shown += 1

    # ------------------------------------------------------------------ scenario files

    def _load_named(self, name):
        if self._suspend or name not in self._scenarios:
            return
        try:
            path = self._scenarios[name]
            # an uploaded scenario (no file) is kept as parsed
            scn = self._uploaded[name] if path is None else api.load_scenario(path)
        except Exception as exc:  # noqa: BLE001 - any failure is shown, never a traceback
            self._show_error(_describe(exc))
            return
        self._use_base(scn, name)

    def _on_upload(self, event):
        """viser's upload callback (its thread pool): nothing may escape to the pool. A refused
        file's "File uploaded successfully" notice in the uploading page becomes the refusal."""
        try:
            value = event.target.value
            ok = self.load_uploaded(value.name, value.content)
        except Exception as exc:  # noqa: BLE001
            self._show_error(f"Upload refused: {_describe(exc)}")
            ok = False
        transfer = self._transfers.pop(event.client_id, None)
        if not ok and transfer is not None:
            self._replace_upload_notice(event.client_id, transfer, self.last_error or "Upload refused")

    def load_uploaded(self, filename: str, content: bytes) -> bool:
        """Validate an uploaded TOML; on success make it the scenario, else show why (one line,
        naming the file) and change nothing. Never raises."""
        filename = one_line(filename, MAX_NAME_CHARS) or "(unnamed file)"
        if len(content) > MAX_UPLOAD_BYTES:
            self._show_error(_too_big(filename, len(content)))
            return False
        with self._upload_lock:  # two uploads at once: one after the other
            try:
                scn = api.parse_scenario_text(content, source=filename, terrain_dir=api.SCENARIO_DIR)
                api.prepare(scn)  # roads and targets must fit the terrain
            except Exception as exc:  # noqa: BLE001 - RecursionError, MemoryError, OSError (rasterio), ...
                msg = _describe(exc)
                if not msg.startswith(filename):
                    msg = f"{filename}: {msg}"
                self._show_error(f"Upload refused: {msg}")
                return False
            name = f"uploaded: {filename}"
            try:
                self._scenarios[name] = None
                self._uploaded[name] = scn
                with self._suspended():
                    self.scenario_dropdown.options = tuple(self._scenarios)
                    self.scenario_dropdown.value = name
                self._use_base(scn, name)
            except Exception as exc:  # noqa: BLE001
                self._show_error(f"Upload refused: {filename}: {_describe(exc)}")
                return False
        return True

    # ------------------------------------------------------------------ upload size limit

    def _guard_uploads(self) -> bool:
        """Refuse an upload over MAX_UPLOAD_BYTES at its first message.

        viser's upload button sends a FileTransferStartUpload message (name, declared size,
        part count), then 512 KiB parts; viser buffers every part and calls on_upload with the
        whole file. viser has no size option, so its two handlers on the websocket are wrapped
        (private API of viser 1.1.1): a start message over the limit never opens a transfer, so
        its parts are dropped one by one as they arrive (nothing is held); a transfer whose parts
        outgrow the limit (a client that understates the size) is dropped at that part.
        Returns False if viser's internals differ: then the size is checked in load_uploaded,
        after viser has received the whole file.
        """
        try:
            from viser import _messages

            gui = self.server.gui
            handlers = self.server._websock_server._incoming_handlers
            starts = handlers[_messages.FileTransferStartUpload]
            parts = handlers[_messages.FileTransferPart]
            orig_start, orig_part = gui._handle_file_transfer_start, gui._handle_file_transfer_part
            i_start, i_part = starts.index(orig_start), parts.index(orig_part)
            states = gui._current_file_upload_states
            self._viser_messages = _messages
        except (ImportError, AttributeError, KeyError, ValueError):
            return False
        uuid = self.upload._impl.uuid

        def refuse(client_id, transfer_uuid, filename, size):
            self.uploads_refused_early += 1
            threading.Thread(target=self._refuse_upload, args=(client_id, transfer_uuid, filename, size),
                             name="upload-refused", daemon=True).start()

        def on_start(client_id, message):
            if message.source_component_uuid != uuid:
                return orig_start(client_id, message)
            if message.size_bytes > MAX_UPLOAD_BYTES or message.size_bytes < 0 or message.part_count < 0:
                return refuse(client_id, message.transfer_uuid, message.filename, message.size_bytes)
            self._transfers[client_id] = message.transfer_uuid
            return orig_start(client_id, message)

        def on_part(client_id, message):
            state = states.get(message.transfer_uuid)
            if (state is not None and message.source_component_uuid == uuid
                    and state["transferred_bytes"] + len(message.content) > MAX_UPLOAD_BYTES):
                states.pop(message.transfer_uuid, None)
                return refuse(client_id, message.transfer_uuid, state["filename"],
                              max(state["total_bytes"], state["transferred_bytes"] + len(message.content)))
            return orig_part(client_id, message)

        starts[i_start], parts[i_part] = on_start, on_part
        return True

    def _refuse_upload(self, client_id, transfer_uuid, filename, size):
        """An upload over the limit (a thread of its own, not viser's event loop): the message in
        every page's error box; the uploading page's upload state ended (its button enabled
        again) and its upload notice replaced by the refusal."""
        msg = _too_big(filename, size)
        self._show_error(msg)
        client = self.server.get_clients().get(client_id)
        if client is None:
            return
        try:
            client._websock_connection.queue_message(self._viser_messages.FileTransferPartAck(
                source_component_uuid=self.upload._impl.uuid, transfer_uuid=transfer_uuid,
                transferred_bytes=size, total_bytes=size))
            client.flush()
        except Exception as exc:  # noqa: BLE001 - the error box has the message
            print(f"[gmti-bias] upload state not ended: {_describe(exc)}", file=sys.stderr)
            return
        self._replace_upload_notice(client_id, transfer_uuid, msg)

    def _replace_upload_notice(self, client_id, transfer_uuid, msg, waits_s=(0.3, 1.0, 2.5)):
        """Replace viser's "File uploaded successfully" notice of an upload, in the page that
        sent it, by a red refusal. The page shows its notice (id "upload-<transfer id>") once it
        has the last acknowledgement, so the replacement is sent after each of ``waits_s``
        (one that came first would be overwritten; on a loaded machine the acknowledgement may
        take a second; the same update again changes nothing)."""
        messages = self._viser_messages
        client = self.server.get_clients().get(client_id)
        if messages is None or client is None:
            return
        try:
            slept = 0.0
            for wait in waits_s:
                time.sleep(max(0.0, wait - slept))
                slept = wait
                client._websock_connection.queue_message(messages.NotificationUpdateMessage(
                    f"upload-{transfer_uuid}", messages.NotificationProps(
                        title="Upload refused", body=one_line(msg), loading=False, with_close_button=True,
                        auto_close_seconds=15.0, color="red")))
                client.flush()
        except Exception as exc:  # noqa: BLE001 - a notice is a nicety; the error box has the message
            print(f"[gmti-bias] upload notice not replaced: {_describe(exc)}", file=sys.stderr)

    def _use_base(self, scn, name):
        with self._lock:
            self.base = scn
            self._scenario_name = name
        self._clear_error()
        self._set_controls_from(scn)
        self.submit()

    def current_scenario(self):
        return api.with_overrides(self.base, **self.overrides())

    def _download_toml(self, event):
        try:
            text = api.scenario_to_toml(self.current_scenario())
        except Exception as exc:  # noqa: BLE001
            self._show_error(_describe(exc))
            return
        stem = Path(self._scenario_name.replace("uploaded: ", "")).stem
        event.client.send_file_download(f"{stem}_settings.toml", text.encode())

    def _download_csv(self, event):
        view = self.view
        if view is None:
            return
        res = view.results
        df = res.htle_frame()
        summary = res.summary().rename(columns={"rms_htle_m": "time_avg_rms_htle_m"})
        buf = io.StringIO()
        buf.write(f"# gmti-bias results: scenario {res.scenario.info.name}, {res.runs} runs, seed {res.seed}\n")
        buf.write("# time-averaged RMS HTLE per mode and target (window {:g}-{:g} s)\n".format(*res.window()))
        summary.to_csv(buf, index=False)
        buf.write("# HTLE RMS over runs at every dwell\n")
        df.to_csv(buf, index=False)
        event.client.send_file_download("gmti_bias_results.csv", buf.getvalue().encode())

    def _download_png(self, event):
        view = self.view
        if view is None:
            return
        buf = io.BytesIO()  # matplotlib writes the PNG straight into memory
        target = self._htle_target_name()
        view.results.plot_htle(buf, "all_movers" if target is None else target)
        event.client.send_file_download("htle.png", buf.getvalue())

    def _download_zip(self, event):
        """The files `gmti-bias run` writes (summary, htle, measurements, tracks, biases, NEES,
        htle.png) and the settings as TOML, in one zip."""
        view = self.view
        if view is None:
            return
        import tempfile
        import zipfile

        res = view.results
        buf = io.BytesIO()
        with tempfile.TemporaryDirectory() as d:
            paths = res.write(d)
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
                for p in paths:
                    zf.write(p, arcname=p.name)
                zf.writestr("settings.toml", api.scenario_to_toml(res.scenario))
        event.client.send_file_download("gmti_bias_results.zip", buf.getvalue())

    def apply_preset(self, curves, sources):
        """Paper Fig. 4 case: the scenario's own bias and noise values, these curves and fiducials."""
        with self._suspended():
            for m, h in self.mode_boxes.items():
                h.value = m in curves
            for s, h in self.source_boxes.items():
                h.value = s in sources
        self._set_controls_from(self.base)
        self.submit()

    # ------------------------------------------------------------------ results panels

    def _sync_options(self, view: View):
        names = view.results.mode_names
        movers = view.geometry.mover_names
        with self._suspended():
            opts = ("all movers",) + movers
            if self.htle_target.options != opts:
                self.htle_target.options = opts
            est = tuple(m for m in names if api.parse_modes([m])[0].estimates_bias) or ("-",)
            if self.bias_mode.options != est:
                self.bias_mode.options = est
            if view.request.focus in est:
                self.bias_mode.value = view.request.focus
            fopts = ("-",) + movers + view.geometry.static_names
            if self.follow_target.options != fopts:
                self.follow_target.options = fopts
                if movers:
                    self.follow_target.value = movers[-1]

    def _htle_target_name(self):
        v = self.htle_target.value
        return None if v == "all movers" else v

    def htle_curves(self):
        """(times, {mode: RMS curve}, (p10, p90) of the focus mode over runs) in the averaging window."""
        view = self.view
        res = view.results
        t = res.times_s
        lo, hi = res.window()
        m = (t >= lo) & (t <= hi)
        target = self._htle_target_name()
        curves = {}
        for li, mode in enumerate(res.mode_names):
            if target is None:
                curves[mode] = res.htle_rms_movers[m, li]
            else:
                curves[mode] = res.htle_rms[m, li, res.world.target_names.index(target)]
        band = None
        focus = view.request.focus
        if focus in res.mode_names and res.runs >= 5:
            li = res.mode_names.index(focus)
            h = res.htle[m, li]  # (K, R, T)
            cols = res.reported_targets[0] if target is None else [res.world.target_names.index(target)]
            with np.errstate(invalid="ignore"):
                per_run = np.sqrt(np.nanmean(h[..., cols] ** 2, axis=-1))  # (K, R)
            if np.isfinite(per_run).any():
                band = (focus, row_quantile(per_run, 0.1), row_quantile(per_run, 0.9))
        return t[m], curves, band

    def _update_plots(self):
        if self.view is None:
            return
        t, curves, band = self.htle_curves()
        series = [{"label": "time (s)"}]
        data = [t]
        for mode, y in curves.items():
            series.append({"label": mode, "stroke": drawing.css(drawing.mode_colour(mode)), "width": 2})
            data.append(y)
        bands = None
        if band is not None:
            name, p10, p90 = band
            c = drawing.css(drawing.mode_colour(name))
            series += [{"label": f"{name} p90 of runs", "stroke": c + "55", "width": 1},
                       {"label": f"{name} p10 of runs", "stroke": c + "55", "width": 1}]
            data += [p90, p10]
            bands = ({"series": (len(series) - 2, len(series) - 1), "fill": c + "22"},)
        ymax = max([np.nanmax(y) for y in data[1:] if np.isfinite(y).any()] or [1.0]) * 1.05
        now = np.full(t.size, np.nan)
        series.append({"label": "playback time", "stroke": "#444", "width": 1, "dash": (4, 4)})
        data.append(now)
        self._htle_now_index = len(data) - 1
        self._htle_ymax = float(ymax)
        self._htle_series = tuple(series)
        self._htle_data = data
        with self.server.atomic():
            self.htle_plot.series = tuple(series)
            self.htle_plot.bands = bands
            self.htle_plot.scales = {"x": {"time": False}, "y": {"auto": False, "range": (0.0, float(ymax))}}
            self._set_htle_cursor()

    def _set_htle_cursor(self, force: bool = True):
        data = list(self._htle_data)
        t = data[0]
        now = np.full(t.size, np.nan)
        i = int(np.searchsorted(t, self.time_slider.value))
        if not force and i == self._cursor_i:
            return  # the cursor has not moved: do not resend the curves
        self._cursor_i = i
        if 0 <= i < t.size - 1:  # a near-vertical stroke at the playback time
            now[i], now[i + 1] = self._htle_ymax, 0.0
        data[self._htle_now_index] = now
        self.htle_plot.data = tuple(np.asarray(d, float) for d in data)

    def _update_bias_plot(self):
        view = self.view
        if view is None:
            return
        res = view.results
        mode, sensor = self.bias_mode.value, self.bias_sensor.value
        comp_i = [c[1] for c in COMPONENT_LABELS].index(self.bias_component.value)
        comp, label, unit, factor = COMPONENT_LABELS[comp_i]
        if sensor not in res.world.sensor_names:
            sensor = res.world.sensor_names[0]
        shown = mode if mode in res.mode_names else res.mode_names[0]
        t, true, est, sig = res.bias_series(shown, sensor, comp, 0)
        true, est, sig = true * factor, est * factor, sig * factor
        data = (t, true, est, est + 2 * sig, est - 2 * sig)
        finite = np.concatenate([d[np.isfinite(d)] for d in data[1:]])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1.0, 1.0)
        pad = 0.05 * (hi - lo or 1.0)
        series = ({"label": "time (s)"}, {"label": f"true {label} ({unit})", "stroke": "#222", "width": 2},
                  {"label": f"estimate ({mode})", "stroke": drawing.css(drawing.mode_colour(mode)), "width": 2},
                  {"label": "+2σ", "stroke": "#999", "width": 1, "dash": (5, 3)},
                  {"label": "-2σ", "stroke": "#999", "width": 1, "dash": (5, 3)})
        with self.server.atomic():
            self.bias_plot.series = series
            self.bias_plot.scales = {"x": {"time": False}, "y": {"auto": False, "range": (lo - pad, hi + pad)}}
            self.bias_plot.data = tuple(np.asarray(d, float) for d in data)

    def _update_table(self):
        res = self.view.results
        paper = Path(str(res.scenario.source_path)).name == api.DEFAULT_SCENARIO.name
        agg = res.reported_targets[1]
        rows = ["| mode | RMS HTLE (m), " + md_text(agg.replace("_", " ")) + " | GOSPA (m) | purity | ID switches"
                + (" | paper Fig. 4 (m) |" if paper else " |"),
                "|---|---|---|---|---|" + ("---|" if paper else "")]
        for mode in res.mode_names:  # core's mode names (api.parse_modes): escaped as HTML only
            tm = res.track_metrics(mode)
            cells = (f"{res.mean_rms_htle(mode, agg):.2f} | {res.mean_gospa(mode):.2f} | {tm['track_purity']:.3f} | "
                     f"{tm['identity_switches']:.1f}")
            if paper:
                p = api.PAPER_FIGURE4_M.get(mode)
                rows.append(f"| {html_text(mode)} | {cells} | {f'≈ {p:g}' if p else '–'} |")
            else:
                rows.append(f"| {html_text(mode)} | {cells} |")
        lo, hi = res.window()
        note = (f"\n\nTime-averaged {lo:g}–{hi:g} s over {res.runs} runs (seed {res.seed}); GOSPA of the mover "
                f"tracks, c = {api.GOSPA_CUTOFF_M:g} m, p = 2, "
                f"association {md_text(res.scenario.tracker.association)}; "
                "purity: share of the mover tracks' reports from their target; ID switches per run.")
        if paper:
            note += " Paper: its target 3, read off Fig. 4."
        self.table.content = "\n".join(rows) + note

    def teaching_values(self) -> dict:
        o = self.overrides()
        scn = self.base
        return {
            "range_sigma_m": o["bias.range_sigma_m"], "range_tau_s": o["bias.range_tau_s"],
            "azimuth_sigma_mrad": o["bias.azimuth_sigma_mrad"], "azimuth_tau_s": o["bias.azimuth_tau_s"],
            "platform_sigma_m": o["bias.platform_sigma_m"], "platform_tau_s": o["bias.platform_tau_s"],
            "noise_range_sigma_m": o["noise.range_sigma_m"], "noise_azimuth_sigma_mrad": o["noise.azimuth_sigma_mrad"],
            "noise_range_rate_sigma_mps": o["noise.range_rate_sigma_mps"],
            "survey_sigma_m": o["fiducials.survey_sigma_m"], "static_movers_used": o["fiducials.static_movers_used"],
            "revisit_s": float(np.mean([s.revisit_s for s in scn.sensors])),
            "standoff_km": float(np.mean([s.standoff_m for s in scn.sensors])) / 1000.0,
        }

    def _update_teaching(self):
        view = self.view
        mode = view.request.focus or view.request.modes[0]
        try:
            self.teaching.content = teaching_html(mode, self.teaching_values())
        except ValueError as exc:
            self.teaching.content = f"<p>{html_text(exc, MAX_SHOWN_CHARS)}</p>"

    # ------------------------------------------------------------------ scene

    def _update_static_layers(self, view: View):
        g = view.geometry
        key = (id(g.terrain_en_m), g.orbit_en_m[0].tobytes()[:64] if g.orbit_en_m else b"")
        sc = self.server.scene
        if key != self._geometry_key:
            self._geometry_key = key
            en = g.terrain_en_m / 1000.0
            e0, e1 = en[..., 0].min(), en[..., 0].max()
            n0, n1 = en[..., 1].min(), en[..., 1].max()
            post_m = 1000.0 * (e1 - e0) / max(en.shape[1] - 1, 1)
            img = drawing.hillshade_rgb(g.terrain_height_m, post_m, exaggeration=15.0)
            self._relief = sc.add_image("/terrain/relief", img, render_width=e1 - e0, render_height=n1 - n0,
                                        position=((e0 + e1) / 2, (n0 + n1) / 2, -0.05), cast_shadow=False,
                                        receive_shadow=False)
            segs, _ = drawing.contour_segments(en[..., 0], en[..., 1], g.terrain_height_m, 10.0, -0.04)
            self._contours = sc.add_line_segments("/terrain/contours", segs.astype(np.float32), (120, 100, 70),
                                                  thickness=1.0, thickness_units="screen")
            bar_km = float(10 ** np.floor(np.log10(max((e1 - e0) / 3, 1e-3))))
            bar = np.array([[e0 + 0.5, n0 + 0.5, 0.1], [e0 + 0.5 + bar_km, n0 + 0.5, 0.1]])
            ticks = np.array([[bar[0], bar[0] + [0, 0.3, 0]], [bar[1], bar[1] + [0, 0.3, 0]]])
            sc.add_line_segments("/scale_bar", np.concatenate([bar[None], ticks]), (0, 0, 0), thickness=3.0,
                                 thickness_units="screen")
            self._scale_label = sc.add_label("/labels/scale_bar", "", position=(e0 + 0.5, n0 + 0.9, 0.1),
                                             font_size_mode="scene", font_scene_height=MAP_LABEL_KM)
            self._bar_km = bar_km
            box = np.array([[e0, n0, 0], [e1, n0, 0], [e1, n1, 0], [e0, n1, 0], [e0, n0, 0]])
            sc.add_line_segments("/terrain/outline", drawing.polyline_segments(box), (90, 90, 90), thickness=1.5,
                                 thickness_units="screen")
            legs, legc, turns = [], [], []
            for s, (oen, turn, alt) in enumerate(zip(g.orbit_en_m, g.orbit_in_turn, g.orbit_altitude_m, strict=True)):
                p = np.hstack([oen / 1000.0, np.full((len(oen), 1), alt / 1000.0)])
                seg_leg = drawing.masked_polyline_segments(p, ~turn)
                legs.append(seg_leg)
                legc.append(np.broadcast_to(np.array(drawing.SENSOR_COLOURS[s % 4], np.uint8), seg_leg.shape))
                turns.append(drawing.masked_polyline_segments(p, turn))
            sc.add_line_segments("/orbits/legs", np.concatenate(legs), np.concatenate(legc), thickness=3.0,
                                 thickness_units="screen")
            sc.add_line_segments("/orbits/turns", np.concatenate(turns), drawing.TURN_COLOUR, thickness=1.5,
                                 thickness_units="screen")
            paths = [drawing.polyline_segments(np.hstack([p / 1000.0, np.zeros((len(p), 1))]))
                     for p in g.mover_path_en_m]
            if paths:
                sc.add_line_segments("/truth/paths", np.concatenate(paths), drawing.TRUTH_COLOUR, thickness=1.0,
                                     thickness_units="screen")
            for s, name in enumerate(g.sensor_names):
                sc.add_label(f"/labels/sensor-{s}", name, position=(0, 0, 0), font_screen_scale=0.9)
            self._apply_terrain_style()
            for client in self.server.get_clients().values():  # a new map: frame it for everyone
                self._set_camera(client, "theatre")
        # static movers: role in the focus mode
        focus = view.request.focus or ""
        used = int(dict(view.request.overrides).get("fiducials.static_movers_used", 0))
        cols = []
        for j in range(len(g.static_names)):
            if j < used and "surveyed" in focus.split("+"):
                cols.append((230, 180, 0))
            elif j < used and "non_surveyed" in focus:
                cols.append((0, 170, 200))
            else:
                cols.append((130, 130, 130))
        if len(g.static_names):
            pts = np.hstack([g.static_en_m / 1000.0, np.full((len(g.static_names), 1), 0.02)])
            pts[:, 2] = 0.08
            sc.add_point_cloud("/static_movers", pts.astype(np.float32), np.array(cols, np.uint8), point_size=0.4,
                               point_shape="diamond", precision="float32")
            for j, name in enumerate(g.static_names):
                sc.add_label(f"/labels/static/{name}", name, position=tuple(pts[j] + np.array([0.25, 0.25, 0.0])),
                             font_size_mode="scene", font_scene_height=MAP_LABEL_KM)
        self.legend.content = self._legend_html(view)

    @staticmethod
    def _fiducial_targets(view: View) -> np.ndarray:
        """Target indices the focus mode takes as fiducials (static movers used; movers for tracks)."""
        world = view.results.world
        parts = (view.request.focus or "").split("+")
        used = int(dict(view.request.overrides).get("fiducials.static_movers_used", 0))
        idx = []
        if "surveyed" in parts or "non_surveyed" in parts:
            idx += list(world.static_index[:used])
        if "tracks" in parts:
            idx += list(world.mover_index)
        return np.array(idx, int)

    def _legend_html(self, view: View) -> str:
        items = []
        for mode in view.results.mode_names:
            items.append(f"<span style='color:{drawing.css(drawing.mode_colour(mode))}'>■</span> {html_text(mode)}")
        for s, name in enumerate(view.geometry.sensor_names):  # names from the scenario file
            items.append(f"<span style='color:{drawing.css(drawing.SENSOR_COLOURS[s % 4])}'>━</span> "
                         f"{html_text(name, MAX_NAME_CHARS)} "
                         "(grey: in turn, no reports)")
        items += ["<span style='color:#e6b400'>◆</span> surveyed fiducial",
                  "<span style='color:#00aac8'>◆</span> non-surveyed fiducial",
                  "<span style='color:#828282'>◆</span> static mover not used", "━ true paths (black)",
                  "<span style='color:#5a5a5a'>✦</span> false reports of the dwell (run 0)"]
        if view.results.est.tracker is not None:
            items.append("<span style='color:#ff9f00'>◆</span> tentative (unconfirmed) tracks of the estimator's "
                         "mode (run 0, true places)")
        mt, mb = self.magnify_tracks.value, self.magnify_bias.value
        items.append(f"<i>Track errors and track ellipses (2σ) drawn ×{mt:g}; bias footprints (2σ) and "
                     f"arrows ×{mb:g}.</i>")
        return "<div style='font-size:12px;line-height:1.4'>" + "<br>".join(items) + "</div>"

    @staticmethod
    def _tentative_tracks(view: View, k: int) -> np.ndarray:
        """(n, 3) km: the tentative tracks of the estimator's mode (or the first) at dwell k, run 0
        (gnn / mht; none for the oracle). Drawn where they are, not magnified: they have no truth."""
        tr = view.results.est.tracker
        if tr is None:
            return np.zeros((0, 3))
        names = view.results.mode_names
        li = names.index(view.request.focus) if view.request.focus in names else 0
        pts = tr.view.tentative_en(k, li)
        return np.hstack([pts / 1000.0, np.full((pts.shape[0], 1), 0.045)])

    def _apply_terrain_style(self):
        style = self.terrain_style.value
        if self._relief is not None:
            self._relief.visible = style == "shaded relief"
            self._contours.visible = style == "contours"

    def frame_at(self, t_s: float) -> int:
        t = self.view.times_s
        return int(np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, t.size - 1))

    def render_frame(self):
        """Draw the dynamic layers at the playback time from the last result's arrays."""
        view = self.view
        if view is None:
            return
        if not self._render_lock.acquire(blocking=False):
            return  # a frame is being drawn; the next tick draws the newest time
        try:
            self._render(view)
        finally:
            self._render_lock.release()

    def _render(self, view: View):
        sc = self.server.scene
        k = self.frame_at(self.time_slider.value)
        if self._scale_label is not None:
            mt = float(self.magnify_tracks.value)
            self._scale_label.text = (f"{self._bar_km:g} km  (track errors ×{mt:g}: this bar = "
                                      f"{1000 * self._bar_km / mt:.3g} m of error)")
        self.frame_index = k
        res = view.results
        names = res.mode_names
        mt, mb = float(self.magnify_tracks.value), float(self.magnify_bias.value)
        t = view.times_s
        truth = view.truth_en_m  # (K, T, 2)
        # trails: the last TRAIL_S seconds, every other dwell (software WebGL pays per segment)
        k0 = 0 if self.trail.value == "whole run" else int(np.searchsorted(t, t[k] - TRAIL_S))
        steps = np.unique(np.append(np.arange(k, k0 - 1, -2)[::-1], k))
        # magnified errors, at the trail's dwells only (steps ends with k): (len(steps), L, T, 2)
        drawn_trail = truth[steps, None] + mt * (view.track_en_m[steps] - truth[steps, None])
        drawn_now = drawn_trail[-1]  # (L, T, 2) at dwell k
        segs, cols = [], []
        mover = np.flatnonzero(~res.world.is_static)
        # with many movers only the estimator's mode is drawn (software WebGL pays per segment)
        crowded = mover.size > CROWDED_MOVERS
        lf_draw = names.index(view.footprint_mode)
        drawn_lanes = [lf_draw] if crowded else list(range(len(names)))
        for li, mode in enumerate(names):  # a few modes
            if li not in drawn_lanes:
                continue
            c = np.array(drawing.mode_colour(mode), np.uint8)
            for j in mover:  # a few movers
                ok = view.track_valid[steps, li, j]
                p = np.hstack([drawn_trail[:, li, j] / 1000.0, np.full((steps.size, 1), 0.03)])
                s_ = drawing.masked_polyline_segments(p, ok)
                segs.append(s_)
                cols.append(np.broadcast_to(c, s_.shape))
        with self.server.atomic():
            if segs and sum(len(s) for s in segs):
                self._last_trail_points = np.concatenate(segs).reshape(-1, 3)  # for the tests
                sc.add_line_segments("/tracks/trails", np.concatenate(segs).astype(np.float32),
                                     np.concatenate(cols), thickness=2.0, thickness_units="screen")
            valid_now = view.track_valid[k].copy()  # (L, T)
            valid_now[[li for li in range(len(names)) if li not in drawn_lanes]] = False
            li_idx, tj = np.nonzero(valid_now)
            heads = np.hstack([drawn_now[li_idx, tj] / 1000.0, np.full((li_idx.size, 1), 0.04)])
            hcol = np.array([drawing.mode_colour(names[i]) for i in li_idx], np.uint8).reshape(-1, 3)
            sc.add_point_cloud("/tracks/heads", heads.astype(np.float32), hcol, point_size=0.12,
                               point_shape="circle", precision="float32")
            fv = view.false_valid[k]
            false_now = np.hstack([view.false_en_m[k][fv] / 1000.0, np.full((int(fv.sum()), 1), 0.045)])
            sc.add_point_cloud("/false_reports", false_now.astype(np.float32).reshape(-1, 3), (90, 90, 90),
                               point_size=0.18, point_shape="sparkle", precision="float32")
            tent_now = self._tentative_tracks(view, k)
            sc.add_point_cloud("/tracks/tentative", tent_now.astype(np.float32).reshape(-1, 3), TENTATIVE_COLOUR,
                               point_size=0.16, point_shape="diamond", precision="float32")
            truth_now = np.hstack([truth[k, mover] / 1000.0, np.full((mover.size, 1), 0.035)])
            sc.add_point_cloud("/truth/now", truth_now.astype(np.float32), drawing.TRUTH_COLOUR, point_size=0.15,
                               point_shape="square", precision="float32")
            ell = drawing.ellipse_segments(drawn_now[li_idx, tj] / 1000.0, view.track_cov_m2[k, li_idx, tj], mt, 0.05,
                                           n_sides=TRACK_ELLIPSE_SIDES)
            ecol = np.repeat(np.repeat(hcol, TRACK_ELLIPSE_SIDES, axis=0)[:, None], 2, axis=1)
            sc.add_line_segments("/ellipses/tracks", ell.astype(np.float32), ecol, thickness=1.5,
                                 thickness_units="screen")
            # bias footprints of the focus mode (or the first mode) at the targets and the centre
            focus = view.request.focus if view.request.focus in names else names[0]
            lf = names.index(focus)
            S = res.world.n_sensors
            at = np.append(self._fiducial_targets(view), res.world.n_targets)  # fiducials, then the centre
            centres = np.concatenate([truth[k], np.zeros((1, 2))])[at]
            cen = np.broadcast_to(centres / 1000.0, (S,) + centres.shape).reshape(-1, 2)
            fp = view.footprint_at(k)[:, at].reshape(-1, 2, 2)
            fseg = drawing.ellipse_segments(cen, fp, mb, 0.06, n_sides=FOOTPRINT_SIDES)
            fcol = np.repeat(np.array([drawing.SENSOR_COLOURS[s % 4] for s in range(S)], np.uint8),
                             centres.shape[0] * FOOTPRINT_SIDES, axis=0)[:, None].repeat(2, axis=1)
            sc.add_line_segments("/ellipses/bias_footprints", fseg.astype(np.float32), fcol, thickness=1.5,
                                 thickness_units="screen")
            # aircraft, lines of sight, labels
            pos = view.sensor_pos_m[k] / 1000.0  # (S, 3)
            turn = view.sensor_in_turn[k]
            scol = np.array([drawing.TURN_COLOUR if turn[s] else drawing.SENSOR_COLOURS[s % 4] for s in range(S)],
                            np.uint8)
            sc.add_point_cloud("/aircraft", pos.astype(np.float32), scol, point_size=2.5, point_shape="circle",
                               precision="float32")
            los = np.stack([pos, np.zeros_like(pos)], axis=1)
            sc.add_line_segments("/los", los.astype(np.float32), np.repeat(scol[:, None], 2, axis=1), thickness=1.0,
                                 thickness_units="screen")
            for s in range(S):
                sc.add_label(f"/labels/sensor-{s}", res.world.sensor_names[s] + (" (turn)" if turn[s] else ""),
                             position=tuple(pos[s] + np.array([2.0, 2.0, 0.0])))
            if self.show_arrows.value:
                off_true, off_est = view.offsets_at(k)
                arrows, acol = [], []
                for s in range(S):  # true (dark) and estimated (light) bias effect at the centre
                    c = np.array(drawing.SENSOR_COLOURS[s % 4], float)
                    arrows.append(drawing.arrow_segments(np.zeros((1, 2)), mb * off_true[s] / 1000.0, 0.07))
                    acol.append(np.broadcast_to((0.6 * c).astype(np.uint8), (3, 2, 3)))
                    if res.est.modes[lf].estimates_bias:
                        arrows.append(drawing.arrow_segments(np.zeros((1, 2)), mb * off_est[lf, s] / 1000.0,
                                                             0.075))
                        acol.append(np.broadcast_to((0.5 * c + 127).astype(np.uint8), (3, 2, 3)))
                sc.add_line_segments("/bias_arrows", np.concatenate(arrows).astype(np.float32), np.concatenate(acol),
                                     thickness=3.0, thickness_units="screen")
            else:
                sc.add_line_segments("/bias_arrows", np.zeros((0, 2, 3), np.float32), (0, 0, 0))
            for j in ([] if crowded else mover):  # one label node each: not for a crowd
                name = res.world.target_names[j]
                sc.add_label(f"/labels/movers/{name}", name, position=(truth[k, j, 0] / 1000.0 + 0.25,
                                                                      truth[k, j, 1] / 1000.0 + 0.25, 0.1),
                             font_size_mode="scene", font_scene_height=MAP_LABEL_KM)
            if self._htle_data is not None:
                self._set_htle_cursor(force=False)
        self._move_followers(drawn_now)

    # ------------------------------------------------------------------ cameras and playback

    def _on_connect(self, client):
        self._set_camera(client, "theatre")

    def _set_camera(self, client, which):
        if client is None:
            return
        self._follow[client.client_id] = None
        if which == "region" and self.view is not None:
            half = float(np.abs(self.view.geometry.terrain_en_m).max()) / 1000.0
            self._look(client, (0.0, 0.0), 2.2 * half)
        elif self.view is not None:
            g = self.view.geometry
            pts = np.concatenate([np.zeros((1, 2))] + list(g.orbit_en_m)) / 1000.0
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            self._look(client, (lo + hi) / 2, 1.1 * float(np.max(hi - lo)))
        else:
            self._look(client, (0.0, -50.0), 300.0)

    @staticmethod
    def _look(client, centre_km, height_km):
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = (centre_km[0], centre_km[1] - 0.001 * height_km, height_km)
            client.camera.look_at = (centre_km[0], centre_km[1], 0.0)

    def _follow_client(self, client):
        if client is None or self.follow_target.value == "-":
            return
        self._follow[client.client_id] = self.follow_target.value
        self.render_frame()

    def _move_followers(self, drawn_now_m):
        if not self._follow or self.view is None:
            return
        names = self.view.results.world.target_names
        truth = self.view.truth_en_m[self.frame_index]
        clients = self.server.get_clients()
        for cid, target in list(self._follow.items()):
            if target is None or cid not in clients or target not in names:
                continue
            j = names.index(target)
            spread = np.nanmax(np.abs(drawn_now_m[:, j] - truth[j])) if np.isfinite(drawn_now_m[:, j]).any() else 0.0
            height = max(3.0 * float(spread) / 1000.0, 1.0)
            self._look(clients[cid], truth[j] / 1000.0, height)

    def toggle_play(self):
        self._playing = not self._playing
        self.play_button.label = "Pause" if self._playing else "Play"
        if self._playing and self.time_slider.value >= self.time_slider.max:
            self.time_slider.value = self.time_slider.min

    def _play_loop(self):
        tick = 0.1
        while not self._stop.wait(tick):
            if not self._playing or self.view is None:
                continue
            speed = float(self.speed.value.rstrip("x"))
            t = self.time_slider.value + speed * tick
            if t > self.time_slider.max:
                t = self.time_slider.min
            self.time_slider.value = float(t)

    def close(self):
        self._stop.set()
        self.worker.stop()


class HostError(ValueError):
    """The address to serve on cannot be resolved or bound (str: ``HOST: cannot bind (why)``)."""


def check_host(host: str, timeout_s: float = 10.0) -> None:
    """Raise HostError at once if no server could listen on ``host``.

    viser tries port after port on *any* OSError and, when none works, waits forever without a
    word: an address that does not resolve (999.1.1.1) or is not this machine's (192.0.2.1)
    would hang ``serve``. So resolve it as asyncio will (every address it gives) and bind a
    socket to each on an ephemeral port: a busy *port* stays viser's business (it takes the
    next free one), a bad *address* fails here. The name look-up gets ``timeout_s`` seconds.
    """
    found: dict = {}

    def resolve():
        try:
            found["infos"] = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        except (OSError, UnicodeError) as exc:
            found["error"] = exc

    looker = threading.Thread(target=resolve, name="resolve-host", daemon=True)
    looker.start()
    looker.join(timeout_s)
    if looker.is_alive():
        raise HostError(f"{host}: cannot bind (no answer from the name look-up in {timeout_s:g} s)")
    if "error" in found:
        raise HostError(f"{host}: cannot bind ({_os_reason(found['error'])})")
    for family, type_, proto, _, addr in dict.fromkeys(found["infos"]):
        try:
            with socket.socket(family, type_, proto) as sock:
                if family == socket.AF_INET6 and hasattr(socket, "IPPROTO_IPV6"):
                    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)  # as asyncio binds
                sock.bind((addr[0], 0) + tuple(addr[2:]))
        except OSError as exc:
            raise HostError(f"{host}: cannot bind ({_os_reason(exc)})") from None


def _os_reason(exc: BaseException) -> str:
    return one_line(getattr(exc, "strerror", None) or exc or type(exc).__name__, 200)


def serve(scenario_path=api.DEFAULT_SCENARIO, host: str = "127.0.0.1", port: int = 8080, runs: int = 20,
          seed: int = 1, block: bool = True):
    """Start the dashboard; print its address; with block, serve until interrupted.

    Raises HostError (a ValueError) at once for an address that cannot be served on, and
    ScenarioError for a bad scenario file, both before a server starts.
    """
    import viser

    check_host(host)
    scn_path = Path(scenario_path)
    api.load_scenario(scn_path)  # a bad file fails here, before a server starts
    server = viser.ViserServer(host=host, port=port, label="gmti-bias")
    dash = Dashboard(server, scn_path, runs=runs, seed=seed)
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
