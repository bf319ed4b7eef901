"""Tests for app.teaching (the dashboard's Teaching panel).

Where the expected numbers come from (hand calculations, not the module):
- F = exp(-revisit_s / tau_s): exp(-3/300) = 0.990049... -> "0.9900"; exp(-3/600) = 0.995012...
  -> "0.9950"; exp(-3/500) = 0.994018 -> "0.9940"; exp(-3/120) = 0.975310 -> "0.9753".
- OU step sigma = sigma sqrt(1 - exp(-2 dt/tau)): 2 mrad, 3 s, 300 s -> 2 sqrt(1 - exp(-0.02))
  = 2 * 0.140698 = 0.2814 mrad -> "0.281 mrad".
- Ground displacement = mrad x km = m: 2 mrad x 100 km = 200 m; 4 mrad x 100 km = 400 m.
- bias_comp: sigma_r' = sqrt(6^2 + 6^2 + 2.5^2) = sqrt(78.25) = 8.846 -> "8.85 m";
  sigma_theta' = sqrt(2^2 + 2^2 + (2.5 m / 100 km = 0.025 mrad)^2) = 2.8285 -> "2.83 mrad".
- Paper Fig. 4: no bias ~2 m, bias comp ~8 m, surveyed ~2 m, non-surveyed ~5 m.
"""
import re
from html.parser import HTMLParser

import pytest

from app.teaching import SECTION_TITLES, TEACHING_MODES, VALUE_KEYS, teaching_html

# the paper's EDS1 settings (Sec. 5), as the dashboard passes them (display units)
PAPER_VALUES = dict(
    range_sigma_m=6.0, range_tau_s=500.0, azimuth_sigma_mrad=2.0, azimuth_tau_s=300.0,
    platform_sigma_m=2.5, platform_tau_s=120.0,
    noise_range_sigma_m=6.0, noise_azimuth_sigma_mrad=2.0, noise_range_rate_sigma_mps=2.0,
    survey_sigma_m=0.5, static_movers_used=5, revisit_s=3.0, standoff_km=100.0,
)
ALL_MODES = ["no_bias", "ignore", "bias_comp", "surveyed", "non_surveyed", "tracks",
             "surveyed+non_surveyed", "surveyed+tracks", "non_surveyed+tracks",
             "surveyed+non_surveyed+tracks"]
ESTIMATING = [m for m in ALL_MODES if m not in ("no_bias", "ignore", "bias_comp")]
CHECKED_TAGS = ("div", "p", "ul", "h4")
BLOCK_TAGS = ("div", "ul", "h4", "p")  # may not sit inside a <p> (a browser would close it)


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


def with_values(**changes) -> dict:
    return {**PAPER_VALUES, **changes}


def test_tag_checker_catches_unbalanced_and_misnested_tags():
    """The checker used below is not vacuous."""
    assert parse("<div><p>a</p><ul><li>b</li></ul></div>").errors == []
    assert parse("<div><p>a</div></p>").errors
    assert parse("<p>a<div>b</div></p>").errors
    assert parse("<h4>a").stack == ["h4"]


def test_mode_list_is_the_six_and_the_canonical_unions():
    assert sorted(TEACHING_MODES) == sorted(ALL_MODES)


@pytest.mark.parametrize("mode", ALL_MODES)
def test_every_mode_gives_balanced_html_with_all_sections(mode):
    fragment = teaching_html(mode, PAPER_VALUES)
    checker = parse(fragment)
    assert checker.errors == [] and checker.stack == [], (checker.errors, checker.stack)
    assert [h.strip() for h in checker.headings] == list(SECTION_TITLES)
    assert SECTION_TITLES == ("1. Measurement model with biases",
                              "2. Bias dynamics (Ornstein-Uhlenbeck)", "3. Bias update",
                              "4. What to look for in the plot")
    assert not re.search(r"<\s*/?\s*(html|body|head)\b", fragment, re.I)
    text = text_of(fragment)
    assert mode in text
    assert "900-1000 s" in text
    assert "dashboard's table beside the paper's" in text


@pytest.mark.parametrize("bad", ["", "bias", "No_bias", "tracks+surveyed", "tracks+tracks",
                                 "surveyed+ignore", "surveyed+", None])
def test_unknown_mode_raises_naming_it_and_the_allowed_names(bad):
    with pytest.raises(ValueError) as info:
        teaching_html(bad, PAPER_VALUES)
    message = str(info.value)
    assert repr(bad) in message
    for name in ("no_bias", "ignore", "bias_comp", "surveyed", "non_surveyed", "tracks",
                 "surveyed+tracks"):
        assert name in message


def test_non_canonical_union_suggests_the_canonical_spelling():
    with pytest.raises(ValueError, match=r"did you mean 'surveyed\+tracks'"):
        teaching_html("tracks+surveyed", PAPER_VALUES)


