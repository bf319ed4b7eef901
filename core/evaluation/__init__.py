"""Evaluation: HTLE, RMS, NEES bands, GOSPA / OSPA and the track metrics."""
