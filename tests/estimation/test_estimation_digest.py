"""The estimation's arrays against the stored digest (tests/estimation_digest.py says how it was
made and what each check holds): bit for bit on the processor that wrote it, within the measured
tolerance on any other; and two deliberate changes that the tolerance must still catch."""
import numpy as np
import pytest

import estimation_digest as ed


@pytest.fixture(scope="module")
def stored():
    data, reduced = ed.load()
    here = ed.environment()
    if data.get("environment") != here:  # other packages round differently (estimation_digest.py)
        pytest.skip(f"the digest was made with {data.get('environment')}, this is {here}: regenerate it from "
                    f"commit {data['made_from_commit']} (python tests/estimation_digest.py) to compare")
    return data, reduced


def test_the_stored_cases_are_those_the_module_names(stored):
    data, reduced = stored
    assert data["runs"] == ed.RUNS and data["seed"] == ed.SEED and data["sample_stride"] == ed.SAMPLE_STRIDE
    want = {f"{s}:{a}" for s in ed.SCENARIOS for a in ed.ASSOCIATIONS} | {f"world:{s}" for s in ed.SCENARIOS}
    assert set(data["cases"]) == want and set(reduced) == want


@pytest.mark.parametrize("scenario", ed.SCENARIOS)
@pytest.mark.parametrize("association", ed.ASSOCIATIONS)
def test_estimation_arrays_equal_the_stored_digest(stored, scenario, association):
    """Bit for bit where the processor is the one that wrote the digest; within ed.TOLERANCE of
    each float array's scale (integers, booleans and text exactly) everywhere."""
    data, reduced = stored
    key = f"{scenario}:{association}"
    got = ed.case_results(scenario, association)
    if data["processor"] == ed.processor():
        changed = ed.changed_bits(got, data["cases"][key])
        assert not changed, f"{key}: changed bits in {changed}"
    bad = ed.compare(got, data["cases"][key], reduced[key])
    assert not bad, f"{key}: " + "; ".join(bad)


@pytest.fixture(scope="module")
def oracle_case(stored):
    data, reduced = stored
    key = f"{ed.SCENARIOS[0]}:oracle"
    return ed.case_results(*key.split(":")), data["cases"][key], reduced[key]


def test_the_tolerance_catches_a_tiny_change_of_an_estimator_constant(stored, oracle_case, monkeypatch):
    """The decoupled bias filter's azimuth time constant (300 s; the simulated truth keeps its
    own) moved by 1e-6 relative, 0.3 ms: the tolerance check fails. Moved by one ulp (5.7e-14 s),
    the results move by less than two builds differ by: only the bit check sees that change."""
    from core.estimation import parameters

    got0, want_sha, want_reduced = oracle_case
    assert not ed.compare(got0, want_sha, want_reduced)
    real = parameters.bias_prior

    def prior(bias, factor):
        sigma, tau = real(bias)
        tau = np.array(tau, dtype=float)
        tau[4] *= factor
        return sigma, tau

    for factor, caught_by_tolerance in ((1.0 + 1e-6, True), (np.nextafter(1.0, 2.0), False)):
        monkeypatch.setattr(parameters, "bias_prior", lambda b, f=factor: prior(b, f))
        got = ed.case_results(ed.SCENARIOS[0], "oracle")
        assert bool(ed.compare(got, want_sha, want_reduced)) == caught_by_tolerance, factor
        assert ed.changed_bits(got, want_sha), factor  # the bit check sees both


def test_the_tolerance_catches_a_one_line_change_of_a_gate(stored, oracle_case, monkeypatch):
    """The fiducial gate (no gate at the paper files' probability 1) replaced by the 99.9 %
    chi-square gate, as a one-line change of ``parameters.fiducial_gate`` would: the bias
    updates drop some fiducials and the check fails, naming the bias arrays."""
    from core.estimation import parameters

    got0, want_sha, want_reduced = oracle_case
    monkeypatch.setattr(parameters, "fiducial_gate", lambda probability: float(-2.0 * np.log1p(-0.999)))
    bad = ed.compare(ed.case_results(ed.SCENARIOS[0], "oracle"), want_sha, want_reduced)
    assert any(b.startswith("bias_est") for b in bad), bad
