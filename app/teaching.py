"""The dashboard's "Teaching" panel: the result on screen explained, with its own numbers.

``teaching_sections(mode, values, results, time_s)`` returns the panel's sections, each an
HTML fragment (no <html>/<body>) for viser's ``gui.add_html``, most important first:

1. The bias filter, one dwell   the whole cycle of the paper's filter (OU prediction, compound
                                innovation, H_b, H_f, S, gain, state and Joseph covariance update)
                                at one dwell of the result, every number recomputed from it; for a
                                coupled mode the joint filter's dwell instead (its blocks and their
                                sigmas, the bias / fiducial cross-correlations, and the update
                                redone with the cross-covariances zeroed: ``core.api.joint_dwell``)
2. What to look for             the table's RMS HTLE with intervals, beside the paper's Fig. 4,
                                and only the orderings the intervals resolve
3. Non-surveyed fiducials       the observability report: what the filter claims to learn
                                against what it learns
4. The spikes                   HTLE spikes found in the curves, and their cause found in the truth
5. Why some sliders move little the azimuth bias on a road-constrained track, from the geometry
6. How this mode treats biases  the mode's update / inflation / fiducials (settings only)
7. Measurement model, 8. Bias dynamics (OU)   paper Eq. 6-10 at the current settings

Without a result (``results`` None) only 2 (the paper's figures), 6, 7 and 8 are given.
``teaching_html`` joins the sections into one fragment (for a report).

Numbers come from the ``core.api.Results`` on screen: the filter's stored estimates and
covariances (``est.bias_est``, ``est.bias_P``, run 0, whose covariances are kept), its tracks,
reports and geometry; ``bias_cycle`` recomputes the stacked EKF update from them, and the
panel shows how closely that reproduces the filter's own posterior (the project computes it
in information form, ``core.kernels.steps.bias_step``; the two forms are equal). For a
coupled mode (oracle association) section 1 shows ``core.api.joint_dwell`` instead: the lane
replayed to the dwell in core, every number of it computed there (this module formats them).

viser 1.1.1's markdown and HTML have no KaTeX: equations are Unicode text in monospace blocks.
Untrusted names (targets, sensors, modes from an uploaded scenario) go through ``app.text``.
"""
from __future__ import annotations

import html
import math
from collections.abc import Mapping
from dataclasses import dataclass
from itertools import combinations, pairwise

import numpy as np

from core import api

from .text import html_text

FIDUCIAL_SOURCES = ("surveyed", "non_surveyed", "tracks")
REFERENCE_MODES = ("no_bias", "ignore", "bias_comp")
UNION_MODES = tuple("+".join(c) for n in (2, 3) for c in combinations(FIDUCIAL_SOURCES, n))
TEACHING_MODES = REFERENCE_MODES + FIDUCIAL_SOURCES + UNION_MODES
"""The modes the settings-only text (sections 6-8) knows by name; others (consider, coupled
variants) are described from their ``core.api`` Mode."""

VALUE_KEYS = (
    "range_sigma_m", "range_tau_s", "azimuth_sigma_mrad", "azimuth_tau_s",
    "platform_sigma_m", "platform_tau_s",
    "noise_range_sigma_m", "noise_azimuth_sigma_mrad", "noise_range_rate_sigma_mps",
    "survey_sigma_m", "static_movers_used", "revisit_s", "standoff_km",
)
_POSITIVE_KEYS = ("range_tau_s", "azimuth_tau_s", "platform_tau_s", "revisit_s", "standoff_km")

SECTION_TITLES = (
    "1. The bias filter, one dwell (this result's numbers)",
    "2. What to look for",
    "3. Non-surveyed: the bias relative to the static tracks",
    "4. The spikes in the curves",
    "5. Why some sliders move little",
    "6. How this mode treats the biases",
    "7. Measurement model with biases",
    "8. Bias dynamics (Ornstein-Uhlenbeck)",
)
NEEDS_RESULT = (0, 2, 3, 4)
"""Indices of the sections that need a result (the others follow the settings alone)."""

PAPER_FIG4_RMS_HTLE_M = dict(api.PAPER_FIGURE4_M)
"""Paper Sec. 5 / Fig. 4: target 3, RMS HTLE over 400-1400 s (``core.api.PAPER_FIGURE4_M``)."""
PAPER_ORDER = ("no_bias", "surveyed", "non_surveyed", "bias_comp")
"""The paper's ordering in Fig. 4, best first (tracks: no significant gain over bias comp)."""

SPIKE_MIN_RATIO = 2.0
"""A spike is a local maximum of a target's RMS HTLE at least this many times its window median..."""
SPIKE_MAD = 5.0
"""...and this many robust sigmas (1.4826 x the median absolute deviation) above it."""
SPIKE_MERGE_S = 30.0
"""Peaks of one target closer than this are one spike (the highest)."""
CAUSE_LOOKBACK_S = 30.0
"""How far before a peak its cause is looked for (speed changes, bends, gaps)."""
SPEED_CHANGE_MPS2 = 0.05
"""A target whose speed changes faster than this is manoeuvring (m/s^2)."""
BEND_RATE_RADPS = 0.005
"""A target whose heading turns faster than this is in a road bend (rad/s)."""

_EQ_STYLE = "font-family:monospace;font-size:12px;margin:4px 0 4px 8px;white-space:pre-wrap"
_PANEL_STYLE = "font-size:13px;line-height:1.35"
_LIST_STYLE = "margin:2px 0 4px 0;padding-left:18px"

_MODE_SUMMARY = {
    "no_bias": "the same scenario measured without biases: the reference floor.",
    "ignore": "biased measurements, nothing done about the biases.",
    "bias_comp": "biased measurements, no estimation; the noise R is inflated by the bias "
                 "variances.",
    "surveyed": "bias EKF on the static movers at their surveyed locations.",
    "non_surveyed": "bias EKF on the same static movers, located online by their own tracks.",
    "tracks": "bias EKF on the moving-target tracks.",
}


# ----------------------------------------------------------------------------- validation

def parse_teaching_mode(mode: str):
    """The ``core.api`` Mode of a mode name; ValueError naming it and the allowed names."""
    if not isinstance(mode, str):
        raise ValueError(f"mode {mode!r}: unknown; allowed: {', '.join(TEACHING_MODES)}")
    try:
        (parsed,) = api.parse_modes([mode])
    except ValueError as exc:
        raise ValueError(f"mode {mode!r}: {exc}; allowed: {', '.join(REFERENCE_MODES + FIDUCIAL_SOURCES)}, "
                         f"or a '+' union of {', '.join(FIDUCIAL_SOURCES)}: {', '.join(UNION_MODES)}") from None
    if parsed.name != mode:
        raise ValueError(f"mode {mode!r}: unknown (did you mean {parsed.name!r}?); allowed: "
                         f"{', '.join(REFERENCE_MODES + FIDUCIAL_SOURCES)}, or a '+' union: {', '.join(UNION_MODES)}")
    return parsed


def fiducial_sources(mode: str) -> tuple[str, ...]:
    """The fiducial sources of a mode in canonical order (empty for a mode that estimates nothing)."""
    fid = parse_teaching_mode(mode).fiducials
    return tuple(s for s in FIDUCIAL_SOURCES if s in fid)


def _checked_values(values: Mapping[str, object]) -> dict[str, float]:
    """The VALUE_KEYS of values as floats; ValueError naming a missing or bad key."""
    if not isinstance(values, Mapping):
        raise ValueError(f"values must be a dict with keys {', '.join(VALUE_KEYS)}")  # noqa: TRY004
    missing = [k for k in VALUE_KEYS if k not in values]
    if missing:
        raise ValueError(f"values: missing key {missing[0]!r}"
                         + (f" (also missing: {', '.join(missing[1:])})" if len(missing) > 1 else ""))
    checked: dict[str, float] = {}
    for key in VALUE_KEYS:
        raw = values[key]
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise ValueError(f"values[{key!r}] = {raw!r}: must be a finite number")
        if key in _POSITIVE_KEYS and raw <= 0:
            raise ValueError(f"values[{key!r}] = {raw!r}: must be > 0")
        if raw < 0:
            raise ValueError(f"values[{key!r}] = {raw!r}: must be >= 0")
        if key == "static_movers_used" and raw != int(raw):
            raise ValueError(f"values[{key!r}] = {raw!r}: must be a whole number")
        checked[key] = float(raw)
    return checked


# ----------------------------------------------------------------------------- formatting

def format_number(x: float, min_decimals: int = 0, significant: int = 3) -> str:
    """x to `significant` figures without exponent or trailing zeros, but at least
    `min_decimals` decimals: 6.0 -> '6', 500 -> '500', (2.0, 1) -> '2.0', 0.2814 -> '0.281'."""
    if not math.isfinite(x):
        return "–"
    if x == 0:
        decimals = min_decimals
    else:
        decimals = max(min_decimals, significant - 1 - math.floor(math.log10(abs(x))))
    text = f"{x:.{decimals}f}"
    if "." in text:
        whole, frac = text.split(".")
        frac = frac.rstrip("0").ljust(min_decimals, "0")
        text = whole + ("." + frac if frac else "")
    return "0" if text in ("-0", "-0.0") else text


def fixed(x: float, decimals: int = 2) -> str:
    """x with a fixed number of decimals and a sign column (for matrices): ' 0.12', '-3.40'."""
    return "–" if not math.isfinite(x) else f"{x:+.{decimals}f}".replace("+", " ")


def _m(x: float) -> str:
    return f"{format_number(x)} m"


def _s(x: float) -> str:
    return f"{format_number(x)} s"


def _mrad(x: float) -> str:
    return f"{format_number(x, min_decimals=1)} mrad"


