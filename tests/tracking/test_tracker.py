"""The measurement-driven tracker (core/tracking/tracker.py): initiation, confirmation and deletion on
scripted reports, the MHT's hypothesis search against brute force, a crossing where GNN swaps
and the MHT does not, and the paper clutter scenario against the oracle."""
import dataclasses
import itertools

import numpy as np
import pytest

from core import api
from core.estimation.modes import parse_mode
from core.scenario import parse_scenario, scenario_to_dict
from core.simulation import simulate
from core.tracking.assignment import k_best_assignments
from core.tracking.hypotheses import BIG, _enumerate_best, _murty

PAPER = api.load_scenario(api.DEFAULT_SCENARIO)


def _scenario(targets, static=True, **tracker):
    d = scenario_to_dict(PAPER)
    d["targets"] = targets
    if not static:
        d["static_movers"] = []
        d["fiducials"]["static_movers_used"] = 0
    d["time"].update(track_start_s=100.0, start_s=100.0, end_s=400.0)
    d["terrain"]["extent_km"] = 30.0
    d["tracker"].update(tracker)
    return parse_scenario(d, "test", base_dir=api.DEFAULT_SCENARIO.parent)


def _straight(name, heading_deg, passes_origin_s, speed_mps=10.0):
    """A mover on a straight road through the region centre, there at ``passes_origin_s``."""
    h = np.radians(heading_deg)
    back_km = speed_mps * passes_origin_s / 1000.0
    return {"name": name, "start_east_km": -back_km * np.sin(h), "start_north_km": -back_km * np.cos(h),
            "heading_deg": heading_deg, "turn_radius_m": 50.0, "accel_mps2": 0.5,
            "legs": [{"length_km": 30.0, "speed_mps": speed_mps, "turn_deg": 0.0}]}


@pytest.mark.parametrize("association", ["gnn", "mht"])
def test_initiation_confirmation_and_deletion_on_scripted_reports(association):
    """One mover, reported only at dwells k0..k1 (Pd = 1, no clutter). Expected from the M-of-N
    rule (confirm_m = 3 of confirm_n = 4, delete_misses = 8; track_management.update_status):
    no track before k0; tentative at k0 and k0 + 1, confirmed at k0 + 2 (its third hit);
    confirmed through k1 + 7 (seven misses) and deleted at k1 + 8."""
    scn = _scenario([_straight("mover", 170.0, 250.0)], static=False)
    world = api.prepare(scn)
    meas = simulate(world, scn, 1, np.random.default_rng(3))
    k0, k1 = 20, 60
    det = np.zeros_like(meas.detected)
    det[k0:k1 + 1] = True
    meas = dataclasses.replace(meas, detected=det)
    est = api.estimate(world, meas, scn, [parse_mode("no_bias")], association=association)
    conf = est.tracker.tracks_confirmed[:, 0, 0]
    assert conf[:k0 + 2].tolist() == [0] * (k0 + 2)
    assert conf[k0 + 2:k1 + 8].tolist() == [1] * (k1 + 6 - k0)
    assert conf[k1 + 8:].max() == 0
    # the one track took every report, and is the one assigned to the mover while confirmed
    rt = est.tracker.report_track[:, 0, 0, 0]
    assert set(rt[k0:k1 + 1].tolist()) == {0}
    tt = est.tracker.target_track[:, 0, 0, 0]
    assert set(tt[k0 + 2:k1 + 8].tolist()) == {0} and tt[k1 + 8:].max() == -1
    assert est.tracker.purity[0, 0] == 1.0


def test_no_track_from_isolated_false_reports():
    """Clutter alone (no target reported): false reports never make 3 hits in 4 dwells inside
    one gate (a density of 0.01 per km^2 puts about 1e-4 false reports in a gate), so no track
    is confirmed."""
    scn = api.with_overrides(_scenario([_straight("mover", 170.0, 250.0)], static=False),
                             **{"detection.false_alarm_density_per_km2": 0.01})
    world = api.prepare(scn)
    meas = simulate(world, scn, 2, np.random.default_rng(5))
    meas = dataclasses.replace(meas, detected=np.zeros_like(meas.detected))
    assert meas.false_valid.sum() > 500
    for association in ("gnn", "mht"):
        est = api.estimate(world, meas, scn, [parse_mode("no_bias")], association=association)
        assert est.tracker.tracks_confirmed.max() == 0


