"""Argument bundles of the coupled (augmented) estimator's compiled kernels
(``core.kernels.coupled_steps``): named tuples of arrays, unpacked inside the kernels, as
``core.kernels.bundles``. Problem p of N = L R is lane p // R, run p % R.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class JointStates(NamedTuple):
    """The joint states of every problem: x (N, n), P (N, n, n)."""

    x: np.ndarray
    P: np.ndarray


class MoverModels(NamedTuple):
    """Each mover's IMM models per problem: model-conditioned states x (N, Tm, 2, 2) (s, s_dot),
    covariances P (N, Tm, 2, 2, 2), model probabilities mu (N, Tm, 2) and the predicted ones c
    (N, Tm, 2)."""

    x: np.ndarray
    P: np.ndarray
    mu: np.ndarray
    c: np.ndarray


class JointLayout(NamedTuple):
    """Where each target sits: block (T,) its block's first state in the joint state, mover (T,)
    its mover index (its road; -1: static); per problem own_only (N, T) its reports update its
    block alone (a Schmidt update: a static mover that is not one of the lane's fiducials),
    started (N, T) its block is in the state, valid (N, T) its track exists (before this dwell's
    reports)."""

    block: np.ndarray
    mover: np.ndarray
    own_only: np.ndarray
    started: np.ndarray
    valid: np.ndarray


class JointDwell(NamedTuple):
    """One dwell's reports and the progress of the sequential updates: z (N, T, 3) each target's
    report, has (N, T) bool it has one; resume (N,) the target each problem starts from (T:
    nothing left), stop (N,) where it stopped (output; T: done, else the target whose block
    must be started in Python), n_used (N,) reports taken into the joint state (accumulated),
    loglik (N,) their log-likelihood (accumulated: ln N(y; 0, S) of a static fiducial's report,
    ln sum_j c_j N(y; 0, S_j) of a mover's; the re-processing's, ``CoupledEstimator._reprocess``)."""

    z: np.ndarray
    has: np.ndarray
    resume: np.ndarray
    stop: np.ndarray
    n_used: np.ndarray
    loglik: np.ndarray


class BiasStep(NamedTuple):
    """The biases' exact OU step over dt: the transition F (5,) and noise Q (5,) diagonals of one
    sensor's five biases (every sensor's alike), n_sensors of them in the joint state."""

    F: np.ndarray
    Q: np.ndarray
    n_sensors: int


class TrackerDwell(NamedTuple):
    """The tracker's joint updates of one dwell (``CoupledTracker._updates``): per problem and
    family slot upd (B, F) the track's report updates its block (or surveyed location), on_survey
    (B, F) it updates the surveyed location f_sv (B, F) of its static track, own (B, F) a Schmidt
    update of the block alone; fam_blk (B, F) each track's block, best_rep (B, F) its report
    among z (B, J, 3); i_survey (U,) each surveyed location's first state; n_fixed the states
    before the first block (biases, surveyed locations)."""

    upd: np.ndarray
    on_survey: np.ndarray
    own: np.ndarray
    fam_blk: np.ndarray
    f_sv: np.ndarray
    best_rep: np.ndarray
    z: np.ndarray
    i_survey: np.ndarray
    n_fixed: int


class TrackLinks(NamedTuple):
    """Which tracker track each joint-state block mirrors (``CoupledTracker``): per problem and
    block blk_road (B, C) its road (-1: a static block, -2: free) and blk_uid (B, C) its track;
    the tracker pool's f_uid (B, F) each family slot's track and f_best (B, F) its best leaf;
    i_block (C,) each block's first state; the pool's static and road slots per problem Ps, Pm
    (a road leaf l of problem b is flat row b Pm + l - Ps, a static one b Ps + l)."""

    blk_road: np.ndarray
    blk_uid: np.ndarray
    f_uid: np.ndarray
    f_best: np.ndarray
    i_block: np.ndarray
    Ps: int
    Pm: int


class PoolRows(NamedTuple):
    """The tracker pool's flat per-slot arrays (``tracking.pool``): road slots' model states xr
    (B Pm, 2, 2), Pr (B Pm, 2, 2, 2), mu, c_r (B Pm, 2), combined xc (B Pm, 2), Pc (B Pm, 2, 2),
    row_c (B Pm, 13); static slots' xs (B Ps, 2), Pcs (B Ps, 2, 2)."""

    xr: np.ndarray
    Pr: np.ndarray
    mu: np.ndarray
    c_r: np.ndarray
    xc: np.ndarray
    Pc: np.ndarray
    row_c: np.ndarray
    xs: np.ndarray
    Pcs: np.ndarray


