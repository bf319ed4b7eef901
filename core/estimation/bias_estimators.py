"""Bias estimators the dwell loop can run (``interfaces.BiasEstimator``).

``DecoupledBiasEKF`` is the paper's: one EKF per sensor, lane and run, OU time update at each
of its sensor's dwells and one compound update from the fiducial tracks, whose estimates are
taken as known parameters with their covariance in the innovation covariance (paper Sec. 4,
Eq. 11-12; reference ``core.filters.bias_filter``, compiled ``kernels.steps.bias_step``, on
numba's threads over the (mode, run) problems where there are enough: ``kernels.threaded_steps``).
"""
from __future__ import annotations

import numpy as np

from core.estimation.interfaces import BiasPrediction, Dwell, FiducialBatch, Record
from core.estimation.modes import ModeLanes
from core.estimation.parameters import FilterSettings
from core.filters.bias_filter import bias_predict
from core.kernels import threaded_steps as kernels
from core.kernels.bundles import BiasOutputs, kernel_array
from core.models.bias_dynamics import N_BIAS


class DecoupledBiasEKF:
    """Per-sensor decoupled bias EKF for every lane and run (see the module docstring)."""

    def __init__(self, world, meas, settings: FilterSettings, modes):
        K, R, S = world.dwell_t_s.size, meas.n_runs, world.n_sensors
        L = len(modes)
        self.sigma_b, self.tau_b = settings.bias_sigma, settings.bias_tau_s
        lanes = ModeLanes.of(modes)
        self.est_lane = lanes.estimates
        self.est_idx = lanes.estimating
        self.L, self.R = L, R
        Le = self.est_idx.size
        self.Ne = Le * R
        self.xb = np.zeros((L, R, S, N_BIAS))
        self.Pb = np.broadcast_to(np.diag(self.sigma_b**2), (L, R, S, N_BIAS, N_BIAS)).copy()
        self.tb_last = np.full(S, world.dwell_t_s[0])
        self.ou_cache: dict = {}  # OU transition per step length
        self.gate = settings.fiducial_gate
        self.R2 = settings.meas_cov[:2, :2]
        self.ground = world.frame
        # the true bias of the dwell's sensor for every estimating problem, for the NEES: (K, Ne, 5)
        dwell_bias = meas.bias_true[np.arange(K), :, world.dwell_sensor][:, None]
        self.bias_true_e = kernel_array(dwell_bias, (K, Le, R, N_BIAS)).reshape(K, self.Ne, N_BIAS)
        self.chunks = kernels.step_chunks(self.Ne, "bias_step")  # on numba's threads (once: ~3 us a call)
        self.outputs = BiasOutputs(np.empty(self.Ne), np.empty(self.Ne, np.int64), np.empty(self.Ne))

    def predict(self, dwell: Dwell) -> BiasPrediction:
        s = dwell.sensor
        x, P = bias_predict(self.xb[:, :, s], self.Pb[:, :, s], dwell.t_s - self.tb_last[s], self.sigma_b,
                            self.tau_b, self.ou_cache)
        self.tb_last[s] = dwell.t_s
        return BiasPrediction(x, P, np.where(self.est_lane[:, None, None], x, 0.0), self.est_lane)

    def update(self, dwell: Dwell, prediction: BiasPrediction, fiducials: FiducialBatch | None, out: Record) -> None:
        x, P = prediction.x, prediction.P
        if fiducials is not None and self.Ne:
            Le, R, k = self.est_idx.size, self.R, dwell.k
            xb_e = x[self.est_idx].reshape(self.Ne, N_BIAS).copy()
            Pb_e = P[self.est_idx].reshape(self.Ne, N_BIAS, N_BIAS).copy()
            kernels.bias_step(xb_e, Pb_e, fiducials, self.ground.kernel_arrays, dwell.sensor_state, self.R2,
                              self.bias_true_e[k], self.outputs, self.gate, self.chunks)
            x = x.copy()
            P = P.copy()
            x[self.est_idx] = xb_e.reshape(Le, R, N_BIAS)
            P[self.est_idx] = Pb_e.reshape(Le, R, N_BIAS, N_BIAS)
            out.bias_nees[k, self.est_idx] = self.outputs.nees.reshape(Le, R)
            out.bias_nis[k, self.est_idx] = self.outputs.nis.reshape(Le, R)
            out.n_fiducials[k, self.est_idx] = self.outputs.n_used.reshape(Le, R)
        self.xb[:, :, dwell.sensor], self.Pb[:, :, dwell.sensor] = x, P

    def record(self, k: int, out: Record) -> None:
        Rc = out.bias_P.shape[2]
        out.bias_est[k] = self.xb
        out.bias_sigma[k] = np.diagonal(self.Pb, axis1=-2, axis2=-1)  # variances; square-rooted at the end
        out.bias_P[k] = self.Pb[:, :Rc]
