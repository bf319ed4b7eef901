"""The Story folder: the paper's Figure 4 told in steps for a stakeholder demo.

Each step sets the curves, the estimator's fiducials and the map's view (the scenario's own
bias and noise values, as the presets do) and shows a two-line caption: what the step shows,
then the numbers on the screen (the result's time-averaged RMS HTLE with its 95 % interval
over the runs, the paired ranking against the step's reference and the paper's figure where
the paper's settings and target apply). The numbers are the result's, never written here.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core import api

from ..text import md_text
from ..view import View


@dataclass(frozen=True)
class StoryStep:
    """One step: its title, what it shows, the curves, the estimator's fiducials (a mode name or
    None), the mode the caption quotes, the mode it is ranked against (None: no ranking) and the
    map's view ("theatre": the sensors and the region; "region": the surveillance region)."""

    title: str
    text: str
    curves: tuple[str, ...]
    fiducials: str | None
    quoted: str
    against: str | None
    camera: str = "region"


STEPS = (
    StoryStep("No bias", "Two airborne radars about 100 km away, perfectly calibrated: the tracks' error is "
              "the measurement noise alone.", ("no_bias",), None, "no_bias", None, "theatre"),
    StoryStep("Biases ignored", "The same sensors with slowly varying range, azimuth and platform biases, "
              "tracked as if there were none.", ("no_bias", "ignore"), None, "ignore", "no_bias"),
    StoryStep("Inflated noise", "The usual fix without a bias filter: inflate the measurement noise by the "
              "bias variance (the paper's ≈ 8 m curve).", ("no_bias", "ignore", "bias_comp"), None,
              "bias_comp", "ignore"),
    StoryStep("Surveyed static movers", "The paper's bias EKF with static movers at surveyed locations as "
              "fiducials.", ("no_bias", "bias_comp"), "surveyed", "surveyed", "bias_comp"),
    StoryStep("Non-surveyed static movers", "The same filter with static movers whose location is unknown: "
              "it can pin the bias only relative to their tracks.", ("no_bias", "bias_comp", "surveyed"),
              "non_surveyed", "non_surveyed", "bias_comp"),
    StoryStep("Moving targets only", "No static movers: the moving targets' own tracks are the fiducials.",
              ("no_bias", "bias_comp"), "tracks", "tracks", "bias_comp"),
    StoryStep("Coupled estimator", "The paper's future work: one filter for the biases, the static movers and "
              "the tracks with all cross-covariances (oracle association).", ("no_bias", "non_surveyed"),
              "non_surveyed@coupled", "non_surveyed@coupled", "non_surveyed"),
)


def _target_name(target: str | None) -> str:
    return "all_movers" if target is None else target


def caption_numbers(view: View, step: StoryStep, target: str | None) -> str:
    """The caption's second line: the step's numbers from the result shown (of one mover, or
    of all movers for target None)."""
    res = view.results
    name = _target_name(target)
    if step.quoted not in res.mode_names:
        return "(computing…)"
    row = res.summary().query("mode == @step.quoted and target == @name")
    if row.empty or not np.isfinite(row.rms_htle_m.iloc[0]):
        return f"{md_text(step.quoted)}: no track of {md_text(name)} in the window."
    r = row.iloc[0]
    text = f"**{md_text(step.quoted)}: {r.rms_htle_m:.2f} m**"
    if np.isfinite(r.rms_htle_lo_m):
        text += f" [{r.rms_htle_lo_m:.2f}, {r.rms_htle_hi_m:.2f}]"
    text += f" RMS HTLE of {md_text(name.replace('_', ' '))}, {res.runs} runs"
    if step.against is not None and step.against in res.mode_names and res.runs > 1:
        rk = res.rank_modes(step.quoted, step.against, name)
        ratio = res.mean_rms_htle(step.quoted, name) / res.mean_rms_htle(step.against, name)
        if not rk.resolved:
            order = "not resolved from"
        else:
            order = "below" if rk.verdict.startswith(f"{step.quoted} <") else "above"
        text += f"; {ratio:.2f} × {md_text(step.against)}, {order} it at 95 %"
    paper = api.PAPER_FIGURE4_M.get(step.quoted)
    if paper is not None:
        text += f" (paper, its target 3: ≈ {paper:g} m)"
    return text + "."


class StoryPanel:
    """Back / next through ``STEPS``; ``apply(step)`` is the dashboard's (it sets the controls,
    the map's view and submits one request). The step index is touched by button callbacks
    only, under the dashboard's lock (the buttons' callbacks take it through ``apply``)."""

    def __init__(self, gui, apply: Callable[[StoryStep], None], on_camera: Callable[[str], None] = lambda v: None):
        self._apply, self._on_camera = apply, on_camera
        self.index = -1  # no step shown yet
        with gui.add_folder("Story: the paper's Figure 4", expand_by_default=False):
            self.caption = gui.add_markdown("Step through the paper's result: **next** sets the controls, "
                                            "the curves and the map for each case.")
            self.back = gui.add_button("◀ back", disabled=True)
            self.next = gui.add_button("next ▶")
        self.back.on_click(lambda e: self.go(self.index - 1))
        self.next.on_click(lambda e: self.go(self.index + 1))

    @property
    def step(self) -> StoryStep | None:
        return STEPS[self.index] if 0 <= self.index < len(STEPS) else None

    def go(self, index: int):
        """Show step ``index`` (clamped to the steps) and apply it."""
        self.index = int(np.clip(index, 0, len(STEPS) - 1))
        self.back.disabled = self.index == 0
        self.next.disabled = self.index == len(STEPS) - 1
        step = STEPS[self.index]
        self.caption.content = self._head(step) + "\n\n(computing…)"
        self._apply(step)  # the controls and one request; then every browser's map
        self._on_camera(step.camera)

    def _head(self, step: StoryStep) -> str:
        return f"**{self.index + 1}/{len(STEPS)} {md_text(step.title)}.** {md_text(step.text)}"

    def show(self, view: View, target: str | None):
        """A new result: the caption's numbers, when the result is the step's."""
        step = self.step
        if step is None or view.request.focus != step.fiducials or set(view.request.modes) < set(step.curves):
            return
        self.caption.content = self._head(step) + "\n\n" + caption_numbers(view, step, target)
