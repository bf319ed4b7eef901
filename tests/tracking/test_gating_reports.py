"""The dwell's reports per problem (``gating.dwell_reports``, compiled ``gather_reports``)
against the NumPy form it replaced (commit 84b00ca): ``Measurements.dwell_reports`` biased and
unbiased, picked per lane, ``np.nan_to_num``, the slant range and ln beta; equal bit for bit on
the clutter file, and with NaN and infinite entries planted."""
import numpy as np

from core import api
from core.tracking import gating


def _reference(meas, k, unbiased_b, run_of, fa, mdv):
    zb, zok_r, label_r = meas.dwell_reports(k, biased=True)
    zu, _, _ = meas.dwell_reports(k, biased=False)
    z = np.where(unbiased_b[:, None, None], zu[run_of], zb[run_of])
    z = np.nan_to_num(z)
    r_slant = np.maximum(z[..., 0], 1.0)
    return gating.DwellReports(z, zok_r[run_of], label_r, np.log(gating.beta_density(fa, r_slant, mdv)), r_slant)


def test_the_compiled_reports_equal_the_numpy_form():
    res = api.run(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"), ["no_bias", "surveyed"],
                  runs=3, seed=1)
    meas = res.meas
    meas.z_biased[7, 1, 2, 0] = np.nan  # planted: a missing and an infinite value
    meas.false_z[14, 0, 1, 2] = np.inf
    meas.z_unbiased[14, 2, 0, 1] = -np.inf
    run_of, unbiased = np.tile(np.arange(3), 2), np.repeat([True, False], 3)
    false_seen = 0
    for k in range(0, res.world.dwell_t_s.size, 7):
        got = gating.dwell_reports(meas, k, unbiased, run_of, 0.01, 2.0)
        want = _reference(meas, k, unbiased, run_of, 0.01, 2.0)
        for name, a, b in zip(gating.DwellReports._fields, got, want, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b), (k, name)
        false_seen += int(got.z_ok[:, res.world.n_targets:].sum())
    assert false_seen > 100  # the clutter's reports were among them


def _bits(a):
    """The float64 entries' bit patterns (the sign of a zero and a NaN's payload included)."""
    return np.ascontiguousarray(a).view(np.int64)


def _upper(S):
    return S[np.triu_indices(3)]


def _slot_inputs(rng):
    """A slot's H (3, 2), P (2, 2), R (3, 3), Hb (3, 5) in the gate's scales (as
    test_tracker.test_compiled_gate_matches_the_numpy_reference draws them)."""
    H = rng.normal(0, 1, (3, 2)) * np.array([1.0, 1e-5, 0.01])[:, None]
    A = rng.normal(0, 3, (2, 2))
    P = A @ A.T + np.eye(2)
    Rk = np.diag([36.0, 4e-6, 4.0])
    Hb = rng.normal(0, 1, (3, 5)) * np.array([1.0, 1e-5, 1e-3])[:, None]
    return H, P, Rk, Hb


def test_the_gates_upper_triangle_equals_the_full_slot_S_bit_for_bit():
    """``_slot_S_upper`` (what the gate forms) against ``_slot_S`` (the full S, the arithmetic the
    gate had; test_tracker.test_compiled_gate_matches_the_numpy_reference checks the gate against
    NumPy): the upper triangle the same bits, with a full Pb, a zero Pb (+0 and -0 entries, where
    the bias share's products are skipped) and the adversarial entries where the skip would change
    a bit: an entry whose sum before the bias share is -0 (the share's +0 terms make it +0), and a
    non-finite Hb (inf * 0 is NaN)."""
    rng = np.random.default_rng(28)
    S_full, S_up, T = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 5, 5))
    cases = []
    for _ in range(200):
        H, P, Rk, Hb = _slot_inputs(rng)
        Ab = rng.normal(0, 1, (5, 5)) * np.array([3.0, 3.0, 3.0, 5.0, 1e-3])[:, None]
        cases.append((H, P, Rk, Hb, Ab @ Ab.T, "full Pb"))
        cases.append((H, P, Rk, Hb, np.zeros((5, 5)), "zero Pb"))
        cases.append((H, P, Rk, Hb, -np.zeros((5, 5)), "-0 Pb"))
    H, P, Rk, Hb = _slot_inputs(rng)
    # S[0, 1] and S[1, 2] -0 before the bias share: R's entries -0, and every H P H' term -0
    # (H's rows 0 and 2 and P positive, row 1 -0)
    H0, P0, Rneg = np.abs(H), np.array([[2.0, 1.0], [1.0, 2.0]]), Rk.copy()
    H0[1] = -0.0
    Rneg[0, 1] = Rneg[1, 2] = -0.0
    cases.append((H0, P0, Rneg, Hb, np.zeros((5, 5)), "-0 sum before the share"))
    Rz = Rk.copy()
    Rz[0, 1] = 0.0
    cases.append((H0, P0, Rz, Hb, -np.zeros((5, 5)), "+0 sum before the share"))
    for bad in (np.inf, -np.inf, np.nan):
        Hbad = Hb.copy()
        Hbad[2, 4] = bad
        cases.append((H, P, Rk, Hbad, np.zeros((5, 5)), f"Hb {bad}"))
    fell_back = 0
    for H, P, Rk, Hb, Pb, name in cases:
        pb_zero = gating._zero_5x5(Pb)
        assert pb_zero == (not Pb.any()), name
        gating._slot_S(H, P, Rk, Hb, Pb, S_full, T)
        S_up[:] = 7.0
        gating._slot_S_upper(H, P, Rk, Hb, Pb, pb_zero, S_up, T)
        assert np.array_equal(_bits(_upper(S_up)), _bits(_upper(S_full))), name
        if name == "-0 sum before the share":  # the skip would have left -0 where _slot_S gives +0
            for r, q in ((0, 1), (1, 2)):  # the sum before the share, in _slot_S's order, in Python floats
                acc = float(Rneg[r, q])
                for a in range(2):
                    for c in range(2):
                        acc += float(H0[r, a]) * float(P0[a, c]) * float(H0[q, c])
                assert acc == 0.0 and np.signbit(acc), (r, q)
            assert not np.signbit(S_full[0, 1]) and not np.signbit(S_full[1, 2])
            fell_back += 1
        if name.startswith("Hb"):
            assert np.isnan(S_full[2, 2]) and np.isnan(S_up[2, 2])
            fell_back += 1
    assert fell_back == 4
