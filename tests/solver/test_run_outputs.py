"""`slosh run` end to end: outputs, run.json, divergence, the sink seam."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from solver.case import build_case
from solver.library import builtin_names, load_case
from solver.motion import motion_from_case
from solver.run import Runner
from solver.simulation import Simulation
from solver.sink import Collector
from tests.conftest import slosh

RUN_KEYS = {"case", "case_hash", "code_version", "dims", "particles", "steps", "simulated_time_s", "wall_time_s",
            "threads", "ranks", "cpu_efficiency_us", "volume_drift", "max_mach", "max_drho", "state", "reason"}


#: the full-resolution LNG presets (360k-490k particles; the 2D section at H/dr 160, 92k) are
#: checked by --dry-run, not run here
SMALL = [n for n in builtin_names() if n not in ("lng-one-row", "lng-sw", "lng-iw", "lng-dw", "lng-sw-2d-h160")]


@pytest.mark.parametrize("name", SMALL)
def test_every_builtin_case_runs_and_writes_its_outputs(tmp_path, name):
    """Each built-in case (shortened to 20 steps here; full runs are in the note) writes
    probes.h5, run.json and snapshots."""
    case = load_case(name)
    steps = 20
    r = slosh("run", name, "--out", str(tmp_path), "--quiet", "--set", f"time.t_end={steps * case.dt:.12g}")
    assert r.returncode == 0, r.stderr
    run = json.loads((tmp_path / "run.json").read_text())
    assert RUN_KEYS <= run.keys() and run["state"] == "completed" and run["steps"] == steps
    with h5py.File(tmp_path / "probes.h5") as f:
        assert f["pressure"].shape == (steps + 1, len(case.probes))
        assert np.array_equal(f["step"][()], np.arange(steps + 1))
        assert f["motion"].shape == (steps + 1, 6)
        assert [n for n in f.attrs["probe_names"]] == [p.name for p in case.probes]
        for key in ("rho0", "g", "c0", "fill_height", "warmup", "report_scale", "probe_positions", "probe_normals", "probe_sizes"):
            assert key in f.attrs
    snaps = sorted((tmp_path / "snapshots").glob("snapshot_*.h5"))
    assert len(snaps) >= 2
    with h5py.File(snaps[-1]) as f:
        assert f["pos"].shape == (run["particles"], 3) and np.array_equal(f["gid"][()], np.arange(run["particles"]))


def test_probe_sampling_interval_and_collector_sink():
    case = load_case("sloshing-2d", ["time.t_end=0.05", "output.probe_every=5"])
    col = Collector()
    summary = Runner(case, [col], progress=False).run()
    steps = np.concatenate([b.step for b in col.batches])
    assert steps[0] == 0 and np.all(np.diff(steps[:-1]) == 5) and steps[-1] == summary["steps"]
    assert col.meta.probe_names == [p.name for p in case.probes]
    assert col.summary["state"] == "completed" and col.statuses[-1].state == "completed"


def test_divergence_stops_with_a_clear_message(tmp_path):
    """A compressibility limit the run must pass: state failed, reason named, exit code 3."""
    r = slosh("run", "dam-break-2d", "--out", str(tmp_path), "--quiet", "--set", "limits.max_drho=0.002")
    assert r.returncode == 3
    assert "max |drho/rho|" in r.stderr and "limits.max_drho" in r.stderr
    for where in ("in ", "particle(s); particle ", " dr from the ", "Mach ", "nearest neighbour ", "max Mach "):
        assert where in r.stderr, where  # where and why (issue 34 item 4)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["state"] == "failed" and "limits.max_drho" in run["reason"] and run["failure"] == "diverged"
    with h5py.File(tmp_path / "probes.h5") as f:  # what was computed is kept and readable
        assert f["step"].shape[0] >= 1


def test_spacing_counts_the_close_pairs_on_any_rank_layout():
    """Simulation.spacing on a still lattice: nobody paired, closest pair 1 dr; particles moved
    to within 0.1 dr of a neighbour are counted (both of a pair) and the closest pair is theirs."""

    sim = Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=10"]))
    paired, closest = sim.spacing()
    assert paired == 0.0 and closest == pytest.approx(1.0, rel=1e-9)
    dr = sim.case.dr
    for i in (0, 7, 40):
        j = int(np.argmin(np.where(np.arange(sim.n) == i, np.inf, np.sum((sim.p.pos - sim.p.pos[i]) ** 2, axis=1))))
        sim.p.pos[j] = sim.p.pos[i] + (0.1 * dr) * (sim.p.pos[j] - sim.p.pos[i]) / np.linalg.norm(sim.p.pos[j] - sim.p.pos[i])
    paired, closest = sim.spacing()
    assert paired == pytest.approx(6 / sim.n) and closest == pytest.approx(0.1, rel=1e-6)


def test_a_divergence_names_its_particle_the_walls_it_is_nearest_and_its_mach_number():
    """Simulation.where: the particle with the largest |drho/rho| (one made 40 % denser here, in
    the bottom left corner), by id, position, its two nearest walls and their distances, its
    Mach number and nearest neighbour; the closest pair for a collapse."""

    sim = Simulation(load_case("hydrostatic-2d", ["resolution.H_over_dr=10"]))
    dr = sim.case.dr
    s = sim.tank.signed(sim.p.pos)
    i = int(np.argmin(np.sort(s, axis=1)[:, 1]))  # a corner particle: its second-nearest wall the nearest there is
    sim.p.vol[i] /= 1.4
    sim.p.vel[i] = [0.0, 0.05 * sim.prm.c0, 0.0]
    text = sim.where("drho")
    walls = sorted(sim.tank.wall_names()[k] for k in np.argsort(s[i])[:2])
    assert text.startswith(f"particle {int(sim.p.gid[i])} at (y, z) = ")
    assert f"{s[i].min() / dr:.2g} dr from the " in text and all(f"from the {w}" in text for w in walls)
    assert "Mach 0.05," in text and "|drho/rho| 0.4" in text and "nearest neighbour 1 dr" in text
    j = (i + 5) % sim.n
    sim.p.pos[j] = sim.p.pos[(j + 1) % sim.n] + [0.0, 0.01 * dr, 0.0]
    assert sim.where("spacing").startswith(f"particle {int(sim.p.gid[j])} at ") or \
        sim.where("spacing").startswith(f"particle {int(sim.p.gid[(j + 1) % sim.n])} at ")
    assert "nearest neighbour 0.01 dr" in sim.where("spacing")


def test_a_collapsed_field_stops_the_run_before_its_pressures_are_recorded():
    """A field whose particles sit in pairs (a fifth of them here, placed 0.02 dr apart) fails at
    the first spacing check with limits.max_paired named; status and run.json carry the spacing.
    The collisions off: the 2D default parts such pairs within the check's first 100 steps
    (tests/solver/test_collisions.py), and the guard is for a field nothing parts."""
    from solver.run import SPACING_EVERY

    case = load_case("hydrostatic-2d", ["resolution.H_over_dr=10", "time.t_end=1.0", "resolution.collisions=0"])
    col = Collector()
    runner = Runner(case, [col], progress=False)
    pos = runner.sim.p.pos
    pos[1:len(pos) // 5:2] = pos[0:len(pos) // 5 - 1:2] + [0.0, 0.02 * case.dr, 0.0]
    summary = runner.run()
    assert summary["state"] == "failed" and summary["failure"] == "diverged"
    assert "limits.max_paired" in summary["reason"] and "collapsed" in summary["reason"]
    assert "closest: particle " in summary["reason"] and " dr from the " in summary["reason"]
    assert summary["steps"] == SPACING_EVERY
    assert summary["spacing"]["max_paired"] > case.limits.max_paired and summary["spacing"]["min_closest_dr"] < 0.3
    steps = np.concatenate([b.step for b in col.batches])
    assert steps.max() < SPACING_EVERY  # the failing step's probes were not sampled
    assert col.statuses[-1].paired == summary["spacing"]["paired"] > case.limits.max_paired


def test_a_spread_field_stops_the_run_before_its_pressures_are_recorded():
    """Simulation.thin_share: on the t = 0 lattice of a still tank nobody inside the water is
    thin; with every V (and m) times 0.88, the spacing wider than the volumes say, everybody.
    A run with every V and m times 0.88 (its pressures unchanged; the pairing check off, as such
    a field also pairs) fails at the first check, naming limits.max_thin; run.json carries the
    share."""
    from solver.run import SPACING_EVERY

    case = load_case("hydrostatic-2d", ["resolution.H_over_dr=10", "time.t_end=1.0"])
    sim = Simulation(case)
    assert sim.thin_share() == 0.0
    sim.p.vol *= 0.88
    sim.p.mass *= 0.88
    assert sim.thin_share() == 1.0
    case = load_case("hydrostatic-2d", ["resolution.H_over_dr=10", "time.t_end=1.0", "limits.max_paired=1"])
    runner = Runner(case, [Collector()], progress=False)  # (such a field also pairs within 100 steps)
    runner.sim.p.vol *= 0.88
    runner.sim.p.mass *= 0.88
    summary = runner.run()
    assert summary["state"] == "failed" and summary["failure"] == "diverged"
    assert "limits.max_thin = 50 %" in summary["reason"] and "spread apart" in summary["reason"]
    assert summary["steps"] == SPACING_EVERY
    assert summary["spacing"]["max_thin"] == summary["spacing"]["thin"] > case.limits.max_thin


def test_solver_never_imports_zenoh_mcap_or_rerun():
    code = ("import sys, solver.run, solver.cli, solver.bench, solver.library;"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('zenoh', 'mcap', 'rerun')];"
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_dry_run_prints_the_estimate_and_writes_nothing(tmp_path):
    r = slosh("run", "lng-iw", "--dry-run", "--out", str(tmp_path / "o"))
    assert r.returncode == 0
    for key in ("particles", "steps", "CPU cost (est.)", "core-days", "disk: probes.h5", "paper, Table 2", "bar ship"):
        assert key in r.stdout
    assert not (tmp_path / "o").exists()


def test_motion_command_writes_history_stats_and_plot(tmp_path):
    out = tmp_path / "dw.csv"
    r = slosh("motion", "lng-dw", "--out", str(out), "--set", "motion.record=200")
    assert r.returncode == 0, r.stderr
    assert "heave" in r.stdout and "ship scale" in r.stdout
    assert out.with_suffix(".png").stat().st_size > 10_000
    # the written file is a valid motion file for a case at the same scale
    case = build_case({"dims": 2, "tank": {"breadth": 1.0, "height": 0.6}, "water": {"H": 0.3},
                       "resolution": {"H_over_dr": 10}, "time": {"t_end": 1.0}, "output": {"report_scale": 50.0},
                       "motion": {"kind": "file", "path": str(out)}})
    q = motion_from_case(case)(0.5)[0]
    assert q.shape == (6,) and np.any(q != 0)


def test_a_run_uses_no_more_threads_than_its_particles_keep_busy(tmp_path):
    """Below MIN_PARTICLES_PER_THREAD own particles per thread a step costs more on more threads:
    a 32-particle run drops to one thread by itself, the 800-particle one keeps every core."""
    from solver.run import MIN_PARTICLES_PER_THREAD

    cores = min(2, __import__("os").cpu_count() or 1)
    for H_over_dr, threads in ((4, 1), (40, cores)):
        out = tmp_path / str(H_over_dr)
        r = slosh("run", "hydrostatic-2d", "--out", str(out), "--quiet", "--threads", str(cores), "--set",
                  f"resolution.H_over_dr={H_over_dr}", "--set", "time.t_end=0.01")
        assert r.returncode == 0, r.stderr
        run = json.loads((out / "run.json").read_text())
        assert run["particles"] < 2 * MIN_PARTICLES_PER_THREAD or threads > 1
        assert run["threads"] == threads, run
