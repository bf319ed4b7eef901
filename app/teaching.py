"""The dashboard's "Teaching" panel: the result on screen explained, with its own numbers.

``teaching_sections(mode, scn, results, time_s)`` returns the panel's sections, each an HTML
fragment (no <html>/<body>) for viser's ``gui.add_html``, most important first:

1. The bias filter, one dwell   the whole cycle of the paper's filter (OU prediction, compound
                                innovation, H_b, H_f, S, gain, state and Joseph covariance update)
                                at one dwell of the result (``core.api.bias_cycle``); for a coupled
                                mode the joint filter's dwell instead (``core.api.joint_dwell``,
                                rendered by ``app.teaching_joint``)
2. What to look for             the table's RMS HTLE with intervals, beside the paper's Fig. 4,
                                and only the orderings the intervals resolve
3. Non-surveyed fiducials       the observability report: what the filter claims to learn
                                against what it learns
4. The spikes                   HTLE spikes found in the curves, and their cause found in the truth
                                (``core.api.detect_spikes``)
5. Why some sliders move little the azimuth bias on a road-constrained track, from the geometry
                                (``core.api.azimuth_effect``)
6. How this mode treats biases  the mode's update / inflation / fiducials (settings only)
7. Measurement model, 8. Bias dynamics (OU)   paper Eq. 6-10 at the current settings

Without a result (``results`` None) only 2 (the paper's figures), 6, 7 and 8 are given.
``teaching_html`` joins the sections into one fragment (for a report).

This module only renders. The settings come from a validated ``core.api.Scenario``; every number
is computed in core (``core.evaluation.explain``, ``spikes``, ``joint_dwell``; the settings'
OU steps and bias_comp sigmas by ``core.api.settings_numbers``) and tested there; here they are
formatted (units converted for the page: mrad, km). Untrusted names (targets, sensors, modes from
an uploaded scenario) go through ``app.teaching_format.name`` (``app.text.html_text``).
"""
from __future__ import annotations

import html
from dataclasses import dataclass
from itertools import combinations, pairwise

import numpy as np

from core import api

from .teaching_format import (
    BIAS_DISPLAY_SCALE,
    BIAS_SYMBOLS,
    BIAS_UNITS,
    PANEL_STYLE,
    Z_DISPLAY_SCALE,
    fixed,
    format_number,
)
from .teaching_format import eq as _eq
from .teaching_format import km as _km
from .teaching_format import m as _m
from .teaching_format import matrix as _matrix
from .teaching_format import mrad as _mrad
from .teaching_format import name as _name
from .teaching_format import p as _p
from .teaching_format import rad as _rad
from .teaching_format import s as _s
from .teaching_format import ul as _ul
from .teaching_format import vec as _vec
from .teaching_joint import section_joint
from .teaching_settings import section_dynamics, section_measurement, section_update
from .text import html_text

FIDUCIAL_SOURCES = api.FIDUCIAL_SOURCES
REFERENCE_MODES = tuple(m for m in api.REFERENCE_MODES if m != "consider")
"""core's reference modes that the settings-only text (sections 6-8) explains by name; consider
is described from its ``core.api`` Mode, as the coupled variants are."""
UNION_MODES = tuple("+".join(c) for n in (2, 3) for c in combinations(FIDUCIAL_SOURCES, n))
TEACHING_MODES = REFERENCE_MODES + FIDUCIAL_SOURCES + UNION_MODES
"""The modes the settings-only text (sections 6-8) knows by name; others (consider, coupled
variants) are described from their ``core.api`` Mode."""
_ALLOWED = (f"{', '.join(api.REFERENCE_MODES + FIDUCIAL_SOURCES)}, or a '+' union of {', '.join(FIDUCIAL_SOURCES)}: "
            f"{', '.join(UNION_MODES)}, or one of those with @coupled")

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

_MODE_SUMMARY = {
    "no_bias": "the same scenario measured without biases: the reference floor.",
    "ignore": "biased measurements, nothing done about the biases.",
    "bias_comp": "biased measurements, no estimation; the noise R is inflated by the bias "
                 "variances.",
    "surveyed": "bias EKF on the static movers at their surveyed locations.",
    "non_surveyed": "bias EKF on the same static movers, located online by their own tracks.",
    "tracks": "bias EKF on the moving-target tracks.",
}

