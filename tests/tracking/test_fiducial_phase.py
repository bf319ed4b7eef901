"""The tracker's fiducial phase in one compiled call (``core.tracking.fiducial_phase``) against the
reference path it replaced (``tracker.FUSED_FIDUCIALS`` off; also ``tracker.FUSED`` off, as in
test_dwell: ``fiducials.recognise_static``, ``fiducials.select_fiducials``, the road-map variances
and ``TrackerLog.log_fiducials``, whose kernels test_pool_kernels checks against their NumPy
references), and its new arithmetic against NumPy and LAPACK.

Expected values: the reference path on the same scenario, seed and modes (every array of the
estimation and of the tracker's result equal bit for bit; at every dwell the batch, the surveyed
locations taken and the provenance rows equal); ``np.linalg.inv`` and ``np.einsum`` for the
surveyed gate's inverse and distance."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from numba import njit

from checks import result_arrays
from core import api
from core.tracking import fiducial_phase, tracker

MODE_SETS = {
    # every decoupled kind; the estimating lanes consecutive: the batch's track rows are views of the pool's
    "paper": api.PAPER_MODES,
    # the estimating lanes apart: the phase copies their rows
    "apart": ("surveyed", "bias_comp", "non_surveyed", "no_bias", "tracks"),
}


def _scenario(association, **overrides):
    return api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                              **{"tracker.association": association, "time.end_s": 700.0, **overrides})


def _map_error(scn):
    """Every mover's road mapped with a 5 m lateral error (the road fiducials' road_map_var)."""
    return {f"targets[{i}].map_error_sigma_m": 5.0 for i in range(len(scn.targets))}


def _run(monkeypatch, fused, scn, modes, runs):
    monkeypatch.setattr(tracker, "FUSED", True)
    monkeypatch.setattr(tracker, "FUSED_FIDUCIALS", fused)
    return api.run(scn, modes, runs=runs, seed=2)


@pytest.mark.parametrize("association, modes, map_error, used, runs", [
    ("gnn", "paper", False, 5, 3), ("mht", "paper", False, 5, 3), ("mht", "apart", True, 5, 3),
    # one surveyed location and one run: some dwells have one candidate for it (6 of 400), where
    # einsum's one-number output adds in another order (``_gate_d2``'s single)
    ("gnn", "apart", False, 1, 1)])
def test_the_compiled_fiducial_phase_gives_the_reference_result_bit_for_bit(monkeypatch, association, modes,
                                                                            map_error, used, runs):
    scn = _scenario(association, **{"fiducials.static_movers_used": used})
    if map_error:
        scn = api.with_overrides(scn, **_map_error(scn))
    calls = {"n": 0}
    original = fiducial_phase.fiducial_phase

    def counted(*args):
        calls["n"] += 1
        return original(*args)

    ref = result_arrays(_run(monkeypatch, False, scn, MODE_SETS[modes], runs).est)
    assert calls["n"] == 0
    monkeypatch.setattr(tracker, "fiducial_phase", counted)
    new_res = _run(monkeypatch, True, scn, MODE_SETS[modes], runs)
    new = result_arrays(new_res.est)
    assert calls["n"] > 100, calls
    assert ref.keys() == new.keys() and len(ref) > 30
    differ = [k for k in ref if not np.array_equal(ref[k], new[k], equal_nan=True)]
    assert not differ, differ
    # the run exercised every estimating kind's fiducials
    lanes = [MODE_SETS[modes].index(m) for m in ("surveyed", "non_surveyed", "tracks")]
    assert (new_res.est.tracker.fiducial_updates[lanes] > 0).all(), new_res.est.tracker.fiducial_updates


def test_each_dwell_gives_the_reference_batch_locations_and_provenance(monkeypatch):
    """Per dwell (mht, the estimating lanes apart, map error): the compiled phase on the tracker's
    pool and the reference on a copy of it give the same batch (every field, dtype and shape), the
    same surveyed locations taken (f_sv) and the same provenance rows."""
    scn = _scenario("mht")
    scn = api.with_overrides(scn, **_map_error(scn))
    seen = {"batches": 0, "snapped": 0, "fiducials": 0}
    fused_fiducials = tracker.MeasurementTracker.fiducials

    def both(self, dwell):
        other = copy.copy(self)  # the reference on copies of what the phase writes: the pool, the log
        other.pool, other.log = copy.deepcopy(self.pool), copy.copy(self.log)
        other.log.fid_log = list(self.log.fid_log)
        sv_before = self.pool.f_sv.copy()
        monkeypatch.setattr(tracker, "FUSED_FIDUCIALS", False)
        ref = fused_fiducials(other, dwell)
        monkeypatch.setattr(tracker, "FUSED_FIDUCIALS", True)
        new = fused_fiducials(self, dwell)
        assert np.array_equal(self.pool.f_sv, other.pool.f_sv)
        assert len(self.log.fid_log) == len(other.log.fid_log)
        if self.log.fid_log:
            a, b = self.log.fid_log[-1], other.log.fid_log[-1]
            assert a.dtype == b.dtype and np.array_equal(a, b)
        assert (ref is None) == (new is None)
        if new is not None:
            for name in ref._fields:
                x, y = getattr(ref, name), getattr(new, name)
                assert x.dtype == y.dtype and x.shape == y.shape, name
                used = ref.use if name == "z" else np.ones(x.shape, bool)  # z is read where used only
                assert np.array_equal(x[used], y[used], equal_nan=True), name
            seen["batches"] += 1
            seen["fiducials"] += int(new.use.sum())
        seen["snapped"] += int(((sv_before < 0) & (self.pool.f_sv >= 0)).sum())
        return new

    monkeypatch.setattr(tracker.MeasurementTracker, "fiducials", both)
    monkeypatch.setattr(tracker, "FUSED", True)
    api.run(scn, MODE_SETS["apart"], runs=2, seed=5)
    assert min(seen.values()) > 0, seen


@pytest.mark.parametrize("fiducial_modes", [("surveyed@coupled",), ("non_surveyed@coupled", "tracks@coupled")])
def test_coupled_modes_keep_their_own_fiducial_step(monkeypatch, fiducial_modes):
    """The @coupled modes' tracker (``CoupledTracker``) has its own fiducial step (the joint
    update): the compiled phase is never called for them."""
    calls = {"n": 0}

    def counted(*args):
        calls["n"] += 1
        raise AssertionError("fiducial_phase called for a coupled mode")

    monkeypatch.setattr(tracker, "fiducial_phase", counted)
    api.run(_scenario("gnn", **{"time.end_s": 550.0}), fiducial_modes, runs=1, seed=1)
    assert calls["n"] == 0


# ---------------------------------------------------------------------------------------------
# the surveyed gate's arithmetic against NumPy and LAPACK


@njit(cache=False)
def _inv_all(A, out):
    for n in range(A.shape[0]):
        out[n, 0, 0], out[n, 0, 1], out[n, 1, 0], out[n, 1, 1] = fiducial_phase._inv2(A[n, 0, 0], A[n, 0, 1],
                                                                                        A[n, 1, 0], A[n, 1, 1])


@njit(cache=False)
def _d2_all(xs, Pcs, en, P, foot, out):
    single = out.size == 1
    for n in range(xs.shape[0]):
        for u in range(en.shape[1]):
            out[n, u] = fiducial_phase._gate_d2(xs[n], Pcs[n], en[n, u], P, foot[n, u], single)


def _covariances(rng, shape):
    M = rng.normal(size=(*shape, 2, 2)) * 10.0 ** rng.integers(-2, 4, (*shape, 1, 1))
    return M @ np.swapaxes(M, -1, -2) + np.eye(2) * 10.0 ** rng.integers(-3, 2, (*shape, 1, 1))


def test_the_gate_inverse_is_the_closed_form_and_numpys_to_rounding():
    """``_inv2`` against ``fiducials.inverse2`` (the same steps elementwise in NumPy: the same bits on
    every machine) bit for bit, and against ``np.linalg.inv`` (LAPACK's dgesv, through the BLAS
    kernels the processor selects) within 8 eps cond(A) of the inverse's largest entry, on
    covariances over 10 decades, general matrices (both pivots, negative ones) and ties of the
    pivot column (|a10| = |a00|: the first row kept, as LAPACK does). On the machine that wrote
    them the three are equal bit for bit; another BLAS may differ in the last bits."""
    from core.tracking.fiducials import inverse2

    rng = np.random.default_rng(11)
    general = rng.normal(size=(100_000, 2, 2))
    ties = rng.normal(size=(1000, 2, 2))
    ties[:, 1, 0] = ties[:, 0, 0] * rng.choice([-1.0, 1.0], 1000)
    for A in (_covariances(rng, (100_000,)), general, ties):
        out = np.empty_like(A)
        _inv_all(A, out)
        closed = np.stack(inverse2(A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]), axis=-1).reshape(A.shape)
        assert np.array_equal(out, closed)
        lapack = np.linalg.inv(A)
        scale = np.abs(lapack).max(axis=(1, 2)) * np.linalg.cond(A) * 8 * np.finfo(float).eps
        assert np.all(np.abs(out - lapack).max(axis=(1, 2)) <= scale)


def test_the_gate_distance_is_the_references():
    """``_gate_d2`` against ``fiducials.gate_distances`` (snap_surveyed's, elementwise NumPy) bit for
    bit, and against np.einsum("nui,nuij,nuj->nu", dx, np.linalg.inv(Sg), dx) within 1e-9 of the
    distance (Sg = Pcs + P + footprint; cond(Sg) up to about 1e6), for 1 to 7 surveyed points and 1
    to 500 candidates; one candidate and one point (einsum's one-number output adds in another
    order, and so do both) 100 times."""
    from core.tracking.fiducials import gate_distances

    rng = np.random.default_rng(12)
    for n, U in ((40, 3), (500, 5), (7, 7), (1, 4), (3, 1)) + ((1, 1),) * 100:
        xs = rng.normal(0, 300, (n, 2))
        Pcs = _covariances(rng, (n,))
        en = rng.normal(0, 300, (n, U, 2))
        P = _covariances(rng, ())
        foot = _covariances(rng, (n, U))
        dx = xs[:, None] - en
        Sg = Pcs[:, None] + P + foot
        out = np.empty((n, U))
        _d2_all(xs, Pcs, en, P, foot, out)
        assert np.array_equal(out, gate_distances(dx, Sg))
        expected = np.einsum("nui,nuij,nuj->nu", dx, np.linalg.inv(Sg), dx)
        assert np.all(np.abs(out - expected) <= 1e-9 * np.abs(expected))