@pytest.mark.parametrize("key", VALUE_KEYS)
def test_missing_key_raises_naming_it(key):
    assert len(VALUE_KEYS) == 13
    values = dict(PAPER_VALUES)
    del values[key]
    with pytest.raises(ValueError, match=re.escape(repr(key))):
        teaching_html("surveyed", values)


@pytest.mark.parametrize("key, bad", [("azimuth_tau_s", 0.0), ("revisit_s", -3.0),
                                      ("range_sigma_m", float("nan")), ("standoff_km", "100"),
                                      ("static_movers_used", 2.5), ("survey_sigma_m", -0.1)])
def test_bad_value_raises_naming_the_key(key, bad):
    with pytest.raises(ValueError, match=re.escape(repr(key))):
        teaching_html("surveyed", with_values(**{key: bad}))


def test_transition_follows_tau_and_revisit():
    """exp(-3/300) = 0.99005 -> 0.9900; range 0.9940, platform 0.9753 (module docstring)."""
    text = text_of(teaching_html("surveyed", PAPER_VALUES))
    assert "F = 0.9900" in text and "F = 0.9940" in text and "F = 0.9753" in text
    assert "step σ = 0.281 mrad" in text
    slower = text_of(teaching_html("surveyed", with_values(azimuth_tau_s=600.0)))
    assert "F = 0.9950" in slower and "F = 0.9900" not in slower
    # revisit 6 s: exp(-6/300) = 0.980199 -> 0.9802
    assert "F = 0.9802" in text_of(teaching_html("surveyed", with_values(revisit_s=6.0)))


def test_ground_displacement_follows_azimuth_sigma_and_standoff():
    """2 mrad x 100 km = 200 m, 4 mrad x 100 km = 400 m; 2 mrad x 50 km = 100 m."""
    pattern = r"azimuth bias: ([\d.]+) mrad × ([\d.]+) km ≈ ([\d.]+) m across"
    found = re.search(pattern, text_of(teaching_html("ignore", PAPER_VALUES)))
    assert found and found.groups() == ("2.0", "100", "200")
    found = re.search(pattern, text_of(teaching_html("ignore", with_values(azimuth_sigma_mrad=4.0))))
    assert found and found.groups() == ("4.0", "100", "400")
    found = re.search(pattern, text_of(teaching_html("ignore", with_values(standoff_km=50.0))))
    assert found and found.groups() == ("2.0", "50", "100")
    # the white error stays at noise_azimuth_sigma_mrad x standoff: 2 x 100 = 200 m
    assert "2.0 mrad × 100 km ≈ 200 m, fresh" in text_of(
        teaching_html("ignore", with_values(azimuth_sigma_mrad=4.0)))


def test_bias_comp_shows_the_inflated_sigmas():
    text = text_of(teaching_html("bias_comp", PAPER_VALUES))
    assert "≈ 8.85 m" in text and "≈ 2.83 mrad" in text
    assert "blockdiag" not in text
    # range bias 0: sqrt(36 + 0 + 6.25) = 6.50 m
    assert "≈ 6.5 m" in text_of(teaching_html("bias_comp", with_values(range_sigma_m=0.0)))


@pytest.mark.parametrize("mode", ESTIMATING)
def test_estimating_modes_explain_the_compound_update(mode):
    text = text_of(teaching_html(mode, PAPER_VALUES))
    assert "S = Hb Pb Hbᵀ + blockdiag(Hf Pf Hfᵀ + R)" in text
    assert "overconfident" in text
    assert ("surveyed locations" in text) == ("surveyed" in mode.split("+"))
    assert ("moving-target tracks (three" in text) == ("tracks" in mode)
    if "+" in mode:
        assert "at least as good as its best member" in text


@pytest.mark.parametrize("mode", ["no_bias", "ignore", "bias_comp"])
def test_non_estimating_modes_have_no_compound_update(mode):
    assert "blockdiag" not in text_of(teaching_html(mode, PAPER_VALUES))


def test_fiducial_text_follows_the_settings():
    text = text_of(teaching_html("surveyed", with_values(static_movers_used=3, survey_sigma_m=1.5)))
    assert "the first 3 static movers at their surveyed locations" in text
    assert "(1.5 m)² I" in text
    none = text_of(teaching_html("non_surveyed", with_values(static_movers_used=0)))
    assert "static_movers_used = 0" in none


@pytest.mark.parametrize("mode, expected", [
    ("no_bias", "≈ 2 m RMS HTLE"), ("bias_comp", "≈ 8 m RMS HTLE"),
    ("surveyed", "surveyed ≈ 2 m"), ("non_surveyed", "non-surveyed ≈ 5 m"),
    ("tracks", "no statistically significant gain over bias comp"),
    ("surveyed+tracks", "best member (surveyed ≈ 2 m)"),
    ("non_surveyed+tracks", "best member (non-surveyed ≈ 5 m)"),
])
def test_plot_section_quotes_the_papers_figure4(mode, expected):
    plot_section = text_of(teaching_html(mode, PAPER_VALUES)).split(SECTION_TITLES[3])[1]
    assert expected in plot_section
