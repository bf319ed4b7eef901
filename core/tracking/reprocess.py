"""Re-processing on recognition for the coupled estimator (``coupled.CoupledEstimator``, which
takes these methods; its module docstring says why and what was measured): a rollback of a
problem's joint state to each candidate onset of a window, the window's reports run again with a
mover's IMM held on the manoeuvre model, the run of largest likelihood kept (the Willsky-Jones
onset search, done by re-running the filter; Willsky and Jones, "A generalized likelihood ratio
approach to the detection and estimation of jumps in linear systems", IEEE TAC 21(1), 1976).
Tested: tests/tracking/test_coupled_reprocess.py."""
from __future__ import annotations

import copy

import numpy as np

from core.estimation.interfaces import Dwell
from core.tracking.parallel import thread_chunks


class Reprocessing:
    """The re-processing of ``coupled.CoupledEstimator`` (its state: ``_history``, ``forced``,
    ``loglik``, ``k_high``, ``reprocessed``; its settings ``reprocess_window``, ``_stride``,
    ``_threshold``)."""

    _PER_ROW = ("x", "P", "mu", "xj", "Pj", "c", "started", "valid", "out1", "out2", "t_report", "forced")

    def _snapshot(self) -> dict:
        return {a: getattr(self, a).copy() for a in self._PER_ROW}

    def _reprocess(self, dwell: Dwell) -> None:
        """Re-processing on recognition (the Willsky-Jones idea, by re-running the filter): where
        a mover's manoeuvre probability crosses ``reprocess_threshold`` for the first time in
        ``reprocess_window`` dwells, the problem's joint state is rolled back to each dwell of the
        window in turn, and the window's reports are run again with that mover's IMM held on the
        manoeuvre model from there on (``forced``); the onset whose run gives the window's reports
        the largest likelihood (the original run, the IMM's own, among them) is kept, and the
        window's history becomes that run's (so a later re-processing rolls back onto it, holds
        included). Until a ramp is recognised the quiet model explains the mover's innovations
        partly by the biases, which every track shares; run again from the onset, the ramp's
        reports never reach them through the quiet model.

        History entry i (``_history``, the last ``reprocess_window`` dwells): its dwell, the state
        before its time update, its reports z and has, its log-likelihood per problem (the
        reports that updated the joint state) and the holds its run had (N, Tm)."""
        W, k = self.reprocess_window, dwell.k
        hist = self._history
        if len(hist) < W:
            return
        high = self.started[:, self.mi] & (self.mu[:, :, 1] > self.reprocess_threshold)  # (N, Tm)
        fire = high & (k - self.k_high > W) & hist[0]["state"]["started"][:, self.mi]
        self.k_high[high] = k
        for m in np.flatnonzero(fire.any(axis=0)):
            rows = np.flatnonzero(fire[:, m])
            ll_orig = np.stack([h["loglik"][rows] for h in hist])  # (W, n) the window's run so far
            best_ll = ll_orig.sum(axis=0)
            best = np.full(rows.size, -1)  # the chosen onset's history index (-1: the run so far)
            runs = []
            for j in range(0, W, self.reprocess_stride):  # the onset: dwell hist[j] (after the dwell before)
                sub, steps = self._replay(rows, m, j)
                runs.append((j, sub, steps))
                ll = ll_orig[:j].sum(axis=0) + sum(st["loglik"] for st in steps)
                better = ll > best_ll
                best_ll = np.where(better, ll, best_ll)
                best[better] = j
            for j in np.unique(best[best >= 0]):
                q = np.flatnonzero(best == j)
                r = rows[q]
                sub, steps = next(run[1:] for run in runs if run[0] == j)
                for a in self._PER_ROW:
                    getattr(self, a)[r] = getattr(sub, a)[q]
                self.n_used[r] = sub.n_used[q]
                for h, st in zip(hist[j:], steps, strict=True):  # the history becomes the chosen run's
                    for a in self._PER_ROW:
                        h["state"][a][r] = st["state"][a][q]
                    h["loglik"][r] = st["loglik"][q]
                    h["hold"][r] = st["hold"][q]
            self.forced[rows] = False
            self.reprocessed.append((k, m, rows, np.where(best >= 0, [h["dwell"].k for h in hist][0] + best, -1)))

    def _replay(self, rows: np.ndarray, m: int, j: int):
        """The problems ``rows`` run again from the history's dwell j to the present one, mover m
        held on the manoeuvre model throughout (with the holds the history had): (the estimator
        of those rows, per replayed dwell {"state": before its time update, "loglik", "hold"})."""
        sub = copy.copy(self)
        sub.reprocess_window = 0
        sub.N = rows.size
        for a in ("own_only", "in_joint", "lane_of", "run_of", "uses_static", "surveyed", "k_high"):
            setattr(sub, a, getattr(self, a)[rows].copy())
        for a in self._PER_ROW:
            setattr(sub, a, self._history[j]["state"][a][rows].copy())
        if self.compiled:  # the kernels' per-problem arrays, for these problems
            sub._resume, sub._stop = np.zeros(rows.size, np.int64), np.empty(rows.size, np.int64)
            sub.n_used = np.zeros(rows.size, np.int64)
            sub._chunks = thread_chunks(rows.size)
        steps = []
        for h in self._history[j:]:
            sub.forced = h["hold"][rows].copy()
            sub.forced[:, m] = True
            step = {"state": sub._snapshot(), "hold": sub.forced.copy()}
            sub.loglik = np.zeros(rows.size)
            sub._time_step(h["dwell"])
            sub.z, sub.has = h["z"][rows], h["has"][rows]
            sub.update(h["dwell"], None)
            step["loglik"] = sub.loglik
            steps.append(step)
        sub.forced = np.zeros_like(sub.forced)
        return sub, steps
