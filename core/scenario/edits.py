"""Edits of a scenario on the map: add, move and remove static movers, move a sensor's orbit.

Every edit is a pure function: it returns a new ``Scenario`` validated exactly as a scenario
file is (written with ``scenario_to_toml`` and read back with ``loads_scenario``: the schema's
ranges and cross-field rules and the resource budget, ``core.budget.check_scenario``), so what
an edit returns always downloads as TOML and loads back to the same Scenario. A refusal is a
one-line ``ScenarioError`` naming the field, the value and the allowed range, e.g.
``paper_eds1.toml: static_movers[5].east_km = 12.0: must be in [-9, 9] (inside the terrain
square, terrain.extent_km = 18)``.

Fiducials: ``fiducials.static_movers_used = N`` makes the first N ``[[static_movers]]`` the
fiducials the estimators use. ``add_static_mover(..., fiducial=True)`` inserts the new one after
the used ones and raises N by one; ``fiducial=False`` appends it after all of them (tracked, not
a fiducial); ``remove_static_mover`` lowers N when it removes a used one.
"""
from __future__ import annotations

import dataclasses
import math
import os

from core.errors import ScenarioError
from core.errors import show_value as _show
from core.scenario.io import loads_scenario, scenario_to_toml
from core.scenario.schema import Scenario, StaticMoverSpec

__all__ = ["add_static_mover", "move_static_mover", "remove_static_mover", "move_orbit", "default_name",
           "inside_terrain_km"]


def _src(scn: Scenario) -> str:
    return os.path.basename(scn.source_path) if scn.source_path else "<Scenario>"


def _validated(scn: Scenario, source_path: str) -> Scenario:
    """The scenario through the loader: TOML out and back in (schema, cross-field rules, budget)."""
    base = os.path.dirname(os.path.abspath(source_path)) if source_path else None
    new = loads_scenario(scenario_to_toml(scn), source_path or "<Scenario>", base_dir=base)
    return dataclasses.replace(new, source_path=source_path)


def _names(scn: Scenario) -> set[str]:
    return {x.name for x in (*scn.sensors, *scn.static_movers, *scn.targets)}


def default_name(scn: Scenario, fiducial: bool) -> str:
    """The first of ``reflector-1, reflector-2, ...`` (a fiducial) or ``static-1, ...`` not yet
    used by a sensor, static mover or target of the scenario."""
    stem, used = ("reflector" if fiducial else "static"), _names(scn)
    i = 1
    while f"{stem}-{i}" in used:
        i += 1
    return f"{stem}-{i}"


def inside_terrain_km(scn: Scenario) -> float:
    """Half the side of the terrain square (km): a static mover must lie within +-this east and north."""
    return scn.terrain.extent_m / 2000.0


