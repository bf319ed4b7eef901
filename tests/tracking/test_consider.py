"""The consider (Schmidt-Kalman) filter, core/tracking/consider.py: its update against the
textbook form (the augmented state [x, b] with the bias rows of the gain set to zero, Simon,
*Optimal State Estimation*, Sec. 7.4; Joseph form), and the mode on the paper scenario."""
import numpy as np
import pytest

from core import api
from core.tracking.consider import ConsiderFilter


def _textbook(x, P, C, Pbb, y, H, Hb, R):
    n = x.size
    Pa = np.block([[P, C], [C.T, Pbb]])
    Ha = np.hstack([H, Hb])
    S = Ha @ Pa @ Ha.T + R
    K = Pa @ Ha.T @ np.linalg.inv(S)
    K[n:] = 0.0  # the consider states are not updated
    A = np.eye(Pa.shape[0]) - K @ Ha
    Pa_new = A @ Pa @ A.T + K @ R @ K.T
    return x + K[:n] @ y, Pa_new[:n, :n], Pa_new[:n, n:], Pa_new[n:, n:]


def test_update_equals_the_textbook_schmidt_kalman_filter():
    rng = np.random.default_rng(7)
    f = ConsiderFilter.__new__(ConsiderFilter)  # only the update's inputs: R and the bias prior
    f.R_meas = np.diag([36.0, 4e-6, 1.0])
    nb = 10
    f.Pbb = np.diag(rng.uniform(1.0, 30.0, nb))
    for _ in range(5):
        A = rng.normal(size=(2, 2 + nb))
        full = np.block([[A @ A.T + np.eye(2), rng.normal(size=(2, nb)) * 0.3], [np.zeros((nb, 2 + nb))]])
        P = full[:2, :2]
        C = full[:2, 2:]
        Pa = np.block([[P, C], [C.T, f.Pbb]])
        if np.linalg.eigvalsh(Pa).min() <= 0:  # keep the joint covariance positive definite
            C = C * 0.1
        x = rng.normal(size=2)
        H = rng.normal(size=(3, 2))
        Hb = np.zeros((3, nb))
        Hb[:, :5] = rng.normal(size=(3, 5))
        y = rng.normal(size=3)
        want = _textbook(x, P, C, f.Pbb, y, H, Hb, f.R_meas)
        xk, Pk, Ck = x.copy(), P.copy(), C.copy()
        f._update(xk, Pk, Ck, y, H, Hb, np.array(True))
        np.testing.assert_allclose(xk, want[0], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Pk, want[1], rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(Ck, want[2], rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(want[3], f.Pbb, rtol=1e-12)  # the bias covariance is not touched


@pytest.fixture(scope="module")
def paper():
    return api.run(api.load_scenario(api.DEFAULT_SCENARIO), ("bias_comp", "consider", "surveyed"), runs=10, seed=1)


def test_consider_is_no_worse_than_bias_comp_and_honest(paper):
    """The issue's goal: consider <= 1.05 x bias_comp (RMS HTLE, all movers); and its position
    NEES near its 1 dof where bias_comp's is about 3 (measured 0.8 against 3.1 at 20 runs)."""
    assert paper.mean_rms_htle("consider") <= 1.05 * paper.mean_rms_htle("bias_comp")
    m = (paper.times_s >= paper.window()[0]) & (paper.times_s <= paper.window()[1])
    nees = {mode: np.nanmean(paper.est.track_nees_position[m][:, li][:, :, paper.world.mover_index])
            for li, mode in enumerate(paper.mode_names)}
    assert 0.5 < nees["consider"] < 1.5 and nees["bias_comp"] > 2.0


def test_consider_leaves_the_other_lanes_as_they_were(paper):
    alone = api.run(paper.scenario, ("bias_comp", "surveyed"), runs=10, seed=1)
    for li_a, mode in enumerate(alone.mode_names):
        li = paper.mode_names.index(mode)
        assert np.array_equal(alone.est.track_en[:, li_a], paper.est.track_en[:, li], equal_nan=True)
        assert np.array_equal(alone.est.bias_est[:, li_a], paper.est.bias_est[:, li])

