"""Real mpiexec ranks (the mpich wheel's): decomposition-independent results, migration,
rebalancing, restarts across rank counts, and a killed rank bringing the job down.

Tolerance: the pair sums run in (cell, global id) order on every rank count, and the probes
(the wall's load) are sums of integers over each rank's own particles, so the probe histories
must be bit-identical (measured difference: 0.0). Tiny cases, one numba thread per rank (MPICH busy-polls when
oversubscribed).
"""

import glob
import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from tests.conftest import slosh

pytestmark = pytest.mark.mpi


def run(tmp_path, name, case, *extra, ranks=1):
    out = tmp_path / name
    r = slosh("run", case, "--out", str(out), "--quiet", "--threads", "1", "--ranks", str(ranks), *extra, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def history(out):
    with h5py.File(out / "probes.h5") as f:
        return f["step"][()], f["pressure"][()]


def last_snapshot(out):
    with h5py.File(sorted(glob.glob(str(out / "snapshots" / "*.h5")))[-1]) as f:
        return f["gid"][()], f["pos"][()], f["vel"][()]


@pytest.mark.parametrize("case,t_end", [("dam-break-2d", "0.15"), ("sloshing-3d", "0.05")])
def test_one_to_eight_ranks_agree_bit_for_bit(tmp_path, case, t_end):
    # sloshing-3d at H/dr 10 (its own 16 costs 15x): the decomposition is under test, not the waves;
    # 2D runs with the default close-pair collisions (which read the ghosts' velocities, exchanged
    # once more per step), 3D without; the shifting's exchanges have their own test below. 8 ranks oversubscribe 2 cores: 24 s (2D) and 20 s (3D) here
    over = ["--set", "resolution.H_over_dr=10"] if case == "sloshing-3d" else []
    # 1, 3 and 8 ranks: an odd count and cuts across more than one axis (2 ranks agree in
    # test_pause_two_ranks_through_mpiexec_then_resume and test_resume_with_another_rank_count)
    outs = [run(tmp_path, f"r{n}", case, "--set", f"time.t_end={t_end}", *over, ranks=n) for n in (1, 3, 8)]
    ref_h, ref_s = history(outs[0]), last_snapshot(outs[0])
    for out in outs[1:]:
        for a, b in zip(history(out), ref_h):
            assert np.array_equal(a, b)
        for a, b in zip(last_snapshot(out), ref_s):
            assert np.array_equal(a, b)
        run_json = json.loads((out / "run.json").read_text())
        ref_json = json.loads((outs[0] / "run.json").read_text())
        assert run_json["particles"] == ref_json["particles"] and run_json["mass_kg"] == ref_json["mass_kg"]
    # the boxes of a bisection, not slabs: at 8 ranks cuts across more than one axis, and halos to
    # neighbours only (some rank has fewer than all the others)
    dec = json.loads((outs[-1] / "run.json").read_text())["decomposition"]
    ranks = dec["per_rank"]
    assert dec["method"] == "rcb" and dec["ranks"] == 8 and len({c["axis"] for c in dec["cuts"]}) >= 2
    assert sum(r["own"] for r in ranks) == ref_json["particles"]
    assert min(len(r["neighbours"]) for r in ranks) < 7 and all(r["rank"] not in r["neighbours"] for r in ranks)
    assert all(r["halo_messages_per_step"] > 0 and r["ghost"] > 0 for r in ranks)


def test_shifting_agrees_across_ranks_and_the_default_collisions_act(tmp_path):
    """``delta-plus`` shifting reads the ghosts' lambda (one more exchange; off by default since
    issue 34): 1 and 3 ranks agree bit for bit; and the 2D default collisions act (a run at the
    defaults ends in another state than the same run with ``collisions = 0``)."""
    sets = ["--set", "time.t_end=0.15"]
    outs = [run(tmp_path, f"c{n}", "dam-break-2d", *sets, "--set", 'resolution.shifting="delta-plus"', ranks=n) for n in (1, 3)]
    on = run(tmp_path, "on", "dam-break-2d", *sets)
    off = run(tmp_path, "off", "dam-break-2d", *sets, "--set", "resolution.collisions=0")
    for a, b in zip(last_snapshot(outs[1]), last_snapshot(outs[0])):
        assert np.array_equal(a, b)
    for a, b in zip(history(outs[1]), history(outs[0])):
        assert np.array_equal(a, b)
    assert not np.array_equal(last_snapshot(off)[2], last_snapshot(on)[2])


def test_migration_and_rebalancing_conserve_particles(tmp_path):
    """The dam break carries the water across the slabs: particles migrate and the bounds
    are rebalanced, with every particle (gid) present exactly once at the end."""
    out = run(tmp_path, "r2", "dam-break-2d", "--set", "time.t_end=0.3", ranks=2)
    info = json.loads((out / "run.json").read_text())
    assert info["rebalances"] >= 2 and info["ranks"] == 2
    gid, _, _ = last_snapshot(out)
    assert np.array_equal(np.sort(gid), np.arange(info["particles"]))


def test_resume_with_another_rank_count(tmp_path):
    ref = run(tmp_path, "ref", "dam-break-2d", "--set", "time.t_end=0.15")
    out = run(tmp_path, "split", "dam-break-2d", "--set", "time.t_end=0.08", "--set", "output.checkpoint_every=50")
    r = slosh("resume", str(out), "--quiet", "--threads", "1", "--ranks", "2", "--set", "time.t_end=0.15")
    assert r.returncode == 0, r.stderr
    for a, b in zip(history(out), history(ref)):
        assert np.array_equal(a, b)


def test_a_killed_rank_brings_the_job_down(tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), "slosh")
    proc = subprocess.Popen([exe, "run", "dam-break-2d", "--out", str(tmp_path / "k"), "--quiet", "--threads", "1",
                             "--ranks", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    t0 = time.time()
    ranks = []
    while len(ranks) < 2 and time.time() - t0 < 60:
        out = subprocess.run(["pgrep", "-f", f"services.cli run dam-break-2d --out {tmp_path / 'k'}"],
                             capture_output=True, text=True).stdout.split()
        ranks = [int(p) for p in out]
        time.sleep(0.2)
    assert len(ranks) >= 2
    time.sleep(2.0)
    os.kill(ranks[-1], signal.SIGKILL)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("the job hung after one rank was killed")
    assert proc.returncode != 0


def start_two_ranks(out, *sets: str) -> subprocess.Popen:
    """`slosh run dam-break-2d --ranks 2` in the background, with ``--set`` for each of ``sets``."""
    exe = os.path.join(os.path.dirname(sys.executable), "slosh")
    over = [a for s in sets for a in ("--set", s)]
    return subprocess.Popen([exe, "run", "dam-break-2d", "--out", str(out), "--quiet", "--threads", "1", "--ranks", "2",
                             *over], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(proc: subprocess.Popen, done, timeout: float = 120.0) -> None:
    t0 = time.time()
    while not done():
        assert proc.poll() is None and time.time() - t0 < timeout, proc.communicate()
        time.sleep(0.05)


def test_pause_two_ranks_through_mpiexec_then_resume(tmp_path):
    """SIGUSR1 to `slosh run --ranks 2` reaches the ranks (through mpiexec): they agree,
    checkpoint and exit paused; the resumed 2-rank run ends bit-identical to an
    uninterrupted 1-rank run."""
    ref = run(tmp_path, "ref", "dam-break-2d", "--set", "time.t_end=0.2")
    out = tmp_path / "p"
    proc = start_two_ranks(out, "time.t_end=0.2", "output.checkpoint_every=50")
    wait_for(proc, lambda: list((out / "checkpoints").glob("ckpt_*.h5")))
    proc.send_signal(signal.SIGUSR1)
    proc.communicate(timeout=120)
    info = json.loads((out / "run.json").read_text())
    assert info["state"] == "paused" and info["last_checkpoint"] == info["steps"] < 400
    r = slosh("resume", str(out), "--quiet", "--threads", "1", "--ranks", "2")
    assert r.returncode == 0, r.stderr
    for a, b in zip(history(out), history(ref)):
        assert np.array_equal(a, b)


def test_checkpoint_signal_reaches_two_local_ranks(tmp_path):
    """SIGUSR2 (checkpoint now, go on) to `slosh run --ranks 2`: gforker does not forward it,
    slosh signals the ranks itself; a checkpoint is written and the run completes."""
    out = tmp_path / "c"
    proc = start_two_ranks(out, "time.t_end=0.25", "output.checkpoint_every=100000")
    wait_for(proc, (out / "probes.h5").exists)
    time.sleep(1.0)
    proc.send_signal(signal.SIGUSR2)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    info = json.loads((out / "run.json").read_text())
    ckpts = sorted((out / "checkpoints").glob("ckpt_*.h5"))
    assert info["state"] == "completed" and ckpts, (info, err)
    assert any(int(c.stem.split("_")[1]) < info["steps"] for c in ckpts), [c.name for c in ckpts]

def _sockets(pid: int) -> set[str]:
    """Socket inodes open in process ``pid``."""
    out = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
            if target.startswith("socket:["):
                out.add(target[8:-1])
    except OSError:
        pass
    return out


def _listening() -> dict[str, str]:
    """inode -> local address of every listening TCP socket of this host (/proc/net/tcp, tcp6)."""
    out = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in open(table).readlines()[1:]:
            f = line.split()
            if f[3] == "0A":  # LISTEN
                raw = bytes.fromhex(f[1].split(":")[0])
                out[f[9]] = ".".join(str(b) for b in raw[::-1]) if len(raw) == 4 else raw.hex()
    return out


def test_local_ranks_listen_on_loopback_only(tmp_path):
    """Nothing of a local `slosh run --ranks 2` (this host only) listens beyond 127.0.0.1: the
    ranks' UCX listeners were on the machine's external address, and hydra's PMI port (mpiexec)
    on every address; local runs use gforker, which opens none."""
    exe = os.path.join(os.path.dirname(sys.executable), "slosh")
    env = {k: v for k, v in os.environ.items() if k not in ("SLURM_JOB_ID", "UCX_NET_DEVICES")}
    out = tmp_path / "o"
    proc = subprocess.Popen([exe, "run", "dam-break-2d", "--out", str(out), "--quiet", "--threads", "1", "--ranks", "2",
                             "--set", "time.t_end=0.3"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        while not (out / "probes.h5").exists():
            assert proc.poll() is None and time.time() - t0 < 120, proc.communicate()
            time.sleep(0.1)
        ranks, mpiexec = set(), []
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
            except OSError:
                continue
            if str(out).encode() not in cmd:
                continue
            if os.path.basename(cmd[0]).startswith(b"mpiexec"):
                mpiexec.append(int(pid))
            elif b"services.cli" in cmd:
                ranks.add(int(pid))
        assert len(ranks) == 2 and mpiexec, (ranks, mpiexec)
        listening = _listening()
        mine = {i: listening[i] for pid in ranks | set(mpiexec) for i in _sockets(pid) if i in listening}
        loopback = {i for i, a in mine.items() if a in ("127.0.0.1", "0" * 31 + "1")}
        assert loopback, f"no loopback listener in the ranks: the check saw nothing ({mine})"
        beyond = {a for i, a in mine.items() if i not in loopback}
        assert not beyond, f"the ranks or mpiexec listen on {beyond}"
    finally:
        proc.communicate(timeout=300)
    assert proc.returncode == 0
