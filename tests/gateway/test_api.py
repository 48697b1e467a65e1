"""The gateway over a real HTTP server (uvicorn on 127.0.0.1) with real solver runs, and
every cell of the state x action table."""

from __future__ import annotations

import json
import os
import shutil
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
import pytest

from dashboards.service import _die_with_parent as die_with_parent
from gateway.states import ACTIONS, TABLE, Conflict, after
from services import verify
from solver.states import JobState
from tests.services.conftest import free_port

OP, VIEW = "op-token-for-tests", "viewer-token-for-tests"
QUICK = {"case": "sloshing-2d", "overrides": ["resolution.H_over_dr=16", "time.t_end=1.5"]}


def test_every_cell_of_the_state_table():
    for state in JobState:
        for action in ACTIONS:
            target = TABLE[state][action]
            if target is None:
                with pytest.raises(Conflict, match=f"cannot {action} a job that is {state.value}"):
                    after(state, action)
            else:
                assert after(state, action) == target


def start_gateway(data: Path, port: int, *, env: dict | None = None, connect: str | None = None) -> subprocess.Popen:
    """``slosh gateway`` on 127.0.0.1:port with the test tokens, once /healthz answers."""
    env = {**(env or os.environ), "SLOSH_GATEWAY_TOKENS": f"{OP}:operator,{VIEW}:viewer", "SLOSH_GATEWAY_THREADS": "1",
           "SLOSH_GATEWAY_CORES": "2"}
    cmd = [str(Path(sys.executable).parent / "slosh"), "gateway", "--data", str(data), "--port", str(port)]
    p = subprocess.Popen(cmd + (["--connect", connect] if connect else []), env=env, preexec_fn=die_with_parent,
                         stdout=open(data / f"gateway-{time.monotonic_ns()}.log", "w"), stderr=subprocess.STDOUT)
    end = time.monotonic() + 60
    while time.monotonic() < end:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1)
            return p
        except OSError:
            time.sleep(0.2)
    p.kill()
    raise AssertionError("the gateway did not start")


@pytest.fixture(scope="module")
def gateway(tmp_path_factory):
    data = tmp_path_factory.mktemp("gw")
    port = free_port()
    p = start_gateway(data, port)
    yield f"http://127.0.0.1:{port}", data
    p.terminate()
    p.wait(30)


def call(base, method, path, body=None, token=OP):
    req = urllib.request.Request(base + path, method=method, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json",
                                          **({"Authorization": f"Bearer {token}"} if token else {})})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.loads(r.read() or b"null"), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null"), dict(e.headers)


def wait_state(base, job, states, timeout=300):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        _, j, _ = call(base, "GET", f"/v1/jobs/{job}", token=VIEW)
        if j["status"] in states:
            return j
        time.sleep(0.3)
    raise AssertionError(f"job {job} still {j['status']}, not {states}")


