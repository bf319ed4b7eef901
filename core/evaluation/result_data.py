"""What the evaluation modules read of a result: the ``ResultData`` protocol.

``core.evaluation.results.Results`` is a container: it holds what a Monte-Carlo run produced
and names its figures, each computed by a function of an evaluation module that takes the
result as its first argument (``result_metrics``, ``intervals``, ``tables``, ``consistency``,
``observability``, ``plots``, ``files``, ``scene``, ``report``). Those functions annotate that
argument with this protocol, so none of them imports ``results`` (no import cycle, type-checking
ones included). This module imports no evaluation module: it is the leaf they all share.

The figures some functions read from the result rather than compute again are its cached ones
(``htle``, ``pcrlb``, ``gospa``, ``rms_htle_bootstrap``, the summary), computed once per result.
Shapes: K dwells, L modes, R runs, T targets, S sensors.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from pathlib import Path

    import numpy as np
    import pandas as pd

    from core.estimation.results import EstimationResult
    from core.models.world import World
    from core.scenario import Scenario
    from core.simulation import Measurements


class ResultData(Protocol):
    """A result as the evaluation modules read it (``core.evaluation.results.Results`` is one)."""

    scenario: Scenario
    world: World
    meas: Measurements
    est: EstimationResult
    runs: int
    """Monte-Carlo runs (R)."""
    seed: int
    """The seed of the run's generator (the bootstrap's resamples are seeded by it too)."""

    @property
    def mode_names(self) -> tuple[str, ...]: ...
    @property
    def sensor_names(self) -> tuple[str, ...]: ...
    @property
    def times_s(self) -> np.ndarray:
        """(K,) dwell times (s)."""
    @property
    def reported_targets(self) -> tuple[np.ndarray, str]:
        """Indices of the targets the figures are about, and the name of their aggregate."""
    def window(self) -> tuple[float, float]:
        """The averaging window (start_s, end_s)."""

    # the cached figures
    @property
    def htle(self) -> np.ndarray:
        """(K, L, R, T) HTLE (m), NaN where no track exists."""
    @property
    def htle_rms(self) -> np.ndarray:
        """(K, L, T) RMS HTLE over the runs (m)."""
    @property
    def htle_rms_movers(self) -> np.ndarray:
        """(K, L) RMS HTLE over the runs and the reported targets (m)."""
    @property
    def pcrlb(self) -> Any:
        """The bound (``pcrlb.PCRLB``), or None when it is not computed."""
    @property
    def gospa(self) -> dict:
        """(K', L, R) arrays gospa_m, localisation_m, missed, false, ospa_m at ``gospa_dwells``."""
    @property
    def gospa_dwells(self) -> np.ndarray:
        """(K',) the dwell indices ``gospa`` is evaluated at."""
    @property
    def rms_htle_bootstrap(self) -> Any:
        """The bootstrap over the runs (``intervals.RunBootstrap``)."""
    def summary_columns(self) -> dict[str, np.ndarray]: ...
    def summary(self) -> pd.DataFrame: ...

    # the named figures
    def mean_rms_htle(self, mode: str, target: str = "all_movers") -> float: ...
    def pcrlb_curve(self, mode: str, target: str = "all_movers") -> np.ndarray: ...
    def mean_pcrlb(self, mode: str, target: str = "all_movers") -> float: ...
    def mean_gospa(self, mode: str, metric: str = "gospa_m") -> float: ...
    def tracked_share(self, mode: str, target: str = "all_movers") -> float: ...
    def track_metrics(self, mode: str) -> dict: ...
    def untracked(self) -> list[tuple[str, str]]: ...
    def notes(self) -> list[str]: ...
    def rank_modes(self, a: str, b: str, target: str = "all_movers") -> Any:
        """``intervals.Ranking`` of mode a against mode b."""
    def bias_series(self, mode: str, sensor: str, component: str, run: int = 0) -> tuple: ...
    def sensor_positions(self) -> tuple[np.ndarray, np.ndarray]: ...
    def nees_frame(self) -> pd.DataFrame: ...
    def track_nees_frame(self) -> pd.DataFrame: ...
    def observability_frame(self) -> pd.DataFrame: ...
    def plot_htle(self, path: str | Path, target: str = "target-3") -> None: ...
