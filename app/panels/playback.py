"""The Playback folder: the time the map and the HTLE cursor show, and play / pause."""
from __future__ import annotations

import threading

import numpy as np

PLAY_TICK_S = 0.1
"""The playback thread moves the time slider every PLAY_TICK_S seconds (speed × that much)."""


class PlaybackPanel:
    """Time slider, play button and speed.

    ``playing`` is toggled by the play button (callback pool) and read by the playback thread
    (``step``): guarded by the dashboard's lock. The slider's value is viser's; moving it
    (from the page, ``step`` or code) calls the callbacks wired to ``time_slider``.
    """

    def __init__(self, gui, lock: threading.RLock, scn):
        self._lock = lock
        self._playing = False
        with gui.add_folder("Playback"):
            t0, t1 = scn.time.track_start_s, scn.time.end_s
            self.time_slider = gui.add_slider("time (s)", t0, t1, 1.5, t1)
            self.play_button = gui.add_button("Play", icon=None)
            self.play_button.on_click(lambda e: self.toggle())
            self.speed = gui.add_dropdown("speed", ("10x", "30x", "100x"), initial_value="30x")

    @property
    def time_s(self) -> float:
        return float(self.time_slider.value)

    def dwell(self, times_s: np.ndarray) -> int:
        """Index of the last dwell at or before the playback time (the first if none)."""
        return int(np.clip(np.searchsorted(times_s, self.time_s, side="right") - 1, 0, times_s.size - 1))

    def set_span(self, scn):
        """A scenario's track time span; the slider at its end."""
        self.time_slider.min, self.time_slider.max = scn.time.track_start_s, scn.time.end_s
        self.time_slider.value = scn.time.end_s

    def toggle(self):
        with self._lock:
            self._playing = playing = not self._playing
        self.play_button.label = "Pause" if playing else "Play"
        if playing and self.time_slider.value >= self.time_slider.max:
            self.time_slider.value = self.time_slider.min

    def step(self, dt_s: float = PLAY_TICK_S):
        """One tick of the playback thread: when playing, move the time on by speed × dt_s
        (back to the start after the end)."""
        with self._lock:
            if not self._playing:
                return
        speed = float(self.speed.value.rstrip("x"))
        t = self.time_slider.value + speed * dt_s
        if t > self.time_slider.max:
            t = self.time_slider.min
        self.time_slider.value = float(t)
