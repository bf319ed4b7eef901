"""The map's opening view, labels and legend (app/scene.py, app/panels/map.py, app/drawing.py).

Geometry tests use the paper scenario's fixed geometry (api.scene_geometry); the legend tests
build Views from small api.run results; one browser test (headless Chromium, one server for the
module) checks the camera and the legend as a first-time user gets them.
"""
import itertools
import math
import os

import numpy as np
import pytest

from app import drawing, scene
from app.view import Request, make_view
from core import api

PAPER = api.load_scenario(api.DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def geometry():
    return api.scene_geometry(PAPER)


def inside_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Whether each point (N, 2) lies inside a convex polygon (M, 2), by the sign of the cross
    products with its edges (either winding)."""
    edges = np.roll(poly, -1, axis=0) - poly
    rel = points[:, None, :] - poly[None]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    return np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)


def paper_label_points(g, i):
    """(points (N, 3) km, names) labelled at the i-th of the 201 path samples: static movers
    (at their drawn height) and the movers' true positions."""
    movers = np.array([p[i] for p in g.mover_path_en_m]) / 1000.0
    pts = np.concatenate([scene._at_height(g.static_en_m / 1000.0, 0.08), scene._at_height(movers, 0.1)])
    return pts, list(g.static_names) + list(g.mover_names)


# ------------------------------------------------------------------ camera framing

def test_opening_view_frames_the_region_not_the_theatre(geometry):
    """The opening camera looks at a point of the region box; the ground its picture covers
    (the frustum's corner rays cut with z = 0, in the free share of the canvas) holds every
    static mover and every mover's whole path, and none of the sensors' racetracks."""
    g = geometry
    pose = scene.opening_pose(g)
    lo, hi = scene.region_box_km(g)
    look = np.array(pose.look_at_km)
    assert np.all(look[:2] >= lo) and np.all(look[:2] <= hi) and look[2] == 0.0
    free = pose.ground_footprint_km(scene.OPENING_ASPECT * scene.FREE_WIDTH)
    assert np.isfinite(free).all()  # the whole picture looks at the ground
    region = scene.region_points_km(g)
    assert region.shape[0] > 600  # 5 static movers and 3 paths of 201 samples
    assert inside_polygon(region, free).all()
    for orbit in g.orbit_en_m:
        assert not inside_polygon(np.asarray(orbit) / 1000.0, pose.ground_footprint_km(scene.OPENING_ASPECT)).any()
    # tight: the region reaches the free share's edge; the picture's width through the point
    # looked at is about the region's size, a small part of the theatre's
    xy, depth = pose.project(np.hstack([region, np.zeros((region.shape[0], 1))]))
    assert (depth > 0).all()
    reach = max(np.abs(xy[:, 0]).max() / (scene.FREE_WIDTH * scene.OPENING_ASPECT), np.abs(xy[:, 1]).max())
    assert 0.8 * scene.FIT_MARGIN < reach <= scene.FIT_MARGIN + 1e-9
    width_km = 2 * np.linalg.norm(np.subtract(pose.position_km, pose.look_at_km)) * math.tan(pose.fov_rad / 2) \
        * scene.OPENING_ASPECT
    span_region = np.ptp(region, axis=0).max()
    span_theatre = np.ptp(np.concatenate(g.orbit_en_m) / 1000.0, axis=0).max()
    assert span_region < width_km < 2.5 * span_region < 0.2 * span_theatre


def test_opening_view_stands_on_the_sensors_side_and_sees_their_lines_of_sight(geometry):
    """The camera stands toward the sensors (each racetrack's centre is in front of it as seen
    from the region centre), looks down at OPENING_ELEVATION_RAD, and each sensor's line of sight
    comes in from the bottom edge, on its left half (away from the control panel on the right):
    its points 1-6 km out from the region centre lie in the picture."""
    g = geometry
    pose = scene.opening_pose(g)
    back = np.subtract(pose.position_km, pose.look_at_km)
    assert math.isclose(math.atan2(back[2], np.hypot(*back[:2])), scene.OPENING_ELEVATION_RAD, rel_tol=1e-9)
    for orbit in g.orbit_en_m:
        centre = np.mean(orbit, axis=0) / 1000.0
        assert np.dot(centre, back[:2]) > 0
        alt_km = 9.0  # the paper scenario's altitude
        dist = np.linalg.norm(centre)
        s = np.linspace(1.0, 6.0, 11)[:, None]
        los = np.hstack([s * centre / dist, s * alt_km / dist])
        xy, depth = pose.project(los)
        assert (depth > 0).all()
        assert (np.abs(xy[:, 1]) < 1).all() and (np.abs(xy[:, 0]) < scene.OPENING_ASPECT).all()
        assert xy[-1, 1] < xy[0, 1]  # coming down the picture, toward the viewer
        assert xy[-1, 0] < scene.FREE_WIDTH * scene.OPENING_ASPECT
    assert scene.toward_sensors(g) @ np.array([0.0, -1.0]) > 0.5  # the paper's sensors are south


def test_theatre_view_covers_the_racetracks(geometry):
    pose = scene.theatre_pose(geometry)
    view = pose.ground_footprint_km(scene.OPENING_ASPECT * scene.FREE_WIDTH)
    for orbit in geometry.orbit_en_m:
        assert inside_polygon(np.asarray(orbit) / 1000.0, view).all()


def test_fit_pose_on_a_square_matches_the_closed_form():
    """Straight down (elevation 90 degrees less a hair) on a square of half-side a, aspect 1:
    the corners reach FIT_MARGIN of the half-height when the height is a / (FIT_MARGIN tan(fov/2))."""
    a, fov = 2.0, math.radians(60.0)
    pose = scene.fit_pose(np.array([[-a, -a], [a, -a], [a, a], [-a, a]]), (0.0, 0.0), (0.0, -1.0),
                          elevation_rad=math.radians(90.0 - 1e-6), aspect=1.0, fov_rad=fov, free_width=1.0)
    expected = a / (scene.FIT_MARGIN * math.tan(fov / 2))
    assert math.isclose(pose.position_km[2], expected, rel_tol=1e-6)


# ------------------------------------------------------------------ labels

def test_labels_do_not_overlap_on_the_paper_scenario(geometry):
    """At every one of the 201 path samples, the labels of the 5 static movers and 3 movers, as
    viser draws them seen from the opening view (boxes from the font height and the text
    length), do not intersect, and each stays next to its point. The old placement (every
    label up and right of its point) overlapped at most samples (the issue: target-2 /
    target-3, static-1 / target-1): it fails the same check."""
    g = geometry
    pose = scene.opening_pose(g)
    old_overlaps = 0
    for i in range(201):
        pts, names = paper_label_points(g, i)
        layout = scene.label_layout(pts, names, pose)
        boxes = scene.label_screen_boxes(layout, names, pose)
        for a, b in itertools.combinations(range(len(names)), 2):
            assert not drawing.boxes_intersect(boxes[a], boxes[b]), (i, names[a], names[b])
        xy, depth = pose.project(pts)
        t = math.tan(pose.fov_rad / 2)
        for j, (box, p) in enumerate(zip(boxes, xy, strict=True)):
            nearest_km = np.hypot(max(box[0] - p[0], 0, p[0] - box[2]), max(box[1] - p[1], 0, p[1] - box[3])) \
                * depth[j] * t
            assert nearest_km <= scene.LABEL_GAP_KM * math.sqrt(2) + 2.0, (i, names[j])  # a few rows out at most
        old = scene.label_screen_boxes([(p + np.array([0.25, 0.25, 0.0]), "top-left") for p in pts], names, pose)
        old_overlaps += any(drawing.boxes_intersect(old[a], old[b])
                            for a, b in itertools.combinations(range(len(names)), 2))
    assert old_overlaps > 100


def test_place_labels_stacks_a_crowd_apart():
    """Eight labels on one point and two on a near one: every box is placed and none intersects
    another or covers a point; the same answer twice (deterministic)."""
    pts = np.array([[0.0, 0.0]] * 8 + [[0.3, 0.0], [0.3, 0.1]])
    sizes = np.tile([[1.0, 0.3]], (10, 1))
    sides, offsets, boxes = drawing.place_labels(pts, sizes, 0.1, 0.05)
    for a, b in itertools.combinations(range(10), 2):
        assert not drawing.boxes_intersect(boxes[a], boxes[b])
    for i, box in enumerate(boxes):
        for j, p in enumerate(pts):
            if j != i and not np.array_equal(p, pts[i]):
                assert not drawing.boxes_intersect(box, np.r_[p - 0.05, p + 0.05])
    again = drawing.place_labels(pts, sizes, 0.1, 0.05)
    assert again[0] == sides and np.array_equal(again[1], offsets)
    assert drawing.label_anchor((1, 1)) == "bottom-left" and drawing.label_anchor((0, -1)) == "top-center"


def test_label_box_size_follows_font_and_text():
    w, h = drawing.label_box_size("target-3", 0.3)
    line = drawing.LABEL_LINE_EM * 0.3
    assert math.isclose(h, line * (1 + 2 * drawing.LABEL_PAD))
    assert math.isclose(w, 8 * drawing.LABEL_CHAR_EM * 0.3 + 2 * drawing.LABEL_PAD * line)


# ------------------------------------------------------------------ legend

def make(scn, modes, focus, runs=2, used=None, seed=1):
    overrides = () if used is None else (("fiducials.static_movers_used", used),)
    res = api.run(api.with_overrides(scn, **dict(overrides)), modes, runs=runs, seed=seed)
    return make_view(Request(scn, overrides, tuple(modes), focus, runs, seed), res, 0.0)


STYLE = scene.FrameStyle(100.0, 10.0, False, True)


def texts(entries, kind=None):
    return [e.text for e in entries if kind is None or e.kind == kind]


@pytest.fixture(scope="module")
def oracle_view():
    return make(PAPER, ("no_bias", "bias_comp", "surveyed", "non_surveyed"), "non_surveyed", runs=4, used=5)


def test_legend_follows_the_focus_and_roles(oracle_view):
    """Static movers are listed by the roles they have in the estimator's mode, only those;
    every computed mode has its line in its colour; no tentative tracks or false reports under
    the oracle on the clean scenario; arrows: truth black, the estimate in the mode's colour."""
    entries = scene.legend_entries(oracle_view, STYLE)
    items = [e for e in entries if e.kind == "item"]
    assert [e.text.split(":")[0] for e in items if e.symbol == "━●◯"] == list(oracle_view.results.mode_names)
    for e in items:
        if e.symbol == "━●◯":
            assert e.rgb == api.mode_style(e.text.split(":")[0]).rgb
    roles = [e.text for e in items if e.symbol == "◆"]
    assert roles == [scene.ROLE_TEXT["non_surveyed"]]
    assert not any("tentative" in t or "false reports" in t for t in texts(entries))
    arrows = {e.symbol: e for e in items if e.symbol in ("➜", "⇢")}
    assert arrows["➜"].rgb == drawing.TRUTH_COLOUR and arrows["⇢"].rgb == api.mode_style("non_surveyed").rgb
    without = scene.legend_entries(oracle_view, scene.FrameStyle(100.0, 10.0, False, False))
    assert not any(e.symbol in ("➜", "⇢") for e in without)


def test_legend_labels_the_decoupled_claim_with_its_nees(oracle_view):
    """The static-mover rings and the footprints of a decoupled bias filter are called its
    claim, overconfident, with the NEES the results give: the window average of the run- and
    target-averaged static-mover track NEES (computed here from the estimator's array) and of
    the bias NEES (README, Consistency and bounds: 141-307 for the static movers in biased modes)."""
    res = oracle_view.results
    claims = scene.covariance_claims(res)
    m = (res.times_s >= res.window()[0]) & (res.times_s <= res.window()[1])
    si = np.flatnonzero(res.is_static)
    for mode in res.mode_names:
        li = res.mode_names.index(mode)
        per_dwell = np.nanmean(res.est.track_nees[:, li][:, :, si].reshape(res.times_s.size, -1), axis=1)
        assert math.isclose(claims[mode].static_nees, float(np.nanmean(per_dwell[m])), rel_tol=1e-9)
    assert claims["non_surveyed"].whose == "the decoupled filter's claim"
    assert claims["no_bias"].whose == "the track filter's claim"
    ns = claims["non_surveyed"]
    assert scene.Claim.verdict(ns.static_nees, ns.static_band) == "overconfident" and ns.static_nees > 100
    assert scene.Claim.verdict(ns.bias_nees, ns.bias_band) == "overconfident"
    entries = scene.legend_entries(oracle_view, STYLE, claims)
    notes = texts(entries, "note")
    rings = next(t for t in notes if t.startswith("The rings at the static movers"))
    assert "the decoupled filter's claim in surveyed, non_surveyed (overconfident" in rings
    assert f"{claims['non_surveyed'].static_nees:.3g}" in rings
    foot = next(t for t in notes if t.startswith("Bias footprints of non_surveyed"))
    assert "the decoupled filter's claim (overconfident" in foot and f"{claims['non_surveyed'].bias_nees:.3g}" in foot


def test_legend_of_a_coupled_focus_and_a_partial_fiducial_set():
    """A focus mode with @coupled (parsed, not split on "+"): its first 3 static movers are
    non-surveyed fiducials, the other 2 unused; the footprints are the coupled filter's
    covariance, its bias NEES in band (README: 5.0-5.2)."""
    view = make(PAPER, ("no_bias", "non_surveyed@coupled"), "non_surveyed@coupled", runs=3, used=3)
    assert scene.static_roles(view) == ["non_surveyed"] * 3 + ["unused"] * 2
    assert scene.focus_fiducials(view) == frozenset({"non_surveyed"})
    assert set(scene.fiducial_targets(view)) == set(np.flatnonzero(view.results.is_static)[:3])
    claims = scene.covariance_claims(view.results)
    entries = scene.legend_entries(view, STYLE, claims)
    assert [e.text for e in entries if e.symbol == "◆"] == [scene.ROLE_TEXT["non_surveyed"], scene.ROLE_TEXT["unused"]]
    foot = next(t for t in texts(entries, "note") if t.startswith("Bias footprints of non_surveyed@coupled"))
    assert "the coupled filter's covariance" in foot


def test_legend_lists_tentative_tracks_and_false_reports_under_a_tracker():
    clutter = api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml")
    scn = api.with_overrides(clutter, **{"tracker.association": "gnn"})
    view = make(scn, ("surveyed",), "surveyed", runs=1)
    t = texts(scene.legend_entries(view, STYLE))
    assert any(s.startswith("tentative (unconfirmed) tracks of surveyed") for s in t)
    assert "false reports of the dwell (run 0)" in t
    oracle = make(clutter, ("surveyed",), "surveyed", runs=1)
    t = texts(scene.legend_entries(oracle, STYLE))
    assert not any("tentative" in s for s in t) and "false reports of the dwell (run 0)" in t


def test_follow_view_holds_the_target_its_ellipse_and_neighbours(oracle_view):
    """A followed target's view is 2-10 km across, covers its drawn tracks' magnified ellipses
    and the neighbours within FOLLOW_NEIGHBOUR_KM, and looks at the target."""
    v = oracle_view
    k = v.times_s.size - 1
    truth = v.truth_en_m[k]
    drawn = truth[None] + 100.0 * (v.track_en_m[k] - truth[None])
    for j in v.mover_index:
        half = scene.follow_half_km(v, k, j, drawn, 100.0)
        assert scene.FOLLOW_MIN_HALF_KM <= half <= scene.FOLLOW_MAX_HALF_KM
        d_km = np.linalg.norm(truth - truth[j], axis=1) / 1000.0
        near = d_km[(d_km > 0) & (d_km <= scene.FOLLOW_NEIGHBOUR_KM)]
        if near.size and near.max() * 1.15 <= scene.FOLLOW_MAX_HALF_KM:
            assert half >= near.max()
        valid = v.track_valid[k, :, j]
        r_km = 2 * 100.0 * np.sqrt(np.linalg.eigvalsh(v.track_cov_m2[k, valid, j]).max()) / 1000.0
        assert half >= min(r_km, scene.FOLLOW_MAX_HALF_KM)
        pose = scene.follow_pose(v.geometry, truth[j] / 1000.0, half)
        assert np.allclose(pose.look_at_km[:2], truth[j] / 1000.0)
        assert inside_polygon(truth[j][None] / 1000.0 + np.array([[half, half], [-half, -half]]) * 0.99,
                              pose.ground_footprint_km(scene.OPENING_ASPECT * scene.FREE_WIDTH)).all()


# ------------------------------------------------------------------ in the browser

viser = pytest.importorskip("viser")
from app import browser as br  # noqa: E402

REASON = br.missing_reason()


@pytest.fixture(scope="module")
def page_on_dashboard():
    if REASON is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests under CI=true: {REASON}", pytrace=False)
        pytest.skip(f"browser tests skipped: {REASON}")
    from app import screenshots

    with screenshots.served(runs=3, seed=1) as (dash, url, b):
        page = screenshots.open_page(b, url)
        yield dash, page
        page.close()


def _camera(dash, timeout_s=20.0):
    """The one client's camera (position, look_at) as its browser last reported it."""
    import time

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        clients = list(dash.server.get_clients().values())
        if clients:
            return clients[0]
        time.sleep(0.05)
    raise AssertionError("no client connected")


def _wait_camera(client, want_look_at, timeout_s=20.0):
    import time

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if np.allclose(client.camera.look_at, want_look_at, atol=1e-3):
            return np.array(client.camera.position), np.array(client.camera.look_at)
        time.sleep(0.05)
    raise AssertionError(f"camera look_at {client.camera.look_at} never reached {want_look_at}")


def test_browser_opens_on_the_region_with_the_legend_shown(page_on_dashboard, tmp_path):
    """In Chromium at 1600 x 1000: the legend's text is visible on load (the Map folder stays
    closed), and the browser's camera looks at the region box's centre from the opening view's
    direction, its picture covering the region and no racetrack; one click on "whole theatre"
    frames the racetracks, one on "surveillance region" comes back."""
    from app import screenshots

    dash, page = page_on_dashboard
    for text in ("Truth (black)", "Tracks of run 0", "Bias footprints of surveyed"):
        assert page.get_by_text(text).first.is_visible()
    assert not page.get_by_text("magnify track errors ×").first.is_visible()  # inside the closed Map folder
    g = dash.view.geometry
    client = _camera(dash)
    expected = scene.opening_pose(g)
    pos, look = _wait_camera(client, expected.look_at_km)
    lo, hi = scene.region_box_km(g)
    assert np.all(look[:2] >= lo) and np.all(look[:2] <= hi)
    back = (pos - look) / np.linalg.norm(pos - look)
    want = np.subtract(expected.position_km, expected.look_at_km)
    assert np.allclose(back, want / np.linalg.norm(want), atol=1e-3)
    seen = scene.CameraPose(tuple(pos), tuple(look), float(client.camera.fov))
    aspect = float(client.camera.aspect)
    assert inside_polygon(scene.region_points_km(g), seen.ground_footprint_km(aspect)).all()
    for orbit in g.orbit_en_m:
        assert not inside_polygon(np.asarray(orbit) / 1000.0, seen.ground_footprint_km(aspect)).any()
    screenshots.opening_view(page, tmp_path / "opening_view.png")
    assert (tmp_path / "opening_view.png").stat().st_size > 50000

    page.get_by_role("button", name="whole theatre", exact=True).click()
    theatre = dash.map.pose_for(client, "theatre")
    pos, look = _wait_camera(client, theatre.look_at_km)
    wide = scene.CameraPose(tuple(pos), tuple(look), float(client.camera.fov)).ground_footprint_km(aspect)
    for orbit in g.orbit_en_m:
        assert inside_polygon(np.asarray(orbit) / 1000.0, wide).all()
    page.get_by_role("button", name="surveillance region", exact=True).click()
    _wait_camera(client, dash.map.pose_for(client, "region").look_at_km)
