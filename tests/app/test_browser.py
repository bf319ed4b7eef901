"""The dashboard in a real browser: headless Chromium driven by Python playwright.

Skipped with an install hint where Chromium or playwright is missing, except under CI=true,
where that is a failure. Screenshots go to the test's temporary folder (pytest prints it).
"""
import os

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from app import browser as br
from app.dashboard import Dashboard
from core import api

REASON = br.missing_reason()
if REASON is not None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"browser tests under CI=true: {REASON}", pytrace=False)
    pytest.skip(f"browser tests skipped: {REASON}", allow_module_level=True)

from playwright.sync_api import sync_playwright

RUNS = 5  # the spread band of the focus mode shows from 5 runs


@pytest.fixture(scope="module")
def served():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    dash = Dashboard(server, runs=RUNS, seed=1)
    assert dash.worker.wait_idle(180)
    with sync_playwright() as p:
        b = br.launch(p)
        yield dash, f"http://127.0.0.1:{server.get_port()}", b
        b.close()
    dash.close()
    server.stop()


@pytest.fixture(scope="module")
def page(served):
    """One page for the module's tests (opening one takes 5-6 s on 2 cores); each test leaves
    the controls as it found them."""
    dash, url, b = served
    pg = br.open_dashboard(b, url)
    yield pg
    pg.close()


def test_page_shows_the_scene_and_the_htle_plot(served, page, tmp_path):
    dash, _, _ = served
    names = br.scene_node_names(page)
    for layer in ("/orbits/legs", "/orbits/turns", "/terrain/relief", "/truth/paths", "/static_movers",
                  "/aircraft", "/los", "/tracks/trails", "/tracks/heads", "/ellipses/tracks",
                  "/ellipses/bias_footprints"):
        assert layer in names, layer
    labels = br.plot_labels(page, dash.results.htle_plot)
    for mode in api.PAPER_MODES:
        assert mode in labels
    data = br.plot_data(page, dash.results.htle_plot)
    res = dash.view.results
    li = res.mode_names.index("surveyed")
    col = labels.index("surveyed")
    # the browser holds the facade's RMS curve (all movers) for the window
    t0, t1 = res.window()
    m = (res.times_s >= t0) & (res.times_s <= t1)
    expected = res.htle_rms_movers[m, li]
    assert len(data[col]) == expected.size
    assert abs(sum(v for v in data[col] if v is not None) - float(expected.sum())) < 1e-6 * expected.sum()
    page.screenshot(path=str(tmp_path / "dashboard.png"))
    assert (tmp_path / "dashboard.png").stat().st_size > 20000


def test_moving_a_bias_slider_in_the_page_changes_the_htle_plot(served, page, tmp_path):
    dash, _, _ = served
    h = dash.controls.sliders["bias.azimuth_sigma_mrad"]
    before = br.plot_signature(page, dash.results.htle_plot)
    box = br.slider_number_box(page, h)
    box.fill("5")
    box.press("Enter")
    br.wait_plot_changed(page, dash.results.htle_plot, before)
    assert h.value == 5.0
    assert dash.view.results.scenario.bias.azimuth_sigma_rad == pytest.approx(0.005)
    page.screenshot(path=str(tmp_path / "after_slider.png"))
    box.fill("2")
    box.press("Enter")
    assert dash.worker.wait_idle(120)


def test_one_click_moves_between_the_fiducial_setups(served, page, tmp_path):
    """The fiducial control is one dropdown: one choice, one request, one computation."""
    dash, _, _ = served
    assert dash.worker.wait_idle(120)
    before = dash.worker.submitted
    page.locator(f'[id="{br.uuid_of(dash.controls.fiducials)}"]').click()
    page.get_by_role("option", name="non-surveyed static movers", exact=True).click()
    page.wait_for_function(
        "(id) => window.__viserTestpoints.uplots[id].chart.series"
        ".some(s => (s.label || '').startsWith('non_surveyed'))",
        arg=br.uuid_of(dash.results.htle_plot), timeout=60000)
    assert dash.worker.wait_idle(120)
    assert dash.worker.submitted == before + 1
    assert dash.controls.focus_mode() == "non_surveyed"
    assert dash.view.request.focus == "non_surveyed"
    page.screenshot(path=str(tmp_path / "non_surveyed.png"))
    dash.controls.fiducials.value = "surveyed static movers"
    assert dash.worker.wait_idle(120)