# ----------------------------------------------------------------------------- modes and settings

def parse_teaching_mode(mode: str):
    """The ``core.api`` Mode of a mode name; ValueError naming it and the allowed names."""
    if not isinstance(mode, str):
        raise ValueError(f"mode {mode!r}: unknown; allowed: {_ALLOWED}")
    try:
        (parsed,) = api.parse_modes([mode])
    except ValueError as exc:
        raise ValueError(f"mode {mode!r}: {exc}; allowed: {_ALLOWED}") from None
    if parsed.name != mode:
        raise ValueError(f"mode {mode!r}: unknown (did you mean {parsed.name!r}?); allowed: {_ALLOWED}")
    return parsed


def _checked_scenario(scn) -> api.Scenario:
    """scn itself: a ``core.api.Scenario`` (validated when it was built); ValueError otherwise."""
    if not isinstance(scn, api.Scenario):
        raise ValueError(f"the settings must be a core.api.Scenario, not {type(scn).__name__}")  # noqa: TRY004
    return scn


# ----------------------------------------------------------------------------- sections from the result

def paper_settings(scn) -> bool:
    """Whether a scenario has the paper's settings: all its values are those of the paper
    scenario file (``core.api.DEFAULT_SCENARIO``) as it is now."""
    return api.scenario_values(scn) == api.scenario_values(api.load_scenario(api.DEFAULT_SCENARIO))


def _split(name, row: int, sigmas) -> str:
    """One diagonal entry of a fiducial's S block as the root sum of its three shares
    (``BiasCycle.innovation_sigmas``; row 0 range in m, 1 azimuth in mrad)."""
    scale, unit, label = Z_DISPLAY_SCALE[row], ("m", "mrad")[row], ("range", "azimuth")[row]
    total, *shares = (sig[row] for sig in sigmas)
    parts = " + ".join(f"{what} {format_number(scale * x)}²" for what, x in zip(("bias", "fiducial", "noise"), shares,
                                                                                   strict=True))
    return f"{_name(name)}, {label}: √S = {format_number(scale * total)} {unit} = √({parts})"


