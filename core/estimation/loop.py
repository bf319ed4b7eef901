"""The one dwell loop: the paper's Fig. 3 over every mode, Monte-Carlo run and target at once.

Modes are a leading array axis ("lanes") next to the runs and the targets, so one loop over
the dwells processes every mode, run and target together:

    for each dwell k of sensor s:
        bias time update of sensor s (OU, exact)                       bias estimator
        time update and bias-aware measurement prediction of tracks    association
        association of the dwell's reports to tracks                   association
        target update, track management, track initiation             association
        compound bias update of sensor s from the fiducial tracks     bias estimator
        recording                                                       both

The two strategies (``interfaces.Association``, ``interfaces.BiasEstimator``) are picked by
the facade (``core.api.estimate``); this package imports nothing from ``core.tracking``.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from core.estimation.interfaces import Association, BiasEstimator, Dwell, Record
from core.estimation.results import EstimationResult


def run_estimation(world, modes, n_runs: int, association: Association, bias: BiasEstimator,
                   covariance_runs: int = 1, progress=None) -> EstimationResult:
    """Run every mode over every Monte-Carlo run; see the module docstring.

    progress : callable(done_dwells, total_dwells) or None, called every 25 dwells.
    """
    t_start = time.perf_counter()
    modes = tuple(modes)
    K = world.dwell_t_s.size
    out = Record.allocate(K, len(modes), n_runs, min(covariance_runs, n_runs), world.n_targets, world.n_sensors)
    t_bias = 0.0
    t_prev = float(world.dwell_t_s[0])
    for k in range(K):  # the hot loop: over dwells only
        dwell = Dwell.of(world, k, t_prev)
        t_prev = dwell.t_s
        t0 = time.perf_counter()
        prediction = bias.predict(dwell)
        t_bias += time.perf_counter() - t0
        association.predict(dwell, prediction)
        association.associate(dwell, prediction)
        association.update(dwell, prediction)
        fiducials = association.fiducials(dwell)
        t0 = time.perf_counter()
        bias.update(dwell, prediction, fiducials, out)
        t_bias += time.perf_counter() - t0
        association.record(dwell, out)
        bias.record(k, out)
        if progress is not None and (k % 25 == 24 or k == K - 1):
            progress(k + 1, K)

    np.sqrt(out.bias_sigma, out=out.bias_sigma)
    seconds = {"engine": time.perf_counter() - t_start, "bias_steps": t_bias, **association.seconds()}
    arrays = {f.name: getattr(out, f.name) for f in dataclasses.fields(Record)}  # the result's array fields
    return EstimationResult(modes=modes, seconds=seconds, tracker=association.result(), **arrays)
