"""The oracle association: track j takes the report of target j (truth labels).

With truth labels every target has one track from its first report on; a mover's track is an
IMM of two road-constrained models on its own road, a static mover's a fixed ground point.
The filter work runs in the compiled steps (``core.kernels``) on flat views of the state
arrays, every lane, run and target at once, split over numba's threads where there are enough
tracks (``core.kernels.threaded_steps``; the same bits for any split).

Static-mover tracks depend on a mode only through its measurements (biased or not) and its R
(inflated or not), not on the bias estimate (see ``predict``): modes that agree on both share
one bank of static tracks ("static groups").

No track stays lost: a mover's report beyond ``gating.LOST_GATE`` (chi-square, 3 dof, at
1 - 1e-6) of its track's prediction under both IMM models updates nothing (an outlier, taken as
a miss); when one of the track's two reports before it was beyond the gate too, or the track
has had no report for more than ``gating.LOST_COAST_S``, the report restarts the track instead,
as a new track starts (``update``; ``outliers`` and ``restarts`` count them). A track that has
lost its target puts its reports there: all of them, or, when it runs mirrored about a bend,
those of one sensor (the other's alternate with them, hence two of three, not two in a row). A
consistent track puts one there once in 10^6 reports and two of three about 3 in 10^12. One
report is not enough: restarting from an outlier puts the track where the outlier is (the paper
scenario, 100 runs, seed 1, run 18: target-3's report at 1084.5 s has a 5.4-sigma azimuth
error; the coupled estimator, which restarts on one report, puts the track 398 m off). After a
long coast a report that far off is a lost track, not an outlier, and waiting for a second
costs the track's error over the wait (dense_010, one run: mover-003 comes out of a 93 s MDV
notch, through a speed change, 750 m behind).

The distance is taken on S = H P H' + R + H_b P_b H_b' (``gating.road_outside_gate``), P_b the
bias error the track's prediction may carry: the predicted bias covariance in the lanes that
estimate it (the measurement tracker's gate), none with unbiased reports, and where biased
reports meet no bias estimate the difference of the two sensors' stationary biases
(2 diag(sigma_b^2): a track that has absorbed one sensor's bias meets the other's), of which
bias_comp's inflated R holds one share already. On the dense grid a track started on the wrong
leg of a bend would otherwise stay kilometres off (dense_010, 4 runs: mover-008 of run 3,
per-run RMS HTLE 3.5 km in ``tracks``).
"""
from __future__ import annotations

import time

import numpy as np

from core.estimation.interfaces import BiasPrediction, Dwell, FiducialBatch, Record
from core.estimation.modes import ModeLanes
from core.estimation.parameters import FilterSettings
from core.filters.target_filter import coast_psd
from core.kernels import threaded_steps as kernels
from core.kernels.bundles import ROW_WIDTH, RoadCombined, RoadPrediction, RoadTracks, StaticPrediction
from core.kernels.oracle_dwell import (
    DwellReports,
    FiducialGather,
    FiducialParts,
    LaneLayout,
    OracleTrackState,
    TrackReports,
    TrackRows,
    oracle_fiducials,
    oracle_reports,
    record_oracle_dwell,
)
from core.models.bias_dynamics import N_BIAS
from core.models.measurement import ground_from_measurement, horizontal_covariance_from_measurement
from core.tracking.gating import LOST_COAST_S, LOST_GATE, road_outside_gate
from core.tracking.recording import write_tracks


def fiducial_masks(modes, world, static_used: int):
    """Per lane and target: use as fiducial, and at its surveyed location. (L, T) bool each."""
    T = world.n_targets
    is_used_static = np.zeros(T, bool)
    is_used_static[world.static_index[:static_used]] = True
    mover = ~world.is_static
    fid = np.zeros((len(modes), T), bool)
    surveyed = np.zeros((len(modes), T), bool)
    for i, m in enumerate(modes):  # a few modes, set up once
        if "surveyed" in m.fiducials:
            fid[i] |= is_used_static
            surveyed[i] |= is_used_static
        if "non_surveyed" in m.fiducials:
            fid[i] |= is_used_static
        if "tracks" in m.fiducials:
            fid[i] |= mover
    return fid, surveyed


