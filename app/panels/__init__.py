"""The dashboard's panels, one module each, in page order:

    status.py       status line, progress bar, error box (top of the page)
    story.py        Story folder: the paper's Figure 4 in steps (back / next, captions)
    playback.py     Playback folder: time slider, play / pause, speed
    results.py      Results folder: HTLE plot and its cursor, bias plot, table, downloads, report
    consistency.py  Consistency folder: NEES plot with its bands, observability bars
    plots_pane.py   the expanded plots pane (large HTLE, bias and NEES plots over the map)
    teaching.py     Teaching folder (text from app/teaching.py), beside the plots it explains
    scenario.py     Scenario folder (file, upload, settings download, seed, runs) and Presets
    controls.py     Biases, Detection, Fiducials and Modes folders: the estimator's inputs
    map.py          Map folder, the map's floating legend and view buttons, and the 3-D scene
                    (layers drawn by app/scene.py), cameras
    editing.py      Edit on the map folder: clicks and drag handles that add, move and delete
                    static movers and move orbits (core's edits), undo
    planning.py     Plan folder: the reflector map on the ground, Choose for me, Apply
    sweep.py        Sweeps folder: a sweep.parquet's HTLE against an axis; a point's settings

A panel builds its folder(s) in ``__init__``, handles what happens inside it (a results
dropdown redraws its plot), and is told the rest by ``app.dashboard.Dashboard``, which wires
one panel's events to the others. Panels that hold state shared between threads take the
dashboard's one lock (``Dashboard`` lists that state).
"""
from __future__ import annotations

import threading


class Quiet:
    """Controls set from code without their callbacks acting: ``with quiet:`` around the changes,
    ``if quiet.on: return`` in a callback that would act on them.

    ``with quiet:`` holds the dashboard's lock for the whole change, so another thread's callback
    waits for the lock and then sees ``on`` False: only the changes made from code are quiet
    (viser calls the callbacks of a value set from code at once, on the thread that sets it).
    """

    def __init__(self, lock: threading.RLock):
        self._lock = lock
        self._depth = 0  # guarded by the lock

    def __enter__(self):
        self._lock.acquire()
        self._depth += 1
        return self

    def __exit__(self, *exc):
        self._depth -= 1
        self._lock.release()

    @property
    def on(self) -> bool:
        with self._lock:
            return self._depth > 0
