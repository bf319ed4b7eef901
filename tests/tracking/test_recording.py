"""The one track recorder, core/tracking/recording.py: a road track's (e, n), velocity, (e, n)
covariance and NEES against the NumPy expressions the strategies wrote before it (the oracle's
and the consider filter's ``record``, ``results.nees2``), bit for bit, over several layouts; and
the laws of the mapping (a covariance along the tangent only, the NEES of a state at its truth)."""
import numpy as np
import pytest
from numba import njit

from core.estimation.results import nees2
from core.kernels.bundles import ROW_EN, ROW_TANGENT, ROW_WIDTH
from core.tracking.recording import road_state_en, road_state_nees, road_states_record


def _tracks(rng, lead, M):
    """Random road tracks (lead..., M): rows with a unit tangent, states, SPD covariances and the
    movers' truth."""
    rows = rng.normal(size=(*lead, M, ROW_WIDTH)) * 1e3
    angle = rng.uniform(-np.pi, np.pi, size=(*lead, M))
    rows[..., ROW_TANGENT], rows[..., ROW_TANGENT + 1] = np.cos(angle), np.sin(angle)
    x = rng.normal(size=(*lead, M, 2)) * np.array([500.0, 10.0])
    A = rng.normal(size=(*lead, M, 2, 2))
    P = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(2)
    truth = x[(0,) * len(lead)] + rng.normal(size=(M, 2))
    return rows, x, P, truth


def _numpy_record(rows, x, P, truth):
    """The strategies' former NumPy record (oracle.record, consider.record at commit 1d09215)."""
    tan = rows[..., ROW_TANGENT:ROW_TANGENT + 2]
    e = x - truth
    P_en = P[..., 0, 0, None, None] * tan[..., :, None] * tan[..., None, :]
    return rows[..., ROW_EN:ROW_EN + 2], tan * x[..., 1, None], P_en, nees2(e, P), e[..., 0] ** 2 / P[..., 0, 0]


@pytest.mark.parametrize("lead", [(), (3,), (2, 4), (2, 1, 3)])
@pytest.mark.parametrize("M", [1, 3])
def test_the_record_equals_the_former_numpy_expressions_bit_for_bit(lead, M):
    rows, x, P, truth = _tracks(np.random.default_rng(len(lead) * 10 + M), lead, M)
    got = road_states_record(rows, x, P, truth)
    for name, a, b in zip(got._fields, got, _numpy_record(rows, x, P, truth), strict=True):
        assert a.shape == b.shape, name
        assert not np.isnan(a).any(), name
        assert a.tobytes() == b.tobytes(), name


def test_the_covariance_lies_along_the_tangent_and_the_nees_of_the_truth_is_zero():
    rows, x, P, _ = _tracks(np.random.default_rng(3), (4,), 3)
    got = road_states_record(rows, x, P, x[0])
    tan = rows[..., ROW_TANGENT:ROW_TANGENT + 2]
    normal = np.stack([-tan[..., 1], tan[..., 0]], axis=-1)
    np.testing.assert_allclose(np.einsum("...i,...ij,...j->...", normal, got.P_en, normal), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("...i,...ij,...j->...", tan, got.P_en, tan), P[..., 0, 0], rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(got.ven, axis=-1), np.abs(x[..., 1]), rtol=1e-12)
    assert np.all(got.nees[0] == 0.0) and np.all(got.nees_position[0] == 0.0)
    assert np.all(got.nees[1:] > 0.0)


def test_a_covariance_that_is_not_positive_definite_gives_a_nan_nees():
    rows, x, P, truth = _tracks(np.random.default_rng(4), (2,), 2)
    P[0, 1] = np.array([[1.0, 2.0], [2.0, 1.0]])  # det -3
    got = road_states_record(rows, x, P, truth)
    assert np.isnan(got.nees[0, 1]) and np.isfinite(np.delete(got.nees.ravel(), 1)).all()
    assert np.isfinite(got.nees_position).all()  # s alone: P_ss > 0 still


def test_no_movers_give_empty_records():
    got = road_states_record(np.zeros((2, 0, ROW_WIDTH)), np.zeros((2, 0, 2)), np.zeros((2, 0, 2, 2)),
                             np.zeros((0, 2)))
    assert [a.shape for a in got] == [(2, 0, 2), (2, 0, 2), (2, 0, 2, 2), (2, 0), (2, 0)]


@njit(cache=False)
def _kernel_record(rows, x, P, truth, Rc, o_en, o_ven, o_P, o_nees, o_pos):  # pragma: no cover - compiled
    """A compiled caller laid out as ``truth._write_tracks``' record (lane, run, target): one
    track at a time into views of 4-D and 5-D outputs, the covariance only for runs < Rc."""
    scratch = np.empty((2, 2))
    for ln in range(x.shape[0]):
        for r in range(x.shape[1]):
            for t in range(x.shape[2]):
                road_state_en(rows[ln, r, t], x[ln, r, t], P[ln, r, t], o_en[ln, r, t], o_ven[ln, r, t],
                              o_P[ln, r, t] if r < Rc else scratch)
                o_nees[ln, r, t], o_pos[ln, r, t] = road_state_nees(x[ln, r, t], P[ln, r, t], truth[t])


def test_a_compiled_kernel_records_one_track_at_a_time_alike():
    """The one-track functions called from a kernel, as ``truth._write_tracks`` would call them,
    write what ``road_states_record`` returns, bit for bit."""
    L, R, Rc, M = 2, 3, 2, 3
    rows, x, P, truth = _tracks(np.random.default_rng(5), (L, R), M)
    want = road_states_record(rows, x, P, truth)
    o_en, o_ven, o_P = np.full((L, R, M, 2), np.nan), np.full((L, R, M, 2), np.nan), np.full((L, Rc, M, 2, 2), np.nan)
    o_nees, o_pos = np.full((L, R, M), np.nan), np.full((L, R, M), np.nan)
    _kernel_record(rows, x, P, truth, Rc, o_en, o_ven, o_P, o_nees, o_pos)
    for a, b in ((o_en, want.en), (o_ven, want.ven), (o_P, want.P_en[:, :Rc]), (o_nees, want.nees),
                 (o_pos, want.nees_position)):
        assert not np.isnan(a).any() and a.tobytes() == np.ascontiguousarray(b).tobytes()
