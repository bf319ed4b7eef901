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
    from core.evaluation.results import Results


def plot_htle(res: Results, path, target: str = "target-3") -> None:
    """HTLE against time, one curve per mode, in the manner of Figure 4 (PNG, to a path or file
    object); the aggregate of the reported targets for a name that is not a target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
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
    plt.close(fig)
