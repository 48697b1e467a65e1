"""The Rerun bridge fed by real Zenoh sessions: the .rrd it writes holds the expected
entities, every probe sample of the critical probes, every snapshot and every impact; the
blueprint file loads; `slosh mcap to-rrd` writes the same entities from a recording."""

from __future__ import annotations

import sqlite3
import threading
import time
from collections import Counter
from pathlib import Path

import h5py
import rerun.chunk as rrc

from dashboards.entities import CRITICAL, probe_path
from services.publisher import StreamOptions, ZenohSink
from tests.services import synthetic
from tests.services.conftest import free_port
from tests.services.test_pipeline import CASE, wait_closed

N_STEPS = 20_000


def rows(path: Path) -> Counter:
    out: Counter = Counter()
    for ch in rrc.RrdReader(str(path)).stream():
        out[(ch.entity_path, ch.is_static)] += ch.num_rows
    return out


def test_live_bridge_writes_every_entity(stack, tmp_path):
    ana = stack.start("service", "analytics", "--out", str(tmp_path / "ana"), "--connect", stack.endpoint, name="analytics")
    ana.wait_for("listening on")
    viewer = stack.start("service", "viewer", "--job", "view", "--connect", stack.endpoint, "--port", str(free_port()),
                         "--rrd", str(tmp_path / "rrd"), "--memory-limit", "64MiB", name="viewer")
    viewer.wait_for("slosh viewer: slosh/view")
    sink = ZenohSink(StreamOptions(job="view", connect=[stack.endpoint], creds=stack.creds("solver"),
                                   out_dir=str(tmp_path / "run"), job_key=stack.job_key("view"), linger=30.0))
    sink.connect()
    played: dict = {}
    player = threading.Thread(target=lambda: played.update(
        snaps=synthetic.play([sink], N_STEPS, steps_per_s=10_000, snapshot_every=4)))
    player.start()  # the sink lingers (meta queryable, caches) 30 s after the last step
    end = time.monotonic() + 60
    while not (tmp_path / "ana" / "view" / "stats.json").exists() and time.monotonic() < end:
        time.sleep(0.2)
    time.sleep(2.0)
    assert viewer.stop() == 0, viewer.text()
    # a viewer restarted while the job is up backfills its impacts and statistics from the
    # analytics' publisher caches (before, it showed only what came after its start)
    late = stack.start("service", "viewer", "--job", "view", "--connect", stack.endpoint, "--port", str(free_port()),
                       "--rrd", str(tmp_path / "rrd-late"), "--memory-limit", "64MiB", name="viewer-late")
    late.wait_for("slosh viewer: slosh/view")
    time.sleep(4.0)
    assert late.stop() == 0, late.text()
    player.join(60)
    snaps = played["snaps"]
    con = sqlite3.connect(tmp_path / "ana" / "view" / "impacts.sqlite")
    n_impacts = con.execute("SELECT count(*) FROM impacts").fetchone()[0]
    con.close()
    r = rows(tmp_path / "rrd" / "view.rrd")
    assert n_impacts > 10
    assert r[("/impacts/events", False)] == n_impacts, (r, n_impacts)
    done = next(l for l in viewer.text().splitlines() if l.startswith("viewer: done"))
    skipped = int(done.split("clouds skipped ")[1].split(",")[0])  # superseded by a newer cloud in the queue
    assert r[("/world/tank/particles", False)] + skipped + sink.snapshots_dropped == snaps, done
    for name in CRITICAL["iw"]:
        assert r[("/" + probe_path(name), False)] == N_STEPS, name
    for path in ("/world/tank/geometry", "/world/tank/probes", "/legend", "/impacts/history", "/impacts/counts"):
        assert r[(path, True)] >= 1, path
    assert r[("/status", False)] >= 1 and r[("/world/tank", False)] >= 1
    assert "viewer: done, lag" in viewer.text()
    late_rows = rows(tmp_path / "rrd-late" / "view.rrd")
    assert late_rows[("/impacts/events", False)] == n_impacts, (late_rows, n_impacts)
    assert late_rows[("/world/tank/geometry", True)] >= 1


def test_blueprint_file_loads(stack, tmp_path):
    r = stack.run("service", "viewer", "--save-blueprint", str(tmp_path / "slosh.rbl"))
    assert r.returncode == 0, r.stderr
    reader = rrc.RrdReader(str(tmp_path / "slosh.rbl"))
    assert reader.blueprints() and not reader.recordings()


def test_mcap_to_rrd(stack, tmp_path):
    stack.recorder(tmp_path / "rec")
    out = tmp_path / "run"
    r = stack.run("run", *CASE, "--set", "time.t_end=0.3", "--out", str(out), "--quiet", "--threads", "1",
                  "--stream", "--job", "torrd", "--connect", stack.endpoint)
    assert r.returncode == 0, r.stderr
    wait_closed(tmp_path / "rec" / "torrd")
    r = stack.run("mcap", "to-rrd", str(tmp_path / "rec" / "torrd"), "--out", str(tmp_path / "x.rrd"))
    assert r.returncode == 0, r.stderr
    counts = rows(tmp_path / "x.rrd")
    n_snap = len(list((out / "snapshots").glob("*.h5")))
    assert counts[("/world/tank/particles", False)] == n_snap
    with h5py.File(out / "probes.h5") as f:
        n = len(f["step"])
        names = list(f.attrs["probe_names"])
    assert all(counts[("/" + probe_path(p), False)] == n for p in names[:4])
    r = stack.run("mcap", "to-rrd", str(tmp_path / "nothing"), "--out", str(tmp_path / "y.rrd"))
    assert r.returncode == 2 and "no such file" in r.stderr
