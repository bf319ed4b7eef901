"""Tests for core.io.stanag4607 (reader) and core.io.stanag4607_writer (writer).

Where the expected values come from:
- the synapse-cdm Edition-A samples (tests/data/stanag4607, Apache-2.0, PROVENANCE.json): each
  ``.gmti`` packet has a ``.parsed.json`` twin written by synapse-cdm's own decoder from the same
  field values; our decode must give those values (degrees, cm, ms converted to SI here);
- files built with the independent ``stanag4607`` package's encoder (Packet / DwellSegment /
  TargetReport from raw field bytes): our decode must equal that package's own accessors
  (exact rational degrees, integer cm/s ...);
- files our writer makes: decoded by ``stanag4607`` (and by Wireshark's ``tshark`` when it is on
  PATH) to the integers our quantisation rule (round to the nearest LSB) predicts, and passing
  that package's Edition-A validators without an issue;
- refusals: the list of issue 26 item 6, each a one-line DwellFileError naming packet, segment
  and field; a seeded fuzz of truncations, byte flips and lying size fields.
- quantisation: write-then-read error against the LSBs of the fields (bounds in the test).
"""
from __future__ import annotations

import datetime as dt
import json
import shutil
import struct
import subprocess
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from core.io import (
    DwellFileError,
    Dwells,
    JobDefinition,
    Mission,
    Platform,
    PlatformLocations,
    ReadLimits,
    Reports,
    decode_4607,
    read_4607,
)
from core.io import stanag4607_fields as F
from core.io.stanag4607_writer import encode_4607, write_4607

stanag4607 = pytest.importorskip("stanag4607")

DATA = Path(__file__).resolve().parents[1] / "data" / "stanag4607"
SAMPLES = sorted(p for p in DATA.glob("*.gmti"))
MALFORMED = sorted((DATA / "malformed").glob("*.gmti"))
DAY = dt.date(2026, 4, 29)
DAY_S = (DAY - dt.date(1970, 1, 1)).days * 86400.0


# ----------------------------------------------------------------------------------------------
# A synthetic mission (the writer's input)


def make_platform(rng, platform_id="SIM1", n_dwells=12, job_id=7, t0_s=DAY_S + 30_000.0, lat0_deg=35.6,
                  lon0_deg=-117.6, max_reports=6) -> Platform:
    """A platform flying east at 8-10 km, reports within ~20 km of (lat0, lon0)."""
    n = rng.integers(0, max_reports + 1, n_dwells)
    n[0] = max(n[0], 1)
    N = int(n.sum())
    dwells = Dwells.build(
        n_dwells, time_s=t0_s + np.sort(rng.uniform(0, 600, n_dwells)), job_id=job_id, mission_id=3,
        revisit_index=np.arange(n_dwells) // 3, dwell_index=np.arange(n_dwells) % 3,
        last_dwell=np.arange(n_dwells) % 3 == 2,
        sensor_lat_rad=np.radians(lat0_deg - 0.9 + rng.normal(0, 0.01, n_dwells)),
        sensor_lon_rad=np.radians(lon0_deg + rng.uniform(-0.5, 0.5, n_dwells)),
        sensor_height_m=rng.uniform(8000, 10000, n_dwells),
        sigma_sensor_along_track_m=rng.uniform(1, 20, n_dwells),
        sigma_sensor_cross_track_m=rng.uniform(1, 20, n_dwells),
        sigma_sensor_altitude_m=rng.uniform(1, 30, n_dwells), sensor_track_rad=rng.uniform(0, 2 * np.pi, n_dwells),
        sensor_speed_mps=rng.uniform(150, 250, n_dwells), sensor_vertical_velocity_mps=rng.uniform(-3, 3, n_dwells),
        center_lat_rad=np.radians(lat0_deg), center_lon_rad=np.radians(lon0_deg), range_half_extent_m=20_000.0,
        angle_half_extent_rad=np.radians(10.0), n_reports=n,
    )
    reports = Reports.build(
        N, dwell=np.repeat(np.arange(n_dwells), n), report_index=np.concatenate([np.arange(m) for m in n]),
        lat_rad=np.radians(lat0_deg + rng.uniform(-0.15, 0.15, N)),
        lon_rad=np.radians(lon0_deg + rng.uniform(-0.15, 0.15, N)), height_m=rng.uniform(300, 1500, N),
        radial_velocity_mps=rng.uniform(-40, 40, N), wrap_velocity_mps=60.0, snr_db=rng.integers(5, 30, N),
        sigma_slant_range_m=rng.uniform(5, 20, N), sigma_cross_range_m=rng.uniform(20, 200, N),
        sigma_height_m=rng.integers(1, 30, N), sigma_radial_velocity_mps=rng.uniform(0.5, 2, N),
        truth_tag_application=1, truth_tag_entity=rng.integers(0, 50, N),
    )
    job = JobDefinition(
        job_id=job_id, sensor_type=5, sensor_model="SIMRDR", target_filtering=0, priority=1,
        bounding_lat_rad=tuple(np.radians([lat0_deg - 0.2, lat0_deg - 0.2, lat0_deg + 0.2, lat0_deg + 0.2])),
        bounding_lon_rad=tuple(np.radians([lon0_deg - 0.2, lon0_deg + 0.2, lon0_deg + 0.2, lon0_deg - 0.2])),
        radar_mode=1, revisit_interval_s=10.0, sigma_sensor_along_track_m=5.0, sigma_sensor_cross_track_m=5.0,
        sigma_sensor_altitude_m=10.0, sigma_sensor_track_rad=np.radians(1.0), sigma_sensor_speed_mps=0.5,
        sigma_slant_range_m=10.0, sigma_cross_range_rad=1e-3, sigma_radial_velocity_mps=1.0,
        min_detectable_velocity_mps=1.5, detection_probability=0.9, false_alarm_density_db=float("nan"),
        terrain_elevation_model=1, geoid_model=1,
    )
    mission = Mission("SIMMSN", "SIMFLT", 0, "SIM", DAY)
    return Platform(platform_id, (mission,), {job_id: job}, dwells, reports, PlatformLocations.empty())


