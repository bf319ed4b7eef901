"""api.modes_to_compute names the modes api.run would compute anew: the same as the run's own
``Results.recomputed`` (the reference), before anything is computed."""
from core import api

MODES = ("no_bias", "bias_comp", "surveyed@coupled", "non_surveyed")


def test_modes_to_compute_are_the_ones_run_recomputes():
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    first = api.run(scn, MODES, runs=2, seed=5)
    assert [m.name for m in api.modes_to_compute(scn, MODES, runs=2, seed=5)] == list(MODES)
    cases = [
        (api.with_overrides(scn, **{"bias.azimuth_sigma_mrad": 3.5}), 2, 5),  # no_bias kept
        (api.with_overrides(scn, **{"noise.range_sigma_m": 6.0}), 2, 5),  # every mode anew
        (scn, 2, 5),  # nothing changed: nothing anew
        (scn, 3, 5),  # other runs: every mode anew
    ]
    for changed, runs, seed in cases:
        want = api.run(changed, MODES, runs=runs, seed=seed, reuse=first).recomputed
        got = tuple(m.name for m in api.modes_to_compute(changed, MODES, runs=runs, seed=seed, reuse=first))
        assert got == want, (changed.bias, runs)
    assert api.modes_to_compute(scn, MODES, runs=2, seed=5, reuse=first) == ()