def _km(x: float) -> str:
    return f"{format_number(x)} km"


def _eq(*lines: str) -> str:
    return f'<div style="{_EQ_STYLE}">' + "<br>".join(lines) + "</div>"


def _ul(*items: str) -> str:
    return f'<ul style="{_LIST_STYLE}">' + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def _p(text: str) -> str:
    return f'<p style="margin:3px 0">{text}</p>'


def _name(text) -> str:
    """An untrusted name (target, sensor, mode) for the page."""
    return html_text(text, 80)


# ----------------------------------------------------------------------------- the physics

def ou_step(sigma: float, tau_s: float, dt_s: float) -> tuple[float, float]:
    """Exact OU step over dt_s: (F = e^(-dt/tau), step sigma = sigma sqrt(1 - e^(-2 dt/tau)))."""
    transition = math.exp(-dt_s / tau_s)
    return transition, sigma * math.sqrt(-math.expm1(-2.0 * dt_s / tau_s))


def ground_displacement_m(angle_mrad: float, standoff_km: float) -> float:
    """Displacement across the line of sight of an angle error at a distance: mrad x km = m."""
    return angle_mrad * standoff_km


def bias_comp_sigmas(v: Mapping[str, float]) -> tuple[float, float]:
    """Inflated (range m, azimuth mrad) sigmas of bias_comp: R' = R + diag(sigma_r^2 +
    sigma_p^2, sigma_theta^2 + (sigma_p / D)^2), the platform offset (sigma_p per ENU axis)
    mapped to range along the line of sight and to azimuth across it at the standoff D."""
    range_m = math.sqrt(v["noise_range_sigma_m"] ** 2 + v["range_sigma_m"] ** 2 + v["platform_sigma_m"] ** 2)
    platform_mrad = v["platform_sigma_m"] / v["standoff_km"]          # m / km = mrad
    azimuth_mrad = math.sqrt(v["noise_azimuth_sigma_mrad"] ** 2 + v["azimuth_sigma_mrad"] ** 2
                             + platform_mrad ** 2)
    return range_m, azimuth_mrad


def _components(v: Mapping[str, float]) -> list[tuple[str, str, float, float, object]]:
    """(label, symbol html, sigma, tau, formatter) of range, azimuth, platform."""
    return [
        ("range", "r<sub>b</sub>", v["range_sigma_m"], v["range_tau_s"], _m),
        ("azimuth", "θ<sub>b</sub>", v["azimuth_sigma_mrad"], v["azimuth_tau_s"], _mrad),
        ("platform", "x<sub>b</sub>, y<sub>b</sub>, z<sub>b</sub>", v["platform_sigma_m"],
         v["platform_tau_s"], _m),
    ]


# ----------------------------------------------------------------------------- settings-only sections

def _section_measurement(mode: str, sources: tuple[str, ...], v: Mapping[str, float]) -> str:
    D = v["standoff_km"]
    az_bias_m = ground_displacement_m(v["azimuth_sigma_mrad"], D)
    az_white_m = ground_displacement_m(v["noise_azimuth_sigma_mrad"], D)
    if mode == "no_bias":
        here = "In this mode all five biases are zero in the simulated reports; the numbers " \
               "below are what the biased modes face."
    elif mode == "ignore":
        here = "Here the reports carry the biases, and the target filters predict as if they " \
               "were zero."
    elif mode == "bias_comp":
        here = "Here the reports carry the biases; the target filters treat them as extra " \
               "white noise (section 3)."
    else:
        here = "Here the reports carry the biases; the target filters predict ẑ = h(X̂<sub>t</sub>, " \
               "X̂<sub>b</sub>) with the sensor's predicted bias estimate (paper Sec. 4)."
    return "".join([
        _p("A report is z = (r, θ, ṙ): range, azimuth (counter-clockwise from east) and "
           "range-rate, in the ENU frame at the sensor's <i>reported</i> location. The true "
           "platform is offset from it by (x<sub>b</sub>, y<sub>b</sub>, z<sub>b</sub>); range "
           "and azimuth carry offsets r<sub>b</sub>, θ<sub>b</sub> (paper Eq. 6-7):"),
        _eq("r = √((x<sub>t</sub>−x<sub>b</sub>)² + (y<sub>t</sub>−y<sub>b</sub>)² + "
            "(z<sub>t</sub>−z<sub>b</sub>)²) + r<sub>b</sub> + δr",
            "θ = atan2(y<sub>t</sub>−y<sub>b</sub>, x<sub>t</sub>−x<sub>b</sub>) "
            "+ θ<sub>b</sub> + δθ",
            "ṙ: no bias term"),
        _p(f"White errors: σ<sub>δr</sub> = {_m(v['noise_range_sigma_m'])}, σ<sub>δθ</sub> = "
           f"{_mrad(v['noise_azimuth_sigma_mrad'])}, σ<sub>ṙ</sub> = "
           f"{format_number(v['noise_range_rate_sigma_mps'])} m/s. {here}"),
        _p(f"On the ground, at standoff D = {_km(D)} (mrad × km = m), one sigma of each bias:"),
        _ul(f"azimuth bias: {_mrad(v['azimuth_sigma_mrad'])} × {_km(D)} ≈ {_m(az_bias_m)} "
            f"across the line of sight, the same for every report over ~τ; the white azimuth "
            f"error: {_mrad(v['noise_azimuth_sigma_mrad'])} × {_km(D)} ≈ {_m(az_white_m)}, "
            f"fresh at every report",
            f"range bias: {_m(v['range_sigma_m'])} along the line of sight (white: "
            f"{_m(v['noise_range_sigma_m'])})",
            f"platform offset: {_m(v['platform_sigma_m'])} per ENU axis "
            f"({_m(math.sqrt(3.0) * v['platform_sigma_m'])} in 3-D) shifts the whole picture "
            f"of that sensor by about as much"),
        _p("A mover's track is its arc length on a known road, and the roads run near the lines "
           "of sight, so the ranges fix it: the range biases dominate its error, the azimuth "
           "bias hardly enters (section 5 gives the number)."),
    ])


def _section_dynamics(mode: str, sources: tuple[str, ...], v: Mapping[str, float]) -> str:
    dt = v["revisit_s"]
    items = []
    for label, symbol, sigma, tau, fmt in _components(v):
        transition, step = ou_step(sigma, tau, dt)
        items.append(f"<b>{label}</b> {symbol}: σ = {fmt(sigma)}, τ = {_s(tau)} → "
                     f"F = {transition:.4f}, step σ = {fmt(step)}; "
                     f"τ/Δt ≈ {format_number(tau / dt)} revisits")
    longest = max(_components(v), key=lambda c: c[3])
    if mode == "no_bias":
        here = "Not active in this mode (the biases are zero); these are the dynamics the " \
               "biased modes face."
    elif mode == "ignore":
        here = "The true biases wander like this; the filters here ignore them."
    elif mode == "bias_comp":
        here = "Only σ is used here (the stationary variance, for the R inflation); τ is " \
               "not: a slowly varying error is treated as if it were fresh at each revisit."
    else:
        here = "The bias EKF applies this step at each dwell of the sensor: x̂<sub>b</sub> ← " \
               "F x̂<sub>b</sub>, P<sub>b</sub> ← F P<sub>b</sub> F<sup>T</sup> + Var w."
    return "".join([
        _p("Each bias component b is a first-order Gauss-Markov process (paper Eq. 8-10), "
           "bounded with stationary σ:"),
        _eq("db = −b/τ dt + √(2σ²/τ) dW",
            "b<sub>k+1</sub> = e<sup>−Δt/τ</sup> b<sub>k</sub> + w<sub>k</sub>",
            "Var w<sub>k</sub> = σ²(1 − e<sup>−2Δt/τ</sup>)"),
        _p(f"Per revisit, Δt = {_s(dt)}:"),
        _ul(*items),
        _p(f"τ is how long a bias stays correlated: corr = e<sup>−|t−t′|/τ</sup>, 37 % after "
           f"one τ. Long τ → nearly constant over the run, so more fiducial scans pile up "
           f"information about the same value (the longest here: {longest[0]}, τ = "
           f"{_s(longest[3])}); short τ → it must be re-learnt all the time. {here}"),
    ])


def _fiducial_items(sources: tuple[str, ...], v: Mapping[str, float]) -> list[str]:
    n = int(v["static_movers_used"])
    movers = f"the first {n} static mover{'s' if n != 1 else ''}"
    none = " (static_movers_used = 0: no static fiducial, this source gives nothing)" if n == 0 else ""
    items = []
    if "surveyed" in sources:
        items.append(f"<b>surveyed</b>: {movers} at their surveyed locations, P<sub>f</sub> = "
                     f"σ<sub>s</sub>² I = ({_m(v['survey_sigma_m'])})² I{none}")
    if "non_surveyed" in sources:
        if "surveyed" in sources:
            items.append("<b>non_surveyed</b>: the same static movers; one that is surveyed is "
                         "used at its survey location, so this adds nothing here")
        else:
            items.append(f"<b>non_surveyed</b>: {movers} located by their own tracks, "
                         f"P<sub>f</sub> = track covariance. These tracks predict without the "
                         f"bias estimate, so they average the biased reports over the run{none}")
    if "tracks" in sources:
        items.append("<b>tracks</b>: the moving-target tracks (three in the paper), "
                     "P<sub>f</sub> = along-road variance. Their positions are estimated from "
                     "the same biased reports, so they partly absorb the bias")
    return items


