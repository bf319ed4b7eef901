"""Slider-to-curve latency of the dashboard, measured in a real browser.

    gmti-bias bench-dashboard [--runs 20] [--trials 5] [--association oracle|gnn|mht]

Starts the dashboard on the paper scenario (port chosen free, 127.0.0.1), opens it in headless
Chromium, and for each trial (1.5 s after the previous result, as a user would) types a new
value into a slider's number box and presses Enter (the moment a slider is released), then
waits until the browser's HTLE uPlot holds different data (polled every animation frame).
Prints the time per trial and the median, for a bias slider (the no_bias curve is reused,
the others recomputed), a noise slider (all of them) and the paper's preset buttons in turn.
The first change of the curves may be a preview (app.dashboard: PREVIEW_RUNS runs with a gnn /
mht tracker, ORACLE_PREVIEW_RUNS with the oracle and modes to compute anew); the time to the full
result is printed beside it. With the oracle the page then refines to REFINE_RUNS runs: the
time from the release to the browser's plot holding the refined curves (the plot's first change
after the page's result became the refined one; the page logs the plot's changes every animation
frame) and to the whole page shown are printed too. The last
lines give the first-curve and the refinement medians over every release against their goals
(< 1 s and < 5 s, issue 24 item 5).
Each line also gives the server process's CPU time from the release to the first new curve and
to the refined result (``time.process_time``: the dashboard's threads, viser's and this script's
polling, not the browser's): on a machine shared with other work the wall times measure the
load as much as the page, the CPU times much less so.
``--fiducials MODE`` measures with that estimator mode (e.g. ``non_surveyed@coupled``) instead of
the one the page opens with (``surveyed@coupled``).
The browser renders in software on the same cores, as in the tests.
"""
from __future__ import annotations

import statistics
import time

from core import api

from . import browser as br
from .dashboard import REFINE_RUNS, Dashboard
from .panels.controls import FIDUCIAL_LABEL, fiducial_choice

CASES = (
    ("bias.azimuth_sigma_mrad", "azimuth bias σ (mrad)", (3.0, 2.0, 3.5, 2.5, 4.0, 1.5, 3.0, 2.0)),
    ("noise.range_sigma_m", "range noise σ (m)", (7.0, 6.0, 8.0, 5.0, 7.5, 6.5, 7.0, 6.0)),
)


FIRST_CURVE_GOAL_S = 1.0
"""Slider release to the first new curve in the browser (issue 24, item 5)."""

REFINED_GOAL_S = 5.0
"""Slider release to the REFINE_RUNS-run curves in the browser (issue 24, item 5)."""


def _log_plot_changes_js(handle) -> str:
    """JS: from now on, window.__plotLog holds [performance.now() ms, signature] at every change
    of the plot's data, checked every animation frame."""
    return ("(() => { window.__plotLog = []; let last = null; const tick = () => { const s = "
            + br.plot_signature_js(handle) + "; if (s !== last) { window.__plotLog.push([performance.now(), s]);"
            " last = s; } requestAnimationFrame(tick); }; requestAnimationFrame(tick); })()")


def _first_change_after_s(page, since_ms: float, after_ms: float) -> float | None:
    """Seconds from the page time since_ms to the plot's first logged change after the page time
    after_ms (None: none)."""
    times = [t for t, _ in page.evaluate("window.__plotLog") if t > after_ms]
    return (times[0] - since_ms) / 1000.0 if times else None


