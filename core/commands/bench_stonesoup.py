"""Stone Soup's global-nearest-neighbour tracker side by side with the project's tracker on the
clutter file (issue 28 item 1: "the whole process >= 250x Stone Soup's GNN side by side").

``stonesoup_gnn_us`` runs, on the same reports of one run of ``paper_eds1_clutter.toml`` (the
targets' detected reports and the false ones, dwell by dwell; the first ``WARM_DWELLS``
untimed), a Stone Soup 1.x tracker made of its own parts: ``ExtendedKalmanPredictor`` (movers:
``ConstantVelocity`` on (s, s_dot) along their roads with the quiet PSD; static movers:
``RandomWalk`` with no noise on (e, n)), ``ExtendedKalmanUpdater``, ``DistanceHypothesiser``
with the ``Mahalanobis`` measure (missed distance ``gate_sigma``: a 4-sigma Mahalanobis gate)
and ``GNNWith2DAssignment``. One track per target, started at its truth with a wide prior as the
per-target loops of ``core.commands.bench`` are (no initiation, no deletion: Stone Soup's share
of the work is the predictions, the pairs' measurement predictions and distances, the assignment
and the updates). Each track's measurement model is its own (a road track's h depends on its
road), so the hypothesiser is one per track (``_PerTrackHypothesiser``); the report's model is
then the track's, swapped in before each dwell outside the timed part. The measurement function
inside it is the project's NumPy ``measure`` with its analytic Jacobian, as in
``bench.stonesoup_loop_us``. Its time per target update (one track, one dwell: the unit of the
project's figures) is set against the tracker's (``bench.tracker_per_target_update``: api.run of
the five paper modes at 20 runs, simulation included).

Needs stonesoup (the bench and test extras). Tests: tests/test_bench_stonesoup.py.
"""
from __future__ import annotations

import time

import numpy as np

from core import api
from core.estimation.parameters import road_table

STONESOUP_GOAL_X = 250.0
"""Issue 28 item 1's goal: the tracker's whole process per target update at least this many
times faster than Stone Soup's GNN side by side."""


WARM_DWELLS = 3
"""Dwells run before the timing starts (Stone Soup's lazy imports and first calls)."""


