"""The estimator's inputs: Biases (and Random errors), Detection, Fiducials and Modes folders.

A change of any of them is a new request (``ControlsPanel.inputs``, wired by the Dashboard).
The mode names, and which modes are fiducial sources, come from ``core.api``.
"""
from __future__ import annotations

from dataclasses import dataclass

from core import api

SINGLE_MODES = api.ALL_SINGLE_MODES
"""core's single modes: the references, then the fiducial sources."""
SOURCES = api.FIDUCIAL_SOURCES
"""The fiducial sources; the estimator's mode is one of FIDUCIAL_CHOICES."""

NO_ESTIMATOR = "none (no bias estimation)"
"""The fiducial control's choice that runs no bias estimator: only the checked curves."""

FIDUCIAL_CHOICES: dict[str, str | None] = {
    # the fiducial control's label -> the estimator's mode (core.api.parse_modes); one click moves
    # between the paper's setups (its decoupled filter), their unions and the coupled estimator
    "surveyed static movers": "surveyed",
    "non-surveyed static movers": "non_surveyed",
    "moving-target tracks only": "tracks",
    "surveyed + tracks": "surveyed+tracks",
    "non-surveyed + tracks": "non_surveyed+tracks",
    "surveyed + non-surveyed + tracks": "surveyed+non_surveyed+tracks",
    "coupled: surveyed": "surveyed@coupled",
    "coupled: non-surveyed": "non_surveyed@coupled",
    "coupled: tracks only": "tracks@coupled",
    "coupled: non-surveyed + tracks": "non_surveyed+tracks@coupled",
    NO_ESTIMATOR: None,
}
FIDUCIAL_LABEL = {mode: label for label, mode in FIDUCIAL_CHOICES.items() if mode}
"""The fiducial control's label of an estimator mode."""


def source_label(source: str) -> str:
    """A fiducial source's label: its mode's label in core.api.MODE_STYLES, without what every
    source shares ("bias EKF, surveyed static movers" -> "surveyed static movers")."""
    return api.mode_style(source).label.removeprefix("bias EKF, ")


def fiducial_choice(sources) -> str:
    """The fiducial control's label for a set of fiducial sources (() -> no estimator); a
    mode name (e.g. "non_surveyed@coupled") is taken as it is."""
    if isinstance(sources, str):
        return FIDUCIAL_LABEL[sources]
    if not sources:
        return NO_ESTIMATOR
    return FIDUCIAL_LABEL["+".join(s for s in SOURCES if s in sources)]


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


def scenario_value(scn, dotted: str) -> float:
    """A scenario's value of a dotted file key, in file units."""
    table, key = dotted.split(".")
    return float(api.scenario_values(scn)[table][key])


class ControlsPanel:
    """Sliders (by scenario key), association, fiducial sources and static movers used, curves.

    Holds no state of its own: the values are the GUI handles'.
    """

    def __init__(self, gui, scn):
        self._gui = gui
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
            gui.add_markdown("`gnn` and `mht` track from the unlabelled reports: a result takes several "
                             "seconds (about 1.1 s per run of five modes on the paper scenario), not under one.")

        with gui.add_folder("Fiducials"):
            self.fiducials = gui.add_dropdown(
                "estimator's fiducials", tuple(FIDUCIAL_CHOICES), initial_value=fiducial_choice("surveyed@coupled"),
                hint="what the bias filter takes as fiducials: the paper's decoupled filter, or 'coupled:' "
                     "the coupled track-and-bias estimator (several seconds at 20 runs; about 11 s with gnn / mht)")
            n_static = len(scn.static_movers)
            self.static_used = gui.add_slider("static movers used", 0, max(n_static, 1), 1,
                                              min(scn.fiducials.static_movers_used, n_static), disabled=n_static == 0)
            self.sliders[SURVEY_SLIDER.key] = self._slider(SURVEY_SLIDER, scn)

        with gui.add_folder("Modes (curves)"):
            self.mode_boxes = {m: gui.add_checkbox(m, m in api.PAPER_MODES) for m in SINGLE_MODES}

    def _slider(self, spec: SliderSpec, scn):
        value = scenario_value(scn, spec.key)
        return self._gui.add_slider(spec.label, min(spec.lo, value), max(spec.hi, value), spec.step, value,
                                    hint=f"{api.key_spec(spec.key).doc} ({spec.key})")

    def inputs(self) -> tuple:
        """The handles whose change asks for a new result."""
        return (*self.sliders.values(), self.association, self.fiducials, self.static_used,
                *self.mode_boxes.values())

    def overrides(self) -> dict:
        """The scenario keys the controls set (file units)."""
        out = {key: float(h.value) for key, h in self.sliders.items()}
        out["fiducials.static_movers_used"] = int(self.static_used.value)
        out["tracker.association"] = str(self.association.value)
        return out

    def focus_mode(self) -> str | None:
        """The estimator's mode: the fiducial control's choice (None: no estimator)."""
        return FIDUCIAL_CHOICES.get(self.fiducials.value)

    def curve_modes(self) -> tuple[str, ...]:
        """The modes to compute: the checked references, the estimator's mode, the other checked sources."""
        modes = [m for m in SINGLE_MODES if self.mode_boxes[m].value and m not in SOURCES]
        focus = self.focus_mode()
        if focus:
            modes.append(focus)
        modes += [m for m in SOURCES if self.mode_boxes[m].value and m != focus]
        return tuple(modes)

    def set_from(self, scn):
        """Show a scenario's values (call it quietly: one request after, not one per control)."""
        for key, h in self.sliders.items():
            v = scenario_value(scn, key)
            h.min, h.max = min(h.min, v), max(h.max, v)
            h.value = v
        n_static = len(scn.static_movers)
        self.static_used.max = max(n_static, 1)
        self.static_used.disabled = n_static == 0
        self.static_used.value = min(scn.fiducials.static_movers_used, n_static)
        self.association.value = scn.tracker.association

    def set_curves(self, curves, sources):
        """Check exactly these curves and choose these fiducial sources (a tuple of sources, or
        an estimator mode name such as "non_surveyed@coupled"); call it quietly."""
        for m, h in self.mode_boxes.items():
            h.value = m in curves
        self.fiducials.value = fiducial_choice(sources)
