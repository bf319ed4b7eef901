"""Sections 6-8 of the Teaching panel, from the settings alone: how the mode treats the biases
(its update, inflation or fiducials), the measurement model with biases (paper Eq. 6-7) and the
bias dynamics (paper Eq. 8-10), at a scenario's values. The numbers are core's
(``core.api.settings_numbers``: the OU steps per revisit, bias_comp's inflated sigmas, the
azimuth's ground displacement); this module formats them (m, s, mrad, km on the page)."""
from __future__ import annotations

from .teaching_format import eq as _eq
from .teaching_format import format_number
from .teaching_format import km as _km
from .teaching_format import m as _m
from .teaching_format import p as _p
from .teaching_format import rad as _rad
from .teaching_format import s as _s
from .teaching_format import ul as _ul

_COMPONENT_TEXT = {"range": ("r<sub>b</sub>", _m), "azimuth": ("θ<sub>b</sub>", _rad),
                   "platform": ("x<sub>b</sub>, y<sub>b</sub>, z<sub>b</sub>", _m)}
"""Symbol and formatter (SI in) of each bias process of ``core.api.settings_numbers``."""



def section_measurement(mode: str, scn, nums) -> str:
    D, b, noise = nums.standoff_m, scn.bias, scn.noise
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
        _p(f"White errors: σ<sub>δr</sub> = {_m(noise.range_sigma_m)}, σ<sub>δθ</sub> = "
           f"{_rad(noise.azimuth_sigma_rad)}, σ<sub>ṙ</sub> = "
           f"{format_number(noise.range_rate_sigma_mps)} m/s. {here}"),
        _p(f"On the ground, at standoff D = {_km(D)} (mrad × km = m), one sigma of each bias:"),
        _ul(f"azimuth bias: {_rad(b.azimuth_sigma_rad)} × {_km(D)} ≈ {_m(nums.azimuth_bias_ground_m)} "
            f"across the line of sight, the same for every report over ~τ; the white azimuth "
            f"error: {_rad(noise.azimuth_sigma_rad)} × {_km(D)} ≈ {_m(nums.azimuth_noise_ground_m)}, "
            f"fresh at every report",
            f"range bias: {_m(b.range_sigma_m)} along the line of sight (white: "
            f"{_m(noise.range_sigma_m)})",
            f"platform offset: {_m(b.platform_sigma_m)} per ENU axis "
            f"({_m(nums.platform_sigma_3d_m)} in 3-D) shifts the whole picture "
            f"of that sensor by about as much"),
        _p("A mover's track is its arc length on a known road, and the roads run near the lines "
           "of sight, so the ranges fix it: the range biases dominate its error, the azimuth "
           "bias hardly enters (section 5 gives the number)."),
    ])


def section_dynamics(mode: str, nums) -> str:
    dt = nums.revisit_s
    items = []
    for step in nums.ou:
        symbol, fmt = _COMPONENT_TEXT[step.label]
        items.append(f"<b>{step.label}</b> {symbol}: σ = {fmt(step.sigma)}, τ = {_s(step.tau_s)} → "
                     f"F = {step.transition:.4f}, step σ = {fmt(step.step_sigma)}; "
                     f"τ/Δt ≈ {format_number(step.revisits)} revisits")
    longest = max(nums.ou, key=lambda step: step.tau_s)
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
           f"information about the same value (the longest here: {longest.label}, τ = "
           f"{_s(longest.tau_s)}); short τ → it must be re-learnt all the time. {here}"),
    ])


def _fiducial_items(sources: tuple[str, ...], scn) -> list[str]:
    n = scn.fiducials.static_movers_used
    movers = f"the first {n} static mover{'s' if n != 1 else ''}"
    none = " (static_movers_used = 0: no static fiducial, this source gives nothing)" if n == 0 else ""
    items = []
    if "surveyed" in sources:
        items.append(f"<b>surveyed</b>: {movers} at their surveyed locations, P<sub>f</sub> = "
                     f"σ<sub>s</sub>² I = ({_m(scn.fiducials.survey_sigma_m)})² I{none}")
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


def section_update(mode: str, sources: tuple[str, ...], scn, nums) -> str:
    b, noise = scn.bias, scn.noise
    R_text = (f"R = diag(σ<sub>δr</sub>², σ<sub>δθ</sub>²) = diag(({_m(noise.range_sigma_m)})², "
              f"({_rad(noise.azimuth_sigma_rad)})²)")
    parts = []
    if mode == "no_bias":
        parts += [
            _p("No bias filter and no inflation; the target EKFs use the white-noise R, and "
               "here the reports really fit it:"),
            _eq(R_text, f"σ<sub>ṙ</sub> = {format_number(noise.range_rate_sigma_mps)} m/s"),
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
        parts += [
            _p("No estimation. R is inflated by the bias variances mapped to range and "
               "azimuth (platform: its share along the line of sight, and the angle it "
               "subtends across it at D):"),
            _eq("R′ = R + diag(σ<sub>r</sub>² + σ<sub>p</sub>², σ<sub>θ</sub>² + "
                "(σ<sub>p</sub>/D)²)",
                f"σ<sub>r</sub>′ = √({format_number(noise.range_sigma_m)}² + "
                f"{format_number(b.range_sigma_m)}² + {format_number(b.platform_sigma_m)}²)"
                f" ≈ {_m(nums.bias_comp_range_sigma_m)}",
                f"σ<sub>θ</sub>′ = √({format_number(1e3 * noise.azimuth_sigma_rad, 1)}² + "
                f"{format_number(1e3 * b.azimuth_sigma_rad, 1)}² + "
                f"{format_number(1e3 * nums.platform_azimuth_sigma_rad, 1)}²)"
                f" ≈ {_rad(nums.bias_comp_azimuth_sigma_rad)}"),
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
            _ul(*_fiducial_items(sources, scn)),
        ]
    return "".join(parts)