def _section_update(mode: str, sources: tuple[str, ...], v: Mapping[str, float]) -> str:
    R_text = (f"R = diag(σ<sub>δr</sub>², σ<sub>δθ</sub>²) = diag(({_m(v['noise_range_sigma_m'])})², "
              f"({_mrad(v['noise_azimuth_sigma_mrad'])})²)")
    parts = []
    if mode == "no_bias":
        parts += [
            _p("No bias filter and no inflation; the target EKFs use the white-noise R, and "
               "here the reports really fit it:"),
            _eq(R_text, f"σ<sub>ṙ</sub> = {format_number(v['noise_range_rate_sigma_mps'])} m/s"),
            _p("This is the reference floor: no way of handling the biases can beat it."),
        ]
    elif mode == "ignore":
        parts += [
            _p("No bias filter; the target EKFs use the white-noise R as if the reports were "
               "unbiased:"),
            _eq(R_text),
            _p("The filter is overconfident: the bias adds an error that does not average out "
               "over revisits (it is correlated over τ), so the tracks sit off the truth while "
               "their covariance claims white-noise accuracy."),
        ]
    elif mode == "bias_comp":
        range_m, azimuth_mrad = bias_comp_sigmas(v)
        platform_mrad = v["platform_sigma_m"] / v["standoff_km"]
        parts += [
            _p("No estimation. R is inflated by the bias variances mapped to range and "
               "azimuth (platform: its share along the line of sight, and the angle it "
               "subtends across it at D):"),
            _eq("R′ = R + diag(σ<sub>r</sub>² + σ<sub>p</sub>², σ<sub>θ</sub>² + "
                "(σ<sub>p</sub>/D)²)",
                f"σ<sub>r</sub>′ = √({format_number(v['noise_range_sigma_m'])}² + "
                f"{format_number(v['range_sigma_m'])}² + {format_number(v['platform_sigma_m'])}²)"
                f" ≈ {_m(range_m)}",
                f"σ<sub>θ</sub>′ = √({format_number(v['noise_azimuth_sigma_mrad'], 1)}² + "
                f"{format_number(v['azimuth_sigma_mrad'], 1)}² + {format_number(platform_mrad, 1)}²)"
                f" ≈ {_mrad(azimuth_mrad)}"),
            _p("The filter becomes roughly consistent (it no longer trusts the reports more "
               "than they deserve) but blurry: every report counts for less, and the bias "
               "itself is still in the tracks."),
        ]
    else:
        parts += [
            _p("After each dwell the sensor's bias EKF takes one compound measurement: the "
               "(r, θ) reports of the F fiducials, stacked (Eq. 11-12), with the fiducial "
               "positions X̂<sub>f</sub> as known parameters:"),
            _eq("z = (z<sub>1</sub>, …, z<sub>F</sub>), h<sub>b</sub> = (h(X̂<sub>1</sub>, "
                "X<sub>b</sub>), …, h(X̂<sub>F</sub>, X<sub>b</sub>))",
                "S = H<sub>b</sub> P<sub>b</sub> H<sub>b</sub>ᵀ + blockdiag(H<sub>f</sub> "
                "P<sub>f</sub> H<sub>f</sub>ᵀ + R)",
                R_text),
            _p("Why P<sub>f</sub> is in S: a fiducial's position is itself uncertain (survey "
               "error for surveyed static movers, track error for non-surveyed ones and for "
               "moving-target tracks). Its report misses the prediction partly because the "
               "fiducial is not exactly where we think. Leave P<sub>f</sub> out and the filter "
               "is overconfident and attributes that position error to the bias; with it, "
               "well-located fiducials get more weight."),
            _p("Fiducials in this mode:"),
            _ul(*_fiducial_items(sources, v)),
        ]
    return "".join(parts)


# ----------------------------------------------------------------------------- one dwell of the bias EKF

BIAS_DISPLAY_SCALE = np.array([1.0, 1.0, 1.0, 1.0, 1e3])
"""SI -> display units of the bias state (x_b, y_b, z_b, r_b m; theta_b mrad)."""
Z_DISPLAY_SCALE = np.array([1.0, 1e3])
"""SI -> display units of a fiducial's (r m, theta mrad)."""
BIAS_SYMBOLS = ("x_b", "y_b", "z_b", "r_b", "θ_b")
BIAS_UNITS = ("m", "m", "m", "m", "mrad")


@dataclass(frozen=True)
class Fiducial:
    """One fiducial of a compound bias update (SI units).

    H_b : (2, 5) d(r, theta)/d(x_b, y_b, z_b, r_b, theta_b) at the predicted bias
    H_f : (2, 2) d(r, theta)/d(e, n) of the fiducial's ground point (region frame)
    P_f : (2, 2) its location covariance (m^2); y : (2,) innovation (m, rad)
    """

    name: str
    kind: str
    H_b: np.ndarray
    H_f: np.ndarray
    P_f: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class BiasCycle:
    """One dwell of one sensor's bias EKF in one mode and run, recomputed from a result (SI).

    Phi, Q : (5,) OU transition and process noise over dt_s; x_prev, P_prev : the posterior
    after the sensor's previous dwell; x_prior, P_prior : predicted; H_b (2F, 5), B (2F, 2F)
    = blockdiag(H_f P_f H_f' + R), S (2F, 2F), K (5, 2F), y (2F,): the stacked update;
    x_post, P_post: its result (Joseph form); x_filter, P_filter, nis_filter: what the filter
    stored at this dwell; x_true: the simulated bias.
    """

    mode: str
    k: int
    run: int
    sensor: str
    t_s: float
    dt_s: float
    Phi: np.ndarray
    Q: np.ndarray
    x_prev: np.ndarray
    P_prev: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    fiducials: tuple
    R2: np.ndarray
    H_b: np.ndarray
    B: np.ndarray
    S: np.ndarray
    K: np.ndarray
    y: np.ndarray
    x_post: np.ndarray
    P_post: np.ndarray
    nis: float
    x_filter: np.ndarray
    P_filter: np.ndarray
    nis_filter: float
    x_true: np.ndarray

    @property
    def posterior_mismatch(self) -> float:
        """Largest difference between this P_post and the filter's, over the filter's largest entry."""
        return float(np.max(np.abs(self.P_post - self.P_filter)) / np.max(np.abs(self.P_filter)))


def bias_prior_si(scn) -> tuple[np.ndarray, np.ndarray]:
    """(sigma (5,), tau (5,)) of the bias filter, as ``core.estimation.parameters.bias_prior``
    floors them (1 um, 1 nrad; tau >= 1 ns) so that P stays invertible."""
    b = scn.bias
    sigma = np.array([b.platform_sigma_m] * 3 + [b.range_sigma_m, b.azimuth_sigma_rad])
    tau = np.array([b.platform_tau_s] * 3 + [b.range_tau_s, b.azimuth_tau_s])
    return np.maximum(sigma, [1e-6, 1e-6, 1e-6, 1e-6, 1e-9]), np.maximum(tau, 1e-9)


def report_model(X_t, X_s, R_s, bias):
    """(r, theta) of a ground point and their derivatives (NOTATION.md ``h``, ``dz_dd``, ``dz_db``).

    X_t, X_s : (3,) ECEF (m); R_s : (3, 3) sensor R_enu_ecef; bias : (5,).
    Returns z (2,), dz_dd (2, 3) w.r.t. the target in sensor ENU, dz_db (2, 5) = [-dz_dd | e_r | e_theta].
    """
    rel = R_s @ (X_t - X_s) - bias[:3]
    rho = float(np.linalg.norm(rel))
    rho_h2 = rel[0] ** 2 + rel[1] ** 2
    dz_dd = np.array([rel / rho, [-rel[1] / rho_h2, rel[0] / rho_h2, 0.0]])
    z = np.array([rho + bias[3], math.atan2(rel[1], rel[0]) + bias[4]])
    return z, dz_dd, np.hstack([-dz_dd, np.eye(2)])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _fiducial_masks(res, mode) -> tuple[np.ndarray, np.ndarray]:
    """(fiducial, at its survey point) per target of a mode, as ``tracking.oracle.fiducial_masks``."""
    w = res.world
    used = w.static_index[:res.scenario.fiducials.static_movers_used]
    fid = np.zeros(w.n_targets, bool)
    surveyed = np.zeros(w.n_targets, bool)
    if "surveyed" in mode.fiducials:
        fid[used] = surveyed[used] = True
    if "non_surveyed" in mode.fiducials:
        fid[used] = True
    if "tracks" in mode.fiducials:
        fid[w.mover_index] = True
    return fid, surveyed


def cycle_modes(res) -> list[str]:
    """The modes of a result whose bias update ``bias_cycle`` recomputes: the decoupled bias EKF
    with the oracle association (not the coupled estimator, not a tracker's own fiducial choice)."""
    if res.scenario.tracker.association != "oracle" or res.est.tracker is not None:
        return []
    return [m.name for m in res.est.modes if m.estimates_bias and not m.coupled]