@pytest.fixture(scope="module")
def written():
    """Two platforms, written by our writer: (platforms, bytes)."""
    rng = np.random.default_rng(26)
    platforms = [make_platform(rng, "SIM1", job_id=7), make_platform(rng, "SIM2", job_id=8, n_dwells=9)]
    return platforms, encode_4607(platforms)


def one_line_refusal(data: bytes, *needles: str, limits: ReadLimits | None = None) -> str:
    with pytest.raises(DwellFileError) as info:
        decode_4607(data, source="x.4607", limits=limits or ReadLimits())
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("x.4607: ")
    for needle in needles:
        assert needle in msg, msg
    return msg


# ----------------------------------------------------------------------------------------------
# synapse-cdm samples


def _deg_lon(rad):
    return np.degrees(rad) % 360.0


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.stem)
def test_synapse_samples_decode_to_their_parsed_twins(path):
    twin = json.loads(path.with_suffix(".parsed.json").read_text())
    got = read_4607(path)
    head = twin["header"]
    assert got.n_packets == 1
    plat = got.platforms[head["P8"]]
    missions = [s for s in twin["segments"] if s["type"] == 1]
    assert [m.reference_date for m in plat.missions] == [
        dt.date(m["fields"]["M5"], m["fields"]["M6"], m["fields"]["M7"]) for m in missions]
    assert plat.missions[0].mission_plan == missions[0]["fields"]["M1"]
    for job_seg in (s for s in twin["segments"] if s["type"] == 5):
        j, job = job_seg["fields"], plat.jobs[job_seg["fields"]["J1"]]
        assert job.revisit_interval_s == pytest.approx(j["J15"] * 0.1)
        assert np.degrees(job.bounding_lat_rad) == pytest.approx([j["J6"], j["J8"], j["J10"], j["J12"]], abs=1e-9)
        assert _deg_lon(np.array(job.bounding_lon_rad)) == pytest.approx([j["J7"], j["J9"], j["J11"], j["J13"]],
                                                                          abs=1e-9)
        assert np.isnan(job.sigma_slant_range_m) == (j["J21"] == 65535)
    dwell_segs = [s for s in twin["segments"] if s["type"] == 2]
    assert len(plat.dwells) == len(dwell_segs)
    day_s = (plat.missions[-1].reference_date - dt.date(1970, 1, 1)).days * 86400.0
    start = 0
    for k, seg in enumerate(dwell_segs):
        f, d = seg["fields"], plat.dwells.take(slice(k, k + 1))
        assert d.job_id[0] == head["P10"] and d.mission_id[0] == head["P9"]
        assert (d.revisit_index[0], d.dwell_index[0], d.last_dwell[0], d.n_reports[0]) == (
            f["D2"], f["D3"], bool(f["D4"]), f["D5"])
        assert d.time_s[0] == day_s + f["D6"] / 1000.0
        assert np.degrees(d.sensor_lat_rad[0]) == pytest.approx(f["D7"], abs=1e-9)
        assert _deg_lon(d.sensor_lon_rad[0]) == pytest.approx(f["D8"], abs=1e-9)
        assert d.sensor_height_m[0] == pytest.approx(f["D9"] / 100.0)
        assert d.range_half_extent_m[0] == pytest.approx(f["D26"] * 1000.0)
        assert np.degrees(d.angle_half_extent_rad[0]) == pytest.approx(f["D27"], abs=1e-9)
        for n, name, scale in ((12, "sigma_sensor_along_track_m", 0.01), (13, "sigma_sensor_cross_track_m", 0.01),
                               (14, "sigma_sensor_altitude_m", 0.01), (16, "sensor_speed_mps", 1e-3),
                               (17, "sensor_vertical_velocity_mps", 0.1), (19, "sigma_sensor_speed_mps", 1e-3),
                               (20, "sigma_sensor_vertical_velocity_mps", 0.01),
                               (31, "min_detectable_velocity_mps", 0.1)):
            value = getattr(d, name)[0]
            assert value == pytest.approx(f[f"D{n}"] * scale) if f"D{n}" in f else np.isnan(value)
        for n, name in ((15, "sensor_track_rad"), (21, "platform_heading_rad"), (22, "platform_pitch_rad"),
                        (23, "platform_roll_rad"), (28, "sensor_heading_rad"), (29, "sensor_pitch_rad"),
                        (30, "sensor_roll_rad")):
            value = getattr(d, name)[0]
            assert np.degrees(value) == pytest.approx(f[f"D{n}"], abs=1e-9) if f"D{n}" in f else np.isnan(value)
        r = plat.reports.take(slice(start, start + f["D5"]))
        start += f["D5"]
        _check_targets(r, seg["targets"], f)


