"""The result of one Monte-Carlo run of a scenario over several modes, and its figures.

``Results`` holds what a run produced (scenario, world, measurements, the estimation) and
computes its figures from them: the HTLE, GOSPA and track figures (``metrics``), the tables
(``tables``), the HTLE figure (``plots``), the files ``gmti-bias run`` writes (``files``), and the
map geometry the dashboard draws (``core.models.measurement.bias_jacobians``). It never runs an
estimation: ``core.api.run`` does, and returns one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.estimation.results import EstimationResult
from core.evaluation import files, intervals, plots, tables
from core.evaluation.metrics import (
    GOSPA_CUTOFF_M,
    gospa_batch,
    htle_m,
    nanmean,
    nees_band,
    rms,
    time_average,
    window_mask,
)
from core.geometry.platforms import sensor_ground_tracks
from core.models.bias_dynamics import BIAS_COMPONENTS
from core.models.measurement import bias_jacobians
from core.scenario import Scenario
from core.simulation import Measurements, World

if TYPE_CHECKING:
    import pandas as pd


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

    def sensor_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Every sensor at every dwell: (K, S, 3) region-frame east, north of its ground track and
        altitude (m), and (K, S) in-turn flags (a sensor in a turn reports nothing)."""
        w = self.world
        return w.derived("sensor_positions",
                         lambda: sensor_ground_tracks(w.orbits, w.frame.origin_lla, w.dwell_t_s))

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

    @cached_property
    def pcrlb(self):
        """The posterior CRLB of every mode's information set (``evaluation.pcrlb.PCRLB``),
        computed on first use from the first ``PCRLB_MAX_RUNS`` runs (the bound depends on a run
        only through its detections and true bias; about 1 s for the paper's five modes at 10
        runs), or None when its joint state would exceed ``PCRLB_MAX_STATES`` (its cost grows
        as the cube of the states: the dense grid's 100 movers would take minutes)."""
        import dataclasses

        from core.evaluation.pcrlb import pcrlb

        w = self.world
        U = min(self.scenario.fiducials.static_movers_used, w.static_index.size)
        if 5 * w.n_sensors + 2 * U + 2 * w.mover_index.size > self.PCRLB_MAX_STATES:
            return None
        n = min(self.runs, self.PCRLB_MAX_RUNS)
        m = self.meas
        if n < m.n_runs:
            m = dataclasses.replace(m, **{f.name: (getattr(m, f.name)[:n] if f.name == "survey_en_m"
                                                   else getattr(m, f.name)[:, :n]) for f in dataclasses.fields(m)})
        return pcrlb(w, m, self.scenario, self.est.modes)

    PCRLB_MAX_RUNS = 10
    """Runs the bound is computed from (the first ones)."""
    PCRLB_MAX_STATES = 80
    """Largest joint state (biases, used static movers, movers) the bound is computed for."""

    def pcrlb_curve(self, mode: str, target: str = "all_movers") -> np.ndarray:
        """(K,) the bound on the RMS HTLE of a target (or of the reported targets) at every dwell."""
        li = self.mode_names.index(mode)
        if self.pcrlb is None:
            return np.full(self.times_s.size, np.nan)
        if target in self.world.target_names:
            return self.pcrlb.htle_m[:, li, self.world.target_names.index(target)]
        return self.pcrlb.htle_reported_m[:, li]

    @property
    def pcrlb_ready(self) -> bool:
        """Whether ``pcrlb`` has been computed already (it is computed on first use, about a
        second): a page can draw the HTLE first and the bound once it is there."""
        return "pcrlb" in self.__dict__

    def pcrlb_bias(self, mode: str, sensor: str, component: str) -> np.ndarray:
        """(K,) the bound on the RMS error of one bias component (``BIAS_COMPONENTS``) of one
        sensor after every dwell (SI units: m, or rad for the azimuth), the bias block of the
        mode's bound (``PCRLB.bias``): 0 where the biases are known (no_bias), NaN when the
        bound is not computed (``pcrlb`` None)."""
        li = self.mode_names.index(mode)
        if self.pcrlb is None:
            return np.full(self.times_s.size, np.nan)
        return self.pcrlb.bias[:, li, self.world.sensor_names.index(sensor), BIAS_COMPONENTS.index(component)]

    def mean_pcrlb(self, mode: str, target: str = "all_movers") -> float:
        """The bound time-averaged over the window as ``mean_rms_htle`` averages the HTLE (m)."""
        return float(time_average(self.pcrlb_curve(mode, target), self.times_s, *self.window()))

    @cached_property
    def rms_htle_bootstrap(self) -> intervals.RunBootstrap:
        """Bootstrap over the runs of ``mean_rms_htle`` for every mode and reported target and
        the aggregate, one set of resamples for all (``intervals.bootstrap_rms_htle``): the
        summary's intervals, the Figure 4 table's paired ratios, ``intervals.rank_modes``."""
        return intervals.bootstrap_rms_htle(self)

    def rank_modes(self, a: str, b: str, target: str = "all_movers") -> intervals.Ranking:
        """Mode a against mode b on the time-averaged RMS HTLE, with the paired 95 % interval of
        a - b over the runs: "a < b", "a > b" or "unresolved" (``intervals.rank_modes``)."""
        return intervals.rank_modes(self, a, b, target)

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
        if self.pcrlb is None:
            lines.append(f"pcrlb_m left empty: the bound's joint state would exceed {self.PCRLB_MAX_STATES} states "
                         "(its cost grows as their cube)")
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

    # -- the tables (core.evaluation.tables), the figure (plots) and the files (files)

    @cached_property
    def _summary_columns(self) -> dict[str, np.ndarray]:
        columns = tables.summary_columns(self)
        for a in columns.values():
            a.flags.writeable = False
        return columns

    def summary_columns(self) -> dict[str, np.ndarray]:
        """``summary``'s columns as NumPy arrays, without pandas (``tables.summary_columns``;
        computed once per result, read-only arrays)."""
        return dict(self._summary_columns)

    @cached_property
    def _summary(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame({k: np.array(v) for k, v in self._summary_columns.items()})

    def summary(self) -> pd.DataFrame:
        """One row per mode and reported target, plus the aggregate (``tables.summary_columns`` as
        a pandas frame; computed once per result, a copy each call)."""
        return self._summary.copy()

    def track_quality_frame(self, lost_m: float = 50.0) -> pd.DataFrame:
        """Every reported track of every run over the window (``tables.track_quality_frame``)."""
        return tables.track_quality_frame(self, lost_m)

    def htle_frame(self) -> pd.DataFrame:
        """RMS HTLE over runs at every dwell of the window (``tables.htle_frame``)."""
        return tables.htle_frame(self)

    def measurements_frame(self, run: int = 0) -> pd.DataFrame:
        """The biased measurement set of one run (``tables.measurements_frame``)."""
        return tables.measurements_frame(self, run)

    def tracks_frame(self, run: int = 0) -> pd.DataFrame:
        """Estimated and true positions of every track of one run (``tables.tracks_frame``)."""
        return tables.tracks_frame(self, run)

    def biases_frame(self, run: int = 0) -> pd.DataFrame:
        """True and estimated biases of one run, estimating modes (``tables.biases_frame``)."""
        return tables.biases_frame(self, run)

    def nees_frame(self) -> pd.DataFrame:
        """The bias filter's NEES and NIS with their bands (``tables.nees_frame``)."""
        return tables.nees_frame(self)

    def track_nees_frame(self) -> pd.DataFrame:
        """The tracks' NEES per mode, target class and state, with its bands (``consistency``)."""
        from core.evaluation import consistency

        return consistency.track_nees_frame(self)

    def observability_frame(self) -> pd.DataFrame:
        """Eigen-directions of each estimating mode's and sensor's bias information (``observability``)."""
        from core.evaluation.observability import observability_frame
        return observability_frame(self)

    def plot_htle(self, path, target: str = "target-3"):
        """HTLE against time, one curve per mode, as Figure 4 (PNG; ``plots.plot_htle``)."""
        plots.plot_htle(self, path, target)

    def write(self, out_dir, outputs=None) -> list[Path]:
        """Write the CSV files and htle.png into out_dir (created), or only ``outputs``
        (``files.OUTPUTS``); returns the paths (``files.write``)."""
        return files.write(self, out_dir, outputs)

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
        ``measurement.bias_jacobians``. Modes that estimate nothing get their prior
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
