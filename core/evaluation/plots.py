"""The figures of a result (matplotlib, imported when a figure is drawn).

Colours and line styles come from the one mode style table, ``core.estimation.modes.mode_style``,
so the PNG that ``gmti-bias run`` writes draws each mode as the dashboard does.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from core.estimation.modes import mode_style
from core.evaluation.metrics import nanmean, window_mask

if TYPE_CHECKING:
    from core.evaluation.result_data import ResultData


def plot_htle(res: ResultData, path, target: str = "target-3") -> None:
    """HTLE against time, one curve per mode, in the manner of Figure 4 (PNG, to a path or file
    object); the aggregate of the reported targets for a name that is not a target."""
    fig, axes = _figure(1, 1, (8, 5), 110)
    ax = axes[0, 0]
    j = res.world.target_names.index(target) if target in res.world.target_names else None
    m = window_mask(res.times_s, *res.window())
    for li, mode in enumerate(res.mode_names):
        curve = res.htle_rms[:, li, j] if j is not None else res.htle_rms_movers[:, li]
        mean = nanmean(curve[m])
        style = mode_style(mode)
        ax.plot(res.times_s[m], curve[m], linestyle=style.line, color=style.mpl, lw=1.3,
                label=f"{mode} ({mean:.1f} m)" if np.isfinite(mean) else f"{mode} (no track)")
        bound = res.pcrlb_curve(mode, target if j is not None else "all_movers")
        ax.plot(res.times_s[m], bound[m], linestyle=(0, (2, 2)), color=style.mpl, lw=0.7, alpha=0.8,
                label="_nolegend_" if li else "thin dashed: its posterior CRLB")
    ax.set_xlabel("Time (s)")
    ax.set_ylabel("Horizontal TLE (m)")
    ax.set_title(f"HTLE -- {target if j is not None else 'all movers'}  (RMS over {res.runs} runs)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)


# -- the report's figures (``core.evaluation.report``): bias, NEES and a plan-view map

ROLE_RGB = {"surveyed": (230, 180, 0), "non_surveyed": (0, 170, 200), "unused": (130, 130, 130)}
"""Static movers by their role in a mode, as the dashboard's map colours them (app/scene.py)."""
SENSOR_RGB = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75), (23, 190, 207))
"""Sensor colours of the map figure (cycled)."""
SNAPSHOT_DPI = 90
"""Resolution of the report's figures (their PNGs are 40-120 KB each at this dpi)."""


def _figure(nrows: int, ncols: int, figsize, dpi: int, **subplots):
    """(figure, axes array (nrows, ncols)) without pyplot: no global state, so figures can be
    drawn from several threads (the dashboard's callbacks) at once."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    return fig, fig.subplots(nrows, ncols, squeeze=False, **subplots)


def _rgb01(rgb) -> tuple[float, float, float]:
    return tuple(c / 255.0 for c in rgb)


def first_estimating_mode(res: ResultData) -> str | None:
    """The first of a result's modes that estimates the biases (None when none does)."""
    return next((m.name for m in res.est.modes if m.estimates_bias), None)