def _section_cycle(res, mode_name: str, time_s: float | None) -> str:
    """Section 1: one dwell of the bias EKF with the result's numbers (``core.api.bias_cycle``; of
    the joint filter for a coupled mode, ``app.teaching_joint``)."""
    joint_note = ""
    if mode_name in res.mode_names and res.est.modes[res.mode_names.index(mode_name)].coupled:
        try:
            return section_joint(api.joint_dwell(res, mode_name, time_s=time_s))
        except ValueError as exc:
            joint_note = _p(f"The joint filter of <code>{_name(mode_name)}</code> is not replayed here: "
                            f"{html_text(exc, 300)}.")
    modes = api.cycle_modes(res)
    if not modes:
        return joint_note + _p("No mode on screen runs the paper's decoupled bias EKF with the oracle "
                               "association (choose a fiducial source): nothing to fill in.")
    shown = mode_name if mode_name in modes else modes[0]
    k = api.lesson_dwell(res, shown, time_s)
    if k is None:
        return _p(f"Mode <code>{_name(shown)}</code> used no fiducial at any dwell: the filter only "
                  "predicted (P grows back to the prior).")
    c = api.bias_cycle(res, shown, k)
    D, Dz = BIAS_DISPLAY_SCALE, Z_DISPLAY_SCALE
    f0 = c.fiducials[0]
    Hb0 = Dz[:, None] * f0.H_b / D[None, :]          # display units: m, mrad
    Hf0 = Dz[:, None] * f0.H_f
    K0 = D[:, None] * c.K[:, :2] / Dz[None, :]
    sigmas0 = c.innovation_sigmas(0)
    prior, post = c.sigmas("prior"), c.sigmas("post")
    y_list = ", ".join(f"{_name(f.name)} ({fixed(f.y[0], 1)} m, {fixed(1e3 * f.y[1], 2)} mrad)" for f in c.fiducials)
    xs = [f"{BIAS_SYMBOLS[i]}: {fixed(D[i] * c.x_prior[i])} → {fixed(D[i] * c.x_post[i])} (truth "
          f"{fixed(D[i] * c.x_true[i])}) {BIAS_UNITS[i]}" for i in range(5)]
    ps = [f"σ({BIAS_SYMBOLS[i]}): {format_number(D[i] * prior[i])} → "
          f"{format_number(D[i] * post[i])} {BIAS_UNITS[i]}" for i in range(5)]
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
            f"σ⁻ = √diag P⁻ = {_vec(D * prior)}"),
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
            f"R = diag(({_m(sigmas0[3][0])})², ({_rad(sigmas0[3][1])})²)",
            _split(f0.name, 0, sigmas0), _split(f0.name, 1, sigmas0)),
        _p("<b>Gain</b> (5 × 2F) and <b>state update</b>:"),
        _eq("K = P⁻ H<sub>b</sub>ᵀ S⁻¹,  x⁺ = x⁻ + K y",
            f"K, columns of {_name(f0.name)} (r per m, θ per mrad):", *_matrix(K0, 4), *xs),
        _p("<b>Covariance update</b>, Joseph form (symmetric and positive for any gain):"),
        _eq("P⁺ = (I − K H<sub>b</sub>) P⁻ (I − K H<sub>b</sub>)ᵀ + K B Kᵀ,  B = blockdiag(H<sub>f</sub> "
            "P<sub>f</sub> H<sub>f</sub>ᵀ + R)", *ps,
            f"NIS = yᵀ S⁻¹ y = {format_number(c.nis)} ({2 * F} degrees of freedom)"),
        _p("The project computes the same update in information form (bias_filter.compound_update, "
           "kernels.bias_step): P⁺ = "
           "(P⁻⁻¹ + Σ<sub>f</sub> H<sub>b,f</sub>ᵀ B<sub>f</sub>⁻¹ H<sub>b,f</sub>)⁻¹, x⁺ = x⁻ + P⁺ "
           "Σ<sub>f</sub> H<sub>b,f</sub>ᵀ B<sub>f</sub>⁻¹ y<sub>f</sub>, one 5 × 5 inverse instead of "
           f"a 2F × 2F one. Recomputed from the result, P⁺ matches the filter's to "
           f"{c.posterior_mismatch:.0e} of its largest entry (NIS {format_number(c.nis_filter)})."),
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
    spikes = api.detect_spikes(res)
    if not spikes:
        return _p(f"No spike: no mover's RMS HTLE rises above {format_number(api.SPIKE_MIN_RATIO)}× its window "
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
                    f"+{format_number(api.added_in_quadrature_m(h, shift_m))} m of RMS HTLE (3σ: "
                    f"+{format_number(api.added_in_quadrature_m(h, 3 * shift_m))} m): the slider moves the bias, "
                    "not the tracks.")
    return ""


