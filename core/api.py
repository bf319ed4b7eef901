"""The facade of ``core``: what the command line and the dashboard call, and nothing else.

    scn = load_scenario("scenarios/paper_eds1.toml")
    res = run(scn, modes=PAPER_MODES, runs=20, seed=1)
    res.summary()            # pandas DataFrame: mode, target, rms_htle_m, runs
    res.write("out/")        # summary.csv, htle.csv, measurements.csv, tracks.csv, biases.csv, htle.png
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from .bias_dynamics import BIAS_COMPONENTS
from .engine import PAPER_MODES, EstimationResult, Mode, parse_mode, run_engine
from .metrics import htle_m, nees_band, rms, time_average, window_mask
from .scenario import Scenario, ScenarioError, load_scenario, scenario_to_toml, with_overrides
from .simulation import Measurements, World, build_world, simulate

__all__ = [
    "PAPER_MODES", "PAPER_FIGURE4_M", "Results", "Scenario", "ScenarioError", "load_scenario",
    "scenario_to_toml", "with_overrides", "parse_modes", "prepare", "run", "reproduce",
    "DEFAULT_SCENARIO",
]

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_eds1.toml"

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


_WORLD_CACHE: dict = {}


def prepare(scn: Scenario) -> World:
    """Build (and cache by scenario value) the deterministic world of a scenario."""
    key = repr(scn)
    w = _WORLD_CACHE.get(key)
    if w is None:
        if len(_WORLD_CACHE) > 8:
            _WORLD_CACHE.clear()
        w = build_world(scn)
        _WORLD_CACHE[key] = w
    return w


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

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.est.modes)

    @property
    def times_s(self) -> np.ndarray:
        return self.world.dwell_t_s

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
        """Time-averaged RMS HTLE (m) of a mode for a target or the aggregate ('all_movers')."""
        li = self.mode_names.index(mode)
        if target in ("all_movers", "all_static"):
            curve = self.htle_rms_movers[:, li]
        else:
            curve = self.htle_rms[:, li, self.world.target_names.index(target)]
        return float(time_average(curve, self.times_s, *self.window()))

    def summary(self) -> pd.DataFrame:
        """mode, target, rms_htle_m, runs: one row per mode and moving target, plus all_movers."""
        rows = []
        idx, agg = self.reported_targets
        names = [self.world.target_names[j] for j in idx] + [agg]
        for mode in self.mode_names:
            for tgt in names:
                rows.append({"mode": mode, "target": tgt, "rms_htle_m": self.mean_rms_htle(mode, tgt),
                             "runs": self.runs})
        return pd.DataFrame(rows)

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
        """The biased measurement set of one run, with sensor, truth and true bias columns."""
        w, m = self.world, self.meas
        det = m.detected[:, run]
        kk, tt = np.nonzero(det)
        z = m.z_biased[kk, run, tt]
        s = w.dwell_sensor[kk]
        b = m.bias_true[kk, run, s]
        return pd.DataFrame({
            "run": run, "time_s": w.dwell_t_s[kk], "sensor": np.array(w.sensor_names)[s],
            "target": np.array(w.target_names)[tt],
            "range_m": z[:, 0], "azimuth_rad": z[:, 1], "range_rate_mps": z[:, 2],
            "sensor_lat_deg": np.degrees(w.sensor_lla[kk, 0]), "sensor_lon_deg": np.degrees(w.sensor_lla[kk, 1]),
            "sensor_alt_m": w.sensor_lla[kk, 2],
            "target_lat_deg": np.degrees(w.truth_lla[kk, tt, 0]), "target_lon_deg": np.degrees(w.truth_lla[kk, tt, 1]),
            "target_alt_m": w.truth_lla[kk, tt, 2],
            "bias_x_m": b[:, 0], "bias_y_m": b[:, 1], "bias_z_m": b[:, 2],
            "bias_range_m": b[:, 3], "bias_azimuth_rad": b[:, 4],
        })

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

    def bias_nees(self, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """Run-averaged NEES of the bias filter at each dwell in the window, and (lo, hi) band."""
        li = self.mode_names.index(mode)
        m = window_mask(self.times_s, *self.window())
        n = self.est.bias_nees[m, li]
        return np.nanmean(n, axis=1), np.array(nees_band(5, self.runs))

    def nees_frame(self) -> pd.DataFrame:
        """time_s, mode, sensor, nees_mean, band_lo, band_hi, runs: the bias filter's NEES of the
        dwell sensor's posterior, averaged over the runs, with its two-sided 95% chi-square band."""
        lo, hi = nees_band(5, self.runs)
        frames = []
        for li, mode in enumerate(self.est.modes):
            if not mode.estimates_bias:
                continue
            with warnings.catch_warnings():  # dwells with no fiducial are all-NaN: NaN mean
                warnings.simplefilter("ignore", RuntimeWarning)
                n = np.nanmean(self.est.bias_nees[:, li], axis=1)
            frames.append(pd.DataFrame({"time_s": self.times_s, "mode": mode.name,
                                        "sensor": np.array(self.world.sensor_names)[self.world.dwell_sensor],
                                        "nees_mean": n, "band_lo": lo, "band_hi": hi, "runs": self.runs}))
        cols = ["time_s", "mode", "sensor", "nees_mean", "band_lo", "band_hi", "runs"]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols)

    def plot_htle(self, path, target: str = "target-3"):
        """HTLE against time, one curve per mode, in the manner of Figure 4 (PNG)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
        j = self.world.target_names.index(target) if target in self.world.target_names else None
        styles = {"no_bias": "-", "surveyed": "--", "non_surveyed": "-.", "tracks": "-", "bias_comp": ":", "ignore": ":"}
        m = window_mask(self.times_s, *self.window())
        for li, mode in enumerate(self.mode_names):
            curve = self.htle_rms[:, li, j] if j is not None else self.htle_rms_movers[:, li]
            ax.plot(self.times_s[m], curve[m], styles.get(mode, "-"), lw=1.3,
                    label=f"{mode} ({np.nanmean(curve[m]):.1f} m)")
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
                         ("biases.csv", self.biases_frame()), ("bias_nees.csv", self.nees_frame())):
            p = out / name
            df.to_csv(p, index=False)
            paths.append(p)
        p = out / "htle.png"
        self.plot_htle(p, "target-3" if "target-3" in self.world.target_names else self.reported_targets[1])
        paths.append(p)
        return paths


MAX_BYTES = 8 * 2**30
"""Largest working set a run may need (the machines here have 24 GiB)."""


def estimated_bytes(world: World, n_modes: int, runs: int) -> int:
    """Memory of a run's arrays: measurements (K x R x T) and per-dwell results (K x L x R x ...)."""
    K, T, S = world.dwell_t_s.size, world.n_targets, world.n_sensors
    meas = K * runs * (T * (3 * 2 + 1) + S * 5) * 8
    est = K * n_modes * runs * (T * (2 + 2) * 8 + T + S * 5 * 2 * 8 + 16)
    return int(1.5 * (meas + est))  # temporaries of the result tables included


