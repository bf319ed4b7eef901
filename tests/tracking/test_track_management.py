"""Track management rules on scripted hit/miss sequences, gates and speed histories; the
expected states are worked out by hand from the rules in core.tracking.track_management's docstring."""
import numpy as np
import pytest

from core.tracking.track_management import (
    CONFIRMED,
    FREE,
    TENTATIVE,
    ambiguous_tracks,
    recognised_static,
    update_status,
)


def run_script(hits, observable=None, m=3, n=4, max_misses=3):
    """Start a track with a hit, then apply the scripted dwells; returns the status after each."""
    status, history, chances, misses = np.array(TENTATIVE), np.uint64(1), np.array(1), np.array(0)
    observable = [True] * len(hits) if observable is None else observable
    out = []
    for h, o in zip(hits, observable, strict=True):
        status, history, chances, misses = update_status(status, history, chances, misses, np.array(h),
                                                         np.array(o), m, n, max_misses)
        out.append(int(status))
    return out


def test_three_of_four_confirms():
    # start hit + hit, miss, hit: 3 hits in 4 chances -> confirmed at the 4th chance
    assert run_script([1, 0, 1]) == [TENTATIVE, TENTATIVE, CONFIRMED]
    # start hit + hit + hit: confirmed at the 3rd
    assert run_script([1, 1]) == [TENTATIVE, CONFIRMED]


def test_a_tentative_track_that_cannot_reach_m_is_dropped():
    # start hit, miss (1 hit, 2 chances: 1 + 2 left = 3 still possible), miss (3 chances:
    # 1 + 1 left = 2 < 3) -> dropped
    assert run_script([0, 0]) == [TENTATIVE, FREE]


def test_confirmed_track_is_deleted_after_consecutive_misses_only():
    # confirmed after [1, 1]; then miss, miss, hit (reset), miss, miss, miss -> deleted at the 3rd
    assert run_script([1, 1, 0, 0, 1, 0, 0, 0]) == [TENTATIVE, CONFIRMED, CONFIRMED, CONFIRMED, CONFIRMED,
                                                    CONFIRMED, CONFIRMED, FREE]


def test_dwells_that_could_not_see_the_track_do_not_count():
    # a sensor in its turn: two unobservable misses change nothing, then two hits confirm
    assert run_script([0, 0, 1, 1], observable=[False, False, True, True]) == [TENTATIVE, TENTATIVE, TENTATIVE,
                                                                              CONFIRMED]


def test_many_slots_at_once_and_free_slots_stay_free():
    status = np.array([[TENTATIVE, CONFIRMED, FREE]] * 2)
    history = np.array([[0b11, 0b1111, 0]] * 2, np.uint64)
    chances = np.array([[2, 9, 0]] * 2)
    misses = np.array([[0, 2, 0]] * 2)
    hit = np.array([[True, False, True], [False, True, True]])
    s, h, c, mi = update_status(status, history, chances, misses, hit, np.ones_like(hit))
    # row 0: tentative 0b111 -> confirmed; confirmed 3rd miss -> free; free stays free
    # row 1: tentative 0b110 (2 hits, 1 chance left: 3 possible) stays; confirmed hit keeps
    assert s.tolist() == [[CONFIRMED, FREE, FREE], [TENTATIVE, CONFIRMED, FREE]]
    assert mi[1, 1] == 0 and c[0, 2] == 0


def test_bad_rule_parameters_are_named():
    with pytest.raises(ValueError, match="m = 5, n = 4"):
        update_status(np.array(1), np.uint64(1), np.array(1), np.array(0), np.array(True), np.array(True), 5, 4)
    with pytest.raises(ValueError, match="max_misses = 0"):
        update_status(np.array(1), np.uint64(1), np.array(1), np.array(0), np.array(True), np.array(True),
                      max_misses=0)


def test_ambiguity_rule():
    # 3 tracks, 3 reports. Track 0's gate holds reports 0 and 1 (crowded); report 1 is also in
    # track 1's gate (shared); track 2 has report 2 alone in its gate; track 1 took report 1.
    in_gate = np.array([[1, 1, 0], [0, 1, 0], [0, 0, 1]], bool)
    assign = np.array([0, 1, 2])
    assert ambiguous_tracks(in_gate, assign).tolist() == [True, True, False]
    # a track without a report is never ambiguous
    assert ambiguous_tracks(in_gate, np.array([-1, 1, 2])).tolist() == [False, True, False]
    # batched over leading axes
    out = ambiguous_tracks(np.stack([in_gate, np.eye(3, dtype=bool)]), np.stack([assign, assign]))
    assert out.tolist() == [[True, True, False], [False, False, False]]


def test_static_recognition():
    """The window mean against its standard error sqrt(sum sigma^2) / W, worked by hand:
    W = 10, sigma = 2 m/s each -> standard error 0.632 m/s, 3 of them 1.90 m/s, capped at 1 m/s."""
    W = 12
    sig = np.full((W, 4), 2.0)
    speed = np.zeros((W, 4))
    speed[:, 0] = np.array([1.0, -1.0] * 6)  # noisy but zero on average: static
    speed[:, 1] = 2.5  # a mover just over the MDV: every single entry is within 3 sigma of zero
    speed[-10:, 2] = 0.9  # mean 0.9 m/s: within 3 standard errors and under 1 m/s
    speed[-10:, 3] = 1.1  # mean 1.1 m/s: within 3 standard errors but over 1 m/s
    upd = np.ones((W, 4), bool)
    assert np.all(np.abs(speed[:, 1]) <= 3 * sig[:, 1])
    assert recognised_static(speed, sig, upd, window=10).tolist() == [True, False, True, False]
    # the same with a larger cap: the 1.1 m/s track passes, the 2.5 m/s one does not (> 1.90)
    assert recognised_static(speed, sig, upd, window=10, max_speed_mps=5.0).tolist() == [True, False, True, True]
    # a gap in the updates: not enough evidence yet
    upd[-1, 0] = False
    assert not recognised_static(speed, sig, upd, window=10)[0]
    with pytest.raises(ValueError, match="window = 20"):
        recognised_static(speed, sig, upd, window=20)
