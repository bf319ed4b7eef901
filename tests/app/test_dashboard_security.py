"""Untrusted uploads (issue 9): what an upload carries is shown as text in every page, every
upload error is one line naming the file, oversized files are refused at once, and ``serve``
fails at once on an address it cannot listen on.

The first tests need no browser. The browser tests (headless Chromium through playwright, two
separate browser contexts on one server) are skipped with an install hint where Chromium or
playwright is missing, except under CI=true, where that is a failure.
"""
import html
import socket
import time

import pytest

viser = pytest.importorskip("viser")

from app import browser as br
from app.cli import main as cli_main
from app.dashboard import MAX_UPLOAD_BYTES, HostError, check_host, serve
from app.text import html_text, md_text, one_line
from core import api
from dashboards import running_dashboard

RUNS = 2
PAPER = api.DEFAULT_SCENARIO.read_text()

# HTML that would insert an element (id pwn*) and run a script setting window.__pwned
EVIL_FILE = "<img id=pwnf src=x onerror=window.__pwned=1>.toml"
EVIL_KEY = "<iframe id=pwnk srcdoc='<script>parent.__pwned=1</script>'></iframe>"
EVIL_VALUE = "<img id=pwnv src=x onerror=window.__pwned=1>**b**"  # core cuts a value at ~60 characters
EVIL_LINKS = "<a id=pwna href='javascript:window.__pwned=1'>pwnlink</a> [pwnmd](javascript:window.__pwned=1)"
EVIL_NAME = "<img id=pwn{} src=x onerror=window.__pwned=1>{}"
NASTY = [EVIL_FILE, EVIL_KEY, EVIL_VALUE, EVIL_LINKS, "a|b*c_d`e`\n# title\r\n- item\x00\u202edone",
         "&lt;img src=x&gt; & \\ ' \"", "x" * 5000, "<script>alert(1)</script>", "[x](javascript:alert(1))"]


def evil_key_toml() -> bytes:
    return PAPER.replace("[bias]\n", f'[bias]\n"{EVIL_KEY}" = 1\n', 1).encode()


def evil_value_toml() -> bytes:
    text = PAPER.replace('association = "oracle"', f'association = "{EVIL_VALUE}"')
    assert text != PAPER
    return text.encode()


def evil_names_toml() -> bytes:
    """A valid scenario whose scenario, sensor, mover and static-mover names hold HTML."""
    from core.scenario import parse_scenario, scenario_to_dict

    d = scenario_to_dict(api.load_scenario(api.DEFAULT_SCENARIO))
    d["scenario"]["name"] = EVIL_NAME.format("n", "scenario")
    d["scenario"]["description"] = EVIL_NAME.format("d", "description")
    d["sensors"][0]["name"] = EVIL_NAME.format("s", "sensor")
    d["targets"][-1]["name"] = EVIL_NAME.format("t", "mover")
    d["static_movers"][0]["name"] = EVIL_NAME.format("m", "static")
    return api.scenario_to_toml(parse_scenario(d, "evil")).encode()


@pytest.fixture(scope="module")
def dash():
    with running_dashboard(RUNS, 1) as d:
        yield d


def assert_one_line_error(d, filename=None):
    content = d.status.error_box.content
    assert d.status.error_box.visible and d.status.error
    assert "\n" not in content and "\n" not in d.status.error
    assert "Traceback" not in content and len(d.status.error) <= 400
    assert "<img" not in content and "<iframe" not in content and "<script" not in content
    if filename is not None:
        assert md_text(one_line(filename, 80)) in content
        assert one_line(filename, 80) in d.status.error


# ------------------------------------------------------------------ without a browser

@pytest.mark.parametrize("text", NASTY)
def test_escaping_helpers_leave_only_text(text):
    markdown_it = pytest.importorskip("markdown_it")
    plain = one_line(text, None)
    assert "\n" not in plain and "\r" not in plain and "\x00" not in plain and "\u202e" not in plain
    assert len(one_line(text, 80)) <= 80
    # HTML: no tag, and the browser shows the text itself
    out = html_text(text)
    assert "<" not in out and ">" not in out and html.unescape(out) == plain
    # markdown with raw HTML enabled, as viser renders it: one paragraph of the text itself
    md = md_text(text)
    assert "<" not in md and "\n" not in md
    gfm = markdown_it.MarkdownIt("commonmark", {"html": True}).enable(["table", "strikethrough"])
    rendered = gfm.render(md)
    assert rendered.startswith("<p>") and rendered.endswith("</p>\n")
    inner = rendered[3:-5]
    assert "<" not in inner.replace("&lt;", ""), rendered  # no element: no link, emphasis, code, ...
    assert html.unescape(inner) == plain
    # inside a table cell the text stays in its cell
    table = gfm.render(f"| a | b |\n|---|---|\n| {md} | z |\n")
    assert table.count("<td>") == 2 and "<td>z</td>" in table


