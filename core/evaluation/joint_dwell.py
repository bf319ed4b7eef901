"""One dwell of the coupled (joint) estimator, replayed from a result: what the joint state
holds, what its cross-covariances are, and what the decoupled filter loses by dropping them.

``joint_dwell(res, mode, k=None, time_s=None, run=0)`` replays the ``<source>@coupled`` lane of
a result (oracle association, the lane alone: lanes and runs are independent problems) over
every run up to dwell k with the coupled estimator (``core.tracking.coupled.CoupledEstimator``:
its kernels up to dwell k - 1, or with ``reference="all"`` its NumPy reference there too; dwell
k itself with the NumPy reference, ``compiled = False``), and returns a ``JointDwell``:

* the joint state's blocks (each sensor's 5 biases, the static movers' (e, n) in the joint state,
  every mover's (s, s_dot)): names, sizes, and the covariance before the dwell (the posterior of
  the previous dwell), predicted (after the joint time update) and after the dwell's update;
* the dwell's stacked measurement: every report that updated the joint state (a target in it
  with a report and a block started before the dwell), H (3F x n) at the predicted state, the
  innovations y and R = blockdiag(R_meas);
* four updates of the dwell, each (x, P) of the whole joint state per run:

  ``filter``        what the coupled estimator did (sequential target by target, re-linearised
                    after each, the movers' IMM model-conditioned updates and their mixture,
                    range rate included): equals the result's stored biases (``stored_*``);
  ``joint``         one stacked EKF update of the predicted joint state with every (r, theta,
                    r_dot) row of the dwell, all cross-covariances kept;
  ``joint (r, θ)``  the same with the range / azimuth rows only (what the decoupled update uses);
  ``decoupled``     the same (r, theta) rows from the predicted state with its cross-covariances
                    zeroed: every block (each sensor's biases, each static mover, each mover)
                    independent of the others, as the decoupled filters carry them. For the
                    dwell's sensor this is exactly the decoupled compound update
                    (``core.filters.bias_filter.compound_update``, fiducials at their predicted
                    blocks, P_f their covariance blocks; tests/evaluation/test_joint_dwell.py),
                    with the joint update's reports as the fiducials: every target in the
                    state, so the movers too in ``surveyed@coupled`` (which the decoupled
                    ``surveyed`` mode does not use).

  ``joint (r, θ)`` against ``decoupled`` is what the cross-covariances do at that dwell (same
  measurements, same predicted marginals); ``joint`` against ``joint (r, θ)`` is the range
  rate's share; ``filter`` against ``joint`` the sequential re-linearisation and the IMM.

The stacked updates are the Kalman form P+ = P - K S K' (K = P H' S^-1); the estimator's is the
Joseph form (``coupled.joint_update``); the two agree to rounding (tested). Bias NEES of the
dwell's sensor: (b_true - x)' P_bb^-1 (b_true - x) per run; averaged over the runs against the
chi-square band (``metrics.nees_band``, 5 dof).

Only the oracle association is replayed (``core.tracking.coupled_tracker`` picks its own
reports). A mover restarted at the dwell (its report outside ``coupled.LOST_GATE``) is counted
in ``restarts``; the stacked updates still take its report (none on the paper scenario).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from core.evaluation.metrics import lesson_dwell

BIAS_NAMES = ("x_b", "y_b", "z_b", "r_b", "θ_b")
STATIC_NAMES = ("e", "n")
MOVER_NAMES = ("s", "s_dot")
UPDATES = ("filter", "joint", "joint (r, θ)", "decoupled")
"""The labels of ``JointDwell.updates``, in order (module docstring)."""


@dataclass(frozen=True)
class JointBlock:
    """One block of the joint state: ``kind`` "bias" (a sensor's 5 biases), "static" (a static
    mover's (e, n), m) or "mover" ((s, s_dot), m, m/s); its owner's name (sensor or target, from
    the scenario: untrusted text), state indices [start, start + size), component names, and
    ``target`` its target index (-1 for a sensor's biases, whose sensor index is ``sensor``)."""

    kind: str
    name: str
    start: int
    size: int
    components: tuple
    target: int = -1
    sensor: int = -1

    @property
    def index(self) -> slice:
        return slice(self.start, self.start + self.size)


@dataclass(frozen=True)
class JointUpdate:
    """One update of the dwell (``UPDATES``): x (R, n), P (R, n, n) of the whole joint state per
    run; bias_sigma (R, 5) and bias_nees (R,) of the dwell's sensor."""

    label: str
    x: np.ndarray
    P: np.ndarray
    bias_sigma: np.ndarray
    bias_nees: np.ndarray

    @property
    def mean_bias_nees(self) -> float:
        """The bias NEES averaged over the runs."""
        return float(np.mean(self.bias_nees))


@dataclass(frozen=True)
class JointDwell:
    """One dwell of a coupled lane, replayed (module docstring). SI units, angles in rad.

    k, t_s, dt_s : the dwell, its time and the step since the previous dwell of any sensor (the
    joint time update's); sensor / sensor_name : the dwell's sensor; run : the run the panel
    shows (``x_*``, ``P_*`` have every run, axis 0, R = ``runs``).
    blocks : the joint state's blocks; labels (n,) one per state ("(unused)": a slot of the
    estimator's layout outside this mode's state, the static movers' in ``tracks@coupled``).
    started_prev (R, n_blocks) bool: the block is in the state before the dwell (biases always);
    started_post: after it (a target's first report starts its block).
    x_prev, P_prev : the posterior after the previous dwell; x_pred, P_pred : predicted.
    used (R, T) bool: the target's report updated the joint state; H (R, 3T, n) the stacked
    Jacobian at the predicted state (rows r, theta, r_dot of target t at 3t..3t+2; zero for a
    target not used), y (R, 3T) the innovations (azimuth wrapped), R_meas (3, 3).
    updates : the four ``JointUpdate`` (``UPDATES``). bias_true (R, 5) of the dwell's sensor.
    stored_bias, stored_bias_sigma (R, 5) : what the result stored at k for the dwell's sensor
    (the compiled estimator); nees_band : the 95 % band of the run-mean NEES (5 dof, R runs).
    restarts : mover blocks restarted at the dwell (all runs).
    """

    mode: str
    k: int
    t_s: float
    dt_s: float
    sensor: int
    sensor_name: str
    run: int
    runs: int
    blocks: tuple
    labels: tuple
    started_prev: np.ndarray
    started_post: np.ndarray
    x_prev: np.ndarray
    P_prev: np.ndarray
    x_pred: np.ndarray
    P_pred: np.ndarray
    used: np.ndarray
    H: np.ndarray
    y: np.ndarray
    R_meas: np.ndarray
    updates: tuple
    bias_true: np.ndarray
    stored_bias: np.ndarray
    stored_bias_sigma: np.ndarray
    nees_band: tuple
    restarts: int
    target_names: tuple

    # -- views
    def update(self, label: str) -> JointUpdate:
        """The update named ``label`` (one of ``UPDATES``)."""
        for u in self.updates:
            if u.label == label:
                return u
        raise ValueError(f"update {label!r}: unknown; one of {', '.join(UPDATES)}")

    def block(self, kind: str, owner: int) -> JointBlock:
        """The block of a sensor's biases (kind "bias", owner the sensor index) or of a target
        (kind "static" / "mover", owner the target index)."""
        for b in self.blocks:
            if b.kind == kind and (b.sensor if kind == "bias" else b.target) == owner:
                return b
        raise ValueError(f"no {kind} block of {owner} in the joint state")

    @property
    def bias_block(self) -> JointBlock:
        """The dwell sensor's bias block."""
        return self.block("bias", self.sensor)

    @property
    def fiducials(self) -> tuple:
        """The blocks of the targets whose reports updated the joint state in the shown run."""
        return tuple(b for b in self.blocks if b.target >= 0 and self.used[self.run, b.target])

    def sigmas(self, which: str) -> tuple:
        """Per block, the shown run's sigmas (size,) ``which`` = "prev", "pred" or an update
        label; NaN where the block is not in the state (not started; the stacked updates start
        no block, the filter's starts those of its targets' first reports)."""
        if which in ("prev", "pred"):
            P, started = (self.P_prev if which == "prev" else self.P_pred), self.started_prev
        else:
            P = self.update(which).P
            started = self.started_post if which == "filter" else self.started_prev
        s = sigma(P[self.run])
        return tuple(np.where(started[self.run, i], s[b.index], np.nan) for i, b in enumerate(self.blocks))

    def cross_correlation(self, which: str, a: JointBlock, b: JointBlock) -> np.ndarray:
        """(a.size, b.size) correlation between two blocks in the shown run, from P_pred
        (``which`` = "pred"), P_prev ("prev") or an update's P."""
        if which in ("prev", "pred"):
            P = self.P_prev if which == "prev" else self.P_pred
        else:
            P = self.update(which).P
        return correlation(P[self.run])[a.index, b.index]

    def bias_correlation_peaks(self, which: str) -> tuple:
        """Per block, the largest |correlation| between one of the dwell sensor's biases and one
        of the block's states in the shown run (``cross_correlation``); NaN for the sensor's own
        block and for a block not in the state."""
        own = self.bias_block
        out = []
        for sig, b in zip(self.sigmas(which), self.blocks, strict=True):
            if b == own or not np.isfinite(sig).all():
                out.append(np.nan)
            else:
                out.append(float(np.max(np.abs(self.cross_correlation(which, own, b)))))
        return tuple(out)

    @property
    def replay_mismatch(self) -> float:
        """Largest difference between the replay's posterior biases (all runs) and the result's
        stored ones, over the largest stored one."""
        x = self.update("filter").x[:, self.bias_block.index]
        return float(np.max(np.abs(x - self.stored_bias)) / max(np.max(np.abs(self.stored_bias)), 1e-300))

    @property
    def prediction(self) -> JointUpdate:
        """The predicted joint state as a ``JointUpdate`` ("predicted"): its bias sigmas and NEES."""
        bs = self.bias_block.index
        return JointUpdate("predicted", self.x_pred, self.P_pred, sigma(self.P_pred[:, bs, bs]),
                           bias_nees(self.bias_true, self.x_pred[:, bs], self.P_pred[:, bs, bs]))

    def sigma_ratio(self, label: str = "decoupled", against: str = "joint (r, θ)") -> np.ndarray:
        """(R, 5) the dwell sensor's posterior bias sigmas of update ``label`` over those of
        ``against`` (default: what zeroing the cross-covariances does, same measurements)."""
        return self.update(label).bias_sigma / self.update(against).bias_sigma


def sigma(P: np.ndarray) -> np.ndarray:
    """sqrt of the diagonal of P (..., n, n)."""
    return np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))


