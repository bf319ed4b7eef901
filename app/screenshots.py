"""Screenshots of the dashboard in headless Chromium, for the README and for looking at a change.

    python -m app.screenshots --out DIR [--runs 5] [--seed 1]

writes ``DIR/opening_view.png``: the page as a first-time user sees it at 1600 x 1000, once the
first result and the map's opening view are there. ``served`` starts a dashboard and a browser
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
    page.get_by_text("HTLE of").first.wait_for(timeout=60000)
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.screenshots", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the PNG files (created)")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with served(args.runs, args.seed) as (_, url, b):
        page = open_page(b, url)
        print(opening_view(page, out / "opening_view.png"))
        page.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