@pytest.mark.parametrize("name, content", [
    ("nested.toml", ("a = " + "{b = " * 500 + "1" + "}" * 500).encode()),
    ("garbage.bin", bytes(range(256)) * 64),
    ("latin1.toml", "[scenario]\nname = 'caf\xe9'\n".encode("latin-1")),
    ("nul.toml", b"[bias]\x00\x00\nrange = \x00"),
    ("huge.toml", b"#" * (60 * 2**20)),
    (EVIL_FILE, evil_key_toml()),
    (EVIL_FILE, evil_value_toml()),
    ("x" * 300 + ".toml", b"[bias\n"),
    ("two\nlines.toml", b"[bias\n"),
], ids=["nested-500", "binary", "non-utf8", "nul", "60MB", "html-key", "html-value", "long-name", "newline-name"])
def test_a_bad_upload_is_refused_in_one_line_naming_the_file(dash, name, content):
    before, shown = (dash.base, dash.controls.overrides(), dash.scenario.dropdown.options), dash.view
    t0 = time.perf_counter()
    assert dash.scenario.load_uploaded(name, content) is False
    assert time.perf_counter() - t0 < 5.0
    assert_one_line_error(dash, name)
    assert dash.status.error.startswith("Upload refused: ")
    if len(content) > MAX_UPLOAD_BYTES:
        assert "60.0 MiB" in dash.status.error and "4.0 MiB limit" in dash.status.error
    assert (dash.base, dash.controls.overrides(), dash.scenario.dropdown.options) == before
    assert dash.view is shown and dash.worker.idle  # no new result, none computing


def test_terrain_file_errors_and_any_exception_are_shown(dash, tmp_path, monkeypatch):
    pytest.importorskip("rasterio")
    junk = tmp_path / "junk.tif"
    junk.write_bytes(bytes(range(256)) * 8)
    text = PAPER.replace('source = "synthetic"\npath = ""', f'source = "file"\npath = "{junk}"')
    assert text != PAPER
    assert dash.scenario.load_uploaded("terrain.toml", text.encode()) is False
    assert_one_line_error(dash, "terrain.toml")
    # an upload may not point at the server's files outside scenarios/: refused before the
    # file is opened, with the same message whether it exists or not (nothing to probe)
    assert "terrain.path: must name a file inside the scenarios folder" in dash.status.error
    first = dash.status.error
    missing = PAPER.replace('source = "synthetic"\npath = ""', f'source = "file"\npath = "{tmp_path / "none.tif"}"')
    assert dash.scenario.load_uploaded("terrain.toml", missing.encode()) is False
    assert dash.status.error == first

    def boom(*a, **k):
        raise MemoryError

    monkeypatch.setattr(api, "parse_scenario_text", boom)
    assert dash.scenario.load_uploaded("memory.toml", b"x = 1") is False
    assert_one_line_error(dash, "memory.toml")
    assert "MemoryError" in dash.status.error


def test_a_compute_error_is_one_escaped_line(dash):
    tb = 'Traceback (most recent call last):\n  File "x.py", line 1\nRuntimeError'
    dash._on_error(0, None, RuntimeError(f"first line\n{EVIL_VALUE}\nthird line"), tb)
    assert_one_line_error(dash)
    assert dash.status.error.startswith("RuntimeError: first line")
    dash._on_error(0, None, MemoryError(), tb)
    assert dash.status.error == "MemoryError"
    dash.status.clear_error()


def test_an_uploaded_scenario_can_be_chosen_again(dash):
    text = PAPER.replace("range_sigma_m = 6.0\nrange_tau_s", "range_sigma_m = 9.0\nrange_tau_s")
    assert dash.scenario.load_uploaded("nine.toml", text.encode())
    assert dash.worker.wait_idle(120)
    dash.scenario.dropdown.value = "paper_eds1.toml"
    assert dash.worker.wait_idle(120)
    dash.scenario.dropdown.value = "uploaded: nine.toml"  # no file behind it: kept as parsed
    assert dash.worker.wait_idle(120)
    assert dash.status.error is None and dash.view.results.scenario.bias.range_sigma_m == 9.0
    dash.scenario.dropdown.value = "paper_eds1.toml"
    assert dash.worker.wait_idle(120)


