"""The soak (issue 15): the whole stack (`slosh up`), two jobs, a random schedule of faults
for a chosen duration, then the checks. Not a unit test: run it by hand, for an hour or more:

    .venv/bin/python tests/soak/soak.py --minutes 60 --out /tmp/soak

What happens, in order:

1. ``slosh up --foreground --data OUT/stack`` (its supervisor restarts a service that dies);
   the ports are the stack's defaults (7447, 8080, 9876, 9090), which must be free.
2. Two jobs through the REST API: ``sloshing-2d`` on 2 ranks and ``lng-sw-2d-quick`` on 1
   (ending 1 s before its sea-state record does, through its most violent seconds), their ``time.t_end`` sized from a short calibration run so that the jobs take about 40 %
   of the duration and their uninterrupted reference runs (one after the other) the rest.
3. Until the fault window ends (the duration less the time the reference runs need), every
   ``--every`` seconds (random, mean 25 s) one of: pause a running job (resumed 5-30 s
   later), kill -9 a service (recorder, analytics, viewer, gateway), kill -9 a rank of a job
   (the job fails; it is resumed through the API, issue 15's resume of a failed job), kill -9
   the router. One job is cancelled at a random time in the last third of the window.
4. Every paused or failed job is resumed; the script waits for both to end.
5. The checks: each job's ``probes.h5`` equals the uninterrupted run's (bit for bit; the
   cancelled one as a prefix), each recording verifies against its ``probes.h5`` (``slosh
   mcap verify``), and the live impacts in the analytics' SQLite equal ``slosh pot`` on the
   run's ``probes.h5``.

The summary (faults injected, each check's result, wall times) is written to
``OUT/soak.json`` and printed; the exit code is 0 only when every check holds.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import h5py
import numpy as np

HERE = Path(__file__).resolve().parents[2]
SLOSH = str(Path(sys.executable).parent / "slosh")
BASE = "http://127.0.0.1:8080"
SERVICES = ("recorder", "analytics", "viewer", "gateway")
JOBS = [("sloshing-2d", 2, ["resolution.H_over_dr=20", "output.checkpoint_every=200", "output.snapshot_every=0.5"]),
        # calibrated from the start of its sea-state record; the job itself ends 1 s before the
        # record does (``ending_offset``), so that it runs through the record's most violent 5 s
        # (at 1689.4 s of 1700) and has impacts to compare (run 2, from the calm start, had none)
        ("lng-sw-2d-quick", 1, ["motion.time_offset=0", "output.checkpoint_every=200", "output.snapshot_every=0.5"])]


def ending_offset(name: str, overrides: list[str], t_end: float) -> list[str]:
    """The overrides of a sea-state job moved to end 1 s before its record ends."""
    from solver.library import load_case

    motion = load_case(name).motion
    if getattr(motion, "record", None) is None:
        return overrides
    start = max(0.0, motion.record - 1.0 - t_end)
    return [o for o in overrides if not o.startswith("motion.time_offset=")] + [f"motion.time_offset={start:.2f}"]


def log(msg: str) -> None:
    print(f"[soak {time.strftime('%H:%M:%S')}] {msg}", flush=True)


class Api:
    def __init__(self, token: str):
        self.token = token

    def call(self, method: str, path: str, body=None, tries: int = 60):
        """A REST call that waits out a gateway being restarted (connection refused)."""
        for _ in range(tries):
            req = urllib.request.Request(BASE + path, method=method,
                                         data=None if body is None else json.dumps(body).encode(),
                                         headers={"Content-Type": "application/json",
                                                  "Authorization": f"Bearer {self.token}"})
            try:
                with urllib.request.urlopen(req, timeout=30) as r:
                    return r.status, json.loads(r.read() or b"null")
            except urllib.error.HTTPError as e:
                return e.code, json.loads(e.read() or b"null")
            except OSError:
                time.sleep(1.0)
        raise RuntimeError(f"{method} {path}: the gateway did not answer")

    def job(self, jid: str) -> dict:
        return self.call("GET", f"/v1/jobs/{jid}")[1]


def stack_pids(home: Path) -> dict[str, int]:
    """The stack's service processes (by SLOSH_HOME in their environment and their command)."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / "environ").read_bytes().split(b"\0")
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        # a console script runs as `python .../bin/slosh ARGS`: the arguments follow the script
        i = next((k for k, c in enumerate(cmd) if c.endswith(b"/slosh")), None)
        if f"SLOSH_HOME={home}".encode() not in env or i is None:
            continue
        args = [c.decode() for c in cmd[i + 1:] if c]
        if args[:1] == ["router"]:
            out["router"] = int(d.name)
        elif args[:1] == ["service"] and len(args) > 1:
            out[args[1]] = int(d.name)
        elif args[:1] == ["gateway"]:
            out["gateway"] = int(d.name)
    return out


