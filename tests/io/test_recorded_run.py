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


def test_exported_files_pass_the_stanag4607_validators_and_tshark(exported):
    """The exporter's output read by two other readers: the ``stanag4607`` package's Edition-A
    validators find no issue, and Wireshark's dissector (when installed) flags no malformed item
    and counts the dwells and truth tags our reader counts."""
    import shutil
    import subprocess

    stanag4607 = pytest.importorskip("stanag4607")
    data = exported[0].read_bytes()
    decoder = stanag4607.PacketStreamDecoder()
    packets = decoder.feed(data)
    decoder.finish()
    issues, n_dwells = [], 0
    for packet in packets:
        issues += [*stanag4607.validate_packet_header(packet.header), *stanag4607.validate_packet_context(packet)]
        for event in stanag4607.iter_packet_events(packet):
            v = event.value
            if isinstance(v, stanag4607.JobDefinitionSegment):
                issues += stanag4607.validate_job_definition(v)
            elif isinstance(v, stanag4607.MissionSegment):
                issues += stanag4607.validate_mission(v)
            elif isinstance(v, stanag4607.DwellSegment):
                issues += stanag4607.validate_dwell(v)
                n_dwells += 1
    assert not issues, issues[:3]
    ours = read_4607_file(exported[0])
    assert n_dwells == ours.n_dwells
    if shutil.which("tshark") is None:
        return
    out = subprocess.run(["tshark", "-r", str(exported[0]), "-T", "fields", "-E", "separator=;", "-E",
                          "occurrence=a", "-e", "s4607.dwell.rpt.tag.entity", "-e", "_ws.expert"],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    rows = [line.split(";") for line in out.splitlines()]
    assert not any(row[-1] for row in rows), "tshark flagged an expert (malformed) item"
    tags = [int(v) for row in rows if row[0] for v in row[0].split(",")]
    assert sorted(tags) == sorted(np.concatenate([p.reports.truth_tag_entity for p in ours.platforms.values()]))


def read_4607_file(path):
    from core.io import read_4607

    return read_4607(path)


def test_platforms_split_over_files_give_the_mission_of_one_file(paper, exported, tmp_path):
    """Each platform in its own file, and one platform's dwells split in time over two files (given
    in reverse order): the same world and measurements as the one file."""
    from core.io import write_4607

    one = api.load_dwells([exported[0]], paper)
    f = read_4607_file(exported[0])
    a, b = f.platforms["sensor-1"], f.platforms["sensor-2"]
    half = len(b.dwells) // 2
    early = type(b)(b.platform_id, b.missions, b.jobs, b.dwells.take(slice(0, half)),
                    b.reports.take(slice(0, int(b.dwells.report_start[half]))), b.locations)
    late_reports = b.reports.take(slice(int(b.dwells.report_start[half]), None))
    late_table = late_reports.to_table()
    late_table["dwell"] -= half
    late = type(b)(b.platform_id, b.missions, b.jobs, b.dwells.take(slice(half, None)),
                   type(late_reports).from_table(late_table), b.locations)
    paths = [tmp_path / "b_late.4607", tmp_path / "a.4607", tmp_path / "b_early.4607"]
    for path, p in zip(paths, (late, a, early), strict=True):
        write_4607(path, [p])
    split = api.load_dwells(paths, paper)
    assert split.world.sensor_names == ("sensor-2", "sensor-1")  # by first appearance across the files
    order = [1, 0]  # sensor index of the split mission -> the one file's
    np.testing.assert_array_equal(split.world.dwell_t_s, one.world.dwell_t_s)
    np.testing.assert_array_equal(np.array(order)[split.world.dwell_sensor], one.world.dwell_sensor)
    np.testing.assert_array_equal(split.meas.z_biased, one.meas.z_biased)
    np.testing.assert_array_equal(split.meas.detected, one.meas.detected)


def test_report_sigmas_that_differ_from_the_scenario_replace_its_noise_with_a_note(paper, tmp_path):
    noisy = api.with_overrides(paper, **{"noise.range_sigma_m": 9.0, "time.end_s": 500.0})
    path, _ = api.export_4607(noisy, 1, tmp_path / "noisy.4607")
    mission = api.load_dwells([path], paper)
    assert mission.scenario.noise.range_sigma_m == 9.0  # D32.12 in cm: exact
    assert mission.scenario.noise.azimuth_sigma_rad == paper.noise.azimuth_sigma_rad  # within 0.1 %: kept
    assert any("noise.range_sigma_m = 9" in n for n in mission.notes)


def test_data_beyond_the_scenario_s_time_window_set_it_from_the_data(paper, exported, tmp_path):
    """The exported dwells moved 3000 s later (D6 rewritten): beyond the scenario's 100-1400 s."""
    from core.io import write_4607

    platforms = []
    for p in read_4607_file(exported[0]).platforms.values():
        table = p.dwells.to_table()
        table["time_s"] += 3000.0
        platforms.append(type(p)(p.platform_id, p.missions, p.jobs, type(p.dwells).from_table(table), p.reports,
                                 p.locations))
    path = tmp_path / "late.4607"
    write_4607(path, platforms)
    mission = api.load_dwells([path], paper)
    t = mission.world.dwell_t_s
    np.testing.assert_array_equal(t, api.prepare(paper).dwell_t_s + 3000.0)
    tm = mission.scenario.time
    assert (tm.track_start_s, tm.start_s, tm.end_s) == (np.floor(t[0]), np.floor(t[0]), np.ceil(t[-1]))
    assert any("time window from the data" in n for n in mission.notes)


def test_the_recorded_world_places_the_sensors_where_the_simulation_did(paper, exported):
    """Without orbits, the map's sensor tracks and the bias Jacobians come from the reported
    positions (interpolated between a sensor's dwells): against the simulated world's orbits, the
    ground tracks within 0.05 m (the 1.5 s interpolation of a straight leg, and the 5 mm steps),
    the in-turn flags between the first and last dwells the same to within a revisit (sensor-2's
    turn at 900-1000 s: its reports stop at 898.5 s), and the Jacobians at the region centre to
    1e-4 of their size (elements above 1 m/m or m/rad; the numerical derivative's
    step dominates)."""
    from core.models.measurement import bias_jacobians

    world = api.prepare(paper)
    rec = api.load_dwells([exported[0]], paper).world
    pos0, turn0 = api.sensor_positions(world)
    pos1, turn1 = api.sensor_positions(rec)
    t, s = world.dwell_t_s, world.dwell_sensor
    inner = (t >= max(t[s == i][0] for i in range(2))) & (t <= min(t[s == i][-1] for i in range(2)))
    assert not (turn0 & ~turn1)[inner].any()  # before or after a sensor's dwells: unknown, a turn
    for k, i in np.argwhere(turn1 & ~turn0 & inner[:, None]):  # a gap's edge: within a revisit of the turn
        assert np.any(turn0[np.abs(t - t[k]) <= 3.0, i])
    ok = ~turn1 & inner[:, None]
    assert np.max(np.abs(pos1 - pos0)[ok]) < 0.05
    ks = [1, 300, 700, 831]  # inside both sensors' spans (held, not extrapolated, beyond them)
    J0, J1 = bias_jacobians(world, ks)[:, :, -1], bias_jacobians(rec, ks)[:, :, -1]
    big = np.abs(J0) > 1
    assert big.sum() > 15 and np.max(np.abs(J1 - J0)[big] / np.abs(J0)[big]) < 1e-4
    assert np.all(np.isnan(bias_jacobians(rec, ks)[:, :, :-1]))  # at the (unknown) targets: NaN


def test_a_second_report_of_a_target_in_a_dwell_is_a_false_report(paper, exported, tmp_path):
    from core.io import write_4607

    f = read_4607_file(exported[0])
    p = f.platforms["sensor-1"]
    table = p.reports.to_table()
    assert table["dwell"][0] == table["dwell"][1] == 0
    table["truth_tag_entity"][1] = table["truth_tag_entity"][0]  # the dwell's second report claims the first's target
    changed = type(p)(p.platform_id, p.missions, p.jobs, p.dwells, type(p.reports).from_table(table), p.locations)
    path = tmp_path / "twice.4607"
    write_4607(path, [changed, f.platforms["sensor-2"]])
    one, twice = api.load_dwells([exported[0]], paper), api.load_dwells([path], paper)
    assert twice.labelled_reports == one.labelled_reports - 1
    assert twice.unlabelled_reports == one.unlabelled_reports + 1
    j, k = int(table["truth_tag_entity"][0]) - 1, int(np.flatnonzero(one.world.dwell_sensor == 0)[0])
    np.testing.assert_array_equal(twice.meas.z_biased[k, 0, j], one.meas.z_biased[k, 0, j])  # the first one
    assert twice.meas.false_valid[k, 0].sum() == 1