def test_the_report_downloads_as_a_file_that_holds_the_table(served, page, tmp_path):
    dash, _, _ = served
    assert dash.worker.wait_idle(120)
    page.get_by_role("button", name="Download report (HTML)", exact=True).click()
    link = page.locator("a[download$='.html']")  # viser offers a finished download as a link in a notice
    link.wait_for(timeout=60000)
    with page.expect_download(timeout=30000) as dl:
        link.click()
    path = tmp_path / "report.html"
    dl.value.save_as(path)
    html = path.read_text(encoding="utf-8")
    res = dash.view.results
    row = res.summary().query("mode == 'surveyed' and target == 'all_movers'").iloc[0]
    assert "<table" in html and f"{row.rms_htle_m:.2f}" in html
    _, _, b = served
    other = b.new_page()  # the file opens without the server
    other.goto(path.as_uri())
    assert other.locator("table").count() >= 1
    other.screenshot(path=str(tmp_path / "report.png"), full_page=False)
    other.close()


def test_the_story_steps_set_controls_camera_and_caption_from_the_page(served, page, tmp_path):
    """next / back in the page: each step sets the fiducials, the curves and the camera, and its
    caption quotes the summary's figure (core's number, formatted as the caption does)."""
    import time

    from app.panels.story import STEPS

    dash, _, _ = served
    assert dash.worker.wait_idle(120)
    page.get_by_text("Story: the paper's Figure 4", exact=True).click()  # open the folder
    nxt = page.get_by_role("button", name="next ▶", exact=True)
    for i in range(4):  # no bias, biases ignored, inflated noise, surveyed
        nxt.click()
        deadline = time.time() + 120
        while time.time() < deadline and (dash.story.index != i or not dash.worker.idle
                                          or dash.view.request.focus != STEPS[i].fiducials):
            time.sleep(0.05)
        assert dash.worker.wait_idle(120)
        step = STEPS[i]
        assert dash.controls.focus_mode() == step.fiducials
        res = dash.view.results
        row = res.summary().query("mode == @step.quoted and target == 'all_movers'").iloc[0]
        page.get_by_text(f"{row.rms_htle_m:.2f} m", exact=False).first.wait_for(timeout=30000)
        client = next(iter(dash.server.get_clients().values()))
        pose = dash.map.pose_for(client, step.camera)
        deadline = time.time() + 20
        while time.time() < deadline and not np.allclose(client.camera.look_at, pose.look_at_km, atol=1e-3):
            time.sleep(0.05)
        assert np.allclose(client.camera.look_at, pose.look_at_km, atol=1e-3), (i, step.camera)
        if i == 0:
            page.screenshot(path=str(tmp_path / "story_step1.png"))
    page.screenshot(path=str(tmp_path / "story_step4.png"))
    dash.apply_preset(api.PAPER_MODES, ("surveyed",))
    assert dash.worker.wait_idle(120)


def test_a_broken_upload_shows_the_error_in_the_page(served, page, tmp_path):
    dash, _, _ = served
    base = dash.base
    text = api.DEFAULT_SCENARIO.read_text().replace("range_tau_s = 500.0", "range_tau_s = -5.0")
    page.locator(f'[id="file_upload_{br.uuid_of(dash.scenario.upload)}"]').set_input_files(
        files=[{"name": "broken.toml", "mimeType": "text/plain", "buffer": text.encode()}])
    page.get_by_text("Upload refused").first.wait_for(timeout=30000)  # the notice and the status line
    assert page.get_by_text("bias.range_tau_s").count() >= 1
    assert dash.base is base
    page.wait_for_timeout(3000)  # the replacement notices are sent within 2.5 s of the refusal
    assert page.get_by_text("File uploaded successfully").count() == 0  # only the error, no success notice
    assert page.get_by_text("Upload refused").count() >= 1
    page.screenshot(path=str(tmp_path / "upload_error.png"))