def _check_targets(r, targets, f):
    assert len(r) == len(targets)
    for i, t in enumerate(targets):
        if "D32.2" in t:
            assert r.high_resolution[i]
            assert np.degrees(r.lat_rad[i]) == pytest.approx(t["D32.2"], abs=1e-9)
            assert _deg_lon(r.lon_rad[i]) == pytest.approx(t["D32.3"], abs=1e-9)
        else:  # reduced resolution: centre + delta x scale, in degrees (float), longitude modulo 360
            assert not r.high_resolution[i]
            assert np.degrees(r.lat_rad[i]) == pytest.approx(f["D24"] + t["D32.4"] * f["D10"], abs=1e-6)
            assert _deg_lon(r.lon_rad[i]) == pytest.approx((f["D25"] + t["D32.5"] * f["D11"]) % 360.0, abs=1e-6)
        for n, name, scale in ((6, "height_m", 1), (7, "radial_velocity_mps", 0.01), (8, "wrap_velocity_mps", 0.01),
                               (9, "snr_db", 1), (11, "class_probability", 0.01), (12, "sigma_slant_range_m", 0.01),
                               (13, "sigma_cross_range_m", 0.1), (14, "sigma_height_m", 1),
                               (15, "sigma_radial_velocity_mps", 0.01), (18, "rcs_dbsm", 0.5)):
            value = getattr(r, name)[i]
            assert value == pytest.approx(t[f"D32.{n}"] * scale) if f"D32.{n}" in t else np.isnan(value)
        for n, name in ((1, "report_index"), (10, "classification"), (16, "truth_tag_application"),
                        (17, "truth_tag_entity")):
            assert getattr(r, name)[i] == t.get(f"D32.{n}", -1)


def test_synapse_samples_cover_reduced_resolution_and_skipped_segments():
    """The samples chosen exercise the reduced-resolution path, segments stepped over (8, 132),
    platform location segments and a dwell past midnight (D6 > 86.4e6 ms)."""
    assert not read_4607(DATA / "delta_targets_across_the_prime_meridian.gmti").platforms["ZZSYN00001"] \
        .reports.high_resolution.any()
    assert len(read_4607(DATA / "reserved_and_extension_segments_recorded.gmti").platforms["ZZSYN00001"].dwells) == 1
    loc = read_4607(DATA / "platform_location_mixed_time_basis.gmti").platforms["ZZSYN00001"].locations
    assert len(loc) == 2 and np.degrees(loc.lat_rad[0]) == pytest.approx(57.33000000938773, abs=1e-9)
    assert loc.height_m[0] == 8600.0 and loc.speed_mps[0] == 118.0
    late = read_4607(DATA / "multi_day_dwell_time.gmti").platforms["ZZSYN00001"]
    assert late.dwells.time_s[0] - DAY_S == pytest.approx(117_935.2 - 86_400 + 86_400 * (
        (dt.date(2026, 4, 28) - DAY).days + 1))


@pytest.mark.parametrize("path", MALFORMED, ids=lambda p: p.stem)
def test_synapse_malformed_samples_are_refused_in_one_line(path):
    with pytest.raises(DwellFileError) as info:
        read_4607(path)
    msg = str(info.value)
    assert "\n" not in msg and "packet 0 header: P2 packet size" in msg


# ----------------------------------------------------------------------------------------------
# Files from the independent stanag4607 encoder


def _ref_packet(platform_id: bytes, job_id: int, segments) -> bytes:
    body_size = sum(len(s.to_bytes()) for s in segments)
    header = stanag4607.PacketHeader(b"30", 32 + body_size, b"XN", 5, b"XN", 0, 129, platform_id.ljust(10),
                                     4242, job_id)
    return stanag4607.Packet(header, tuple(segments)).to_bytes()