def _section_sliders(res, scn, nums) -> str:
    """Section 5: why the azimuth-bias slider moves the HTLE so little, from the geometry
    (``core.api.azimuth_effect``)."""
    sig = scn.bias.azimuth_sigma_rad
    white = api.azimuth_effect(res) if res is not None else None
    if white is None:
        return _p(f"At D = {_km(nums.standoff_m)} an azimuth bias of {_rad(sig)} is "
                  f"{_m(nums.azimuth_bias_ground_m)} across the line of sight; a "
                  "result with movers says how much of it reaches their tracks.")
    infl = api.azimuth_effect(res, inflated=True)
    lo, hi = white.alpha_range_deg
    shift_m = white.shift_m(sig)
    return "".join([
        _p(f"<b>Azimuth bias.</b> At ρ ≈ {_km(white.range_m)} one σ = {_rad(sig)} is "
           f"{_m(api.ground_displacement_m(sig, white.range_m))} across the line of sight (mrad × km = m). But "
           f"a mover's track is its arc length s on a known road, and its roads run at α = "
           f"{format_number(white.alpha_median_deg)}° (median; {format_number(lo)}-{format_number(hi)}°) to the "
           f"lines of sight. A report informs s by cos α in range (σ {_m(white.sigma_range_m)}) and by sin α / ρ "
           f"in azimuth (σ {_mrad(white.sigma_azimuth_mrad)} = "
           f"{_m(api.ground_displacement_m(1e-3 * white.sigma_azimuth_mrad, white.range_m))} across): the azimuth "
           "carries "
           f"{100 * white.azimuth_share:.2g} % of the information on s (median)."),
        _eq(f"shift of s ≈ {format_number(white.m_per_mrad, significant=2)} m per mrad of azimuth bias (RMS over the"
            f" movers and the window)",
            f"σ = {_rad(sig)}: ≈ {_m(shift_m)};  3σ: ≈ {_m(white.shift_m(3 * sig))}",
            f"bias comp (R inflated, σ_θ′ {_mrad(infl.sigma_azimuth_mrad)}): "
            f"≈ {format_number(infl.m_per_mrad, significant=2)} m per mrad"),
        _p(_quadrature_text(res, shift_m) + " The estimating modes do learn θ<sub>b</sub> (section 3), "
           "which matters for where a report is put across the line of sight, not for a road track. "
           "The range bias and the platform offset along the line of sight are what move the HTLE."),
    ])

def _section_mode(mode: str, sources: tuple[str, ...], scn, nums, parsed) -> str:
    """Section 6: the mode's treatment of the biases (settings only)."""
    if parsed.coupled or parsed.consider:
        what = ("the coupled estimator: biases, static movers and movers in one joint state, each report "
                "a Joseph-form EKF update of all of it" if parsed.coupled else
                "the consider (Schmidt-Kalman) filter: the biases are carried with their covariance and "
                "the tracks' cross-covariances with them, never updated")
        return _p(f"<code>{_name(mode)}</code> runs {what} (NOTATION.md, Consider filter / Coupled estimator).")
    key = mode if mode in TEACHING_MODES else "+".join(sources)
    return section_update(key, sources, scn, nums)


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


def teaching_sections(mode: str, scn, results=None, time_s: float | None = None) -> list[Section]:
    """The panel's sections (``SECTION_TITLES``) for `mode` at the settings of the scenario `scn`,
    and with `results` (a ``core.api.Results``, the one on screen) the sections computed from it.

    mode : a mode name (``core.api.parse_modes``). scn : a ``core.api.Scenario`` (the settings
    sections quote its values, its sensors' mean revisit and standoff). time_s : where the EKF
    cycle is shown (the dwell nearest it; default the middle of the window). Raises ValueError
    naming an unknown mode, or if scn is not a Scenario.
    """
    parsed = parse_teaching_mode(mode)
    sources = tuple(s for s in FIDUCIAL_SOURCES if s in parsed.fiducials)
    scn = _checked_scenario(scn)
    nums = api.settings_numbers(scn)
    known = mode if mode in TEACHING_MODES else "surveyed"
    bodies = {
        1: _section_look(results, mode),
        4: _section_sliders(results, scn, nums),
        5: _section_mode(mode, sources, scn, nums, parsed),
        6: section_measurement(known, scn, nums),
        7: section_dynamics(known, nums),
    }
    if results is not None:
        bodies[0] = _section_cycle(results, mode, time_s)
        bodies[2] = _section_observability(results)
        bodies[3] = _section_spikes(results)
    return [Section(SECTION_TITLES[i], f'<div style="{PANEL_STYLE}">{bodies[i]}</div>', i in (0, 1))
            for i in sorted(bodies)]


def teaching_html(mode: str, scn, results=None, time_s: float | None = None) -> str:
    """All of ``teaching_sections`` as one HTML fragment (a heading per section), for a report."""
    parts = [f'<div style="{PANEL_STYLE}">', mode_summary(mode)]
    for sec in teaching_sections(mode, scn, results, time_s):
        parts.append(f'<h4 style="margin:10px 0 4px 0">{html.escape(sec.title)}</h4>{sec.html}')
    parts.append("</div>")
    return "".join(parts)
