"""STANAG 4607 wire layout: field widths, types, scale factors, limits and the reader's error.

Field numbers follow the standard (AEDP-4607 Ed. A / AEDP-7 Ed. 2): P1-P10 the packet header,
S1-S2 a segment header, M1-M7 the mission segment, J1-J28 the job definition, D1-D32.18 the
dwell segment and its target reports, L1-L7 the platform location. Widths and types are those
of the ``stanag4607`` package (MIT, ``dwell.py``, ``job_definition.py``, ``mission.py``,
``platform_location.py``), checked against the Wireshark dissector (``packet-stanag4607.c``)
and the field wording quoted in ``core.io.stanag4607``'s docstring.

Binary angles (Annex C): BA16/BA32 unsigned, ``deg = raw * 360 / 2**bits`` (0 to 360); SA16/SA32
signed two's complement, ``deg = raw * 180 / 2**bits`` (-90 to 90).
"""
from __future__ import annotations

import numpy as np

from core.errors import show_value

PACKET_HEADER_BYTES = 32
SEGMENT_HEADER_BYTES = 5
MISSION_PAYLOAD_BYTES = 39
JOB_DEFINITION_PAYLOAD_BYTES = 68
PLATFORM_LOCATION_PAYLOAD_BYTES = 23
DWELL_MASK_BYTES = 8

MISSION_SEGMENT = 1
DWELL_SEGMENT = 2
JOB_DEFINITION_SEGMENT = 5
PLATFORM_LOCATION_SEGMENT = 13

SEGMENT_NAMES = {
    1: "mission", 2: "dwell", 3: "HRR", 5: "job definition", 6: "free text",
    7: "low reflectivity index", 8: "group", 9: "attached target", 10: "test and status",
    11: "system-specific", 12: "processing history", 13: "platform location",
    101: "job request", 102: "job acknowledge",
}
"""Segment types the standard defines (S1). Types 128-255 are controlled extensions."""
SKIPPED_SEGMENTS = frozenset(SEGMENT_NAMES) - {MISSION_SEGMENT, DWELL_SEGMENT, JOB_DEFINITION_SEGMENT,
                                               PLATFORM_LOCATION_SEGMENT}
"""Defined segment types the reader steps over by their size S2 (no bearing on the estimator)."""
EXTENSION_SEGMENT_MIN = 128
"""S1 of 128 to 255: controlled or national extensions, stepped over by their size."""

ACCEPTED_EDITIONS = frozenset(b"2345")
"""First character of P1 (edition): 2 and 3 (STANAG 4607 Ed. 2 / Ed. 3), 4 (AEDP-4607 Ed. A, as
the synapse-cdm samples write it), 5 (Ed. B). The second character (version) must be a digit."""
WRITTEN_VERSION_ID = b"30"
"""P1 of written packets. Ed. 3 version 0: the dwell, mission and job layouts used here are the
same in Ed. 3 and Ed. A, and "30" (with "21") is what Wireshark's file reader accepts."""

MAX_FILE_BYTES = 64 * 1024 * 1024
"""Largest file read (64 MiB, about 2 million high-resolution reports)."""
MAX_PACKET_BYTES = 4 * 1024 * 1024
"""Largest packet (P2) accepted; a real packet is at most a few 10 kB."""
MAX_TOTAL_REPORTS = 2_000_000
"""Most target reports in one file: the decoded arrays take about 140 bytes per report (280 MB)."""
MAX_TOTAL_DWELLS = 200_000
"""Most dwells in one file (55 h at one dwell per second), a few hundred bytes each while reading."""
MAX_REPORTS_PER_DWELL = 65_535
"""D5 is a 16-bit count; the segment's own bytes are the binding limit (checked before allocating)."""
MIN_SENSOR_ALTITUDE_M = -500.0
"""D9 / L4 below this (m, WGS-84 ellipsoid) put the platform inside the Earth: the range the
``stanag4607`` package's validator states for D9 (-50 000 cm to 2e9 cm)."""
MAX_SENSOR_ALTITUDE_M = 20_000_000.0
"""D9 above this (m) is out of the standard's range (2e9 cm)."""

