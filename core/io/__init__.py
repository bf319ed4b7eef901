"""Readers and writers of recorded GMTI data: STANAG 4607 (``core.io.stanag4607``), and the
(range, azimuth, range rate) measurements recomputed from its reports (``core.io.measurements``)."""
from core.io.stanag4607 import DwellFileError, ReadLimits, decode_4607, read_4607
from core.io.stanag4607_types import DwellFile, Dwells, JobDefinition, Mission, Platform, PlatformLocations, Reports
from core.io.stanag4607_writer import encode_4607, write_4607

__all__ = ["DwellFile", "DwellFileError", "Dwells", "JobDefinition", "Mission", "Platform", "PlatformLocations",
           "ReadLimits", "Reports", "decode_4607", "encode_4607", "read_4607", "write_4607"]
