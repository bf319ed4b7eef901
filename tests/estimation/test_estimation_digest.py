"""Bit for bit: the estimation's arrays against the digest stored from the code before the
architecture issue's refactor (tests/estimation_digest.py says how it was made)."""
import json

import pytest

import estimation_digest as ed


@pytest.fixture(scope="module")
def stored():
    data = json.loads(ed.DIGEST_FILE.read_text())
    here = ed.environment()
    if data.get("environment") != here:  # the last bit of a float is the builds' (estimation_digest.py)
        pytest.skip(f"the digest was made with {data.get('environment')}, this is {here}: regenerate it from "
                    f"commit {data['made_from_commit']} (python tests/estimation_digest.py) to compare")
    return data


@pytest.mark.parametrize("scenario", ed.SCENARIOS)
@pytest.mark.parametrize("association", ed.ASSOCIATIONS)
def test_estimation_arrays_are_bit_identical_to_the_stored_digest(stored, scenario, association):
    assert stored["runs"] == ed.RUNS and stored["seed"] == ed.SEED
    want = stored["cases"][f"{scenario}:{association}"]
    got = ed.digest_case(scenario, association)
    changed = [k for k in want if got.get(k) != want[k]]
    if "tracker" in changed and isinstance(want["tracker"], dict):
        changed += [f"tracker.{k}" for k in want["tracker"] if got["tracker"].get(k) != want["tracker"][k]]
    assert not changed, f"{scenario} {association}: changed {changed}"
    assert set(got) == set(want)
