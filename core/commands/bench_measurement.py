"""The per-target comparison loops' measurement function (``core.commands.bench``,
``core.commands.bench_stonesoup``): one target's (range, azimuth, range-rate) and its Jacobian,
the project's ``measure`` at the ground point of the target's state, without bias."""
from __future__ import annotations

import functools

import numpy as np

from core.models.measurement import measure


def target_measurement(w, table, mover_of, j: int, k: int):
    """(h, dh/dx) of target j at dwell k for the per-target comparison loops: a static mover's
    (e, n) or a mover's (s, s_dot) on its road to (range, azimuth, range-rate), no bias."""
    Xs, Vs, Rs = w.sensor_ecef[k], w.sensor_vel_ecef[k], w.sensor_R_enu_ecef[k]
    zero_b = np.zeros(5)
    if w.is_static[j]:
        def hx(x):
            X, _ = w.frame.ground(x)
            return measure(X, np.zeros(3), Xs, Rs, Vs, zero_b)

        def hjac(x):
            X, _, J = w.frame.ground(x, jacobian=True)
            _, dd, _, _ = measure(X, np.zeros(3), Xs, Rs, Vs, zero_b, jacobian=True)
            return dd @ (Rs @ J)
        return hx, hjac
    road = mover_of[j]

    def hx(x):
        X, dX, _, _, _ = table.evaluate(road, x[0])
        return measure(X, dX * x[1], Xs, Rs, Vs, zero_b)

    def hjac(x):
        X, dX, d2X, _, _ = table.evaluate(road, x[0])
        _, dd, dv, _ = measure(X, dX * x[1], Xs, Rs, Vs, zero_b, jacobian=True)
        RdX, Rd2X = Rs @ dX, Rs @ d2X
        return np.stack([dd @ RdX + dv @ Rd2X * x[1], dv @ RdX], axis=-1)
    return hx, hjac


@functools.cache
def stonesoup_measurement_class():
    """Stone Soup's ``NonLinearGaussianMeasurement`` for the comparison loops: range, azimuth,
    range-rate of a ground state through given h and dh/dx (``target_measurement``'s pair), the
    Jacobian analytic. Built on first use (stonesoup is imported only by the benches)."""
    from stonesoup.base import Property
    from stonesoup.models.measurement.nonlinear import NonLinearGaussianMeasurement
    from stonesoup.types.array import StateVector

    class GMTIMeasurement(NonLinearGaussianMeasurement):
        """Range, azimuth, range-rate of a ground state through given h and dh/dx."""

        hx: object = Property(doc="h(x) -> (3,)")
        hjac: object = Property(doc="dh/dx (3, 2)")

        @property
        def ndim_meas(self) -> int:
            return 3

        def function(self, state, noise=False, **kwargs):
            return StateVector(self.hx(np.asarray(state.state_vector, float).ravel()))

        def jacobian(self, state, **kwargs):
            return np.asarray(self.hjac(np.asarray(state.state_vector, float).ravel()))

    return GMTIMeasurement