def plot_bias(res: ResultData, path, mode: str | None = None, run: int = 0, dpi: int = SNAPSHOT_DPI) -> None:
    """Range bias (m) and azimuth bias (mrad) of every sensor in one run: the truth, a mode's
    estimate and its +-2 sigma band (one legend entry), over the window. ``mode``: an
    estimating mode (default the first); with none, the truth alone and a line saying so."""
    mode = mode or first_estimating_mode(res)
    sensors = res.sensor_names
    fig, axes = _figure(len(sensors), 2, (9, 2.3 * len(sensors) + 0.6), dpi, sharex=True)
    m = window_mask(res.times_s, *res.window())
    colour = mode_style(mode).mpl if mode else (0.4, 0.4, 0.4)
    for s, sensor in enumerate(sensors):
        for c, (component, scale, unit) in enumerate((("range_m", 1.0, "m"), ("azimuth_rad", 1e3, "mrad"))):
            ax = axes[s, c]
            if mode is not None:
                t, true, est, sigma = res.bias_series(mode, sensor, component, run)
            else:
                t, true, est, sigma = res.bias_series(res.mode_names[0], sensor, component, run)
            t, true, est, sigma = t[m], true[m] * scale, est[m] * scale, sigma[m] * scale
            ax.plot(t, true, color="black", lw=1.2, label="truth")
            if mode is not None:
                ax.fill_between(t, est - 2 * sigma, est + 2 * sigma, color=colour, alpha=0.2, lw=0,
                                label="estimate ± 2σ (the filter's claim)")
                ax.plot(t, est, color=colour, lw=1.2, label=f"estimate, {mode}")
            ax.set_title(f"{sensor}: {component.split('_')[0]} bias", fontsize=9)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("Time (s)")
    axes[0, 0].legend(fontsize=8, loc="best")
    what = f"mode {mode}" if mode else "no mode estimates the biases: truth only"
    fig.suptitle(f"Sensor biases, run {run} -- {what}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)


def _shade_band(ax, t, lo, hi, colour, label):
    ax.fill_between(t, lo, hi, color=colour, alpha=0.15, lw=0, label=label, step="mid")


NO_DATA = "no data: every value is NaN (a recorded mission has no truth to measure the NEES against)"
"""What a NEES panel says in place of its curves when none of them holds a value."""


def _has_positive_data(ax) -> bool:
    """Whether any line of ``ax`` holds a finite value > 0 (a log scale needs one)."""
    for line in ax.lines:
        y = np.asarray(line.get_ydata(), dtype=float)
        if np.any(np.isfinite(y) & (y > 0)):
            return True
    return False


def plot_nees(res: ResultData, path, dpi: int = SNAPSHOT_DPI) -> None:
    """The run-averaged NEES over the window, log scale, with the 95 % chi-square bands shaded
    (one legend entry each): top, every mode's mover tracks in their road state (s, s_dot,
    2 dof; ``Results.track_nees_frame``); below, one panel per sensor, every estimating mode's
    bias filter at that sensor's dwells (5 dof; ``Results.nees_frame``). Above the band the
    filter claims more than it knows."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    sensors = res.sensor_names
    fig, axes = _figure(1 + len(sensors), 1, (9, 2.4 * (1 + len(sensors)) + 0.4), dpi, sharex=True)
    axes = axes[:, 0]
    start, end = res.window()
    tn = res.track_nees_frame()
    tn = tn[(tn["state"] == "s, s_dot") & (tn["time_s"] >= start) & (tn["time_s"] <= end)]
    banded = False
    for mode, part in tn.groupby("mode", sort=False):
        style = mode_style(mode)
        first = tn[tn["mode"] == tn["mode"].iloc[0]]
        same_band = np.allclose(part["band_lo"].to_numpy(), first["band_lo"].to_numpy(), equal_nan=True)
        if not same_band or not banded:
            _shade_band(axes[0], part["time_s"], part["band_lo"], part["band_hi"],
                        "grey" if same_band else style.mpl, "_nolegend_" if banded else "95% band")
            banded = True
        axes[0].plot(part["time_s"], part["nees_mean"], color=style.mpl, linestyle=style.line, lw=1.1, label=mode)
    axes[0].set_ylabel("track NEES (2 dof)")
    axes[0].set_title(f"Consistency: NEES averaged over {res.runs} runs (and the movers)", fontsize=11)
    bn = res.nees_frame()
    bn = bn[(bn["time_s"] >= start) & (bn["time_s"] <= end)]
    for s, sensor in enumerate(sensors):
        ax = axes[1 + s]
        part_s = bn[bn["sensor"] == sensor]
        if part_s.empty:
            ax.text(0.5, 0.5, "no mode estimates the biases", transform=ax.transAxes, ha="center", color="grey")
        else:
            _shade_band(ax, part_s["time_s"].unique(), part_s.groupby("time_s", sort=False)["band_lo"].first(),
                        part_s.groupby("time_s", sort=False)["band_hi"].first(), "grey", "95% band")
        for mode, part in part_s.groupby("mode", sort=False):
            style = mode_style(mode)
            ax.plot(part["time_s"], part["nees_mean"], color=style.mpl, linestyle=style.line, lw=1.1, label=mode)
        ax.set_ylabel(f"{sensor}: bias NEES (5 dof)")
    for ax in axes:
        if ax.lines and _has_positive_data(ax):
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.yaxis.set_minor_formatter(NullFormatter())
            ax.legend(fontsize=8, loc="upper left", ncol=3)
        elif ax.lines:  # every value NaN (e.g. a recorded mission: no truth to measure the NEES against)
            ax.text(0.5, 0.5, NO_DATA, transform=ax.transAxes, ha="center", color="grey")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    fig.tight_layout()
    fig.savefig(path)


def static_roles(res: ResultData, mode: str | None) -> list[str]:
    """Each static mover's role in a mode: "surveyed" / "non_surveyed" for the first
    ``fiducials.static_movers_used`` when the mode takes that source, else "unused"."""
    parts = set(res.est.modes[res.mode_names.index(mode)].fiducials) if mode in res.mode_names else set()
    used = res.scenario.fiducials.static_movers_used
    role = "surveyed" if "surveyed" in parts else "non_surveyed" if "non_surveyed" in parts else "unused"
    return [role if j < used else "unused" for j in range(res.world.static_index.size)]


def snapshot_dwell(res: ResultData) -> int:
    """The dwell a map snapshot shows by default: the one nearest the middle of the window."""
    start, end = res.window()
    return int(np.argmin(np.abs(res.times_s - 0.5 * (start + end))))


def _place_labels(ax, points_km: np.ndarray, names, step_km: float, colour="black") -> None:
    """Labels beside points, each moved to the first of a few offsets that keeps it clear of
    the labels and points already placed (greedy; enough for the few names of a scenario)."""
    offsets = np.array([(1, 1), (1, -1.8), (-1, 1), (-1, -1.8), (0, 2.6), (0, -3.2)]) * step_km
    taken: list[np.ndarray] = [p for p in points_km]
    for p, name in zip(points_km, names, strict=True):
        best, best_gap = offsets[0], -1.0
        for off in offsets:
            q = p + off
            gap = min((np.hypot(*(q - t)) for t in taken if not np.allclose(t, p)), default=np.inf)
            if gap > best_gap + 1e-9:
                best, best_gap = off, gap
            if gap > 2.5 * step_km:
                break
        q = p + best
        taken.append(q)
        ax.text(q[0], q[1], name, fontsize=7, color=colour, ha="left" if best[0] >= 0 else "right", va="center")


def _theatre_panel(ax, res: ResultData, k: int) -> None:
    """Sensors' ground tracks over the run (grey in a turn, where they report nothing), each
    aircraft at dwell k with an arrow along its flight, its line of sight to the region
    centre, and the terrain square."""
    pos, turn = res.sensor_positions()
    half_km = res.scenario.terrain.extent_m / 2000.0
    for s, sensor in enumerate(res.sensor_names):
        colour = _rgb01(SENSOR_RGB[s % len(SENSOR_RGB)])
        en = pos[:, s, :2] / 1000.0
        leg = np.where(turn[:, s, None], np.nan, en)
        ax.plot(en[:, 0], en[:, 1], color="0.75", lw=1.0)
        ax.plot(leg[:, 0], leg[:, 1], color=colour, lw=1.6, label=f"{sensor} ground track")
        d = en[min(k + 1, len(en) - 1)] - en[max(k - 1, 0)]
        d = d / max(np.hypot(*d), 1e-9) * 8.0
        ax.plot([en[k, 0], 0.0], [en[k, 1], 0.0], color=colour, lw=0.8, linestyle="--")
        ax.annotate("", xy=en[k] + d, xytext=en[k], arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.5})
        ax.plot(*en[k], marker="o", color=colour, ms=6)
        ax.text(en[k, 0], en[k, 1] + 4, sensor, fontsize=8, color=colour, ha="center")
    ax.add_patch(_square(half_km, "terrain / region"))
    ax.plot([], [], color="0.75", lw=1.0, label="in a turn (no reports)")
    ax.plot([], [], color="0.3", lw=0.8, linestyle="--", label="line of sight at the snapshot")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Theatre: sensors (arrow: direction of flight)", fontsize=10)
    ax.set_xlabel("East (km)")
    ax.set_ylabel("North (km)")
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)


def _square(half_km: float, label: str):
    from matplotlib.patches import Rectangle

    return Rectangle((-half_km, -half_km), 2 * half_km, 2 * half_km, fill=False, edgecolor="0.2", lw=1.0,
                     linestyle="-", label=label)


def _region_panel(ax, res: ResultData, k: int, mode: str | None) -> None:
    """The region at dwell k: terrain square, true paths of the movers over the run, static
    movers by role in ``mode``, the movers' true positions, the sensors' lines of sight."""
    w, scn = res.world, res.scenario
    half_km = scn.terrain.extent_m / 2000.0
    ax.add_patch(_square(half_km, "terrain extent"))
    pos, _ = res.sensor_positions()
    for s in range(len(res.sensor_names)):
        u = pos[k, s, :2] / max(np.hypot(*pos[k, s, :2]), 1e-9)
        ax.plot([0, 1.3 * half_km * u[0]], [0, 1.3 * half_km * u[1]], color=_rgb01(SENSOR_RGB[s % len(SENSOR_RGB)]),
                lw=0.8, linestyle="--", label=f"line of sight, {res.sensor_names[s]}")
    t_run = np.linspace(scn.time.track_start_s, scn.time.end_s, 300)
    for i, p in enumerate(w.paths):
        path_km = p.sample(t_run)[0] / 1000.0
        ax.plot(path_km[:, 0], path_km[:, 1], color="0.45", lw=1.0, label="_nolegend_" if i else "movers' true paths")
    roles = static_roles(res, mode)
    st = w.truth_en_m[k, w.static_index] / 1000.0
    for role in ("surveyed", "non_surveyed", "unused"):
        sel = [j for j, r in enumerate(roles) if r == role]
        if sel:
            ax.scatter(st[sel, 0], st[sel, 1], marker="D", s=30, color=_rgb01(ROLE_RGB[role]), edgecolor="black",
                       lw=0.5, zorder=3, label=f"static mover, {role.replace('_', '-')}"
                       + ("" if role == "unused" else " fiducial"))
    mv = w.truth_en_m[k, w.mover_index] / 1000.0
    ax.scatter(mv[:, 0], mv[:, 1], marker="o", s=28, color="black", zorder=4,
               label=f"moving target at t = {res.times_s[k]:g} s")
    names = [w.target_names[j] for j in w.static_index] + [w.target_names[j] for j in w.mover_index]
    _place_labels(ax, np.vstack([st, mv]), names, step_km=0.035 * 2 * half_km)
    ax.set_xlim(-1.05 * half_km, 1.05 * half_km)
    ax.set_ylim(-1.05 * half_km, 1.05 * half_km)
    ax.set_aspect("equal")
    role_of = f"roles in {mode}" if mode else "no mode uses fiducials"
    ax.set_title(f"Region at t = {res.times_s[k]:g} s ({role_of})", fontsize=10)
    ax.set_xlabel("East (km)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.3)


def plot_map(res: ResultData, path, mode: str | None = None, k: int | None = None, dpi: int = SNAPSHOT_DPI) -> None:
    """A plan view of the scenario at dwell k (default ``snapshot_dwell``), region frame, km:
    left the theatre (sensors' ground tracks, where they are and fly, lines of sight), right
    the region (roads as the movers' true paths, static movers by role in ``mode`` -- default
    the first estimating mode --, the movers' true positions). PNG to a path or file object."""
    mode = mode if mode is not None else first_estimating_mode(res)
    k = snapshot_dwell(res) if k is None else int(k)
    fig, axes = _figure(1, 2, (13.5, 5.6), dpi)
    left, right = axes[0]
    _theatre_panel(left, res, k)
    _region_panel(right, res, k, mode)
    fig.tight_layout()
    fig.savefig(path)