def correlation(P: np.ndarray) -> np.ndarray:
    """The correlation matrix of a covariance P (..., n, n): P_ij / (sigma_i sigma_j), clipped
    to [-1, 1] (rounding)."""
    s = sigma(P)
    return np.clip(P / (s[..., :, None] * s[..., None, :]), -1.0, 1.0)


def bias_nees(b_true: np.ndarray, x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(b_true - x)' P^-1 (b_true - x) over the leading axes: b_true, x (..., 5), P (..., 5, 5)."""
    e = b_true - x
    return np.einsum("...i,...i->...", e, np.linalg.solve(P, e[..., None])[..., 0])


def stacked_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, R: np.ndarray):
    """One EKF update in Kalman form of states x (N, n), P (N, n, n) with y (N, m), H (N, m, n),
    R (m, m): K = P H' S^-1, x+ = x + K y, P+ = P - K S K' (symmetrised). Returns (x+, P+)."""
    PHt = P @ np.swapaxes(H, -1, -2)
    S = H @ PHt + R
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)
    x_new = x + np.einsum("nij,nj->ni", K, y)
    P_new = P - K @ S @ np.swapaxes(K, -1, -2)
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, -1, -2))


def decoupled_covariance(P: np.ndarray, blocks) -> np.ndarray:
    """P (..., n, n) with every cross-covariance between different blocks zeroed (and every
    off-diagonal entry of a state in no block)."""
    keep = np.eye(P.shape[-1], dtype=bool)
    for b in blocks:
        keep[b.index, b.index] = True
    return np.where(keep, P, 0.0)


