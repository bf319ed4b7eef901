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


def _log_ratio(p: np.ndarray) -> np.ndarray:
    """log(p_1 / p_0) of model probabilities (..., 2), finite for probabilities of 0."""
    return np.log(np.maximum(p[..., 1], 1e-300)) - np.log(np.maximum(p[..., 0], 1e-300))


class Reprocessing:
    """The re-processing of ``coupled.CoupledEstimator`` (its state: ``_history``, ``forced``,
    ``loglik``, ``k_high``, ``reprocessed``; its settings ``reprocess_window``, ``_stride``,
    ``_threshold``)."""

    _PER_ROW = ("x", "P", "mu", "xj", "Pj", "c", "started", "valid", "out1", "out2", "t_report", "forced")

    def _snapshot(self) -> dict:
        return {a: getattr(self, a).copy() for a in self._PER_ROW}

    def _remember(self, dwell: Dwell) -> None:
        """A new history entry for ``dwell`` (its state before the time update; no holds yet),
        the oldest dropped beyond ``reprocess_window``: once the window is full the oldest
        entry's arrays are overwritten in place (the same values as fresh copies, without
        allocating a dozen arrays per dwell)."""
        hist = self._history
        if len(hist) < self.reprocess_window:
            hist.append({"dwell": dwell, "state": self._snapshot(), "hold": np.zeros((self.N, self.Tm), bool)})
            return
        entry = hist.pop(0)
        for a, kept in entry["state"].items():
            np.copyto(kept, getattr(self, a))
        entry["hold"][:] = False
        entry["dwell"] = dwell
        hist.append(entry)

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
        high = self.mu[:, :, 1] > self.reprocess_threshold  # (N, Tm)
        if not high.any():  # most dwells: no mover's manoeuvre probability is high
            return
        high &= self.started[:, self.mi]
        fire = high & (k - self.k_high > W) & hist[0]["state"]["started"][:, self.mi]
        self.k_high[high] = k
        for m in np.flatnonzero(fire.any(axis=0)):
            rows = np.flatnonzero(fire[:, m])
            n = rows.size
            onsets = self._candidate_onsets(rows, m)  # (C, n) history indices (after the dwell before)
            sub, steps, i0 = self._replay(rows, m, onsets)
            ll_orig = np.stack([h["loglik"][rows] for h in hist])  # (W, n) the window's run so far
            ll_new = np.zeros((W, onsets.shape[0], n))
            ll_new[i0:] = np.stack([st["loglik"] for st in steps]).reshape(W - i0, onsets.shape[0], n)
            after = np.arange(W)[:, None, None] >= onsets[None]  # (W, C, n) the candidate's own dwells
            ll = np.where(after, ll_new, ll_orig[:, None, :]).sum(axis=0)  # (C, n)
            c_best = np.argmax(ll, axis=0)
            take = ll[c_best, np.arange(n)] > ll_orig.sum(axis=0)  # else: the run so far
            best = np.where(take, onsets[c_best, np.arange(n)], -1)
            q = np.flatnonzero(take)
            r, src = rows[q], c_best[q] * n + q  # the chosen candidates' rows of the replay
            for a in self._PER_ROW:
                getattr(self, a)[r] = getattr(sub, a)[src]
            self.n_used[r] = sub.n_used[src]
            # the history becomes the chosen run's
            for i, (h, st) in enumerate(zip(hist[i0:], steps, strict=True), start=i0):
                own = best[q] <= i
                ri, si = r[own], src[own]
                for a in self._PER_ROW:
                    h["state"][a][ri] = st["state"][a][si]
                h["loglik"][ri] = st["loglik"][si]
                h["hold"][ri] = st["hold"][si]
            self.forced[rows] = False
            self.reprocessed.append((k, m, rows, np.where(best >= 0, hist[0]["dwell"].k + best, -1)))

    def _candidate_onsets(self, rows: np.ndarray, m: int) -> np.ndarray:
        """The onsets tried for mover m in problems ``rows`` (history indices (C, n), C =
        ``reprocess_candidates``): the window's onsets (every ``reprocess_stride``-th dwell) nearest
        the CUSUM estimate, the onset o that maximises the sum over the window's dwells i >= o of
        the IMM's log-likelihood ratio of the manoeuvre model to the quiet one at dwell i (read from
        the stored model probabilities: log(mu_1 / mu_0) after the update less log(c_1 / c_0)
        before it; Page's test's change-point estimate). On the paper file (20 runs, seed 1) it was
        the onset of the full search over the window's onsets at 86 % (non_surveyed@coupled) and
        81 % (tracks@coupled) of the re-processings, one stride away at 11 % and 14 %."""
        W, stride = self.reprocess_window, self.reprocess_stride
        grid = np.arange(0, W, stride)
        C = min(self.reprocess_candidates, grid.size)
        post = [h["state"] for h in self._history[1:]] + [{"mu": self.mu, "c": self.c}]  # after dwell i's update
        llr = np.stack([_log_ratio(p["mu"][rows, m]) - _log_ratio(p["c"][rows, m]) for p in post])  # (W, n)
        tail = np.cumsum(llr[::-1], axis=0)[::-1][grid]  # (G, n): sum over dwells i >= onset
        j = np.argmax(tail, axis=0)  # the estimate's index in grid
        first = np.clip(j - (C - 1) // 2, 0, grid.size - C)  # C neighbouring onsets, shifted inside the window
        return grid[first[None, :] + np.arange(C)[:, None]]


    def _replay(self, rows: np.ndarray, m: int, onsets: np.ndarray):
        """The problems ``rows`` run again over the window, once per candidate onset (history
        indices ``onsets`` (C, n), per problem), all in one batch of C x len(rows) problems
        (candidate c's rows c n ... c n + n - 1): candidate c of problem q takes the history's
        state at its onset and holds mover m on the manoeuvre model from there to the present
        (with the holds the history had). Returns (the estimator of those problems, per dwell of
        the window from the earliest onset i0 on {"state": before its time update, "loglik",
        "hold"}, i0); before its onset a candidate's rows are not updated by the compiled update
        (``waiting``; the NumPy path runs the history again there), and are replaced at its onset."""
        hist = self._history
        C, n = onsets.shape
        i0 = int(onsets.min())
        flat = onsets.ravel()  # (C n,) candidate c's onset of problem q at c n + q
        rows_c = np.tile(rows, C)
        sub = copy.copy(self)
        sub.reprocess_window = 0
        sub.N = C * n
        for a in ("own_only", "in_joint", "lane_of", "run_of", "uses_static", "surveyed", "k_high"):
            setattr(sub, a, getattr(self, a)[rows_c].copy())
        for a in self._PER_ROW:
            setattr(sub, a, hist[i0]["state"][a][rows_c].copy())
        if self.compiled:  # the kernels' per-problem arrays, for these problems
            sub._resume, sub._stop = np.zeros(C * n, np.int64), np.empty(C * n, np.int64)
            sub.n_used = np.zeros(C * n, np.int64)
            sub._chunks = thread_chunks(C * n)
        steps = []
        for i in range(i0, len(hist)):
            h = hist[i]
            start = np.flatnonzero(flat == i)
            if i > i0 and start.size:  # these candidates start here, from the history's state
                for a in self._PER_ROW:
                    getattr(sub, a)[start] = h["state"][a][rows_c[start]]
            held = flat <= i
            sub.waiting = ~held  # the compiled update skips them (their rows are replaced at their onset)
            sub.forced = h["hold"][rows_c].copy()
            sub.forced[held, m] = True
            step = {"state": sub._snapshot(), "hold": sub.forced.copy()}
            sub.loglik = np.zeros(C * n)
            sub._time_step(h["dwell"])
            sub.z, sub.has = h["z"][rows_c], h["has"][rows_c]
            sub.update(h["dwell"], None)
            step["loglik"] = sub.loglik
            steps.append(step)
        sub.forced = np.zeros_like(sub.forced)
        sub.waiting = None
        return sub, steps, i0
