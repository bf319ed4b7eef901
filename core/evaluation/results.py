"""The result of one Monte-Carlo run of a scenario over several modes: a container with named accessors.

``Results`` holds what a run produced (scenario, world, measurements, the estimation) and
names its figures; it computes none itself. Each accessor is one call of a function of the
evaluation modules, which take the result as their first argument and never import this module
(they read it as a ``result_data.ResultData``): the HTLE, GOSPA, track figures and the bound
(``result_metrics``), the intervals (``intervals``), the tables and notes (``tables``), the
figures (``plots``), the files ``gmti-bias run`` writes (``files``), and the scene the dashboard
draws (``scene``). The costly figures are computed once per result (``cached_property``). It
never runs an estimation: ``core.api.run`` does, and returns one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.estimation.results import EstimationResult
from core.evaluation import consistency, files, intervals, observability, plots, result_metrics, scene, tables
from core.evaluation.metrics import htle_m, rms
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
        """Every sensor at every dwell: (K, S, 3) region-frame positions and (K, S) in-turn flags
        (``scene.sensor_positions``)."""
        return scene.sensor_positions(self)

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
        """Targets the figures are about and the name of their aggregate (``result_metrics.reported_targets``)."""
        return result_metrics.reported_targets(self.world)

    @cached_property
    def htle_rms_movers(self) -> np.ndarray:
        """(K, L) RMS over runs and the reported targets (``result_metrics.htle_rms_reported``)."""
        return result_metrics.htle_rms_reported(self)

    def window(self):
        return self.scenario.time.start_s, self.scenario.time.end_s

    def mean_rms_htle(self, mode: str, target: str = "all_movers") -> float:
        """Time-averaged RMS HTLE (m) of a mode for a target or the aggregate (``result_metrics.mean_rms_htle``)."""
        return result_metrics.mean_rms_htle(self, mode, target)

    def all_movers_over_median_track(self, mode: str, resamples: int = 1000, seed: int = 0) -> dict:
        """The all-movers RMS HTLE over the median track's, with its run-bootstrap interval
        (``result_metrics.all_movers_over_median_track``)."""
        return result_metrics.all_movers_over_median_track(self, mode, resamples, seed)

    def worst_track_error(self, mode: str, run: int = 0) -> dict:
        """One run's largest track error and the track's claim there (``result_metrics.worst_track_error``)."""
        return result_metrics.worst_track_error(self, mode, run)

    @cached_property
    def pcrlb(self):
        """The posterior CRLB of every mode's information set, computed on first use (about 1 s),
        or None for too large a joint state (``result_metrics.pcrlb``)."""
        return result_metrics.pcrlb(self)

    PCRLB_MAX_RUNS = result_metrics.PCRLB_MAX_RUNS
    """Runs the bound is computed from (the first ones)."""
    PCRLB_MAX_STATES = result_metrics.PCRLB_MAX_STATES
    """Largest joint state (biases, used static movers, movers) the bound is computed for."""

    def pcrlb_curve(self, mode: str, target: str = "all_movers") -> np.ndarray:
        """(K,) the bound on the RMS HTLE of a target or the aggregate (``result_metrics.pcrlb_curve``)."""
        return result_metrics.pcrlb_curve(self, mode, target)

    @property
    def pcrlb_ready(self) -> bool:
        """Whether ``pcrlb`` has been computed already (it is computed on first use, about a
        second): a page can draw the HTLE first and the bound once it is there."""
        return "pcrlb" in self.__dict__

    def pcrlb_bias(self, mode: str, sensor: str, component: str) -> np.ndarray:
        """(K,) the bound on one bias component of one sensor (``result_metrics.pcrlb_bias``)."""
        return result_metrics.pcrlb_bias(self, mode, sensor, component)

    def mean_pcrlb(self, mode: str, target: str = "all_movers") -> float:
        """The bound time-averaged over the window (m; ``result_metrics.mean_pcrlb``)."""
        return result_metrics.mean_pcrlb(self, mode, target)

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
        """Share of the window's dwells at which a target had a track (``result_metrics.tracked_share``)."""
        return result_metrics.tracked_share(self, mode, target)

    def untracked(self) -> list[tuple[str, str]]:
        """(mode, target) of every reported target never tracked in the window (``result_metrics.untracked``)."""
        return result_metrics.untracked(self)

    def notes(self) -> list[str]:
        """One-line notes on the summary for the command line and the page (``tables.notes``)."""
        return tables.notes(self)

    @cached_property
    def gospa(self) -> dict:
        """GOSPA of every mode's tracks of the reported targets at the dwells ``gospa_dwells``:
        dict of (K', L, R) arrays (``result_metrics.gospa``)."""
        return result_metrics.gospa(self)

    GOSPA_MAX_DISTANCES = result_metrics.GOSPA_MAX_DISTANCES
    """Largest number of track-truth distances the GOSPA of one result forms."""

    @cached_property
    def gospa_dwells(self) -> np.ndarray:
        """The dwells ``gospa`` is evaluated at (``result_metrics.gospa_dwells``)."""
        return result_metrics.gospa_dwells(self)

    def mean_gospa(self, mode: str, metric: str = "gospa_m") -> float:
        """Time-averaged GOSPA (or OSPA) of a mode, mean over the runs (m; ``result_metrics.mean_gospa``)."""
        return result_metrics.mean_gospa(self, mode, metric)

    def track_metrics(self, mode: str) -> dict:
        """The association's figures for a mode over the window (``result_metrics.track_metrics``)."""
        return result_metrics.track_metrics(self, mode)

    def bias_series(self, mode: str, sensor: str, component: str, run: int = 0):
        """(times_s, true, estimate, sigma) of one bias component (``result_metrics.bias_series``)."""
        return result_metrics.bias_series(self, mode, sensor, component, run)

    def bias_nees(self, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """Run-averaged bias NEES in the window and its band (``result_metrics.bias_nees``)."""
        return result_metrics.bias_nees(self, mode)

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
        return consistency.track_nees_frame(self)

    def observability_frame(self) -> pd.DataFrame:
        """Eigen-directions of each estimating mode's and sensor's bias information (``observability``)."""
        return observability.observability_frame(self)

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
        """(K, L, S, T + 1, 2, 2) ground footprint of each sensor's bias uncertainty (``scene.bias_footprint_cov``)."""
        return scene.bias_footprint_cov(self, run, modes, dwells)

    def bias_ground_offsets(self, run: int = 0, dwells=None) -> tuple[np.ndarray, np.ndarray]:
        """How far each sensor's true and estimated bias move a report at the region centre (m;
        ``scene.bias_ground_offsets``)."""
        return scene.bias_ground_offsets(self, run, dwells)