def test_auth_and_bad_input(gateway):
    base, _ = gateway
    assert call(base, "GET", "/v1/jobs", token=None)[0] == 401
    assert call(base, "GET", "/v1/jobs", token="wrong")[0] == 401
    assert call(base, "POST", "/v1/jobs", QUICK, token=VIEW)[0] == 403
    assert call(base, "GET", "/v1/jobs/nope", token=VIEW)[0] == 404
    code, body, _ = call(base, "POST", "/v1/jobs", {"case": "sloshing-2d", "overrides": ["resolution.H_over_dr=-1"]})
    assert code == 422 and "H_over_dr" in json.dumps(body)
    code, body, _ = call(base, "POST", "/v1/jobs", {"case": {"name": "x", "tank": {"kind": "boxx"}}})
    assert code == 422 and "tank" in json.dumps(body)
    assert call(base, "POST", "/v1/jobs", {"case": "sloshing-2d", "ranks": 0})[0] == 422
    assert call(base, "POST", "/v1/jobs", {"case": "sloshing-2d", "bogus": 1})[0] == 422
    # non-finite numbers and booleans for numbers (the class of the case model; json.dumps writes
    # Infinity and NaN, and a raw 1e309 overflows to infinity in the server's JSON parser)
    for body, field in (({"case": "sloshing-2d", "ranks": True}, "ranks"),
                        ({"case": "sloshing-2d", "ranks": 2.0}, "ranks"),
                        ({"case": {"time": {"t_end": float("inf")}}}, "time.t_end"),
                        ({"case": {"fluid": {"c0": float("nan")}}}, "fluid.c0"),
                        ({"case": {"water": {"H": True}}}, "water.H"),
                        ({"case": "sloshing-2d", "overrides": ["time.t_end=1e309"]}, "time.t_end")):
        code, out, _ = call(base, "POST", "/v1/jobs", body)
        assert code == 422 and field in json.dumps(out), (body, code, out)
    # a NUL byte in a path or a query parameter, on every route, with each role
    for path in ("/v1/jobs/x/artifacts/run.json%00.png", "/v1/jobs/a%00b", "/v1/cases/sloshing-2d%00",
                 "/v1/jobs?state=queued%00", "/v1/jobs?limit=1&x%00=1", "/%00", "/healthz%00"):
        for token in (VIEW, OP):
            code, out, _ = call(base, "GET", path, token=token)
            assert code == 422 and "NUL" in out["detail"], (path, code, out)
    # beyond this host's memory (the local launcher): refused with the estimate, nothing queued
    code, out, _ = call(base, "POST", "/v1/jobs", {"case": "lng-iw", "overrides": ["resolution.H_over_dr=1e6"]})
    assert code == 422 and "resolution.H_over_dr" in out["detail"] and "of memory" in out["detail"], out
    raw = urllib.request.Request(base + "/v1/jobs", method="POST", data=b'{"case": {"time": {"t_end": 1e309}}}',
                                 headers={"Content-Type": "application/json", "Authorization": f"Bearer {OP}"})
    try:
        urllib.request.urlopen(raw, timeout=30)
        raise AssertionError("1e309 accepted")
    except urllib.error.HTTPError as e:
        assert e.code == 422 and "time.t_end" in e.read().decode()
    code, body, _ = call(base, "POST", "/v1/jobs", {"case": {"motion": {"kind": "file", "path": "/etc/passwd"}}})
    assert code == 422 and "motion.path" in json.dumps(body)
    assert call(base, "GET", "/v1/cases", token=VIEW)[0] == 200
    assert call(base, "GET", "/v1/cases/sloshing-2d", token=VIEW)[1]["name"] == "sloshing-2d"


def test_the_data_directory_is_owner_only(tmp_path):
    """jobs.sqlite, the tokens and the run directories sit in a directory other local users
    cannot enter, whatever its mode was (here 0755, as a umask of 022 makes it)."""
    data = tmp_path / "data"
    data.mkdir(mode=0o755)
    os.chmod(data, 0o755)
    p = start_gateway(data, free_port())
    try:
        assert os.stat(data).st_mode & 0o777 == 0o700, oct(os.stat(data).st_mode)
        assert (data / "jobs.sqlite").exists()
    finally:
        p.terminate()
        p.wait(30)


def test_secrets_are_owner_only_even_over_a_wider_file(tmp_path):
    """The one writer of keys, passwords and tokens (solver.private.write_private): 0600 also
    when the file was there as 0644; the master key is never overwritten."""
    from solver.private import write_private

    f = tmp_path / "secret"
    f.write_text("old")
    os.chmod(f, 0o644)
    write_private(f, "new")
    assert (f.read_text(), os.stat(f).st_mode & 0o777) == ("new", 0o600)
    with pytest.raises(FileExistsError):
        write_private(f, "other", exclusive=True)
    assert f.read_text() == "new"


def test_slurm_submissions_beyond_the_job_memory_are_refused(tmp_path):
    """With the Slurm launcher the limit is the configured per-job memory, not this host's: a
    case that fits here but not in SLOSH_GATEWAY_JOB_MEMORY is refused with the estimate (nothing
    reaches sbatch)."""
    port = free_port()
    p = start_gateway(tmp_path, port, env={**os.environ, "SLOSH_GATEWAY_LAUNCHER": "slurm",
                                           "SLOSH_GATEWAY_JOB_MEMORY": "1GiB"})
    try:
        base = f"http://127.0.0.1:{port}"
        code, out, _ = call(base, "POST", "/v1/jobs", {"case": "lng-iw", "overrides": ["resolution.H_over_dr=120"]})
        assert code == 422 and "resolution.H_over_dr" in out["detail"] and "SLOSH_GATEWAY_JOB_MEMORY" in out["detail"]
        assert call(base, "GET", "/v1/jobs", token=VIEW)[1]["total"] == 0
    finally:
        p.terminate()
        p.wait(30)


