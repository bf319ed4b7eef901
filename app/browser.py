"""Driving the dashboard from a real (headless) Chromium: for the browser tests and the latency bench.

Uses Debian's ``/usr/bin/chromium`` (``apt-get install -y chromium``) through Python
playwright (``pip install -e '.[test]'``); ``playwright install`` is never needed.
"""
from __future__ import annotations

import os
import shutil

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader"]
INSTALL_HINT = ("needs Chromium and playwright: `apt-get install -y chromium` and "
                "`pip install -e '.[test]'` (never `playwright install`)")


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    for name in (os.environ.get("GMTI_CHROMIUM", ""), "/usr/bin/chromium", "chromium", "chromium-browser"):
        if name and (os.path.isfile(name) or shutil.which(name)):
            return name if os.path.isfile(name) else shutil.which(name)
    return None


def missing_reason() -> str | None:
    """Why the browser cannot run here (None when it can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed; " + INSTALL_HINT
    if find_chromium() is None:
        return "Chromium is not installed; " + INSTALL_HINT
    return None


def launch(playwright):
    """A headless Chromium browser from a running ``sync_playwright()``."""
    return playwright.chromium.launch(executable_path=find_chromium(), headless=True, args=CHROMIUM_FLAGS)


def uuid_of(handle) -> str:
    """The element id viser gives a GUI handle."""
    return handle._impl.uuid


VIEWPORT = {"width": 1500, "height": 950}


def open_dashboard(browser, url: str, timeout_ms: int = 60000):
    """A page on the dashboard, once its GUI and first HTLE curves are there.

    browser: a playwright Browser, or a BrowserContext (``browser.new_context(viewport=VIEWPORT)``:
    a separate browser profile, as a second user would have)."""
    if hasattr(browser, "new_context"):
        page = browser.new_page(viewport=VIEWPORT)
    else:
        page = browser.new_page()
    page.goto(url)
    page.get_by_text("HTLE of", exact=True).first.wait_for(timeout=timeout_ms)
    page.wait_for_function("""() => {
        const u = window.__viserTestpoints && window.__viserTestpoints.uplots;
        return u && Object.values(u).some(p => p.chart.data.length > 3 && p.chart.data[0].length > 10);
    }""", timeout=timeout_ms)
    for _ in range(4):  # the "software WebGL" toast (harmless), out of the screenshots
        close = page.locator(".mantine-Notification-closeButton").first
        if close.count() == 0:
            break
        try:
            close.click(timeout=2000)
        except Exception:  # noqa: BLE001 - gone by itself meanwhile
            break
    return page


def plot_data(page, handle) -> list:
    """The data arrays the browser's uPlot of a handle holds (lists; NaN as None)."""
    return page.evaluate(
        """(id) => { const p = window.__viserTestpoints.uplots[id];
                     return p ? p.chart.data.map(a => Array.from(a, v => Number.isFinite(v) ? v : null)) : null; }""",
        uuid_of(handle))


def plot_labels(page, handle) -> list:
    return page.evaluate("(id) => window.__viserTestpoints.uplots[id].chart.series.map(s => s.label)",
                         uuid_of(handle))


def plot_signature_js(handle) -> str:
    """JS expression: a number that changes when the plot's y data change."""
    return ("(() => { const p = window.__viserTestpoints.uplots['" + uuid_of(handle) + "']; if (!p) return null;"
            " let s = 0; p.chart.data.slice(1).forEach((a, i) => a.forEach((v, j) => {"
            " if (Number.isFinite(v)) s += v * (1 + i) * (1 + (j % 7)); })); return s; })()")


def plot_signature(page, handle):
    """The current value of plot_signature_js in the page."""
    return page.evaluate(plot_signature_js(handle))


def wait_plot_changed(page, handle, before, timeout_ms: int = 60000) -> None:
    """Wait, checking every animation frame, until the plot's data differ from signature before."""
    page.wait_for_function(f"(b) => {{ const s = {plot_signature_js(handle)}; return s !== null && s !== b; }}",
                           arg=before, polling="raf", timeout=timeout_ms)


def slider_number_box(page, handle):
    """The number box beside a slider: fill it and press Enter to set the slider from the page."""
    return page.locator(f'[id="{uuid_of(handle)}"]').locator("xpath=..").locator("input.mantine-NumberInput-input")


def scene_node_names(page) -> list:
    return page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
