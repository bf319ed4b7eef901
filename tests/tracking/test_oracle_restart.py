"""The decoupled oracle's mover tracks restart from their reports when lost
(core/tracking/oracle.py, module docstring; ``gating.road_outside_gate``, ``gating.LOST_GATE``)."""
import numpy as np
import pytest

from core import api
from core.kernels.bundles import RoadPrediction
from core.tracking import gating, oracle

DENSE_010 = api.SCENARIO_DIR / "sweeps" / "variants" / "dense_010.toml"


def _capture(monkeypatch, shift=None):
    """The OracleAssociation instances api.run builds; with shift = (t_s, metres), the first mover
    track of lane 0, run 0 is moved that far along its road after the update at t_s."""
    made = []
    init, update = oracle.OracleAssociation.__init__, oracle.OracleAssociation.update

    def init_(self, *a, **k):
        init(self, *a, **k)
        made.append(self)

    def update_(self, dwell, bias):
        update(self, dwell, bias)
        if shift is not None and dwell.t_s == shift[0]:
            self.xr[0, 0, 0, :, 0] += shift[1]

    monkeypatch.setattr(oracle.OracleAssociation, "__init__", init_)
    monkeypatch.setattr(oracle.OracleAssociation, "update", update_)
    return made


def test_the_gate_kernel_equals_the_numpy_distance():
    """out = the report's smallest y' S^-1 y over the IMM models exceeds the gate, with
    S = H P H' + R + Hb Pb Hb' and Pb the problem's (track i in problem i // per_problem); only
    where a report is assigned."""
    rng = np.random.default_rng(3)
    N, Mo, per = 12, 2, 3
    H, Hb = rng.normal(size=(N, Mo, 3, 2)), rng.normal(size=(N, Mo, 3, 5)) * 0.3
    A = rng.normal(size=(N, Mo, 2, 2))
    P = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(2)
    Rk = np.broadcast_to(np.diag([1.0, 0.5, 2.0]), (N, Mo, 3, 3)).copy()
    B = rng.normal(size=(N // per, 5, 5))
    Pb = B @ np.swapaxes(B, -1, -2)
    zp = rng.normal(size=(N, Mo, 3))
    z = zp[:, 0] + rng.normal(size=(N, 3)) * np.linspace(0.5, 8.0, N)[:, None]
    upd = np.ones(N, bool)
    upd[5] = False
    S = H @ P @ np.swapaxes(H, -1, -2) + Rk + Hb @ Pb[np.arange(N) // per][:, None] @ np.swapaxes(Hb, -1, -2)
    y = z[:, None] - zp
    y[..., 1] = (y[..., 1] + np.pi) % (2 * np.pi) - np.pi
    d2 = np.einsum("nmi,nmi->nm", y, np.linalg.solve(S, y[..., None])[..., 0]).min(axis=1)
    gate = float(np.median(d2))
    out = np.zeros(N, bool)
    gating.road_outside_gate(RoadPrediction(np.full((N, Mo), 0.5), zp, H, Rk, Hb), P, Pb, per, z, upd, gate, out)
    np.testing.assert_array_equal(out, (d2 > gate) & upd)
    assert out.any() and not out.all()


def test_a_track_moved_off_its_target_restarts_from_its_reports(monkeypatch):
    """A mover's track moved 2 km along its road (paper scenario, lane 0 of one run, at 600 s):
    its next report lies far beyond the gate and updates nothing, the one after restarts it, and
    it is back on its target at once (the other lane's track is not touched): RMS HTLE 2.7 m over
    610-700 s. With the restart switched off the manoeuvre model pulls the track back, past its
    target, and leaves it tens of metres off for minutes (RMS 60 m there)."""
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    for gate in (gating.LOST_GATE, np.inf):
        monkeypatch.setattr(oracle, "LOST_GATE", gate)
        made = _capture(monkeypatch, shift=(600.0, 2000.0))
        res = api.run(scn, ("tracks", "no_bias"), runs=1, seed=1)
        t = res.times_s
        h = res.htle[(t > 610.0) & (t < 700.0)][:, :, 0, res.world.mover_index[0]]  # (K, L)
        rms = np.sqrt(np.mean(h**2, axis=0))
        if gate == gating.LOST_GATE:
            assert made[0].restarts == 1 and made[0].outliers == 1
            assert h.max() < 30.0 and rms[0] < 10.0
        else:
            assert made[0].restarts == 0
            assert rms[0] > 30.0 and rms[1] < 10.0


def test_no_track_of_the_dense_grid_stays_lost(monkeypatch):
    """dense_010, 4 runs: the tracks mode's mover-008 of run 3 starts on the wrong leg of a bend
    and then runs away from its target mirrored about the bend (per-run RMS HTLE 3.5 km without
    the restart: one sensor's reports fit the mirrored track, the other's do not). With the
    restart every mover's per-run RMS HTLE is under 150 m (mover-003's 90 s in the MDV notch,
    coasting, gives about 100 m) and the all-movers figure is within 2.5 x the median mover's."""
    made = _capture(monkeypatch)
    res = api.run(api.load_scenario(DENSE_010), ("tracks",), runs=4, seed=1)
    assert made[0].restarts > 0
    lo, hi = res.window()
    w = (res.times_s >= lo) & (res.times_s <= hi)
    per_track = np.sqrt(np.nanmean(res.htle[w][:, 0][..., ~res.is_static] ** 2, axis=0))  # (R, Tm)
    assert per_track.max() < 150.0
    names = np.array(res.world.target_names)[res.world.mover_index]
    median = np.median([res.mean_rms_htle("tracks", n) for n in names])
    assert res.mean_rms_htle("tracks") < 2.5 * median


def test_the_first_report_after_a_long_coast_restarts_at_once(monkeypatch):
    """dense_010, one run: mover-003 leaves the MDV notch at 1003.5 s after 93 s without a report,
    750 m behind (it sped up from 5 to 13 m/s unseen). That report is beyond the gate and the
    track has had none for more than LOST_COAST_S: it restarts there, in every lane, and is on
    its target at once, instead of coasting on to its next report."""
    made = _capture(monkeypatch)
    res = api.run(api.load_scenario(DENSE_010), ("no_bias", "tracks"), runs=1, seed=1)
    k = int(np.flatnonzero(res.times_s == 1003.5)[0])
    h = res.htle[:, :, 0, res.world.target_names.index("mover-003")]  # (K, L)
    assert h[k - 1].min() > 700.0 and h[k].max() < 30.0
    assert made[0].restarts == 2 and made[0].outliers == 0


@pytest.mark.parametrize("scenario", ["paper_eds1.toml", "paper_eds1_clutter.toml"])
def test_no_track_restarts_on_the_paper_files(monkeypatch, scenario):
    """A consistent track meets the restart rule (two of three reports beyond chi2_3(1 - 1e-6))
    about 3 times in 10^12 reports: none in the paper modes' 20 runs (about 2.6 x 10^5 mover
    reports); 100 runs, with the ignore mode too, measured none either (5 outliers, no restart)."""
    made = _capture(monkeypatch)
    api.run(api.load_scenario(api.SCENARIO_DIR / scenario), api.PAPER_MODES, runs=20, seed=1)
    assert made and made[0].restarts == 0
