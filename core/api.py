"""The facade of ``core``: what the command line and the dashboard call, and nothing else.

    scn = load_scenario("scenarios/paper_eds1.toml")
    res = run(scn, modes=PAPER_MODES, runs=20, seed=1)
    res.summary()            # pandas DataFrame: mode, target, rms_htle_m, runs
    res.write("out/")        # summary.csv, htle.csv, measurements.csv, tracks.csv, biases.csv, htle.png
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from core.budget import check_run, check_scenario
from core.estimation.engine import bias_prior, run_engine
from core.estimation.modes import MODE_STYLES, PAPER_MODES, Mode, ModeStyle, ignored_inputs, mode_style, parse_mode
from core.estimation.results import EstimationResult, GospaSeries, TrackerResult, TrackView
from core.evaluation.metrics import (
    GOSPA_CUTOFF_M,
    gospa_batch,
    htle_m,
    nanmax,
    nanmean,
    nees_band,
    rms,
    time_average,
    window_mask,
)
from core.geometry.geodesy import lla2ecef
from core.geometry.platforms import platform_ecef, sample_platform
from core.models.bias_dynamics import BIAS_COMPONENTS
from core.models.measurement import bias_ground_jacobian
from core.scenario import (
    ASSOCIATIONS,
    MAX_SCENARIO_BYTES,
    Scenario,
    ScenarioError,
    key_spec,
    load_scenario,
    loads_scenario,
    scenario_to_dict,
    scenario_to_toml,
    with_overrides,
)
from core.simulation import Measurements, World, build_world, simulate
from core.tracking.track_management import CONFIRMED, TENTATIVE

__all__ = [
    "PAPER_MODES", "PAPER_FIGURE4_M", "Results", "Scenario", "ScenarioError", "load_scenario",
    "scenario_to_toml", "with_overrides", "parse_modes", "prepare", "run", "reproduce",
    "DEFAULT_SCENARIO", "SCENARIO_DIR", "list_scenarios", "parse_scenario_text", "scenario_values", "key_spec",
    "BIAS_COMPONENTS", "GOSPA_CUTOFF_M", "SceneGeometry", "scene_geometry", "ignored_inputs", "sensor_positions",
    "bias_jacobians",
    "ASSOCIATIONS", "CONFIRMED", "TENTATIVE", "MAX_SCENARIO_BYTES", "figure4_target",
    "estimate", "MODE_STYLES", "ModeStyle", "mode_style", "EstimationResult", "TrackerResult", "TrackView",
    "GospaSeries",
]

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
DEFAULT_SCENARIO = SCENARIO_DIR / "paper_eds1.toml"


def list_scenarios(folder=SCENARIO_DIR) -> list[Path]:
    """The scenario files (``*.toml``) of a folder, sorted by name."""
    return sorted(Path(folder).glob("*.toml"))


def parse_scenario_text(text: str | bytes, source: str = "<upload>", base_dir=SCENARIO_DIR,
                        terrain_dir=None) -> Scenario:
    """A validated scenario from TOML text (e.g. an uploaded file); ScenarioError says what is wrong.

    Relative terrain paths resolve against ``base_dir``. The loader's limits apply: at most
    ``MAX_SCENARIO_BYTES``, nesting, string lengths, and the resource budget (``core.budget``).

    terrain_dir : where a ``terrain.source = "file"`` may point, for text from an untrusted
    source (the dashboard's upload passes ``SCENARIO_DIR``): a path outside it is refused before
    the file is touched, so an upload cannot probe the server's files.
    """
    scn = loads_scenario(text, source, base_dir=base_dir)
    if terrain_dir is not None and scn.terrain.source == "file":
        root = Path(terrain_dir).resolve()
        path = Path(scn.terrain.path).resolve()
        if root != path and root not in path.parents:
            raise ScenarioError(f"{scn.source_path}: terrain.path: must name a file inside the scenarios folder "
                                f"of the server ({root.name}/) for an uploaded scenario", source=source,
                                key="terrain.path")
    return scn


def scenario_values(scn: Scenario) -> dict:
    """The scenario in file units as a nested dict (what a TOML file holds)."""
    return scenario_to_dict(scn)

PAPER_FIGURE4_M = {
    "no_bias": 2.0, "surveyed": 2.0, "non_surveyed": 5.0, "tracks": 8.0, "bias_comp": 8.0,
}
"""Time-averaged RMS HTLE read off the paper's Figure 4 / Sec. 5 text (m). For ``tracks`` the
paper says "no statistically significant reduction" against bias comp (about 8 m)."""


def parse_modes(text_or_list) -> tuple[Mode, ...]:
    """Modes from "a,b,c" or a list of names; ValueError names the bad one."""
    names = text_or_list.split(",") if isinstance(text_or_list, str) else list(text_or_list)
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise ValueError("modes: empty; give at least one mode")
    modes = tuple(parse_mode(n) for n in names)
    seen = set()
    for m in modes:
        if m.name in seen:
            raise ValueError(f"mode {m.name!r} given twice")
        seen.add(m.name)
    return modes


class _WorldCache:
    """The worlds of the last few scenarios (least recently used first out), safe to share
    between threads (the dashboard's worker and its upload callback both prepare worlds).

    Keyed by the world's input tables themselves (frozen dataclasses, hashed and compared by
    value). A world is built outside the lock; when two threads build the same one at once,
    the first stored is the one both get, so ``Results.world is world`` holds."""

    def __init__(self, size: int = 8):
        self.size = size
        self._worlds: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get_or_build(self, key, build):
        with self._lock:
            w = self._worlds.get(key)
            if w is not None:
                self._worlds.move_to_end(key)
                return w
        w = build()
        with self._lock:
            w = self._worlds.setdefault(key, w)
            self._worlds.move_to_end(key)
            while len(self._worlds) > self.size:
                self._worlds.popitem(last=False)
            return w

    def __len__(self) -> int:
        with self._lock:
            return len(self._worlds)


_WORLDS = _WorldCache()


_WORLD_INPUTS = ("region", "terrain", "time", "sensors", "targets", "static_movers")
"""The scenario tables ``simulation.build_world`` reads: the world's cache key."""


def prepare(scn: Scenario) -> World:
    """Build (and cache by the tables it depends on) the deterministic world of a scenario."""
    def build():
        check_scenario(scn)  # the world's size is counted before it is built
        return build_world(scn)
    return _WORLDS.get_or_build(tuple(getattr(scn, name) for name in _WORLD_INPUTS), build)


@dataclass
class Results:
    """Results of one Monte-Carlo run of a scenario over several modes."""

    scenario: Scenario
    world: World
    meas: Measurements
    est: EstimationResult
    runs: int
    seed: int
    seconds: dict = field(default_factory=dict)
    recomputed: tuple = ()
    """Modes the engine computed for this result (the others were reused; see ``run``)."""

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.est.modes)

    @property
    def times_s(self) -> np.ndarray:
        return self.world.dwell_t_s

    # what the dashboard draws, so that it reads this type and not the simulation's
    @property
    def target_names(self) -> tuple[str, ...]:
        return tuple(self.world.target_names)

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return tuple(self.world.sensor_names)

    @property
    def is_static(self) -> np.ndarray:
        """(T,) bool: the target is a static mover."""
        return self.world.is_static

    @property
    def truth_en_m(self) -> np.ndarray:
        """(K, T, 2) true target positions (region frame, m) at every dwell."""
        return self.world.truth_en_m

    def false_reports_en(self, run: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The false reports of a run: (K, F, 2) where they are on the ground (region frame, m)
        and (K, F) bool whether the slot holds one at that dwell."""
        return self.meas.false_en_m[:, run], self.meas.false_valid[:, run]

    @cached_property
    def htle(self) -> np.ndarray:
        """(K, L, R, T) HTLE (m)."""
        return htle_m(self.est.track_en, self.est.track_valid, self.world.truth_en_m)

    @cached_property
    def htle_rms(self) -> np.ndarray:
        """(K, L, T) RMS over the runs."""
        return rms(self.htle, axis=2)

    @property
    def reported_targets(self) -> tuple[np.ndarray, str]:
        """Targets the figures are about and the name of their aggregate: the moving targets
        and 'all_movers'; in a scenario without movers, the static movers and 'all_static'."""
        if self.world.mover_index.size:
            return self.world.mover_index, "all_movers"
        return self.world.static_index, "all_static"

    @cached_property
    def htle_rms_movers(self) -> np.ndarray:
        """(K, L) RMS over runs and the reported targets (the moving targets if any)."""
        h = self.htle[..., self.reported_targets[0]]
        K, L = h.shape[:2]
        return rms(np.moveaxis(h, 2, -1).reshape(K, L, -1), axis=-1)

    def window(self):
        return self.scenario.time.start_s, self.scenario.time.end_s

    def mean_rms_htle(self, mode: str, target: str = "all_movers") -> float:
        """Time-averaged RMS HTLE (m) of a mode for a target or the aggregate ('all_movers'),
        over the window's dwells at which some run had a track; NaN (no warning) for a target
        that never had one there (``tracked_share`` 0, see ``untracked``)."""
        li = self.mode_names.index(mode)
        if target in ("all_movers", "all_static"):
            curve = self.htle_rms_movers[:, li]
        else:
            curve = self.htle_rms[:, li, self.world.target_names.index(target)]
        return float(time_average(curve, self.times_s, *self.window()))

    def tracked_share(self, mode: str, target: str = "all_movers") -> float:
        """Share of the window's (start_s..end_s) dwells at which a target had a track, over
        all runs: 1 when tracked throughout, 0 when never (its RMS HTLE is then NaN). For the
        aggregate ('all_movers') over its targets too: 1 - ``track_metrics``' missed_share.
        With gnn / mht "had a track" is a confirmed track assigned to it (``gospa``'s
        assignment). NaN when the window holds no dwell or the aggregate no target."""
        li = self.mode_names.index(mode)
        m = window_mask(self.times_s, *self.window())
        if target in ("all_movers", "all_static"):
            cols = self.reported_targets[0]
        else:
            cols = [self.world.target_names.index(target)]
        return float(nanmean(self.est.track_valid[m][:, li][..., cols]))

    def untracked(self) -> list[tuple[str, str]]:
        """(mode, target) of every reported target (not the aggregate) that had no track at
        any dwell of the window in any run of that mode: ``tracked_share`` 0, its
        ``rms_htle_m`` in the summary empty (NaN)."""
        idx = self.reported_targets[0]
        m = window_mask(self.times_s, *self.window())
        if not m.any():
            return []
        ever = self.est.track_valid[m].any(axis=(0, 2))  # (L, T)
        return [(mode, self.world.target_names[j]) for li, mode in enumerate(self.mode_names)
                for j in idx if not ever[li, j]]

    def notes(self) -> list[str]:
        """One-line notes on the summary for the command line and the page (empty when there
        is nothing to say): a window holding no dwell, the tracker's branches or new tracks
        that found no free slot, targets that never had a track in the window."""
        start, end = self.window()
        if not window_mask(self.times_s, start, end).any():
            return [f"the window {start:g}-{end:g} s holds no dwell: the summary's time averages are empty"]
        lines = []
        dropped = self.est.dropped_tracks
        if dropped.any():
            per_mode = ", ".join(f"{mode} {int(n)}" for mode, n in zip(self.mode_names, dropped, strict=True) if n)
            lines.append(f"{int(dropped.sum())} track branches or new tracks found no free slot and were dropped "
                         f"({per_mode}; all runs; tracker.max_tracks = {self.scenario.tracker.max_tracks} per mode "
                         "and run): raise tracker.max_tracks")
        modes_of: dict[str, list[str]] = {}
        for mode, target in self.untracked():
            modes_of.setdefault(target, []).append(mode)
        for target, modes in modes_of.items():
            which = ("any mode" if len(modes) == len(self.mode_names) else
                     ("mode " if len(modes) == 1 else "modes ") + ", ".join(modes))
            lines.append(f"{target}: never tracked in the window {start:g}-{end:g} s ({self.runs} run"
                         f"{'' if self.runs == 1 else 's'}, {which}): tracked_share 0, rms_htle_m left empty")
        return lines

    @cached_property
    def gospa(self) -> dict:
        """GOSPA (c = metrics.GOSPA_CUTOFF_M, p = 2) of every mode's tracks of the reported
        targets (the movers, as the all_movers figures; see ``reported_targets``) against
        their truth at the dwells ``gospa_dwells``: dict of (K', L, R) arrays gospa_m,
        localisation_m, missed, false, ospa_m (metrics.gospa_batch)."""
        if self.est.tracker is not None:  # the tracker's confirmed road tracks at every dwell
            return self.est.tracker.gospa.as_dict()
        idx = self.reported_targets[0]
        ks = self.gospa_dwells
        K, L, R, T = ks.size, len(self.mode_names), self.runs, idx.size
        est = self.est.track_en[ks][:, :, :, idx].reshape(K * L * R, T, 2)
        ok = self.est.track_valid[ks][:, :, :, idx].reshape(K * L * R, T)
        truth = np.repeat(self.world.truth_en_m[ks][:, idx], L * R, axis=0)
        g = gospa_batch(est, ok, truth, np.ones((K * L * R, T), bool), GOSPA_CUTOFF_M)
        return {k: v.reshape(K, L, R) for k, v in g.items()}

    GOSPA_MAX_DISTANCES = 20_000_000
    """Largest number of track-truth distances the GOSPA of one result forms."""

    @cached_property
    def gospa_dwells(self) -> np.ndarray:
        """The dwells ``gospa`` is evaluated at: all of them, or for a large scenario every n-th
        (n the smallest that keeps the distances under GOSPA_MAX_DISTANCES; 1 for the paper
        scenario; 21 for the dense one at 10 runs of five modes), so its time average is over those.
        With gnn / mht the tracker evaluates it at every dwell."""
        K = self.times_s.size
        if self.est.tracker is not None:
            return np.arange(K)
        per_dwell = len(self.mode_names) * self.runs * self.reported_targets[0].size ** 2
        stride = max(1, int(np.ceil(K * per_dwell / self.GOSPA_MAX_DISTANCES)))
        return np.arange(0, K, stride)

    def mean_gospa(self, mode: str, metric: str = "gospa_m") -> float:
        """Time-averaged (start_s..end_s, over ``gospa_dwells``) GOSPA of a mode, mean over the
        runs (m); ``metric="ospa_m"`` gives the OSPA (same c and p) instead."""
        li = self.mode_names.index(mode)
        return float(time_average(self.gospa[metric][:, li].mean(axis=1), self.times_s[self.gospa_dwells],
                                  *self.window()))

    def track_metrics(self, mode: str) -> dict:
        """The association's figures for a mode, over the window (start_s..end_s), mean over runs:

        ``track_purity``: share of the mover tracks' reports that came from their most frequent
        target (1 for the oracle, whose track j takes only target j's reports);
        ``identity_switches``: changes of a mover's track per run; ``false_tracks``: confirmed
        tracks on no target (time average); ``missed_share``: share of mover-dwells without a
        track; ``fiducial_updates``, ``fiducials_from_false_reports``,
        ``fiducials_from_false_tracks``: fiducial uses in the bias filter (all runs), and of
        those, on a false report or on a track whose most frequent source is clutter.
        """
        li = self.mode_names.index(mode)
        idx = self.reported_targets[0]
        missed = 1.0 - self.tracked_share(mode)  # NaN: no dwell or no target
        tr = self.est.tracker
        if tr is None:
            return {"track_purity": 1.0, "identity_switches": 0.0, "false_tracks": 0.0, "missed_share": missed,
                    "fiducial_updates": int(self.est.n_fiducials[:, li].sum()), "fiducials_from_false_reports": 0,
                    "fiducials_from_false_tracks": 0}
        purity = float(nanmean(tr.purity[li]))  # NaN: no track took a report
        return {"track_purity": purity,
                "identity_switches": float(tr.identity_switches[li][:, idx].sum(axis=1).mean()),
                "false_tracks": float(time_average(tr.false_tracks[:, li].mean(axis=1), self.times_s,
                                                   *self.window())),
                "missed_share": missed,
                "fiducial_updates": int(tr.fiducial_updates[li]),
                "fiducials_from_false_reports": int(tr.fiducials_from_false_reports[li]),
                "fiducials_from_false_tracks": int(tr.fiducials_from_false_tracks[li])}

    def summary(self) -> pd.DataFrame:
        """mode, target, rms_htle_m, runs, association, track_purity, gospa_m, ospa_m,
        identity_switches, false_tracks, missed_share, fiducials_from_false_tracks,
        dropped_tracks, tracked_share: one row per mode and moving target, plus all_movers; the
        association's figures (``track_metrics``; gospa_m and ospa_m time-averaged, mean over
        runs; dropped_tracks: branches or new tracks that found no free slot, all runs) on the
        aggregate rows only; ``tracked_share`` on every row. rms_htle_m is NaN for a target
        never tracked in the window (``untracked``, ``notes``), track_purity where no track
        took a report."""
        rows = []
        idx, agg = self.reported_targets
        names = [self.world.target_names[j] for j in idx] + [agg]
        dropped = self.est.dropped_tracks
        for li, mode in enumerate(self.mode_names):
            g = self.mean_gospa(mode)
            o = self.mean_gospa(mode, "ospa_m")
            tm = self.track_metrics(mode)
            for tgt in names:
                row = {"mode": mode, "target": tgt, "rms_htle_m": self.mean_rms_htle(mode, tgt),
                       "runs": self.runs, "association": self.scenario.tracker.association}
                agg_row = tgt == agg
                row["track_purity"] = tm["track_purity"] if agg_row else np.nan
                row["gospa_m"] = g if agg_row else np.nan
                row["ospa_m"] = o if agg_row else np.nan
                for key in ("identity_switches", "false_tracks", "missed_share", "fiducials_from_false_tracks"):
                    row[key] = tm[key] if agg_row else np.nan
                row["dropped_tracks"] = int(dropped[li]) if agg_row else np.nan
                row["tracked_share"] = self.tracked_share(mode, tgt)
                rows.append(row)
        return pd.DataFrame(rows)

    def track_quality_frame(self, lost_m: float = 50.0) -> pd.DataFrame:
        """mode, run, target, rms_htle_m, max_htle_m, lost: every reported track of every run over
        the window (start_s..end_s); lost when its HTLE exceeds lost_m there at some dwell (a
        track that left its target: with many movers, RMS figures over all tracks are ruled by
        those, medians and the lost share are not). rms_htle_m and max_htle_m are NaN (lost
        False) for a track that never existed in the window."""
        m = window_mask(self.times_s, *self.window())
        idx = self.reported_targets[0]
        h = self.htle[m][..., idx]  # (K, L, R, T)
        rms_ = np.sqrt(nanmean(h**2, axis=0))  # (L, R, T)
        mx = nanmax(h, axis=0)
        L, R, T = rms_.shape
        li, ri, ti = np.meshgrid(np.arange(L), np.arange(R), np.arange(T), indexing="ij")
        return pd.DataFrame({
            "mode": np.array(self.mode_names)[li.ravel()], "run": ri.ravel(),
            "target": np.array(self.world.target_names)[idx][ti.ravel()],
            "rms_htle_m": rms_.ravel(), "max_htle_m": mx.ravel(), "lost": (mx > lost_m).ravel(),
        })

    def htle_frame(self) -> pd.DataFrame:
        """time_s, mode, target, htle_rms_m: RMS over runs at every dwell of the window
        (time.start_s .. time.end_s), per moving target and for all_movers."""
        m = window_mask(self.times_s, *self.window())
        t = self.times_s[m]
        frames = []
        idx, agg = self.reported_targets
        for li, mode in enumerate(self.mode_names):
            for j in idx:
                frames.append(pd.DataFrame({"time_s": t, "mode": mode, "target": self.world.target_names[j],
                                            "htle_rms_m": self.htle_rms[m, li, j]}))
            frames.append(pd.DataFrame({"time_s": t, "mode": mode, "target": agg,
                                        "htle_rms_m": self.htle_rms_movers[m, li]}))
        return pd.concat(frames, ignore_index=True)

    def measurements_frame(self, run: int = 0) -> pd.DataFrame:
        """The biased measurement set of one run, with sensor, truth and true bias columns.

        False reports (clutter) have an empty target and no truth (NaN). ``track_<mode>``: the
        track each mode's association updated with the report (-1: none). With gnn / mht the
        numbers are the tracker's own per mode and run; the oracle's track j is target j."""
        w, m = self.world, self.meas
        kt, tt = np.nonzero(m.detected[:, run])  # target reports
        kf, jf = np.nonzero(m.false_valid[:, run])  # false reports: no target, no truth
        kk = np.concatenate([kt, kf])
        jj = np.concatenate([tt, w.n_targets + jf])  # the report's index in Measurements.dwell_reports
        z = np.concatenate([m.z_biased[kt, run, tt], m.false_z[kf, run, jf]])
        truth = np.concatenate([w.truth_lla[kt, tt], np.full((kf.size, 3), np.nan)])
        target = np.concatenate([np.array(w.target_names)[tt], np.full(kf.size, "")])
        s = w.dwell_sensor[kk]
        b = m.bias_true[kk, run, s]
        frame = pd.DataFrame({
            "run": run, "time_s": w.dwell_t_s[kk], "sensor": np.array(w.sensor_names)[s], "target": target,
            "range_m": z[:, 0], "azimuth_rad": z[:, 1], "range_rate_mps": z[:, 2],
            "sensor_lat_deg": np.degrees(w.sensor_lla[kk, 0]), "sensor_lon_deg": np.degrees(w.sensor_lla[kk, 1]),
            "sensor_alt_m": w.sensor_lla[kk, 2],
            "target_lat_deg": np.degrees(truth[:, 0]), "target_lon_deg": np.degrees(truth[:, 1]),
            "target_alt_m": truth[:, 2],
            "bias_x_m": b[:, 0], "bias_y_m": b[:, 1], "bias_z_m": b[:, 2],
            "bias_range_m": b[:, 3], "bias_azimuth_rad": b[:, 4],
        })
        # the track each mode's association gave the report (-1: none; the oracle's track j is target j)
        tr = self.est.tracker
        for li, mode in enumerate(self.mode_names):
            if tr is None:
                frame[f"track_{mode}"] = np.where(jj < w.n_targets, jj, -1)
            else:
                frame[f"track_{mode}"] = tr.report_track[kk, li, run, jj]
        # each dwell's false reports after its target reports
        return frame.sort_values("time_s", kind="stable", ignore_index=True)

    def tracks_frame(self, run: int = 0) -> pd.DataFrame:
        """Estimated and true positions of every track of one run, every mode and dwell."""
        w = self.world
        frames = []
        true_lla = w.truth_lla
        for li, mode in enumerate(self.mode_names):
            valid = self.est.track_valid[:, li, run]
            kk, tt = np.nonzero(valid)
            en = self.est.track_en[kk, li, run, tt]
            lla = w.frame.ground_lla(en)
            frames.append(pd.DataFrame({
                "run": run, "time_s": w.dwell_t_s[kk], "mode": mode, "target": np.array(w.target_names)[tt],
                "est_lat_deg": np.degrees(lla[:, 0]), "est_lon_deg": np.degrees(lla[:, 1]),
                "true_lat_deg": np.degrees(true_lla[kk, tt, 0]), "true_lon_deg": np.degrees(true_lla[kk, tt, 1]),
                "htle_m": self.htle[kk, li, run, tt],
            }))
        return pd.concat(frames, ignore_index=True)

    def biases_frame(self, run: int = 0) -> pd.DataFrame:
        """run, time_s, mode, sensor, component, true, estimate, sigma (estimating modes)."""
        w, est = self.world, self.est
        S = w.n_sensors
        frames = []
        for li, mode in enumerate(est.modes):
            if not mode.estimates_bias:
                continue
            for s in range(S):
                for c, comp in enumerate(BIAS_COMPONENTS):
                    frames.append(pd.DataFrame({
                        "run": run, "time_s": w.dwell_t_s, "mode": mode.name, "sensor": w.sensor_names[s],
                        "component": comp, "true": self.meas.bias_true[:, run, s, c],
                        "estimate": est.bias_est[:, li, run, s, c], "sigma": est.bias_sigma[:, li, run, s, c],
                    }))
        cols = ["run", "time_s", "mode", "sensor", "component", "true", "estimate", "sigma"]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols)

    def bias_series(self, mode: str, sensor: str, component: str, run: int = 0):
        """(times_s, true, estimate, sigma) of one bias component of one sensor in one run (SI units).

        For a mode that estimates nothing, estimate and sigma are NaN."""
        s = self.world.sensor_names.index(sensor)
        c = BIAS_COMPONENTS.index(component)
        li = self.mode_names.index(mode)
        true = self.meas.bias_true[:, run, s, c]
        if not self.est.modes[li].estimates_bias:
            nan = np.full_like(true, np.nan)
            return self.times_s, true, nan, nan
        return self.times_s, true, self.est.bias_est[:, li, run, s, c], self.est.bias_sigma[:, li, run, s, c]

    def bias_nees(self, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """Run-averaged NEES of the bias filter at each dwell in the window, and (lo, hi) band."""
        li = self.mode_names.index(mode)
        m = window_mask(self.times_s, *self.window())
        n = self.est.bias_nees[m, li]
        return nanmean(n, axis=1), np.array(nees_band(5, self.runs))  # NaN: no run had a fiducial

    def nees_frame(self) -> pd.DataFrame:
        """time_s, mode, sensor, nees_mean, band_lo, band_hi, runs, nis_mean, nis_dof, nis_band_lo,
        nis_band_hi: the bias filter's NEES of the dwell sensor's posterior, averaged over the
        runs, with its two-sided 95% chi-square band; and the NIS of the dwell's compound update
        averaged over the runs that had fiducials, its mean degrees of freedom (2 per fiducial)
        and its 95% band (the sum over those runs is chi-square with the summed dof)."""
        from scipy.stats import chi2

        lo, hi = nees_band(5, self.runs)
        frames = []
        for li, mode in enumerate(self.est.modes):
            if not mode.estimates_bias:
                continue
            # dwells with no fiducial in any run are all-NaN: NaN (empty) means and bands
            n = nanmean(self.est.bias_nees[:, li], axis=1)
            nis = self.est.bias_nis[:, li]
            has = np.isfinite(nis)
            runs_with = has.sum(axis=1)
            dof = np.where(has, 2 * self.est.n_fiducials[:, li], 0).sum(axis=1)
            nis_mean = nanmean(nis, axis=1)
            n_lo = np.where(runs_with > 0, chi2.ppf(0.025, np.maximum(dof, 1)) / np.maximum(runs_with, 1), np.nan)
            n_hi = np.where(runs_with > 0, chi2.ppf(0.975, np.maximum(dof, 1)) / np.maximum(runs_with, 1), np.nan)
            dof_mean = np.where(runs_with > 0, dof / np.maximum(runs_with, 1), np.nan)
            frames.append(pd.DataFrame({"time_s": self.times_s, "mode": mode.name,
                                        "sensor": np.array(self.world.sensor_names)[self.world.dwell_sensor],
                                        "nees_mean": n, "band_lo": lo, "band_hi": hi, "runs": self.runs,
                                        "nis_mean": nis_mean, "nis_dof": dof_mean, "nis_band_lo": n_lo,
                                        "nis_band_hi": n_hi}))
        cols = ["time_s", "mode", "sensor", "nees_mean", "band_lo", "band_hi", "runs", "nis_mean", "nis_dof",
                "nis_band_lo", "nis_band_hi"]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols)

    # -- for the dashboard: positions, covariances and footprints of one run, at every dwell

    def track_positions(self, run: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(K, L, T, 2) region-frame estimates (m) of one run and (K, L, T) track-exists flags."""
        return self.est.track_en[:, :, run], self.est.track_valid[:, :, run]

    def track_covariances(self, run: int = 0) -> np.ndarray:
        """(K, L, T, 2, 2) horizontal covariance (m^2) of every track of one run (run < covariance_runs).

        A road-constrained track's is rank one, along its road."""
        if run >= self.est.track_P_en.shape[2]:
            raise ValueError(f"run = {run}: covariances are kept for runs 0..{self.est.track_P_en.shape[2] - 1}")
        return self.est.track_P_en[:, :, run]

    def bias_footprint_cov(self, run: int = 0, modes=None, dwells=None) -> np.ndarray:
        """(K, L, S, T + 1, 2, 2): the ground footprint of each sensor's bias uncertainty.

        The bias covariance P_b of sensor s in mode l after dwell k, mapped through that
        sensor's geometry at time k to horizontal position error (m^2) at every target's
        true position and, last, at the region centre: J P_b J' with J from
        ``measurement.bias_ground_jacobian``. Modes that estimate nothing get their prior
        (the stationary bias covariance), which is what bias_comp inflates R with.
        modes : names of the modes to map (default all); the L axis follows them.
        dwells : indices of the dwells to map (default all K); the K axis follows them.
        """
        if run >= self.est.bias_P.shape[2]:
            raise ValueError(f"run = {run}: bias covariances are kept for runs 0..{self.est.bias_P.shape[2] - 1}")
        ks = np.arange(self.times_s.size) if dwells is None else np.atleast_1d(np.asarray(dwells, int))
        J = bias_jacobians(self.world, ks)  # (K', S, T + 1, 2, 5)
        idx = [self.mode_names.index(m) for m in (self.mode_names if modes is None else modes)]
        P = self.est.bias_P[ks][:, idx, run]  # (K', L, S, 5, 5)
        return np.einsum("ksp...ia,klsab,ksp...jb->klspij", J, P, J, optimize=True)

    def bias_ground_offsets(self, run: int = 0, dwells=None) -> tuple[np.ndarray, np.ndarray]:
        """How far each sensor's bias moves a report at the region centre (m, region frame).

        Returns (true (K, S, 2), estimated (K, L, S, 2)): -J b for the true bias of one run
        and for each mode's estimate (zero for modes that estimate nothing). When the
        estimate is good the two arrows coincide. dwells: indices (default all K).
        """
        ks = np.arange(self.times_s.size) if dwells is None else np.atleast_1d(np.asarray(dwells, int))
        J = bias_jacobians(self.world, ks)[:, :, -1]  # (K', S, 2, 5) at the region centre
        b_true = self.meas.bias_true[ks, run]  # (K', S, 5)
        b_est = np.where(np.array([m.estimates_bias for m in self.est.modes])[None, :, None, None],
                         self.est.bias_est[ks][:, :, run], 0.0)
        return -np.einsum("ksia,ksa->ksi", J, b_true), -np.einsum("ksia,klsa->klsi", J, b_est)

    def plot_htle(self, path, target: str = "target-3"):
        """HTLE against time, one curve per mode, in the manner of Figure 4 (PNG, to a path or file object)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
        j = self.world.target_names.index(target) if target in self.world.target_names else None
        styles = {"no_bias": "-", "surveyed": "--", "non_surveyed": "-.", "tracks": "-", "bias_comp": ":",
                  "ignore": ":"}
        m = window_mask(self.times_s, *self.window())
        for li, mode in enumerate(self.mode_names):
            curve = self.htle_rms[:, li, j] if j is not None else self.htle_rms_movers[:, li]
            mean = nanmean(curve[m])
            ax.plot(self.times_s[m], curve[m], styles.get(mode, "-"), lw=1.3,
                    label=f"{mode} ({mean:.1f} m)" if np.isfinite(mean) else f"{mode} (no track)")
        ax.set_xlabel("Time (s)")
        ax.set_ylabel("Horizontal TLE (m)")
        ax.set_title(f"HTLE -- {target if j is not None else 'all movers'}  (RMS over {self.runs} runs)")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)

    def write(self, out_dir) -> list[Path]:
        """Write the CSV files and htle.png into out_dir (created); returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, df in (("summary.csv", self.summary()), ("htle.csv", self.htle_frame()),
                         ("measurements.csv", self.measurements_frame()), ("tracks.csv", self.tracks_frame()),
                         ("biases.csv", self.biases_frame()), ("bias_nees.csv", self.nees_frame()),
                         ("track_quality.csv", self.track_quality_frame())):
            p = out / name
            df.to_csv(p, index=False)
            paths.append(p)
        p = out / "htle.png"
        self.plot_htle(p, "target-3" if "target-3" in self.world.target_names else self.reported_targets[1])
        paths.append(p)
        return paths


def sensor_positions(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Every sensor at every dwell time: (K, S, 3) region-frame east, north of its ground track
    and altitude (m), and (K, S) in-turn flags (a sensor in a turn reports nothing)."""
    def build():
        K, S = world.dwell_t_s.size, world.n_sensors
        pos = np.empty((K, S, 3))
        turn = np.empty((K, S), bool)
        for s, orb in enumerate(world.orbits):  # a few sensors
            _, lla, in_turn, en = platform_ecef(orb, world.frame.origin_lla, world.dwell_t_s)
            pos[:, s, :2], pos[:, s, 2], turn[:, s] = en, lla[:, 2], in_turn
        return pos, turn
    return world.derived("sensor_positions", build)


def bias_jacobians(world: World, dwells=None) -> np.ndarray:
    """(K', S, T + 1, 2, 5): d(located ground point)/d(bias estimate) for every sensor at the
    given dwells (indices; default all K), at every target's true position and (last) the
    region centre. Cached on the world, per dwell."""
    cache = world.derived("bias_jacobians", dict)  # dwell index -> (S, T + 1, 2, 5)
    ks = np.arange(world.dwell_t_s.size) if dwells is None else np.atleast_1d(np.asarray(dwells, int))
    todo = np.array([k for k in dict.fromkeys(ks.tolist()) if k not in cache], int)
    if todo.size:
        frame = world.frame
        centre = frame.ground(np.zeros(2))[0]
        pts = np.concatenate([world.truth_ecef[todo], np.broadcast_to(centre, (todo.size, 1, 3))], axis=1)
        X_s = np.empty((todo.size, world.n_sensors, 3))
        R_s = np.empty(X_s.shape + (3,))
        for s, orb in enumerate(world.orbits):  # a few sensors
            pt = sample_platform(orb, frame.origin_lla, world.dwell_t_s[todo])
            X_s[:, s], R_s[:, s] = pt.ecef, pt.R_enu_ecef
        J = bias_ground_jacobian(pts[:, None], X_s[:, :, None], R_s[:, :, None], frame)
        cache.update(zip(todo.tolist(), J, strict=True))
    return np.stack([cache[k] for k in ks.tolist()])


@dataclass(frozen=True)
class SceneGeometry:
    """What a map of a scenario draws that does not change with the estimator (region frame, m).

    terrain_en_m : (Ny, Nx, 2) ground positions of a decimated grid of terrain posts
    terrain_height_m : (Ny, Nx) their heights above mean sea level
    orbit_en_m : per sensor (N, 2), one lap of its ground track; orbit_in_turn : per sensor (N,) bool
    orbit_altitude_m : per sensor
    static_en_m : (Ts, 2) true static-mover positions; static_names
    mover_path_en_m : per moving target (N, 2), its true path over the run; mover_names
    """

    terrain_en_m: np.ndarray
    terrain_height_m: np.ndarray
    orbit_en_m: tuple
    orbit_in_turn: tuple
    orbit_altitude_m: tuple
    sensor_names: tuple
    static_en_m: np.ndarray
    static_names: tuple
    mover_path_en_m: tuple
    mover_names: tuple


def scene_geometry(scn: Scenario, max_posts: int = 121) -> SceneGeometry:
    """The fixed geometry of a scenario's map; terrain decimated to at most max_posts a side.

    Built once per world and max_posts (it depends on nothing else)."""
    world = prepare(scn)
    return world.derived(("scene_geometry", max_posts), lambda: _scene_geometry(world, scn, max_posts))


def _scene_geometry(world: World, scn: Scenario, max_posts: int) -> SceneGeometry:
    frame, terr = world.frame, world.frame.terrain
    lat, lon = terr.lat_posts_rad, terr.lon_posts_rad
    lat = lat[np.unique(np.linspace(0, lat.size - 1, min(max_posts, lat.size)).round().astype(int))]
    lon = lon[np.unique(np.linspace(0, lon.size - 1, min(max_posts, lon.size)).round().astype(int))]
    LA, LO = np.meshgrid(lat, lon, indexing="ij")
    h = terr.height_msl_m(LA, LO)
    X = lla2ecef(np.stack([LA, LO, terr.height_ellipsoid_m(LA, LO)], axis=-1))
    en = frame.horizontal(X)
    orbit_en, orbit_turn, alt = [], [], []
    for orb in world.orbits:  # a few sensors
        t = orb.mid_leg_time_s + np.linspace(0.0, orb.period_s, 241)
        _, lla, in_turn, e = platform_ecef(orb, frame.origin_lla, t)
        orbit_en.append(e)
        orbit_turn.append(in_turn)
        alt.append(orb.altitude_m)
    t_run = np.linspace(scn.time.track_start_s, scn.time.end_s, 201)
    paths = tuple(p.sample(t_run)[0] for p in world.paths)
    si, mi = world.static_index, world.mover_index
    geometry = SceneGeometry(
        terrain_en_m=en, terrain_height_m=h, orbit_en_m=tuple(orbit_en), orbit_in_turn=tuple(orbit_turn),
        orbit_altitude_m=tuple(alt), sensor_names=world.sensor_names,
        static_en_m=world.truth_en_m[0, si], static_names=tuple(world.target_names[j] for j in si),
        mover_path_en_m=paths, mover_names=tuple(world.target_names[j] for j in mi),
    )
    return geometry


def _mode_input_key(scn: Scenario, mode: Mode) -> str:
    """What a mode's results depend on: the scenario without the inputs it ignores."""
    data = scenario_to_dict(scn)
    for dotted in ignored_inputs(mode):
        table, _, key = dotted.partition(".")
        if key:
            data.get(table, {}).pop(key, None)
        else:
            data.pop(table, None)
    return repr(data)


_LANE_FIELDS = ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "bias_est",
                "bias_sigma", "bias_P", "bias_nees", "bias_nis", "n_fiducials")


def _merge_lanes(modes, parts: list[EstimationResult], keep=None) -> EstimationResult:
    """One engine result with the modes in ``modes`` order, from results holding them.

    keep : names to take from the first part only (an earlier result with more modes)."""
    where = {m.name: (p, i) for p in parts[1:] for i, m in enumerate(p.modes)}
    where.update({m.name: (parts[0], i) for i, m in enumerate(parts[0].modes) if keep is None or m.name in keep})
    arrays = {}
    for f in _LANE_FIELDS:
        arrays[f] = np.stack([getattr(where[m.name][0], f)[:, where[m.name][1]] for m in modes], axis=1)
    seconds = {"engine": sum(p.seconds.get("engine", 0.0) for p in parts)}
    return EstimationResult(modes=tuple(modes), seconds=seconds, **arrays)


def estimate(world: World, meas: Measurements, scn: Scenario, modes, covariance_runs: int = 1, progress=None,
             association: str | None = None) -> EstimationResult:
    """Every mode over every Monte-Carlo run of simulated measurements: the facade picks the
    association (``oracle``, ``gnn`` or ``mht``; None: the scenario's ``tracker.association``)
    and the bias estimator and hands them to the one dwell loop."""
    return run_engine(world, meas, scn, modes, covariance_runs=covariance_runs, progress=progress,
                      association=association)


def run(scn: Scenario, modes=PAPER_MODES, runs: int = 20, seed: int = 1, progress=None,
        covariance_runs: int = 1, reuse: Results | None = None) -> Results:
    """Simulate ``runs`` Monte-Carlo runs of the scenario and estimate in every mode.

    The measurements depend only on (scenario, runs, seed), so every mode sees the same
    biased measurement set (paper Sec. 5).

    reuse : an earlier Results; the modes whose inputs (``engine.ignored_inputs``) did not
    change since, with the same runs, seed and covariance_runs, are taken from it instead of
    being recomputed: a bias slider leaves ``no_bias`` as it was, a survey-accuracy slider
    touches only the surveyed modes. ``Results.recomputed`` names the modes computed anew.
    """
    if isinstance(modes, str) or (modes and isinstance(next(iter(modes)), str)):
        modes = parse_modes(modes)
    if not isinstance(runs, (int, np.integer)) or isinstance(runs, bool) or not 1 <= runs <= 10000:
        raise ValueError(f"runs = {runs!r}: must be an integer in [1, 10000]")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    t0 = time.perf_counter()
    check_run(scn, len(modes), runs)  # memory and time, refused before anything is allocated
    world = prepare(scn)
    t1 = time.perf_counter()
    meas = simulate(world, scn, runs, np.random.default_rng(seed))
    t2 = time.perf_counter()
    kept: list[str] = []
    # lanes are reused with the oracle only (the tracker's own results are not merged by lane)
    if (reuse is not None and reuse.runs == runs and reuse.seed == seed and reuse.world is world
            and scn.tracker.association == "oracle" and reuse.est.tracker is None
            and reuse.est.track_P_en.shape[2] == min(covariance_runs, runs)):
        kept = [m.name for m in modes if m.name in reuse.mode_names
                and _mode_input_key(reuse.scenario, m) == _mode_input_key(scn, m)]
    todo = tuple(m for m in modes if m.name not in kept)
    if not kept:
        est = estimate(world, meas, scn, todo, covariance_runs=covariance_runs, progress=progress)
    else:
        parts = [reuse.est]
        if todo:
            parts.append(estimate(world, meas, scn, todo, covariance_runs=covariance_runs, progress=progress))
        est = _merge_lanes(modes, parts, keep=set(kept))
    if kept:  # a kept lane that estimates nothing carries the (new) prior as its bias covariance
        sig = bias_prior(scn.bias)[0]
        for li, m in enumerate(modes):
            if m.name in kept and not m.estimates_bias:
                est.bias_P[:, li] = np.diag(sig**2)
                est.bias_sigma[:, li] = sig
    t3 = time.perf_counter()
    return Results(scn, world, meas, est, runs, seed,
                   seconds={"world": t1 - t0, "simulate": t2 - t1, "estimate": t3 - t2},
                   recomputed=tuple(m.name for m in todo))


# Figure 4 bands (issue 2): ratios to the same run's no_bias figure.
BANDS = {
    "no_bias": ("abs", 1.5, 3.5),
    "bias_comp": ("over_no_bias", 2.5, 6.0),
    "surveyed": ("over_no_bias", 0.0, 1.25),
    "non_surveyed": ("over_no_bias", 1.5, 3.5),
    "tracks": ("over_bias_comp", 0.85, np.inf),
}


def figure4_table(res: Results, target: str) -> pd.DataFrame:
    """Per mode: paper figure, ours, ours over no_bias, the band and whether we fall in it."""
    ours = {m: res.mean_rms_htle(m, target) for m in res.mode_names}
    rows = []
    for mode in res.mode_names:
        v = ours[mode]
        ratio = v / ours["no_bias"] if "no_bias" in ours else np.nan
        kind, lo, hi = BANDS.get(mode, (None, np.nan, np.nan))
        if kind == "abs":
            x, band = v, f"{lo:g}-{hi:g} m"
        elif kind == "over_no_bias":
            x, band = ratio, f"{lo:g}-{hi:g} x no_bias"
        elif kind == "over_bias_comp":
            x = v / ours["bias_comp"] if "bias_comp" in ours else np.nan
            band = f">= {lo:g} x bias_comp"
        else:
            x, band = np.nan, ""
        ok = bool(lo <= x <= hi) if kind else None
        rows.append({"target": target, "mode": mode, "paper_m": PAPER_FIGURE4_M.get(mode, np.nan),
                     "ours_m": v, "ours_over_no_bias": ratio, "band": band, "in_band": ok})
    df = pd.DataFrame(rows)
    if {"surveyed", "non_surveyed", "bias_comp"} <= set(ours):
        order_ok = ours["surveyed"] < ours["non_surveyed"] < ours["bias_comp"]
        df.attrs["order_ok"] = order_ok
    return df


def figure4_target(res: Results) -> str:
    """The single target of the Figure 4 table: the paper's target-3 where the scenario has a
    moving target of that name, else its first moving target (or the static aggregate)."""
    movers = [res.world.target_names[j] for j in res.world.mover_index]
    if "target-3" in movers:
        return "target-3"
    return movers[0] if movers else res.reported_targets[1]


def reproduce(runs: int = 30, seed: int = 1, scenario_path=DEFAULT_SCENARIO, progress=None):
    """Run a scenario's five paper curves (by default the paper scenario); return (Results,
    table for its Figure 4 target -- ``figure4_target`` -- and the aggregate of all movers)."""
    scn = load_scenario(scenario_path)
    res = run(scn, PAPER_MODES, runs=runs, seed=seed, progress=progress)
    targets = dict.fromkeys((figure4_target(res), res.reported_targets[1]))
    table = pd.concat([figure4_table(res, t) for t in targets], ignore_index=True)
    return res, table
