"""The live analytics service over a real router, fed by a streaming solver, gives exactly
the impacts `slosh pot` finds offline in the run's probes.h5; it persists them in SQLite,
publishes impacts and stats, and a killed service resumes to the same final statistics."""

from __future__ import annotations

import json
import signal
import sqlite3
import threading
import time
from pathlib import Path

import pytest

from services.analytics.core import Settings
from services.analytics.offline import analyse
from services.publisher import StreamOptions, ZenohSink
from services.wire import models
from services.zsession import open_session
from solver.sink import HDF5Sink
from tests.services import synthetic

N_STEPS = 40_000  # 8 s at the model scale of the IW quick case


def wait_final(path: Path, timeout: float = 120.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists():
            return json.loads(path.read_text())
        time.sleep(0.2)
    raise AssertionError(f"no {path} within {timeout} s")


def stored(db: Path):
    con = sqlite3.connect(db)
    rows = con.execute("SELECT probe, step, p_max, p_total, rise_half, decay_threshold, flags FROM impacts ORDER BY seq").fetchall()
    con.close()
    return rows


def offline(run: Path):
    job = analyse(run / "probes.h5", Settings())
    return job, [(i.probe, i.step, i.p_max, i.p_total, i.rise_half, i.decay_threshold, ",".join(i.flags))
                 for i in job.impacts]


def stream(stack, out: Path, job: str, steps_per_s: float | None = None) -> None:
    sink = ZenohSink(StreamOptions(job=job, connect=[stack.endpoint], creds=stack.creds("solver"), out_dir=str(out),
                                   job_key=stack.job_key(job)))
    sink.connect()
    synthetic.play([HDF5Sink(out), sink], N_STEPS, steps_per_s)


def test_engine_finds_the_synthetic_impacts(tmp_path):
    synthetic.play([HDF5Sink(tmp_path)], N_STEPS)
    job, rows = offline(tmp_path)
    _t, _p, hits = synthetic.signals(N_STEPS)
    names = [p.name for p in synthetic.CASE.probes]
    found = {(i.probe, round(i.t_peak, 3)) for i in job.impacts}
    # every planted impact is found at its peak (to one sample), unless two landed within the declustering window
    for j, tp in hits:
        near = [i for i in job.impacts if i.probe == names[j] and abs(i.t_peak - tp) <= job.cfg.min_separation + 0.01]
        assert near, (names[j], tp, sorted(found))
    assert len(job.impacts) <= len(hits)


def test_live_equals_offline(stack, tmp_path):
    ana = stack.start("service", "analytics", "--out", str(tmp_path / "ana"), "--connect", stack.endpoint,
                      name="analytics")
    ana.wait_for("listening on")
    got = []
    out = tmp_path / "run"
    with open_session([stack.endpoint], stack.creds("viewer")) as s:
        sub = s.declare_subscriber("slosh/syn/impacts", lambda smp: got.append(models.ImpactMsg.decode(smp.payload.to_bytes())))
        stats_seen = []
        sub2 = s.declare_subscriber("slosh/syn/stats", lambda smp: stats_seen.append(models.StatsMsg.decode(smp.payload.to_bytes())))
        time.sleep(0.5)
        stream(stack, out, "syn", steps_per_s=20_000)
        final = wait_final(tmp_path / "ana" / "syn" / "stats.json")
        time.sleep(0.5)
        sub.undeclare()
        sub2.undeclare()
    job, ref = offline(out)
    assert len(ref) >= 20
    assert stored(tmp_path / "ana" / "syn" / "impacts.sqlite") == ref
    assert [(m.probe, m.step, m.p_max) for m in got] == [r[:3] for r in ref] and [m.seq for m in got] == list(range(len(ref)))
    assert final["final"] and final["impacts"] == len(ref) and stats_seen and stats_seen[-1].final
    rows = {r.probe: r for r in job.rows(bootstrap=0)}
    for row in final["rows"]:
        assert row["count"] == rows[row["probe"]].count and row["k_ave_3"] == rows[row["probe"]].k_ave[3]
    assert (tmp_path / "ana" / "syn" / "impacts.csv").exists()
    assert (tmp_path / "ana" / "syn" / "report" / "report.md").exists()


def test_killed_service_resumes_to_the_same_statistics(stack, tmp_path):
    ana = stack.start("service", "analytics", "--out", str(tmp_path / "ana"), "--connect", stack.endpoint,
                      name="analytics")
    ana.wait_for("listening on")
    out = tmp_path / "run"
    feeder = threading.Thread(target=stream, args=(stack, out, "k", 5_000))
    feeder.start()
    time.sleep(3.0)
    ana.popen.send_signal(signal.SIGKILL)
    ana.popen.wait()
    time.sleep(1.5)
    ana2 = stack.start("service", "analytics", "--out", str(tmp_path / "ana"), "--connect", stack.endpoint,
                       name="analytics2")
    feeder.join()
    final = wait_final(tmp_path / "ana" / "k" / "stats.json")
    assert "resumed from" in ana2.text()
    job, ref = offline(out)
    assert final["impacts"] == len(ref) and stored(tmp_path / "ana" / "k" / "impacts.sqlite") == ref
    rows = {r.probe: r for r in job.rows(bootstrap=0)}
    assert all(r["k_ave_5"] == rows[r["probe"]].k_ave[5] and r["m_ave_3"] == rows[r["probe"]].m_ave[3]
               for r in final["rows"])


@pytest.mark.parametrize("args,msg", [
    (["--threshold", "1.25"], "give a number with a unit"),
    (["--threshold", "3furlongs"], "unknown unit"),
    (["--static", "XX=lowpass"], "no probe group 'XX'"),
    (["--static", "LC"], "GROUP=MODE"),
])
def test_pot_bad_arguments(stack, tmp_path, args, msg):
    synthetic.play([HDF5Sink(tmp_path)], 2000)
    r = stack.run("pot", str(tmp_path), *args)
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_pot_bad_inputs(stack, tmp_path):
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    junk = tmp_path / "x.mcap"
    junk.write_bytes(b"junk" * 100)
    for path, msg in ((empty, "not a readable HDF5"), (junk, "not an MCAP"), (tmp_path / "nope", "no such file")):
        r = stack.run("pot", str(path))
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_meta_out_dir_is_not_trusted_as_a_path(tmp_path):
    """Where the analytics writes is never just what a meta says: only a run directory of
    this user's on this host (else $SLOSH_HOME/analytics/<job>)."""
    from services.analytics.service import run_directory

    run = tmp_path / "run"
    run.mkdir()
    assert run_directory(str(run)) == (None, "it holds no probes.h5 or run.json: not a run directory")
    (run / "run.json").write_text("{}")
    assert run_directory(str(run)) == (run, None)
    (tmp_path / "link").symlink_to(run)
    assert run_directory(str(tmp_path / "link"))[1] == "it goes through a symbolic link"
    assert run_directory(str(run / ".." / "run"))[1] == "not an absolute normalised path"
    assert run_directory("relative/dir")[1] == "not an absolute normalised path"
    assert run_directory("/no/such/dir") == (None, None)  # a run on another host
    with pytest.raises(ValueError, match="out_dir"):
        models.Meta.model_validate({**_meta_dict(), "out_dir": "/tmp/x\x00y"})
    with pytest.raises(ValueError, match="out_dir"):
        models.Meta.model_validate({**_meta_dict(), "out_dir": "/" + "a" * 5000})


def _meta_dict() -> dict:
    from services.publisher import meta_message

    return json.loads(meta_message(synthetic.meta(), "j", StreamOptions(job="j")).encode())
