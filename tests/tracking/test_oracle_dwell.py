"""The decoupled oracle's compiled per-dwell glue (core/kernels/oracle_dwell.py) against the NumPy
expressions it replaces, at every dwell of real runs, bit for bit: the record against
``recording.write_tracks`` (``OracleAssociation.record_reference``), the reports and the
fiducial batch against the oracle's NumPy ``associate`` / ``fiducials`` of commit 317a165
(written out below). With several static groups, fewer covariance runs than runs and targets
without a track yet (their NEES NaN; detection probability 0.5)."""
import numpy as np
import pytest

from core import api
from core.estimation.interfaces import Record
from core.tracking import oracle


def _numpy_reports(self, dwell):
    """``OracleAssociation.associate`` and the head of ``update`` at commit 317a165."""
    k, Ts, Nm, Ns, rep = dwell.k, self.Ts, self.Nm, self.Ns, self.group_rep
    z = np.where(self.lanes.unbiased[:, None, None, None], self.meas.z_unbiased[k], self.meas.z_biased[k])
    upd = self.meas.detected[k] & self.valid
    return {"z": z, "upd": upd, "z_m": z[:, :, Ts:].reshape(Nm, 3), "u_m": upd[..., Ts:].reshape(-1),
            "z_s": z[rep][:, :, :Ts].reshape(Ns, 3), "u_s": upd[rep][..., :Ts].reshape(-1)}


def _numpy_fiducials(self):
    """``OracleAssociation.fiducials``' per-dwell arrays at commit 317a165."""
    est_idx, Ne, T, Ts, Tm = self.lanes.estimating, self.Ne, self.world.n_targets, self.Ts, self.Tm
    ge = self.lane_group[est_idx]
    return {"static_en": self.xs_g[ge].reshape(Ne, Ts, 2), "static_P": self.Ps_g[ge].reshape(Ne, Ts, 2, 2),
            "road_row": self.row_c[est_idx].reshape(Ne, Tm, -1),
            "road_var": self.Pc[est_idx][..., 0, 0].reshape(Ne, Tm), "z": self.z[est_idx].reshape(Ne, T, 3),
            "use": (self.fid_e & self.upd[est_idx]).reshape(Ne, T)}


def _same(a, b, name):
    assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes(), name


@pytest.mark.parametrize("static_tracks", ["uncorrected", "bias_corrected"])
def test_the_compiled_glue_equals_the_numpy_expressions_bit_for_bit(monkeypatch, static_tracks):
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{
        "tracker.static_fiducial_tracks": static_tracks, "detection.probability": 0.5,
        "detection.static_probability": 0.5})
    refs, outs, checked = [], [], {"reports": 0, "fiducials": 0}
    record, associate, fiducials = (oracle.OracleAssociation.record, oracle.OracleAssociation.associate,
                                    oracle.OracleAssociation.fiducials)

    def record_(self, dwell, out):
        if dwell.k == 0:
            L, R, T = out.track_nees.shape[1:]
            refs.append(Record.allocate(out.track_nees.shape[0], L, R, out.track_P_en.shape[2], T,
                                        out.bias_est.shape[3]))
            outs.append(out)
        record(self, dwell, out)
        self.record_reference(dwell, refs[-1])

    def associate_(self, dwell, bias):
        want = _numpy_reports(self, dwell)
        associate(self, dwell, bias)
        for name, b in want.items():
            _same(getattr(self.reports, name), b, name)
        checked["reports"] += 1

    def fiducials_(self, dwell):
        batch = fiducials(self, dwell)
        for name, b in _numpy_fiducials(self).items():
            _same(getattr(batch, name), b, name)
        checked["fiducials"] += 1
        return batch

    monkeypatch.setattr(oracle.OracleAssociation, "record", record_)
    monkeypatch.setattr(oracle.OracleAssociation, "associate", associate_)
    monkeypatch.setattr(oracle.OracleAssociation, "fiducials", fiducials_)
    res = api.run(scn, ["no_bias", "bias_comp", "surveyed", "non_surveyed", "tracks"], runs=3, seed=5,
                  covariance_runs=2)
    K = res.times_s.size
    assert checked == {"reports": K, "fiducials": K} and len(refs) == 1
    out, ref = outs[0], refs[0]
    assert out.track_P_en.shape[2] == 2 and out.track_nees.shape[2] == 3
    assert np.isnan(ref.track_nees[0]).any() and not np.isnan(ref.track_nees[-1]).all()  # tracks start later
    for f in ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "track_nees",
              "track_nees_position"):
        _same(getattr(out, f), getattr(ref, f), f)