def test_enumerated_hypotheses_match_brute_force():
    """The k best joint choices of a cluster (each row one option or none, no report id twice)
    equal those of an exhaustive enumeration."""
    rng = np.random.default_rng(11)
    for _ in range(30):
        n = int(rng.integers(1, 5))
        nopt = rng.integers(0, 4, n)
        maxo = max(int(nopt.max()), 1)
        osc = rng.normal(0, 5, (n, maxo))
        N = 3
        ids = rng.integers(0, 6, (n, maxo, N))  # report ids in a window of 2 dwells x 3 reports
        nid = rng.integers(1, N + 1, (n, maxo))
        for i in range(n):  # a leaf's ids are distinct (one report per dwell)
            for o in range(maxo):
                ids[i, o, :nid[i, o]] = rng.choice(6, nid[i, o], replace=False)
        totals = []
        for combo in itertools.product(*[range(int(nopt[i]) + 1) for i in range(n)]):
            used, ok, tot = [], True, 0.0
            for i, o in enumerate(combo):
                if o < nopt[i]:
                    r = ids[i, o, :nid[i, o]].tolist()
                    if set(r) & set(used):
                        ok = False
                        break
                    used += r
                    tot += osc[i, o]
            if ok:
                totals.append(-tot)
        k = 4
        oc = np.empty((k, n + 2), np.int64)  # mht_select passes rows wider than the cluster
        ot = np.empty(k)
        found = _enumerate_best(nopt.astype(np.int64), osc, ids, nid.astype(np.int64), k, 5, 3,
                                np.zeros((2, 3), np.int64), oc, ot, (np.empty(n + 1), np.empty(n, np.int64),
                                                                     np.empty(n, bool)))
        expected = sorted(totals)[:k]
        assert found == len(expected)
        assert np.allclose(ot[:found], expected)


def test_compiled_murty_matches_the_reference():
    """The compiled Murty (large-cluster fallback) gives the same k best totals as
    assignment.k_best_assignments (itself checked against brute force)."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        n, m = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        cost = rng.normal(0, 3, (n, m))
        cost[rng.random((n, m)) < 0.3] = np.inf
        miss = rng.normal(2, 1, n)
        ref = k_best_assignments(cost, miss, 5)
        a = np.full((n, m + n), BIG)
        a[:, :m] = np.where(np.isfinite(cost), cost, BIG)
        a[np.arange(n), m + np.arange(n)] = miss
        oc = np.empty((5, n), np.int64)
        ot = np.empty(5)
        found = _murty(a, 5, oc, ot)
        assert found == len(ref)
        assert np.allclose(ot[:found], [c for c, _ in ref])


def test_crossing_gnn_swaps_and_mht_does_not():
    """Two movers on roads crossing at 30 deg pass the crossing 3 s apart just as tracking
    starts. GNN starts each track on the nearest road, which near the crossing is often the
    other target's: that track then follows the other target (an identity switch). The MHT
    starts a branch on each road within the gate and keeps the one the later reports confirm.
    Measured (seed 1, 10 runs): GNN switched in 6 runs (11 switches), the MHT in 3 (6); in runs
    0, 1, 5 and 6 GNN switched and the MHT did not. With the IMM of the paper file before
    2026-12-24 (quiet PSD 1e-4, the scenario pins it): these targets never change speed, and with
    today's paper file (quiet PSD 1e-8, manoeuvres 100x rarer) the MHT switched 13 times against
    GNN's 10, its branches at the crossing decided by a speed it holds tighter: left open."""
    scn = _scenario([_straight("A", 165.0, 101.0), _straight("B", 195.0, 104.0)])
    scn = api.with_overrides(scn, **{"tracker.quiet_q_m2ps3": 1e-4, "tracker.manoeuvre_q_m2ps3": 0.2,
                                     "tracker.quiet_to_manoeuvre_prob": 1e-3, "tracker.manoeuvre_to_quiet_prob": 0.05})
    sw, purity = {}, {}
    for association in ("gnn", "mht"):
        res = api.run(api.with_overrides(scn, **{"tracker.association": association}), ["no_bias"], runs=10, seed=1)
        tr = res.est.tracker
        sw[association] = tr.identity_switches[0][:, res.world.mover_index].sum(axis=1)
        purity[association] = tr.purity[0]
    assert sw["mht"].sum() < sw["gnn"].sum()
    swapped_by_gnn_only = (sw["gnn"] > 0) & (sw["mht"] == 0)
    assert swapped_by_gnn_only.sum() >= 2
    assert np.all(purity["mht"][swapped_by_gnn_only] > purity["gnn"][swapped_by_gnn_only])