def stonesoup_gnn_us(res: api.Results, max_dwells: int = 200, gate_sigma: float = 4.0) -> dict:
    """Stone Soup's GNN tracker (module docstring) over the first ``max_dwells`` dwells of run 0
    of ``res`` (a run with clutter). Returns per_update_us (wall time per track and dwell),
    updates, pairs (track-report pairs evaluated), and right: the share of the associated
    reports that came from the track's own target (the label the simulation keeps apart; the
    check that the comparison tracks the targets rather than timing a tracker that lost them)."""
    import datetime

    from stonesoup.base import Property
    from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
    from stonesoup.hypothesiser.base import Hypothesiser
    from stonesoup.hypothesiser.distance import DistanceHypothesiser
    from stonesoup.measures import Mahalanobis
    from stonesoup.models.transition.linear import (
        CombinedLinearGaussianTransitionModel,
        ConstantVelocity,
        RandomWalk,
    )
    from stonesoup.predictor.kalman import ExtendedKalmanPredictor
    from stonesoup.types.array import CovarianceMatrix, StateVector
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import GaussianState
    from stonesoup.types.track import Track
    from stonesoup.updater.kalman import ExtendedKalmanUpdater

    from core.commands.bench_measurement import stonesoup_measurement_class, target_measurement

    GMTIMeasurement = stonesoup_measurement_class()

    class _PerTrackHypothesiser(Hypothesiser):
        """Each track's own ``DistanceHypothesiser`` (its own measurement model)."""

        by_track: dict = Property(doc="id(track) -> DistanceHypothesiser")

        def hypothesise(self, track, detections, timestamp, **kwargs):
            return self.by_track[id(track)].hypothesise(track, detections, timestamp, **kwargs)

    w, m, scn = res.world, res.meas, res.scenario
    table = road_table(w)
    mover_of = {int(t): i for i, t in enumerate(w.mover_index)}
    sig = np.array([scn.noise.range_sigma_m, scn.noise.azimuth_sigma_rad, scn.noise.range_rate_sigma_mps])
    Rm = CovarianceMatrix(np.diag(sig**2))
    t0_s = datetime.datetime(2026, 1, 1)
    motion = {True: ExtendedKalmanPredictor(CombinedLinearGaussianTransitionModel([RandomWalk(0.0), RandomWalk(0.0)])),
              False: ExtendedKalmanPredictor(ConstantVelocity(scn.tracker.quiet_q_m2ps3))}
    # every track starts at its target's truth with a wide prior (as the per-target loops do)
    s0 = [w.paths[mover_of[j]].arc_state(np.array([w.dwell_t_s[0]])) if not w.is_static[j] else None
          for j in range(w.n_targets)]
    tracks = [Track([GaussianState(StateVector(w.truth_en_m[0, j]) if w.is_static[j]
                                   else StateVector([float(s0[j][0][0]), float(s0[j][1][0])]),
                                   CovarianceMatrix(np.diag([100.0, 100.0] if w.is_static[j] else [100.0, 4.0])),
                                   timestamp=t0_s)]) for j in range(w.n_targets)]
    updaters = [ExtendedKalmanUpdater(None) for _ in tracks]
    associator = GNNWith2DAssignment(_PerTrackHypothesiser({
        id(tr): DistanceHypothesiser(motion[bool(w.is_static[j])], updaters[j], Mahalanobis(),
                                     missed_distance=gate_sigma)
        for j, tr in enumerate(tracks)}))
    K = min(max_dwells, w.dwell_t_s.size)
    n_upd = pairs = right = associated = 0
    elapsed = 0.0
    for k in range(K):
        z, valid, label = m.dwell_reports(k)
        z, valid, label = z[0], valid[0], label[0]
        when = t0_s + datetime.timedelta(seconds=float(w.dwell_t_s[k] - w.dwell_t_s[0]))
        models = [GMTIMeasurement(ndim_state=2, mapping=(0, 1), noise_covar=Rm,
                                  hx=target_measurement(w, table, mover_of, j, k)[0],
                                  hjac=target_measurement(w, table, mover_of, j, k)[1])
                  for j in range(w.n_targets)]
        detections = {Detection(StateVector(z[i]), timestamp=when, metadata={"label": int(label[i])})
                      for i in np.flatnonzero(valid)}
        for j in range(len(tracks)):
            updaters[j].measurement_model = models[j]
        t_start = time.perf_counter()  # Stone Soup's share only: the models above are the comparison's inputs
        associations = associator.associate(tracks, detections, when)
        for j, tr in enumerate(tracks):
            hyp = associations[tr]
            if hyp:
                tr.append(updaters[j].update(hyp))
            else:
                tr.append(hyp.prediction)
        if k >= WARM_DWELLS:  # the first dwells import and set up what Stone Soup calls lazily
            elapsed += time.perf_counter() - t_start
            n_upd += len(tracks)
            pairs += len(tracks) * len(detections)
        for j, tr in enumerate(tracks):
            hyp = associations[tr]
            if hyp:
                associated += 1
                right += hyp.measurement.metadata["label"] == j
    return {"per_update_us": elapsed / n_upd * 1e6, "updates": n_upd, "pairs": pairs,
            "right": right / max(associated, 1), "associated": associated}


def gnn_side_by_side(tracker: dict, scenario: str, max_dwells: int = 200) -> dict:
    """Stone Soup's GNN per target update (``stonesoup_gnn_us``, one run of the clutter file)
    against ``bench.tracker_per_target_update``'s figures (``tracker``: gnn_paper_us,
    mht_paper_us) on the same ``scenario`` (a file in api.SCENARIO_DIR), printed with issue
    28's goal; skipped with a line without stonesoup."""
    try:
        import stonesoup  # noqa: F401
    except ImportError:
        print("Stone Soup GNN side by side: skipped (pip install -e '.[bench]' installs stonesoup)")
        return {}
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / scenario), **{"tracker.association": "gnn"})
    res = api.run(scn, ("no_bias",), runs=1, seed=1)
    ss = stonesoup_gnn_us(res, max_dwells)
    ratios = {a: ss["per_update_us"] / tracker[f"{a}_paper_us"] for a in ("gnn", "mht") if f"{a}_paper_us" in tracker}
    said = "; ".join(f"{a} {tracker[f'{a}_paper_us']:.1f} us -> {r:.0f}x" for a, r in ratios.items())
    print(f"Stone Soup GNN (EKF predictor and updater, DistanceHypothesiser with Mahalanobis, GNNWith2DAssignment) "
          f"on {scenario}, run 0, {ss['updates'] // res.world.n_targets} timed dwells: "
          f"{ss['per_update_us']:.0f} us per target update ({ss['pairs']} track-report pairs; "
          f"{ss['right']:.1%} of its {ss['associated']} associations its own target's); the tracker's whole "
          f"process, five modes at 20 runs: {said} (goal >= {STONESOUP_GOAL_X:.0f}x)")
    return {"stonesoup_gnn_per_update_us": ss["per_update_us"], "stonesoup_gnn_right": ss["right"],
            **{f"stonesoup_gnn_over_{a}": r for a, r in ratios.items()}}
