"""Tests for app.teaching (the dashboard's Teaching panel) and its panel: the rendering.

The numbers themselves are core's (``core.evaluation.explain`` and ``spikes``, tested in
tests/evaluation/test_explain.py; ``joint_dwell`` in tests/evaluation/test_joint_dwell.py). Here:
- Settings-only text, by hand: F = exp(-revisit_s / tau_s): exp(-3/300) = 0.990049 -> "0.9900",
  exp(-3/600) -> "0.9950", exp(-3/500) -> "0.9940", exp(-3/120) -> "0.9753"; OU step sigma 2 mrad
  sqrt(1 - exp(-0.02)) = 0.2814 -> "0.281 mrad"; mrad x km = m (2 x 100 = 200); bias_comp
  sqrt(6^2 + 6^2 + 2.5^2) = 8.846 -> "8.85 m", sqrt(2^2 + 2^2 + 0.025^2) = 2.8285 -> "2.83 mrad".
- The EKF cycle text: S, K and the Joseph update recomputed in the test from the cycle's H_b,
  P-, H_f, P_f and R, against the numbers quoted.
- Orderings: ``Results.rank_modes``. Spikes and the azimuth effect: the text quotes
  ``core.api.detect_spikes`` / ``azimuth_effect``.
- The HTML: balanced tags, untrusted names escaped.
"""
import dataclasses
import html as html_lib
import math
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from app import teaching as T
from app.panels.teaching import TeachingPanel
from app.teaching import SECTION_TITLES, teaching_html, teaching_sections
from app.teaching_joint import JOINT_RATIO_SHOWN
from core import api

PAPER = api.load_scenario(api.DEFAULT_SCENARIO)
"""The paper's EDS1 settings (Sec. 5): sigmas 6 m, 2 mrad, 2.5 m; tau 500, 300, 120 s; noise 6 m,
2 mrad, 2 m/s; survey 0.5 m, 5 static movers; two sensors at 100 km, revisit 3 s."""
ALL_MODES = ["no_bias", "ignore", "bias_comp", "surveyed", "non_surveyed", "tracks",
             "surveyed+non_surveyed", "surveyed+tracks", "non_surveyed+tracks",
             "surveyed+non_surveyed+tracks"]
ESTIMATING = [m for m in ALL_MODES if m not in ("no_bias", "ignore", "bias_comp")]
CHECKED_TAGS = ("div", "p", "ul", "h4")
BLOCK_TAGS = ("div", "ul", "h4", "p")  # may not sit inside a <p> (a browser would close it)
CYCLE_MODES = ["no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks", "surveyed+tracks"]
RUNS = 5


@pytest.fixture(scope="module")
def scn():
    return PAPER


@pytest.fixture(scope="module")
def res(scn):
    return api.run(scn, CYCLE_MODES, runs=RUNS, seed=1)