def bias_cycle(res, mode: str, k: int, run: int = 0) -> BiasCycle:
    """The bias EKF of dwell k's sensor in a mode, recomputed from the result (see ``BiasCycle``).

    The fiducials are those the filter used (``tracking.oracle``): the mode's fiducial targets
    with a report at k and a track before k; surveyed static movers at their survey point with
    P_f = survey sigma^2 I, others at their track after this dwell's update with its covariance
    (a mover's P_ss t t'). Run 0 only (the covariances kept). ValueError where there is no
    previous dwell of the sensor, no fiducial, or the mode is not one of ``cycle_modes``.
    """
    if mode not in cycle_modes(res):
        raise ValueError(f"mode {mode!r}: the bias cycle is recomputed for the decoupled bias EKF with the "
                         f"oracle association only ({', '.join(cycle_modes(res)) or 'none here'})")
    w, meas, est, scn = res.world, res.meas, res.est, res.scenario
    if run >= est.bias_P.shape[2]:
        raise ValueError(f"run = {run}: bias covariances are kept for runs 0..{est.bias_P.shape[2] - 1}")
    li = res.mode_names.index(mode)
    s = int(w.dwell_sensor[k])
    before = np.flatnonzero(w.dwell_sensor[:k] == s)
    if not before.size:
        raise ValueError(f"dwell {k}: the first of its sensor (no previous posterior)")
    sigma, tau = bias_prior_si(scn)
    dt = float(w.dwell_t_s[k] - w.dwell_t_s[before[-1]])
    Phi, Q = np.exp(-dt / tau), sigma**2 * -np.expm1(-2.0 * dt / tau)
    x_prev, P_prev = est.bias_est[k - 1, li, run, s], est.bias_P[k - 1, li, run, s]
    x_prior = Phi * x_prev
    P_prior = Phi[:, None] * P_prev * Phi[None, :] + np.diag(Q)
    fid, surveyed = _fiducial_masks(res, est.modes[li])
    use = fid & meas.detected[k, run] & est.track_valid[k - 1, li, run]
    X_s, R_s = w.sensor_ecef[k], w.sensor_R_enu_ecef[k]
    R2 = np.diag([scn.noise.range_sigma_m**2, scn.noise.azimuth_sigma_rad**2])
    fiducials = []
    for j in np.flatnonzero(use):
        if surveyed[j]:
            en, P_f, kind = meas.survey_en_m[run, j], np.eye(2) * scn.fiducials.survey_sigma_m**2, "surveyed"
        else:
            en, P_f = est.track_en[k, li, run, j], est.track_P_en[k, li, run, j]
            kind = "static-mover track" if w.is_static[j] else "moving-target track"
        X, _, J = w.frame.ground(np.asarray(en, float), jacobian=True)
        z_pred, dz_dd, H_b = report_model(X, X_s, R_s, x_prior)
        y = meas.z_biased[k, run, j, :2] - z_pred
        y[1] = _wrap(y[1])
        fiducials.append(Fiducial(w.target_names[j], kind, H_b, dz_dd @ R_s @ J, P_f, y))
    if not fiducials:
        raise ValueError(f"dwell {k}: no fiducial in mode {mode!r}")
    F = len(fiducials)
    H = np.vstack([f.H_b for f in fiducials])
    B = np.zeros((2 * F, 2 * F))
    for i, f in enumerate(fiducials):
        B[2 * i:2 * i + 2, 2 * i:2 * i + 2] = f.H_f @ f.P_f @ f.H_f.T + R2
    S = H @ P_prior @ H.T + B
    K = np.linalg.solve(S, H @ P_prior).T          # P H' S^-1 (S symmetric)
    y = np.concatenate([f.y for f in fiducials])
    IKH = np.eye(5) - K @ H
    P_post = IKH @ P_prior @ IKH.T + K @ B @ K.T   # Joseph form
    return BiasCycle(
        mode=mode, k=int(k), run=run, sensor=w.sensor_names[s], t_s=float(w.dwell_t_s[k]), dt_s=dt, Phi=Phi, Q=Q,
        x_prev=x_prev, P_prev=P_prev, x_prior=x_prior, P_prior=P_prior, fiducials=tuple(fiducials), R2=R2,
        H_b=H, B=B, S=S, K=K, y=y, x_post=x_prior + K @ y, P_post=0.5 * (P_post + P_post.T),
        nis=float(y @ np.linalg.solve(S, y)), x_filter=est.bias_est[k, li, run, s], P_filter=est.bias_P[k, li, run, s],
        nis_filter=float(est.bias_nis[k, li, run]), x_true=meas.bias_true[k, run, s])


def cycle_dwell(res, mode: str, time_s: float | None = None, run: int = 0) -> int | None:
    """The dwell the cycle is shown at (``core.api.lesson_dwell``)."""
    return api.lesson_dwell(res, mode, time_s, run)


# ----------------------------------------------------------------------------- spikes and their causes

@dataclass(frozen=True)
class Spike:
    """A spike of one target's RMS HTLE and what the truth shows before it.

    cause : "speed change", "road bend", "reports missing", "sensor in its turn" or "unexplained"
    peaks_m : each mode's RMS HTLE at the peak (mode name -> m); excess_m : above that mode's window median (m)
    manoeuvre : (start s, end s) of the target's speed change or bend before the peak (NaN: none)
    along_mean_m : mean over runs of the signed along-road error at the peak (negative: the
    track lags behind); across_rms_m : RMS across the road
    mu_before, mu_peak : the IMM manoeuvre-model probability (run mean) at the manoeuvre's start
    and at the peak; missed_share : share of the target's reports missing around the peak;
    sensors_in_turn : sensors in their turn then
    """

    target: str
    t_s: float
    peak_m: float
    median_m: float
    reference_mode: str
    peaks_m: dict
    excess_m: dict
    cause: str
    manoeuvre: tuple
    speed_before_mps: float
    speed_after_mps: float
    heading_change_deg: float
    along_mean_m: float
    across_rms_m: float
    mu_before: float
    mu_peak: float
    missed_share: float
    sensors_in_turn: tuple


def _peaks(curve: np.ndarray, t: np.ndarray) -> list[int]:
    """Indices of the spikes of a curve (module constants SPIKE_*), highest first per group."""
    ok = np.isfinite(curve)
    if ok.sum() < 5:
        return []
    med = float(np.median(curve[ok]))
    spread = 1.4826 * float(np.median(np.abs(curve[ok] - med)))
    thr = max(SPIKE_MIN_RATIO * med, med + SPIKE_MAD * spread)
    c = np.where(ok, curve, -np.inf)
    cand = [i for i in range(1, c.size - 1) if c[i] > thr and c[i] >= c[i - 1] and c[i] >= c[i + 1]]
    picked: list[int] = []
    for i in sorted(cand, key=lambda i: -c[i]):
        if all(abs(t[i] - t[p]) > SPIKE_MERGE_S for p in picked):
            picked.append(i)
    return sorted(picked)


def _truth_motion(res):
    """(speed (K, T), heading rad (K, T) unwrapped, unit tangent (K, T, 2)) from the truth."""
    v = np.gradient(res.truth_en_m, res.times_s, axis=0)
    speed = np.linalg.norm(v, axis=-1)
    tangent = v / np.maximum(speed, 1e-9)[..., None]
    return speed, np.unwrap(np.arctan2(v[..., 1], v[..., 0]), axis=0), tangent


def detect_spikes(res, reference: str | None = None) -> list[Spike]:
    """The spikes of the movers' RMS HTLE in the window, found in the reference mode's curves
    (default no_bias if on screen, else the first mode), with their cause from the truth."""
    names = res.mode_names
    ref = reference if reference in names else ("no_bias" if "no_bias" in names else names[0])
    li = names.index(ref)
    t = res.times_s
    start, end = res.window()
    win = (t >= start) & (t <= end)
    speed, heading, tangent = _truth_motion(res)
    dspeed = np.gradient(speed, t, axis=0)
    dheading = np.gradient(heading, t, axis=0)
    in_turn = res.sensor_positions()[1]
    out = []
    for j in res.world.mover_index:
        curve = np.where(win, res.htle_rms[:, li, j], np.nan)
        for k in _peaks(curve, t):
            out.append(_explain(res, j, k, ref, float(np.nanmedian(curve)), speed, dspeed, dheading, tangent,
                                in_turn))
    return sorted(out, key=lambda s: s.t_s)


def _explain(res, j, k, ref, median, speed, dspeed, dheading, tangent, in_turn) -> Spike:
    t = res.times_s
    back = np.flatnonzero((t >= t[k] - CAUSE_LOOKBACK_S) & (t <= t[k]))
    accel = back[np.abs(dspeed[back, j]) > SPEED_CHANGE_MPS2]
    bend = back[np.abs(dheading[back, j]) > BEND_RATE_RADPS]
    act = np.union1d(accel, bend)
    if act.size:
        k0, k1 = int(act[0]), int(act[-1])
        manoeuvre = (float(t[k0]), float(t[k1]))
        before, after = max(k0 - 2, 0), min(k1 + 2, t.size - 1)
    else:
        k0 = k1 = before = after = k
        manoeuvre = (math.nan, math.nan)
    li = res.mode_names.index(ref)
    start, end = res.window()
    medians = np.nanmedian(res.htle_rms[(t >= start) & (t <= end), :, j], axis=0)
    err = res.est.track_en[k, li, :, j] - res.truth_en_m[k, j]
    tan = tangent[k, j]
    along = err @ tan
    across = err @ np.array([-tan[1], tan[0]])
    mp = res.est.manoeuvre_prob[:, li, :, j]  # NaN where no track (a tracker may lose it for a while)
    seen = np.isfinite(mp).sum(axis=1)
    mu = np.where(seen > 0, np.nansum(mp, axis=1) / np.maximum(seen, 1), np.nan)
    near = back
    missed = 1.0 - float(res.meas.detected[near][:, :, j].mean())
    turning = tuple(res.sensor_names[s] for s in range(in_turn.shape[1]) if in_turn[near, s].any())
    if accel.size:
        cause = "speed change"
    elif bend.size:
        cause = "road bend"
    elif missed > 0.2:
        cause = "reports missing"
    elif turning:
        cause = "sensor in its turn"
    else:
        cause = "unexplained"
    return Spike(
        target=res.target_names[j], t_s=float(t[k]), peak_m=float(res.htle_rms[k, li, j]), median_m=median,
        reference_mode=ref, peaks_m={m: float(res.htle_rms[k, i, j]) for i, m in enumerate(res.mode_names)},
        excess_m={m: float(res.htle_rms[k, i, j] - medians[i]) for i, m in enumerate(res.mode_names)},
        cause=cause, manoeuvre=manoeuvre, speed_before_mps=float(speed[before, j]),
        speed_after_mps=float(speed[after, j]),
        heading_change_deg=float(np.degrees(_heading_change(dheading[:, j], t, before, after))),
        along_mean_m=float(np.nanmean(along)), across_rms_m=float(np.sqrt(np.nanmean(across**2))),
        mu_before=float(mu[k0]), mu_peak=float(mu[k]), missed_share=missed, sensors_in_turn=turning)