def _ref_dwell(rng, n_targets: int, reduced: bool, time_ms: int):
    dwell_fields = {2: struct.pack(">H", 1), 3: struct.pack(">H", 2), 4: b"\x00", 5: struct.pack(">H", n_targets),
                    6: struct.pack(">I", time_ms), 7: struct.pack(">i", int(rng.integers(-2**30, 2**30))),
                    8: struct.pack(">I", int(rng.integers(0, 2**32))), 9: struct.pack(">i", 912_345),
                    12: struct.pack(">I", 250), 13: struct.pack(">I", 310), 14: struct.pack(">H", 190),
                    15: struct.pack(">H", 0x4000), 16: struct.pack(">I", 120_000), 17: struct.pack(">b", -2),
                    24: struct.pack(">i", 683_565_275), 25: struct.pack(">I", 4_000_000_000),
                    26: struct.pack(">H", 1600), 27: struct.pack(">H", 273)}
    if reduced:
        dwell_fields[10] = struct.pack(">i", 5000)
        dwell_fields[11] = struct.pack(">I", 7000)
    target_fields = {1: None, 6: ">h", 7: ">h", 8: ">H", 12: ">H", 13: ">H", 14: ">B", 15: ">H", 16: ">B", 17: ">I"}
    target_fields.update({4: ">h", 5: ">h"} if reduced else {2: ">i", 3: ">I"})
    mask = sum(1 << (65 - f) for f in dwell_fields) + sum(1 << (34 - f) for f in target_fields)
    m = stanag4607.DwellExistenceMask(mask)
    targets = []
    for i in range(n_targets):
        draw = lambda lo, hi: int(rng.integers(lo, hi))  # noqa: E731
        values = {1: struct.pack(">H", i), 2: struct.pack(">i", draw(-2**30, 2**30)),
                  3: struct.pack(">I", draw(0, 2**32)), 4: struct.pack(">h", draw(-3000, 3000)),
                  5: struct.pack(">h", draw(-3000, 3000)), 6: struct.pack(">h", draw(-500, 4000)),
                  7: struct.pack(">h", draw(-5000, 5000)), 8: struct.pack(">H", 3000),
                  12: struct.pack(">H", int(rng.integers(0, 2000))), 13: struct.pack(">H", int(rng.integers(0, 900))),
                  14: struct.pack(">B", 12), 15: struct.pack(">H", int(rng.integers(0, 300))), 16: b"\x03",
                  17: struct.pack(">I", int(rng.integers(0, 2**32)))}
        targets.append(stanag4607.TargetReport(m, tuple(values[f] for f in m.present_target_fields)))
    return stanag4607.DwellSegment(m, tuple(dwell_fields[f] for f in m.present_dwell_fields), tuple(targets))


def test_files_from_the_stanag4607_encoder_decode_to_its_own_values():
    rng = np.random.default_rng(4607)
    mission = stanag4607.MissionSegment(b"MSN".ljust(12), b"FLT".ljust(12), 200, b"CFG".ljust(10), 2026, 4, 29)
    dwells = {b"ALPHA": [], b"BRAVO": []}
    data = b""
    for pid in dwells:
        data += _ref_packet(pid, 0, [mission.to_segment()])
    for k in range(8):
        for j, pid in enumerate(dwells):
            dwell = _ref_dwell(rng, int(rng.integers(0, 5)), reduced=bool(k % 2), time_ms=30_000_000 + 1000 * k + j)
            dwells[pid].append(dwell)
            data += _ref_packet(pid, 11 + j, [dwell.to_segment()])
    got = decode_4607(data)
    assert list(got.platforms) == ["ALPHA", "BRAVO"]
    for pid, refs in dwells.items():
        plat = got.platforms[pid.decode()]
        assert len(plat.dwells) == len(refs)
        for k, ref in enumerate(refs):
            d = plat.dwells.take(slice(k, k + 1))
            assert d.time_s[0] == DAY_S + ref.dwell_time_milliseconds / 1000
            assert Fraction(np.degrees(d.sensor_lat_rad[0])) == pytest.approx(ref.sensor_latitude.degrees, abs=1e-12)
            lon_ref = float(ref.sensor_longitude.degrees)
            assert np.degrees(d.sensor_lon_rad[0]) % 360 == pytest.approx(lon_ref, abs=1e-9)
            assert d.sensor_height_m[0] == ref.sensor_altitude_centimeters / 100
            assert d.sensor_speed_mps[0] == ref.sensor_speed_millimeters_per_second / 1000
            assert np.degrees(d.sensor_track_rad[0]) == pytest.approx(float(ref.sensor_track.degrees), abs=1e-12)
            assert d.sigma_sensor_altitude_m[0] == ref.sensor_position_altitude_uncertainty_centimeters / 100
            r = plat.reports_of(k)
            assert len(r) == len(ref.targets)
            for i, t in enumerate(ref.targets):
                loc = ref.target_location(i)
                assert loc.encoding == ("high_resolution" if r.high_resolution[i] else "reduced")
                assert np.degrees(r.lat_rad[i]) == pytest.approx(float(loc.latitude.degrees), abs=1e-12)
                assert np.degrees(r.lon_rad[i]) % 360 == pytest.approx(float(loc.longitude.degrees), abs=1e-9)
                assert r.height_m[i] == t.geodetic_height_meters
                assert round(r.radial_velocity_mps[i] * 100) == t.radial_velocity_centimeters_per_second
                assert round(r.sigma_slant_range_m[i] * 100) == t.slant_range_uncertainty_centimeters
                assert round(r.sigma_cross_range_m[i] * 10) == t.cross_range_uncertainty_decimeters
                assert round(r.sigma_radial_velocity_mps[i] * 100) == \
                    t.radial_velocity_uncertainty_centimeters_per_second
                assert r.truth_tag_entity[i] == t.truth_tag_entity
                assert r.report_index[i] == t.report_index


