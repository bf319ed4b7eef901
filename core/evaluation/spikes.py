"""The spikes of the movers' HTLE curves, and their causes found in the truth.

``detect_spikes(res)`` finds the local maxima of each mover's RMS HTLE over the averaging window
that stand out of the curve (``spike_indices``: at least ``SPIKE_MIN_RATIO`` times its median and
``SPIKE_MAD`` robust sigmas above it; peaks closer than ``SPIKE_MERGE_S`` are one), in one
reference mode's curves (default no_bias), and explains each from the truth over the
``CAUSE_LOOKBACK_S`` before it: a speed change, a road bend, missing reports or a sensor in its
turn (``Spike``). ``res`` is a ``core.api.Results`` (duck-typed: this module does not import it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.evaluation.explain import truth_motion

SPIKE_MIN_RATIO = 2.0
"""A spike is a local maximum of a target's RMS HTLE at least this many times its window median..."""
SPIKE_MAD = 5.0
"""...and this many robust sigmas (1.4826 x the median absolute deviation) above it."""
SPIKE_MERGE_S = 30.0
"""Peaks of one target closer than this are one spike (the highest)."""
CAUSE_LOOKBACK_S = 30.0
"""How far before a peak its cause is looked for (speed changes, bends, gaps)."""
SPEED_CHANGE_MPS2 = 0.05
"""A target whose speed changes faster than this is manoeuvring (m/s^2)."""
BEND_RATE_RADPS = 0.005
"""A target whose heading turns faster than this is in a road bend (rad/s)."""
MISSED_SHARE = 0.2
"""A peak with more than this share of its target's reports missing before it: "reports missing"."""


@dataclass(frozen=True)
class Spike:
    """A spike of one target's RMS HTLE and what the truth shows before it.

    cause : "speed change", "road bend", "reports missing", "sensor in its turn" or "unexplained"
    peaks_m : each mode's RMS HTLE at the peak (mode name -> m); excess_m : above that mode's window median (m)
    manoeuvre : (start s, end s) of the target's speed change or bend before the peak (NaN: none)
    along_mean_m : mean over runs of the signed along-road error at the peak (negative: the
    track lags behind); across_rms_m : RMS across the road
    mu_before, mu_peak : the IMM manoeuvre-model probability (run mean) at the manoeuvre's start
    and at the peak; missed_share : share of the target's reports missing around the peak;
    sensors_in_turn : sensors in their turn then
    """

    target: str
    t_s: float
    peak_m: float
    median_m: float
    reference_mode: str
    peaks_m: dict
    excess_m: dict
    cause: str
    manoeuvre: tuple
    speed_before_mps: float
    speed_after_mps: float
    heading_change_deg: float
    along_mean_m: float
    across_rms_m: float
    mu_before: float
    mu_peak: float
    missed_share: float
    sensors_in_turn: tuple


def spike_indices(curve: np.ndarray, t: np.ndarray) -> list[int]:
    """Indices of the spikes of a curve (K,) at times t (K,), in time order: local maxima above
    max(SPIKE_MIN_RATIO x median, median + SPIKE_MAD x 1.4826 MAD) over its finite values, the
    highest of each group closer than SPIKE_MERGE_S. NaN samples are no peak; [] with fewer than
    5 finite samples."""
    ok = np.isfinite(curve)
    if ok.sum() < 5:
        return []
    med = float(np.median(curve[ok]))
    spread = 1.4826 * float(np.median(np.abs(curve[ok] - med)))
    thr = max(SPIKE_MIN_RATIO * med, med + SPIKE_MAD * spread)
    c = np.where(ok, curve, -np.inf)
    cand = [i for i in range(1, c.size - 1) if c[i] > thr and c[i] >= c[i - 1] and c[i] >= c[i + 1]]
    picked: list[int] = []
    for i in sorted(cand, key=lambda i: -c[i]):
        if all(abs(t[i] - t[p]) > SPIKE_MERGE_S for p in picked):
            picked.append(i)
    return sorted(picked)


