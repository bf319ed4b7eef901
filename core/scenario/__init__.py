"""Scenario files: TOML in file units, frozen dataclasses in SI units.

A scenario file (see ``scenarios/paper_eds1.toml``) has the tables ``[scenario]``,
``[region]``, ``[terrain]``, ``[time]``, ``[noise]``, ``[bias]``, ``[detection]``,
``[fiducials]``, ``[tracker]`` and the arrays of tables ``[[sensors]]``,
``[[static_movers]]`` and ``[[targets]]`` (each target with an array of inline-table
``legs``). Units are in the key names; angles in the file are in degrees (or mrad where
named), distances often in km.

Each table maps to one frozen dataclass whose fields hold *internal* units (m, rad, s) and
are named with their unit: file key ``bearing_deg`` becomes field ``bearing_rad``. The map
is declared once per field, in ``dataclasses.field(metadata={"toml": KeySpec(...)})``:
the TOML key, the file unit and its factor to SI, the allowed range in file units, the kind
of value, allowed choices, and a one-line doc. Everything in this package -- parsing, validation,
writing back, overrides, error messages, the class docstrings -- is driven by that
metadata; there is no per-field code.

Public face::

    load_scenario(path) -> Scenario
    parse_scenario(data, source="<dict>") -> Scenario
    scenario_to_dict(scn) -> dict           # file units, what parse_scenario accepts
    scenario_to_toml(scn) -> str            # file units; load(to_toml(s)) == s
    with_overrides(scn, **{"bias.range_sigma_m": 3.0, "sensors[1].speed_mps": 150.0})
    key_spec("sensors[0].speed_mps") -> KeySpec   # range / unit / doc, e.g. for a slider
    ScenarioError                           # one-line ValueError naming source, key, value

Every dataclass also validates itself on construction (``__post_init__``), so a
``dataclasses.replace`` with an out-of-range SI value fails too.

The package splits into ``keys`` (KeySpec, the field helpers, unit conversion), ``schema`` (the
dataclasses and their cross-field rules) and ``io`` (reading, writing, overrides, key_spec);
each imports only the ones before it. Every public name is re-exported here.
"""

from core.errors import ScenarioError
from core.scenario.io import (
    MAX_KEY_CHARS,
    MAX_NESTING_DEPTH,
    MAX_SCENARIO_BYTES,
    key_spec,
    load_scenario,
    loads_scenario,
    parse_scenario,
    read_bounded,
    read_toml,
    scenario_to_dict,
    scenario_to_toml,
    with_overrides,
)
from core.scenario.keys import MAX_STRING_CHARS, KeySpec
from core.scenario.schema import (
    ASSOCIATIONS,
    DIRECTIONS,
    MAX_RUN_S,
    STATIC_FIDUCIAL_TRACKS,
    TARGET_MOTIONS,
    TERRAIN_SOURCES,
    BiasSpec,
    DetectionSpec,
    FiducialSpec,
    LegSpec,
    NoiseSpec,
    Region,
    Scenario,
    ScenarioInfo,
    SensorSpec,
    StaticMoverSpec,
    TargetSpec,
    TerrainSpec,
    TimeSpec,
    TrackerSpec,
)

__all__ = [
    "ASSOCIATIONS",
    "DIRECTIONS",
    "MAX_KEY_CHARS",
    "MAX_NESTING_DEPTH",
    "MAX_RUN_S",
    "MAX_SCENARIO_BYTES",
    "MAX_STRING_CHARS",
    "STATIC_FIDUCIAL_TRACKS",
    "TARGET_MOTIONS",
    "TERRAIN_SOURCES",
    "BiasSpec",
    "DetectionSpec",
    "FiducialSpec",
    "KeySpec",
    "LegSpec",
    "NoiseSpec",
    "Region",
    "Scenario",
    "ScenarioError",
    "ScenarioInfo",
    "SensorSpec",
    "StaticMoverSpec",
    "TargetSpec",
    "TerrainSpec",
    "TimeSpec",
    "TrackerSpec",
    "key_spec",
    "load_scenario",
    "loads_scenario",
    "parse_scenario",
    "read_bounded",
    "read_toml",
    "scenario_to_dict",
    "scenario_to_toml",
    "with_overrides",
]