# ----------------------------------------------------------------------------------------------
# Our writer, decoded by stanag4607 and tshark


def test_written_files_decode_with_stanag4607_to_the_values_written(written):
    platforms, data = written
    decoder = stanag4607.PacketStreamDecoder()
    packets = decoder.feed(data)
    decoder.finish()
    seen = {p.platform_id: 0 for p in platforms}
    by_id = {p.platform_id: p for p in platforms}
    for packet in packets:
        issues = [*stanag4607.validate_packet_header(packet.header), *stanag4607.validate_packet_context(packet)]
        pid = packet.header.platform_id.decode().strip()
        plat = by_id[pid]
        for event in stanag4607.iter_packet_events(packet):
            value = event.value
            if isinstance(value, stanag4607.MissionSegment):
                issues += stanag4607.validate_mission(value)
                assert (value.reference_year, value.reference_month, value.reference_day) == (2026, 4, 29)
            elif isinstance(value, stanag4607.JobDefinitionSegment):
                issues += stanag4607.validate_job_definition(value)
                job = plat.jobs[value.job_id]
                assert value.nominal_slant_range_standard_deviation_centimeters == round(job.sigma_slant_range_m * 100)
                assert value.nominal_radial_velocity_standard_deviation_centimeters_per_second == \
                    round(job.sigma_radial_velocity_mps * 100)
                assert value.nominal_cross_range_standard_deviation.raw == round(job.sigma_cross_range_rad / F.BA16_RAD)
            elif isinstance(value, stanag4607.DwellSegment):
                issues += stanag4607.validate_dwell(value)
                _check_written_dwell(value, plat, seen[pid], packet.header.job_id)
                seen[pid] += 1
        assert not issues, issues
    assert seen == {p.platform_id: len(p.dwells) for p in platforms}


def _check_written_dwell(value, plat: Platform, k: int, job_id: int):
    d, r = plat.dwells.take(slice(k, k + 1)), plat.reports_of(k)
    assert job_id == d.job_id[0]
    assert value.dwell_time_milliseconds == round((d.time_s[0] - DAY_S) * 1000)
    assert value.sensor_latitude.raw == round(d.sensor_lat_rad[0] / F.SA32_RAD)
    assert value.sensor_longitude.raw == round(d.sensor_lon_rad[0] / F.BA32_RAD) % 2**32
    assert value.sensor_altitude_centimeters == round(d.sensor_height_m[0] * 100)
    assert value.sensor_position_along_track_uncertainty_centimeters == round(d.sigma_sensor_along_track_m[0] * 100)
    assert value.sensor_track.raw == round(d.sensor_track_rad[0] / F.BA16_RAD) % 2**16
    assert value.sensor_speed_millimeters_per_second == round(d.sensor_speed_mps[0] * 1000)
    assert value.target_report_count == len(r)
    for i, t in enumerate(value.targets):
        loc = value.target_location(i)
        assert loc.encoding == "high_resolution"
        assert loc.latitude.raw == round(r.lat_rad[i] / F.SA32_RAD)
        assert loc.longitude.raw == round(r.lon_rad[i] / F.BA32_RAD) % 2**32
        assert t.geodetic_height_meters == round(r.height_m[i])
        assert t.radial_velocity_centimeters_per_second == round(r.radial_velocity_mps[i] * 100)
        assert t.slant_range_uncertainty_centimeters == round(r.sigma_slant_range_m[i] * 100)
        assert t.cross_range_uncertainty_decimeters == round(r.sigma_cross_range_m[i] * 10)
        assert t.radial_velocity_uncertainty_centimeters_per_second == round(r.sigma_radial_velocity_mps[i] * 100)
        assert t.truth_tag_entity == r.truth_tag_entity[i]


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark (Wireshark) is not on PATH")
def test_written_files_decode_with_tshark(written, tmp_path):
    platforms, data = written
    path = tmp_path / "mission.4607"
    path.write_bytes(data)
    fields = ["s4607.dwell.time", "s4607.dwell.sensor.alt", "s4607.dwell.rpt.lat", "s4607.dwell.rpt.lon",
              "s4607.dwell.rpt.height", "s4607.dwell.rpt.radial", "s4607.dwell.rpt.unc.slant",
              "s4607.dwell.rpt.tag.entity", "_ws.expert"]
    cmd = ["tshark", "-r", str(path), "-T", "fields", "-E", "separator=;", "-E", "occurrence=a"]
    for name in fields:
        cmd += ["-e", name]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=True).stdout
    rows = [line.split(";") for line in out.splitlines()]
    dwell_rows = [row for row in rows if row[0]]
    assert not any(row[-1] for row in rows), "tshark flagged an expert (malformed) item"
    # Our reader gives the same dwells in the same (file) order; compare the integers.
    got = decode_4607(data)
    order = sorted(((t, j, k) for j, p in enumerate(platforms) for k, t in enumerate(p.dwells.time_s)))
    assert len(dwell_rows) == len(order)
    for row, (_, j, k) in zip(dwell_rows, order, strict=True):
        plat = got.platforms[platforms[j].platform_id]
        d, r = plat.dwells.take(slice(k, k + 1)), plat.reports_of(k)
        ints = [[int(v) for v in cell.split(",")] if cell else [] for cell in row[:-1]]
        assert ints[0] == [round((d.time_s[0] - DAY_S) * 1000)]
        assert ints[1] == [round(d.sensor_height_m[0] * 100)]
        assert ints[2] == [round(v / F.SA32_RAD) for v in r.lat_rad]
        assert ints[3] == [round(v / F.BA32_RAD) % 2**32 for v in r.lon_rad]
        assert ints[4] == [round(v) for v in r.height_m]
        assert ints[5] == [round(v * 100) for v in r.radial_velocity_mps]
        assert ints[6] == [round(v * 100) for v in r.sigma_slant_range_m]
        assert ints[7] == list(r.truth_tag_entity)


