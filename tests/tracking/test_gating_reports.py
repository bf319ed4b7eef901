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
