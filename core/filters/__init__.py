"""The plain NumPy filters (Kalman, IMM, the per-sensor bias EKF): the references the compiled
steps of ``core.kernels`` are tested against."""