def test_write_then_read_round_trip_within_the_quantisation(written, tmp_path):
    """Measured (seed 26): target latitude and longitude errors within half their LSB (SA32: 2.3 mm,
    BA32: 4.7 mm x cos(lat) on the ground), height <= 0.5 m, radial velocity <= 0.005 m/s, sensor altitude
    <= 0.005 m, times exact at 1 ms, sigmas within half their LSB; integers exact."""
    platforms, _ = written
    path = tmp_path / "w.4607"
    size = write_4607(path, platforms)
    assert size == path.stat().st_size
    got = read_4607(path)
    R_m = 6.4e6
    for p in platforms:
        q = got.platforms[p.platform_id]
        np.testing.assert_array_equal(q.dwells.n_reports, p.dwells.n_reports)
        np.testing.assert_array_equal(q.reports.dwell, p.reports.dwell)
        np.testing.assert_array_equal(q.reports.truth_tag_entity, p.reports.truth_tag_entity)
        np.testing.assert_array_equal(q.reports.report_index, p.reports.report_index)
        assert np.max(np.abs(q.dwells.time_s - p.dwells.time_s)) <= 0.5e-3 + 1e-6
        assert np.max(np.abs(q.reports.lat_rad - p.reports.lat_rad)) * R_m <= F.SA32_RAD / 2 * R_m + 1e-9
        assert np.max(np.abs(q.reports.lon_rad - p.reports.lon_rad)) * R_m <= F.BA32_RAD / 2 * R_m + 1e-9
        for name, half_lsb in (("height_m", 0.5), ("radial_velocity_mps", 0.005), ("sigma_slant_range_m", 0.005),
                               ("sigma_cross_range_m", 0.05), ("sigma_radial_velocity_mps", 0.005)):
            err = np.max(np.abs(getattr(q.reports, name) - getattr(p.reports, name)))
            assert err <= half_lsb + 1e-9, name
        for name, half_lsb in (("sensor_height_m", 0.005), ("sensor_speed_mps", 0.0005),
                               ("sensor_track_rad", F.BA16_RAD / 2), ("sensor_vertical_velocity_mps", 0.05),
                               ("sigma_sensor_along_track_m", 0.005)):
            err = np.max(np.abs(getattr(q.dwells, name) - getattr(p.dwells, name)))
            assert err <= half_lsb + 1e-9, name
        job, job_back = p.jobs[next(iter(p.jobs))], q.jobs[next(iter(p.jobs))]
        assert job_back.sigma_slant_range_m == job.sigma_slant_range_m
        assert abs(job_back.sigma_cross_range_rad - job.sigma_cross_range_rad) <= F.BA16_RAD / 2
        assert np.isnan(job_back.false_alarm_density_db)


def test_writer_masks_per_dwell_and_fills_the_dwell_area():
    """A dwell with one report lacking its height sends no D32.6 (and so no D32.12-D32.15), the
    others do; trailing empty dwells are written with D5 = 0; a NaN dwell-area centre becomes the
    mean of the dwell's report locations. The packets pass the stanag4607 validators."""
    rng = np.random.default_rng(6)
    p = make_platform(rng, n_dwells=6)
    d_table, r_table = p.dwells.to_table(), p.reports.to_table()
    n = np.array([3, 2, 4, 1, 0, 0])
    d_table["n_reports"], d_table["center_lat_rad"], d_table["center_lon_rad"] = n, np.nan, np.nan
    r_table = r_table[:n.sum()]
    r_table["dwell"] = np.repeat(np.arange(6), n)
    r_table["height_m"][3] = np.nan  # the first report of dwell 1
    q = Platform("MIX", p.missions, p.jobs, Dwells.from_table(d_table), Reports.from_table(r_table), p.locations)
    data = encode_4607([q])
    back = decode_4607(data).platforms["MIX"]
    np.testing.assert_array_equal(back.dwells.n_reports, n)
    h = back.reports.height_m
    assert np.all(np.isnan(h[3:5])) and np.all(np.isfinite(np.delete(h, [3, 4])))
    assert np.all(np.isnan(back.reports.sigma_slant_range_m[3:5]))
    assert np.all(np.isfinite(back.reports.radial_velocity_mps))
    lat0 = np.mean(q.reports.lat_rad[:3])
    assert abs(back.dwells.center_lat_rad[0] - lat0) <= F.SA32_RAD
    assert back.dwells.center_lat_rad[5] == pytest.approx(q.dwells.sensor_lat_rad[5], abs=F.SA32_RAD)
    decoder = stanag4607.PacketStreamDecoder()
    for packet in decoder.feed(data):
        for event in stanag4607.iter_packet_events(packet):
            if isinstance(event.value, stanag4607.DwellSegment):
                assert not stanag4607.validate_dwell(event.value)
    decoder.finish()