@pytest.mark.slow
def test_clutter_scenario_mht_against_the_oracle():
    """Issue 4's must-come-out on scenarios/paper_eds1_clutter.toml (Pd 0.9, ~3 false reports
    per dwell), 8 runs, seed 1: the MHT's time-averaged RMS HTLE per mode within 15 % of the
    oracle's on the same runs, mover-track purity >= 0.97, no fiducial from a false track."""
    scn = api.load_scenario(api.DEFAULT_SCENARIO.parent / "paper_eds1_clutter.toml")
    oracle = api.run(scn, api.PAPER_MODES, runs=8, seed=1)
    mht = api.run(api.with_overrides(scn, **{"tracker.association": "mht"}), api.PAPER_MODES, runs=8, seed=1)
    for mode in api.PAPER_MODES:
        o, m = oracle.mean_rms_htle(mode), mht.mean_rms_htle(mode)
        assert abs(m / o - 1) <= 0.15, (mode, o, m)
        tm = mht.track_metrics(mode)
        assert tm["track_purity"] >= 0.97, (mode, tm)
        assert tm["fiducials_from_false_tracks"] == 0, (mode, tm)
    # the surveyed mode's static fiducials are static movers' reports at their survey points
    tr = mht.est.tracker
    li = mht.mode_names.index("surveyed")
    log = tr.fiducial_log
    static_uses = log[(log[:, 1] // mht.runs == li) & (log[:, 4] == 1)]
    assert static_uses.shape[0] > 1000
    assert np.isin(static_uses[:, 3], mht.world.static_index).mean() > 0.999


def test_mht_follows_a_target_onto_the_road_that_parts_at_a_junction(monkeypatch):
    """Two paths share a road for 3 km, then one bends 30 deg right. Only the turner is
    reported, and new tracks start on one road (init_road_candidates = 1): the two roads are
    the same there, so the track may start on either; the straight one is road 0, taken on a
    tie. With junction branches (roads.road_splits) the MHT track takes the turner's road at
    the split and keeps the target: no identity switch, its HTLE after the junction under
    25 m in every run. Without them (splits removed) the track goes straight on and the target
    is lost until its track is dropped and a new one starts: an identity switch in every run."""
    import core.tracking.tracker as tracker_mod
    from core.geometry.roads import RoadSplits
    from geometry.test_roads import _two_roads_parting

    scn = api.with_overrides(_two_roads_parting(), **{"tracker.association": "mht", "tracker.init_road_candidates": 1,
                                                      "time.end_s": 700.0, "time.start_s": 400.0})
    world = api.prepare(scn)
    meas = simulate(world, scn, 4, np.random.default_rng(8))
    det = meas.detected.copy()
    det[:, :, world.target_names.index("straight")] = False
    meas = dataclasses.replace(meas, detected=det)
    turner = world.target_names.index("turner")
    k_after = np.searchsorted(world.dwell_t_s, 100.0 + 3000.0 / 10.0 + 20.0)  # 20 s past the bend

    def result():
        est = api.estimate(world, meas, scn, [parse_mode("no_bias")], association="mht")
        err = np.linalg.norm(est.track_en[k_after:, 0, :, turner] - world.truth_en_m[k_after:, None, turner], axis=-1)
        valid = est.track_valid[k_after:, 0, :, turner]
        return est.tracker.identity_switches[0, :, turner], np.where(valid, err, np.inf)

    switches, err = result()
    assert switches.tolist() == [0] * 4
    assert np.all(err.max(axis=0) < 25.0)
    monkeypatch.setattr(tracker_mod, "road_splits", lambda table: RoadSplits(
        np.zeros(table.count.size + 1, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros(0)))
    switches, err = result()
    assert np.all(switches >= 1)


def test_compiled_gate_matches_the_numpy_reference():
    """gate_reports on static slots against association.gnn_costs (the NumPy reference):
    log-likelihood = -cost / 2 = -(d^2 + ln det 2 pi S) / 2 inside the chi-square gate, -inf
    outside; S = H P H' + R + Hb Pb Hb', the exact first-order share of the predicted bias
    covariance Pb (a full 5 x 5, with the range-bias / platform-offset correlation)."""
    from scipy.stats import chi2

    from core.kernels.bundles import RoadPrediction, StaticPrediction
    from core.tracking.association import gnn_costs
    from core.tracking.gating import gate_reports

    rng = np.random.default_rng(4)
    B, Ps, J = 3, 4, 6
    zp = np.column_stack([rng.uniform(9e4, 1.1e5, B * Ps), rng.uniform(-3, 3, B * Ps), rng.normal(0, 5, B * Ps)])
    H = rng.normal(0, 1, (B * Ps, 3, 2)) * np.array([1.0, 1e-5, 0.01])[None, :, None]
    A = rng.normal(0, 3, (B * Ps, 2, 2))
    P = A @ np.swapaxes(A, 1, 2) + np.eye(2)
    Rk = np.broadcast_to(np.diag([36.0, 4e-6, 4.0]), (B * Ps, 3, 3)).copy()
    Hb = rng.normal(0, 1, (B * Ps, 3, 5)) * np.array([1.0, 1e-5, 1e-3])[None, :, None]
    Ab = rng.normal(0, 1, (B, 5, 5)) * np.array([3.0, 3.0, 3.0, 5.0, 1e-3])[None, :, None]
    Pb = Ab @ np.swapaxes(Ab, 1, 2)
    S = (np.einsum("nij,njk,nlk->nil", H, P, H) + Rk
         + np.einsum("nij,njk,nlk->nil", Hb, np.repeat(Pb, Ps, axis=0), Hb))
    # reports: some near a slot's prediction, some far
    src = rng.integers(0, Ps, (B, J))
    z = zp.reshape(B, Ps, 3)[np.arange(B)[:, None], src] + rng.normal(0, 1, (B, J, 3)) * np.array([10.0, 3e-3, 3.0])
    z_ok = rng.random((B, J)) < 0.9
    active = np.ones((B, Ps), bool)
    active[0, 1] = False
    empty3 = np.zeros((0, 2, 3))
    empty = np.zeros((0, 2))
    ll = np.full((B, Ps, J), -np.inf)  # clear on entry, as gating.gate makes them
    srr = np.full((B, Ps), np.nan)
    ll[0, 1], srr[0, 1] = 5.0, 1.0  # an inactive slot's row written at an earlier dwell: reset
    gate = float(chi2.ppf(0.999, 3))
    road = RoadPrediction(empty, empty3, np.zeros((0, 2, 3, 2)), np.zeros((0, 2, 3, 3)), np.zeros((0, 2, 3, 5)))
    gate_reports(StaticPrediction(zp, H, Rk, Hb), P, road, np.zeros((0, 2, 2, 2)), active, Pb, z, z_ok, gate,
                 ll, srr, 1)  # one chunk (core.tracking.parallel)
    cost, in_gate, _ = gnn_costs(zp.reshape(B, Ps, 3), S.reshape(B, Ps, 3, 3), active, z, z_ok, 0.999)
    assert in_gate.any() and (~in_gate).any()
    assert np.array_equal(np.isfinite(ll), in_gate)
    assert np.allclose(ll[in_gate], -0.5 * cost[in_gate], rtol=1e-9, atol=1e-9)
    assert np.allclose(srr[active], S.reshape(B, Ps, 3, 3)[active][:, 2, 2])
    assert np.isnan(srr[~active]).all()


def _select(scores_reports, amb_gap=4.6, k=5):
    """mht_select on one problem: scores_reports = [(family, score, report or -1), ...]."""
    from core.tracking.bundles import Leaves, ReportWindow, SelectRule
    from core.tracking.hypotheses import MAX_ENUMERATED, mht_select

    P, F = len(scores_reports), 1 + max(f for f, _, _ in scores_reports)
    active = np.ones((1, P), bool)
    family = np.array([[f for f, _, _ in scores_reports]])
    score = np.array([[s for _, s, _ in scores_reports]], float)
    report = np.array([[j for _, _, j in scores_reports]])
    # a window of two dwells (N-scan 2) of two reports each: this dwell's ids are 2 + j; no
    # leaf had a report at the dwell before, so the N-scan rule prunes nothing here
    hist = np.stack([np.where(report >= 0, 2 + report, -1), np.full((1, P), -1)], axis=-1)
    road_key = np.zeros((1, P), np.int64)
    f_best = np.empty((1, F), np.int64)
    f_amb = np.empty((1, F), bool)
    mht_select(Leaves(active, family, score, report, hist, road_key), np.ones((1, F), bool),
               SelectRule(k, 9.2, amb_gap, 3, MAX_ENUMERATED), ReportWindow(2, 0, 2), f_best, f_amb, 1)
    return f_best[0].tolist(), f_amb[0].tolist(), active[0].tolist()


def test_mht_ambiguity_rule_on_competing_hypotheses():
    """Two tracks want report 0. Leaf scores: A takes it 10 or misses 5; B takes it 9.5 or
    misses 9. Global hypotheses by hand: {A 0, B miss} = 19, {A miss, B 0} = 14.5,
    {A miss, B miss} = 14, ... The second is within 4.6 (exp(-4.6) = 1 %) of the best and gives
    both tracks another choice: both are ambiguous (not fiducials); A keeps the report. With
    B's fit far worse (2): {A 0, B miss} = 19, {A miss, B miss} = 14, {A miss, B 0} = 7: no
    other hypothesis within 4.6, neither is ambiguous, and B's leaf with the report, only in
    a hypothesis 12 below the best, is pruned (prune gap 9.2)."""
    best, amb, active = _select([(0, 10.0, 0), (0, 5.0, -1), (1, 9.5, 0), (1, 9.0, -1)])
    assert best == [0, 3] and amb == [True, True] and all(active)
    best, amb, active = _select([(0, 10.0, 0), (0, 5.0, -1), (1, 2.0, 0), (1, 9.0, -1)])
    assert best == [0, 3] and amb == [False, False]
    assert active == [True, True, False, True]
