"""Recorded missions through ``gmti-bias run --dwells`` and ``api.load_dwells``/``run_recorded``.

Where the expected values come from:
- a file written by the independent ``stanag4607`` package's encoder (DwellSegment / TargetReport
  from raw field bytes, as tests/io/test_stanag4607.py builds them), holding a simulated run of the
  paper scenario with clutter (what our exporter would send, but encoded by hand from the
  standard's field definitions): it must import, and estimate with the gnn tracker, without error;
- refusals: each a one line naming the file, the field and what is allowed (exit 2 on the CLI).
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from core import api
from core.commands import cli
from core.io import DwellFileError
from core.io.export import export_platforms
from core.simulation import simulate

ROOT = Path(__file__).resolve().parents[2]
CLUTTER = ROOT / "scenarios" / "paper_eds1_clutter.toml"


@pytest.fixture(scope="module")
def paper():
    return api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def exported(paper, tmp_path_factory):
    return api.export_4607(paper, 5, tmp_path_factory.mktemp("export") / "paper.4607")


def _independent_file(scn, seed: int, max_dwells: int) -> bytes:
    """The first ``max_dwells`` dwells of every sensor of run 0, encoded by ``stanag4607``."""
    stanag4607 = pytest.importorskip("stanag4607")
    world = api.prepare(scn)
    platforms = export_platforms(world, simulate(world, scn, 1, np.random.default_rng(seed)), scn)
    mission = stanag4607.MissionSegment(b"REC".ljust(12), b"FLT".ljust(12), 0, b"CFG".ljust(10), 2026, 1, 1)
    sa32 = lambda rad: struct.pack(">i", int(round(rad / (np.pi / 2**32))))  # noqa: E731
    ba32 = lambda rad: struct.pack(">I", int(round(rad / (2 * np.pi / 2**32))) % 2**32)  # noqa: E731
    data = b""
    for p in platforms:
        data += _packet(stanag4607, p.platform_id.encode(), 0, [mission.to_segment()])
    for k in range(max_dwells):
        for j, p in enumerate(platforms):
            d, reports = p.dwells.take(slice(k, k + 1)), p.reports_of(k)
            dwell_fields = {2: struct.pack(">H", k), 3: struct.pack(">H", 0), 4: b"\x01",
                            5: struct.pack(">H", len(reports)),
                            6: struct.pack(">I", int(round((d.time_s[0] % 86400.0) * 1000))),
                            7: sa32(d.sensor_lat_rad[0]), 8: ba32(d.sensor_lon_rad[0]),
                            9: struct.pack(">i", int(round(d.sensor_height_m[0] * 100))),
                            15: struct.pack(">H", int(round(d.sensor_track_rad[0] / (2 * np.pi / 2**16))) % 2**16),
                            16: struct.pack(">I", int(round(d.sensor_speed_mps[0] * 1000))),
                            17: struct.pack(">b", 0), 24: sa32(scn.region.center_lat_rad),
                            25: ba32(scn.region.center_lon_rad), 26: struct.pack(">H", 0), 27: struct.pack(">H", 0)}
            target_fields = (1, 2, 3, 6, 7, 16, 17)
            m = stanag4607.DwellExistenceMask(sum(1 << (65 - f) for f in dwell_fields)
                                              + sum(1 << (34 - f) for f in target_fields))
            targets = []
            for i in range(len(reports)):
                values = {1: struct.pack(">H", i), 2: sa32(reports.lat_rad[i]), 3: ba32(reports.lon_rad[i]),
                          6: struct.pack(">h", int(round(reports.height_m[i]))),
                          7: struct.pack(">h", int(round(reports.radial_velocity_mps[i] * 100))), 16: b"\x01",
                          17: struct.pack(">I", int(reports.truth_tag_entity[i]))}
                targets.append(stanag4607.TargetReport(m, tuple(values[f] for f in m.present_target_fields)))
            seg = stanag4607.DwellSegment(m, tuple(dwell_fields[f] for f in m.present_dwell_fields), tuple(targets))
            data += _packet(stanag4607, p.platform_id.encode(), 21 + j, [seg.to_segment()])
    return data


def _packet(stanag4607, platform_id: bytes, job_id: int, segments) -> bytes:
    body = sum(len(s.to_bytes()) for s in segments)
    header = stanag4607.PacketHeader(b"30", 32 + body, b"XN", 5, b"XN", 0, 129, platform_id.ljust(10), 1, job_id)
    return stanag4607.Packet(header, tuple(segments)).to_bytes()


def test_a_file_from_an_independent_writer_imports_and_estimates_with_the_tracker(tmp_path, capsys):
    scn = api.load_scenario(CLUTTER)
    path = tmp_path / "independent.4607"
    path.write_bytes(_independent_file(scn, seed=7, max_dwells=120))
    mission = api.load_dwells([path], scn)
    assert mission.world.sensor_names == ("sensor-1", "sensor-2") and mission.world.dwell_t_s.size == 240
    assert mission.unlabelled_reports > 0 and mission.labelled_reports > 0  # clutter (entity 0) and targets
    # no job definition and no report sigmas: the scenario's [noise] stays
    assert mission.scenario.noise == scn.noise
    assert cli.main(["run", "--scenario", str(CLUTTER), "--dwells", str(path), "--association", "gnn",
                     "--modes", "non_surveyed,tracks", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "non_surveyed  sensor-1" in out and "note: recorded data: 2 platforms" in out
    assert (tmp_path / "out" / "biases.csv").exists() and (tmp_path / "out" / "observability.csv").exists()


def test_export_and_run_on_the_command_line(tmp_path, capsys):
    f = tmp_path / "m.4607"
    assert cli.main(["export-4607", "--seed", "2", "--set", "time.end_s=500", "--out", str(f)]) == 0
    assert f.exists() and (tmp_path / "m.4607.survey.toml").exists()
    assert cli.main(["run", "--dwells", str(f), "--survey", str(tmp_path / "m.4607.survey.toml"), "--association",
                     "oracle", "--out", str(tmp_path / "o"), "--outputs", "summary,biases"]) == 0
    out = capsys.readouterr().out
    for mode in ("surveyed", "non_surveyed", "tracks"):  # the default modes: the paper's but no_bias
        assert f"{mode}  sensor-2" in out
    assert "no_bias" in out and "no_bias  sensor" not in out  # named in the note, not run


def test_without_a_survey_the_default_modes_leave_out_surveyed(paper, exported):
    res = api.run_recorded(api.load_dwells([exported[0]], paper), association="oracle")
    assert res.mode_names == ("bias_comp", "non_surveyed", "tracks")


@pytest.mark.parametrize("modes, needle", [
    ("no_bias", "mode no_bias: needs the measurements without bias"),
    ("surveyed", "mode surveyed: needs a surveyed point (--survey)"),
])
def test_modes_that_need_what_the_recording_lacks_are_refused(paper, exported, modes, needle):
    with pytest.raises(ValueError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        api.run_recorded(api.load_dwells([exported[0]], paper), modes)


def test_data_outside_the_scenario_s_terrain_are_refused_naming_the_file_and_the_distance(tmp_path, capsys):
    f = tmp_path / "north.4607"
    assert cli.main(["export-4607", "--set", "region.center_lat_deg=36.0", "--set", "time.start_s=200",
                     "--set", "time.end_s=300", "--out", str(f)]) == 0
    capsys.readouterr()
    assert cli.main(["run", "--dwells", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"gmti-bias: error: {f}: packet ")
    assert "D32.2/D32.3 report location" in err and "km from the centre of scenario 'paper_eds1'" in err


@pytest.mark.parametrize("text, needle", [
    ('[[points]]\nname = "nowhere"\nlat_deg = 35.6\nlon_deg = -117.6\n', "points[0].name = nowhere: a static mover's"),
    ('[[points]]\ntruth_tag = 1\nlat_deg = 95.0\nlon_deg = -117.6\n',
     "points[0].lat_deg = 95.0: a number in [-90, 90]"),
    ('[[points]]\ntruth_tag = 1\nlat_deg = 35.6\nlon_deg = -117.6\ncolour = 3\n', "points[0].colour = a key"),
    ('[[points]]\ntruth_tag = 8\nlat_deg = 35.6\nlon_deg = -117.6\n', "points[0].truth_tag = 8: the truth tag"),
    ('[[points]]\ntruth_tag = 1\nlat_deg = 40.0\nlon_deg = -117.6\n', "a point on the scenario's terrain grid"),
    ("points = 3 = 4", "TOML = unreadable"),
])
def test_survey_refusals_are_one_line_naming_the_file_and_the_key(paper, exported, tmp_path, text, needle):
    survey = tmp_path / "bad.survey.toml"
    survey.write_text(text)
    with pytest.raises(DwellFileError) as info:
        api.load_dwells([exported[0]], paper, survey=survey)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{survey}: ") and needle in msg, msg


def test_survey_without_dwells_is_a_usage_error(tmp_path, capsys):
    assert cli.main(["run", "--survey", "x.toml", "--out", str(tmp_path / "o")]) == 2
    assert "--survey: needs --dwells" in capsys.readouterr().err