def test_writer_refuses_values_beyond_their_field():
    rng = np.random.default_rng(1)
    p = make_platform(rng)
    bad = Platform(p.platform_id, p.missions, p.jobs, p.dwells, Reports.from_table(_with(p.reports, height_m=40_000.0)),
                   p.locations)
    with pytest.raises(ValueError, match="D32.6 target height"):
        encode_4607([bad])


def _with(reports: Reports, **columns):
    table = reports.to_table()
    for k, v in columns.items():
        table[k] = v
    return table


# ----------------------------------------------------------------------------------------------
# Untrusted input (issue 26 item 6)


def _packets(data: bytes):
    """(packet offset, packet size, [(segment offset, type, size)]) of a well-formed file."""
    out, off = [], 0
    while off < len(data):
        size = struct.unpack_from(">I", data, off + 2)[0]
        segs, s = [], off + 32
        while s < off + size:
            segs.append((s, data[s], struct.unpack_from(">I", data, s + 1)[0]))
            s += segs[-1][2]
        out.append((off, size, segs))
        off += size
    return out


def _first_dwell(data: bytes):
    for p, (_, _, segs) in enumerate(_packets(data)):
        for s, (soff, stype, _) in enumerate(segs):
            if stype == F.DWELL_SEGMENT and struct.unpack_from(">H", data, soff + 5 + 13)[0] > 0:
                return p, s, soff
    raise AssertionError("no dwell with reports")


def test_refuses_a_truncated_file(written):
    data = written[1]
    one_line_refusal(data[:-7], "packet", "P2 packet size", "truncated")
    one_line_refusal(data[:120], "packet 0 header: P2 packet size = 149: only 120 bytes remain")


def test_refuses_garbage():
    rng = np.random.default_rng(0)
    one_line_refusal(rng.integers(0, 256, 4000, dtype=np.uint8).tobytes(), "packet 0 header: P1 version ID")
    one_line_refusal(b"", "file size = 0")
    one_line_refusal(b"30" + b"\x00" * 20, "packet 0 header: P1-P10 packet header")


def test_refuses_an_oversized_file(written, tmp_path):
    path = tmp_path / "big.4607"
    path.write_bytes(written[1])
    with pytest.raises(DwellFileError, match="file size = .*: at most 1000 bytes"):
        read_4607(path, limits=ReadLimits(max_file_bytes=1000))
    one_line_refusal(written[1], "file size", limits=ReadLimits(max_file_bytes=1000))
    data = bytearray(written[1])
    struct.pack_into(">I", data, 2, F.MAX_PACKET_BYTES + 1)
    one_line_refusal(bytes(data), "packet 0 header: P2 packet size", "MAX_PACKET_BYTES")


def test_refuses_a_segment_whose_size_lies(written):
    data = bytearray(written[1])
    p, s, soff = _first_dwell(bytes(data))
    struct.pack_into(">I", data, soff + 1, 10_000)
    one_line_refusal(bytes(data), f"packet {p}, segment {s} (dwell): S2 segment size = 10000", "the size lies")
    data = bytearray(written[1])
    struct.pack_into(">I", data, soff + 1, 3)
    one_line_refusal(bytes(data), f"packet {p}, segment {s}", "S2 segment size = 3")


def test_refuses_a_dwell_claiming_more_targets_than_its_bytes(written):
    data = bytearray(written[1])
    p, s, soff = _first_dwell(bytes(data))
    struct.pack_into(">H", data, soff + 5 + 13, 65_535)
    t0 = time.perf_counter()
    msg = one_line_refusal(bytes(data), f"packet {p}, segment {s} (dwell): D5 target report count = 65535")
    assert time.perf_counter() - t0 < 1.0 and "room for" in msg


def test_refuses_an_existence_mask_that_disagrees_with_the_bytes(written):
    data = bytearray(written[1])
    p, s, soff = _first_dwell(bytes(data))
    mask = int.from_bytes(data[soff + 5:soff + 13], "big") | F.target_bit(18)  # claims an RCS byte per report
    data[soff + 5:soff + 13] = mask.to_bytes(8, "big")
    one_line_refusal(bytes(data), f"packet {p}, segment {s} (dwell): D5 target report count", "mask D1")
    data = bytearray(written[1])
    mask = int.from_bytes(data[soff + 5:soff + 13], "big") & ~F.dwell_bit(9)
    data[soff + 5:soff + 13] = mask.to_bytes(8, "big")
    one_line_refusal(bytes(data), f"packet {p}, segment {s} (dwell): D1 existence mask", "D9 absent")