def rows_of(m: int, rows) -> np.ndarray:
    """The stacked rows (of 3 per target) of the measurement components ``rows`` for m targets."""
    return (3 * np.arange(m)[:, None] + np.asarray(rows)[None, :]).ravel()


def coupled_modes(res) -> list[str]:
    """The modes of a result that ``joint_dwell`` replays: coupled, with the oracle association."""
    if res.scenario.tracker.association != "oracle" or res.est.tracker is not None:
        return []
    return [m.name for m in res.est.modes if m.coupled]


def joint_dwell_index(res, mode: str, time_s: float | None = None, run: int = 0) -> int | None:
    """The dwell a replay shows by default: ``metrics.lesson_dwell`` (the teaching panel's)."""
    return lesson_dwell(res, mode, time_s, run)


_CACHE: dict = {}
_CACHE_SIZE = 8


def joint_dwell(res, mode: str, k: int | None = None, time_s: float | None = None, run: int = 0,
                reference: str = "compiled") -> JointDwell:
    """One dwell of a coupled lane of ``res`` (a ``core.api.Results``), replayed (module docstring).

    k : the dwell (default ``joint_dwell_index(res, mode, time_s, run)``); run : the run the
    views show (every run is replayed). reference : how the dwells before k are replayed:
    "compiled" the estimator's kernels (``coupled_steps``, equal to the NumPy reference to
    1e-10 of each array's scale, tests/tracking/test_coupled_kernels.py; about 30 times faster),
    "all" the NumPy reference (``CoupledEstimator.compiled = False``); dwell k itself is always the
    NumPy reference. ValueError: the mode is not one of ``coupled_modes``, no dwell qualifies,
    k, run or reference out of range. The last few are cached per result.
    """
    if reference not in ("compiled", "all"):
        raise ValueError(f"reference = {reference!r}: one of 'compiled', 'all'")
    if mode not in coupled_modes(res):
        raise ValueError(f"mode {mode!r}: the joint dwell is replayed for the coupled modes with the oracle "
                         f"association only ({', '.join(coupled_modes(res)) or 'none here'})")
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or not 0 <= run < res.runs:
        raise ValueError(f"run = {run!r}: must be in [0, {res.runs - 1}]")
    if k is None:
        k = joint_dwell_index(res, mode, time_s, run)
        if k is None:
            raise ValueError(f"mode {mode!r}: no dwell where the joint state took a report")
    K = res.times_s.size
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < K:
        raise ValueError(f"k = {k!r}: must be a dwell in [0, {K - 1}]")
    key = (id(res), mode, int(k), int(run), reference)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is res:
        return hit[1]
    out = _replay(res, mode, int(k), int(run), reference)
    _CACHE[key] = (weakref.ref(res), out)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    return out


