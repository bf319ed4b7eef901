"""Section 1 of the Teaching panel for a coupled mode: one dwell of the joint (coupled) filter,
with the result's numbers as ``core.api.joint_dwell`` replays them (its blocks and their sigmas,
the bias / fiducial cross-correlations, and the update redone with the cross-covariances zeroed).
Every number is computed in core (``core.evaluation.joint_dwell``); this module formats them."""
from __future__ import annotations

import numpy as np

from core import api

from . import teaching_format as F

JOINT_RATIO_SHOWN = 1e-3
"""A bias sigma the zeroed update shrinks by more than this share (0.1 %) is named tighter."""
_JOINT_UNITS = {"bias": ("x_b, y_b, z_b, r_b (m), θ_b (mrad)", F.BIAS_DISPLAY_SCALE),
                "static": ("e, n (m)", np.ones(2)), "mover": ("s (m), ṡ (m/s)", np.ones(2))}
_JOINT_KINDS = {"bias": "biases", "static": "static mover", "mover": "mover"}
_JOINT_COLUMNS = {"static": "e n", "mover": "s ṡ"}


def _block_sigmas(kind: str, sig: np.ndarray) -> str:
    if not np.isfinite(sig).all():
        return "not in the state"
    scale = _JOINT_UNITS[kind][1]
    return ", ".join(F.format_number(v) for v in scale * sig)