def test_refuses_time_running_backwards():
    rng = np.random.default_rng(2)
    plat = make_platform(rng, n_dwells=4)
    data = bytearray(encode_4607([plat]))
    last = _packets(bytes(data))[-1]
    soff = last[2][0][0]
    struct.pack_into(">I", data, soff + 5 + 8 + 7, 1000)  # D6 of the last dwell: 1 s after midnight
    last_packet = len(_packets(bytes(data))) - 1
    one_line_refusal(bytes(data), f"packet {last_packet}, segment 0 (dwell): D6 dwell time = 1000 ms",
                     "time runs backwards")


def test_refuses_unknown_segment_types(written):
    data = bytearray(written[1])
    p, s, soff = _first_dwell(bytes(data))
    data[soff] = 50
    one_line_refusal(bytes(data), f"packet {p}, segment {s} (type 50): S1 segment type = 50", "extension")
    data[soff] = 200  # an extension is stepped over by its size
    got = decode_4607(bytes(data))
    assert got.n_dwells == decode_4607(written[1]).n_dwells - 1


def test_refuses_a_platform_inside_the_earth():
    rng = np.random.default_rng(3)
    p = make_platform(rng, n_dwells=3)
    table = p.dwells.to_table()
    table["sensor_height_m"][1] = -6_000_000.0
    deep = Platform(p.platform_id, p.missions, p.jobs, Dwells.from_table(table), p.reports, p.locations)
    one_line_refusal(encode_4607([deep]), "(dwell): D9 sensor altitude = -6000000.00 m", "inside the Earth")


def test_platform_locations_decode_and_one_inside_the_earth_is_refused():
    """Platform location segments (type 13) built with the stanag4607 encoder: decoded to its
    values; an altitude L4 of -7 km is refused like D9."""
    mission = stanag4607.MissionSegment(b"MSN".ljust(12), b"FLT".ljust(12), 200, b"CFG".ljust(10), 2026, 4, 29)

    def location(alt_cm):
        return stanag4607.PlatformLocationSegment(
            30_600_000, stanag4607.SignedBinaryAngle(2**30, 32), stanag4607.BinaryAngle(3 * 2**30, 32), alt_cm,
            stanag4607.BinaryAngle(2**14, 16), 118_000, -3).to_segment()

    good = _ref_packet(b"LOC", 0, [mission.to_segment(), location(860_000)])
    loc = decode_4607(good).platforms["LOC"].locations
    assert loc.time_s[0] == DAY_S + 30_600.0 and np.degrees(loc.lat_rad[0]) == 45.0
    assert np.degrees(loc.lon_rad[0]) == -90.0 and np.degrees(loc.track_rad[0]) == 90.0
    assert (loc.height_m[0], loc.speed_mps[0], loc.vertical_velocity_mps[0]) == (8600.0, 118.0, -0.3)
    one_line_refusal(_ref_packet(b"LOC", 0, [mission.to_segment(), location(-700_000)]),
                     "packet 0, segment 1 (platform location): L4 platform altitude = -7000.00 m", "inside the Earth")


def test_refuses_a_dwell_before_any_mission_segment():
    rng = np.random.default_rng(5)
    data = encode_4607([make_platform(rng, n_dwells=2)])
    first = _packets(data)[0][1]
    one_line_refusal(data[first:], "packet 0, segment 0 (dwell): D6 dwell time", "mission segment")


def test_fuzz_truncations_byte_flips_and_lying_sizes(written):
    """Seeded: 400 mutations of a written file. Each one decodes or raises the one-line
    DwellFileError; no other exception, and the whole run stays bounded in time."""
    base = written[1]
    layout = _packets(base)
    size_fields = [off + 2 for off, _, _ in layout] + [s + 1 for _, _, segs in layout for s, _, _ in segs]
    count_fields = [s + 5 + 13 for _, _, segs in layout for s, t, _ in segs if t == F.DWELL_SEGMENT]
    rng = np.random.default_rng(20260426)
    outcomes = {"decoded": 0, "refused": 0}
    t0 = time.perf_counter()
    for case in range(400):
        data = bytearray(base)
        kind = case % 4
        if kind == 0:
            data = data[:int(rng.integers(0, len(data)))]
        elif kind == 1:
            for _ in range(int(rng.integers(1, 5))):
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        elif kind == 2:
            where = size_fields[int(rng.integers(0, len(size_fields)))]
            struct.pack_into(">I", data, where, int(rng.choice([0, 4, 5, 31, 33, 2**31, 2**32 - 1,
                                                                 rng.integers(0, 400)])))
        else:
            where = count_fields[int(rng.integers(0, len(count_fields)))]
            struct.pack_into(">H", data, where, int(rng.integers(0, 2**16)))
        try:
            decode_4607(bytes(data), source="fuzz")
            outcomes["decoded"] += 1
        except DwellFileError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("fuzz: ")
            outcomes["refused"] += 1
    assert time.perf_counter() - t0 < 60.0
    assert outcomes["refused"] > 200 and outcomes["decoded"] > 0, outcomes