class SurveyLinks(NamedTuple):
    """The dwell's static tracks on a surveyed location: on_survey (B, F) bool, f_sv (B, F) the
    location of each family slot, i_survey (U,) each location's first state."""

    on_survey: np.ndarray
    f_sv: np.ndarray
    i_survey: np.ndarray


class BiasRecord(NamedTuple):
    """The dwell's bias outputs (views of ``interfaces.Record``'s rows): bias (N, S, 5), bias_var
    (N, S, 5), bias_P (L, Rc, S, 5, 5), bias_nees (N,) of the dwell sensor."""

    bias: np.ndarray
    bias_var: np.ndarray
    bias_P: np.ndarray
    bias_nees: np.ndarray


class JointTruth(NamedTuple):
    """What the record compares with at dwell k: truth_en (T, 2) each target's (e, n),
    truth_road (Tm, 2) each mover's (s, s_dot), bias (N, 5) the dwell sensor's true bias."""

    truth_en: np.ndarray
    truth_road: np.ndarray
    bias: np.ndarray


class JointRecord(NamedTuple):
    """The dwell's outputs (views of the dwell's rows of ``interfaces.Record``; problem p is lane
    p // R, run p % R): en (N, T, 2), P_en (L, Rc, T, 2, 2) (the first Rc runs), ven (N, T, 2)
    (movers only), mu1 (L, Rc, T) the manoeuvre probability (movers only), nees, nees_position
    (N, T) (NaN where no track), bias (N, S, 5), bias_var (N, S, 5) the variances, bias_P
    (L, Rc, S, 5, 5), bias_nees (N,) of the dwell sensor."""

    en: np.ndarray
    P_en: np.ndarray
    ven: np.ndarray
    mu1: np.ndarray
    nees: np.ndarray
    nees_position: np.ndarray
    bias: np.ndarray
    bias_var: np.ndarray
    bias_P: np.ndarray
    bias_nees: np.ndarray


class DwellMeasurement(NamedTuple):
    """What predicts a report of the dwell (the oracle's ``joint_update``): the dwell sensor's
    state (``bundles.SensorState``), the ground (``GroundArrays``), the roads (``RoadArrays``), the
    measurement noise R_meas (3, 3) and the dwell's sensor s (its biases' first state is 5 s)."""

    sensor: tuple
    ground: tuple
    roads: tuple
    R_meas: np.ndarray
    s: int


class PairPrior(NamedTuple):
    """A road block's IMM models before its report (one track; a leading (M,) axis over many):
    model-conditioned states x (2, 2) (model, (s, s_dot)), covariances P (2, 2, 2) and predicted
    model probabilities c (2,)."""

    x: np.ndarray
    P: np.ndarray
    c: np.ndarray


class PairReport(NamedTuple):
    """A road track's report under each IMM model j (a leading (M,) axis over many): the Jacobian
    Hl (2, 3, k) on the states idx (the block's two, then the dwell sensor's five biases), the
    innovation y (2, 3) and the noise R (2, 3, 3)."""

    Hl: np.ndarray
    y: np.ndarray
    R: np.ndarray


class PairPosterior(NamedTuple):
    """Outputs of a road track's update under each IMM model (a leading (M,) axis over many):
    the models' posterior blocks x (2, 2), P (2, 2, 2) and their weights w (2,) (c_j N(y_j; 0,
    S_j), normalised): the updated model probabilities."""

    x: np.ndarray
    P: np.ndarray
    w: np.ndarray
