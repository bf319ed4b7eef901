"""Global-nearest-neighbour association of one dwell: gates, costs and the assignment,
on scripted predictions and reports whose answers follow from the definitions in
core.tracking.association.gnn_costs."""
import numpy as np
import pytest
from scipy.stats import chi2

from core.tracking.association import associate_gnn, gnn_costs

SIG = np.array([6.0, 2e-3, 2.0])  # range (m), azimuth (rad), range-rate (m/s)
S1 = np.diag(SIG**2)


def one_dwell(z_pred, z):
    z_pred = np.asarray(z_pred, float)[None]
    z = np.asarray(z, float)[None]
    T, N = z_pred.shape[1], z.shape[1]
    S = np.broadcast_to(S1, (1, T, 3, 3)).copy()
    return z_pred, S, np.ones((1, T), bool), z, np.ones((1, N), bool)


def test_each_track_takes_its_nearest_report_and_a_false_report_is_left_out():
    base = np.array([100e3, 0.5, 3.0])
    z_pred = [base, base + [300.0, 0, 0]]
    reports = [base + [299.0, 0, 0], base + [5e3, 0, 0], base + [1.0, 1e-4, 0.5]]  # report 1 is clutter
    assign, in_gate = associate_gnn(*one_dwell(z_pred, reports))
    assert assign.tolist() == [[2, 0]]
    assert not in_gate[0, :, 1].any()


def test_a_report_outside_the_gate_is_not_taken():
    base = np.array([100e3, 0.5, 3.0])
    gate = chi2.ppf(0.99, 3)
    # a range offset of k sigma gives d^2 = k^2: just inside and just outside the gate
    inside = base + [np.sqrt(gate) * 0.99 * SIG[0], 0, 0]
    outside = base + [np.sqrt(gate) * 1.01 * SIG[0], 0, 0]
    assert associate_gnn(*one_dwell([base], [inside]))[0].tolist() == [[0]]
    assert associate_gnn(*one_dwell([base], [outside]))[0].tolist() == [[-1]]


def test_azimuth_innovation_is_wrapped():
    # a track just below +pi and a report just above -pi are 2 mrad apart, not 2 pi
    z_pred = [[100e3, np.pi - 1e-3, 0.0]]
    report = [[100e3, -np.pi + 1e-3, 0.0]]
    cost, in_gate, _ = gnn_costs(*one_dwell(z_pred, report))
    assert in_gate[0, 0, 0]
    assert cost[0, 0, 0] == pytest.approx(1.0 + np.linalg.slogdet(2 * np.pi * S1)[1])  # d^2 = (2e-3 / 2e-3)^2


def test_two_tracks_competing_for_one_report():
    """Both tracks gate the one report; it goes to the track it is closer to (in d^2 + ln|S|,
    equal S): 1 sigma against 2 sigma in range. The other track stays without a report."""
    base = np.array([100e3, 0.5, 3.0])
    z_pred = [base + [6.0, 0, 0], base - [12.0, 0, 0]]
    assign, in_gate = associate_gnn(*one_dwell(z_pred, [base]))
    assert assign.tolist() == [[0, -1]]
    assert in_gate[0, :, 0].all()


def test_batches_of_dwells_and_masks():
    base = np.array([100e3, 0.5, 3.0])
    z_pred = np.broadcast_to(np.stack([base, base + [400.0, 0, 0]]), (4, 2, 3)).copy()
    z = np.broadcast_to(np.stack([base + [400.0, 0, 0], base]), (4, 2, 3)).copy()
    S = np.broadcast_to(S1, (4, 2, 3, 3)).copy()
    track_ok = np.array([[1, 1], [1, 0], [0, 1], [1, 1]], bool)
    report_ok = np.array([[1, 1], [1, 1], [1, 1], [0, 1]], bool)
    assign, _ = associate_gnn(z_pred, S, track_ok, z, report_ok)
    assert assign.tolist() == [[1, 0], [1, -1], [-1, 0], [1, -1]]


def test_bad_gate_probability():
    with pytest.raises(ValueError, match="gate_prob = 1.5"):
        gnn_costs(*one_dwell([[1.0, 0, 0]], [[1.0, 0, 0]]), gate_prob=1.5)
