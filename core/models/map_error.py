"""The road map's error as the trackers model it: each mover's mapped road is off its true road
by a lateral offset of known variance, which a prediction on that road adds to its R
(``kernels.steps.road_predict``). The simulation draws the offsets themselves
(``simulation.map_error_offsets``)."""
from __future__ import annotations

import numpy as np


def map_error_variances(scn) -> np.ndarray:
    """(Tm,) the lateral variance of each mover's mapped road (m^2): ``map_error_sigma_m``
    squared, what the trackers take as known map uncertainty (0: an exact map)."""
    return np.array([t.map_error_sigma_m for t in scn.targets], dtype=float) ** 2