def test_two_browsers_and_one_closing_mid_computation(served, tmp_path):
    dash, url, b = served
    p1, p2 = br.open_dashboard(b, url), br.open_dashboard(b, url)
    h = dash.controls.sliders["bias.range_sigma_m"]
    before = br.plot_signature(p2, dash.results.htle_plot)
    box = br.slider_number_box(p1, h)
    box.fill("14")
    box.press("Enter")
    p1.close()  # gone while the worker computes
    br.wait_plot_changed(p2, dash.results.htle_plot, before)
    assert dash.view.results.scenario.bias.range_sigma_m == 14.0
    assert dash.status.error is None
    p2.screenshot(path=str(tmp_path / "second_browser.png"))
    box = br.slider_number_box(p2, h)
    box.fill("6")
    box.press("Enter")
    assert dash.worker.wait_idle(120)
    p2.close()


def screen_point(client, point_km, box) -> tuple[float, float]:
    """Where a scene point (km) is drawn in the page: the pinhole projection of the camera the
    browser reports (position, look-at, up, vertical fov, aspect) onto the canvas' box."""
    import math

    cam = client.camera
    pos, look, up = (np.asarray(v, float) for v in (cam.position, cam.look_at, cam.up_direction))
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    v = np.asarray(point_km, float) - pos
    z, t = v @ f, math.tan(cam.fov / 2)
    nx, ny = (v @ r) / (z * t * cam.aspect), (v @ u) / (z * t)
    return box["x"] + (nx + 1) / 2 * box["width"], box["y"] + (1 - ny) / 2 * box["height"]


def wait_until(predicate, timeout_s=60.0):
    import time

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


@pytest.mark.slow  # ~30 s on 2 cores: three results at 5 runs and one api.run
def test_a_reflector_added_by_a_click_and_dragged_changes_the_curves_and_downloads(served, page, tmp_path):
    """Issue 27's browser check: Edit mode chosen in the page, a click on the ground adds a
    surveyed reflector where the click's ray meets the ground, a drag of its handle's east arrow
    moves it, each changes the HTLE curves in the browser; the settings downloaded from the page
    load back (api.parse_scenario_text) to the scenario shown, and api.run on it with the same
    seed gives the page's curves bit for bit."""
    from app.panels import editing

    dash, _, _ = served
    assert dash.worker.wait_idle(120)
    start = dash.base
    client = next(iter(dash.server.get_clients().values()))
    dash.map.set_camera(client, "region")  # the story test may have left another view
    pose = dash.map.pose_for(client, "region")
    assert wait_until(lambda: np.allclose(client.camera.look_at, pose.look_at_km, atol=1e-3), 20)
    page.get_by_text("Edit on the map", exact=True).click()  # open the folder
    page.locator(f'[id="{br.uuid_of(dash.editing.mode)}"]').click()
    page.get_by_role("option", name=editing.ADD_SURVEYED, exact=True).click()
    assert wait_until(lambda: dash.editing.mode.value == editing.ADD_SURVEYED, 20)
    page.wait_for_timeout(1500)  # the scene's click events switched on in the page
    box = page.locator("canvas").first.bounding_box()

    before = br.plot_signature(page, dash.results.htle_plot)
    page.mouse.click(*screen_point(client, (1.5, -4.0, 0.0), box))
    assert wait_until(lambda: len(dash.base.static_movers) == len(start.static_movers) + 1, 30), dash.status.error
    added = dash.base.static_movers[start.fiducials.static_movers_used]  # a fiducial: after the used ones
    # the click's ray meets the ground where the projection put it (within 50 m at ~12 km range)
    assert abs(added.east_m - 1500.0) < 50 and abs(added.north_m + 4000.0) < 50
    br.wait_plot_changed(page, dash.results.htle_plot, before)
    assert dash.worker.wait_idle(120)
    page.screenshot(path=str(tmp_path / "reflector_added.png"))

    before = br.plot_signature(page, dash.results.htle_plot)
    c = np.array([added.east_m / 1000.0, added.north_m / 1000.0, editing.HANDLE_Z_KM])
    a = screen_point(client, c + [0.5 * editing.STATIC_HANDLE_KM, 0.0, 0.0], box)  # on the east arrow
    z = screen_point(client, c + [0.5 * editing.STATIC_HANDLE_KM + 2.0, 0.0, 0.0], box)  # 2 km further east
    page.mouse.move(*a)
    page.mouse.down()
    for i in range(1, 11):
        page.mouse.move(a[0] + (z[0] - a[0]) * i / 10, a[1] + (z[1] - a[1]) * i / 10)
        page.wait_for_timeout(30)
    page.mouse.up()

    def moved():
        s = next((m for m in dash.base.static_movers if m.name == added.name), None)
        return s is not None and abs(s.east_m - added.east_m - 2000.0) < 50 and abs(s.north_m - added.north_m) < 1e-6

    assert wait_until(moved, 30), (dash.status.error, dash.base.static_movers)
    br.wait_plot_changed(page, dash.results.htle_plot, before)
    assert dash.worker.wait_idle(120)
    page.screenshot(path=str(tmp_path / "reflector_dragged.png"))

    page.get_by_text("Scenario", exact=True).first.click()  # open the folder
    page.get_by_role("button", name="Download settings (TOML)", exact=True).click()
    link = page.locator("a[download$='.toml']")  # viser offers a finished download as a link in a notice
    link.wait_for(timeout=60000)
    with page.expect_download(timeout=30000) as dl:
        link.first.click()
    path = tmp_path / "edited.toml"
    dl.value.save_as(path)
    shown = dash.view.results
    back = api.parse_scenario_text(path.read_bytes(), path.name)
    assert back == dash.current_scenario() == shown.scenario
    again = api.run(back, shown.mode_names, runs=shown.runs, seed=shown.seed)
    np.testing.assert_array_equal(again.htle, shown.htle)

    assert dash.editing.undo() and dash.editing.undo()  # as the module's other tests found it
    dash.editing.mode.value = editing.OFF
    assert dash.worker.wait_idle(120)
    assert dash.base == start


