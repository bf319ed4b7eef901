"""Estimation: the modes and the dwell loop (paper Fig. 3)."""