def _check_point(scn: Scenario, where: str, east_km, north_km) -> tuple[float, float]:
    half = inside_terrain_km(scn)
    out = []
    for key, v in (("east_km", east_km), ("north_km", north_km)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ScenarioError(f"{_src(scn)}: {where}.{key} = {_show(v)}: must be a finite number (km)",
                                source=_src(scn), key=f"{where}.{key}")
        if not -half <= v <= half:
            raise ScenarioError(
                f"{_src(scn)}: {where}.{key} = {v!r}: must be in [{-half:g}, {half:g}] (inside the terrain "
                f"square, terrain.extent_km = {2 * half:g})", source=_src(scn), key=f"{where}.{key}")
        out.append(float(v))
    return out[0], out[1]


def _index(scn: Scenario, name: str) -> int:
    names = [m.name for m in scn.static_movers]
    if name not in names:
        raise ScenarioError(f"{_src(scn)}: static_movers.name = {_show(name)}: no such static mover "
                            f"(the scenario has {', '.join(names) or 'none'})", source=_src(scn),
                            key="static_movers.name")
    return names.index(name)


def _with_static(scn: Scenario, movers: list[StaticMoverSpec], used: int) -> Scenario:
    new = dataclasses.replace(scn, static_movers=tuple(movers),
                              fiducials=dataclasses.replace(scn.fiducials, static_movers_used=used))
    return _validated(new, scn.source_path)


def add_static_mover(scn: Scenario, east_km: float, north_km: float, fiducial: bool,
                     name: str | None = None) -> Scenario:
    """A new scenario with one more static mover at (east_km, north_km) of the region centre.

    fiducial : True: a fiducial the estimators use (surveyed in the surveyed modes), inserted
        after the used ones (``static_movers_used`` + 1); False: appended after all static
        movers, tracked but not a fiducial.
    name : unique among sensors, static movers and targets; default ``default_name``.
    """
    used = min(scn.fiducials.static_movers_used, len(scn.static_movers))
    at = used if fiducial else len(scn.static_movers)
    where = f"static_movers[{at}]"
    e_km, n_km = _check_point(scn, where, east_km, north_km)
    if name is None:
        name = default_name(scn, fiducial)
    elif not isinstance(name, str) or not name.strip():
        raise ScenarioError(f"{_src(scn)}: {where}.name = {_show(name)}: must be a non-empty string",
                            source=_src(scn), key=f"{where}.name")
    elif name in _names(scn):
        raise ScenarioError(f"{_src(scn)}: {where}.name = {_show(name)}: already used (names are unique across "
                            "sensors, static movers and targets)", source=_src(scn), key=f"{where}.name")
    movers = list(scn.static_movers)
    movers.insert(at, StaticMoverSpec(name=name, east_m=1000.0 * e_km, north_m=1000.0 * n_km))
    return _with_static(scn, movers, used + 1 if fiducial else scn.fiducials.static_movers_used)


def move_static_mover(scn: Scenario, name: str, east_km: float, north_km: float) -> Scenario:
    """A new scenario with the static mover ``name`` at (east_km, north_km); its rank (fiducial or not) kept."""
    i = _index(scn, name)
    e_km, n_km = _check_point(scn, f"static_movers[{i}]", east_km, north_km)
    movers = list(scn.static_movers)
    movers[i] = dataclasses.replace(movers[i], east_m=1000.0 * e_km, north_m=1000.0 * n_km)
    return _with_static(scn, movers, scn.fiducials.static_movers_used)


def remove_static_mover(scn: Scenario, name: str) -> Scenario:
    """A new scenario without the static mover ``name``; ``static_movers_used`` drops by one if it was used."""
    i = _index(scn, name)
    movers = list(scn.static_movers)
    del movers[i]
    used = scn.fiducials.static_movers_used
    return _with_static(scn, movers, used - 1 if i < used else used)


def move_orbit(scn: Scenario, sensor_name: str, bearing_deg: float, standoff_km: float) -> Scenario:
    """A new scenario with sensor ``sensor_name``'s racetrack at a new bearing (deg, clockwise from
    north, from the region centre to the middle of its inner leg) and stand-off (km)."""
    names = [s.name for s in scn.sensors]
    if sensor_name not in names:
        raise ScenarioError(f"{_src(scn)}: sensors.name = {_show(sensor_name)}: no such sensor "
                            f"(the scenario has {', '.join(names)})", source=_src(scn), key="sensors.name")
    i = names.index(sensor_name)
    for key, v in (("bearing_deg", bearing_deg), ("standoff_km", standoff_km)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ScenarioError(f"{_src(scn)}: sensors[{i}].{key} = {_show(v)}: must be a finite number",
                                source=_src(scn), key=f"sensors[{i}].{key}")
    try:
        sensor = dataclasses.replace(scn.sensors[i], bearing_rad=math.radians(bearing_deg),
                                     standoff_m=1000.0 * standoff_km)
    except ScenarioError as exc:  # the spec names its field; say which sensor
        raise ScenarioError(f"{_src(scn)}: sensors[{i}]: {exc}", source=_src(scn), key=f"sensors[{i}]") from None
    sensors = list(scn.sensors)
    sensors[i] = sensor
    return _validated(dataclasses.replace(scn, sensors=tuple(sensors)), scn.source_path)
