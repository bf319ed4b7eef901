"""The dashboard's "Teaching" panel: the current mode explained in plain words and equations.

``teaching_html(mode, values)`` returns an HTML fragment (no <html>/<body>) for viser's
``server.gui.add_html``. It has four sections, each adapted to the mode and computed from the
current settings (display units):

1. Measurement model with biases   paper Eq. 6-7; what the biases mean on the ground
2. Bias dynamics (Ornstein-Uhlenbeck)   Eq. 8-10; F = e^(-dt/tau) and the per-revisit step
3. Bias update                     Sec. 4 compound measurement (or what the mode does instead)
4. What to look for in the plot    the paper's Figure 4 numbers for this mode

No KaTeX/MathJax in the GUI: equations are Unicode text in monospace blocks. The panel is
~300 px wide, so blocks are short and wrap at spaces. Standard library only (the module
does not import core/; its mode names follow core.estimation.modes.parse_mode, unions in canonical
order only).
"""
from __future__ import annotations

import html
import math
from collections.abc import Mapping
from itertools import combinations

FIDUCIAL_SOURCES = ("surveyed", "non_surveyed", "tracks")
REFERENCE_MODES = ("no_bias", "ignore", "bias_comp")
UNION_MODES = tuple("+".join(c) for n in (2, 3) for c in combinations(FIDUCIAL_SOURCES, n))
TEACHING_MODES = REFERENCE_MODES + FIDUCIAL_SOURCES + UNION_MODES

VALUE_KEYS = (
    "range_sigma_m", "range_tau_s", "azimuth_sigma_mrad", "azimuth_tau_s",
    "platform_sigma_m", "platform_tau_s",
    "noise_range_sigma_m", "noise_azimuth_sigma_mrad", "noise_range_rate_sigma_mps",
    "survey_sigma_m", "static_movers_used", "revisit_s", "standoff_km",
)
_POSITIVE_KEYS = ("range_tau_s", "azimuth_tau_s", "platform_tau_s", "revisit_s", "standoff_km")

SECTION_TITLES = (
    "1. Measurement model with biases",
    "2. Bias dynamics (Ornstein-Uhlenbeck)",
    "3. Bias update",
    "4. What to look for in the plot",
)

# Paper Sec. 5 / Fig. 4 (target 3, RMS HTLE over 400-1400 s), rounded as the paper states them.
PAPER_FIG4_RMS_HTLE_M = {"no_bias": 2.0, "bias_comp": 8.0, "surveyed": 2.0, "non_surveyed": 5.0,
                         "tracks": 8.0}
# Paper Sec. 5: one sensor drops out in its turn between 900 s and 1000 s.
PAPER_TURN_START_S, PAPER_TURN_END_S = 900.0, 1000.0

_EQ_STYLE = "font-family:monospace;font-size:12px;margin:4px 0 4px 8px"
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

def fiducial_sources(mode: str) -> tuple[str, ...]:
    """The fiducial sources of a mode (empty for no_bias / ignore / bias_comp).

    Raises ValueError naming the mode and the allowed names if it is not one of
    TEACHING_MODES (unions only in the canonical order surveyed, non_surveyed, tracks).
    """
    if isinstance(mode, str) and mode in TEACHING_MODES:
        return () if mode in REFERENCE_MODES else tuple(mode.split("+"))
    hint = ""
    if isinstance(mode, str):
        parts = mode.split("+")
        if len(parts) > 1 and set(parts) <= set(FIDUCIAL_SOURCES) and len(set(parts)) == len(parts):
            canonical = "+".join(p for p in FIDUCIAL_SOURCES if p in parts)
            hint = f" (did you mean {canonical!r}?)"
    singles = ", ".join(REFERENCE_MODES + FIDUCIAL_SOURCES)
    raise ValueError(f"mode {mode!r}: unknown{hint}; allowed: {singles}, "
                     f"or a '+' union of {', '.join(FIDUCIAL_SOURCES)} in that order: "
                     f"{', '.join(UNION_MODES)}")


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
    if x == 0:
        decimals = min_decimals
    else:
        decimals = max(min_decimals, significant - 1 - math.floor(math.log10(abs(x))))
    text = f"{x:.{decimals}f}"
    if "." in text:
        whole, frac = text.split(".")
        frac = frac.rstrip("0").ljust(min_decimals, "0")
        text = whole + ("." + frac if frac else "")
    return text


def _m(x: float) -> str:
    return f"{format_number(x)} m"


def _s(x: float) -> str:
    return f"{format_number(x)} s"


def _mrad(x: float) -> str:
    return f"{format_number(x, min_decimals=1)} mrad"


def _km(x: float) -> str:
    return f"{format_number(x)} km"


def _h4(title: str) -> str:
    return f'<h4 style="margin:10px 0 4px 0">{html.escape(title)}</h4>'


def _eq(*lines: str) -> str:
    return f'<div style="{_EQ_STYLE}">' + "<br>".join(lines) + "</div>"


def _ul(*items: str) -> str:
    return f'<ul style="{_LIST_STYLE}">' + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def _p(text: str) -> str:
    return f'<p style="margin:3px 0">{text}</p>'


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