def _heading_change(rate: np.ndarray, t: np.ndarray, k0: int, k1: int) -> float:
    """Heading change (rad) between dwells k0 and k1 from its rate (trapezoid rule)."""
    if k1 <= k0:
        return 0.0
    r, tt = rate[k0:k1 + 1], t[k0:k1 + 1]
    return float(np.sum(0.5 * (r[1:] + r[:-1]) * np.diff(tt)))


# ----------------------------------------------------------------------------- the azimuth bias on a road track

@dataclass(frozen=True)
class AzimuthEffect:
    """How far an azimuth bias moves the movers' road-constrained tracks, from the geometry.

    A track's state is its arc length s on a known road; one sensor's report informs s by
    dr/ds = cos(eps) cos(alpha) in range and dtheta/ds = sin(alpha) / rho_h in azimuth (alpha
    the angle between the road and the horizontal line of sight, eps the depression, rho_h
    the horizontal range). Least squares over the sensors that report: I = sum (dr/ds)^2 /
    sr^2 + (dtheta/ds)^2 / st^2, and a sensor's azimuth offset b moves s by
    (dtheta/ds / st^2) b / I; both sensors' (independent) offsets together by the root sum
    of squares. ``m_per_mrad`` is its RMS over the movers and the window's dwells.
    """

    m_per_mrad: float
    azimuth_share: float
    alpha_median_deg: float
    alpha_range_deg: tuple
    range_m: float
    sigma_range_m: float
    sigma_azimuth_mrad: float


def azimuth_effect(res, inflated: bool = False, stride: int = 5) -> AzimuthEffect | None:
    """``AzimuthEffect`` of a result's movers over its window (every stride-th dwell), with the
    white R (or bias_comp's inflated R, ``inflated``); None without movers."""
    w, scn = res.world, res.scenario
    if not w.mover_index.size:
        return None
    t = res.times_s
    start, end = res.window()
    ks = np.flatnonzero((t >= start) & (t <= end))[::stride]
    if not ks.size:
        return None
    pos, turn = res.sensor_positions()
    _, _, tangent = _truth_motion(res)
    sr2, st2 = scn.noise.range_sigma_m**2, scn.noise.azimuth_sigma_rad**2
    if inflated:
        b = scn.bias
        sr2 += b.range_sigma_m**2 + b.platform_sigma_m**2
        st2 += b.azimuth_sigma_rad**2 + (b.platform_sigma_m / np.mean([s.standoff_m for s in scn.sensors]))**2
    shifts, shares, alphas, ranges = [], [], [], []
    for k in ks:
        for j in w.mover_index:
            d = res.truth_en_m[k, j] - pos[k, :, :2]                 # (S, 2) sensor -> target
            rho_h = np.linalg.norm(d, axis=-1)
            h = d / rho_h[:, None]
            tan = tangent[k, j]
            cos_eps = np.cos(np.arctan2(pos[k, :, 2], rho_h))
            drds = cos_eps * (h @ tan)
            dtds = (h[:, 0] * tan[1] - h[:, 1] * tan[0]) / rho_h
            on = ~turn[k]
            if not on.any():
                continue
            info_r, info_t = drds[on] ** 2 / sr2, dtds[on] ** 2 / st2
            total = info_r.sum() + info_t.sum()
            shifts.append(np.sqrt(np.sum((dtds[on] / st2) ** 2)) / total * 1e-3)
            shares.append(info_t.sum() / total)
            alphas += list(np.degrees(np.arccos(np.clip(np.abs(h[on] @ tan), 0, 1))))
            ranges += list(rho_h[on])
    if not shifts:
        return None
    return AzimuthEffect(float(np.sqrt(np.mean(np.square(shifts)))), float(np.median(shares)),
                         float(np.median(alphas)), (float(np.min(alphas)), float(np.max(alphas))),
                         float(np.median(ranges)), math.sqrt(sr2), 1e3 * math.sqrt(st2))


def paper_settings(scn) -> bool:
    """Whether a scenario has the paper's settings: all its values are those of the paper
    scenario file (``core.api.DEFAULT_SCENARIO``) as it is now."""
    return api.scenario_values(scn) == api.scenario_values(api.load_scenario(api.DEFAULT_SCENARIO))

# ----------------------------------------------------------------------------- sections from the result

def _vec(x: np.ndarray, decimals: int = 2) -> str:
    return "(" + ", ".join(fixed(v, decimals) for v in x) + ")"


def _matrix(rows: np.ndarray, decimals: int = 3) -> list[str]:
    return ["[" + " ".join(fixed(v, decimals).rjust(decimals + 4) for v in row) + " ]" for row in rows]


def _sigmas(P: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(np.diag(P), 0.0, None))


def _split(name, row: str, total, bias, fiducial, noise, scale: float) -> str:
    """One diagonal entry of a fiducial's S block as the root sum of its three shares (display units)."""
    unit = "m" if scale == 1.0 else "mrad"
    parts = " + ".join(f"{label} {format_number(scale * math.sqrt(max(x, 0.0)))}²"
                       for label, x in (("bias", bias), ("fiducial", fiducial), ("noise", noise)))
    return f"{_name(name)}, {row}: √S = {format_number(scale * math.sqrt(total))} {unit} = √({parts})"


def _section_cycle(res, mode_name: str, time_s: float | None) -> str:
    """Section 1: one dwell of the bias EKF with the result's numbers (of the joint filter for a
    coupled mode, ``_section_joint``)."""
    joint_note = ""
    if mode_name in res.mode_names and res.est.modes[res.mode_names.index(mode_name)].coupled:
        try:
            return _section_joint(api.joint_dwell(res, mode_name, time_s=time_s))
        except ValueError as exc:
            joint_note = _p(f"The joint filter of <code>{_name(mode_name)}</code> is not replayed here: "
                            f"{html_text(exc, 300)}.")
    modes = cycle_modes(res)
    if not modes:
        return joint_note + _p("No mode on screen runs the paper's decoupled bias EKF with the oracle "
                               "association (choose a fiducial source): nothing to fill in.")
    shown = mode_name if mode_name in modes else modes[0]
    k = cycle_dwell(res, shown, time_s)
    if k is None:
        return _p(f"Mode <code>{_name(shown)}</code> used no fiducial at any dwell: the filter only "
                  "predicted (P grows back to the prior).")
    c = bias_cycle(res, shown, k)
    D, Dz = BIAS_DISPLAY_SCALE, Z_DISPLAY_SCALE
    f0 = c.fiducials[0]
    Hb0 = Dz[:, None] * f0.H_b / D[None, :]
    Hf0 = Dz[:, None] * f0.H_f
    S0 = c.S[:2, :2]
    bias_share = f0.H_b @ c.P_prior @ f0.H_b.T
    fid_share = f0.H_f @ f0.P_f @ f0.H_f.T
    K0 = D[:, None] * c.K[:, :2] / Dz[None, :]
    y_list = ", ".join(f"{_name(f.name)} ({fixed(f.y[0], 1)} m, {fixed(1e3 * f.y[1], 2)} mrad)" for f in c.fiducials)
    xs = [f"{BIAS_SYMBOLS[i]}: {fixed(D[i] * c.x_prior[i])} → {fixed(D[i] * c.x_post[i])} (truth "
          f"{fixed(D[i] * c.x_true[i])}) {BIAS_UNITS[i]}" for i in range(5)]
    ps = [f"σ({BIAS_SYMBOLS[i]}): {format_number(D[i] * _sigmas(c.P_prior)[i])} → "
          f"{format_number(D[i] * _sigmas(c.P_post)[i])} {BIAS_UNITS[i]}" for i in range(5)]
    note = "" if shown == mode_name else (f" (<code>{_name(mode_name)}</code> runs no decoupled bias EKF; "
                                          f"shown: <code>{_name(shown)}</code>)")
    F = len(c.fiducials)
    return "".join([
        joint_note,
        _p(f"Mode <code>{_name(shown)}</code>{note}, {_name(c.sensor)}, dwell at t = {_s(c.t_s)}, run 1. "
           f"State x<sub>b</sub> = (x<sub>b</sub>, y<sub>b</sub>, z<sub>b</sub>, r<sub>b</sub>, θ<sub>b</sub>) "
           "in m and mrad."),
        _p(f"<b>Predict</b> over Δt = {_s(c.dt_s)} since this sensor's last dwell (exact OU step):"),
        _eq("x⁻ = Φ x,  P⁻ = Φ P Φᵀ + Q,  Φ = diag(e<sup>−Δt/τ</sup>),  Q = diag(σ²(1 − e<sup>−2Δt/τ</sup>))",
            f"Φ = diag{_vec(c.Phi, 4)}",
            f"x⁻ = {_vec(D * c.x_prior)}",
            f"σ⁻ = √diag P⁻ = {_vec(D * _sigmas(c.P_prior))}"),
        _p(f"<b>Compound innovation</b>: the (r, θ) reports of the F = {F} fiducials stacked, each "
           "against the report predicted at the fiducial's estimated position X̂<sub>f</sub> "
           "and the predicted bias:"),
        _eq("y = (z<sub>1</sub> − h(X̂<sub>1</sub>, x⁻), …, z<sub>F</sub> − h(X̂<sub>F</sub>, x⁻))",
            f"y: {y_list}"),
        _p("<b>H<sub>b</sub></b> = ∂z/∂x<sub>b</sub> (2F × 5): per fiducial a range row and an azimuth "
           "row against the platform offset (x<sub>b</sub>, y<sub>b</sub>, z<sub>b</sub>), the range "
           "bias and the azimuth bias. Moving the platform by p shortens the range by u·p (u the unit "
           "line of sight) and turns the azimuth by the cross-range share of p over ρ<sub>h</sub>; "
           "r<sub>b</sub> and θ<sub>b</sub> add one to one. "
           f"<b>H<sub>f</sub></b> = ∂z/∂(e, n) (2 × 2): how the report moves with the fiducial's ground "
           f"position, weighting its location error P<sub>f</sub>. For {_name(f0.name)} ({f0.kind}):"),
        _eq("H_b rows r, θ (θ in mrad; columns x_b y_b z_b r_b θ_b):", *_matrix(Hb0, 4),
            "H_f rows r, θ (per m east, north):", *_matrix(Hf0, 4),
            f"P_f = σ² diag {_vec(np.diag(f0.P_f), 3)} m²"),
        _p("<b>Innovation covariance</b> (2F × 2F):"),
        _eq("S = H<sub>b</sub> P⁻ H<sub>b</sub>ᵀ + blockdiag<sub>f</sub>(H<sub>f</sub> P<sub>f</sub> "
            "H<sub>f</sub>ᵀ + R)",
            f"R = diag(({_m(math.sqrt(c.R2[0, 0]))})², ({_mrad(1e3 * math.sqrt(c.R2[1, 1]))})²)",
            _split(f0.name, "range", S0[0, 0], bias_share[0, 0], fid_share[0, 0], c.R2[0, 0], 1.0),
            _split(f0.name, "azimuth", S0[1, 1], bias_share[1, 1], fid_share[1, 1], c.R2[1, 1], 1e3)),
        _p("<b>Gain</b> (5 × 2F) and <b>state update</b>:"),
        _eq("K = P⁻ H<sub>b</sub>ᵀ S⁻¹,  x⁺ = x⁻ + K y",
            f"K, columns of {_name(f0.name)} (r per m, θ per mrad):", *_matrix(K0, 4), *xs),
        _p("<b>Covariance update</b>, Joseph form (symmetric and positive for any gain):"),
        _eq("P⁺ = (I − K H<sub>b</sub>) P⁻ (I − K H<sub>b</sub>)ᵀ + K B Kᵀ,  B = blockdiag(H<sub>f</sub> "
            "P<sub>f</sub> H<sub>f</sub>ᵀ + R)", *ps,
            f"NIS = yᵀ S⁻¹ y = {format_number(c.nis)} ({2 * F} degrees of freedom)"),
        _p("The project computes the same update in information form (kernels.bias_step): P⁺ = "
           "(P⁻⁻¹ + Σ<sub>f</sub> H<sub>b,f</sub>ᵀ B<sub>f</sub>⁻¹ H<sub>b,f</sub>)⁻¹, x⁺ = x⁻ + P⁺ "
           "Σ<sub>f</sub> H<sub>b,f</sub>ᵀ B<sub>f</sub>⁻¹ y<sub>f</sub>, one 5 × 5 inverse instead of "
           f"a 2F × 2F one. Recomputed here from the result, P⁺ matches the filter's to "
           f"{c.posterior_mismatch:.0e} of its largest entry (NIS {format_number(c.nis_filter)})."),
    ])


