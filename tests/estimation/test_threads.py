"""The estimation on two Python threads (core.estimation.threads) against the same estimation on
one: every array bit for bit, the reference being the serial run of the same call."""
import dataclasses

import numpy as np
import pytest

from core import api
from core.estimation import threads as th
from core.estimation.results import EstimationResult
from core.simulation import Measurements, simulate

RUNS = 4


@pytest.fixture(scope="module")
def paper():
    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    world = api.prepare(scn)
    meas = simulate(world, scn, RUNS, np.random.default_rng(7))
    return scn, world, meas


def _same(a: EstimationResult, b: EstimationResult) -> list[str]:
    assert a.modes == b.modes
    return [f for f in th.RUN_FIELDS if not np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)
            or getattr(a, f).shape != getattr(b, f).shape]


@pytest.mark.parametrize("names, covariance_runs", [
    (("bias_comp", "non_surveyed@coupled", "tracks"), 1),  # two kinds side by side
    (("no_bias", "non_surveyed", "tracks"), 3),  # one kind, its runs in two slices; Rc across the cut
])
def test_two_threads_give_the_serial_result_bit_for_bit(paper, names, covariance_runs):
    scn, world, meas = paper
    modes = api.parse_modes(names)
    api.estimate(world, meas, scn, api.parse_modes(["non_surveyed@coupled"]))  # numba picks its layer
    if not th.side_by_side_safe():
        pytest.skip("numba's threading layer here is the workqueue: the estimation stays on one thread")
    one = api.estimate(world, meas, scn, modes, covariance_runs=covariance_runs)
    seen = []
    two = api.estimate(world, meas, scn, modes, covariance_runs=covariance_runs, threads=2,
                       progress=lambda done, total: seen.append((done, total)))
    assert not _same(one, two), _same(one, two)
    assert seen and seen[-1][0] == seen[-1][1]  # the jobs' progress summed: all done at the end


def test_a_job_that_fails_stops_the_others_and_its_error_is_raised(paper):
    scn, world, meas = paper
    api.estimate(world, meas, scn, api.parse_modes(["non_surveyed@coupled"]))
    if not th.side_by_side_safe():
        pytest.skip("numba's threading layer here is the workqueue")

    class Stop(Exception):
        pass

    calls = []

    def progress(done, total):
        calls.append(done)
        raise Stop

    with pytest.raises(Stop):
        api.estimate(world, meas, scn, api.parse_modes(["bias_comp", "non_surveyed@coupled"]), threads=2,
                     progress=progress)
    assert len(calls) == 1  # the first summed report stops everything


def test_the_run_slices_cover_the_runs_in_order():
    for n in (1, 2, 5, 20, 101):
        for parts in (1, 2, 3, 8):
            s = th.run_slices(n, parts)
            assert s[0][0] == 0 and s[-1][1] == n and len(s) == min(parts, n)
            assert all(a < b for a, b in s) and all(s[i][1] == s[i + 1][0] for i in range(len(s) - 1))
            sizes = [b - a for a, b in s]
            assert max(sizes) - min(sizes) <= 1


def test_the_tables_name_every_field(paper):
    """A new field of the measurements or the result must get its run axis here."""
    _, _, meas = paper
    for f in dataclasses.fields(Measurements):
        assert getattr(meas, f.name).shape[th.RUN_AXIS.get(f.name, 1)] == RUNS, f.name
    arrays = {f.name for f in dataclasses.fields(EstimationResult)} - {"modes", "seconds", "tracker"}
    assert set(th.RUN_FIELDS) == arrays
    assert set(th.COVARIANCE_FIELDS) <= arrays
    part = th.measurements_of_runs(meas, 1, 3)
    assert part.n_runs == 2 and np.array_equal(part.survey_en_m, meas.survey_en_m[1:3])
    assert np.array_equal(part.z_biased, meas.z_biased[:, 1:3])


def test_a_bad_thread_count_is_refused(paper):
    scn, world, meas = paper
    with pytest.raises(ValueError, match=r"threads = 0: must be an integer >= 1"):
        api.estimate(world, meas, scn, api.parse_modes(["no_bias"]), threads=0)
