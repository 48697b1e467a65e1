"""The Rerun bridge fed by real Zenoh sessions: the .rrd it writes holds the expected
entities, every probe sample of the critical probes, every snapshot and every impact, and the
headline table of the analytics' final statistics; the blueprint file loads; `slosh mcap
to-rrd` writes the same entities from a recording; on the many-impact record the viewer's
headline is `slosh pot`'s (the shared formatter), its chunks few."""

from __future__ import annotations

import math
import sqlite3
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import rerun as rr
import rerun.chunk as rrc

from dashboards.bridge import BridgeOptions
from dashboards.entities import CRITICAL, probe_path
from services.analytics import headline
from services.publisher import StreamOptions, ZenohSink
from services.wire.models import StatsMsg
from tests.services import synthetic
from tests.services.conftest import free_port
from tests.services.test_pipeline import CASE, wait_closed

N_STEPS = 20_000


def rows(path: Path) -> Counter:
    out: Counter = Counter()
    for ch in rrc.RrdReader(str(path)).stream():
        out[(ch.entity_path, ch.is_static)] += ch.num_rows
    return out


def chunks(path: Path) -> Counter:
    out: Counter = Counter()
    for ch in rrc.RrdReader(str(path)).stream():
        out[ch.entity_path] += 1
    return out


def last_text(path: Path, entity: str) -> str:
    """The text of the last TextDocument logged to ``entity``."""
    texts = [t for ch in rrc.RrdReader(str(path)).stream() if ch.entity_path == entity
             for t in ch.to_record_batch().column("TextDocument:text").to_pylist()]
    assert texts, f"no {entity} in {path}"
    return texts[-1][0]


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
    for path in ("/world/tank/geometry", "/world/tank/probes", "/legend", "/impacts/history", "/impacts/table"):
        assert r[(path, True)] >= 1, path
    assert r[("/impacts/peaks/all", False)] + r[("/impacts/peaks/flagged", False)] == n_impacts
    # the viewer's statistics are the analytics' final ones, through the shared formatter
    final = StatsMsg.model_validate_json((tmp_path / "ana" / "view" / "stats.json").read_text())
    assert final.final and headline.markdown(final) in last_text(tmp_path / "rrd" / "view.rrd", "/impacts/table")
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


def test_viewer_shows_the_numbers_of_pot(tmp_path):
    """On the many-impact record: the viewer's headline table is `slosh pot`'s statistics in the
    shared formatter, every impact is in the log and the peaks plot, the headline-over-record
    series carries the 3-hour maximum, and the record's 113,000 probe samples take a
    handful of chunks (the bridge batches columns; before, one chunk per 256-step batch per
    entity)."""
    many = tmp_path / "many"
    synthetic.many_impacts(many)
    pot = subprocess.run([str(Path(sys.executable).parent / "slosh"), "pot", str(many), "--bootstrap", "100",
                          "--format", "json", "--out", str(tmp_path / "pot")], capture_output=True, text=True)
    assert pot.returncode == 0, pot.stderr
    mine = StatsMsg.model_validate_json(pot.stdout)
    out, job, _, n_steps = synthetic.bridge_rrd(many, mine, tmp_path / "many.rrd")
    n = sum(synthetic.MANY.values())
    assert len(job.impacts) == n
    assert headline.markdown(mine) in last_text(out, "/impacts/table")
    r = rows(out)
    assert r[("/impacts/events", False)] == n
    assert r[("/impacts/peaks/all", False)] + r[("/impacts/peaks/flagged", False)] == n
    # the headline over the record: a point per statistics message once a probe has its fit
    assert 2 <= r[("/headline/mpm_3h", False)] <= r[("/impacts/peaks/threshold", False)] == 12 + 1, r
    assert any(row.headline.mpm_3h is not None for row in mine.rows)
    opts = BridgeOptions()
    c = chunks(out)
    for name in CRITICAL["iw"]:
        assert r[("/" + probe_path(name), False)] == n_steps
        assert c["/" + probe_path(name)] <= math.ceil(n_steps / opts.chunk_rows) + 1, c  # + the static style
    assert c["/impacts/events"] <= 2 and c["/impacts/history"] == 1, c