JOINT_RATIO_SHOWN = 1e-3
"""A bias sigma the zeroed update shrinks by more than this share (0.1 %) is named tighter."""
_JOINT_UNITS = {"bias": ("x_b, y_b, z_b, r_b (m), θ_b (mrad)", BIAS_DISPLAY_SCALE),
                "static": ("e, n (m)", np.ones(2)), "mover": ("s (m), ṡ (m/s)", np.ones(2))}
_JOINT_KINDS = {"bias": "biases", "static": "static mover", "mover": "mover"}
_JOINT_COLUMNS = {"static": "e n", "mover": "s ṡ"}
_CELL = "padding:1px 6px;text-align:right;white-space:nowrap"
_FIRST = "padding:1px 6px;text-align:left;white-space:nowrap"
_HEAD = "padding:1px 6px;text-align:left;border-bottom:1px solid #999"


def _table(head: list[str], rows: list[list[str]]) -> str:
    """A small HTML table (cells already HTML); the first column left-aligned."""
    top = "".join(f'<th style="{_HEAD}">{c}</th>' for c in head)
    body = "".join("<tr>" + "".join(f'<td style="{_FIRST if i == 0 else _CELL}">{c}</td>' for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f'<table style="border-collapse:collapse;font-size:12px;margin:4px 0 4px 8px"><tr>{top}</tr>{body}</table>'


def _block_sigmas(kind: str, sig: np.ndarray) -> str:
    if not np.isfinite(sig).all():
        return "not in the state"
    scale = _JOINT_UNITS[kind][1]
    return ", ".join(format_number(v) for v in scale * sig)


def _section_joint(jd) -> str:
    """Section 1 for a coupled mode: one dwell of the joint (coupled) filter with the result's
    numbers (``core.api.joint_dwell``: the lane replayed up to the dwell)."""
    r = jd.run
    D = BIAS_DISPLAY_SCALE
    own = jd.bias_block
    n = len(jd.labels)
    n_used = sum(b.size for b in jd.blocks)
    prev, pred, post = jd.sigmas("prev"), jd.sigmas("pred"), jd.sigmas("filter")
    used = {b.target for b in jd.fiducials}
    rows = []
    for b, s0, s1, s2 in zip(jd.blocks, prev, pred, post, strict=True):
        mark = "✓" if b.target in used else ("this dwell's sensor" if b == own else "")
        rows.append([f"{_JOINT_KINDS[b.kind]} <b>{_name(b.name)}</b>", _JOINT_UNITS[b.kind][0], str(b.size),
                     _block_sigmas(b.kind, s0), _block_sigmas(b.kind, s1), _block_sigmas(b.kind, s2), mark])
    blocks_table = _table(["block", "states", "size", "σ before (previous dwell)", "σ predicted",
                           "σ after this dwell", "report used"], rows)
    fid = next((b for b in jd.fiducials if b.kind == "static"), jd.fiducials[0] if jd.fiducials else None)
    corr = []
    if fid is not None:
        cols = _JOINT_COLUMNS[fid.kind]
        C0, C1 = jd.cross_correlation("pred", own, fid), jd.cross_correlation("filter", own, fid)
        corr = [_p(f"<b>Cross-covariance</b>: the correlation between {_name(own.name)}'s biases (rows x_b, y_b, "
                   f"z_b, r_b, θ_b) and {_JOINT_KINDS[fid.kind]} {_name(fid.name)}'s ({cols}) (columns), "
                   "predicted and after this dwell's update:"),
                _eq(f"ρ predicted (columns {cols}):", *_matrix(C0, 3),
                    f"ρ after the update (columns {cols}):", *_matrix(C1, 3))]
    peaks0, peaks1 = jd.bias_correlation_peaks("pred"), jd.bias_correlation_peaks("filter")
    peak_items = [f"{_JOINT_KINDS[b.kind]} {_name(b.name)}: {format_number(a)} → {format_number(c)}"
                  for b, a, c in zip(jd.blocks, peaks0, peaks1, strict=True) if b != own and np.isfinite(c)]
    upd = {u.label: u for u in jd.updates}
    lo, hi = jd.nees_band
    names = {"predicted": "predicted", "filter": "the filter's (sequential, IMM, r θ ṙ)",
             "joint": "one joint update (r θ ṙ)", "joint (r, θ)": "one joint update (r θ)",
             "decoupled": "cross-covariances zeroed (r θ)"}
    var_rows = [[names[u.label], *(format_number(v) for v in D * u.bias_sigma[r]), format_number(u.bias_nees[r]),
                 format_number(u.mean_bias_nees)] for u in (jd.prediction, *jd.updates)]
    var_table = _table(["update of " + _name(own.name), *(f"σ {BIAS_SYMBOLS[i]} ({BIAS_UNITS[i]})" for i in range(5)),
                        "NEES run 1", f"NEES mean of {jd.runs} runs"], var_rows)
    ratio = jd.sigma_ratio()[r]
    tighter = [BIAS_SYMBOLS[i] for i in range(5) if ratio[i] < 1.0 - JOINT_RATIO_SHOWN]
    m_joint, m_dec = upd["joint (r, θ)"].mean_bias_nees, upd["decoupled"].mean_bias_nees
    in_band = {lab: lo <= v <= hi for lab, v in (("joint", m_joint), ("decoupled", m_dec))}
    verdict = (f"Without the cross-covariances the update claims a tighter {', '.join(tighter)} than the joint one "
               "from the same reports: it counts the fiducials' position errors as independent of the bias, "
               "though they were learnt from the same biased reports." if tighter else
               f"Here zeroing the cross-covariances changes no bias σ by more than "
               f"{format_number(100 * JOINT_RATIO_SHOWN)} %.")
    nees_text = (f"Mean bias NEES over the {jd.runs} runs at this dwell: joint {format_number(m_joint)}, "
                 f"cross-covariances zeroed {format_number(m_dec)}; 95 % band for 5 degrees of freedom "
                 f"[{format_number(lo)}, {format_number(hi)}] (joint {'inside' if in_band['joint'] else 'outside'}, "
                 f"zeroed {'inside' if in_band['decoupled'] else 'outside'}). This is one dwell, from the joint "
                 "filter's own prediction: the decoupled filter drops these terms at every dwell, and its "
                 "predictions drift apart from these; its bias NEES curve beside this mode's shows the sum.")
    origin = ("A block starts from its target's first report, inverted onto the ground with the bias estimate, so "
              "it is correlated with the biases from its start (C = −G H<sub>b</sub> P<sub>b·</sub>), and every "
              "report since adds to it."
              + (" The surveyed static movers are the exception: in the state from the start with their survey "
                 "prior, independent of the biases, correlated with them only through the reports since."
                 if "surveyed" in api.parse_modes([jd.mode])[0].fiducials else ""))
    restart = (_p(f"{jd.restarts} mover block(s) restarted at this dwell (report outside the lost-track gate); "
                  "the one-step updates still take that report.") if jd.restarts else "")
    return "".join([
        _p(f"Mode <code>{_name(jd.mode)}</code>: the <b>joint (coupled) filter</b>, {_name(jd.sensor_name)}, dwell "
           f"at t = {_s(jd.t_s)}, run 1 (replayed from the result with the estimator's NumPy reference at this "
           f"dwell; its biases match the stored ones to {jd.replay_mismatch:.0e} of the largest)."),
        _p(f"One Gaussian state per run holds every sensor's biases, the static movers of the mode and every "
           f"mover on its road: {n_used} states"
           + (f" (of the estimator's {n} slots)" if n_used != n else "")
           + ", with every cross-covariance kept. Its blocks (σ in the units given):"),
        blocks_table,
        _p(f"<b>Predict</b> over Δt = {_s(jd.dt_s)} since the previous dwell of any sensor: every sensor's "
           "biases the exact OU step, static movers fixed, each mover s ← s + Δt ṡ with its IMM interaction "
           "and process noise. The joint step carries the cross-covariances: F P Fᵀ + Q on the whole state."),
        _p("<b>Update</b>: each report of a target in the state (✓, r θ ṙ) updates all of it, target by target: "
           "K = P Hᵀ S⁻¹ has a row for every state, so a static mover's report also moves the biases, the "
           "other sensor's biases and the other tracks, through the cross-covariances."),
        *corr,
        _p(origin + " Largest |ρ| between " + _name(own.name) + "'s biases and each block, predicted → after:"),
        _ul(*peak_items) if peak_items else _p("No other block in the state yet."),
        _p("<b>What the decoupled filter drops</b>: it carries each block alone (a bias EKF per sensor, a "
           "filter per track): P with every cross-covariance zeroed. Redone from this dwell's predicted "
           "joint state, with the same reports (✓), once with the cross-covariances and once without (that "
           "one is exactly the decoupled compound update with the ✓ targets as fiducials):"),
        var_table,
        _p(f"σ zeroed / σ joint, same (r, θ) reports: {_vec(ratio, 4)}. {verdict}"),
        _p(nees_text),
        restart,
    ])


def _fig4_cell(res, mode: str, target: str, sm) -> str:
    row = sm[(sm["mode"] == mode) & (sm["target"] == target)]
    if row.empty or not np.isfinite(row.rms_htle_m.iloc[0]):
        return "–"
    r = row.iloc[0]
    interval = (f" [{format_number(r.rms_htle_lo_m)}, {format_number(r.rms_htle_hi_m)}]"
                if np.isfinite(r.rms_htle_lo_m) else "")
    return f"{format_number(r.rms_htle_m)} m{interval}"


def ranking_lines(res, target: str) -> list[str]:
    """The paper's orderings (``PAPER_ORDER`` neighbours, and tracks against bias comp) among
    the modes on screen, each as the result's ``rank_modes`` verdict says: resolved or not."""
    shown = [m for m in PAPER_ORDER if m in res.mode_names]
    pairs = list(pairwise(shown))
    if "tracks" in res.mode_names and "bias_comp" in res.mode_names:
        pairs.append(("tracks", "bias_comp"))
    lines = []
    for a, b in pairs:
        r = res.rank_modes(a, b, target)
        diff = f"{fixed(r.difference_m)} m"
        if not np.isfinite(r.lo_m):
            lines.append(f"{_name(a)} vs {_name(b)}: no interval with {res.runs} run (order not resolved)")
        elif r.resolved:
            rel = "&lt;" if r.hi_m < 0 else "&gt;"
            lines.append(f"{_name(a)} {rel} {_name(b)}: resolved (difference {diff}, 95 % [{fixed(r.lo_m)}, "
                         f"{fixed(r.hi_m)}] m)")
        else:
            lines.append(f"{_name(a)} vs {_name(b)}: <b>order not resolved</b> at {res.runs} runs (difference "
                         f"{diff}, 95 % [{fixed(r.lo_m)}, {fixed(r.hi_m)}] m includes 0)")
    return lines


def _section_look(res, mode_name: str) -> str:
    """Section 2: the table's numbers beside the paper's Figure 4, and the resolved orderings."""
    paper = PAPER_FIG4_RMS_HTLE_M
    paper_text = ", ".join(f"{m.replace('_', ' ')} ≈ {_m(v)}" for m, v in paper.items())
    if res is None:
        return _p(f"The paper's Figure 4 (target 3, RMS HTLE over 400-1400 s): {paper_text}; tracks "
                  "only: no significant gain over bias comp with three movers.")
    sm = res.summary()
    target = api.figure4_target(res)
    same = paper_settings(res.scenario)
    rows = [f"<b>{_name(m)}</b>: {_fig4_cell(res, m, target, sm)}"
            + (f"; paper ≈ {_m(paper[m])}" if same and m in paper else "") for m in res.mode_names]
    where = ("These are the paper's settings, so its figures stand beside ours." if same else
             "The settings (or the scenario) differ from the paper's: its figures do not apply; "
             f"for reference, at its settings: {paper_text}.")
    diffs = []
    if same:
        for m in res.mode_names:
            row = sm[(sm["mode"] == m) & (sm["target"] == target)]
            if m in paper and not row.empty and np.isfinite(row.rms_htle_lo_m.iloc[0]):
                lo, hi = row.rms_htle_lo_m.iloc[0], row.rms_htle_hi_m.iloc[0]
                if not lo <= paper[m] <= hi:
                    diffs.append(f"{_name(m)} ({'above' if lo > paper[m] else 'below'} the paper's "
                                 f"{_m(paper[m])})")
    lines = ranking_lines(res, target)
    return "".join([
        _p(f"RMS HTLE of {_name(target)} over {_s(res.window()[0])}-{_s(res.window()[1])}, {res.runs} runs, "
           "with the 95 % interval over the runs:"),
        _ul(*rows),
        _p(where + (" Outside the paper's figure: " + ", ".join(diffs) + "." if diffs else "")),
        _p("The paper's orderings, as these runs show them:") if lines else "",
        _ul(*lines) if lines else "",
        _p("An order that is not resolved is noise at this run count: more runs narrow the intervals."),
    ])


def _section_observability(res) -> str:
    """Section 3: the observability report of the non-surveyed filter, against surveyed."""
    if res is None or "non_surveyed" not in res.mode_names:
        return _p("Show the non-surveyed curve to see its numbers. The static movers' tracks are located "
                  "from the same biased reports, so a bias that moves every report moves those tracks "
                  "with them: the filter can only learn the bias relative to them.")
    of = res.observability_frame()
    ns = of[of["mode"] == "non_surveyed"]
    sv = of[of["mode"] == "surveyed"]
    sm = res.summary()
    share = {m: sm[(sm["mode"] == m) & (sm["target"] == res.reported_targets[1])].bias_nees_in_band
             for m in ("non_surveyed", "surveyed")}
    share = {m: float(c.iloc[0]) for m, c in share.items() if not c.empty and np.isfinite(c.iloc[0])}
    nees = (f" Its bias NEES is in the 95 % band at {100 * share['non_surveyed']:.0f} % of the dwells"
            + (f" (surveyed: {100 * share['surveyed']:.0f} %)." if "surveyed" in share else ".")
            if "non_surveyed" in share else "")
    items = []
    for sensor, block in ns.groupby("sensor", sort=False):
        learned = block[block.sigma_ratio < 0.5]
        for _, r in learned.iterrows():
            ref = sv[(sv.sensor == sensor) & (sv.direction == r.direction)]
            ref_text = (f"; surveyed: error ratio {format_number(ref.error_ratio.iloc[0])}" if not ref.empty else "")
            verdict = ("not learned: the filter is overconfident here" if r.error_ratio > 2 * r.sigma_ratio
                       else "learned")
            items.append(f"{_name(sensor)}, {html.escape(r.description.split(';')[0])}: the filter claims σ ratio "
                         f"{format_number(r.sigma_ratio)}, the actual error ratio is "
                         f"{format_number(r.error_ratio)} — {verdict}{ref_text}")
    return "".join([
        _p("Each row is an eigen-direction of the filter's bias covariance, whitened by the prior: the σ "
           "ratio is what the filter believes it learned (posterior over prior σ; 1 nothing), the "
           "error ratio what it learned (RMS of the actual error along it over the runs)."),
        _ul(*items) if items else _p("No direction of the non-surveyed filter shrank below half its prior."),
        _p("The static tracks start from, and are updated with, the same biased reports; so a range bias "
           "or platform offset shifts each track by about what it shifts the reports, and the innovations "
           "do not see it. What the fiducials fix is the bias <i>relative to the static tracks</i>; the "
           "filter's covariance shrinks as with surveyed points all the same." + nees),
    ])


def _section_spikes(res) -> str:
    """Section 4: the spikes of the movers' HTLE found in the result, and their causes."""
    spikes = detect_spikes(res)
    if not spikes:
        return _p(f"No spike: no mover's RMS HTLE rises above {format_number(SPIKE_MIN_RATIO)}× its window "
                  "median in a way that stands out of its noise.")
    items = []
    for sp in spikes:
        others = ", ".join(f"{_name(m)} {format_number(v)}" for m, v in sp.peaks_m.items() if m != sp.reference_mode)
        head = (f"<b>{_name(sp.target)} at {_s(sp.t_s)}</b>: {_m(sp.peak_m)} in {_name(sp.reference_mode)} "
                f"(its median {_m(sp.median_m)})" + (f"; {others} m" if others else ""))
        if sp.cause in ("speed change", "road bend"):
            what = (f"changes speed {format_number(sp.speed_before_mps)} → {format_number(sp.speed_after_mps)} m/s"
                    if sp.cause == "speed change" else "drives a road bend")
            lag = "lags behind" if sp.along_mean_m < 0 else "runs ahead"
            body = (f"cause: <b>{sp.cause}</b>. {_name(sp.target)} {what} between {_s(sp.manoeuvre[0])} and "
                    f"{_s(sp.manoeuvre[1])}, with a {format_number(abs(sp.heading_change_deg))}° road bend. The error "
                    f"is along the road: mean {fixed(sp.along_mean_m, 1)} m (the track {lag}), "
                    f"{format_number(round(sp.across_rms_m, 2))} m across it, so the road-constrained track "
                    f"follows the bend itself. The IMM's manoeuvre-model probability is "
                    f"{format_number(round(sp.mu_before, 3))} when it starts and {format_number(round(sp.mu_peak, 3))} "
                    "at the peak: " + ("the quiet nearly-constant-speed model needs several reports before the "
                                       "manoeuvre model takes over." if sp.mu_peak >= 0.5 else
                                       "the manoeuvre model has not taken over yet; the quiet nearly-constant-"
                                       "speed model follows the new speed only slowly."))
        else:
            body = f"cause: <b>{sp.cause}</b>."
        extra = []
        if sp.missed_share > 0:
            extra.append(f"{100 * sp.missed_share:.0f} % of its reports missing")
        if sp.sensors_in_turn:
            extra.append("in its turn: " + ", ".join(_name(s) for s in sp.sensors_in_turn))
        body += " " + ("; ".join(extra) + "." if extra else "No report was missing and no sensor in its turn.")
        items.append(head + ". " + body)
    lag = [sp for sp in spikes if sp.cause == "speed change"]
    closing = ""
    if lag and all(min(sp.excess_m.values()) >= 0.5 * sp.excess_m[sp.reference_mode] for sp in lag):
        closing = _p("Each speed-change spike is in every mode on screen (at least "
                     f"{format_number(min(min(sp.excess_m.values()) for sp in lag))} m above that mode's "
                     "median), "
                     "no_bias included: it is the target filter's lag behind a speed change; a bias moves a "
                     "track, it does not change how fast the track follows the target's speed.")
    return "".join([_ul(*items), closing])


def _quadrature_text(res, shift_m: float) -> str:
    """What a shift of shift_m (RMS) adds to the first biased mode's RMS HTLE, in quadrature."""
    agg = res.reported_targets[1]
    sm = res.summary()
    for mode in ("ignore", "bias_comp", *res.mode_names):
        row = sm[(sm["mode"] == mode) & (sm["target"] == agg)]
        if mode in res.mode_names and not row.empty and np.isfinite(row.rms_htle_m.iloc[0]):
            h = float(row.rms_htle_m.iloc[0])
            return (f"Added in quadrature to {_name(mode)}'s {_m(h)} (all movers), {_m(shift_m)} is "
                    f"+{format_number(math.hypot(h, shift_m) - h)} m of RMS HTLE (3σ: "
                    f"+{format_number(math.hypot(h, 3 * shift_m) - h)} m): the slider moves the bias, not the "
                    "tracks.")
    return ""


def _section_sliders(res, v: Mapping[str, float]) -> str:
    """Section 5: why the azimuth-bias slider moves the HTLE so little, from the geometry."""
    D = v["standoff_km"]
    white = azimuth_effect(res) if res is not None else None
    if white is None:
        return _p(f"At D = {_km(D)} an azimuth bias of {_mrad(v['azimuth_sigma_mrad'])} is "
                  f"{_m(ground_displacement_m(v['azimuth_sigma_mrad'], D))} across the line of sight; a "
                  "result with movers says how much of it reaches their tracks.")
    infl = azimuth_effect(res, inflated=True)
    sig = v["azimuth_sigma_mrad"]
    lo, hi = white.alpha_range_deg
    return "".join([
        _p(f"<b>Azimuth bias.</b> At ρ ≈ {_km(white.range_m / 1000)} one σ = {_mrad(sig)} is "
           f"{_m(ground_displacement_m(sig, white.range_m / 1000))} across the line of sight (mrad × km = m). But "
           f"a mover's track is its arc length s on a known road, and its roads run at α = "
           f"{format_number(white.alpha_median_deg)}° (median; {format_number(lo)}-{format_number(hi)}°) to the "
           f"lines of sight. A report informs s by cos α in range (σ {_m(white.sigma_range_m)}) and by sin α / ρ "
           f"in azimuth (σ {_mrad(white.sigma_azimuth_mrad)} = "
           f"{_m(white.sigma_azimuth_mrad * white.range_m / 1000)} across): the azimuth carries "
           f"{100 * white.azimuth_share:.2g} % of the information on s (median)."),
        _eq(f"shift of s ≈ {format_number(white.m_per_mrad, significant=2)} m per mrad of azimuth bias (RMS over the"
            f" movers and the window)",
            f"σ = {_mrad(sig)}: ≈ {_m(white.m_per_mrad * sig)};  3σ: ≈ {_m(3 * white.m_per_mrad * sig)}",
            f"bias comp (R inflated, σ_θ′ {_mrad(infl.sigma_azimuth_mrad)}): "
            f"≈ {format_number(infl.m_per_mrad, significant=2)} m per mrad"),
        _p(_quadrature_text(res, white.m_per_mrad * sig) + " The estimating modes do learn θ<sub>b</sub> (section 3), "
           "which matters for where a report is put across the line of sight, not for a road track. "
           "The range bias and the platform offset along the line of sight are what move the HTLE."),
    ])

def _section_mode(mode: str, sources: tuple[str, ...], v: Mapping[str, float], parsed) -> str:
    """Section 6: the mode's treatment of the biases (settings only)."""
    if parsed.coupled or parsed.consider:
        what = ("the coupled estimator: biases, static movers and movers in one joint state, each report "
                "a Joseph-form EKF update of all of it" if parsed.coupled else
                "the consider (Schmidt-Kalman) filter: the biases are carried with their covariance and "
                "the tracks' cross-covariances with them, never updated")
        return _p(f"<code>{_name(mode)}</code> runs {what} (NOTATION.md, Consider filter / Coupled estimator).")
    key = mode if mode in TEACHING_MODES else "+".join(sources)
    return _section_update(key, sources, v)


@dataclass(frozen=True)
class Section:
    """One collapsible section of the panel: its title, HTML fragment and whether it opens expanded."""

    title: str
    html: str
    expanded: bool = False


def mode_summary(mode: str) -> str:
    """One line: the mode's name and what it does (HTML)."""
    parsed = parse_teaching_mode(mode)
    sources = tuple(s for s in FIDUCIAL_SOURCES if s in parsed.fiducials)
    if mode in _MODE_SUMMARY:
        summary = _MODE_SUMMARY[mode]
    elif parsed.coupled:
        summary = "the coupled estimator on the " + ", ".join(s.replace("_", "-") for s in sources) + " fiducials."
    elif parsed.consider:
        summary = "no estimation; the biases are consider states of a Schmidt-Kalman filter."
    else:
        summary = ("bias EKF on the union of the " + ", ".join(s.replace("_", "-") for s in sources)
                   + " fiducials.")
    return _p(f"<b>Mode <code>{_name(mode)}</code></b>: {summary}")


def teaching_sections(mode: str, values: Mapping[str, object], results=None,
                      time_s: float | None = None) -> list[Section]:
    """The panel's sections (``SECTION_TITLES``) for `mode` at the settings `values`, and with
    `results` (a ``core.api.Results``, the one on screen) the sections computed from it.

    mode : a mode name (``core.api.parse_modes``). values : the VALUE_KEYS in display units (m,
    s, mrad, m/s, km; static_movers_used a whole number). time_s : where the EKF cycle is shown
    (the dwell nearest it; default the middle of the window). Raises ValueError naming an
    unknown mode or a missing / non-finite / out-of-range key.
    """
    parsed = parse_teaching_mode(mode)
    sources = tuple(s for s in FIDUCIAL_SOURCES if s in parsed.fiducials)
    v = _checked_values(values)
    bodies = {
        1: _section_look(results, mode),
        4: _section_sliders(results, v),
        5: _section_mode(mode, sources, v, parsed),
        6: _section_measurement(mode if mode in TEACHING_MODES else "surveyed", sources, v),
        7: _section_dynamics(mode if mode in TEACHING_MODES else "surveyed", sources, v),
    }
    if results is not None:
        bodies[0] = _section_cycle(results, mode, time_s)
        bodies[2] = _section_observability(results)
        bodies[3] = _section_spikes(results)
    return [Section(SECTION_TITLES[i], f'<div style="{_PANEL_STYLE}">{bodies[i]}</div>', i in (0, 1))
            for i in sorted(bodies)]


def teaching_html(mode: str, values: Mapping[str, object], results=None, time_s: float | None = None) -> str:
    """All of ``teaching_sections`` as one HTML fragment (a heading per section), for a report."""
    parts = [f'<div style="{_PANEL_STYLE}">', mode_summary(mode)]
    for sec in teaching_sections(mode, values, results, time_s):
        parts.append(f'<h4 style="margin:10px 0 4px 0">{html.escape(sec.title)}</h4>{sec.html}')
    parts.append("</div>")
    return "".join(parts)
