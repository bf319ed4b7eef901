"""One compiled specialisation per kernel, whatever the inputs' layout: the wrappers hand the
kernels C-contiguous, writable arrays (``bundles.kernel_array``), so read-only views (what
``np.broadcast_to`` returns even where nothing is broadcast), strided views and
Fortran-ordered arrays do not compile the kernel again (seconds each time)."""
import numpy as np

from core.evaluation.metrics import gospa_batch, gospa_pairs
from core.kernels import steps
from core.kernels.bundles import kernel_array
from core.tracking.assignment import _assign_batch, assign_batch


def test_kernel_array_passes_a_good_array_through_and_copies_the_others():
    a = np.arange(6.0).reshape(2, 3)
    assert kernel_array(a, (2, 3)) is a
    ro = np.broadcast_to(a, (2, 3))  # read-only, nothing broadcast
    for other in (ro, np.asfortranarray(a), np.arange(12.0).reshape(2, 6)[:, ::2]):
        got = kernel_array(other, (2, 3))
        assert got.flags.c_contiguous and got.flags.writeable and got is not other
        assert np.array_equal(got, other)
    wide = kernel_array(np.arange(3), (4, 3), float)
    assert wide.dtype == np.float64 and wide.flags.writeable and np.array_equal(wide, np.tile(np.arange(3.0), (4, 1)))


def _kinds(n, shape, dtype=float):
    """The same values as a plain array, a read-only view, a Fortran-ordered and a strided one."""
    a = np.random.default_rng(n).random(shape) if dtype is float else np.random.default_rng(n).random(shape) < 0.7
    wide = np.repeat(a, 2, axis=-1)[..., ::2]
    return [a, np.broadcast_to(a, shape), np.asfortranarray(a), wide]


def test_assignment_gospa_and_the_ekf_compile_once_for_every_kind_of_input():
    for kinds in zip(_kinds(1, (3, 4, 5)), _kinds(2, (3, 4), bool), _kinds(3, (3, 5), bool), _kinds(4, (3, 4)),
                     strict=True):
        cost, row_ok, col_ok, u = kinds
        assign_batch(cost, row_ok, col_ok, u)
    assert len(_assign_batch.signatures) == 1, _assign_batch.signatures
    for est, ok in zip(_kinds(5, (3, 4, 2)), _kinds(6, (3, 4), bool), strict=True):
        gospa_batch(est, ok, np.broadcast_to(np.zeros((1, 2, 2)), (3, 2, 2)), np.ones((3, 2), bool))
    assert len(gospa_pairs.signatures) == 1, gospa_pairs.signatures
    rng = np.random.default_rng(7)
    P = np.eye(2) * 4.0
    for x in _kinds(8, (3, 2)):
        steps.ekf_update(x, P, rng.random((3, 2)), np.eye(2), np.eye(2), True)
    assert len(steps._ekf_update_flat.signatures) == 1, steps._ekf_update_flat.signatures