def rank_pids(out_dir: str) -> list[int]:
    """The solver processes of a job: its ranks under mpiexec, or the one process of 1 rank."""
    procs = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        procs[int(d.name)] = (cmd, ppid)
    mine = {p: c for p, (c, _) in procs.items() if out_dir in c and "mpiexec" not in c and "hydra" not in c}
    # ranks are children of mpiexec.gforker (local runs) or of hydra's proxy (in Slurm)
    ranks = [p for p in mine if any(m in procs.get(procs[p][1], ("", 0))[0] for m in ("hydra_pmi_proxy", "mpiexec"))]
    return ranks or list(mine)


def calibrate(name: str, ranks: int, overrides: list[str], tmp: Path) -> float:
    """Simulated seconds per wall second of this job alone on this machine: two short runs,
    so that the start-up (imports, mpiexec, the first neighbour list) cancels out."""
    walls = []
    for t_end in (0.2, 0.6):
        out = tmp / f"calib-{name}-{t_end}"
        t0 = time.monotonic()
        sets = [a for o in overrides for a in ("--set", o)]
        r = subprocess.run([SLOSH, "run", name, *sets, "--set", f"time.t_end={t_end}", "--out", str(out), "--quiet",
                            "--ranks", str(ranks), "--threads", "1"], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"calibration of {name} failed: {r.stderr}")
        walls.append(time.monotonic() - t0)
    return 0.4 / max(walls[1] - walls[0], 1e-3)


def reference(name: str, ranks: int, overrides: list[str], t_end: float, out: Path) -> subprocess.Popen:
    sets = [a for o in overrides for a in ("--set", o)]
    return subprocess.Popen([SLOSH, "run", name, *sets, "--set", f"time.t_end={t_end}", "--out", str(out), "--quiet",
                             "--ranks", str(ranks), "--threads", "1"], stdout=subprocess.DEVNULL,
                            stderr=open(out.parent / f"{out.name}.log", "w"))


def probes(path: Path):
    with h5py.File(path, "r") as f:
        return f["step"][()], f["pressure"][()], f["motion"][()]