# D2..D31: (width bytes, numpy big-endian type). D1 is the 8-byte existence mask itself.
DWELL_FIELDS: dict[int, tuple[int, str]] = {
    2: (2, ">u2"), 3: (2, ">u2"), 4: (1, "u1"), 5: (2, ">u2"), 6: (4, ">u4"), 7: (4, ">i4"),
    8: (4, ">u4"), 9: (4, ">i4"), 10: (4, ">i4"), 11: (4, ">u4"), 12: (4, ">u4"), 13: (4, ">u4"),
    14: (2, ">u2"), 15: (2, ">u2"), 16: (4, ">u4"), 17: (1, "i1"), 18: (1, "u1"), 19: (2, ">u2"),
    20: (2, ">u2"), 21: (2, ">u2"), 22: (2, ">i2"), 23: (2, ">i2"), 24: (4, ">i4"), 25: (4, ">u4"),
    26: (2, ">u2"), 27: (2, ">u2"), 28: (2, ">u2"), 29: (2, ">i2"), 30: (2, ">i2"), 31: (1, "u1"),
}
# D32.1..D32.18.
TARGET_FIELDS: dict[int, tuple[int, str]] = {
    1: (2, ">u2"), 2: (4, ">i4"), 3: (4, ">u4"), 4: (2, ">i2"), 5: (2, ">i2"), 6: (2, ">i2"),
    7: (2, ">i2"), 8: (2, ">u2"), 9: (1, "i1"), 10: (1, "u1"), 11: (1, "u1"), 12: (2, ">u2"),
    13: (2, ">u2"), 14: (1, "u1"), 15: (2, ">u2"), 16: (1, "u1"), 17: (4, ">u4"), 18: (1, "i1"),
}
MANDATORY_DWELL_FIELDS = (2, 3, 4, 5, 6, 7, 8, 9, 24, 25, 26, 27)


def dwell_bit(field: int) -> int:
    """Mask bit of D<field> (D2 is the most significant bit of D1, Figure 2-1)."""
    return 1 << (65 - field)


def target_bit(field: int) -> int:
    """Mask bit of D32.<field> (D32.1 follows D31)."""
    return 1 << (34 - field)


def present_dwell_fields(mask: int) -> tuple[int, ...]:
    return tuple(f for f in DWELL_FIELDS if mask & dwell_bit(f))


def present_target_fields(mask: int) -> tuple[int, ...]:
    return tuple(f for f in TARGET_FIELDS if mask & target_bit(f))


def record_dtype(fields: tuple[int, ...], table: dict[int, tuple[int, str]], prefix: str) -> np.dtype:
    """Packed big-endian structured dtype of the given fields in wire order (names ``<prefix><n>``)."""
    return np.dtype([(f"{prefix}{f}", table[f][1]) for f in fields])


# Scale factors from wire integers to SI.
SA32_RAD = np.pi / 2.0**32
BA32_RAD = 2.0 * np.pi / 2.0**32
SA16_RAD = np.pi / 2.0**16
BA16_RAD = 2.0 * np.pi / 2.0**16
DEG_RAD = np.pi / 180.0


class DwellFileError(ValueError):
    """A STANAG 4607 file the reader refuses.

    One line: ``<source>: packet <p>, segment <s> (<type>): <field> = <value>: <what is allowed>``
    (or ``<source>: <field> = <value>: ...`` for the file as a whole). ``source``, ``packet``,
    ``segment`` and ``field`` are kept as attributes (``None`` where they do not apply).
    """

    def __init__(self, source: str, field: str, value, allowed: str, *, packet: int | None = None,
                 segment: int | None = None, segment_type: int | None = None) -> None:
        where = ""
        if packet is not None:
            where = f"packet {packet}"
            if segment is not None:
                name = SEGMENT_NAMES.get(segment_type, f"type {segment_type}") if segment_type is not None else ""
                where += f", segment {segment}" + (f" ({name})" if name else "")
            else:
                where += " header"
            where += ": "
        shown = value if isinstance(value, str) else show_value(value)
        super().__init__(" ".join(f"{source}: {where}{field} = {shown}: {allowed}".split()))
        self.source, self.packet, self.segment, self.field = source, packet, segment, field
