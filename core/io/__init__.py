"""Readers and writers of recorded GMTI data: STANAG 4607 (``core.io.stanag4607``), and the
(range, azimuth, range rate) measurements recomputed from its reports (``core.io.measurements``).

Imported on their own (they bring in the simulation and the results): ``core.io.mission`` (a
recorded mission as the estimator's world and measurements, and the survey file),
``core.io.export`` (a simulated run as 4607 platforms and its survey file) and
``core.io.recorded_results`` (``Results`` without truth); the facade's ``load_dwells``,
``run_recorded`` and ``export_4607`` call them."""
from core.io.stanag4607 import DwellFileError, ReadLimits, decode_4607, read_4607
from core.io.stanag4607_types import DwellFile, Dwells, JobDefinition, Mission, Platform, PlatformLocations, Reports
from core.io.stanag4607_writer import encode_4607, write_4607

__all__ = ["DwellFile", "DwellFileError", "Dwells", "JobDefinition", "Mission", "Platform", "PlatformLocations",
           "ReadLimits", "Reports", "decode_4607", "encode_4607", "read_4607", "write_4607"]
