"""The target filter's covariance against its own errors: the movers' run-averaged NEES
(consistency.nees_figures) for no_bias and the coupled modes, paper file, 50 runs.

Criteria (issue 24, item 2), on seeds the design (filters.target_filter.road_motion_design) was
not chosen on (it was chosen looking at seeds 4242, 777, 2027 and, for model motion, 7001):

* targets[].motion = "model", the filter's own motion model, over 50 independent worlds of one
  run each (api.model_motion_consistency: the runs of one world share its motion draw): the
  (s, s_dot) and s NEES in their 95 % band at >= 85 % of the window's dwells, the median within
  0.75-1.33 of the dof.
* the scripted paths (the paper's): the median within 0.75-1.33 of the dof and above the 99.9 %
  bound at <= 10 % of the dwells (the speed changes, where the filter responds late).

"In band" is per target: each target's NEES averaged over the runs (or worlds) against the band of
its run count, the shares counted over (dwell, target) pairs (core.evaluation.consistency: the
targets of one run share the bias error, so pooling them into one mean against the band of
independent samples called an honest coupled estimator overconfident).

The coupled modes' scripted static movers reach the 85 % since the coupled estimator re-processes
a ramp from its onset once the road IMM recognises it (``CoupledEstimator._reprocess``; seed 1:
non_surveyed@coupled 73 -> 98 %, tracks@coupled 52 -> 95 %; they were strict xfails before).
tracks@coupled's scripted movers pass since the IMM's entry rate was raised (INFLOW_SHARE 0.01 ->
0.3; seed 1: above the 99.9 % bound at 17 % of the pairs before, 6 % then, 3 % with the
re-processing).

Cost: one module-scoped computation each of the scripted runs and of the model-motion worlds,
shared by every test here, of only the modes checked (the model-motion worlds: the three that
test_model_motion_* check; 50 worlds of one run dominate the time).
"""
import pytest

from core import api
from core.evaluation.consistency import nees_figures

pytestmark = pytest.mark.slow

RUNS = 50
MODEL_SEED = 9101
SCRIPTED_SEEDS = (1, 31337)
MOVER_STATES = ("movers (s, s_dot)", "movers (s)")
MODES = ("no_bias", "surveyed@coupled", "non_surveyed@coupled", "tracks@coupled")


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def model_figures(paper):
    return api.model_motion_consistency(paper, MODES[:3], worlds=RUNS, seed=MODEL_SEED)


@pytest.fixture(scope="module")
def scripted_figures(paper):
    return [nees_figures(api.run(paper, list(MODES), runs=RUNS, seed=s)) for s in SCRIPTED_SEEDS]


def test_model_motion_medians(model_figures):
    for mode, row in model_figures.items():
        for state in MOVER_STATES:
            assert 0.75 <= row[state]["median_over_dof"] <= 1.33, (mode, state, row[state])


@pytest.mark.parametrize("mode", MODES[:3])
def test_model_motion_nees_in_band(model_figures, mode):
    for state in MOVER_STATES:
        assert model_figures[mode][state]["in_band"] >= 0.85, (state, model_figures[mode][state])


@pytest.mark.parametrize("mode", MODES[1:3])
def test_model_motion_static_movers_in_band(model_figures, mode):
    assert model_figures[mode]["static_movers (e, n)"]["in_band"] >= 0.85


def _scripted_ok(figures, mode):
    for fig in figures:
        for state in MOVER_STATES:
            f = fig[mode][state]
            assert 0.75 <= f["median_over_dof"] <= 1.33, (state, f)
            assert f["above_999"] <= 0.10, (state, f)


@pytest.mark.parametrize("mode", MODES)
def test_scripted_nees_median_and_overconfident_share(scripted_figures, mode):
    _scripted_ok(scripted_figures, mode)


@pytest.mark.parametrize("mode", MODES[1:])
def test_scripted_coupled_static_movers_in_band(scripted_figures, mode):
    for fig in scripted_figures:
        assert fig[mode]["static_movers (e, n)"]["in_band"] >= 0.85, fig[mode]["static_movers (e, n)"]
