"""Screenshots of the dashboard in headless Chromium, for the README and for looking at a change.

    python -m app.screenshots --out DIR [--runs 5] [--seed 1]

writes, at 1600 x 1000: ``DIR/opening_view.png`` (the page as a first-time user sees it, once
the first result and the map's opening view are there), ``DIR/story_step.png`` (the Figure 4
story at its fourth step, surveyed static movers), ``DIR/consistency.png`` (the Consistency
folder open: NEES with its bands, the observability bars) and ``DIR/report.png`` (the top of the
downloaded HTML report, opened from the file without the server). ``served`` starts a dashboard and a browser
once, so that further views can be added as functions of a page (``opening_view(page, path)``).
Needs Chromium and playwright (app/browser.py says how to install them).
"""
from __future__ import annotations

import argparse
import contextlib
import time
from pathlib import Path

from core import api

from . import browser as br

WINDOW = {"width": 1600, "height": 1000}
"""The window the issue's first-user tour used."""


@contextlib.contextmanager
def served(runs: int = 5, seed: int = 1, scenario=api.DEFAULT_SCENARIO):
    """(dashboard, url, browser): a dashboard on 127.0.0.1 (a free port) with its first result,
    and a headless Chromium; stopped on exit."""
    import viser
    from playwright.sync_api import sync_playwright

    from .dashboard import Dashboard

    reason = br.missing_reason()
    if reason is not None:
        raise RuntimeError(reason)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    dash = Dashboard(server, scenario, runs=runs, seed=seed)
    try:
        if not dash.worker.wait_idle(300):
            raise RuntimeError("the dashboard's first result took over 300 s")
        with sync_playwright() as p:
            b = br.launch(p)
            try:
                yield dash, f"http://127.0.0.1:{server.get_port()}", b
            finally:
                b.close()
    finally:
        dash.close()
        server.stop()


def open_page(browser, url: str):
    """A page of WINDOW's size on the dashboard, its first curves and the map's legend shown."""
    page = browser.new_page(viewport=WINDOW)
    page.goto(url)
    page.get_by_text("HTLE of", exact=True).first.wait_for(timeout=60000)
    page.get_by_text("Truth (black)").first.wait_for(timeout=60000)
    for _ in range(4):  # the "software WebGL" toast (harmless), out of the picture
        close = page.locator(".mantine-Notification-closeButton").first
        if close.count() == 0:
            break
        with contextlib.suppress(Exception):
            close.click(timeout=2000)
    return page


def scene_drawn(page, names=("/tracks/heads", "/ellipses/bias_footprints", "/static_movers")) -> None:
    """Wait until the scene holds these layers, then two seconds for software WebGL to draw them."""
    page.wait_for_function("(names) => { const s = window.__viserSceneTree.getState();"
                           " return names.every(n => n in s); }", arg=list(names), timeout=60000)
    time.sleep(2.0)


def opening_view(page, path) -> Path:
    """The page as it opens (the map framing the surveillance region, the legend beside it)."""
    scene_drawn(page)
    path = Path(path)
    page.screenshot(path=str(path))
    return path


def story_step(dash, page, path, steps: int = 4) -> Path:
    """Open the Story folder and press next ``steps`` times (waiting for each step's result)."""
    page.get_by_text("Story: the paper's Figure 4", exact=True).click()
    nxt = page.get_by_role("button", name="next ▶", exact=True)
    for i in range(steps):
        nxt.click()
        deadline = time.time() + 120
        while time.time() < deadline and (dash.story.index != i or not dash.worker.idle):
            time.sleep(0.05)
    page.get_by_text(f"{steps}/", exact=False).first.wait_for(timeout=60000)
    scene_drawn(page)
    page.screenshot(path=str(path))
    return Path(path)


def consistency(dash, page, path) -> Path:
    """The Consistency folder (opened if closed) with its NEES plot scrolled into view."""
    label = page.get_by_text("NEES of mode", exact=True).first
    if not label.is_visible():
        page.get_by_text("Consistency", exact=True).first.click()
    label.scroll_into_view_if_needed()
    page.mouse.move(1500, 500)
    page.mouse.wheel(0, 250)  # the plot and the bars below the dropdown
    time.sleep(1.5)
    page.screenshot(path=str(path))
    return Path(path)


def report(browser, page, path) -> Path:
    """Download the report from the page, open the file (no server) and shoot its top."""
    page.get_by_role("button", name="Download report (HTML)", exact=True).click()
    link = page.locator("a[download$='.html']")  # viser offers a finished download in a notice
    link.wait_for(timeout=120000)
    with page.expect_download(timeout=60000) as dl:
        link.click()
    html = Path(path).with_suffix(".html")
    dl.value.save_as(html)
    other = browser.new_page(viewport=WINDOW)
    other.goto(html.resolve().as_uri())
    other.screenshot(path=str(path))
    other.close()
    return Path(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.screenshots", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the PNG files (created)")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with served(args.runs, args.seed) as (dash, url, b):
        page = open_page(b, url)
        print(opening_view(page, out / "opening_view.png"))
        print(story_step(dash, page, out / "story_step.png"))
        print(consistency(dash, page, out / "consistency.png"))
        print(report(b, page, out / "report.png"))
        page.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
