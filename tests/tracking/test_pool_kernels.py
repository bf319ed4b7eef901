"""The tracker's compiled phases against their NumPy references (the code they replaced, kept
here): pool.predict_slots and pool.update_slots (the filter kernels run on the occupied slots),
track_management.manage, fiducials.recognise_static (with snap_surveyed) and
fiducials.select_fiducials. The expected values come from the references, on the pools of a
real tracker run (the clutter scenario, MHT) and on random inputs; equality is exact."""
import copy
import dataclasses

import numpy as np
import pytest

import core.tracking.tracker as tracker_mod
from core import api
from core.estimation.interfaces import FiducialBatch
from core.estimation.results import CONFIRMED
from core.kernels import steps as kernels
from core.kernels.bundles import ROW_WIDTH, RoadCombined, RoadPrediction, RoadTracks, StaticPrediction
from core.models.bias_dynamics import N_BIAS
from core.tracking import fiducials, track_management
from core.tracking import pool as pool_mod
from core.tracking.fiducials import oldest
from core.tracking.track_management import recognised_static
from tracking.test_track_management import manage_reference

# ---------------------------------------------------------------------------------------------
# the NumPy references: each phase as it was before its compiled pass


def predict_slots_reference(pool, cfg, table, frame, dwell, b_use):
    """The occupied slots gathered, the kernels on them, the results scattered back."""
    Ps, Pm = pool.Ps, pool.Pm
    sensor = dwell.sensor_state
    ar = np.flatnonzero(pool.active[:, Ps:])  # flat road slots
    road_f = np.maximum(pool.road_key[:, Ps:], 0).reshape(-1)
    if ar.size:
        xr_a, Pr_a, mu_a = pool.xr[ar], pool.Pr[ar], pool.mu[ar]
        pred = RoadPrediction(pool.c_r[ar], pool.zp_r[ar], pool.H_r[ar], pool.Rm_r[ar], pool.Hb_r[ar])
        kernels.road_predict(RoadTracks(xr_a, Pr_a, mu_a), cfg.motion, dwell.dt_s, road_f[ar], table.kernel_arrays,
                             sensor, b_use[ar // Pm], pool.infl_m[ar], cfg.noise, pred)
        pool.xr[ar], pool.Pr[ar], pool.mu[ar] = xr_a, Pr_a, mu_a
        pool.c_r[ar], pool.zp_r[ar], pool.H_r[ar], pool.Rm_r[ar], pool.Hb_r[ar] = pred
    a_s = np.flatnonzero(pool.active[:, :Ps])
    if a_s.size:
        pred = StaticPrediction(pool.zp_s[a_s], pool.H_s[a_s], pool.Rm_s[a_s], pool.Hb_s[a_s])
        b_s = b_use[a_s // Ps] if cfg.feedback else np.zeros((a_s.size, N_BIAS))
        kernels.static_predict(pool.xs[a_s], frame.kernel_arrays, sensor, b_s, pool.infl_s[a_s], cfg.noise, pred)
        pool.zp_s[a_s], pool.H_s[a_s], pool.Rm_s[a_s], pool.Hb_s[a_s] = pred


def update_slots_reference(pool, table, z):
    """The slots' reports gathered (B, P, 3), the road kernel on the gathered occupied road slots."""
    Ps = pool.Ps
    upd = pool.active & (pool.report >= 0)
    zs = np.take_along_axis(z, np.maximum(pool.report, 0)[..., None], axis=1)  # (B, P, 3)
    u_s = upd[:, :Ps].reshape(-1).copy()
    u_m = upd[:, Ps:].reshape(-1).copy()
    road_f = np.maximum(pool.road_key[:, Ps:], 0).reshape(-1)
    ar = np.flatnonzero(pool.active[:, Ps:])
    if ar.size:
        xr_a, Pr_a, mu_a, xc_a, Pc_a, row_a = pool.xr[ar], pool.Pr[ar], pool.mu[ar], pool.xc[ar], pool.Pc[ar], \
            pool.row_c[ar]
        kernels.road_update(RoadTracks(xr_a, Pr_a, mu_a),
                            RoadPrediction(pool.c_r[ar], pool.zp_r[ar], pool.H_r[ar], pool.Rm_r[ar], pool.Hb_r[ar]),
                            zs[:, Ps:].reshape(-1, 3)[ar], u_m[ar], road_f[ar], table.kernel_arrays,
                            RoadCombined(xc_a, Pc_a, row_a))
        pool.xr[ar], pool.Pr[ar], pool.mu[ar], pool.xc[ar], pool.Pc[ar], pool.row_c[ar] = \
            xr_a, Pr_a, mu_a, xc_a, Pc_a, row_a
    kernels.static_update(pool.xs, pool.Pcs, StaticPrediction(pool.zp_s, pool.H_s, pool.Rm_s, pool.Hb_s),
                          zs[:, :Ps].reshape(-1, 3), u_s)
    return zs


def snap_surveyed_reference(f_sv, static_track, xs, Pcs, Ps, best_p, survey_en, foot, P_survey, gate, run_of,
                            lane_of, lane_surveyed):
    cand = static_track & (f_sv < 0) & lane_surveyed[lane_of][:, None]
    lost = (f_sv >= 0) & ~static_track
    f_sv[lost] = -1
    if not cand.any():
        return
    bb, ff = np.nonzero(cand)
    fl = bb * Ps + best_p[bb, ff]
    r = run_of[bb]
    dx = xs[fl][:, None, :] - survey_en[r]  # (n, U, 2)
    Sg = Pcs[fl][:, None] + P_survey + foot[r]
    d2 = np.einsum("nui,nuij,nuj->nu", dx, np.linalg.inv(Sg), dx)
    taken = np.zeros((f_sv.shape[0], survey_en.shape[1] + 1), bool)
    bt, ft = np.nonzero(f_sv >= 0)
    taken[bt, f_sv[bt, ft]] = True
    d2 = np.where(taken[bb, :-1], np.inf, d2)
    u = np.argmin(d2, axis=1)
    ok = d2[np.arange(bb.size), u] <= gate
    for i in np.flatnonzero(ok):
        if not taken[bb[i], u[i]]:
            f_sv[bb[i], ff[i]] = u[i]
            taken[bb[i], u[i]] = True


def recognise_static_reference(pool, cfg, survey, lanes, lane_of, run_of):
    f_best, f_active = pool.f_best, pool.f_active
    W = cfg.static_window
    B, F = f_active.shape
    recognised = recognised_static(np.moveaxis(pool.f_rv, -1, 0), np.sqrt(np.moveaxis(pool.f_rvar, -1, 0)),
                                   np.broadcast_to(pool.f_rn >= W, (W, B, F)), W, 3.0, fiducials.STATIC_MAX_SPEED_MPS)
    static_track = f_active & (pool.f_status == CONFIRMED) & (f_best < pool.Ps) & (f_best >= 0) & recognised
    if cfg.n_used and lanes.surveyed.any():
        snap_surveyed_reference(pool.f_sv, static_track, pool.xs, pool.Pcs, pool.Ps, np.maximum(f_best, 0),
                                survey.en, survey.footprint, survey.P, cfg.snap_gate, run_of, lane_of, lanes.surveyed)
    return static_track


def select_fiducials_reference(pool, cfg, survey, lanes, lane_of, run_of, best_rep, static_track, zs):
    Ps, Pm = pool.Ps, pool.Pm
    B, P = pool.active.shape
    f_best, f_sv = pool.f_best, pool.f_sv
    conf = pool.f_active & (pool.f_status == CONFIRMED) & (f_best >= 0) & (best_rep >= 0) & ~pool.f_amb
    is_static_leaf = f_best < Ps
    eb_i = np.flatnonzero(lanes.estimates[lane_of])
    le = lane_of[eb_i]
    Ne = eb_i.size
    st_e, sv_e = static_track[eb_i], f_sv[eb_i]
    use_f = conf[eb_i] & (
        (st_e & ((lanes.surveyed[le][:, None] & (sv_e >= 0))
                 | (lanes.non_surveyed[le][:, None] & oldest(st_e, pool.f_uid[eb_i], cfg.n_used))))
        | (~is_static_leaf[eb_i] & lanes.tracks[le][:, None]))
    use = np.zeros((Ne, P), bool)
    bb, ff = np.nonzero(use_f)
    use[bb, f_best[eb_i][bb, ff]] = True
    surveyed_slot = np.zeros((Ne, Ps), bool)
    Xsv = np.zeros((Ne, Ps, 3))
    Jsv = np.zeros((Ne, Ps, 3, 2))
    sv_ok = use_f & is_static_leaf[eb_i] & (sv_e >= 0) & lanes.surveyed[le][:, None]
    bb2, ff2 = np.nonzero(sv_ok)
    if bb2.size:
        pp2 = f_best[eb_i][bb2, ff2]
        surveyed_slot[bb2, pp2] = True
        rr_ = run_of[eb_i][bb2]
        Xsv[bb2, pp2] = survey.X[rr_, sv_e[bb2, ff2]]
        Jsv[bb2, pp2] = survey.J[rr_, sv_e[bb2, ff2]]
    batch = FiducialBatch(
        static_en=pool.xs.reshape(B, Ps, 2)[eb_i], static_P=pool.Pcs.reshape(B, Ps, 2, 2)[eb_i],
        surveyed=surveyed_slot, survey_X=Xsv, survey_J=Jsv, survey_P=survey.P,
        road_row=pool.row_c.reshape(B, Pm, ROW_WIDTH)[eb_i], road_var=pool.Pc.reshape(B, Pm, 2, 2)[eb_i][..., 0, 0],
        z=zs[eb_i], use=use)
    return batch, eb_i[bb], ff, is_static_leaf


# ---------------------------------------------------------------------------------------------


def _equal(a, b) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    return a == b


def _pools_equal(p, q) -> list[str]:
    return [f.name for f in dataclasses.fields(p) if not _equal(getattr(p, f.name), getattr(q, f.name))]


@pytest.mark.slow
@pytest.mark.parametrize(("feedback", "modes"), [
    ("uncorrected", api.PAPER_MODES),
    ("bias_corrected", ("surveyed", "no_bias", "non_surveyed", "bias_comp", "tracks"))])
def test_compiled_phases_match_the_numpy_references_on_a_tracker_run(monkeypatch, feedback, modes):
    """Every dwell of an MHT run on the clutter scenario (the 5 paper modes, 2 runs, 100-700 s;
    static tracks predicted without and with the bias estimate; the estimating modes together,
    then apart, when the fiducial batch copies the pool's rows): each compiled phase runs on the
    tracker's pool and its reference on a copy, and the pools and returns must be equal."""
    seen = dict.fromkeys(("road", "static", "confirmed", "gone", "static_track", "snapped", "fiducials"), 0)

    def check(name, new, ref, pool_arg=0):
        def run(*args):
            # the pool and the arrays are copied for the reference; the rest (config, tables) is read only
            args_ref = tuple(copy.deepcopy(a) if i == pool_arg or isinstance(a, np.ndarray) else a
                             for i, a in enumerate(args))
            before = copy.deepcopy(args[pool_arg])
            out = new(*args)
            out_ref = ref(*args_ref)
            assert _pools_equal(args[pool_arg], args_ref[pool_arg]) == [], name
            assert _equal(tuple(out) if isinstance(out, tuple) else out,
                          tuple(out_ref) if isinstance(out_ref, tuple) else out_ref), name
            assert all(_equal(a, b) for a, b in zip(args[1:], args_ref[1:], strict=True)
                       if isinstance(a, np.ndarray)), name
            pool = args[pool_arg]
            if name == "predict":
                seen["road"] += int(pool.active[:, pool.Ps:].sum())
                seen["static"] += int(pool.active[:, :pool.Ps].sum())
            elif name == "manage":
                seen["confirmed"] += int(((before.f_status != CONFIRMED) & (pool.f_status == CONFIRMED)).sum())
                seen["gone"] += int((before.f_active & ~pool.f_active).sum())
            elif name == "recognise":
                seen["static_track"] += int(out.sum())
                seen["snapped"] += int(((before.f_sv < 0) & (pool.f_sv >= 0)).sum())
            elif name == "select":
                seen["fiducials"] += int(out[0].use.sum())
            return out
        return run

    monkeypatch.setattr(tracker_mod, "FUSED", False)  # the phase-by-phase path (test_dwell: the fused one equals it)
    monkeypatch.setattr(tracker_mod, "predict_slots", check("predict", pool_mod.predict_slots,
                                                            predict_slots_reference))
    monkeypatch.setattr(tracker_mod, "update_slots", check("update", pool_mod.update_slots, update_slots_reference))
    monkeypatch.setattr(tracker_mod, "manage", check("manage", track_management.manage, manage_reference))
    monkeypatch.setattr(tracker_mod, "recognise_static", check("recognise", fiducials.recognise_static,
                                                               recognise_static_reference))
    monkeypatch.setattr(tracker_mod, "select_fiducials", check("select", fiducials.select_fiducials,
                                                               select_fiducials_reference))
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO.parent / "paper_eds1_clutter.toml"),
                             **{"tracker.association": "mht", "tracker.static_fiducial_tracks": feedback,
                                "time.start_s": 400.0, "time.end_s": 700.0})
    api.run(scn, modes, runs=2, seed=5)
    assert min(seen.values()) > 0, seen


def test_window_mean_adds_as_numpy_does():
    """fiducials._static_tracks against recognised_static (NumPy's mean and sum over the window
    axis) on residuals of mixed magnitudes, for windows below, at and above NumPy's 8-way
    unrolled sum: equal decisions, and the decision rule sits at the margin (|mean| set to the
    bound computed both ways) so a different summation order would flip some of them."""
    rng = np.random.default_rng(3)
    B, F, Ps = 30, 20, 10
    flips = 0
    for W in (2, 7, 8, 9, 10, 16, 17, 63):
        Wall = W + 2  # the window is the last W entries
        rv = rng.normal(0, 1, (B, F, Wall)) * 10.0 ** rng.integers(-3, 3, (B, F, Wall))
        rvar = rng.uniform(0.01, 4, (B, F, Wall)) * 10.0 ** rng.integers(-2, 2, (B, F, Wall))
        # shift each track's window so that its mean, added in order, sits on the bound (+ or -)
        sem = np.sqrt(np.sum(np.sqrt(rvar[..., -W:]) ** 2, axis=-1)) / W
        bound = np.minimum(3.0 * sem, 1.0)
        rv[..., -W:] += (rng.choice([-1.0, 1.0], (B, F)) * bound - rv[..., -W:].sum(axis=-1) / W)[..., None]
        f_rn = rng.integers(W - 2, W + 3, (B, F))
        f_best = rng.integers(-1, 2 * Ps, (B, F))
        f_active = rng.random((B, F)) < 0.9
        status = np.where(rng.random((B, F)) < 0.9, CONFIRMED, 1)
        out = np.empty((B, F), bool)
        fiducials._static_tracks(f_active, status, f_best, rv, rvar, f_rn, Ps, W, 3.0, 1.0, out)
        rec = recognised_static(np.moveaxis(rv, -1, 0), np.sqrt(np.moveaxis(rvar, -1, 0)),
                                np.broadcast_to(f_rn >= W, (Wall, B, F)), W, 3.0, 1.0)
        expect = f_active & (status == CONFIRMED) & (f_best >= 0) & (f_best < Ps) & rec
        assert np.array_equal(out, expect), W
        assert expect.any() and (~expect & f_active & (f_rn >= W)).any()
        # the margin matters: the window added in order decides differently somewhere
        seq = np.zeros((B, F))
        for w in range(Wall - W, Wall):
            seq = seq + rv[..., w]
        sem_np = np.sqrt((np.sqrt(np.moveaxis(rvar, -1, 0)[-W:]) ** 2).sum(axis=0)) / W
        lim = np.minimum(3.0 * sem_np, 1.0)
        flips += int(((np.abs(seq / W) <= lim) != (np.abs(np.moveaxis(rv, -1, 0)[-W:].mean(axis=0)) <= lim)).sum())
    assert flips > 0


def test_snap_surveyed_matches_the_reference_on_contested_locations():
    """snap_surveyed (compiled bookkeeping) against snap_surveyed_reference on random static
    tracks near few surveyed locations: several candidates per location, locations already
    taken, tracks that stop being static and lose theirs; f_sv equal exactly."""
    rng = np.random.default_rng(9)
    B, F, Ps, R, U = 12, 8, 10, 3, 4
    L = 3
    lane_of, run_of = np.repeat(np.arange(L), B // L), np.tile(np.arange(R), B // R)
    lane_surveyed = np.array([True, False, True])
    n_snapped = 0
    for _ in range(20):
        survey_en = rng.uniform(-50, 50, (R, U, 2))
        xs = survey_en[run_of].repeat(3, axis=1)[:, :Ps].reshape(-1, 2) + rng.normal(0, 3, (B * Ps, 2))
        A = rng.normal(0, 2, (B * Ps, 2, 2))
        Pcs = A @ np.swapaxes(A, 1, 2) + np.eye(2)
        Af = rng.normal(0, 2, (R, U, 2, 2))
        foot = Af @ np.swapaxes(Af, -1, -2)
        static_track = rng.random((B, F)) < 0.6
        f_sv = np.where(rng.random((B, F)) < 0.3, rng.integers(0, U, (B, F)), -1)
        best_p = rng.integers(0, Ps, (B, F))
        f_sv_ref = f_sv.copy()
        args = (xs, Pcs, Ps, best_p, survey_en, foot, np.eye(2) * 4.0, 13.8, run_of, lane_of, lane_surveyed)
        fiducials.snap_surveyed(f_sv, static_track, *args)
        snap_surveyed_reference(f_sv_ref, static_track, *args)
        assert np.array_equal(f_sv, f_sv_ref)
        n_snapped += int((f_sv >= 0).sum())
    assert n_snapped > 0