def impacts_equal(job_dir: Path, cancelled: bool) -> tuple[bool, str]:
    """The live record equals ``slosh pot`` on the run's probes.h5; for a cancelled run the
    offline pass also closes the impacts still open at the cut (at most one per probe)."""
    db = job_dir / "analytics" / "impacts.sqlite"
    if not db.exists():
        return False, f"no {db}"
    con = sqlite3.connect(db)
    live = con.execute("SELECT probe, step, p_max FROM impacts ORDER BY probe, step").fetchall()
    con.close()
    sys.path.insert(0, str(HERE))
    from services.analytics.core import Settings
    from services.analytics.offline import analyse

    job = analyse(job_dir / "probes.h5", Settings())
    ref = sorted((i.probe, i.step, i.p_max) for i in job.impacts)
    if cancelled:
        ok = set(live) <= set(ref) and len(ref) - len(live) <= len({i.probe for i in job.impacts})
    else:
        ok = live == ref
    return ok, f"{len(live)} live impacts, {len(ref)} from slosh pot"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--every", type=float, default=25.0, help="mean seconds between faults")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    home = out / "stack"
    t_start = time.monotonic()
    deadline = t_start + args.minutes * 60
    summary: dict = {"minutes": args.minutes, "seed": args.seed, "faults": {}, "checks": {}}

    rates = {name: calibrate(name, ranks, ov, out) for name, ranks, ov in JOBS}
    log(f"calibration (sim s per wall s, alone): {rates}")
    # the jobs share the 2 cores with each other and the services; their references run after
    budget = 0.4 * args.minutes * 60
    t_ends = {name: round(max(1.0, 0.55 * rates[name] * budget), 2) for name, _r, _o in JOBS}
    summary["t_end"] = t_ends

    env = {**os.environ, "SLOSH_HOME": str(home), "SLOSH_GATEWAY_CORES": "3", "SLOSH_GATEWAY_THREADS": "1"}
    sup = subprocess.Popen([SLOSH, "up", "--foreground", "--data", str(home)], env=env, start_new_session=True,
                           stdout=open(out / "supervisor.log", "w"), stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 120
        while not (home / "gateway" / "tokens.json").exists() and time.monotonic() < end:
            time.sleep(0.5)
        tokens = json.loads((home / "gateway" / "tokens.json").read_text())  # {token: role}
        api = Api(next(t for t, role in tokens.items() if role == "operator"))
        api.call("GET", "/healthz")
        jobs = {}
        for name, ranks, ov in JOBS:
            ov = ending_offset(name, ov, t_ends[name])
            st, j = api.call("POST", "/v1/jobs", {"case": name, "overrides": ov + [f"time.t_end={t_ends[name]}"],
                                                  "ranks": ranks})
            assert st == 201, j
            jobs[j["jobID"]] = {"case": name, "ranks": ranks, "overrides": ov, "cancelled": False}
            log(f"submitted {j['jobID']} ({name}, {ranks} rank(s), t_end {t_ends[name]})")
        # the references run one after the other (side by side, 3 ranks on 2 cores took 1862 s
        # in run 2 where 1115 s were planned)
        ref_seconds = sum(t_ends[n] / rates[n] for n, _r, _o in JOBS) * 1.2
        window_end = deadline - ref_seconds
        cancel_at = rng.uniform(t_start + (window_end - t_start) * 2 / 3, window_end)
        cancel_job = rng.choice(sorted(jobs))
        resume_at: dict[str, float] = {}
        faults = summary["faults"]

        def count(kind: str) -> None:
            faults[kind] = faults.get(kind, 0) + 1

        while time.monotonic() < window_end:
            time.sleep(min(rng.expovariate(1.0 / args.every), max(0.0, window_end - time.monotonic())))
            now = time.monotonic()
            states = {jid: api.job(jid) for jid in jobs}
            for jid, j in states.items():  # a state no fault of this schedule explains: said, then resumed
                if j["status"] in ("paused", "failed") and jid not in resume_at and "resume" in j["actions"]:
                    log(f"unexpected {j['status']} {jid}: {j.get('message')}")
                    summary.setdefault("unexpected", []).append([round(now - t_start), jid, j["status"], j.get("message")])
                    resume_at[jid] = now + rng.uniform(5, 30)
            for jid, when in list(resume_at.items()):
                if now >= when and states[jid]["status"] in ("paused", "failed"):
                    st, j = api.call("POST", f"/v1/jobs/{jid}/resume")
                    log(f"resume {jid}: {st} {j.get('status', j)}")
                    del resume_at[jid]
            if not jobs[cancel_job]["cancelled"] and now >= cancel_at:
                live = [jid for jid, j in states.items() if j["status"] not in ("completed", "failed", "cancelled")]
                cancel_job = cancel_job if cancel_job in live else (rng.choice(live) if live else cancel_job)
                st, j = api.call("POST", f"/v1/jobs/{cancel_job}/cancel")
                log(f"cancel {cancel_job}: {st} {j.get('status', j)}")
                jobs[cancel_job]["cancelled"] = st == 200
                if st == 200:
                    count("cancel")
                else:
                    cancel_at = float("inf")  # nothing left to cancel
                continue
            running = [jid for jid, j in states.items() if j["status"] == "running"]
            kind = rng.choice(["pause", "service", "service", "rank", "router"])
            if kind == "pause" and running:
                jid = rng.choice(running)
                st, j = api.call("POST", f"/v1/jobs/{jid}/pause")
                log(f"pause {jid}: {st} {j.get('status', j)}")
                resume_at[jid] = now + rng.uniform(5, 30)
                count("pause")
            elif kind == "service":
                name = rng.choice(SERVICES)
                pid = stack_pids(home).get(name)
                if pid:
                    os.kill(pid, signal.SIGKILL)
                    log(f"kill -9 {name} ({pid})")
                    count(f"kill {name}")
            elif kind == "rank" and running:
                jid = rng.choice(running)
                pids = rank_pids(str(home / "gateway" / "jobs" / jid))
                if pids and list((home / "gateway" / "jobs" / jid / "checkpoints").glob("ckpt_*.h5")):
                    pid = rng.choice(pids)
                    os.kill(pid, signal.SIGKILL)
                    log(f"kill -9 a rank of {jid} ({pid} of {pids})")
                    resume_at[jid] = now + rng.uniform(5, 20)
                    count("kill rank")
            elif kind == "router":
                pid = stack_pids(home).get("router")
                if pid:
                    os.kill(pid, signal.SIGKILL)
                    log(f"kill -9 router ({pid})")
                    count("kill router")
        log(f"fault window over: {faults}")
        end = time.monotonic() + 4 * 3600
        while time.monotonic() < end:
            states = {jid: api.job(jid) for jid in jobs}
            for jid, j in states.items():
                if j["status"] in ("paused", "failed") and "resume" in j["actions"]:
                    api.call("POST", f"/v1/jobs/{jid}/resume")
            if all(j["status"] in ("completed", "cancelled", "failed") and "resume" not in j["actions"]
                   for j in states.values()):
                break
            time.sleep(5)
        summary["jobs"] = {jid: {**jobs[jid], "status": states[jid]["status"], "message": states[jid]["message"]}
                           for jid in jobs}
        log(f"jobs ended: {summary['jobs']}")
        t_jobs = time.monotonic()
        for jid, j in jobs.items():
            reference(j["case"], j["ranks"], j["overrides"], t_ends[j["case"]], out / f"ref-{jid}").wait()
        summary["reference_wall_s"] = round(time.monotonic() - t_jobs, 1)
        time.sleep(15)  # the recorder closes each job's segment after its final status
        ok = True
        for jid, j in jobs.items():
            run = home / "gateway" / "jobs" / jid
            if not (run / "probes.h5").exists() or not (out / f"ref-{jid}" / "probes.h5").exists():
                summary["checks"][jid] = {"error": "no probes.h5 (see the job's job.log)"}
                ok = False
                continue
            got, ref = probes(run / "probes.h5"), probes(out / f"ref-{jid}" / "probes.h5")
            n = len(got[0])
            same = all(np.array_equal(a, b[:n] if j["cancelled"] else b) for a, b in zip(got, ref))
            v = subprocess.run([SLOSH, "mcap", "verify", str(home / "recordings" / jid), "--against",
                                str(run / "probes.h5")], capture_output=True, text=True)
            imp_ok, imp_txt = impacts_equal(run, j["cancelled"])
            summary["checks"][jid] = {"probes_equal_reference": bool(same), "rows": n, "reference_rows": len(ref[0]),
                                      "verify_exit": v.returncode, "verify_verdict": v.stdout.strip().splitlines()[-1:],
                                      "impacts_equal_pot": imp_ok, "impacts": imp_txt}
            ok &= same and v.returncode == 0 and imp_ok
        summary["ok"] = bool(ok)
    finally:
        sup.send_signal(signal.SIGTERM)
        try:
            sup.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(sup.pid, signal.SIGKILL)
    summary["wall_s"] = round(time.monotonic() - t_start, 1)
    (out / "soak.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    return 0 if summary.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