def _blocks(world, joint) -> tuple:
    """The joint state's blocks in the layout of ``CoupledEstimator`` (biases, static, movers)."""
    from core.models.bias_dynamics import N_BIAS

    blocks = [JointBlock("bias", world.sensor_names[s], s * N_BIAS, N_BIAS, BIAS_NAMES, sensor=s)
              for s in range(world.n_sensors)]
    si, mi = world.static_index, world.mover_index
    if joint.uses_static.any():  # tracks@coupled: the static slots stay out of the state
        blocks += [JointBlock("static", world.target_names[si[u]], int(joint.i_static[u]), 2, STATIC_NAMES,
                              target=int(si[u])) for u in range(joint.U)]
    blocks += [JointBlock("mover", world.target_names[t], int(joint.i_mover[m]), 2, MOVER_NAMES, target=int(t))
               for m, t in enumerate(mi)]
    return tuple(blocks)


def _started(joint, blocks) -> np.ndarray:
    """(N, n_blocks): the block is in the joint state (a target's block started and in_joint)."""
    return np.stack([np.ones(joint.N, bool) if b.kind == "bias"
                     else joint.started[:, b.target] & joint.in_joint[:, b.target] for b in blocks], axis=-1)


def _replay(res, mode_name: str, k: int, run: int, reference: str) -> JointDwell:
    from core.estimation.interfaces import Dwell
    from core.estimation.parameters import filter_settings
    from core.evaluation.metrics import nees_band
    from core.filters.kalman import wrap_angle
    from core.models.bias_dynamics import N_BIAS
    from core.tracking.coupled import CoupledEstimator, predict_road, predict_static

    world, meas, scn, est = res.world, res.meas, res.scenario, res.est
    li = res.mode_names.index(mode_name)
    mode = est.modes[li]
    joint = CoupledEstimator(world, meas, scn, filter_settings(scn, world), (mode,), covariance_runs=1)
    joint.compiled = reference == "compiled"  # "all": the NumPy reference from the first dwell
    t_prev = float(world.dwell_t_s[0])
    for kk in range(k):
        dwell = Dwell.of(world, kk, t_prev)
        t_prev = dwell.t_s
        joint.time_update(dwell)
        joint.associate(dwell, None)
        joint.update(dwell, None)
    joint.compiled = False  # the dwell itself: the NumPy reference
    joint.reprocess_window = 0  # ... its update alone (a re-processing would replace it by a replay's)
    blocks = _blocks(world, joint)
    started_prev = _started(joint, blocks)
    x_prev, P_prev = joint.x.copy(), joint.P.copy()
    dwell = Dwell.of(world, k, t_prev)
    s = dwell.sensor
    joint.time_update(dwell)
    joint.associate(dwell, None)
    x_pred, P_pred = joint.x.copy(), joint.P.copy()
    # the stacked measurement: every report the update takes (a started block of the joint state)
    N, T, n = joint.N, joint.T, joint.x.shape[1]
    bs = slice(s * N_BIAS, (s + 1) * N_BIAS)
    used = joint.has & joint.started & joint.in_joint
    H = np.zeros((N, 3 * T, n))
    y = np.zeros((N, 3 * T))
    for t in range(T):
        r = np.flatnonzero(used[:, t])
        if not r.size:
            continue
        i = joint._block(t)
        if world.is_static[t]:
            zp, Ht, Hb, _ = predict_static(joint.frame, joint.noise, x_pred[r, i:i + 2], x_pred[r, bs], dwell)
        else:
            m = int(np.searchsorted(world.mover_index, t))
            zp, Ht, Hb, _ = predict_road(joint.table, joint.noise, np.full(r.size, m), x_pred[r, i:i + 2],
                                         x_pred[r, bs], dwell)
        yt = joint.z[r, t] - zp
        yt[:, 1] = wrap_angle(yt[:, 1])
        y[r, 3 * t:3 * t + 3] = yt
        Hrows = np.zeros((r.size, 3, n))
        Hrows[:, :, i:i + 2] = Ht
        Hrows[:, :, bs] = Hb
        H[r, 3 * t:3 * t + 3] = Hrows
    restarts0 = joint.restarts
    joint.update(dwell, None)
    restarts = joint.restarts - restarts0
    started_post = _started(joint, blocks)
    R3 = np.asarray(joint.R_meas, float)
    rt = rows_of(T, (0, 1))
    R_all = np.kron(np.eye(T), R3)
    b_true = meas.bias_true[k][:, s]  # (R, 5)
    variants = [("filter", joint.x.copy(), joint.P.copy()),
                ("joint", *stacked_update(x_pred, P_pred, y, H, R_all)),
                ("joint (r, θ)", *stacked_update(x_pred, P_pred, y[:, rt], H[:, rt], R_all[np.ix_(rt, rt)])),
                ("decoupled", *stacked_update(x_pred, decoupled_covariance(P_pred, blocks), y[:, rt], H[:, rt],
                                              R_all[np.ix_(rt, rt)]))]
    updates = tuple(JointUpdate(label, x, P, sigma(P[:, bs, bs]), bias_nees(b_true, x[:, bs], P[:, bs, bs]))
                    for label, x, P in variants)
    labels = ["(unused)"] * n
    for b in blocks:
        labels[b.index] = [f"{b.name}.{c}" for c in b.components]
    return JointDwell(
        mode=mode_name, k=k, t_s=dwell.t_s, dt_s=dwell.dt_s, sensor=s, sensor_name=world.sensor_names[s], run=run,
        runs=N, blocks=blocks, labels=tuple(labels), started_prev=started_prev, started_post=started_post,
        x_prev=x_prev, P_prev=P_prev, x_pred=x_pred, P_pred=P_pred, used=used.copy(), H=H, y=y, R_meas=R3,
        updates=updates, bias_true=b_true.copy(), stored_bias=est.bias_est[k, li, :, s].copy(),
        stored_bias_sigma=est.bias_sigma[k, li, :, s].copy(), nees_band=tuple(float(v) for v in nees_band(5, N)),
        restarts=int(restarts), target_names=tuple(world.target_names))


__all__ = ["JointBlock", "JointDwell", "JointUpdate", "UPDATES", "coupled_modes", "joint_dwell",
           "joint_dwell_index", "stacked_update", "decoupled_covariance", "correlation", "sigma", "bias_nees"]
