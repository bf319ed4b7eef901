"""Evaluation of a run: the metrics (HTLE, RMS, NEES bands, GOSPA / OSPA, track metrics), the
``Results`` type (results.py), its tables (tables.py), its figure (plots.py) and the files
``gmti-bias run`` writes (files.py). Nothing here runs an estimation or imports ``core.api``."""
