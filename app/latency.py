"""Slider-to-curve latency of the dashboard, measured in a real browser.

    gmti-bias bench-dashboard [--runs 20] [--trials 5] [--association oracle|gnn|mht]

Starts the dashboard on the paper scenario (port chosen free, 127.0.0.1), opens it in headless
Chromium, and for each trial (1.5 s after the previous result, as a user would) types a new
value into a slider's number box and presses Enter (the moment a slider is released), then
waits until the browser's HTLE uPlot holds different data (polled every animation frame).
Prints the time per trial and the median, for a bias slider (the no_bias curve is reused,
four modes recomputed), a noise slider (all five) and the paper's preset buttons in turn.
With ``--association gnn`` or ``mht`` the first change of the curves is the tracker's preview
(app.dashboard.PREVIEW_RUNS runs); the time to the full result is printed beside it.
``--fiducials MODE`` measures with that estimator mode (e.g. ``non_surveyed@coupled``) instead of
the one the page opens with (``surveyed@coupled``).
The browser renders in software on the same cores, as in the tests.
"""
from __future__ import annotations

import statistics
import time

from core import api

from . import browser as br
from .dashboard import PREVIEW_RUNS, REFINE_RUNS, Dashboard
from .panels.controls import FIDUCIAL_LABEL, fiducial_choice

CASES = (
    ("bias.azimuth_sigma_mrad", "azimuth bias σ (mrad)", (3.0, 2.0, 3.5, 2.5, 4.0, 1.5, 3.0, 2.0)),
    ("noise.range_sigma_m", "range noise σ (m)", (7.0, 6.0, 8.0, 5.0, 7.5, 6.5, 7.0, 6.0)),
)


PRESET_CLICKS = ("Surveyed static movers", "Non-surveyed static movers", "Moving targets only",
                 "All five Fig. 4 curves")
"""The preset buttons clicked in turn (app/panels/scenario.PRESETS), each a new set of curves."""


def _presets(page, dash, trials: int, out) -> list:
    """Seconds from a preset button's click to the browser's HTLE plot holding new data."""
    page.get_by_text("Presets (paper Fig. 4)", exact=True).scroll_into_view_if_needed()
    times = []
    for i in range(trials):
        name = PRESET_CLICKS[i % len(PRESET_CLICKS)]
        page.wait_for_timeout(1500)
        before = br.plot_signature(page, dash.results.htle_plot)
        t0 = time.perf_counter()
        page.get_by_role("button", name=name, exact=True).click()
        br.wait_plot_changed(page, dash.results.htle_plot, before, timeout_ms=120000)
        times.append(time.perf_counter() - t0)
        first = dash.view
        dash.worker.wait_idle(300)
        out(f"  preset {name}: {times[-1]:.2f} s in the browser (computation {first.computed_s:.2f} s, "
            f"recomputed {', '.join(first.recomputed) or 'none'})")
    out(f"  preset clicks: median {statistics.median(times):.2f} s, min {min(times):.2f} s, max {max(times):.2f} s "
        f"over {len(times)} clicks to the first new curve (goal < 1 s)")
    return times


def measure(runs: int = 20, trials: int = 5, scenario_path=api.DEFAULT_SCENARIO, out=print,
            association: str = "oracle", fiducials: str | None = None, compute_threads: int | None = 1) -> dict:
    """Run the latency benchmark; returns {slider key: [seconds per trial to the first new curve]}."""
    import viser
    from playwright.sync_api import sync_playwright

    reason = br.missing_reason()
    if reason:
        raise RuntimeError(f"bench-dashboard {reason}")
    if fiducials is not None and fiducials not in FIDUCIAL_LABEL:
        raise RuntimeError(f"--fiducials {fiducials!r}: one of {', '.join(FIDUCIAL_LABEL)}")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    dash = Dashboard(server, scenario_path, runs=runs, seed=1, refine_runs=REFINE_RUNS,
                     compute_threads=compute_threads)  # as served
    results = {}
    try:
        if association != dash.controls.association.value:
            dash.worker.wait_idle(300)
            dash.controls.association.value = association  # submits
        if fiducials is not None and fiducials != dash.controls.focus_mode():
            dash.worker.wait_idle(300)
            dash.controls.fiducials.value = fiducial_choice(fiducials)  # submits
        if not dash.worker.wait_idle(300):
            raise RuntimeError("the first computation did not finish in 300 s")
        with sync_playwright() as p:
            b = br.launch(p)
            page = br.open_dashboard(b, f"http://127.0.0.1:{server.get_port()}")
            out(f"dashboard latency: paper scenario, {runs} runs, association {association}, "
                f"modes {', '.join(dash.controls.curve_modes())}")
            for key, label, values in CASES:
                handle = dash.controls.sliders[key]
                box = br.slider_number_box(page, handle)
                if not box.is_visible():  # in a collapsed folder ("Random errors")
                    page.get_by_text("Random errors", exact=True).click()
                    box.wait_for(state="visible", timeout=10000)
                times, compute, full = [], [], []
                for v in values[:trials]:
                    page.wait_for_timeout(1500)  # a user looks at the result before the next change
                    before = br.plot_signature(page, dash.results.htle_plot)
                    t0 = time.perf_counter()  # typing the value and Enter = releasing the slider
                    box.fill(f"{v:g}")
                    box.press("Enter")
                    br.wait_plot_changed(page, dash.results.htle_plot, before, timeout_ms=120000)
                    times.append(time.perf_counter() - t0)
                    preview, first = dash.view.preview, dash.view
                    dash.worker.wait_idle(300)
                    full.append(time.perf_counter() - t0)
                    compute.append(first.computed_s)
                    out(f"  {label} -> {v:g}: {times[-1]:.2f} s in the browser"
                        + (f" (the tracker's {PREVIEW_RUNS}-run preview; {runs} runs after {full[-1]:.2f} s)"
                           if preview else f" ({dash.view.results.runs} runs refined after {full[-1]:.2f} s)")
                        + f" (computation {compute[-1]:.2f} s, recomputed {', '.join(first.recomputed)})")
                out(f"  {label}: median {statistics.median(times):.2f} s, min {min(times):.2f} s, "
                    f"max {max(times):.2f} s over {len(times)} releases to the first new curve (goal < 1 s)"
                    + (f"; full result median {statistics.median(full):.2f} s" if association != "oracle" else ""))
                results[key] = times
            results["presets"] = _presets(page, dash, trials, out)
            b.close()
    finally:
        dash.close()
        server.stop()
    return results
