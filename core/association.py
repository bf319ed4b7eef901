"""Report-to-track association.

The tracker receives the dwell's reports and, for every track, the predicted measurement and
gradient from the bias-aware measurement-prediction step; it returns, for every track, the
index of the report assigned to it (-1 for none). The filters then update with that report.
A multiple-hypothesis tracker plugs in here with the same signature.
"""
from __future__ import annotations

import numpy as np

ASSOCIATORS = ("oracle",)


def associate_oracle(report_target, report_valid, n_tracks):
    """Truth-label association ("oracle"): track j takes the report of target j.

    Parameters
    ----------
    report_target : (N,) int, true target index of each report (distinct labels)
    report_valid : (..., N) bool, report present in this dwell
    n_tracks : int

    Returns
    -------
    (..., n_tracks) int: report index for each track, -1 where the target was not reported.
    """
    report_target = np.asarray(report_target)
    out = np.full((*report_valid.shape[:-1], n_tracks), -1, dtype=np.int64)
    out[..., report_target] = np.where(report_valid, np.arange(report_target.size), -1)
    return out
