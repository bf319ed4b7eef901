"""The dashboard's report (app/report.py): the bytes of a View's report, with the teaching text
taken from the Teaching panel's HTML as text, and a file name safe for any scenario name."""
import html
import re
from html.parser import HTMLParser

import pytest

from app import report
from app.teaching import teaching_html
from app.view import Request, make_view
from core import api

HOSTILE = "<script>alert(1)</script>"


@pytest.fixture(scope="module")
def view():
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"scenario.name": HOSTILE + "/../x"})
    req = Request(base=scn, overrides=(), modes=("no_bias", "non_surveyed"), focus="non_surveyed", runs=2, seed=1)
    return make_view(req, api.run(scn, req.modes, runs=2, seed=1), computed_s=0.0)


# shaped as app.teaching's fragments (_h4, _p, _eq, _ul)
FRAGMENT = ('<div style="font-size:13px"><p style="margin:3px 0"><b>Mode <code>surveyed</code></b>: bias EKF.</p>'
            '<h4 style="margin:10px 0 4px 0">3. Bias update</h4>'
            '<div style="font-family:monospace;font-size:12px">S = H<sub>b</sub> P<sub>b</sub> H<sub>b</sub>ᵀ + R'
            '<br>F = e<sup>−Δt/τ</sup></div>'
            '<ul style="margin:2px 0"><li><b>range</b> r<sub>b</sub>: σ = 6 m</li><li>second &lt;item&gt;</li></ul>'
            '</div>')
FRAGMENT_MD = ("**Mode `surveyed`**: bias EKF.\n\n#### 3. Bias update\n\n"
               "```\nS = H_b P_b H_bᵀ + R\nF = e^{−Δt/τ}\n```\n\n"
               "- **range** r_b: σ = 6 m\n- second <item>")


def test_teaching_markdown_keeps_the_panels_blocks():
    """Headings, fenced equations (lines kept), list items and inline marks of a fragment
    shaped as app.teaching's come out as the markdown the report renders; on the panel's
    real text, every heading of it becomes a markdown heading and no tag is left."""
    assert report.teaching_markdown(FRAGMENT) == FRAGMENT_MD
    fragment = teaching_html("non_surveyed", api.load_scenario(api.DEFAULT_SCENARIO))
    md = report.teaching_markdown(fragment)
    titles = re.findall(r"<h4[^>]*>(.*?)</h4>", fragment)
    assert titles and all(f"\n#### {html.unescape(t)}\n" in md for t in titles)
    assert not re.search(r"</?[a-z][a-z0-9]*[ >/]", md)


def test_report_of_a_view_holds_the_teaching_as_text(view):
    md = report.teaching_markdown(FRAGMENT) + f"\n\n{HOSTILE}"
    data = report.report_html(view, md)
    text = data.decode("utf-8")
    tags = []

    class Tags(HTMLParser):
        def handle_starttag(self, tag, attrs):
            tags.append(tag)

    Tags().feed(text)
    assert "script" not in tags and HOSTILE not in text
    assert "<h2>Teaching</h2>" in text and "<h4>3. Bias update</h4>" in text
    assert "<pre>S = H_b P_b H_bᵀ + R\nF = e^{−Δt/τ}</pre>" in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    # the figures of the view's footprint mode (View.footprint_mode: its focus)
    assert "sensor biases of run 0, non_surveyed:" in text and "(their roles in non_surveyed)" in text
    assert tags.count("img") == 4


def test_file_name_is_safe(view):
    name = report.report_file_name(view)
    assert name == "gmti-bias-report-script-alert-1-script-x-2runs.html"
