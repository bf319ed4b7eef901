"""The modes: how one lane of the estimation treats the biases, and how every page draws it.

Modes
-----
``no_bias``       the same scenario measured without biases, nothing estimated
``ignore``        biased measurements, nothing done
``bias_comp``     no estimation; R inflated by the bias variances mapped to range / azimuth
``surveyed``      bias EKF on the static movers at their surveyed locations
``non_surveyed``  bias EKF on the same static movers located online by their tracks
``tracks``        bias EKF on the moving-target tracks
``a+b``           any union of the three fiducial sources, e.g. ``non_surveyed+tracks``
                  (a static mover both surveyed and tracked is used at its survey location)
``a@coupled``     the coupled (augmented) estimator with mode a's information set, for any
                  fiducial mode or union (``surveyed@coupled``, ``non_surveyed+tracks@coupled``):
                  biases, static movers and movers in one state (``core.tracking.coupled``;
                  with gnn / mht ``core.tracking.coupled_tracker``)
``consider``      no estimation; the biases are consider states of a Schmidt-Kalman filter:
                  their covariance and the tracks' cross-covariances with them are carried
                  (``core.tracking.consider``; with gnn / mht ``core.tracking.coupled_tracker``)

``MODE_STYLES`` is the one table of their labels, colours and line styles: the dashboard's
map and plots, the PNG that ``gmti-bias run`` writes and the command line all read it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIDUCIAL_SOURCES = ("surveyed", "non_surveyed", "tracks")
REFERENCE_MODES = ("no_bias", "bias_comp", "ignore", "consider")
PAPER_MODES = ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks")
COUPLED_MODES = ("surveyed@coupled", "non_surveyed@coupled", "tracks@coupled")
"""The paper's three fiducial setups in the coupled track-and-bias estimator (its "future work"):
the rows ``reproduce`` and ``report`` carry beside the paper's five."""
ALL_SINGLE_MODES = ("no_bias", "bias_comp", "ignore", "consider", "surveyed", "non_surveyed", "tracks")


@dataclass(frozen=True)
class Mode:
    """How one lane treats the biases."""

    name: str
    unbiased: bool = False
    inflate_R: bool = False
    fiducials: frozenset = frozenset()
    consider: bool = False
    coupled: bool = False

    @property
    def estimates_bias(self) -> bool:
        return bool(self.fiducials)


@dataclass(frozen=True)
class ModeStyle:
    """How a mode is drawn: label, RGB colour (0-255) and matplotlib line style."""

    label: str
    rgb: tuple[int, int, int]
    line: str

    @property
    def css(self) -> str:
        return "#{:02x}{:02x}{:02x}".format(*self.rgb)

    @property
    def mpl(self) -> tuple[float, float, float]:
        return tuple(c / 255.0 for c in self.rgb)


MODE_STYLES = {
    "no_bias": ModeStyle("no bias (reference)", (46, 160, 67), "-"),
    "ignore": ModeStyle("biases ignored", (214, 39, 40), ":"),
    "bias_comp": ModeStyle("bias compensation (inflated R)", (255, 127, 14), ":"),
    "consider": ModeStyle("consider filter (Schmidt-Kalman)", (140, 86, 75), "--"),
    "surveyed": ModeStyle("bias EKF, surveyed static movers", (31, 119, 180), "--"),
    "non_surveyed": ModeStyle("bias EKF, non-surveyed static movers", (148, 103, 189), "-."),
    "tracks": ModeStyle("bias EKF, moving-target tracks", (227, 119, 194), "-"),
}
UNION_STYLE = ModeStyle("bias EKF, union of fiducial sources", (23, 190, 207), "-")


def mode_style(name: str) -> ModeStyle:
    """The style of a mode by name; a union of fiducial sources shares one style; a coupled
    mode is its decoupled mode's colour, darker, dashed."""
    base, _, suffix = name.partition("@")
    if suffix == "coupled":
        st = MODE_STYLES.get(base, UNION_STYLE)
        return ModeStyle(st.label + ", coupled", tuple(int(c * 0.6) for c in st.rgb), "--")
    return MODE_STYLES.get(name, UNION_STYLE)