def _wait_refined(dash, runs: int, timeout_s: float = 300.0) -> tuple[float | None, float | None]:
    """Wait until the worker is idle; returns the perf_counter time and the process CPU time
    (``time.process_time``) when the page's result became one of more than ``runs`` runs (the
    refinement), polled every 5 ms ((None, None): no refinement)."""
    seen, cpu, deadline = None, None, time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        idle = dash.worker.idle  # before the view: once idle, the view read is the last
        if seen is None and dash.view is not None and dash.view.results.runs > runs:
            seen, cpu = time.perf_counter(), time.process_time()
        if idle:
            return seen, cpu
        time.sleep(0.005)
    return seen, cpu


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
    """Run the latency benchmark; returns {slider key: [seconds per trial to the first new curve],
    "refined": [seconds to the refined curves, every slider release], "cpu_first" / "cpu_refined":
    [the server process's CPU seconds to the first curve / the refined result], "presets": [...]}."""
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
            page.evaluate(_log_plot_changes_js(dash.results.htle_plot))
            refined_all, cpu_all = [], ([], [])
            for key, label, values in CASES:
                handle = dash.controls.sliders[key]
                box = br.slider_number_box(page, handle)
                if not box.is_visible():  # in a collapsed folder ("Random errors")
                    page.get_by_text("Random errors", exact=True).click()
                    box.wait_for(state="visible", timeout=10000)
                times, compute, full, refined, cpu_first, cpu_refined = [], [], [], [], [], []
                for v in values[:trials]:
                    page.wait_for_timeout(1500)  # a user looks at the result before the next change
                    before = br.plot_signature(page, dash.results.htle_plot)
                    p0 = page.evaluate("performance.now()")
                    t0, c0 = time.perf_counter(), time.process_time()  # typing the value and Enter = releasing
                    box.fill(f"{v:g}")
                    box.press("Enter")
                    br.wait_plot_changed(page, dash.results.htle_plot, before, timeout_ms=120000)
                    times.append(time.perf_counter() - t0)
                    cpu_first.append(time.process_time() - c0)
                    preview, first = dash.view.preview, dash.view
                    t_refined, c_refined = _wait_refined(dash, runs)
                    if c_refined is not None:
                        cpu_refined.append(c_refined - c0)
                    full.append(time.perf_counter() - t0)
                    compute.append(first.computed_s)
                    last = dash.view
                    if t_refined is not None:  # refined: when its curves reached the browser
                        page.wait_for_timeout(200)  # the last frames drawn
                        refined.append(_first_change_after_s(page, p0, p0 + 1000.0 * (t_refined - t0)))
                    what = (f"the {first.results.runs}-run preview; " if preview else "")
                    what += (f"{last.results.runs} runs: curves after {refined[-1]:.2f} s, "
                             if last.results.runs > runs and refined[-1] is not None else "")
                    cpu = f"server CPU {cpu_first[-1]:.2f} s to it" + (
                        f", {cpu_refined[-1]:.2f} s to the refined result" if c_refined is not None else "")
                    out(f"  {label} -> {v:g}: {times[-1]:.2f} s to the first new curve ({what}page complete after "
                        f"{full[-1]:.2f} s; first computation {compute[-1]:.2f} s, recomputed "
                        f"{', '.join(first.recomputed)}; {cpu})")
                out(f"  {label}: median {statistics.median(times):.2f} s, min {min(times):.2f} s, "
                    f"max {max(times):.2f} s over {len(times)} releases to the first new curve "
                    f"(goal < {FIRST_CURVE_GOAL_S:g} s)"
                    + (f"; full result median {statistics.median(full):.2f} s" if association != "oracle" else ""))
                got = [r for r in refined if r is not None]
                if got:
                    out(f"  {label}: the {REFINE_RUNS}-run curves after median {statistics.median(got):.2f} s, "
                        f"min {min(got):.2f} s, max {max(got):.2f} s (goal < {REFINED_GOAL_S:g} s); page complete "
                        f"median {statistics.median(full):.2f} s")
                results[key] = times
                refined_all += got
                cpu_all[0].extend(cpu_first)
                cpu_all[1].extend(cpu_refined)
            first_all = [t for key, _, _ in CASES for t in results[key]]
            out(f"first new curve after a slider release: median {statistics.median(first_all):.2f} s over "
                f"{len(first_all)} releases (goal < {FIRST_CURVE_GOAL_S:g} s)")
            if refined_all:
                out(f"{REFINE_RUNS}-run refinement in the browser: median {statistics.median(refined_all):.2f} s over "
                    f"{len(refined_all)} releases (goal < {REFINED_GOAL_S:g} s)")
            out(f"server CPU from a slider release: median {statistics.median(cpu_all[0]):.2f} s to the first new "
                f"curve" + (f", {statistics.median(cpu_all[1]):.2f} s to the {REFINE_RUNS}-run result" if cpu_all[1]
                            else ""))
            results["refined"] = refined_all
            results["cpu_first"], results["cpu_refined"] = cpu_all
            results["presets"] = _presets(page, dash, trials, out)
            b.close()
    finally:
        dash.close()
        server.stop()
    return results