class OracleAssociation:
    """Truth-label association over every lane, run and target (``interfaces.Association``)."""

    def __init__(self, world, meas, scn, settings: FilterSettings, modes, covariance_runs: int = 1):
        si, mi = world.static_index, world.mover_index
        if not (np.array_equal(si, np.arange(si.size)) and np.array_equal(mi, np.arange(si.size, world.n_targets))):
            raise ValueError("targets must be ordered static movers first, then movers (simulation.build_world)")
        self.world, self.meas, self.frame = world, meas, world.frame
        self.table, self.R_meas, self.motion = settings.road_table, settings.meas_cov, settings.motion
        self.coast = settings.coast  # the coasting noise's (rate, a, ramp, after) (``target_filter.coast_psd``)
        # each road's map-error lateral variance: its predictions and its fiducial add that share
        self.map_var, self.noise = settings.map_var_m2, settings.noise
        self.initial_speed_sigma_mps = settings.initial_speed_sigma_mps
        self.feedback = scn.tracker.static_fiducial_tracks == "bias_corrected"
        self.lanes = ModeLanes.of(modes)
        L, R, T = len(modes), meas.n_runs, world.n_targets
        self.L, self.R, self.Rc, self.Ts, self.Tm = L, R, min(covariance_runs, R), si.size, mi.size
        self._static_groups(modes)
        self._allocate_tracks()
        # each step's chunks on numba's threads (``kernels.threaded_steps``), for this thread's count: once,
        # as step_chunks costs ~3 us a call
        self.chunks = {step: kernels.step_chunks(n, step) for step, n in (
            ("road_predict", self.Nm), ("road_update", self.Nm), ("static_predict", self.Ns),
            ("static_update", self.Ns))}
        self._fiducial_inputs(modes, scn, settings)
        self.valid = np.zeros((L, R, T), bool)
        self.lost_m = np.zeros(self.Nm, bool)  # per dwell: the mover track's report is beyond LOST_GATE
        self.out1_m = np.zeros(self.Nm, bool)  # the mover track's last report was beyond LOST_GATE
        self.out2_m = np.zeros(self.Nm, bool)  # ... its report before that
        self.t_report_m = self.reports.t_report_m  # the time of the mover track's last report (s)
        self._lost_history = False  # out1_m or out2_m holds a True
        self._gate_estimating, self._gate_factor = None, None
        # the multiple of the bias prior in the lost gate's S of the lanes that estimate nothing (module docstring)
        la = self.lanes
        self.gate_prior = np.where(la.unbiased, 0.0, np.where(la.inflate, 1.0, 2.0))[:, None, None, None]
        self.outliers = 0  # mover reports beyond LOST_GATE that updated nothing
        self.restarts = 0  # mover tracks started again from a report beyond LOST_GATE (two of three)
        self.t_target = 0.0  # time in the target-filter steps, for the benchmark

    def _static_groups(self, modes):
        """Lanes that share one bank of static tracks (see the module docstring)."""
        group_key = [(m.unbiased, m.inflate_R, i if self.feedback and m.estimates_bias else -1)
                     for i, m in enumerate(modes)]
        keys = list(dict.fromkeys(group_key))
        self.lane_group = np.array([keys.index(g) for g in group_key])
        self.group_rep = np.array([group_key.index(g) for g in keys])  # a mode of each group
        self.G = len(keys)

    def _allocate_tracks(self):
        L, R, Ts, Tm, G, Mo = self.L, self.R, self.Ts, self.Tm, self.G, 2
        self.xs_g = np.zeros((G, R, Ts, 2))
        self.Ps_g = np.tile(np.eye(2), (G, R, Ts, 1, 1))
        self.xr = np.zeros((L, R, Tm, Mo, 2))
        self.Pr = np.tile(np.eye(2), (L, R, Tm, Mo, 1, 1))
        self.mu = np.broadcast_to(np.array([0.5, 0.5]), (L, R, Tm, Mo)).copy()
        # flat, contiguous views for the compiled per-dwell steps (they update in place)
        self.Nm, self.Ns = L * R * Tm, G * R * Ts
        inflate = self.lanes.inflate
        self.road_f = np.broadcast_to(np.arange(Tm), (L, R, Tm)).reshape(-1).copy()
        self.infl_m = np.broadcast_to(inflate[:, None, None], (L, R, Tm)).reshape(-1).copy()
        self.infl_s = np.broadcast_to(inflate[self.group_rep][:, None, None], (G, R, Ts)).reshape(-1).copy()
        self.xc = np.zeros((L, R, Tm, 2))
        self.Pc = np.zeros((L, R, Tm, 2, 2))
        self.row_c = np.zeros((L, R, Tm, ROW_WIDTH))
        self.c_r = np.zeros((L, R, Tm, Mo))
        self.zp_r = np.zeros((L, R, Tm, Mo, 3))
        self.H_r = np.zeros((L, R, Tm, Mo, 3, 2))
        self.Rm_r = np.zeros((L, R, Tm, Mo, 3, 3))
        self.zp_s = np.zeros((G, R, Ts, 3))
        self.H_s = np.zeros((G, R, Ts, 3, 2))
        self.Rm_s = np.zeros((G, R, Ts, 3, 3))
        Hb_r, Hb_s = np.zeros((L, R, Tm, Mo, 3, 5)), np.zeros((G, R, Ts, 3, 5))  # d(z)/d(bias), unused here
        self.b_s_zero = np.zeros((self.Ns, N_BIAS))  # static tracks predict without the bias (default)
        # flat views the compiled steps update in place
        Nm, Ns = self.Nm, self.Ns
        self.road_tracks = RoadTracks(self.xr.reshape(Nm, Mo, 2), self.Pr.reshape(Nm, Mo, 2, 2),
                                      self.mu.reshape(Nm, Mo))
        self.road_pred = RoadPrediction(self.c_r.reshape(Nm, Mo), self.zp_r.reshape(Nm, Mo, 3),
                                        self.H_r.reshape(Nm, Mo, 3, 2), self.Rm_r.reshape(Nm, Mo, 3, 3),
                                        Hb_r.reshape(Nm, Mo, 3, 5))
        self.static_pred = StaticPrediction(self.zp_s.reshape(Ns, 3), self.H_s.reshape(Ns, 3, 2),
                                            self.Rm_s.reshape(Ns, 3, 3), Hb_s.reshape(Ns, 3, 5))
        self.road_combined = RoadCombined(self.xc.reshape(Nm, 2), self.Pc.reshape(Nm, 2, 2),
                                          self.row_c.reshape(Nm, ROW_WIDTH))
        self.xs_flat, self.Ps_flat = self.xs_g.reshape(Ns, 2), self.Ps_g.reshape(Ns, 2, 2)
        self.b_m = np.zeros((Nm, N_BIAS))  # the bias each mover track's prediction subtracts
        self.b_m3 = self.b_m.reshape(L * R, Tm, N_BIAS)
        self.road_arrays, self.ground_arrays = self.table.kernel_arrays, self.frame.kernel_arrays
        T = Ts + Tm
        self.reports = TrackReports(np.zeros((L, R, T, 3)), np.zeros((L, R, T), bool), np.zeros((Nm, 3)),
                                    np.zeros(Nm, bool), np.zeros((Ns, 3)), np.zeros(Ns, bool), np.zeros(Nm, bool),
                                    np.zeros(Nm))  # the dwell's (oracle_reports); t_report_m kept across dwells
        self.layout = LaneLayout(self.lanes.unbiased.copy(), self.group_rep.copy(), Ts)

    def _fiducial_inputs(self, modes, scn, settings: FilterSettings):
        """The fixed parts of the fiducial batch: which targets are fiducials, the survey."""
        world, meas, si = self.world, self.meas, self.world.static_index
        est_idx = self.lanes.estimating
        Le, R, Ts = est_idx.size, self.R, self.Ts
        self.Ne = Le * R
        fid, surveyed = fiducial_masks(modes, world, scn.fiducials.static_movers_used)
        self.fid_e = fid[est_idx][:, None, :]                   # (Le, 1, T)
        surv_s = surveyed[est_idx][:, None, :][..., si]         # (Le, 1, Ts)
        self.P_survey = settings.survey_cov_m2
        Xsv, _, Jsv = self.frame.ground(meas.survey_en_m[:, si], jacobian=True)  # (R, Ts, ...) fixed points
        self.surv_e = np.broadcast_to(surv_s, (Le, R, Ts)).reshape(self.Ne, Ts).copy()
        self.est_idx, self.fid_e2 = est_idx, np.ascontiguousarray(fid[est_idx])
        Ne, Tm, T = self.Ne, self.Tm, world.n_targets
        self.fiducial_parts = FiducialParts(np.zeros((Ne, Ts, 2)), np.zeros((Ne, Ts, 2, 2)),
                                            np.zeros((Ne, Tm, ROW_WIDTH)), np.zeros((Ne, Tm)), np.zeros((Ne, T, 3)),
                                            np.zeros((Ne, T), bool))
        self.map_var_e = {"road_map_var": np.tile(self.map_var, (Ne, 1))} if self.map_var.any() else {}
        self.Xsv_e = np.broadcast_to(Xsv, (Le, R, Ts, 3)).reshape(self.Ne, Ts, 3).copy()
        self.Jsv_e = np.broadcast_to(Jsv, (Le, R, Ts, 3, 2)).reshape(self.Ne, Ts, 3, 2).copy()

    def predict(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """IMM mix + time update of every road-constrained mover track (static tracks stay
        put); predicted measurements and gradients with the predicted bias."""
        R, Ns = self.R, self.Ns
        self.b_m3[...] = bias.used.reshape(self.L * R, 1, N_BIAS)  # every mover track's lane and run
        sensor = dwell.sensor_state
        t_k = time.perf_counter()
        # a track that missed its last update(s) coasts: the ramps' noise since its last report on top
        q_gap = coast_psd(self.t_report_m, dwell.t_s - dwell.dt_s, dwell.t_s, *self.coast)
        motion = self.motion._replace(q_gap=q_gap) if q_gap.any() else self.motion
        kernels.road_predict(self.road_tracks, motion, dwell.dt_s, self.road_f, self.road_arrays, sensor,
                             self.b_m, self.infl_m, self.noise, self.road_pred,
                             self.chunks["road_predict"])
        # Static-mover tracks predict without the bias estimate by default
        # (tracker.static_fiducial_tracks = "uncorrected"): they are the non-surveyed
        # fiducials, and a fiducial that is itself corrected by the bias it anchors drifts with
        # it along the unobservable directions ("bias_corrected", the paper's Fig. 3 taken
        # literally; see the README for the figures). Kept free of that feedback they average
        # the biased reports over the whole run, and the bias filter estimates the bias
        # relative to that average: the paper's "averaging effect of the dynamic bias models".
        if self.feedback:
            b_s = np.broadcast_to(bias.used[self.group_rep][:, :, None, :],
                                  (self.G, R, self.Ts, N_BIAS)).reshape(Ns, N_BIAS).copy()
        else:
            b_s = self.b_s_zero
        kernels.static_predict(self.xs_flat, self.ground_arrays, sensor, b_s, self.infl_s, self.noise,
                               self.static_pred, self.chunks["static_predict"])
        self.t_target += time.perf_counter() - t_k

    def associate(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """Track j takes report j, the report of target j, when detected (the truth-label
        association of ``association.associate_oracle``, without an index array): each lane's
        reports z (L, R, T, 3), biased or not, and upd, the tracks that take one, with their
        flat copies for the filter kernels (``kernels.oracle_dwell.oracle_reports``)."""
        k, meas = dwell.k, self.meas
        self.has = meas.detected[k]  # (R, T), broadcast against the (L, R, T) arrays
        self.starts = oracle_reports(DwellReports(meas.z_biased[k], meas.z_unbiased[k], self.has), self.layout,
                                     self.valid, dwell.t_s, LOST_COAST_S, self.reports)
        self.z, self.upd = self.reports.z, self.reports.upd

    def update(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """EKF updates (Joseph form), IMM model probabilities and combination; tracks start
        from their first report. A mover's report beyond ``LOST_GATE`` updates nothing and is
        no fiducial; the second among three, or the first after a long coast, restarts its track
        (module docstring).
        Targets are ordered static movers first, then movers: slices, not index arrays."""
        L, R, Ts, Tm = self.L, self.R, self.Ts, self.Tm
        rp = self.reports
        z_m, u_m, z_s, u_s = rp.z_m, rp.u_m, rp.z_s, rp.u_s
        t_k = time.perf_counter()
        if self._gate_estimating is not bias.estimating:  # the lanes' multiple of P in the lost gate's S
            self._gate_estimating = bias.estimating
            self._gate_factor = np.where(bias.estimating[:, None, None, None], 1.0, self.gate_prior)
        Pb = (bias.P * self._gate_factor).reshape(L * R, N_BIAS, N_BIAS)
        road_outside_gate(self.road_pred, self.road_tracks.P, Pb, Tm, z_m, u_m, LOST_GATE, self.lost_m)
        restart = None
        out, out1, out2 = self.lost_m, self.out1_m, self.out2_m
        if self._lost_history or out.any():
            # two of the track's last three reports, or the first after a long coast: restart from this one
            again = out & (out1 | out2 | rp.coast_m)
            out2[u_m] = out1[u_m]
            out1[u_m] = (out & ~again)[u_m]  # a restarted track starts with a clean history
            out2[again] = False
            self._lost_history = bool(out1.any() or out2.any())
            u_m &= ~out
            skip = np.zeros_like(self.valid)
            skip[..., Ts:] = out.reshape(L, R, Tm)
            self.upd = self.upd & ~skip
            self.outliers += int(out.sum() - again.sum())
            if again.any():
                restart = np.zeros_like(self.valid)
                restart[..., Ts:] = again.reshape(L, R, Tm)
                self.restarts += int(again.sum())
        kernels.road_update(self.road_tracks, self.road_pred, z_m, u_m, self.road_f, self.road_arrays,
                            self.road_combined, self.chunks["road_update"])
        kernels.static_update(self.xs_flat, self.Ps_flat, self.static_pred, z_s, u_s,
                              self.chunks["static_update"])
        self.t_target += time.perf_counter() - t_k
        if self.starts or restart is not None:
            new = self.has & ~self.valid
            self._start_tracks(dwell, bias, new if restart is None else new | restart)
            self.valid = self.valid | new

    def _start_tracks(self, dwell: Dwell, bias: BiasPrediction, new):
        """Start tracks from their first report (or, for a mover, from a report beyond
        ``LOST_GATE``): invert it, on the road for movers. new (L, R, T) bool."""
        world, table, frame = self.world, self.table, self.frame
        si, mi = world.static_index, world.mover_index
        li, ri, ti = np.nonzero(new)
        zn = self.z[li, ri, ti]
        st = world.is_static[ti]
        # static tracks start without the bias estimate, movers with it
        en0 = ground_from_measurement(zn, np.where(st[:, None] & (not self.feedback), 0.0, bias.used[li, ri]),
                                      dwell.X_s, dwell.R_s, frame)
        Pen0 = horizontal_covariance_from_measurement(zn, self.R_meas, dwell.X_s, dwell.R_s, frame)
        if st.any():  # lanes of a static group start the same track: the last write wins
            j = np.searchsorted(si, ti[st])
            self.xs_g[self.lane_group[li[st]], ri[st], j] = en0[st]
            self.Ps_g[self.lane_group[li[st]], ri[st], j] = Pen0[st]
        if (~st).any():
            mv = ~st
            j = np.searchsorted(mi, ti[mv])
            s0 = table.project(j, en0[mv], Pen0[mv])  # Mahalanobis-nearest: not the next leg of a bend
            X0, dX0, d2X0, e0, tan0 = table.evaluate(j, s0)
            var_s = np.einsum("ni,nij,nj->n", tan0, Pen0[mv], tan0)
            xi = np.stack([s0, np.zeros_like(s0)], axis=-1)
            Pi0 = np.zeros((j.size, 2, 2))
            Pi0[:, 0, 0] = var_s
            Pi0[:, 1, 1] = self.initial_speed_sigma_mps**2
            lm, rm = li[mv], ri[mv]
            self.xr[lm, rm, j] = xi[:, None]
            self.Pr[lm, rm, j] = Pi0[:, None]
            self.mu[lm, rm, j] = 0.5
            self.xc[lm, rm, j] = xi
            self.Pc[lm, rm, j] = Pi0
            self.row_c[lm, rm, j] = np.concatenate([X0, dX0, d2X0, e0, tan0], axis=-1)

    def fiducials(self, dwell: Dwell) -> FiducialBatch | None:
        """Fiducial targets that were reported and are tracked, in the estimating lanes (their
        tracks' per-dwell copies by ``kernels.oracle_dwell.oracle_fiducials``)."""
        if not self.Ne:
            return None
        parts = self.fiducial_parts
        oracle_fiducials(self._track_state(), FiducialGather(self.est_idx, self.fid_e2, self.z, self.upd), parts)
        return FiducialBatch(
            static_en=parts.static_en, static_P=parts.static_P, surveyed=self.surv_e, survey_X=self.Xsv_e,
            survey_J=self.Jsv_e, survey_P=self.P_survey, road_row=parts.road_row, road_var=parts.road_var,
            z=parts.z, use=parts.use, **self.map_var_e)

    def _track_state(self) -> OracleTrackState:
        return OracleTrackState(self.xs_g, self.Ps_g, self.lane_group, self.row_c, self.xc, self.Pc, self.mu,
                                self.valid)

    def record(self, dwell: Dwell, out: Record) -> None:
        """The dwell's track rows: each lane's static group's static tracks, its road tracks'
        combined states (``recording.write_tracks``, in one compiled call:
        ``kernels.oracle_record.record_oracle_dwell``, bit for bit the same)."""
        k, world = dwell.k, self.world
        record_oracle_dwell(self._track_state(), world.truth_road_state[k], world.truth_en_m[k, :self.Ts],
                            TrackRows.of(out, k))

    def record_reference(self, dwell: Dwell, out: Record) -> None:
        """``record`` by ``recording.write_tracks`` (NumPy): the reference the kernel is tested against."""
        lg = self.lane_group
        write_tracks(out, dwell.k, self.world, self.xs_g[lg], self.Ps_g[lg], self.row_c, self.xc, self.Pc, self.mu,
                     self.valid)

    def seconds(self) -> dict:
        return {"target_steps": self.t_target}

    def result(self):
        return None