def test_the_reflector_map_is_drawn_north_up_where_its_cells_are(served, page, tmp_path):
    """The Plan folder's map seen from straight above: the colour under the projection of a cell
    centre is that cell's colour, not its mirror cell's (north-south, and east-west), at the
    cells that differ most from their mirror. viser draws an image's row 0 at its south edge: a
    map drawn flipped fails here."""
    from PIL import Image

    from app import drawing

    dash, _, _ = served
    assert dash.worker.wait_idle(120)
    dash.planning.cells.value = 10
    dash.planning.request_map()
    assert dash.planning.worker.wait_idle(120)
    m = dash.planning.answer.map
    client = next(iter(dash.server.get_clients().values()))
    with client.atomic():  # straight down, north up (offset a little south), the whole map in view
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = (0.0, -0.01, 30.0)
        client.camera.look_at = (0.0, 0.0, 0.0)
    assert wait_until(lambda: np.allclose(client.camera.position, (0.0, -0.01, 30.0), atol=1e-3), 20)
    box = page.locator("canvas").first.bounding_box()
    v = m.rms_htle_m
    colour = drawing.heat_rgb(v, np.nanmin(v), np.nanmax(v)).astype(float)
    inner = np.zeros(v.shape, bool)
    inner[1:-1, 1:-1] = True  # not the edge cells: the scale bar's label lies over the south edge
    cells = []
    for axis in (0, 1):  # the north-south mirror, the east-west one
        i, j = np.unravel_index(int(np.nanargmax(np.where(inner, np.abs(v - np.flip(v, axis)), -1.0))), v.shape)
        cells.append(((i, j), (v.shape[0] - 1 - i, j) if axis == 0 else (i, v.shape[1] - 1 - j)))

    def seen_colours(path):
        page.screenshot(path=str(path))
        pixels = np.asarray(Image.open(path).convert("RGB"), float)
        out = []
        for (i, j), _ in cells:
            x, y = screen_point(client, (m.east_km[j], m.north_km[i], 0.0), box)
            out.append(np.median(pixels[int(y) - 2:int(y) + 3, int(x) - 2:int(x) + 3].reshape(-1, 3), axis=0))
        return out

    def drawn_right(seen):
        return all(np.linalg.norm(c - colour[a]) < np.linalg.norm(c - colour[b])
                   for c, (a, b) in zip(seen, cells, strict=True))

    for attempt in range(10):  # the browser may still be drawing the new camera or the image's texture
        page.wait_for_timeout(1000)
        seen = seen_colours(tmp_path / f"plan_map_top_{attempt}.png")
        if drawn_right(seen):
            break
    assert drawn_right(seen), [(a, b, c, colour[a], colour[b]) for c, (a, b) in zip(seen, cells, strict=True)]
    dash.planning.visible.value = False
    dash.map.set_camera(client, "region")