class TagBalance(HTMLParser):
    """Collects the text and checks that div/p/ul/h4 open and close in nested order."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.text: list[str] = []
        self.headings: list[str] = []
        self._in_h4 = False

    def handle_starttag(self, tag, attrs):
        if tag in BLOCK_TAGS and "p" in self.stack:
            self.errors.append(f"<{tag}> inside <p>")
        if tag in CHECKED_TAGS:
            self.stack.append(tag)
        if tag == "h4":
            self._in_h4 = True
            self.headings.append("")
        if tag in ("br", "li"):
            self.text.append(" ")

    def handle_endtag(self, tag):
        if tag in CHECKED_TAGS:
            if not self.stack or self.stack[-1] != tag:
                self.errors.append(f"</{tag}> closes {self.stack[-1] if self.stack else 'nothing'}")
            else:
                self.stack.pop()
        if tag == "h4":
            self._in_h4 = False
        if tag in CHECKED_TAGS + ("li",):
            self.text.append(" ")

    def handle_data(self, data):
        self.text.append(data)
        if self._in_h4:
            self.headings[-1] += data


def parse(fragment: str) -> TagBalance:
    checker = TagBalance()
    checker.feed(fragment)
    checker.close()
    return checker


def text_of(fragment: str) -> str:
    """Visible text, whitespace collapsed."""
    return re.sub(r"\s+", " ", "".join(parse(fragment).text))


def with_values(**changes):
    """The paper scenario with some file values changed (``api.with_overrides`` keys)."""
    return api.with_overrides(PAPER, **changes)


def section(sections, index: int) -> str:
    """The visible text of the section titled SECTION_TITLES[index]."""
    (found,) = [s for s in sections if s.title == SECTION_TITLES[index]]
    return text_of(found.html)


def test_tag_checker_catches_unbalanced_and_misnested_tags():
    """The checker used below is not vacuous."""
    assert parse("<div><p>a</p><ul><li>b</li></ul></div>").errors == []
    assert parse("<div><p>a</div></p>").errors
    assert parse("<p>a<div>b</div></p>").errors
    assert parse("<h4>a").stack == ["h4"]


# ----------------------------------------------------------------------------- settings only

@pytest.mark.parametrize("mode", ALL_MODES + ["consider", "non_surveyed+tracks@coupled"])
def test_without_a_result_the_settings_sections_are_balanced_html(mode):
    sections = teaching_sections(mode, PAPER)
    assert [s.title for s in sections] == [SECTION_TITLES[i] for i in (1, 4, 5, 6, 7)]
    fragment = teaching_html(mode, PAPER)
    checker = parse(fragment)
    assert checker.errors == [] and checker.stack == [], (checker.errors, checker.stack)
    assert not re.search(r"<\s*/?\s*(html|body|head)\b", fragment, re.I)
    assert mode in text_of(fragment)


@pytest.mark.parametrize("bad", ["", "bias", "No_bias", "tracks+surveyed", "surveyed+", None])
def test_unknown_mode_raises_naming_it_and_the_allowed_names(bad):
    with pytest.raises(ValueError) as info:
        teaching_sections(bad, PAPER)
    message = str(info.value)
    assert repr(bad) in message
    for name in ("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks", "surveyed+tracks"):
        assert name in message


@pytest.mark.parametrize("bad", [None, {"range_sigma_m": 6.0}, "paper_eds1.toml"])
def test_the_settings_must_be_a_scenario(bad):
    """The values come from a validated Scenario (core's KeySpec), not from a raw dict."""
    with pytest.raises(ValueError, match="Scenario"):
        teaching_sections("surveyed", bad)


def test_transition_follows_tau_and_revisit():
    """exp(-3/300) = 0.99005 -> 0.9900; range 0.9940, platform 0.9753 (module docstring)."""
    text = section(teaching_sections("surveyed", PAPER), 7)
    assert "F = 0.9900" in text and "F = 0.9940" in text and "F = 0.9753" in text
    assert "step σ = 0.281 mrad" in text
    slower = section(teaching_sections("surveyed", with_values(**{"bias.azimuth_tau_s": 600.0})), 7)
    assert "F = 0.9950" in slower and "F = 0.9900" not in slower


def test_ground_displacement_follows_azimuth_sigma_and_standoff():
    pattern = r"azimuth bias: ([\d.]+) mrad × ([\d.]+) km ≈ ([\d.]+) m across"
    nearer = {"sensors[0].standoff_km": 50.0, "sensors[1].standoff_km": 50.0}
    for changes, expected in (({}, ("2.0", "100", "200")), ({"bias.azimuth_sigma_mrad": 4.0}, ("4.0", "100", "400")),
                              (nearer, ("2.0", "50", "100"))):
        found = re.search(pattern, section(teaching_sections("ignore", with_values(**changes)), 6))
        assert found and found.groups() == expected


def test_bias_comp_shows_the_inflated_sigmas():
    text = section(teaching_sections("bias_comp", PAPER), 5)
    assert "≈ 8.85 m" in text and "≈ 2.83 mrad" in text
    assert "≈ 6.5 m" in section(teaching_sections("bias_comp", with_values(**{"bias.range_sigma_m": 0.0})), 5)


@pytest.mark.parametrize("mode", ESTIMATING)
def test_estimating_modes_explain_the_compound_update(mode):
    text = section(teaching_sections(mode, PAPER), 5)
    assert "S = Hb Pb Hbᵀ + blockdiag(Hf Pf Hfᵀ + R)" in text
    assert ("surveyed locations" in text) == ("surveyed" in mode.split("+"))
    assert ("moving-target tracks (three" in text) == ("tracks" in mode)


def test_fiducial_text_follows_the_settings():
    text = section(teaching_sections("surveyed", with_values(**{"fiducials.static_movers_used": 3,
                                                                "fiducials.survey_sigma_m": 1.5})), 5)
    assert "the first 3 static movers at their surveyed locations" in text
    assert "(1.5 m)² I" in text


# ----------------------------------------------------------------------------- the EKF cycle

def test_the_cycle_text_quotes_S_K_and_the_update_recomputed_here(res):
    """The text's numbers against S and K computed in the test from H_b, P-, H_f, P_f and R."""
    mode = "surveyed"
    sections = teaching_sections(mode, PAPER, res)
    text = section(sections, 0)
    c = api.bias_cycle(res, mode, api.lesson_dwell(res, mode))
    assert f"t = {T.format_number(c.t_s)} s" in text and c.sensor in text
    f0 = c.fiducials[0]
    R = np.diag([6.0**2, 2e-3**2])  # the scenario's noise: 6 m, 2 mrad
    np.testing.assert_allclose(c.R2, R)
    H = np.vstack([f.H_b for f in c.fiducials])
    B = np.zeros((H.shape[0],) * 2)
    for i, f in enumerate(c.fiducials):
        B[2 * i:2 * i + 2, 2 * i:2 * i + 2] = f.H_f @ f.P_f @ f.H_f.T + R
    S = H @ c.P_prior @ H.T + B
    K = c.P_prior @ H.T @ np.linalg.inv(S)
    sqrt_S_r = T.format_number(math.sqrt(S[0, 0]))
    assert f"{f0.name}, range: √S = {sqrt_S_r} m" in text
    assert f"azimuth: √S = {T.format_number(1e3 * math.sqrt(S[1, 1]))} mrad" in text
    def squeeze(s: str) -> str:
        return re.sub(r"\s+", " ", s)

    # the gain's r_b row in the first fiducial's columns (r per m, theta per mrad)
    K_row = "[" + " ".join(T.fixed(v, 4).rjust(8) for v in (K[3, 0], K[3, 1] / 1e3)) + " ]"
    assert squeeze(K_row) in text
    x_post = c.x_prior + K @ np.concatenate([f.y for f in c.fiducials])
    assert squeeze(f"r_b: {T.fixed(c.x_prior[3])} → {T.fixed(x_post[3])}") in text
    IKH = np.eye(5) - K @ H
    P_post = IKH @ c.P_prior @ IKH.T + K @ B @ K.T
    assert f"σ(θ_b): {T.format_number(1e3 * math.sqrt(c.P_prior[4, 4]))} → " \
           f"{T.format_number(1e3 * math.sqrt(P_post[4, 4]))} mrad" in text
    assert "Joseph" in text and "information form" in text


def test_a_mode_without_a_bias_filter_shows_an_estimating_one(res):
    text = section(teaching_sections("bias_comp", PAPER, res), 0)
    assert "runs no decoupled bias EKF; shown: surveyed" in text


# ----------------------------------------------------------------------------- the joint (coupled) filter

COUPLED_MODES = ["surveyed@coupled", "non_surveyed@coupled", "tracks@coupled"]


@pytest.fixture(scope="module")
def res_coupled(scn):
    return api.run(scn, COUPLED_MODES + ["surveyed"], runs=RUNS, seed=1)


@pytest.mark.parametrize("mode", COUPLED_MODES)
def test_a_coupled_mode_walks_through_the_joint_filters_dwell(res_coupled, mode):
    """The text's numbers are core.api.joint_dwell's (itself tested in tests/evaluation/test_joint_dwell.py)."""
    html = [s.html for s in teaching_sections(mode, PAPER, res_coupled) if s.title == SECTION_TITLES[0]][0]
    assert parse(html).errors == []
    text = text_of(re.sub(r"</t[dh]>", " ", html))  # table cells apart
    jd = api.joint_dwell(res_coupled, mode, time_s=None)
    assert "runs no decoupled bias EKF" not in text and "joint (coupled) filter" in text
    assert f"t = {T.format_number(jd.t_s)} s" in text and jd.sensor_name in text
    # every block with its sigmas before, predicted and after
    for b, s0, s1 in zip(jd.blocks, jd.sigmas("pred"), jd.sigmas("filter"), strict=True):
        scale = T.BIAS_DISPLAY_SCALE if b.kind == "bias" else np.ones(2)
        assert b.name in text
        assert ", ".join(T.format_number(v) for v in scale * s0) in text
        assert ", ".join(T.format_number(v) for v in scale * s1) in text
    # the correlation of the dwell sensor's biases with the first static fiducial (else the first mover)
    fid = next((b for b in jd.fiducials if b.kind == "static"), jd.fiducials[0])
    for which in ("pred", "filter"):
        C = jd.cross_correlation(which, jd.bias_block, fid)
        assert re.sub(r"\s+", " ", T._matrix(C[3:4], 3)[0]) in text  # the r_b row
    # the updates' bias sigmas and NEES: predicted, filter, joint, joint (r, theta), zeroed
    for u in (jd.prediction, *jd.updates):
        row = " ".join(T.format_number(v) for v in T.BIAS_DISPLAY_SCALE * u.bias_sigma[0])
        assert f"{row} {T.format_number(u.bias_nees[0])} {T.format_number(u.mean_bias_nees)}" in text
    assert T._vec(jd.sigma_ratio()[0], 4).replace("  ", " ") in text
    lo, hi = jd.nees_band
    assert f"[{T.format_number(lo)}, {T.format_number(hi)}]" in text


def test_the_joint_text_names_the_tighter_components_only(res_coupled):
    mode = "non_surveyed@coupled"
    jd = api.joint_dwell(res_coupled, mode)
    text = section(teaching_sections(mode, PAPER, res_coupled), 0)
    ratio = jd.sigma_ratio()[0]
    named = [T.BIAS_SYMBOLS[i] for i in range(5) if ratio[i] < 1 - JOINT_RATIO_SHOWN]
    assert named, "the non-surveyed tracks' cross-covariance with r_b matters at the paper's settings"
    assert f"claims a tighter {', '.join(named)} than" in text


def test_untrusted_names_are_escaped_in_the_joint_filter_text(scn):
    evil = "<img src=x onerror=alert(1)>&"
    targets = tuple(dataclasses.replace(tg, name=evil + str(i)) for i, tg in enumerate(scn.targets))
    statics = tuple(dataclasses.replace(sm, name=f"<b>s{i}</b>") for i, sm in enumerate(scn.static_movers))
    sensors = (dataclasses.replace(scn.sensors[0], name="<script>x</script>"),) + tuple(scn.sensors[1:])
    bad = dataclasses.replace(scn, targets=targets, static_movers=statics, sensors=sensors)
    r = api.run(bad, ["surveyed@coupled"], runs=2, seed=1)
    t = float(r.times_s[r.world.dwell_sensor == 0][300])
    fragment = teaching_html("surveyed@coupled", bad, r, time_s=t)
    assert "joint (coupled) filter" in fragment
    assert "<img" not in fragment and "<script" not in fragment and "<b>s0" not in fragment
    assert "&lt;b&gt;s0&lt;/b&gt;" in fragment and "&lt;img src=x" in fragment
    assert parse(fragment).errors == []


def test_the_panel_shows_the_joint_filter_for_a_coupled_focus(res_coupled):
    from app.view import Request, make_view

    gui = FakeGui()
    panel = TeachingPanel(gui)
    modes = tuple(api.parse_modes(COUPLED_MODES + ["surveyed"]))
    panel.show(make_view(Request(res_coupled.scenario, (), modes, "non_surveyed@coupled", RUNS, 1), res_coupled, 0.0))
    body = panel.sections[SECTION_TITLES[0]].content
    assert "joint (coupled) filter" in body and "cross-covariances zeroed" in body
    panel.show(make_view(Request(res_coupled.scenario, (), modes, "surveyed", RUNS, 1), res_coupled, 0.0), PAPER)
    assert "Joseph" in panel.sections[SECTION_TITLES[0]].content


# ----------------------------------------------------------------------------- orderings

def test_the_text_never_claims_an_unresolved_order(res):
    text = section(teaching_sections("surveyed", PAPER, res), 1)
    target = api.figure4_target(res)
    claims = re.findall(r"(\w+) ([<>]) (\w+): resolved", text)
    unresolved = re.findall(r"(\w+) vs (\w+): order not resolved", text)
    assert claims or unresolved
    for a, rel, b in claims:
        r = res.rank_modes(a, b, target)
        assert r.resolved and (r.hi_m < 0) == (rel == "<"), str(r)
    for a, b in unresolved:
        assert not res.rank_modes(a, b, target).resolved
    # every neighbouring pair of the paper's order on screen is said one way or the other
    assert len(claims) + len(unresolved) == 4
    # the paper's numbers only at the paper's settings
    assert "paper ≈" in text
    other = api.run(api.with_overrides(res.scenario, **{"bias.range_sigma_m": 3.0}), ["no_bias", "surveyed"],
                    runs=2, seed=1)
    assert "paper ≈" not in section(teaching_sections("surveyed", other.scenario, other), 1)


def test_a_resolved_order_against_the_paper_is_reported_as_the_runs_show_it(res):
    """The paper's own wording ("non-surveyed ... better than bias comp", which the issue saw beside
    a table showing the opposite) is gone: orders are only the verdicts of rank_modes (above)."""
    text = section(teaching_sections("surveyed", PAPER, res), 1)
    assert "better than" not in text


# ----------------------------------------------------------------------------- spikes, the azimuth slider

def test_the_spike_text_names_each_spike_and_its_cause(res):
    spikes = api.detect_spikes(res)
    assert any(sp.cause == "speed change" for sp in spikes)  # the paper's legs (tests/evaluation/test_explain.py)
    text = section(teaching_sections("surveyed", PAPER, res), 3)
    for sp in spikes:
        assert f"{sp.target} at {T.format_number(sp.t_s)} s" in text
        assert f"cause: {sp.cause}" in text
        assert f"{T.format_number(sp.peak_m)} m in no_bias" in text


def test_without_a_spike_the_text_says_so(res, monkeypatch):
    monkeypatch.setattr(api, "detect_spikes", lambda res: [])
    assert "No spike" in section(teaching_sections("no_bias", PAPER, res), 3)


def test_the_slider_text_quotes_the_azimuth_effect(res):
    white, inflated = api.azimuth_effect(res), api.azimuth_effect(res, inflated=True)
    text = section(teaching_sections("surveyed", PAPER, res), 4)
    assert f"shift of s ≈ {T.format_number(white.m_per_mrad, significant=2)} m per mrad" in text
    assert f"σ = 2.0 mrad: ≈ {T.format_number(white.shift_m(2e-3))} m" in text
    assert f"σ_θ′ {T.format_number(inflated.sigma_azimuth_mrad, 1)} mrad" in text
    assert f"{100 * white.azimuth_share:.2g} % of the information on s" in text
    without = section(teaching_sections("surveyed", PAPER), 4)
    assert "an azimuth bias of 2.0 mrad is 200 m across the line of sight" in without


# ----------------------------------------------------------------------------- untrusted names, the panel

def test_untrusted_names_are_escaped(scn):
    evil = "<img src=x onerror=alert(1)>&"
    targets = tuple(dataclasses.replace(tg, name=evil + str(i)) for i, tg in enumerate(scn.targets))
    statics = tuple(dataclasses.replace(sm, name=f"<b>s{i}</b>") for i, sm in enumerate(scn.static_movers))
    sensors = (dataclasses.replace(scn.sensors[0], name="<script>x</script>"),) + tuple(scn.sensors[1:])
    bad = dataclasses.replace(scn, targets=targets, static_movers=statics, sensors=sensors)
    r = api.run(bad, ["no_bias", "surveyed", "non_surveyed"], runs=2, seed=1)
    fragment = teaching_html("surveyed", bad, r, time_s=r.times_s[r.world.dwell_sensor == 0][300])
    assert "<img" not in fragment and "<script" not in fragment and "<b>s0" not in fragment
    assert html_lib.escape("<script>x</script>") in fragment  # the names are there, shown literally
    assert "&lt;b&gt;s0&lt;/b&gt;" in fragment and "&lt;img src=x" in fragment
    assert parse(fragment).errors == []


class FakeHandle:
    def __init__(self):
        self.content = ""


class FakeGui:
    """add_folder / add_html as viser's, recording the folders' titles and open state."""

    def __init__(self):
        self.folders, self.htmls = [], []

    def add_folder(self, label, expand_by_default=True):
        self.folders.append((label, expand_by_default))
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def add_html(self, content):
        h = FakeHandle()
        self.htmls.append(h)
        return h


def test_the_panel_has_a_folder_per_section_cycle_first_and_open(res):
    from app.view import Request, make_view

    gui = FakeGui()
    panel = TeachingPanel(gui)
    assert gui.folders[0] == ("Teaching", False)
    assert [f[0] for f in gui.folders[1:]] == list(SECTION_TITLES)
    assert [f[1] for f in gui.folders[1:3]] == [True, True] and not any(f[1] for f in gui.folders[3:])
    req = Request(res.scenario, (), tuple(api.parse_modes(CYCLE_MODES)), "surveyed", RUNS, 1)
    panel.show(make_view(req, res, 0.0))  # at the result's settings
    assert "surveyed" in panel.html.content
    assert "Joseph" in panel.sections[SECTION_TITLES[0]].content
    assert "speed change" in panel.sections[SECTION_TITLES[3]].content
    panel.show(make_view(dataclasses.replace(req, focus="no such mode"), res, 0.0), PAPER)
    assert "no such mode" in panel.html.content