def test_the_websocket_upload_is_refused_at_its_first_message(dash):
    """Driven with viser's own messages (no chromium): an upload declared over the limit opens no
    transfer (its parts are dropped as they come); one that understates its size is dropped at
    the part that passes the limit."""
    from viser import _messages

    ws, gui = dash.server._websock_server, dash.server.gui
    uid = br.uuid_of(dash.scenario.upload)
    states = gui._current_file_upload_states

    def send(msg):
        for cb in list(ws._incoming_handlers[type(msg)]):
            cb(12345, msg)  # no such client: only the error box answers

    def refusal_shown():
        deadline = time.time() + 5
        while dash.status.error is None and time.time() < deadline:
            time.sleep(0.02)
        return dash.status.error

    dash.status.clear_error()
    send(_messages.FileTransferStartUpload(uid, "big", "big.toml", "text/plain", 120, 60 * 2**20))
    assert "big" not in states  # no transfer opened: viser holds nothing of it
    send(_messages.FileTransferPart(uid, "big", 0, b"#" * 2**19))
    assert "big" not in states
    assert "big.toml: 60.0 MiB is over the 4.0 MiB limit" in refusal_shown()

    dash.status.clear_error()
    send(_messages.FileTransferStartUpload(uid, "liar", "liar.toml", "text/plain", 20, 1000))
    assert "liar" in states
    for i in range(8):  # 8 x 512 KiB = the limit: still buffered
        send(_messages.FileTransferPart(uid, "liar", i, b"#" * 2**19))
    assert "liar" in states and dash.status.error is None
    send(_messages.FileTransferPart(uid, "liar", 8, b"#" * 2**19))
    assert "liar" not in states
    assert "liar.toml: 4.5 MiB is over the 4.0 MiB limit" in refusal_shown()


def test_serve_fails_at_once_on_an_address_it_cannot_bind(capsys):
    for host in ("999.1.1.1", "192.0.2.1"):  # not an address; a documentation address, not ours
        t0 = time.perf_counter()
        assert cli_main(["serve", "--host", host, "--runs", "1"]) == 2
        assert time.perf_counter() - t0 < 5.0
        out, err = capsys.readouterr()
        assert out == ""
        assert err.startswith(f"gmti-bias: error: --host {host}: cannot bind (") and err.count("\n") == 1
    check_host("127.0.0.1")
    check_host("localhost")
    with pytest.raises(HostError):
        check_host("no-such-host.invalid")


