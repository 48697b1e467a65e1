"""Checkpoints and exact restart (single rank; the MPI variants come with the ranks)."""

import os
import signal
import subprocess
import sys
import time

import h5py
import json
import numpy as np
import pytest

from tests.conftest import slosh

CASE = "sloshing-2d"
#: plumbing, not physics: the case at H/dr 20 (its own 40 would cost 10x); delta-plus shifting,
#: which reads the step's speed bound that the checkpoint carries, and the 2D default collisions
RUN = [CASE, "--set", "resolution.H_over_dr=20", "--set", 'resolution.shifting="delta-plus"']
T_END = 0.45  # 500 steps


def probes(path):
    with h5py.File(path / "probes.h5") as f:
        return f["step"][()], f["pressure"][()], f["motion"][()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    r = slosh("run", *RUN, "--out", str(out), "--quiet", "--set", f"time.t_end={T_END}")
    assert r.returncode == 0, r.stderr
    return probes(out)


def assert_identical(a, b):
    for x, y in zip(a, b):
        assert x.shape == y.shape and np.array_equal(x, y)


def test_extend_a_completed_run_bit_for_bit(tmp_path, reference):
    """Run to t = 0.25 s, then `slosh resume --set time.t_end=0.45`: probes.h5 equals the uninterrupted run's."""
    r = slosh("run", *RUN, "--out", str(tmp_path), "--quiet", "--set", "time.t_end=0.25", "--set", "output.checkpoint_every=100")
    assert r.returncode == 0, r.stderr
    r = slosh("resume", str(tmp_path), "--quiet", "--set", f"time.t_end={T_END}")
    assert r.returncode == 0, r.stderr
    assert "resuming" in r.stderr
    assert_identical(probes(tmp_path), reference)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["state"] == "completed" and run["epoch"] == 1


def _start(tmp_path, *extra):
    exe = os.path.join(os.path.dirname(sys.executable), "slosh")
    return subprocess.Popen([exe, "run", *RUN, "--out", str(tmp_path), "--quiet", "--set", f"time.t_end={T_END}",
                             "--set", "output.checkpoint_every=100", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_checkpoints(tmp_path, n, proc, timeout=120):
    t0 = time.time()
    while len(list((tmp_path / "checkpoints").glob("ckpt_*.h5"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout
        time.sleep(0.05)


def test_kill_9_then_resume_is_identical(tmp_path, reference):
    proc = _start(tmp_path)
    _wait_for_checkpoints(tmp_path, 2, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with h5py.File(tmp_path / "probes.h5") as f:  # readable after kill -9
        assert f["step"].shape[0] > 0
    r = slosh("resume", str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert_identical(probes(tmp_path), reference)


def test_pause_by_signal_then_resume_is_identical(tmp_path, reference):
    proc = _start(tmp_path)
    _wait_for_checkpoints(tmp_path, 1, proc)
    proc.send_signal(signal.SIGUSR1)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["state"] == "paused" and run["last_checkpoint"] == run["steps"]
    r = slosh("resume", str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert_identical(probes(tmp_path), reference)


def test_corrupt_newest_checkpoint_falls_back(tmp_path, reference):
    r = slosh("run", *RUN, "--out", str(tmp_path), "--quiet", "--set", "time.t_end=0.25", "--set", "output.checkpoint_every=100")
    assert r.returncode == 0
    newest = sorted((tmp_path / "checkpoints").glob("ckpt_*.h5"))[-1]
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # truncated
    r = slosh("resume", str(tmp_path), "--quiet", "--set", f"time.t_end={T_END}")
    assert r.returncode == 0, r.stderr
    assert f"skipping checkpoint {newest.name}" in r.stderr
    assert_identical(probes(tmp_path), reference)


def test_resume_refuses_physics_changes(tmp_path):
    r = slosh("run", *RUN, "--out", str(tmp_path), "--quiet", "--set", "time.t_end=0.01")
    assert r.returncode == 0
    r = slosh("resume", str(tmp_path), "--set", "fluid.c0=30")
    assert r.returncode == 2 and "only change time.t_end and output" in r.stderr


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    r = slosh("resume", str(tmp_path))
    assert r.returncode == 2 and "no checkpoint to resume from" in r.stderr


def test_resume_without_its_probe_record_is_a_clear_error(tmp_path):
    """A resume appends to probes.h5: without it (or with a file that is not one) it refuses,
    naming the file, instead of writing an empty record over the lost one (issue 34: a copied run
    directory without its probes.h5 failed with h5py's KeyError 'step')."""
    r = slosh("run", *RUN, "--out", str(tmp_path), "--quiet", "--set", "time.t_end=0.01")
    assert r.returncode == 0, r.stderr
    (tmp_path / "probes.h5").unlink()
    r = slosh("resume", str(tmp_path), "--set", "time.t_end=0.02")
    assert r.returncode == 2 and "probes.h5 is missing" in r.stderr, r.stderr
    assert not (tmp_path / "probes.h5").exists()
    h5py.File(tmp_path / "probes.h5", "w").close()
    r = slosh("resume", str(tmp_path), "--set", "time.t_end=0.02")
    assert r.returncode == 2 and "not a probe record" in r.stderr, r.stderr


@pytest.mark.parametrize("ranks,sig,delay,state", [(1, signal.SIGUSR1, 0.2, "paused"), (2, signal.SIGUSR1, 0.6, "paused"),
                                                    (2, signal.SIGINT, 0.2, "cancelled")])
def test_signal_while_the_run_starts(tmp_path, reference, ranks, sig, delay, state):
    """A pause or cancel sent while the program still imports (what a launcher does right
    after starting a job) is kept for the run (solver/signals.py): it ends paused with a
    checkpoint or cancelled, with run.json, not killed by the signal's default action."""
    proc = _start(tmp_path, "--ranks", str(ranks), "--threads", "1")
    time.sleep(delay)
    assert not (tmp_path / "status.json").exists(), "the run started before the signal; the test proves nothing"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["state"] == state, run
    if state == "paused":
        assert run["last_checkpoint"] == run["steps"]
        r = slosh("resume", str(tmp_path), "--quiet", "--ranks", str(ranks), "--threads", "1")
        assert r.returncode == 0, r.stderr
        if ranks == 1:
            assert_identical(probes(tmp_path), reference)


def test_a_checkpoint_of_an_earlier_release_resumes_with_its_own_wall():
    """A checkpoint written before ``resolution.wall`` existed ran the first-order wall (and
    before ``collisions``, ``balance``, ``collisions_part`` and ``consistency``, none): its resumed
    run keeps them when the defaults move; a stored wall, collision radius, balance or consistency
    is kept as stored."""
    from solver.case import build_case
    from solver.library import load_case
    from solver.run import checkpoint_case

    stored = load_case(CASE).resolved_dict()
    old = json.loads(json.dumps(stored))
    del old["resolution"]["wall"], old["resolution"]["shifting"], old["resolution"]["collisions"], old["resolution"]["balance"]
    del old["resolution"]["collisions_part"], old["resolution"]["consistency"]
    assert build_case(checkpoint_case(old)).resolution.collisions_part == 0.0
    assert build_case(checkpoint_case(old)).resolution.consistency == 0.0
    assert build_case(checkpoint_case(stored)).resolution.consistency == stored["resolution"]["consistency"] == 600.0
    assert build_case(checkpoint_case(old)).resolution.wall == "riemann-first-order"
    assert build_case(checkpoint_case(old)).resolution.shifting == "none"
    assert build_case(checkpoint_case(old)).resolution.collisions == 0.0
    assert build_case(checkpoint_case(old)).resolution.balance == "none"
    assert build_case(checkpoint_case(stored)).resolution.balance == stored["resolution"]["balance"] == "hydrostatic"
    assert build_case(checkpoint_case(stored)).resolution.wall == stored["resolution"]["wall"]
    assert build_case(checkpoint_case(stored)).resolution.collisions == stored["resolution"]["collisions"] == 0.4


@pytest.mark.parametrize("case,over", [("dam-break-2d", []), ("sloshing-3d", ["resolution.H_over_dr=10"])])
def test_cold_numba_cache_gives_the_same_run(tmp_path, case, over):
    """A run compiled afresh (an empty numba cache, as on a new machine or after an upgrade)
    ends in the same state (positions, velocities, volumes of its last checkpoint), bit for bit,
    as the same run loading the compiled kernels from the cache: otherwise a run resumed after its
    cache was cleared (or on another node) would not continue the same round-off. With the "arcp"
    fast-math flag the two differed in the dam break, and so did the vectorized wall loop with
    the general acoustic solver (see ``physics.PAIR_FASTMATH``): the state after 75 steps shows it.
    The 2D and 3D loops are compiled apart, so both are run (3D at H/dr 10, 56 steps)."""
    exe = os.path.join(os.path.dirname(sys.executable), "slosh")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"),
           "NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS", "2")}
    sets = [a for o in ["time.t_end=0.05", *over] for a in ("--set", o)]
    got = []
    for name in ("cold", "warm"):
        r = subprocess.run([exe, "run", case, "--out", str(tmp_path / name), "--quiet", *sets], capture_output=True,
                           text=True, timeout=900, env=env)
        assert r.returncode == 0, r.stderr
        (ck,) = (tmp_path / name / "checkpoints").glob("ckpt_*.h5")  # the run's end
        with h5py.File(ck) as f:  # the sensors are dry this early: compare the state itself
            got.append((f["pos"][()], f["vel"][()], f["vol"][()]))
        if name == "cold":
            assert any((tmp_path / "numba-cache").rglob("*.nbc")), "the run did not compile into the empty cache"
    assert_identical(got[0], got[1])


def test_resume_refuses_a_changed_motion_file(tmp_path):
    """Every input file a case reads is in its hash: a resume whose motion history changed
    since the run started (a 10x sway) is refused naming the file; with the file restored it
    resumes; a checkpoint written before input hashing resumes with a warning."""
    from solver import checkpoint
    from solver.case import build_case
    from tests.solver.test_case_input import GOOD, MOTION_HEADER, write_case

    t = np.arange(0.0, 1.0, 0.005)
    rows = "".join(f"{x:.3f},0,{0.001 * np.sin(8 * x):.6f},0,0,0,0\n" for x in t)
    case = write_case(tmp_path, GOOD, MOTION_HEADER + rows)
    out = tmp_path / "out"
    r = slosh("run", str(case), "--out", str(out), "--quiet", "--set", "output.checkpoint_every=5")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "run.json").read_text())["case_hash_version"] == 2
    original = (tmp_path / "m.csv").read_text()
    before = build_case(tomllib_load(case), base_dir=tmp_path).case_hash()
    (tmp_path / "m.csv").write_text(MOTION_HEADER + "".join(
        f"{x:.3f},0,{0.01 * np.sin(8 * x):.6f},0,0,0,0\n" for x in t))
    assert build_case(tomllib_load(case), base_dir=tmp_path).case_hash() != before
    r = slosh("resume", str(out), "--set", "time.t_end=0.02")
    assert r.returncode == 2, r.stderr
    assert "motion.path:" in r.stderr and "m.csv changed since the run started" in r.stderr, r.stderr
    (tmp_path / "m.csv").write_text(original)
    r = slosh("resume", str(out), "--quiet", "--set", "time.t_end=0.02")
    assert r.returncode == 0, r.stderr
    # a checkpoint from before: no input digests in it
    ck = checkpoint.newest_valid(out / "checkpoints")
    ck.inputs = None
    for old in (out / "checkpoints").glob("ckpt_*.h5"):
        old.unlink()
    checkpoint.write(out / "checkpoints", ck)
    r = slosh("resume", str(out), "--set", "time.t_end=0.03")
    assert r.returncode == 0, r.stderr
    assert "written before input files were part of the case hash" in r.stderr and "motion.path" in r.stderr


def tomllib_load(path):
    import tomllib

    return tomllib.loads(path.read_text())
