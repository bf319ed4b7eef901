"""Planning: where more surveyed reflectors help most (``reflector_map``, ``choose_reflectors``)."""
from core.planning.choose import MAX_REFLECTORS, ReflectorChoice, choose_reflectors, monte_carlo_rms
from core.planning.reflector_map import (
    CELLS_RANGE,
    MONTE_CARLO_MODE,
    PLAN_MODES,
    PLAN_NODES,
    ReflectorMap,
    plan_kind,
    planning_base,
    reflector_map,
    with_reflectors,
)

__all__ = ["CELLS_RANGE", "MAX_REFLECTORS", "MONTE_CARLO_MODE", "PLAN_MODES", "PLAN_NODES", "ReflectorChoice",
           "ReflectorMap", "choose_reflectors", "monte_carlo_rms", "plan_kind", "planning_base", "reflector_map",
           "with_reflectors"]