def run(scn: Scenario, modes=PAPER_MODES, runs: int = 20, seed: int = 1, progress=None,
        covariance_runs: int = 1) -> Results:
    """Simulate ``runs`` Monte-Carlo runs of the scenario and estimate in every mode.

    The measurements depend only on (scenario, runs, seed), so every mode sees the same
    biased measurement set (paper Sec. 5).
    """
    if isinstance(modes, str) or (modes and isinstance(next(iter(modes)), str)):
        modes = parse_modes(modes)
    if not isinstance(runs, (int, np.integer)) or isinstance(runs, bool) or not 1 <= runs <= 10000:
        raise ValueError(f"runs = {runs!r}: must be an integer in [1, 10000]")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    t0 = time.perf_counter()
    world = prepare(scn)
    need = estimated_bytes(world, len(modes), runs)
    if need > MAX_BYTES:
        per_run = estimated_bytes(world, len(modes), 1)
        raise ValueError(f"runs = {runs}: needs about {need / 2**30:.1f} GiB for {len(modes)} modes of this scenario; "
                         f"at most {int(MAX_BYTES // per_run)} runs fit in {MAX_BYTES / 2**30:.0f} GiB")
    t1 = time.perf_counter()
    meas = simulate(world, scn, runs, np.random.default_rng(seed))
    t2 = time.perf_counter()
    est = run_engine(world, meas, scn, modes, covariance_runs=covariance_runs, progress=progress)
    t3 = time.perf_counter()
    return Results(scn, world, meas, est, runs, seed,
                   seconds={"world": t1 - t0, "simulate": t2 - t1, "estimate": t3 - t2})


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


def reproduce(runs: int = 30, seed: int = 1, scenario_path=DEFAULT_SCENARIO, progress=None):
    """Run the paper scenario's five curves; return (Results, table for target-3 and all movers)."""
    scn = load_scenario(scenario_path)
    res = run(scn, PAPER_MODES, runs=runs, seed=seed, progress=progress)
    table = pd.concat([figure4_table(res, "target-3"), figure4_table(res, "all_movers")], ignore_index=True)
    return res, table