def test_submit_pause_resume_complete_identical(gateway, tmp_path):
    base, data = gateway
    code, job, headers = call(base, "POST", "/v1/jobs", QUICK)
    assert code == 201 and headers["location"] == f"/v1/jobs/{job['jobID']}" and job["status"] == "queued"
    jid = job["jobID"]
    wait_state(base, jid, {"running"})
    time.sleep(3.0)
    code, j, _ = call(base, "POST", f"/v1/jobs/{jid}/pause")
    assert code == 200 and j["status"] == "pausing"
    assert call(base, "POST", f"/v1/jobs/{jid}/resume")[1]["job_status"] == "pausing"  # 409 while pausing
    wait_state(base, jid, {"paused"})
    code, body, _ = call(base, "POST", f"/v1/jobs/{jid}/pause")
    assert code == 409 and body["job_status"] == "paused"
    code, j, _ = call(base, "POST", f"/v1/jobs/{jid}/resume")
    assert code == 200 and j["status"] == "queued"
    j = wait_state(base, jid, {"completed", "failed"})
    assert j["status"] == "completed", j
    assert call(base, "POST", f"/v1/jobs/{jid}/cancel")[0] == 409
    # the paused-and-resumed history equals an uninterrupted run of the same case
    ref = tmp_path / "ref"
    r = subprocess.run([str(Path(sys.executable).parent / "slosh"), "run", "sloshing-2d", *sum((["--set", o] for o in QUICK["overrides"]), []),
                        "--out", str(ref), "--quiet", "--threads", "1"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with h5py.File(data / "jobs" / jid / "probes.h5") as a, h5py.File(ref / "probes.h5") as b:
        assert np.array_equal(a["step"][()], b["step"][()]) and np.array_equal(a["pressure"][()], b["pressure"][()])
        assert a.attrs["epoch"] == 1


def start_long_job(base: str) -> str:
    """A 30 s job, running for a second already: what pause and cancel act on."""
    jid = call(base, "POST", "/v1/jobs", {**QUICK, "overrides": QUICK["overrides"][:1] + ["time.t_end=30"]})[1]["jobID"]
    wait_state(base, jid, {"running"})
    time.sleep(1.0)
    return jid


def test_cancel_queued_and_running(gateway):
    base, _ = gateway
    jid = start_long_job(base)
    assert call(base, "POST", f"/v1/jobs/{jid}/cancel")[0] == 200
    assert wait_state(base, jid, {"cancelled", "completed", "failed"})["status"] == "cancelled"
    code, body, _ = call(base, "GET", "/v1/jobs?state=cancelled", token=VIEW)
    assert code == 200 and any(j["jobID"] == jid for j in body["jobs"])


def test_results_endpoints_and_dismiss(gateway):
    base, data = gateway
    jid = call(base, "POST", "/v1/jobs", QUICK)[1]["jobID"]
    j = wait_state(base, jid, {"completed", "failed"})
    assert j["status"] == "completed" and j["progress"]["fraction"] == 1.0 and j["progress"]["steps"] > 0
    code, arts, _ = call(base, "GET", f"/v1/jobs/{jid}/artifacts", token=VIEW)
    names = {a["name"] for a in arts["artifacts"]}
    assert {"probes.h5", "run.json", "status.json", "job.log"} <= names
    req = urllib.request.Request(base + f"/v1/jobs/{jid}/artifacts/run.json", headers={"Authorization": f"Bearer {VIEW}"})
    assert json.loads(urllib.request.urlopen(req).read())["state"] == "completed"
    for bad in ("../jobs.sqlite", "..%2F..%2Fjobs.sqlite", "/etc/passwd", "nope.h5"):
        assert call(base, "GET", f"/v1/jobs/{jid}/artifacts/{bad}", token=VIEW)[0] == 404, bad
    assert "lines" in call(base, "GET", f"/v1/jobs/{jid}/log?lines=5", token=VIEW)[1]
    assert call(base, "GET", f"/v1/jobs/{jid}/impacts", token=VIEW)[1]["total"] == 0
    assert call(base, "GET", f"/v1/jobs/{jid}/stats", token=VIEW)[0] == 404
    assert call(base, "DELETE", f"/v1/jobs/{jid}", token=VIEW)[0] == 403
    assert call(base, "DELETE", f"/v1/jobs/{jid}?files=true")[0] == 204
    assert call(base, "GET", f"/v1/jobs/{jid}", token=VIEW)[0] == 404 and not (data / "jobs" / jid).exists()


def test_gateway_killed_mid_run_job_completes(tmp_path):
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    g = start_gateway(tmp_path, port)
    jid = call(base, "POST", "/v1/jobs", {**QUICK, "overrides": QUICK["overrides"][:1] + ["time.t_end=4"]})[1]["jobID"]
    wait_state(base, jid, {"running"})
    g.kill()  # SIGKILL: the run goes on in its own process group
    g.wait()
    time.sleep(2.0)
    g = start_gateway(tmp_path, port)
    try:
        assert call(base, "GET", f"/v1/jobs/{jid}", token=VIEW)[1]["status"] == "running"
        assert wait_state(base, jid, {"completed", "failed"})["status"] == "completed"
    finally:
        g.terminate()
        g.wait(30)


def test_pause_through_zenoh_control(stack, tmp_path):
    """With a router, pause is the control message sent with the operator's identity."""
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    stack.recorder(tmp_path / "rec")
    g = start_gateway(tmp_path, port, env=stack.env, connect=stack.endpoint)
    try:
        jid = call(base, "POST", "/v1/jobs", {**QUICK, "overrides": QUICK["overrides"][:1] + ["time.t_end=30"]})[1]["jobID"]
        wait_state(base, jid, {"running"})
        time.sleep(3.0)
        assert call(base, "POST", f"/v1/jobs/{jid}/pause")[1]["status"] == "pausing"
        assert wait_state(base, jid, {"paused", "failed", "completed"})["status"] == "paused"
        log = (tmp_path / "jobs" / jid / "job.log").read_text()
        assert not any("signal" in f.read_text() for f in tmp_path.glob("gateway-*.log"))
        assert json.loads((tmp_path / "jobs" / jid / "run.json").read_text())["reason"] == "pause requested", log
        # the job signs with the key the gateway gave it (services.signing), never the master
        key = tmp_path / "jobs" / jid / "job.key"
        assert oct(key.stat().st_mode & 0o777) == "0o600"
        assert bytes.fromhex(key.read_text().strip()) == stack.job_key(jid)
        assert "no job key" not in log
        # the control message is recorded like any stream: seq from 0 for the job, no gap
        time.sleep(2.0)
        control = [(t, e, r.tracker) for (t, e), r in verify.verify([tmp_path / "rec" / jid]).streams.items()
                   if t.endswith("/control")]
        assert len(control) == 1 and control[0][2].first == 0 and not control[0][2].missing(), control
    finally:
        g.terminate()
        g.wait(30)


def test_inline_case_with_uploaded_motion_and_confined_paths(gateway):
    """An inline case runs with the motion history uploaded with the job; no case, inline or
    built-in with overrides, makes the gateway read a file outside the job and its inputs."""
    import base64
    import math

    base, data = gateway
    case = call(base, "GET", "/v1/cases/sloshing-2d", token=VIEW)[1]
    case["name"] = "uploaded-sway"
    # the built-in harmonic sway (0.03 m, 1.35 s, 1 s C2 ramp) sampled at 200 Hz, as a history file
    rows = ["t,surge,sway,heave,roll,pitch,yaw"]
    for i in range(401):
        t = i / 200
        s = min(t / 1.0, 1.0)
        ramp = s ** 3 * (10 - 15 * s + 6 * s * s)
        rows.append(f"{t:.3f},0,{0.03 * ramp * math.sin(2 * math.pi * t / 1.35):.9f},0,0,0,0")
    csv = ("\n".join(rows) + "\n").encode()
    case["motion"] = {"kind": "file", "pivot": case["motion"]["pivot"], "path": "sway.csv"}
    body = {"case": case, "overrides": QUICK["overrides"], "files": {"sway.csv": base64.b64encode(csv).decode()}}
    code, job, _ = call(base, "POST", "/v1/jobs", body)
    assert code == 201, job
    jid = job["jobID"]
    assert wait_state(base, jid, {"completed", "failed"})["status"] == "completed"
    stored = data / "jobs" / jid / "inputs" / "sway.csv"
    assert stored.read_bytes() == csv and str(stored) in (data / "jobs" / jid / "case.toml").read_text()

    (data / "inputs").mkdir(exist_ok=True)
    (data / "inputs" / "shared.csv").write_bytes(csv)
    (data / "inputs" / "link.csv").symlink_to("/etc/hostname")
    ok = {**case, "motion": {**case["motion"], "path": "inputs/shared.csv"}}
    code, job, _ = call(base, "POST", "/v1/jobs", {"case": ok, "overrides": QUICK["overrides"]})
    assert code == 201 and call(base, "POST", f"/v1/jobs/{job['jobID']}/cancel")[0] == 200
    bad = [({**case, "motion": {**case["motion"], "path": p}}, {}, "motion.path")
           for p in ("/etc/hostname", "../../jobs.sqlite", "../tokens.json", "inputs/link.csv", "inputs/../tokens.json",
                     str(data / "tokens.json"), "missing.csv")]
    bad += [("sloshing-2d", {}, "motion.path")]  # the built-in case with an override, below
    bad += [({**ok, "probe_layout": {"path": "/etc/hostname"}}, {}, "probe_layout.path"),
            (case, {"sway.csv": "not base64!"}, "files.sway.csv"), (case, {"a/b.csv": ""}, "files.a/b.csv")]
    for c, files, field in bad:
        over = QUICK["overrides"] + (['motion={kind="file",path="/etc/hostname"}'] if c == "sloshing-2d" else [])
        code, body, _ = call(base, "POST", "/v1/jobs", {"case": c, "overrides": over, "files": files})
        assert code == 422 and field in json.dumps(body), (c if isinstance(c, str) else c.get("motion"), files, body)
    # a run longer than its motion record is refused at submission, not when the launcher starts it
    for c, over, field in ((ok, ["time.t_end=2.5"], "motion.path"), ("lng-sw-2d-quick", ["time.t_end=1e5"], "motion.record")):
        code, body, _ = call(base, "POST", "/v1/jobs", {"case": c, "overrides": over})
        assert code == 422 and field in json.dumps(body), (c if isinstance(c, str) else c["name"], body)
    for d in (data / "jobs").iterdir():  # a refused submission leaves nothing behind
        assert call(base, "GET", f"/v1/jobs/{d.name}", token=VIEW)[0] == 200, d


def test_a_case_file_is_sent_inline_with_its_files(gateway, tmp_path):
    """`slosh submit my-case.toml` (services.stack.job_body): the case inline, the motion file
    it names uploaded beside it."""
    from services.stack import job_body

    base, data = gateway
    (tmp_path / "hist").mkdir()
    csv = "t,surge,sway,heave,roll,pitch,yaw\n" + "".join(f"{i / 100:.2f},0,{0.01 * (i / 100) ** 2:.6f},0,0,0,0\n"
                                                          for i in range(301))
    (tmp_path / "hist" / "sway.csv").write_text(csv)
    (tmp_path / "my-case.toml").write_text('extends = "sloshing-2d"\nname = "my-case"\n[motion]\nkind = "file"\n'
                                           'path = "hist/sway.csv"\npivot = [0.0, 0.5, 0.3]\n')
    body = job_body(str(tmp_path / "my-case.toml"), QUICK["overrides"], 1)
    assert body["case"]["motion"]["path"] == "sway.csv" and list(body["files"]) == ["sway.csv"]
    code, job, _ = call(base, "POST", "/v1/jobs", body)
    assert code == 201, job
    assert (data / "jobs" / job["jobID"] / "inputs" / "sway.csv").read_text() == csv
    assert call(base, "POST", f"/v1/jobs/{job['jobID']}/cancel")[0] == 200
    assert job_body("sloshing-2d", [], 2) == {"case": "sloshing-2d", "overrides": [], "ranks": 2}


def test_an_hdf5_input_may_not_point_at_other_files(gateway, tmp_path):
    """A motion history in HDF5 with an external link or an external dataset would make the
    run read a file outside the job: refused with the field named."""
    import base64

    base, data = gateway
    case = call(base, "GET", "/v1/cases/sloshing-2d", token=VIEW)[1]
    for kind in ("link", "external"):
        path = tmp_path / f"{kind}.h5"
        with h5py.File(path, "w") as f:
            if kind == "link":
                f["t"] = h5py.ExternalLink("/etc/hostname", "/")
            else:
                f.create_dataset("t", shape=(4,), dtype="u1", external=[("/etc/hostname", 0, 4)])
        body = {"case": {**case, "motion": {"kind": "file", "path": f"{kind}.h5"}}, "overrides": QUICK["overrides"],
                "files": {f"{kind}.h5": base64.b64encode(path.read_bytes()).decode()}}
        code, out, _ = call(base, "POST", "/v1/jobs", body)
        assert code == 422 and "motion.path" in out["detail"] and "other files" in out["detail"], out


def test_a_failed_job_resumes_from_its_checkpoint_unless_it_diverged(gateway):
    """A job whose process died (kill -9 of its rank) fails, then resumes through the API from
    its verified checkpoint to completion; a job that diverged is refused a resume (409)."""
    base, data = gateway
    body = {"case": "sloshing-2d", "overrides": ["resolution.H_over_dr=16", "time.t_end=2.0",
                                                 "output.checkpoint_every=50"]}
    jid = call(base, "POST", "/v1/jobs", body)[1]["jobID"]
    wait_state(base, jid, {"running"})
    end = time.monotonic() + 120
    while not list((data / "jobs" / jid / "checkpoints").glob("ckpt_*.h5")) and time.monotonic() < end:
        time.sleep(0.1)
    time.sleep(0.5)
    with sqlite3.connect(data / "jobs.sqlite") as con:
        pid = con.execute("SELECT pid FROM jobs WHERE id = ?", (jid,)).fetchone()[0]
    os.killpg(pid, signal.SIGKILL)
    j = wait_state(base, jid, {"failed", "completed"})
    assert j["status"] == "failed" and "died" in j["message"] and "resume" in j["actions"], j
    st, j, _ = call(base, "POST", f"/v1/jobs/{jid}/resume")
    assert st == 200 and j["status"] == "queued", j
    j = wait_state(base, jid, {"completed", "failed"})
    assert j["status"] == "completed", j
    run = json.loads((data / "jobs" / jid / "run.json").read_text())
    assert run["state"] == "completed" and run["epoch"] >= 1
    bad = {"case": "dam-break-2d", "overrides": ["limits.max_drho=0.02", "output.checkpoint_every=5"]}  # fails at step 40
    jid = call(base, "POST", "/v1/jobs", bad)[1]["jobID"]
    j = wait_state(base, jid, {"failed", "completed"})
    assert j["status"] == "failed" and "resume" not in j["actions"], j
    assert list((data / "jobs" / jid / "checkpoints").glob("ckpt_*.h5"))  # refused for the divergence, not for want of one
    st, j, _ = call(base, "POST", f"/v1/jobs/{jid}/resume")
    assert st == 409 and "diverged" in j["detail"] and j["job_status"] == "failed", j


def test_a_start_that_fails_before_the_run_is_a_failed_job_saying_why(gateway):
    """A resume whose process exits before it writes run.json (here its checkpoints are gone;
    in the soak, the router was restarting) leaves the previous run's run.json: the job is
    failed with the process's own error, not silently back to paused."""
    base, data = gateway
    body = {"case": "sloshing-2d", "overrides": ["resolution.H_over_dr=16", "time.t_end=2.0",
                                                 "output.checkpoint_every=50"]}
    jid = call(base, "POST", "/v1/jobs", body)[1]["jobID"]
    wait_state(base, jid, {"running"})
    time.sleep(2.0)
    assert call(base, "POST", f"/v1/jobs/{jid}/pause")[0] == 200
    assert wait_state(base, jid, {"paused", "completed", "failed"})["status"] == "paused"
    shutil.rmtree(data / "jobs" / jid / "checkpoints")
    assert call(base, "POST", f"/v1/jobs/{jid}/resume")[1]["status"] == "queued"
    j = wait_state(base, jid, {"failed", "paused", "completed"})
    assert j["status"] == "failed" and "before it started" in j["message"] and "checkpoint" in j["message"], j


def test_the_message_names_the_last_action(gateway):
    """A paused job that is cancelled says so, not the earlier "pause requested" (the soak's
    cancelled job did)."""
    base, _ = gateway
    jid = start_long_job(base)
    assert call(base, "POST", f"/v1/jobs/{jid}/pause")[0] == 200
    assert wait_state(base, jid, {"paused", "completed", "failed"})["message"] == "pause requested"
    code, j, _ = call(base, "POST", f"/v1/jobs/{jid}/cancel")
    assert code == 200 and j["status"] == "cancelled" and j["message"] == "cancel requested while paused", j
