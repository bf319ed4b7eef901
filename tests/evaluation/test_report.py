"""The shareable HTML report (core/evaluation/report.py): a page the stdlib's html.parser reads
as balanced HTML, whose table holds ``Results.summary()``'s figures, whose images are PNG
data and nothing else, and where untrusted text (the scenario's name, the caller's sections)
appears only as text."""
import base64
import datetime as dt
import io
from html.parser import HTMLParser

import numpy as np
import pytest

from core import api
from core.evaluation import report

HOSTILE = "<script>alert(1)</script>"
HOSTILE_IMG = '<img src=x onerror="alert(2)">'
VOID = {"meta", "img", "br", "hr", "link", "input"}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"  # the PNG specification, section 5.2


class Page(HTMLParser):
    """Tags, tables (rows of cell texts per table class), images and text of a page; records
    every close tag that does not close the innermost open element."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.tags, self.attrs, self.stack, self.misnested = [], [], [], []
        self.tables: dict[str, list[list[str]]] = {}
        self.images: list[str] = []
        self.text: list[str] = []
        self._table = self._cell = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs.extend(attrs)
        a = dict(attrs)
        if tag not in VOID:
            self.stack.append(tag)
        if tag == "table":
            self._table = a.get("class", "")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(a.get("src", ""))

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.misnested.append((tag, list(self.stack[-3:])))
        else:
            self.stack.pop()
        if tag in ("td", "th") and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope="module")
def res():
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"scenario.name": HOSTILE})
    return api.run(scn, ["no_bias", "bias_comp", "surveyed", "non_surveyed"], runs=3, seed=2)


@pytest.fixture(scope="module")
def html_text(res):
    teaching = f"# {HOSTILE}\n\nThe gain {HOSTILE_IMG} K = P H' S^-1.\n\n- item {HOSTILE}\n- `code` **bold**"
    return api.report_html(res, [(f"Teaching {HOSTILE}", teaching)])


@pytest.fixture(scope="module")
def page(html_text):
    return Page(html_text)


def test_the_page_is_balanced_html(page):
    assert page.tags[:3] == ["html", "head", "meta"]
    assert page.misnested == [] and page.stack == []
    assert {"table", "img", "pre", "h1"} <= set(page.tags)


def test_the_table_holds_the_summary(res, page):
    """Every row of Results.summary() is a row of the table: mode, target, and the RMS HTLE
    and its interval with two decimals (the report's stated format; "–" for NaN)."""
    rows = page.tables["summary"]
    head, body = rows[0], rows[1:]
    assert head[:5] == ["mode", "target", "RMS HTLE (m)", "95% lo (m)", "95% hi (m)"]
    summary = res.summary()
    assert len(body) == len(summary)

    def two(v):
        return f"{v:.2f}" if np.isfinite(v) else "–"

    for cells, (_, row) in zip(body, summary.iterrows(), strict=True):
        assert cells[:5] == [row["mode"], row["target"], two(row["rms_htle_m"]), two(row["rms_htle_lo_m"]),
                             two(row["rms_htle_hi_m"])]
        assert cells[head.index("bound PCRLB (m)")] == two(row["pcrlb_m"])
    agg = summary[summary["target"] == "all_movers"].set_index("mode")
    surveyed = next(c for c in body if c[:2] == ["surveyed", "all_movers"])
    assert surveyed[head.index("bias NEES in band")] == f"{100 * agg.loc['surveyed', 'bias_nees_in_band']:.0f} %"
    assert "purity" not in head  # constant under the oracle: not shown


def test_rankings_follow_rank_modes(res, html_text):
    """One line per adjacent pair of the aggregate's ordering, resolved exactly when
    Results.rank_modes says so."""
    values = {m: res.mean_rms_htle(m) for m in res.mode_names}
    order = sorted(values, key=values.get)
    section = html_text.split("<h4>all_movers: ")[1].split("</ul>")[0]
    assert section.startswith(" &lt; ".join(order))
    lines = section.split("<li>")[1:]
    assert len(lines) == len(order) - 1
    for (a, b), line in zip(zip(order, order[1:], strict=False), lines, strict=True):
        r = res.rank_modes(a, b)
        assert ('class="resolved"' in line) == r.resolved, line
        assert f"{r.difference_m:+.2f} m" in line


def test_images_are_png_data_and_nothing_is_fetched(page):
    assert len(page.images) == 4  # HTLE, biases, NEES, map
    for src in page.images:
        head, _, data = src.partition(",")
        assert head == "data:image/png;base64"
        png = base64.b64decode(data, validate=True)
        assert png.startswith(PNG_SIGNATURE)
        from PIL import Image

        w, h = Image.open(io.BytesIO(png)).size
        assert w >= 500 and h >= 300
    assert not {"script", "link", "iframe", "object", "embed", "a"} & set(page.tags)
    for name, value in page.attrs:
        assert not name.startswith("on"), name
        assert "http:" not in (value or "") and "https:" not in (value or ""), (name, value)


def test_untrusted_text_is_only_text(page, html_text):
    """The scenario's name and the caller's section come out as text, never as tags."""
    assert HOSTILE not in html_text and HOSTILE_IMG not in html_text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html_text
    text = "".join(page.text)
    assert f"GMTI bias estimation report: {HOSTILE}" in text  # title and heading
    assert f"Teaching {HOSTILE}" in text and HOSTILE_IMG in text
    assert page.tags.count("img") == 4  # no image from the text
    assert "<code>code</code> <strong>bold</strong>" in html_text  # the markup the renderer adds


def test_settings_are_the_scenario_as_toml(res, page):
    """The <pre> of the settings reads back as the scenario."""
    toml = next(t for t in page.text if "[scenario]" in t)
    assert api.parse_scenario_text(toml) == res.scenario


@pytest.mark.parametrize("text, expected", [
    ("one\ntwo\n\nthree", "<p>one two</p>\n<p>three</p>"),
    ("#### Four\n# One", "<h4>Four</h4>\n<h3>One</h3>"),
    ("- a\n- b <i>\n\n1. x\n2) y", "<ul><li>a</li><li>b &lt;i&gt;</li></ul>\n<ol><li>x</li><li>y</li></ol>"),
    ("## Gain\n```\nK = P H' <S>\n```", "<h3>Gain</h3>\n<pre>K = P H&#x27; &lt;S&gt;</pre>"),
    ("a `<b>` **c**", "<p>a <code>&lt;b&gt;</code> <strong>c</strong></p>"),
])
def test_text_html_renders_the_simple_blocks(text, expected):
    assert report.text_html(text) == expected


def test_a_result_without_estimator_and_the_writers(tmp_path):
    """With no estimating mode the bias figure and the observability say so; path, binary and
    text buffers get the same page (the date fixed), and the size is what write_report says."""
    res = api.run(api.load_scenario(api.DEFAULT_SCENARIO), ["no_bias", "bias_comp"], runs=2, seed=1)
    now = dt.datetime(2024, 1, 2, 3, 4, tzinfo=dt.UTC)
    path = tmp_path / "r.html"
    n = report.write_report(res, path, now=now)
    assert path.stat().st_size == n
    text = path.read_text("utf-8")
    assert "No mode estimates the biases." in text and "written 2024-01-02 03:04 UTC" in text
    assert len(Page(text).images) == 4
    binary, textual = io.BytesIO(), io.StringIO()
    report.write_report(res, binary, now=now)
    report.write_report(res, textual, now=now)
    assert binary.getvalue() == path.read_bytes() and textual.getvalue() == text
    assert n < 1_000_000  # the size the module's docstring states: well under a megabyte


@pytest.mark.parametrize("sections, error", [
    ([("title",)], TypeError), ([("title", 3)], TypeError), ([("t", "x")] * 21, ValueError),
])
def test_bad_sections_are_refused(sections, error):
    with pytest.raises(error):
        report._checked_sections(sections)