def test_serve_still_takes_the_next_port_when_its_port_is_busy(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        server, d = serve(host="127.0.0.1", port=port, runs=1, block=False)
        try:
            assert server.get_port() != port and server.get_host() == "127.0.0.1"
            assert f"http://127.0.0.1:{server.get_port()}" in capsys.readouterr().out
        finally:
            d.close()
            server.stop()


# ------------------------------------------------------------------ in two browsers

WATCH = """
window.__inserted = [];
new MutationObserver(ms => ms.forEach(m => m.addedNodes.forEach(n => {
  if (n.nodeType !== 1) return;
  const hit = e => e.matches('[id^=pwn], iframe') && window.__inserted.push(e.outerHTML);
  hit(n); n.querySelectorAll('[id^=pwn], iframe').forEach(hit);
}))).observe(document, {childList: true, subtree: true});
"""
INSPECT = """() => ({
  pwned: typeof window.__pwned,
  inserted: window.__inserted,
  now: [...document.querySelectorAll('[id^=pwn], iframe')].map(e => e.outerHTML),
  links: [...document.querySelectorAll('a')].filter(a => /pwn/.test(a.textContent)
           || /^\\s*javascript:/i.test(a.getAttribute('href') || '')).map(a => a.outerHTML),
})"""




@pytest.fixture(scope="module")
def pages(dash, chromium):
    """Two pages in two separate browser contexts (two users) on the module's server."""
    url = f"http://127.0.0.1:{dash.server.get_port()}"
    contexts, out = [], []
    for _ in range(2):
        ctx = chromium.new_context(viewport=br.VIEWPORT)
        ctx.add_init_script(WATCH)
        contexts.append(ctx)
        out.append(br.open_dashboard(ctx, url))
    for page in out:  # the legend (sensor names) lives in the Map folder
        page.get_by_text("Map", exact=True).first.click()
        page.get_by_text("surveyed fiducial").filter(visible=True).first.wait_for(timeout=30000)
    yield out
    for ctx in contexts:
        ctx.close()


def assert_nothing_ran(page):
    page.wait_for_timeout(300)  # an onerror / iframe load would have fired by now
    got = page.evaluate(INSPECT)
    assert got == {"pwned": "undefined", "inserted": [], "now": [], "links": []}, got


def upload_in_page(page, dash, name, content: bytes):
    page.locator(f'[id="file_upload_{br.uuid_of(dash.scenario.upload)}"]').set_input_files(
        files=[{"name": name, "mimeType": "text/plain", "buffer": content}])


def test_html_in_an_upload_stays_text_in_both_browsers(dash, pages, tmp_path):
    p1, p2 = pages
    base = dash.base
    for content, shown in ((evil_key_toml(), EVIL_KEY), (evil_value_toml(), EVIL_VALUE)):
        upload_in_page(p1, dash, EVIL_FILE, content)
        for page in pages:  # the message reaches both pages, as text
            page.get_by_text(shown).first.wait_for(timeout=30000)
            box = page.locator("span[style*='192, 57, 43']")  # the error box's text (viser gives it no id)
            assert "Upload refused: " + EVIL_FILE in box.inner_text()
            assert shown in box.inner_text()
            assert_nothing_ran(page)
        assert dash.base is base
        # the uploading page's notice says refused, not "File uploaded successfully"
        p1.locator(".mantine-Notification-root", has_text="Upload refused").first.wait_for(timeout=5000)
        assert p1.get_by_text("File uploaded successfully").count() == 0
    p1.screenshot(path=str(tmp_path / "html_upload_refused.png"))

    # a valid scenario whose names hold HTML: legend, dropdowns and labels show them as text
    shown = dash.view
    upload_in_page(p2, dash, EVIL_FILE, evil_names_toml())
    deadline = time.time() + 60
    while (dash.view is shown or not dash.worker.idle) and time.time() < deadline:
        time.sleep(0.05)
    assert dash.view is not shown and dash.status.error is None
    assert dash.view.results.scenario.info.name == EVIL_NAME.format("n", "scenario")
    assert dash.scenario.dropdown.value == "uploaded: " + EVIL_FILE
    sensor = EVIL_NAME.format("s", "sensor")
    assert html_text(sensor) in dash.map.legend.content
    for page in pages:
        page.get_by_text(sensor + " (grey: in turn").first.wait_for(timeout=30000)  # the legend
        page.locator(f'[id="{br.uuid_of(dash.results.htle_target)}"]').click()
        page.get_by_role("option", name=EVIL_NAME.format("t", "mover"), exact=True).wait_for(timeout=10000)
        page.keyboard.press("Escape")
        assert_nothing_ran(page)
    p2.screenshot(path=str(tmp_path / "html_names_accepted.png"))
    dash.scenario.dropdown.value = "paper_eds1.toml"
    assert dash.worker.wait_idle(120)


def test_a_60_mb_upload_is_refused_at_once_and_the_dashboard_goes_on(dash, pages, tmp_path):
    p1, p2 = pages
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(60 * 2**20)  # sparse: 60 MB of NUL bytes
    p1.locator(f'[id="file_upload_{br.uuid_of(dash.scenario.upload)}"]').set_input_files(str(big))
    for page in pages:  # within 10 s (a page's wait), however busy the machine
        page.get_by_text("big.toml: 60.0 MiB is over the 4.0 MiB limit").first.wait_for(timeout=10000)
    # refused at the first message, not after 60 MB: viser holds no transfer of it, and the
    # upload button never got the file (its value is the last accepted upload's)
    states = dash.server.gui._current_file_upload_states.values()
    assert not [s for s in states if s["filename"] == "big.toml"]
    assert dash.scenario.upload.value.name != "big.toml"
    p1.locator(".mantine-Notification-root", has_text="Upload refused").first.wait_for(timeout=10000)
    # viser's own success notice is replaced (the app sends the replacement up to 2.5 s late)
    deadline = time.perf_counter() + 5.0
    while p1.get_by_text("File uploaded successfully").count() and time.perf_counter() < deadline:
        time.sleep(0.1)
    assert p1.get_by_text("File uploaded successfully").count() == 0
    assert p1.locator(f'[id="{br.uuid_of(dash.scenario.upload)}"]').is_enabled()
    # the dashboard still answers a slider
    h = dash.controls.sliders["bias.range_sigma_m"]
    shown = dash.view
    before = br.plot_signature(p2, dash.results.htle_plot)
    box = br.slider_number_box(p1, h)
    box.fill("11")
    box.press("Enter")
    br.wait_plot_changed(p2, dash.results.htle_plot, before)
    assert dash.view is not shown and h.value == 11.0
    assert dash.view.results.scenario.bias.range_sigma_m == 11.0
    p1.screenshot(path=str(tmp_path / "big_upload_refused.png"))
    dash.apply_preset(("no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"), ("surveyed",))
    assert dash.worker.wait_idle(120)
