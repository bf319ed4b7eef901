"""Tests of core/scenario/ (keys, schema, io): the shipped file, laws (round trips), and error messages.

Expected numbers come from the shipped file ``scenarios/paper_eds1.toml`` and the unit
definitions (1 deg = pi/180 rad, 1 mrad = 1e-3 rad, 1 km = 1e3 m, 1 arcsec = pi/648000 rad).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
import tomllib

import numpy as np
import pytest

from core import scenario as sc
from core.scenario import (
    ASSOCIATIONS,
    Scenario,
    ScenarioError,
    key_spec,
    keys,
    load_scenario,
    parse_scenario,
    scenario_to_dict,
    scenario_to_toml,
    with_overrides,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "scenarios" / "paper_eds1.toml"
TEXT = SHIPPED.read_text()


@pytest.fixture(scope="module")
def scn() -> Scenario:
    return load_scenario(SHIPPED)


def raw() -> dict:
    """The shipped file as tomllib gives it (file units), a fresh copy each call."""
    return tomllib.loads(TEXT)


# ---------------------------------------------------------------------------------------
# The shipped scenario
# ---------------------------------------------------------------------------------------


def test_shipped_scenario_loads_in_si_units(scn: Scenario) -> None:
    assert scn.info.name == "paper_eds1"
    assert math.isclose(scn.region.center_lat_rad, math.radians(35.60), rel_tol=1e-15)
    assert math.isclose(scn.region.center_lon_rad, math.radians(-117.60), rel_tol=1e-15)
    assert scn.region.geoid_undulation_m == -32.0

    assert scn.terrain.source == "synthetic" and scn.terrain.path == ""
    assert scn.terrain.extent_m == 18_000.0
    assert math.isclose(scn.terrain.post_spacing_rad, math.radians(3.0 / 3600.0), rel_tol=1e-15)
    assert (scn.terrain.hills, scn.terrain.seed) == (12, 7)
    assert isinstance(scn.terrain.hills, int)

    assert (scn.time.track_start_s, scn.time.start_s, scn.time.end_s) == (100.0, 400.0, 1400.0)
    assert scn.noise.range_sigma_m == 6.0
    assert scn.noise.azimuth_sigma_rad == 2e-3
    assert scn.noise.range_rate_sigma_mps == 2.0
    assert scn.bias.azimuth_sigma_rad == 2e-3
    assert (scn.bias.range_tau_s, scn.bias.azimuth_tau_s, scn.bias.platform_tau_s) == (
        500.0, 300.0, 120.0,
    )
    assert scn.detection.probability == 1.0 and scn.detection.mdv_mps == 2.0
    assert scn.fiducials.survey_sigma_m == 0.5 and scn.fiducials.static_movers_used == 5
    assert scn.tracker.association == "oracle"
    assert scn.tracker.quiet_q_m2ps3 == 1.0e-8 and scn.tracker.manoeuvre_q_m2ps3 == 1.8

    assert len(scn.sensors) == 2
    s1, s2 = scn.sensors
    assert math.isclose(s1.bearing_rad, math.radians(153.0), rel_tol=1e-15)
    assert math.isclose(s2.bearing_rad, math.radians(200.0), rel_tol=1e-15)
    assert s1.standoff_m == 100_000.0 and s1.leg_length_m == 200_000.0
    assert s2.leg_length_m == 100_000.0
    assert math.isclose(s1.turn_radius_m, 3180.0, rel_tol=1e-15)
    assert s1.direction == "clockwise"
    assert (s1.first_dwell_s, s2.first_dwell_s) == (0.0, 1.5)

    assert [m.name for m in scn.static_movers] == [f"static-{i}" for i in range(1, 6)]
    assert scn.static_movers[0].east_m == -3500.0 and scn.static_movers[0].north_m == 2800.0

    assert [t.name for t in scn.targets] == ["target-1", "target-2", "target-3"]
    t1 = scn.targets[0]
    assert math.isclose(t1.heading_rad, math.radians(20.0), rel_tol=1e-15)
    assert t1.turn_radius_m == 60.0
    assert len(t1.legs) == 3
    assert t1.legs[0].length_m == 5000.0 and t1.legs[0].speed_mps == 10.0
    assert math.isclose(t1.legs[0].turn_rad, math.radians(-40.0), rel_tol=1e-15)
    assert math.isclose(scn.targets[2].legs[1].turn_rad, math.radians(-40.0), rel_tol=1e-15)

    assert scn.source_path == str(SHIPPED)
    assert isinstance(scn.sensors, tuple) and isinstance(t1.legs, tuple)


def test_dataclasses_are_frozen(scn: Scenario) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        scn.noise.range_sigma_m = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------
# Laws: round trips
# ---------------------------------------------------------------------------------------


def test_round_trip_through_toml(scn: Scenario, tmp_path: pathlib.Path) -> None:
    text = scenario_to_toml(scn)
    path = tmp_path / "written.toml"
    path.write_text(text)
    back = load_scenario(path)
    assert back == scn
    # Writing again gives the same text: the writer is a fixed point after one pass.
    assert scenario_to_toml(back).splitlines()[1:] == text.splitlines()[1:]
    # The file-unit numbers come back as written in the shipped file (153 deg, not
    # a float-repr artefact), because the writer picks the shortest exact number.
    written = tomllib.loads(text)
    assert written["sensors"][0]["bearing_deg"] == 153.0
    assert written["terrain"]["post_spacing_arcsec"] == 3.0
    assert written["noise"]["azimuth_sigma_mrad"] == 2.0


def test_round_trip_through_dict(scn: Scenario) -> None:
    d = scenario_to_dict(scn)
    assert parse_scenario(d) == scn
    # Every key of the shipped file is there with the same value (file units).
    assert d == raw()


def _float_leaves(d: dict, spec_cls: type, prefix: str = ""):
    """(container, key, KeySpec) of every float leaf in a file-unit dict."""
    for _field, spec in keys._specs(spec_cls):
        if spec.key not in d:
            continue
        if spec.kind == "table":
            yield from _float_leaves(d[spec.key], spec.cls)
        elif spec.kind == "array":
            for item in d[spec.key]:
                yield from _float_leaves(item, spec.cls)
        elif spec.kind == "float":
            yield d, spec.key, spec


@pytest.mark.parametrize("seed", range(20))
def test_random_values_round_trip_exactly(seed: int) -> None:
    """Any in-range value with 12 significant digits comes back bit-identical in the file
    and in SI after dict -> Scenario -> TOML -> Scenario."""
    rng = np.random.default_rng(seed)
    d = raw()
    for container, key, spec in _float_leaves(d, Scenario):
        if key in ("track_start_s", "start_s", "end_s"):
            continue  # cross-field ordering; factor 1 anyway
        lo = -1e3 if spec.lo is None else spec.lo
        hi = 1e3 if spec.hi is None else spec.hi
        x = float(f"{rng.uniform(lo, hi):.12g}")
        x = min(max(x, lo), hi)
        if (spec.lo_open and x <= lo) or (spec.hi_open and x >= hi):
            x = (lo + hi) / 2
        container[key] = x
    first = parse_scenario(d)
    again = tomllib.loads(scenario_to_toml(first))
    assert again == d
    assert parse_scenario(again) == first


@pytest.mark.parametrize(
    "unit, value",
    [("deg", 188.0), ("deg", 35.6), ("deg", -117.6), ("deg", 1e-9), ("mrad", 2.0),
     ("mrad", 0.3), ("km", 3.82), ("km", 0.1), ("arcsec", 3.0), ("arcsec", 1.0)],
)
def test_to_file_units_is_exact_inverse(unit: str, value: float) -> None:
    spec = sc.KeySpec("x", "float", "x", unit, *keys._UNIT_TO_SI[unit])
    si = keys._to_si(value, spec)
    assert keys._to_file(si, spec) == value
    assert keys._to_si(keys._to_file(si, spec), spec) == si


# ---------------------------------------------------------------------------------------
# The metadata: one generic mechanism, names carry units
# ---------------------------------------------------------------------------------------

_SI_SUFFIX = {"rad": "_rad", "m": "_m", "s": "_s", "m/s": "_mps", "m/s^2": "_mps2",
              "m^2/s^3": "_m2ps3", "1/s": "_per_s"}
_FILE_SUFFIX = {**_SI_SUFFIX, "deg": "_deg", "mrad": "_mrad", "km": "_km",
                "arcsec": "_arcsec"}
_SPEC_CLASSES = [sc.ScenarioInfo, sc.Region, sc.TerrainSpec, sc.TimeSpec, sc.NoiseSpec,
                 sc.BiasSpec, sc.DetectionSpec, sc.FiducialSpec, sc.TrackerSpec,
                 sc.SensorSpec, sc.StaticMoverSpec, sc.LegSpec, sc.TargetSpec, Scenario]


@pytest.mark.parametrize("cls", _SPEC_CLASSES, ids=lambda c: c.__name__)
def test_every_field_has_metadata_and_unit_in_its_name(cls: type) -> None:
    assert cls.__dataclass_params__.frozen
    for f in dataclasses.fields(cls):
        if f.name == "source_path":
            continue
        spec = f.metadata["toml"]
        assert spec.doc, f.name
        assert f.name in cls.__doc__  # generated Attributes section
        if spec.kind == "float":
            if spec.si_unit:
                assert f.name.endswith(_SI_SUFFIX[spec.si_unit]), f.name
                assert spec.key.endswith(_FILE_SUFFIX[spec.unit]), spec.key
            else:
                # dimensionless: a probability, a log-likelihood ratio, or a density with its unit in the key
                assert spec.key.endswith(("probability", "_prob", "_per_km2", "_log_ratio")), spec.key
            assert spec.lo is not None and spec.hi is not None, f.name  # every float bounded


def test_key_spec_gives_slider_ranges() -> None:
    spec = key_spec("sensors[0].speed_mps")
    assert (spec.lo, spec.hi, spec.unit) == (20.0, 400.0, "m/s")
    assert key_spec("sensors.speed_mps") is spec
    assert key_spec("targets[0].legs[1].turn_deg").si_unit == "rad"
    assert key_spec("bias.range_tau_s").lo_open
    assert key_spec("tracker.association").choices == ASSOCIATIONS
    with pytest.raises(KeyError):
        key_spec("bias.nope")


# ---------------------------------------------------------------------------------------
# Error messages
# ---------------------------------------------------------------------------------------


def _sub(old: str, new: str, count: int = 1):
    """Text edit: replace the first ``count`` occurrences of ``old``."""

    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, count)

    return edit


def _set(path: tuple, value):
    """Dict edit: set ``d[p0][p1]...`` to ``value``."""

    def edit(d: dict) -> None:
        node = d
        for step in path[:-1]:
            node = node[step]
        node[path[-1]] = value

    return edit


def _del(path: tuple):
    def edit(d: dict) -> None:
        node = d
        for step in path[:-1]:
            node = node[step]
        del node[path[-1]]

    return edit


def _many(*edits):
    def edit(d: dict) -> None:
        for e in edits:
            e(d)

    return edit


_ALL_TOP = "scenario, region, terrain, time, noise, bias, detection, fiducials, tracker, " \
           "sensors, static_movers, targets"

TEXT_CASES = {
    "unknown-top-near": (
        lambda t: t + "\n[noises]\nrange_sigma_m = 1.0\n",
        "noises: unknown key (did you mean 'noise'?)",
    ),
    "unknown-top-far": (
        lambda t: "wibble = 3\n" + t,
        f"wibble: unknown key (allowed: {_ALL_TOP})",
    ),
    "unknown-nested": (
        _sub("range_sigma_m = 6.0", "range_sigma = 6.0"),
        "noise.range_sigma: unknown key (did you mean 'range_sigma_m'?)",
    ),
    "unknown-in-array": (
        _sub("bearing_deg = 200.0", "bearing = 200.0"),
        "sensors[1].bearing: unknown key (did you mean 'bearing_deg'?)",
    ),
    "unknown-si-name": (
        _sub("center_lat_deg", "center_lat_rad"),
        "region.center_lat_rad: unknown key (did you mean 'center_lat_deg'?)",
    ),
    "nan": (
        _sub("range_sigma_m = 6.0", "range_sigma_m = nan"),
        "noise.range_sigma_m = nan: must be finite",
    ),
    "inf": (
        _sub("altitude_m = 9000.0", "altitude_m = inf"),
        "sensors[0].altitude_m = inf: must be finite",
    ),
    "minus-inf-leg": (
        _sub("turn_deg = -40.0", "turn_deg = -inf"),
        "targets[0].legs[0].turn_deg = -inf: must be finite",
    ),
    "wrong-type-string": (
        _sub("{ length_km = 6.0, speed_mps = 10.0,", '{ length_km = 6.0, speed_mps = "fast",'),
        "targets[2].legs[0].speed_mps = 'fast': must be a number",
    ),
    "bool-not-number": (
        _sub("relief_m = 100.0", "relief_m = true"),
        "terrain.relief_m = true: must be a number",
    ),
    "float-for-int": (
        _sub("hills = 12", "hills = 12.5"),
        "terrain.hills = 12.5: must be an integer",
    ),
    "number-for-string": (
        _sub('direction = "clockwise"', "direction = 1"),
        "sensors[0].direction = 1: must be a string",
    ),
    "negative-tau": (
        _sub("range_tau_s = 500.0", "range_tau_s = -3.0"),
        "bias.range_tau_s = -3.0: must be > 0 and <= 1000000 (s)",
    ),
    "zero-noise-sigma": (
        _sub("azimuth_sigma_mrad = 2.0", "azimuth_sigma_mrad = 0.0"),
        "noise.azimuth_sigma_mrad = 0.0: must be >= 0.3 and <= 100 (mrad)",
    ),
    "bias-sigma-negative": (
        _sub("platform_sigma_m = 2.5", "platform_sigma_m = -0.1"),
        "bias.platform_sigma_m = -0.1: must be >= 0 and <= 1000 (m)",
    ),
    "latitude": (
        _sub("center_lat_deg = 35.60", "center_lat_deg = 91"),
        "region.center_lat_deg = 91: must be >= -90 and <= 90 (deg)",
    ),
    "undulation": (
        _sub("geoid_undulation_m = -32.0", "geoid_undulation_m = -130.0"),
        "region.geoid_undulation_m = -130.0: must be >= -120 and <= 120 (m)",
    ),
    "probability": (
        _sub("probability = 1.0", "probability = 1.5"),
        "detection.probability = 1.5: must be > 0 and <= 1",
    ),
    "transition-probability": (
        _sub("quiet_to_manoeuvre_prob = 1.6e-9", "quiet_to_manoeuvre_prob = 1.0"),
        "tracker.quiet_to_manoeuvre_prob = 1.0: must be > 0 and < 1",
    ),
    "q-zero": (
        _sub("quiet_q_m2ps3 = 1.0e-8", "quiet_q_m2ps3 = 0.0"),
        "tracker.quiet_q_m2ps3 = 0.0: must be > 0 and <= 1000 (m^2/s^3)",
    ),
    "sensor-speed": (
        _sub("speed_mps = 100.0", "speed_mps = 10.0"),
        "sensors[0].speed_mps = 10.0: must be >= 20 and <= 400 (m/s)",
    ),
    "standoff": (
        _sub("standoff_km = 100.0", "standoff_km = 0.5"),
        "sensors[0].standoff_km = 0.5: must be >= 1 and <= 1000 (km)",
    ),
    "revisit": (
        _sub("revisit_s = 3.0", "revisit_s = 0.0"),
        "sensors[0].revisit_s = 0.0: must be > 0 and <= 600 (s)",
    ),
    "target-speed": (
        _sub("speed_mps = 14.0", "speed_mps = 61.0"),
        "targets[1].legs[0].speed_mps = 61.0: must be >= 0 and <= 60 (m/s)",
    ),
    "target-turn-radius": (
        _sub("turn_radius_m = 80.0", "turn_radius_m = 0.5"),
        "targets[1].turn_radius_m = 0.5: must be >= 1 and <= 10000 (m)",
    ),
    "hills": (
        _sub("hills = 12", "hills = 201"),
        "terrain.hills = 201: must be >= 0 and <= 200",
    ),
    "missing-key": (
        _sub("end_s = 1400.0\n", ""),
        "missing key time.end_s (s)",
    ),
    "missing-key-in-array": (
        _sub('heading_deg = 200.0\n', ""),
        "missing key targets[1].heading_deg (deg)",
    ),
    "missing-choice": (
        _sub('source = "synthetic"\n', ""),
        "missing key terrain.source (one of 'synthetic', 'file')",
    ),
    "bad-choice-terrain": (
        _sub('source = "synthetic"', 'source = "dted"'),
        "terrain.source = 'dted': must be one of 'synthetic', 'file'",
    ),
    "bad-choice-direction": (
        _sub('direction = "clockwise"\nmid_leg_time_s = 400.0',
             'direction = "widdershins"\nmid_leg_time_s = 400.0'),
        "sensors[1].direction = 'widdershins': must be one of 'clockwise', 'counterclockwise'",
    ),
    "bad-association": (
        _sub('association = "oracle"', 'association = "jpda"'),
        "tracker.association = 'jpda': must be one of 'oracle', 'gnn', 'mht'",
    ),
    "file-terrain-without-path": (
        _sub('source = "synthetic"', 'source = "file"'),
        "terrain.path = '': must not be empty when terrain.source = 'file'",
    ),
    "duplicate-name-across": (
        _sub('name = "target-2"', 'name = "static-1"'),
        "targets[1].name = 'static-1': duplicate name (also static_movers[0].name)",
    ),
    "duplicate-name-sensors": (
        _sub('name = "sensor-2"', 'name = "sensor-1"'),
        "sensors[1].name = 'sensor-1': duplicate name (also sensors[0].name)",
    ),
    "empty-name": (
        _sub('name = "static-3"', 'name = ""'),
        "static_movers[2].name = '': must not be empty",
    ),
    "static-movers-used-too-big": (
        _sub("static_movers_used = 5", "static_movers_used = 6"),
        "fiducials.static_movers_used = 6: must be >= 0 and <= 5 (the number of static movers)",
    ),
    "static-movers-used-negative": (
        _sub("static_movers_used = 5", "static_movers_used = -1"),
        "fiducials.static_movers_used = -1: must be >= 0",
    ),
    "start-equals-end": (
        _sub("start_s = 400.0", "start_s = 1400.0"),
        "time.start_s = 1400.0: must be < time.end_s = 1400.0 (s)",
    ),
    "start-after-end": (
        _sub("start_s = 400.0", "start_s = 1500.0"),
        "time.start_s = 1500.0: must be < time.end_s = 1400.0 (s)",
    ),
    "track-start-after-start": (
        _sub("track_start_s = 100.0", "track_start_s = 450.0"),
        "time.track_start_s = 450.0: must be <= time.start_s = 400.0 (s)",
    ),
    "run-too-long": (
        _sub("end_s = 1400.0", "end_s = 40000.0"),
        "time.end_s = 40000.0: must be <= time.track_start_s + 36000 = 36100.0 (s)",
    ),
}


@pytest.mark.parametrize("edit, expected", TEXT_CASES.values(), ids=TEXT_CASES.keys())
def test_broken_file_gives_one_line_message(edit, expected, tmp_path: pathlib.Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(edit(TEXT))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message == f"{path}: {expected}"
    assert "\n" not in message
    assert isinstance(info.value, ValueError)


DICT_CASES = {
    "table-not-table": (_set(("noise",), 3), "noise = 3: must be a table"),
    "missing-table": (_del(("noise",)), "missing key noise (table)"),
    "missing-sensors": (_del(("sensors",)), "missing key sensors (array of tables)"),
    "no-sensors": (_set(("sensors",), []), "sensors = []: must have at least 1 entry"),
    "sensors-not-array": (
        _set(("sensors",), {"name": "s"}),
        "sensors = {'name': 's'}: must be an array of tables",
    ),
    "sensor-not-table": (_set(("sensors", 0), 3), "sensors[0] = 3: must be a table"),
    "no-legs": (
        _set(("targets", 1, "legs"), []),
        "targets[1].legs = []: must have at least 1 entry",
    ),
    "unknown-in-leg": (
        _set(("targets", 2, "legs", 0, "speed"), 3.0),
        "targets[2].legs[0].speed: unknown key (did you mean 'speed_mps'?)",
    ),
    "missing-in-leg": (
        _del(("targets", 0, "legs", 2, "length_km")),
        "missing key targets[0].legs[2].length_km (km)",
    ),
    "nan-in-dict": (
        _set(("bias", "azimuth_tau_s"), float("nan")),
        "bias.azimuth_tau_s = nan: must be finite",
    ),
    "nothing-on-the-ground": (
        _many(_set(("static_movers",), []), _set(("targets",), []),
              _set(("fiducials", "static_movers_used"), 0)),
        "static_movers, targets: both empty (need at least one static mover or target)",
    ),
    "missing-required-name": (_del(("scenario", "name")), "missing key scenario.name"),
}


@pytest.mark.parametrize("edit, expected", DICT_CASES.values(), ids=DICT_CASES.keys())
def test_broken_dict_gives_one_line_message(edit, expected) -> None:
    d = raw()
    edit(d)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, "scenarios/x.toml")
    assert str(info.value) == f"scenarios/x.toml: {expected}"


def test_too_many_static_movers_are_refused_before_their_entries_are_read() -> None:
    """The count (core.budget.MAX_TARGETS, 20000 with the targets) is checked on the array before
    any entry: the first entry here has no east_km, and the message is still the count's. (The
    fuzz case of 100 000 movers took 10-30 s of per-entry checks before this.)"""
    from core.budget import MAX_TARGETS

    d = raw()
    n_targets = len(d["targets"])
    d["static_movers"] = [{"name": "broken"}] + [{"name": "m", "east_km": 0.0, "north_km": 0.0}] * MAX_TARGETS
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, "x.toml")
    assert str(info.value) == (f"x.toml: static_movers = '{MAX_TARGETS + 1} entries': at most {MAX_TARGETS} static "
                               f"movers and targets together ({MAX_TARGETS + 1} + {n_targets} given)")
    d["static_movers"] = d["static_movers"][:MAX_TARGETS - n_targets]  # at the limit: the entry's own error
    with pytest.raises(ScenarioError, match=r"missing key static_movers\[0\]\.east_km"):
        parse_scenario(d, "x.toml")


def test_broken_toml_syntax(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(TEXT.replace("[noise]", "[noise", 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: not valid TOML: ")
    assert "line" in message and "\n" not in message


def test_missing_file_names_the_path(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match="nope.toml: no such scenario file"):
        load_scenario(path)


def test_optional_keys_take_defaults() -> None:
    d = raw()
    del d["scenario"]["description"], d["terrain"]["path"], d["sensors"][0]["first_dwell_s"]
    del d["fiducials"]["survey_sigma_m"], d["detection"]["probability"]
    del d["tracker"]["association"]
    s = parse_scenario(d)
    assert s.info.description == "" and s.terrain.path == ""
    assert s.sensors[0].first_dwell_s == 0.0 and s.fiducials.survey_sigma_m == 0.5
    assert s.detection.probability == 1.0 and s.tracker.association == "oracle"


def test_ints_accepted_for_floats_and_zero_biases_allowed() -> None:
    d = raw()
    d["noise"]["range_sigma_m"] = 6
    d["bias"]["range_sigma_m"] = 0
    d["bias"]["azimuth_sigma_mrad"] = 0.0
    s = parse_scenario(d)
    assert s.noise.range_sigma_m == 6.0 and isinstance(s.noise.range_sigma_m, float)
    assert s.bias.range_sigma_m == 0.0 and s.bias.azimuth_sigma_rad == 0.0


def test_targets_or_static_movers_may_be_absent() -> None:
    d = raw()
    del d["targets"]
    assert parse_scenario(d).targets == ()
    d = raw()
    d["static_movers"] = []
    d["fiducials"]["static_movers_used"] = 0
    assert parse_scenario(d).static_movers == ()


def test_terrain_path_resolved_against_the_file_folder(tmp_path: pathlib.Path) -> None:
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "x.toml"
    path.write_text(
        TEXT.replace('source = "synthetic"\npath = ""', 'source = "file"\npath = "dem/n35.tif"')
    )
    s = load_scenario(path)
    assert s.terrain.path == str(tmp_path / "sub" / "dem" / "n35.tif")
    # Written back absolute, so it reads back the same from anywhere.
    other = tmp_path / "elsewhere.toml"
    other.write_text(scenario_to_toml(s))
    assert load_scenario(other) == s


def test_validated_on_construction(scn: Scenario) -> None:
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(scn.bias, range_tau_s=-3.0)
    assert str(info.value) == "BiasSpec.range_tau_s = -3.0: must be > 0 and <= 1000000 (s)"
    with pytest.raises(ScenarioError, match=r"SensorSpec.bearing_rad = 10.0 rad \(572.9"):
        dataclasses.replace(scn.sensors[0], bearing_rad=10.0)
    with pytest.raises(ScenarioError, match="must be finite"):
        dataclasses.replace(scn.noise, range_sigma_m=math.nan)
    late = dataclasses.replace(scn.time, start_s=2000.0, end_s=1500.0)  # single table: fine
    with pytest.raises(ScenarioError, match="time.start_s = 2000.0: must be < time.end_s"):
        dataclasses.replace(scn, time=late)
    # A valid replace works and keeps SI values.
    assert dataclasses.replace(scn.noise, range_sigma_m=3).range_sigma_m == 3.0


# ---------------------------------------------------------------------------------------
# with_overrides
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key, value, path",
    [
        ("bias.range_sigma_m", 3.0, ("bias", "range_sigma_m")),
        ("noise.azimuth_sigma_mrad", 1.0, ("noise", "azimuth_sigma_mrad")),
        ("sensors[1].bearing_deg", 170.0, ("sensors", 1, "bearing_deg")),
        ("targets[0].legs[2].speed_mps", 5.0, ("targets", 0, "legs", 2, "speed_mps")),
        ("terrain.hills", 3, ("terrain", "hills")),
        ("detection.mdv_mps", 0, ("detection", "mdv_mps")),
    ],
)
def test_with_overrides_changes_only_the_named_key(scn: Scenario, key, value, path) -> None:
    new = with_overrides(scn, **{key: value})
    expected = copy.deepcopy(scenario_to_dict(scn))
    _set(path, value)(expected)
    assert scenario_to_dict(new) == expected
    assert new.source_path == scn.source_path
    assert scenario_to_dict(scn) == raw()  # the original is untouched


def test_with_overrides_converts_units(scn: Scenario) -> None:
    new = with_overrides(scn, **{"sensors[1].bearing_deg": 170.0, "bias.azimuth_sigma_mrad": 0.5})
    assert math.isclose(new.sensors[1].bearing_rad, math.radians(170.0), rel_tol=1e-15)
    assert new.bias.azimuth_sigma_rad == 0.5e-3
    assert new.sensors[0] == scn.sensors[0]
    assert with_overrides(scn) == scn


OVERRIDE_CASES = {
    "out-of-range": (
        {"bias.range_tau_s": -3.0},
        "bias.range_tau_s = -3.0: must be > 0 and <= 1000000 (s)",
    ),
    "nan": ({"noise.range_sigma_m": math.nan}, "noise.range_sigma_m = nan: must be finite"),
    "coast-rate-nan": ({"tracker.coast_ramp_rate_per_s": math.nan},
                       "tracker.coast_ramp_rate_per_s = nan: must be finite"),
    "coast-ramp-negative": ({"tracker.coast_ramp_s": -1.0},
                            "tracker.coast_ramp_s = -1.0: must be >= 0 and <= 1000 (s)"),
    "wrong-type": (
        {"targets[2].legs[0].speed_mps": "fast"},
        "targets[2].legs[0].speed_mps = 'fast': must be a number",
    ),
    "bool": ({"noise.range_sigma_m": True}, "noise.range_sigma_m = true: must be a number"),
    "bad-choice": (
        {"tracker.association": "jpda"},
        "tracker.association = 'jpda': must be one of 'oracle', 'gnn', 'mht'",
    ),
    "unknown-key": (
        {"bias.range_sigma": 1.0},
        "bias.range_sigma: unknown key (did you mean 'range_sigma_m'?)",
    ),
    "unknown-table": ({"biass.range_sigma_m": 1.0}, "biass: unknown key (did you mean 'bias'?)"),
    "index-out-of-range": (
        {"sensors[2].speed_mps": 100.0},
        "sensors[2]: no such entry (sensors has 2)",
    ),
    "array-without-index": (
        {"sensors.speed_mps": 100.0},
        "sensors.speed_mps: unknown key (an array: give an index like [0])",
    ),
    "not-a-key-path": (
        {"bias..range_sigma_m": 1.0},
        "'bias..range_sigma_m': not a key path (like 'bias.range_sigma_m' or "
        "'sensors[0].speed_mps')",
    ),
    "cross-field": (
        {"fiducials.static_movers_used": 9},
        "fiducials.static_movers_used = 9: must be >= 0 and <= 5 (the number of static movers)",
    ),
    "cross-field-time": (
        {"time.start_s": 1400.0},
        "time.start_s = 1400.0: must be < time.end_s = 1400.0 (s)",
    ),
}


@pytest.mark.parametrize("overrides, expected", OVERRIDE_CASES.values(), ids=OVERRIDE_CASES.keys())
def test_with_overrides_rejects_bad_values(scn: Scenario, overrides, expected) -> None:
    with pytest.raises(ScenarioError) as info:
        with_overrides(scn, **overrides)
    assert str(info.value) == f"{scn.source_path} + overrides: {expected}"


# ---------------------------------------------------------------------------------------
# The road-map error keys of [[targets]] (optional; core/simulation.map_error_offsets)
# ---------------------------------------------------------------------------------------

MAP_ERROR_CASES = {
    "sigma-negative": ({"targets[0].map_error_sigma_m": -1.0},
                       "targets[0].map_error_sigma_m = -1.0: must be >= 0 and <= 100 (m)"),
    "sigma-too-big": ({"targets[1].map_error_sigma_m": 100.5},
                      "targets[1].map_error_sigma_m = 100.5: must be >= 0 and <= 100 (m)"),
    "sigma-nan": ({"targets[2].map_error_sigma_m": math.nan}, "targets[2].map_error_sigma_m = nan: must be finite"),
    "sigma-string": ({"targets[0].map_error_sigma_m": "5 m"},
                     "targets[0].map_error_sigma_m = '5 m': must be a number"),
    "correlation-too-short": ({"targets[1].map_error_correlation_m": 50.0},
                              "targets[1].map_error_correlation_m = 50.0: must be >= 100 and <= 1000000 (m)"),
    "correlation-too-long": ({"targets[1].map_error_correlation_m": 2e6},
                             "targets[1].map_error_correlation_m = 2000000.0: must be >= 100 and <= 1000000 (m)"),
    "seed-negative": ({"targets[2].map_error_seed": -1}, "targets[2].map_error_seed = -1: must be >= 0"),
    "seed-float": ({"targets[2].map_error_seed": 1.5}, "targets[2].map_error_seed = 1.5: must be an integer"),
}


@pytest.mark.parametrize("overrides, expected", MAP_ERROR_CASES.values(), ids=MAP_ERROR_CASES.keys())
def test_map_error_keys_refuse_bad_values_in_one_line(scn: Scenario, overrides, expected) -> None:
    with pytest.raises(ScenarioError) as info:
        with_overrides(scn, **overrides)
    message = str(info.value)
    assert message == f"{scn.source_path} + overrides: {expected}"
    assert "\n" not in message


def test_map_error_keys_in_a_file_give_one_line_message(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(TEXT.replace("map_error_sigma_m = 0.0", "map_error_sigma_m = -2.0", 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: targets[0].map_error_sigma_m = -2.0: must be >= 0 and <= 100 (m)"


def test_map_error_keys_are_optional_documented_and_round_trip(scn: Scenario) -> None:
    d = raw()
    for tg in d["targets"]:
        del tg["map_error_sigma_m"], tg["map_error_correlation_m"], tg["map_error_seed"]
    assert parse_scenario(d) == scn  # the shipped file states the defaults
    t = scn.targets[0]
    assert (t.map_error_sigma_m, t.map_error_correlation_m, t.map_error_seed) == (0.0, 500.0, 0)
    spec = key_spec("targets[0].map_error_sigma_m")
    assert (spec.lo, spec.hi, spec.unit, spec.lo_open) == (0.0, 100.0, "m", False)
    assert key_spec("targets.map_error_correlation_m").interval_text() == "[100, 1000000] m"
    assert key_spec("targets[2].map_error_seed").kind == "int"
    for name in ("map_error_sigma_m", "map_error_correlation_m", "map_error_seed"):
        assert name in sc.TargetSpec.__doc__
    new = with_overrides(scn, **{"targets[1].map_error_sigma_m": 3, "targets[1].map_error_correlation_m": 800.0,
                                 "targets[1].map_error_seed": 7})
    assert (new.targets[1].map_error_sigma_m, new.targets[1].map_error_correlation_m,
            new.targets[1].map_error_seed) == (3.0, 800.0, 7)
    assert new.targets[0] == scn.targets[0]
    assert parse_scenario(tomllib.loads(scenario_to_toml(new))) == new


def test_an_unknown_key_message_stays_one_short_line_however_many_keys_the_table_has():
    """The [tracker] table's 25 keys listed in full made a 533-character message (the fuzz test's
    limit is 500, tests/fuzz_scenarios.py MAX_MESSAGE): the list is cut at ALLOWED_KEYS_CHARS with
    the count of the rest; a short list is shown whole."""
    from core import api
    from core.scenario.io import ALLOWED_KEYS_CHARS, _allowed_keys

    assert _allowed_keys(["a", "b"]) == "a, b"
    many = [f"key_number_{i:02d}" for i in range(40)]
    text = _allowed_keys(many)
    assert len(text) <= ALLOWED_KEYS_CHARS + 60 and text.startswith("key_number_00, key_number_01")
    shown = text.split(", and ")[0].split(", ")
    assert f"and {40 - len(shown)} more" in text
    with pytest.raises(api.ScenarioError) as err:
        api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"tracker.k0": 1})
    msg = str(err.value)
    assert "\n" not in msg and len(msg) <= 500 and "tracker.k0" in msg and "more" in msg