def detect_spikes(res, reference: str | None = None) -> list[Spike]:
    """The spikes of the movers' RMS HTLE in the window, found in the reference mode's curves
    (default no_bias if on screen, else the first mode), with their cause from the truth; in
    time order."""
    names = res.mode_names
    ref = reference if reference in names else ("no_bias" if "no_bias" in names else names[0])
    li = names.index(ref)
    t = res.times_s
    start, end = res.window()
    win = (t >= start) & (t <= end)
    speed, heading, tangent = truth_motion(res)
    motion = (speed, np.gradient(speed, t, axis=0), np.gradient(heading, t, axis=0), tangent)
    in_turn = res.sensor_positions()[1]
    out = []
    for j in res.world.mover_index:
        curve = np.where(win, res.htle_rms[:, li, j], np.nan)
        for k in spike_indices(curve, t):
            out.append(_explain(res, j, k, ref, float(np.nanmedian(curve)), motion, in_turn))
    return sorted(out, key=lambda s: s.t_s)


def _explain(res, j: int, k: int, ref: str, median: float, motion, in_turn) -> Spike:
    """The Spike of target j's peak at dwell k: its manoeuvre, error and IMM state from the result."""
    speed, dspeed, dheading, tangent = motion
    t = res.times_s
    back = np.flatnonzero((t >= t[k] - CAUSE_LOOKBACK_S) & (t <= t[k]))
    accel = back[np.abs(dspeed[back, j]) > SPEED_CHANGE_MPS2]
    bend = back[np.abs(dheading[back, j]) > BEND_RATE_RADPS]
    act = np.union1d(accel, bend)
    if act.size:
        k0, k1 = int(act[0]), int(act[-1])
        manoeuvre = (float(t[k0]), float(t[k1]))
        before, after = max(k0 - 2, 0), min(k1 + 2, t.size - 1)
    else:
        k0 = k1 = before = after = k
        manoeuvre = (math.nan, math.nan)
    li = res.mode_names.index(ref)
    start, end = res.window()
    medians = np.nanmedian(res.htle_rms[(t >= start) & (t <= end), :, j], axis=0)
    err = res.est.track_en[k, li, :, j] - res.truth_en_m[k, j]
    tan = tangent[k, j]
    along = err @ tan
    across = err @ np.array([-tan[1], tan[0]])
    mp = res.est.manoeuvre_prob[:, li, :, j]  # NaN where no track (a tracker may lose it for a while)
    seen = np.isfinite(mp).sum(axis=1)
    mu = np.where(seen > 0, np.nansum(mp, axis=1) / np.maximum(seen, 1), np.nan)
    missed = 1.0 - float(res.meas.detected[back][:, :, j].mean())
    turning = tuple(res.sensor_names[s] for s in range(in_turn.shape[1]) if in_turn[back, s].any())
    if accel.size:
        cause = "speed change"
    elif bend.size:
        cause = "road bend"
    elif missed > MISSED_SHARE:
        cause = "reports missing"
    elif turning:
        cause = "sensor in its turn"
    else:
        cause = "unexplained"
    return Spike(
        target=res.target_names[j], t_s=float(t[k]), peak_m=float(res.htle_rms[k, li, j]), median_m=median,
        reference_mode=ref, peaks_m={m: float(res.htle_rms[k, i, j]) for i, m in enumerate(res.mode_names)},
        excess_m={m: float(res.htle_rms[k, i, j] - medians[i]) for i, m in enumerate(res.mode_names)},
        cause=cause, manoeuvre=manoeuvre, speed_before_mps=float(speed[before, j]),
        speed_after_mps=float(speed[after, j]),
        heading_change_deg=float(np.degrees(heading_change_rad(dheading[:, j], t, before, after))),
        along_mean_m=float(np.nanmean(along)), across_rms_m=float(np.sqrt(np.nanmean(across**2))),
        mu_before=float(mu[k0]), mu_peak=float(mu[k]), missed_share=missed, sensors_in_turn=turning)


def heading_change_rad(rate: np.ndarray, t: np.ndarray, k0: int, k1: int) -> float:
    """Heading change (rad) between dwells k0 and k1 from its rate (rad/s) at times t (trapezoid rule)."""
    if k1 <= k0:
        return 0.0
    r, tt = rate[k0:k1 + 1], t[k0:k1 + 1]
    return float(np.sum(0.5 * (r[1:] + r[:-1]) * np.diff(tt)))
