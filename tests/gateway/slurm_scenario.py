"""The Slurm launcher against a real single-node Slurm, run by tests/gateway/test_slurm.py
inside a network namespace of its own (``unshare --net``: only loopback, plus an address-only
bridge so the daemons' wildcard listen sockets resolve). ``python -m tests.gateway.slurm_scenario DIR``
exits 0 when every step held; each step prints one line, with the seconds since the previous one.
Waits are overlapped where the steps are independent: step 2b's job runs beside step 2's, step 4's
job is submitted during 2b and waits for Slurm's signal while they end, and step 1's uninterrupted
reference run goes on outside Slurm meanwhile (compared at the end)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

from tests.gateway.slurm_cluster import SlurmCluster
from tests.gateway.test_api import QUICK, VIEW, call, start_gateway, wait_state

SLOSH = str(Path(sys.executable).parent / "slosh")


_last = [time.monotonic()]


def step(text: str) -> None:
    """One line per step, with the seconds since the previous one (where the test's time goes)."""
    now = time.monotonic()
    print(f"[{time.strftime('%H:%M:%S')} +{now - _last[0]:5.1f} s] {text}", flush=True)
    _last[0] = now


def gone(cluster: SlurmCluster, ids: list[str], within: float) -> str:
    """squeue once none of ``ids`` is in it, or at ``within`` s (what it says then)."""
    end = time.monotonic() + within
    while True:
        q = squeue(cluster)
        if not any(i in q for i in ids) or time.monotonic() >= end:
            return q
        time.sleep(0.1)


def squeue(cluster: SlurmCluster) -> str:
    return subprocess.run(["squeue", "-h", "-o", "%i %T %j"], env=cluster.env, capture_output=True, text=True).stdout


def slurm_id(data: Path, jid: str) -> str:
    import sqlite3

    with sqlite3.connect(data / "jobs.sqlite") as con:
        return con.execute("SELECT slurm_id FROM jobs WHERE id = ?", (jid,)).fetchone()[0]


def main(root: Path) -> int:
    cluster = SlurmCluster(root / "slurm")
    gateways: list[subprocess.Popen] = []
    procs: list[subprocess.Popen] = []
    try:
        cluster.start()
        step(f"slurm up: node {cluster.node_state()}")
        # squeue every 0.5 s rather than the launcher's default 2 s: each state the test waits for
        # shows sooner (the default is for a shared slurmctld)
        env = {**cluster.env, "SLOSH_GATEWAY_LAUNCHER": "slurm", "SLOSH_GATEWAY_SLURM_POLL": "0.5"}
        data, port = root / "gw", 18080
        data.mkdir()
        base = f"http://127.0.0.1:{port}"
        gateways.append(start_gateway(data, port, env=env))

        # 1. pause and resume under Slurm, 2 ranks: the final history equals an uninterrupted run
        over = QUICK["overrides"][:1] + ["time.t_end=1"]  # 889 steps: the pause comes at about 100
        code, job, _ = call(base, "POST", "/v1/jobs", {"case": "sloshing-2d", "overrides": over, "ranks": 2})
        assert code == 201, job
        jid = job["jobID"]
        wait_state(base, jid, {"running"}, 120)
        first = slurm_id(data, jid)
        assert first in squeue(cluster), squeue(cluster)
        step(f"job {jid} running as Slurm job {first}")
        end = time.monotonic() + 60
        while (call(base, "GET", f"/v1/jobs/{jid}", token=VIEW)[1].get("progress") or {}).get("steps", 0) < 50:
            assert time.monotonic() < end, "no progress under Slurm"
            time.sleep(0.3)
        assert call(base, "POST", f"/v1/jobs/{jid}/pause")[1]["status"] == "pausing"
        j = wait_state(base, jid, {"paused", "failed", "completed"}, 120)
        assert j["status"] == "paused", j
        run = json.loads((data / "jobs" / jid / "run.json").read_text())
        assert run["state"] == "paused" and list((data / "jobs" / jid / "checkpoints").glob("*.h5")), run
        dec = run["decomposition"]  # the template launches the bisection's ranks as it did the slabs
        assert dec["method"] == "rcb" and len(dec["per_rank"]) == 2 and all(r["neighbours"] for r in dec["per_rank"]), dec
        q = gone(cluster, [first], within=1.0)
        assert first not in q, f"the paused job still holds its allocation: {q}"
        step(f"paused at step {run['steps']}: checkpoint written, Slurm job {first} gone")
        assert call(base, "POST", f"/v1/jobs/{jid}/resume")[1]["status"] == "queued"
        j = wait_state(base, jid, {"completed", "failed"}, 300)
        assert j["status"] == "completed", (j, (data / "jobs" / jid / "job.log").read_text()[-3000:])
        second = slurm_id(data, jid)
        assert second != first, "resume is a new submission"
        log = (data / "jobs" / jid / "job.log").read_text()
        assert f"slurm job {first} " in log and f"slurm job {second} " in log, log[-2000:]
        step(f"resumed as Slurm job {second}, completed")
        resumed = data / "jobs" / jid / "probes.h5"  # compared with an uninterrupted run later

        # 2. the gateway killed mid-run: Slurm keeps the job, the restarted gateway reconciles it
        killed = call(base, "POST", "/v1/jobs", {"case": "sloshing-2d", "overrides": QUICK["overrides"][:1] + ["time.t_end=4"]})[1]["jobID"]
        wait_state(base, killed, {"running"}, 120)
        gateways[-1].kill()
        gateways[-1].wait()
        time.sleep(3.0)
        gateways.append(start_gateway(data, port, env=env))
        assert call(base, "GET", f"/v1/jobs/{killed}", token=VIEW)[1]["status"] in ("running", "completed")

        # 2b. the controller restarted mid-run (squeue waits or fails meanwhile; nothing is concluded
        # from that): a second 1-rank job, on the node's other CPU while step 2's runs on
        restarted = call(base, "POST", "/v1/jobs", {"case": "sloshing-2d", "overrides": QUICK["overrides"][:1] + ["time.t_end=6"]})[1]["jobID"]
        wait_state(base, restarted, {"running"}, 120)
        cluster.restart_controller(down=6.0)
        assert call(base, "GET", f"/v1/jobs/{restarted}", token=VIEW)[1]["status"] in ("running", "completed")

        # 4 (submitted now, so that its wait for Slurm's signal overlaps the end of steps 2 and 2b;
        # it pends until one of their CPUs is free). The time limit: a checkpoint before it, then a
        # new submission from that checkpoint. Its own gateway and data. A 1-minute limit (Slurm's
        # least) and USR1 20 s before it: slurmctld looks at time limits every 30 s (PERIODIC_TIMEOUT)
        # and sends the signal at the first look within grace + 30 s of the limit (sbatch(1)
        # --signal: "up to 60 s early"), so 10 to 40 s into the run: never as the batch script starts
        # (seen once with a 2-minute limit and 90 s: the job died of signal 10 at 64 ms), and at
        # least 20 s before the limit for the checkpoint.
        ldata, lport = root / "gw-limit", 18081
        ldata.mkdir()
        lbase = f"http://127.0.0.1:{lport}"
        gateways.append(start_gateway(ldata, lport, env={**env, "SLOSH_GATEWAY_SLURM_TIME": "1",
                                                          "SLOSH_GATEWAY_SLURM_GRACE": "20"}))
        limited = call(lbase, "POST", "/v1/jobs", {"case": "sloshing-2d", "overrides": QUICK["overrides"][:1] + ["time.t_end=200"]})[1]["jobID"]
        t0 = time.monotonic()

        assert wait_state(base, killed, {"completed", "failed"}, 300)["status"] == "completed"
        step("gateway SIGKILLed mid-run and restarted: the Slurm job completed and shows completed")
        assert wait_state(base, restarted, {"completed", "failed"}, 300)["status"] == "completed"
        step("slurmctld restarted mid-run (6 s down): the job stayed running and completed")

        # step 1's uninterrupted 2-rank run, outside Slurm, while step 4 waits for Slurm's signal
        ref = root / "ref"
        procs.append(subprocess.Popen([SLOSH, "run", "sloshing-2d", *sum((["--set", o] for o in over), []), "--ranks", "2",
                                       "--threads", "1", "--out", str(ref), "--quiet"], stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, env=os.environ))
        wait_state(lbase, limited, {"running"}, 120)
        first = slurm_id(ldata, limited)
        end = t0 + 150
        while slurm_id(ldata, limited) in (first, None):
            assert time.monotonic() < end, f"no resubmission before the time limit: {call(lbase, 'GET', f'/v1/jobs/{limited}', token=VIEW)[1]}"
            time.sleep(0.5)
        j = wait_state(lbase, limited, {"running"}, 120)
        end = time.monotonic() + 60
        while json.loads((ldata / "jobs" / limited / "run.json").read_text()).get("epoch") != 1:  # the resumed run's
            assert time.monotonic() < end, (ldata / "jobs" / limited / "run.json").read_text()
            time.sleep(0.3)
        log = (ldata / "jobs" / limited / "job.log").read_text()
        new = slurm_id(ldata, limited)
        assert "paused at step" in log, log[-2000:]  # checkpointed before the limit
        assert any(f"slurm job {new} on" in ln and " resume " in ln for ln in log.splitlines()), log[-2000:]
        assert "time limit" in (j["message"] or ""), j
        step(f"checkpointed before a 1-minute limit ({time.monotonic() - t0:.0f} s after the submission) and resubmitted as Slurm job "
             f"{slurm_id(ldata, limited)}: {j['message'] or ''}")
        assert call(lbase, "POST", f"/v1/jobs/{limited}/cancel")[0] == 200
        assert wait_state(lbase, limited, {"cancelled", "failed", "completed"}, 120)["status"] == "cancelled"

        # 3. cancel a running job (scancel --signal=INT) and a pending one (scancel)
        long = {"case": "sloshing-2d", "overrides": QUICK["overrides"][:1] + ["time.t_end=60"], "ranks": 2}
        a = call(base, "POST", "/v1/jobs", long)[1]["jobID"]
        wait_state(base, a, {"running"}, 120)
        b = call(base, "POST", "/v1/jobs", long)[1]["jobID"]  # the node's 2 CPUs are taken: pending
        end = time.monotonic() + 30
        while "PENDING" not in squeue(cluster):
            assert time.monotonic() < end, squeue(cluster)
            time.sleep(0.3)
        assert call(base, "GET", f"/v1/jobs/{b}", token=VIEW)[1]["status"] == "queued"
        sid_b = slurm_id(data, b)
        assert call(base, "POST", f"/v1/jobs/{b}/cancel")[1]["status"] == "cancelled"
        assert call(base, "POST", f"/v1/jobs/{a}/cancel")[0] == 200
        assert wait_state(base, a, {"cancelled", "failed", "completed"}, 120)["status"] == "cancelled"
        q = gone(cluster, [sid_b, slurm_id(data, a)], within=1.0)
        assert sid_b not in q and slurm_id(data, a) not in q, q
        assert json.loads((data / "jobs" / a / "run.json").read_text())["state"] == "cancelled"
        step("cancelled a running job (run.json cancelled) and a pending one (gone from squeue)")

        _, err = procs[-1].communicate(timeout=600)
        assert procs[-1].returncode == 0, err
        with h5py.File(resumed) as fa, h5py.File(ref / "probes.h5") as fb:
            assert np.array_equal(fa["step"][()], fb["step"][()]) and np.array_equal(fa["pressure"][()], fb["pressure"][()])
        step("step 1's paused and resumed run: probes.h5 identical to an uninterrupted 2-rank run")
        step("all Slurm launcher steps held")
        return 0
    finally:
        for g in gateways + procs:
            if g.poll() is None:
                g.terminate()
                g.wait(30)
        cluster.stop()


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
