"""The dense scenario (scenarios/dense_grid.toml, written by scenarios/make_dense.py)."""
import importlib.util

import numpy as np
import pytest

from core import api

HERE = api.SCENARIO_DIR


@pytest.fixture(scope="module")
def make_dense():
    spec = importlib.util.spec_from_file_location("make_dense", HERE / "make_dense.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_file_is_what_the_script_writes(make_dense):
    scn = api.load_scenario(HERE / "dense_grid.toml")
    assert scn == make_dense.dense_scenario(100, 7)
    assert len(scn.targets) == 100 and len(scn.static_movers) == 5


def test_paths_lie_on_the_grid_and_never_revisit_a_crossing(make_dense):
    scn = api.load_scenario(HERE / "dense_grid.toml")
    world = api.prepare(scn)  # also: every path stays on the terrain
    rot = np.radians(make_dense.ROTATION_DEG)
    sp, half = make_dense.SPACING_KM * 1000, make_dense.HALF_GRID_KM * 1000
    r = make_dense.TURN_RADIUS_M
    t = np.linspace(scn.time.track_start_s, scn.time.end_s, 2000)
    for path in world.paths:  # 100 paths, a test
        en = path.sample(t)[0]
        # back to grid coordinates (undo the clockwise rotation)
        g = np.stack([en[:, 0] * np.cos(rot) - en[:, 1] * np.sin(rot),
                      en[:, 0] * np.sin(rot) + en[:, 1] * np.cos(rot)], axis=1)
        off = np.abs(g - sp * np.round(g / sp))  # distance to the nearest grid line, per axis
        # on a straight one coordinate is on a line; in a bend the arc is within r (1 - cos 45) of one
        assert np.all(off.min(axis=1) < 0.3 * r + 1.0)
        assert np.all(np.abs(g) < half + r)
        # a crossing is passed at most once: the times spent within 50 m of each crossing form one visit
        near = np.all(off < 50.0, axis=1)
        keys = [tuple(k) for k in np.round(g[near] / sp).astype(int)]
        runs = [k for i, k in enumerate(keys) if i == 0 or k != keys[i - 1]]
        assert len(runs) == len(set(runs))