def parse_mode(name: str) -> Mode:
    """Mode from its name; raises ValueError naming the allowed names."""
    name = name.strip()
    base, at, suffix = name.partition("@")
    if at:
        if suffix != "coupled":
            raise ValueError(f"mode {name!r}: unknown suffix {'@' + suffix!r}; allowed: @coupled")
        m = parse_mode(base)
        if not m.fiducials:
            raise ValueError(f"mode {name!r}: @coupled needs a fiducial mode or union "
                             f"({', '.join(FIDUCIAL_SOURCES)}), not {base!r}")
        return Mode(m.name + "@coupled", fiducials=m.fiducials, coupled=True)
    if name == "no_bias":
        return Mode(name, unbiased=True)
    if name == "ignore":
        return Mode(name)
    if name == "bias_comp":
        return Mode(name, inflate_R=True)
    if name == "consider":
        return Mode(name, consider=True)
    parts = name.split("+")
    bad = [p for p in parts if p not in FIDUCIAL_SOURCES]
    if bad or len(set(parts)) != len(parts):
        allowed = ", ".join(REFERENCE_MODES + FIDUCIAL_SOURCES)
        raise ValueError(f"mode {name!r}: unknown; allowed: {allowed}, or a '+' union of "
                         f"{', '.join(FIDUCIAL_SOURCES)}")
    canon = "+".join(p for p in FIDUCIAL_SOURCES if p in parts)
    return Mode(canon, fiducials=frozenset(parts))


def ignored_inputs(mode: Mode) -> tuple[str, ...]:
    """Scenario tables and keys (dotted file keys) a mode's results do not depend on.

    Given the same scenario otherwise, runs and seed, a mode's lane comes out bit for bit the
    same whatever these hold, because the simulation draws its random numbers in an order
    that does not depend on them (``simulation.simulate``: bias paths from unit normals, then
    noise, detections and survey errors) and the lanes are independent. The dashboard uses it
    to recompute only the modes a change touches; tests/estimation/test_engine.py checks it per mode.
    """
    out = ["scenario"]  # name and description
    if mode.unbiased:
        out.append("bias")
    if not mode.fiducials:
        out.append("fiducials")
    else:
        if "surveyed" not in mode.fiducials:
            out.append("fiducials.survey_sigma_m")
        if not mode.fiducials & {"surveyed", "non_surveyed"}:
            out.append("fiducials.static_movers_used")
    if not mode.coupled:  # the coupled estimator's re-processing (``tracking.coupled``) only
        out.append("tracker.coupled_reprocess_dwells")
    return tuple(out)


@dataclass(frozen=True)
class ModeLanes:
    """Per lane (L,) bool arrays of a tuple of modes."""

    unbiased: np.ndarray   # measured without biases
    inflate: np.ndarray    # bias_comp's inflated R
    estimates: np.ndarray  # runs a bias filter
    surveyed: np.ndarray   # fiducial sources
    non_surveyed: np.ndarray
    tracks: np.ndarray

    @classmethod
    def of(cls, modes) -> ModeLanes:
        return cls(unbiased=np.array([m.unbiased for m in modes], bool),
                   inflate=np.array([m.inflate_R for m in modes], bool),
                   estimates=np.array([m.estimates_bias for m in modes], bool),
                   surveyed=np.array(["surveyed" in m.fiducials for m in modes], bool),
                   non_surveyed=np.array(["non_surveyed" in m.fiducials for m in modes], bool),
                   tracks=np.array(["tracks" in m.fiducials for m in modes], bool))

    @property
    def estimating(self) -> np.ndarray:
        """Indices of the lanes that estimate the biases."""
        return np.flatnonzero(self.estimates)
