"""Architecture issue, item 6: what used to fail silently now says so.

- the tracker's dropped branches and tracks (slot pool full) reach the notes that the command
  line prints and the page shows;
- a dashboard computation error keeps its traceback in the server log while the page shows one
  line;
- the world cache is bounded and safe to share between threads.
"""
import threading
from pathlib import Path

import pytest

from core import api
from core.commands import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def clutter():
    return api.load_scenario(ROOT / "scenarios" / "paper_eds1_clutter.toml")


def test_dropped_tracks_reach_the_notes_and_the_command_line(clutter, tmp_path, capsys):
    """One slot per mode and run on the clutter file (8 targets, ~3 false reports a dwell): the
    tracker must drop new tracks; the note names the count and the key to raise."""
    tight = api.with_overrides(clutter, **{"tracker.association": "gnn", "tracker.max_tracks": 1})
    res = api.run(tight, ("surveyed",), runs=1)
    dropped = int(res.est.tracker.dropped[0])  # per mode
    assert dropped > 0
    assert any(f"{dropped} track branches or new tracks" in n and f"surveyed {dropped}" in n
               and "raise tracker.max_tracks" in n for n in res.notes())
    assert res.summary().query("target == 'all_movers'")["dropped_tracks"].tolist() == [dropped]
    roomy = api.run(api.with_overrides(clutter, **{"tracker.association": "gnn"}), ("surveyed",), runs=1)
    assert roomy.est.tracker.dropped.tolist() == [0] and not any("dropped" in n for n in roomy.notes())
    f = tmp_path / "tight.toml"
    f.write_text(api.scenario_to_toml(tight))
    assert cli.main(["run", "--scenario", str(f), "--modes", "surveyed", "--runs", "1", "--out",
                     str(tmp_path / "o")]) == 0
    assert "note: " in capsys.readouterr().out


def test_a_dashboard_error_keeps_its_traceback_in_the_log(capsys):
    viser = pytest.importorskip("viser")
    from app.dashboard import Dashboard

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    dash = Dashboard(server, runs=1)
    try:
        assert dash.worker.wait_idle(120)
        capsys.readouterr()
        tb = 'Traceback (most recent call last):\n  File "x.py", line 1, in f\nKeyError: boom'
        dash._on_error(1, None, KeyError("boom"), tb)  # the worker's error callback
        err = capsys.readouterr().err
        assert 'File "x.py", line 1, in f' in err  # the log has the traceback
        shown = dash.status.error  # the page: one line in the error box
        assert "\n" not in shown and "boom" in shown and "boom" in dash.status.error_box.content
        dash._on_error(2, None, ValueError("runs = 0: must be"), tb)
        assert "Traceback" not in capsys.readouterr().err  # a refusal is no failure: no traceback
        assert dash.status.error == "runs = 0: must be"
    finally:
        dash.close()
        server.stop()


def test_the_world_cache_is_bounded_and_shared_safely():
    base = api.load_scenario(ROOT / "scenarios" / "paper_eds1.toml")
    cache = api._WorldCache(size=3)
    built = []

    def builder(i):
        def build():
            built.append(i)
            return object()
        return build

    first = [cache.get_or_build(i, builder(i)) for i in range(5)]
    assert len(cache) == 3 and built == [0, 1, 2, 3, 4]
    assert cache.get_or_build(4, builder(99)) is first[4] and built[-1] == 4  # kept, not rebuilt
    cache.get_or_build(0, builder(0))  # evicted earlier (least recently used): built again
    assert built[-1] == 0
    # threads preparing the same scenario get one and the same world
    worlds = []
    threads = [threading.Thread(target=lambda: worlds.append(api.prepare(base))) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(worlds) == 6 and all(w is worlds[0] for w in worlds)
