"""Numerical safety (issue 9, item 4): no NaN results with exit status 0.

1. The [noise] sigmas have floors (core/scenario/schema.py, ``NoiseSpec``): just below one the
   scenario is refused with a one-line error naming the key; at the floors every result is
   finite and the estimating modes stay sane. The floors come from this measurement on
   scenarios/paper_eds1.toml (oracle, seed 1, one sigma scanned, the others at the paper's
   6 m / 2 mrad / 2 m/s; RMS HTLE over all movers, m; ``python -m tests.test_numerical_safety``
   repeats it, the validation bypassed)::

       range_sigma_m   finite  surveyed  non_surveyed  tracks  bias_comp   (20 runs)
       6 (paper)       yes       2.79        6.05        5.07     6.18
       0.2 (floor)     yes       1.19        6.75        4.34     5.69
       0.07            yes       1.27        7.45        5.48     5.68
       0.05            yes       1.28       21.1         6.04     5.68
       0.02            yes       1.30       19.6      1321        5.68
       0.01            yes       1.30       19.7      1952        5.68
       1e-6 (2 runs)   NO (NaN tracks and bias estimates from t = 103.5 s)

       azimuth_sigma_mrad
       2 (paper)       yes       2.79        6.05        5.07     6.18
       0.3 (floor)     yes       2.79        6.73        4.95     6.19
       0.2             yes       2.86        8.75        5.00     6.19
       0.1             yes       4.07       17.4         6.48     6.19
       0.07            yes       6.47       29.2         9.30     6.19
       0.01            yes      39.1       206          67.1      6.19
       1e-4            yes    5470        6215        7932        6.19
       1e-10 (3 runs)  NO (intermittently)

       range_rate_sigma_mps: finite and sane from 2 down to 1e-12 (3 runs; surveyed 0.73,
       bias_comp 2.30 at 1e-12); with gnn / mht on paper_eds1_clutter.toml (4 runs) confirmed
       false tracks per dwell grow from 0 at 0.1 to ~0.3 at 0.01 and ~1 at 0.001.
       all three at 1e-6: NaN (3 runs); at 1e-7: NaN from t = 102 s (the issue's report).

   At the floors together (10 runs): surveyed 0.76, non_surveyed 5.61, tracks 3.18,
   bias_comp 3.64, no_bias 0.07. Bias sigmas of 1e-12 and 0 and correlation times of 1e-6 s
   and 1e6 s stayed finite at the paper noise and at the floors (3 runs each): no BiasSpec
   change needed for finiteness.

2. A target that never had a track reports ``tracked_share`` 0 and an empty ``rms_htle_m``,
   without a RuntimeWarning, and the written tables hold no inf and NaN only where README's
   table of ``run`` outputs says a value is empty.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from core import api
from core.evaluation.metrics import nanmax, nanmean
from core.scenario import NoiseSpec, ScenarioError, key_spec

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_eds1.toml"

# The floors in file units; the values are NoiseSpec's lower bounds (measured: module docstring).
FLOORS = {"noise.range_sigma_m": 0.2, "noise.azimuth_sigma_mrad": 0.3, "noise.range_rate_sigma_mps": 0.01}

# Where README's table of `run` outputs says a value may be empty (NaN in pandas).
MAY_BE_EMPTY = {
    "summary.csv": {"rms_htle_m", "rms_htle_lo_m", "rms_htle_hi_m", "track_purity", "gospa_m", "ospa_m",
                    "identity_switches", "false_tracks", "missed_share", "fiducials_from_false_tracks",
                    "dropped_tracks", "pcrlb_m", "track_nees_in_band", "track_position_nees_in_band",
                    "bias_nees_in_band"},
    "htle.csv": {"htle_rms_m", "pcrlb_m"},
    "track_nees.csv": {"nees_mean", "band_lo", "band_hi"},
    "measurements.csv": {"target_lat_deg", "target_lon_deg", "target_alt_m", "bias_x_m", "bias_y_m", "bias_z_m",
                         "bias_range_m", "bias_azimuth_rad"},  # false reports: no truth
    "tracks.csv": set(),
    "biases.csv": set(),
    "bias_nees.csv": {"nees_mean", "nis_mean", "nis_dof", "nis_band_lo", "nis_band_hi"},
    "track_quality.csv": {"rms_htle_m", "max_htle_m"},
}


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(PAPER)


def _finite_results(res) -> None:
    est = res.est
    assert np.isfinite(est.track_en[est.track_valid]).all()  # gnn / mht: NaN where no track is assigned
    for name in ("bias_est", "bias_sigma", "bias_P"):
        assert np.isfinite(getattr(est, name)).all(), name
    s = res.summary()
    assert np.isfinite(s["rms_htle_m"]).all() and np.isfinite(s["tracked_share"]).all()


def _check_written_tables(res, out: Path) -> dict:
    """Write, read back: no inf anywhere, NaN only in the columns that may be empty."""
    res.write(out)
    frames = {}
    for name, may in MAY_BE_EMPTY.items():
        df = pd.read_csv(out / name)
        num = df.select_dtypes("number")
        assert not np.isinf(num.to_numpy()).any(), name
        empty = {c for c in num.columns if num[c].isna().any()}
        assert empty <= may, (name, empty - may)
        frames[name] = df
    return frames


# ------------------------------------------------------------------ 1. the noise floors


@pytest.mark.parametrize("key, floor", FLOORS.items())
def test_a_sigma_just_below_its_floor_is_refused_in_one_line_naming_the_key(paper, key, floor):
    """The floor is NoiseSpec's lower bound: the largest float below it is refused, through
    overrides, in a file, and as an SI value given to the dataclass."""
    spec = key_spec(key)
    assert spec.lo == floor and not spec.lo_open
    below = math.nextafter(floor, 0.0)
    with pytest.raises(ScenarioError) as exc:
        api.with_overrides(paper, **{key: below})
    msg = str(exc.value)
    assert len(msg.splitlines()) == 1 and key in msg and f"must be >= {floor:g}" in msg
    assert exc.value.key == key
    text = PAPER.read_text()
    name = key.split(".")[1]
    line = next(ln for ln in text.splitlines() if ln.startswith(f"{name} = "))
    bad = text.replace(line, f"{name} = {below!r}", 1)  # the first: [noise] comes before [bias]
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        api.parse_scenario_text(bad, "bad.toml")
    field = next(f.name for f in dataclasses.fields(NoiseSpec) if f.metadata["toml"].key == name)
    with pytest.raises(ScenarioError, match=f"NoiseSpec.{field}"):
        dataclasses.replace(paper.noise, **{field: below * spec.factor})


@pytest.mark.parametrize("over", [{k: v} for k, v in FLOORS.items()] + [FLOORS],
                         ids=["range", "azimuth", "rate", "all"])
def test_sigmas_at_their_floors_give_finite_and_sane_results(paper, over):
    """At the floors (one at a time, and all three) everything is finite, no RuntimeWarning,
    and surveyed stays below bias_comp (measured, module docstring: surveyed 1.19 / 2.79 /
    0.74 m against bias_comp 5.69 / 6.19 / 2.30; all three: 0.76 against 3.64)."""
    scn = api.with_overrides(paper, **over)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = api.run(scn, runs=2, seed=1)
        _finite_results(res)
        s = res.summary().set_index(["mode", "target"])["rms_htle_m"]
    assert s["surveyed", "all_movers"] < s["bias_comp", "all_movers"]
    assert s["no_bias", "all_movers"] < 3.0  # paper noise: 2.4 m; smaller noise, smaller errors
    assert res.notes() == []


@pytest.mark.slow
@pytest.mark.parametrize("association", ["gnn", "mht"])
def test_the_trackers_at_the_floors_stay_finite(association):
    """gnn / mht on the clutter file with every sigma at its floor: finite, every mover tracked
    (measured with 2 runs: RMS HTLE 0.05-9 m, missed share 0)."""
    scn = api.with_overrides(api.load_scenario(ROOT / "scenarios" / "paper_eds1_clutter.toml"),
                             **FLOORS, **{"tracker.association": association})
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = api.run(scn, modes="no_bias,surveyed", runs=1, seed=1)
        _finite_results(res)
        assert (res.summary()["tracked_share"] > 0.95).all()


@pytest.mark.parametrize("over", [
    {"bias.range_sigma_m": 1e-12, "bias.azimuth_sigma_mrad": 1e-12, "bias.platform_sigma_m": 1e-12},
    {"bias.range_tau_s": 1e-6, "bias.azimuth_tau_s": 1e-6, "bias.platform_tau_s": 1e-6},
    {"bias.range_tau_s": 1e6, "bias.azimuth_tau_s": 1e6, "bias.platform_tau_s": 1e6},
], ids=["bias_sigma=1e-12", "tau=1e-6", "tau=1e6"])
def test_tiny_and_huge_bias_parameters_at_the_noise_floors_stay_finite(paper, over):
    """Bias sigmas of 1e-12 and correlation times of 1e-6 s and 1e6 s, with the noise at its
    floors: finite (measured with 3 runs, module docstring)."""
    scn = api.with_overrides(paper, **over, **FLOORS)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        _finite_results(api.run(scn, runs=1, seed=1))


def test_a_nan_position_gives_nan_not_a_wild_read(paper):
    """Below the floors a NaN state reached the compiled terrain and road look-ups, where
    int(NaN) is INT64_MIN: an out-of-bounds read, and the scan segfaulted once at range
    1e-6 m. Now a NaN point gives a NaN terrain point and a NaN road row."""
    from core.estimation.parameters import road_table
    from core.kernels import steps as kernels

    world = api.prepare(paper)
    f = world.frame
    X, lla, J = np.empty(3), np.empty(3), np.empty((3, 2))
    with np.errstate(invalid="ignore"):  # NaN in, NaN out: numpy's "invalid value" is expected here
        kernels.ground_point(np.array([np.nan, 0.0]), *f.kernel_arrays, X, lla, J)
    assert np.isnan(X).all()
    kernels.ground_point(np.array([100.0, -50.0]), *f.kernel_arrays, X, lla, J)
    assert np.allclose(X, f.ground(np.array([100.0, -50.0]))[0], rtol=0, atol=1e-6)
    t = road_table(world)
    row = np.zeros(13)
    kernels._road_lerp(*t.kernel_arrays, 0, np.nan, row)
    assert np.isnan(row).all()
    kernels._road_lerp(*t.kernel_arrays, 0, 10.0, row)
    assert np.isfinite(row).all()


def test_nanmean_and_nanmax_are_numpys_without_the_warning():
    """metrics.nanmean / nanmax give np.nanmean / np.nanmax's numbers (bit for bit) where
    there is something to average, NaN without a warning where there is not."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(40, 3, 5))
    a[a < -0.5] = np.nan
    a[:, 1, 2] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref_mean, ref_max = np.nanmean(a, axis=0), np.nanmax(a, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.array_equal(nanmean(a, axis=0), ref_mean, equal_nan=True)
        assert np.array_equal(nanmax(a, axis=0), ref_max, equal_nan=True)
        assert np.isnan(nanmean([])) and np.isnan(nanmean(np.full(4, np.nan)))
        assert nanmean(np.zeros((0, 3)), axis=0).shape == (3,) and np.isnan(nanmax(np.zeros((0, 3)), axis=0)).all()
        assert nanmean([1.0, np.nan, 3.0]) == 2.0 and np.ndim(nanmean([1.0])) == 0


# ------------------------------------------------------------------ 2. targets never tracked

# The case: a stopped target on a tiny road, Pd 1e-9 (no mover is ever reported),
# MDV 20 m/s, gnn with one track and a 1e-12 gate.
NEVER = {"detection.probability": 1e-9, "detection.mdv_mps": 20.0, "tracker.association": "gnn",
         "tracker.max_tracks": 1, "tracker.gate_probability": 1e-12,
         "targets[0].legs": [{"length_km": 1e-3, "speed_mps": 0.0, "turn_deg": 0.0}]}


def test_targets_never_tracked_have_tracked_share_0_an_empty_rms_and_no_warning(paper, tmp_path):
    """No mover is ever reported (Pd 1e-9), so none is tracked: tracked_share 0 and an empty
    rms_htle_m on every row, one note per target, no RuntimeWarning anywhere in the summary,
    the tables or write, and finite tables apart from the documented empty values."""
    scn = api.with_overrides(paper, **NEVER)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = api.run(scn, modes="no_bias,surveyed", runs=2, seed=1)
        warnings.simplefilter("error")
        s = res.summary()
        assert (s["tracked_share"] == 0.0).all() and s["rms_htle_m"].isna().all()
        movers = ["target-1", "target-2", "target-3"]
        assert res.untracked() == [(m, t) for m in ("no_bias", "surveyed") for t in movers]
        notes = [n for n in res.notes() if "never tracked" in n]  # max_tracks = 1 also drops tracks: a note
        assert [n.split(":")[0] for n in notes] == movers
        assert all(len(n.splitlines()) == 1 and "never tracked" in n and "any mode" in n for n in notes)
        for mode in res.mode_names:
            assert math.isnan(res.mean_rms_htle(mode)) and res.tracked_share(mode) == 0.0
            res.bias_nees(mode)
        frames = _check_written_tables(res, tmp_path)
    agg = frames["summary.csv"]["target"] == "all_movers"
    assert (frames["summary.csv"].loc[agg, "missed_share"] == 1.0).all()
    header, first = (tmp_path / "summary.csv").read_text().splitlines()[:2]
    assert header.endswith(",tracked_share") and first.startswith("no_bias,target-1,,,,")  # rms and interval empty
    assert ",2,gnn," in first
    assert frames["htle.csv"]["htle_rms_m"].isna().all()
    assert frames["track_quality.csv"]["rms_htle_m"].isna().all() and not frames["track_quality.csv"]["lost"].any()


def test_one_target_never_tracked_by_the_oracle(paper, tmp_path):
    """target-1 parked on a 1 m road is always below the MDV: never reported, never tracked.
    Its rows say so (tracked_share 0, rms empty); the others are tracked throughout, and
    all_movers' tracked_share is 2/3 = 1 - missed_share, its RMS over the two tracked movers."""
    scn = api.with_overrides(paper, **{"targets[0].legs": NEVER["targets[0].legs"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = api.run(scn, modes="no_bias,surveyed", runs=2, seed=1)
        warnings.simplefilter("error")
        s = res.summary().set_index(["mode", "target"])
        frames = _check_written_tables(res, tmp_path)
        notes = res.notes()
    for mode in ("no_bias", "surveyed"):
        assert s.loc[(mode, "target-1"), "tracked_share"] == 0.0 and np.isnan(s.loc[(mode, "target-1"), "rms_htle_m"])
        for t in ("target-2", "target-3"):
            assert s.loc[(mode, t), "tracked_share"] == 1.0 and 0.0 < s.loc[(mode, t), "rms_htle_m"] < 10.0
        agg = s.loc[(mode, "all_movers")]
        assert agg["tracked_share"] == pytest.approx(2 / 3) == 1.0 - agg["missed_share"]
        assert 0.0 < agg["rms_htle_m"] < 10.0
    assert res.untracked() == [("no_bias", "target-1"), ("surveyed", "target-1")]
    assert len(notes) == 1 and notes[0].startswith("target-1: never tracked in the window 400-1400 s (2 runs")
    assert set(frames["tracks.csv"]["target"]) >= {"target-2", "target-3"}


def test_a_window_without_a_dwell_gives_empty_averages_a_note_and_no_warning(paper, tmp_path):
    """The dwells fall every 1.5 s (sensor-1 at multiples of 3 s, sensor-2 1.5 s later): a
    window of 400.6-400.9 s holds none. The time averages are empty, without a warning."""
    scn = api.with_overrides(paper, **{"time.start_s": 400.6, "time.end_s": 400.9})
    res = api.run(scn, modes="no_bias,surveyed", runs=1, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = res.summary()
        assert s["rms_htle_m"].isna().all() and s["tracked_share"].isna().all()
        assert res.untracked() == []
        assert res.notes() == ["the window 400.6-400.9 s holds no dwell: the summary's time averages are empty"]
        res.write(tmp_path)


# ------------------------------------------------------------------ the measurement


def unchecked_noise(scn, **sigmas):
    """The scenario with [noise] sigmas (file units: range_sigma_m, azimuth_sigma_mrad,
    range_rate_sigma_mps) set without validation, to measure below the floors."""
    noise = copy.copy(scn.noise)
    for f in dataclasses.fields(NoiseSpec):
        spec = f.metadata["toml"]
        if spec.key in sigmas:
            object.__setattr__(noise, f.name, float(sigmas.pop(spec.key)) * spec.factor)
    if sigmas:
        raise KeyError(", ".join(sigmas))
    return dataclasses.replace(scn, noise=noise)


def scan(runs: int = 20, seed: int = 1, scenario=PAPER) -> None:
    """Print finiteness and all_movers RMS HTLE per mode for each sigma scanned down from 5
    (5, 2, 1 per decade, and the points quoted in the module docstring) with the others at
    the file's values, then all three together. 20 runs take about 2 minutes."""
    scn0 = api.load_scenario(scenario)
    values = sorted({round(v * 10.0**e, 12) for e in range(0, -8, -1) for v in (5.0, 2.0, 1.0)}
                    | {0.3, 0.15, 0.07}, reverse=True)  # the floors and the points quoted above
    keys = ("range_sigma_m", "azimuth_sigma_mrad", "range_rate_sigma_mps")
    for key in keys + ("all",):
        for x in values:
            scn = unchecked_noise(scn0, **({k: x for k in keys} if key == "all" else {key: x}))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = api.run(scn, runs=runs, seed=seed)
                s = res.summary()
            est = res.est
            ok = all(np.isfinite(getattr(est, n)).all() for n in ("track_en", "bias_est", "bias_sigma"))
            ok = ok and bool(np.isfinite(s["rms_htle_m"]).all())
            agg = s[s["target"] == "all_movers"].set_index("mode")["rms_htle_m"]
            print(f"{key:22s} {x:8.2g}  finite={'yes' if ok else 'NO ':3s}  "
                  + "  ".join(f"{m} {agg[m]:9.2f}" for m in agg.index), flush=True)


if __name__ == "__main__":  # python -m tests.test_numerical_safety [runs]
    scan(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