# ----------------------------------------------------------------------------- sections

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
        _h4(SECTION_TITLES[0]),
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
        _p("With two sensors ~30° apart the fix comes mostly from the two ranges, so the range "
           "biases dominate the location error; the azimuth bias bites when one sensor is "
           "alone."),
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
        _h4(SECTION_TITLES[1]),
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
    parts = [_h4(SECTION_TITLES[2])]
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


def _paper_line(source: str) -> str:
    value = _m(PAPER_FIG4_RMS_HTLE_M[source])
    return {
        "surveyed": f"surveyed ≈ {value}, on the no-bias curve: the survey pins the bias down",
        "non_surveyed": f"non-surveyed ≈ {value}, better than bias comp "
                        f"(≈ {_m(PAPER_FIG4_RMS_HTLE_M['bias_comp'])}): the static tracks "
                        f"average the biased reports over the run, and the bias filter "
                        f"estimates the bias relative to that average",
        "tracks": "tracks only (three movers): no statistically significant gain over bias "
                  f"comp (≈ {_m(PAPER_FIG4_RMS_HTLE_M['bias_comp'])}); the movers' own tracks "
                  "absorb the bias, and the paper expects a gain only with 10s-100s of targets",
    }[source]


def _section_plot(mode: str, sources: tuple[str, ...], v: Mapping[str, float]) -> str:
    fig4 = PAPER_FIG4_RMS_HTLE_M
    parts = [_h4(SECTION_TITLES[3])]
    if mode == "no_bias":
        parts.append(_p(f"The lowest curve: ≈ {_m(fig4['no_bias'])} RMS HTLE in the paper's "
                        f"Figure 4, the floor every bias treatment aims for."))
    elif mode == "ignore":
        parts.append(_p("Not in Figure 4. Expect errors of about bias comp's size (≈ "
                        f"{_m(fig4['bias_comp'])} in the paper), wandering over τ: the same "
                        "biases are in the reports and nothing removes them; bias comp differs "
                        "mainly by an honest covariance, not by accuracy."))
    elif mode == "bias_comp":
        parts.append(_p(f"≈ {_m(fig4['bias_comp'])} RMS HTLE in Figure 4, about 4× no bias "
                        f"(≈ {_m(fig4['no_bias'])}): inflating R cannot remove a bias that is "
                        "the same in successive reports."))
    elif len(sources) == 1:
        parts.append(_p("In Figure 4: " + _paper_line(sources[0]) + "."))
    else:
        best = min(sources, key=lambda s: fig4[s])
        parts += [
            _p("A union of fiducial sources. Figure 4 has its members:"),
            _ul(*(_paper_line(s) for s in sources)),
            _p(f"The union should be at least as good as its best member ({best.replace('_', '-')}"
               f" ≈ {_m(fig4[best])})."),
        ]
    dt_turn = PAPER_TURN_END_S - PAPER_TURN_START_S
    lone_m = ground_displacement_m(v["noise_azimuth_sigma_mrad"], v["standoff_km"])
    turn = (f"{format_number(PAPER_TURN_START_S)}-{format_number(PAPER_TURN_END_S)} s: one "
            f"sensor is in its turn and reports nothing. The curve rises: the other sensor "
            f"alone locates the targets, with a cross-range error of ≈ {_m(lone_m)} per report.")
    if sources:
        kept = ", ".join(f"{label} {ou_step(sigma, tau, dt_turn)[0]:.2f}"
                         for label, _, sigma, tau, _ in _components(v))
        turn += (f" The silent sensor's bias is only time-updated; over the "
                 f"{format_number(dt_turn)} s gap it keeps e<sup>−{format_number(dt_turn)}/τ</sup>"
                 f" of its correlation ({kept}), so its filter re-learns after the turn.")
    elif mode in ("ignore", "bias_comp"):
        turn += (" Its biases are no longer cross-checked by the second sensor's range, so "
                 "the bias error of the lone sensor shows more.")
    parts.append(_p(turn))
    parts.append(_p("<i>The project's own measured numbers are in the dashboard's table beside "
                    "the paper's.</i>"))
    return "".join(parts)


# ----------------------------------------------------------------------------- public

def teaching_html(mode: str, values: dict) -> str:
    """HTML fragment of the Teaching panel for `mode` with the current settings `values`.

    mode: one of TEACHING_MODES. values: the VALUE_KEYS in display units (m, s, mrad, m/s,
    km; static_movers_used a whole number). Raises ValueError naming an unknown mode or a
    missing / non-finite / out-of-range key.
    """
    sources = fiducial_sources(mode)
    v = _checked_values(values)
    summary = (_MODE_SUMMARY[mode] if mode in _MODE_SUMMARY else
               "bias EKF on the union of the " + ", ".join(s.replace("_", "-") for s in sources)
               + " fiducials.")
    return "".join([
        f'<div style="{_PANEL_STYLE}">',
        _p(f"<b>Mode <code>{html.escape(mode)}</code></b>: {summary}"),
        _section_measurement(mode, sources, v),
        _section_dynamics(mode, sources, v),
        _section_update(mode, sources, v),
        _section_plot(mode, sources, v),
        "</div>",
    ])
