"""Write the variant scenarios the example sweeps (scenarios/sweeps/) vary the scenario file over.

    python scenarios/make_sweep_variants.py

- ``sweeps/variants/dense_NNN.toml``: the dense road grid of scenarios/make_dense.py (seed 7)
  with NNN movers, for NNN in DENSE_MOVERS. The generator draws the movers one after another
  from one seeded stream, so the first 3 movers of every file are the same, the first 10 too,
  and so on: each file adds movers to the smaller ones.
- ``sweeps/variants/paper_static10.toml``: scenarios/paper_eds1.toml with 10 static movers, its
  own 5 and EXTRA_STATIC more at places drawn from ``default_rng(STATIC_SEED)`` uniformly in
  the paper's +-STATIC_HALF_KM square, at least STATIC_MIN_GAP_KM from every other static mover;
  everything else as the paper scenario.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from make_dense import dense_scenario  # noqa: E402

from core import api  # noqa: E402
from core.scenario import parse_scenario, scenario_to_dict  # noqa: E402

OUT = HERE / "sweeps" / "variants"
DENSE_MOVERS = (3, 10, 30, 100, 300)
EXTRA_STATIC = 5
STATIC_SEED = 11
STATIC_HALF_KM = 4.5
"""The paper's static movers lie within +-3.8 km east and +-3.6 km north of the centre."""
STATIC_MIN_GAP_KM = 1.5


def static10_scenario():
    base = api.load_scenario(api.DEFAULT_SCENARIO)
    data = scenario_to_dict(base)
    rng = np.random.default_rng(STATIC_SEED)
    placed = [np.array([s["east_km"], s["north_km"]]) for s in data["static_movers"]]
    while len(placed) < len(base.static_movers) + EXTRA_STATIC:  # rejection sampling, a few draws
        p = rng.uniform(-STATIC_HALF_KM, STATIC_HALF_KM, 2)
        if min(np.hypot(*(p - q)) for q in placed) >= STATIC_MIN_GAP_KM:
            placed.append(p)
            data["static_movers"].append({"name": f"static-{len(placed)}", "east_km": round(float(p[0]), 3),
                                          "north_km": round(float(p[1]), 3)})
    data["scenario"] = {"name": "paper_eds1_static10",
                        "description": f"paper_eds1 with {len(placed)} static movers: its 5 and {EXTRA_STATIC} more "
                                       f"drawn uniformly in +-{STATIC_HALF_KM:g} km, >= {STATIC_MIN_GAP_KM:g} km apart "
                                       f"(scenarios/make_sweep_variants.py, seed {STATIC_SEED})."}
    data["fiducials"]["static_movers_used"] = len(placed)
    return parse_scenario(data, "paper_static10", base_dir=HERE)


def write(scn, path: Path, command: str) -> None:
    api.prepare(scn)  # every path must stay on the terrain
    header = f"# Written by scenarios/make_sweep_variants.py ({command}); edit that script, not this file.\n"
    path.write_text(header + api.scenario_to_toml(scn))
    print(f"wrote {path}: {len(scn.targets)} movers, {len(scn.static_movers)} static movers")


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for n in DENSE_MOVERS:
        write(dense_scenario(n, seed=7), OUT / f"dense_{n:03d}.toml", f"make_dense.dense_scenario({n}, seed=7)")
    write(static10_scenario(), OUT / "paper_static10.toml", "static10_scenario()")
    return 0


if __name__ == "__main__":
    sys.exit(main())
