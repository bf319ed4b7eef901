"""The report's NEES figure of a result without truth (a recorded mission): every NEES value is
NaN, so a log scale has nothing to scale. The panel says ``NO_DATA`` instead of raising
(``api.write_report`` on a recorded result failed there: "Data cannot be log-scaled")."""
import io

import numpy as np
import pytest

from core import api
from core.evaluation import plots


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The oracle estimation on a short exported run of the paper scenario (its NEES: all NaN)."""
    scn = api.with_overrides(api.load_scenario(api.DEFAULT_SCENARIO), **{"time.end_s": 500})
    path, _ = api.export_4607(scn, 3, tmp_path_factory.mktemp("rec") / "short.4607")
    return api.run_recorded(api.load_dwells([path], scn), association="oracle")


def _figures(monkeypatch) -> list:
    made = []
    real = plots._figure

    def keep(*args, **kwargs):
        fig, axes = real(*args, **kwargs)
        made.append(fig)
        return fig, axes

    monkeypatch.setattr(plots, "_figure", keep)
    return made


def test_an_all_nan_nees_panel_says_no_data_on_a_linear_scale(recorded, monkeypatch):
    assert recorded.track_nees_frame()["nees_mean"].isna().all()  # the premise: no truth, no NEES
    made = _figures(monkeypatch)
    buf = io.BytesIO()
    plots.plot_nees(recorded, buf)
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"
    track_panel = made[0].axes[0]
    assert track_panel.get_yscale() == "linear"
    assert plots.NO_DATA in [t.get_text() for t in track_panel.texts]


def test_the_report_of_a_recorded_result_is_written(recorded):
    buf = io.BytesIO()
    assert api.write_report(recorded, buf) == len(buf.getvalue()) > 0
    assert buf.getvalue().lstrip().lower().startswith(b"<!doctype html")


def test_a_panel_with_one_positive_value_is_log_scaled(monkeypatch):
    """The rule itself, on lines drawn by hand: NaN, zero and negative values do not count."""
    fig, axes = plots._figure(1, 1, (3, 2), 50)
    ax = axes[0, 0]
    ax.plot([0.0, 1.0, 2.0], [np.nan, 0.0, -1.0])
    assert not plots._has_positive_data(ax)
    ax.plot([0.0, 1.0], [np.nan, 3.0])
    assert plots._has_positive_data(ax)
