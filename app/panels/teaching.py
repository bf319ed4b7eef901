"""The Teaching folder: app/teaching.py's explanation of the shown mode, at the current settings."""
from __future__ import annotations

import numpy as np

from ..teaching import teaching_html
from ..text import MAX_SHOWN_CHARS, html_text
from ..view import View


def teaching_values(overrides: dict, scn) -> dict:
    """The values app.teaching explains (display units): the controls' overrides and the
    scenario's mean revisit and standoff."""
    o = overrides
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


class TeachingPanel:
    """One HTML block: the estimator's mode (or the first curve's) explained."""

    def __init__(self, gui):
        with gui.add_folder("Teaching", expand_by_default=False):
            self.html = gui.add_html("")

    def show(self, view: View, values: dict):
        mode = view.request.focus or view.request.modes[0]
        try:
            self.html.content = teaching_html(mode, values)
        except ValueError as exc:
            self.html.content = f"<p>{html_text(exc, MAX_SHOWN_CHARS)}</p>"