def section_joint(jd) -> str:
    """Section 1 for a coupled mode: one dwell of the joint (coupled) filter with the result's
    numbers (``core.api.joint_dwell``: the lane replayed up to the dwell)."""
    r = jd.run
    D = F.BIAS_DISPLAY_SCALE
    own = jd.bias_block
    n = len(jd.labels)
    n_used = sum(b.size for b in jd.blocks)
    prev, pred, post = jd.sigmas("prev"), jd.sigmas("pred"), jd.sigmas("filter")
    used = {b.target for b in jd.fiducials}
    rows = []
    for b, s0, s1, s2 in zip(jd.blocks, prev, pred, post, strict=True):
        mark = "✓" if b.target in used else ("this dwell's sensor" if b == own else "")
        rows.append([f"{_JOINT_KINDS[b.kind]} <b>{F.name(b.name)}</b>", _JOINT_UNITS[b.kind][0], str(b.size),
                     _block_sigmas(b.kind, s0), _block_sigmas(b.kind, s1), _block_sigmas(b.kind, s2), mark])
    blocks_table = F.table(["block", "states", "size", "σ before (previous dwell)", "σ predicted",
                           "σ after this dwell", "report used"], rows)
    fid = next((b for b in jd.fiducials if b.kind == "static"), jd.fiducials[0] if jd.fiducials else None)
    corr = []
    if fid is not None:
        cols = _JOINT_COLUMNS[fid.kind]
        C0, C1 = jd.cross_correlation("pred", own, fid), jd.cross_correlation("filter", own, fid)
        corr = [F.p(f"<b>Cross-covariance</b>: the correlation between {F.name(own.name)}'s biases (rows x_b, y_b, "
                   f"z_b, r_b, θ_b) and {_JOINT_KINDS[fid.kind]} {F.name(fid.name)}'s ({cols}) (columns), "
                   "predicted and after this dwell's update:"),
                F.eq(f"ρ predicted (columns {cols}):", *F.matrix(C0, 3),
                    f"ρ after the update (columns {cols}):", *F.matrix(C1, 3))]
    peaks0, peaks1 = jd.bias_correlation_peaks("pred"), jd.bias_correlation_peaks("filter")
    peak_items = [f"{_JOINT_KINDS[b.kind]} {F.name(b.name)}: {F.format_number(a)} → {F.format_number(c)}"
                  for b, a, c in zip(jd.blocks, peaks0, peaks1, strict=True) if b != own and np.isfinite(c)]
    upd = {u.label: u for u in jd.updates}
    lo, hi = jd.nees_band
    names = {"predicted": "predicted", "filter": "the filter's (sequential, IMM, r θ ṙ)",
             "joint": "one joint update (r θ ṙ)", "joint (r, θ)": "one joint update (r θ)",
             "decoupled": "cross-covariances zeroed (r θ)"}
    var_rows = [[names[u.label], *(F.format_number(v) for v in D * u.bias_sigma[r]), F.format_number(u.bias_nees[r]),
                 F.format_number(u.mean_bias_nees)] for u in (jd.prediction, *jd.updates)]
    heads = [f"σ {F.BIAS_SYMBOLS[i]} ({F.BIAS_UNITS[i]})" for i in range(5)]
    var_table = F.table(["update of " + F.name(own.name), *heads, "NEES run 1", f"NEES mean of {jd.runs} runs"],
                        var_rows)
    ratio = jd.sigma_ratio()[r]
    tighter = [F.BIAS_SYMBOLS[i] for i in range(5) if ratio[i] < 1.0 - JOINT_RATIO_SHOWN]
    m_joint, m_dec = upd["joint (r, θ)"].mean_bias_nees, upd["decoupled"].mean_bias_nees
    in_band = {lab: lo <= v <= hi for lab, v in (("joint", m_joint), ("decoupled", m_dec))}
    verdict = (f"Without the cross-covariances the update claims a tighter {', '.join(tighter)} than the joint one "
               "from the same reports: it counts the fiducials' position errors as independent of the bias, "
               "though they were learnt from the same biased reports." if tighter else
               f"Here zeroing the cross-covariances changes no bias σ by more than "
               f"{F.format_number(100 * JOINT_RATIO_SHOWN)} %.")
    nees_text = (f"Mean bias NEES over the {jd.runs} runs at this dwell: joint {F.format_number(m_joint)}, "
                 f"cross-covariances zeroed {F.format_number(m_dec)}; 95 % band for 5 degrees of freedom "
                 f"[{F.format_number(lo)}, {F.format_number(hi)}] "
                 f"(joint {'inside' if in_band['joint'] else 'outside'}, "
                 f"zeroed {'inside' if in_band['decoupled'] else 'outside'}). This is one dwell, from the joint "
                 "filter's own prediction: the decoupled filter drops these terms at every dwell, and its "
                 "predictions drift apart from these; its bias NEES curve beside this mode's shows the sum.")
    origin = ("A block starts from its target's first report, inverted onto the ground with the bias estimate, so "
              "it is correlated with the biases from its start (C = −G H<sub>b</sub> P<sub>b·</sub>), and every "
              "report since adds to it."
              + (" The surveyed static movers are the exception: in the state from the start with their survey "
                 "prior, independent of the biases, correlated with them only through the reports since."
                 if "surveyed" in api.parse_modes([jd.mode])[0].fiducials else ""))
    restart = (F.p(f"{jd.restarts} mover block(s) restarted at this dwell (report outside the lost-track gate); "
                  "the one-step updates still take that report.") if jd.restarts else "")
    return "".join([
        F.p(f"Mode <code>{F.name(jd.mode)}</code>: the <b>joint (coupled) filter</b>, {F.name(jd.sensor_name)}, dwell "
           f"at t = {F.s(jd.t_s)}, run 1 (replayed from the result with the estimator's NumPy reference at this "
           f"dwell; its biases match the stored ones to {jd.replay_mismatch:.0e} of the largest)."),
        F.p(f"One Gaussian state per run holds every sensor's biases, the static movers of the mode and every "
           f"mover on its road: {n_used} states"
           + (f" (of the estimator's {n} slots)" if n_used != n else "")
           + ", with every cross-covariance kept. Its blocks (σ in the units given):"),
        blocks_table,
        F.p(f"<b>Predict</b> over Δt = {F.s(jd.dt_s)} since the previous dwell of any sensor: every sensor's "
           "biases the exact OU step, static movers fixed, each mover s ← s + Δt ṡ with its IMM interaction "
           "and process noise. The joint step carries the cross-covariances: F P Fᵀ + Q on the whole state."),
        F.p("<b>Update</b>: each report of a target in the state (✓, r θ ṙ) updates all of it, target by target: "
           "K = P Hᵀ S⁻¹ has a row for every state, so a static mover's report also moves the biases, the "
           "other sensor's biases and the other tracks, through the cross-covariances."),
        *corr,
        F.p(origin + " Largest |ρ| between " + F.name(own.name) + "'s biases and each block, predicted → after:"),
        F.ul(*peak_items) if peak_items else F.p("No other block in the state yet."),
        F.p("<b>What the decoupled filter drops</b>: it carries each block alone (a bias EKF per sensor, a "
           "filter per track): P with every cross-covariance zeroed. Redone from this dwell's predicted "
           "joint state, with the same reports (✓), once with the cross-covariances and once without (that "
           "one is exactly the decoupled compound update with the ✓ targets as fiducials):"),
        var_table,
        F.p(f"σ zeroed / σ joint, same (r, θ) reports: {F.vec(ratio, 4)}. {verdict}"),
        F.p(nees_text),
        restart,
    ])
