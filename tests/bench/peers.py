"""slosh and PySPH 1.0b2 side by side on this machine: CPU time per step of two dam breaks,
each code with its own stock scheme, kernel, h/dx, c0 and time-step rule.

- "3d": PySPH's ``dam_break_3d`` example with only its geometry changed (container
  1.6 x 0.67 x 0.4 m, column 0.4 x 0.67 x 0.3 m, no obstacle, so c0 = 10 sqrt(2 g 0.3): the
  example's own rule, which its module constant fixes for its 0.55 m column), dx 0.0085 m,
  128,310 fluid particles; slosh the same tank and column with c0 = 10 sqrt(2 g H).
- "2d": PySPH's ``dam_break_2d`` (1 x 2 m column, dx 0.01; its particles' h and m taken from
  ``--dx``, which the example takes from its default dx 0.03 instead); slosh's built-in
  dam-break-2d at dr 0.01 (H_over_dr 200).

    make bench-peers
    python -m tests.bench.peers [--pairs 3] [--short 50] [--long 100] [--core 1] [--scale 1]

Builds PySPH in bench-out/peers-venv (once), then runs per case slosh short, PySPH short,
slosh long, PySPH long, ... (``--pairs`` times), each a process pinned to one core with one
thread. The CPU time per step is (long - short) / (steps difference), median over the pairs:
start-up, JIT loading and PySPH's compile (cached in ~/.pysph, done by a warm-up run) cancel.
The mean dt is the simulated time of those steps over their number (PySPH's first 50 steps
are damped, so ``--short`` should be at least 50). Neighbours: fluid and wall (boundary)
particles within 2h of a fluid particle, self excluded; slosh's after its first step, PySPH's
on its initial arrays. Prints one JSON line; exits 0 with "skipped: ..." when PySPH cannot be
built or imported. ``python -m tests.bench.peers {slosh,pysph} --case 3d --steps N`` is one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench-out"
PEERS_VENV = OUT / "peers-venv"
PEERS_PYTHON = PEERS_VENV / "bin" / "python"
PYSPH_VERSION = "1.0b2"
PYSPH_DEPS = ["cython<3.1", "numpy<2", "mako", "cyarray==1.2", "compyle==0.9.1", "pytools", "beaker", "wheel"]
G = 9.81
DX = {"3d": 0.0085, "2d": 0.01}
BOX = {"container": (1.6, 0.67, 0.4), "column": (0.4, 0.67, 0.3)}  # (x, y, z) [m]


# ---- one run of slosh (the project's venv) ------------------------------------------------
def slosh_case(case: str, dx: float) -> dict:
    """The slosh case dict: the 3D box, or the built-in dam-break-2d at dr = dx."""
    from solver.library import read_case_data  # slosh's venv only: PySPH's imports this file too

    if case == "2d":
        data, _ = read_case_data("dam-break-2d")
        data["resolution"] = {**data["resolution"], "H_over_dr": None, "dr": dx}
        return data
    (L, B, Ht), (lc, bc, hc) = BOX["container"], BOX["column"]
    return {"name": "peers-box-3d", "dims": 3, "tank": {"kind": "box", "length": L, "breadth": B, "height": Ht},
            "water": {"kind": "column", "x": [0.0, lc], "y": [0.0, bc], "z": [0.0, hc]},
            "fluid": {"c0": 10.0 * math.sqrt(2.0 * G * hc)}, "resolution": {"dr": dx}}


def run_slosh(case: str, steps: int, dx: float) -> dict:
    from solver.case import build_case  # slosh's venv only, as above
    from solver.simulation import Simulation

    sim = Simulation(build_case(slosh_case(case, dx)))
    umax, nbr = 0.0, 0.0
    t0 = time.process_time()
    for k in range(steps):
        sim.advance(umax)
        umax = sim.diagnostics().max_mach * sim.prm.c0
        if k == 0:
            t1 = time.process_time()
            nbr = sim.mean_neighbours()  # the stage state exists only after a step
            t0 += time.process_time() - t1
    cpu = time.process_time() - t0
    r = sim.case.resolution
    return {"cpu_s": cpu, "steps": steps, "t": sim.t, "particles": sim.n, "wall_particles": len(sim.wall_pos),
            "mean_neighbours": nbr, "force_evals": 4 * steps, "h_over_dr": r.h_over_dr, "c0": sim.prm.c0,
            "kernel": r.kernel, "scheme": f"Riemann-SPH ({r.riemann}, MUSCL {r.limiter}, wall {r.wall}, "
            f"shifting {r.shifting})", "integrator": "RK4", "dt_rule": f"fixed {r.cfl} h / c0"}


# ---- one run of PySPH (the peers venv) ----------------------------------------------------
def pysph_app(case: str):
    """The example's Application, with the changes the module docstring lists."""
    if case == "3d":
        from pysph.examples import dam_break_3d as ex  # the peers venv only
        from pysph.examples._db_geometry import DamBreak3DGeometry

        class Box(ex.DamBreak3D):
            def consume_user_options(self):
                super().consume_user_options()
                (L, B, H), (lc, bc, hc) = BOX["container"], BOX["column"]
                self.geom = DamBreak3DGeometry(
                    container_length=L, container_width=B, container_height=H, fluid_column_length=lc,
                    fluid_column_width=bc, fluid_column_height=hc, with_obstacle=False, dx=self.dx,
                    nboundary_layers=ex.nboundary_layers, hdx=self.hdx, rho0=ex.ro)
                self.co = 10.0 * self.geom.get_max_speed(g=G)

            def create_scheme(self):
                s = super().create_scheme()
                s.solids = ["boundary"]  # no obstacle array
                return s

            def configure_scheme(self):
                super().configure_scheme()
                self.scheme.configure(c0=self.co)

        return Box(fname="peers_3d")
    from pysph.examples import dam_break_2d as ex

    class Column(ex.DamBreak2D):
        def create_particles(self):
            arrays = super().create_particles()
            for pa in arrays:
                pa.h[:] = self.h
                pa.m[:] = ex.ro * self.dx**2
            return arrays

    return Column(fname="peers_2d")


def pysph_neighbours(arrays, dim: int) -> float:
    """Mean count of particles of all arrays within 2h of a fluid particle (LinkedListNNPS)."""
    from cyarray.api import UIntArray  # the peers venv only
    from pysph.base.nnps import LinkedListNNPS

    nnps = LinkedListNNPS(dim=dim, particles=arrays, radius_scale=2.0)
    fluid = arrays[0]
    xf = np.c_[fluid.x, fluid.y, fluid.z]
    r2 = (2.0 * fluid.h) ** 2
    nbrs, count = UIntArray(), 0
    for s, src in enumerate(arrays):
        xs = np.c_[src.x, src.y, src.z]
        nnps.set_context(s, 0)
        for i in range(len(xf)):
            nnps.get_nearest_particles(s, 0, i, nbrs)
            j = nbrs.get_npy_array()
            count += int(np.count_nonzero(np.sum((xs[j] - xf[i]) ** 2, axis=1) < r2[i])) - (s == 0)
    return count / len(xf)


def run_pysph(case: str, steps: int, dx: float) -> dict:
    import pysph  # the peers venv only

    app = pysph_app(case)
    run_dir = OUT / "peers-runs" / case
    app.setup(["--dx", str(dx), "--max-steps", str(steps), "--disable-output", "-q", "--no-openmp",
               "-d", str(run_dir)])  # parses, builds the particles, compiles (or loads from ~/.pysph)
    solver, integ = app.solver, app.solver.integrator
    arrays = app.particles
    dim = 3 if case == "3d" else 2
    nbr = pysph_neighbours(arrays, dim)
    evals = 0
    compute = integ.compute_accelerations

    def counted(*args, **kw):  # the compiled integrator calls back into this Python method
        nonlocal evals
        evals += 1
        return compute(*args, **kw)

    integ.compute_accelerations = counted
    t0 = time.process_time()
    solver.solve(show_progress=False)
    cpu = time.process_time() - t0
    scheme = getattr(app.scheme, "scheme", app.scheme)  # 2D: the SchemeChooser's choice
    return {"cpu_s": cpu, "steps": solver.count, "t": solver.t, "particles": arrays[0].get_number_of_particles(),
            "wall_particles": sum(pa.get_number_of_particles() for pa in arrays[1:]), "mean_neighbours": nbr,
            "force_evals": evals, "h_over_dr": app.hdx, "c0": scheme.c0, "kernel": type(solver.kernel).__name__,
            "scheme": f"{type(scheme).__name__} (alpha {scheme.alpha}, gamma {scheme.gamma}, hg_correction "
            f"{scheme.hg_correction}, update_h {scheme.update_h})", "integrator": type(integ).__name__,
            "dt_rule": f"adaptive cfl {solver.cfl} min(h / max(c0 + |h v.x / r^2|), sqrt(h / |a|max)), "
            f"damped over the first {solver.n_damp} steps", "pysph": pysph.__version__}


# ---- the benchmark ---------------------------------------------------------------------
def ensure_pysph(python: str) -> str | None:
    """Build PySPH in its venv unless it imports; the reason it cannot, or None."""
    check = [str(PEERS_PYTHON), "-c", f"import pysph.solver.application; assert pysph.__version__ == {PYSPH_VERSION!r}"]
    if PEERS_PYTHON.exists() and subprocess.run(check, capture_output=True).returncode == 0:
        return None
    OUT.mkdir(exist_ok=True)
    log = OUT / "peers-build.log"
    print(f"building PySPH {PYSPH_VERSION} in {PEERS_VENV} (a few minutes; log {log})", file=sys.stderr)
    pip = [str(PEERS_PYTHON), "-m", "pip", "install"]
    with open(log, "w") as f:
        for cmd in ([python, "-m", "venv", str(PEERS_VENV)], pip + PYSPH_DEPS,
                    pip + ["--no-build-isolation", f"pysph=={PYSPH_VERSION}"], check):
            try:
                if subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode != 0:
                    return (f"PySPH {PYSPH_VERSION} could not be built or imported "
                            f"({' '.join(cmd[:4])} failed, see {log})")
            except OSError as err:
                return f"PySPH {PYSPH_VERSION} could not be built ({err})"
    return None


def one_run(code: str, case: str, steps: int, dx: float, core: int) -> dict:
    python = str(PEERS_PYTHON) if code == "pysph" else sys.executable
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    cmd = ["taskset", "-c", str(core), python, "-m", "tests.bench.peers", code, "--case", case, "--steps", str(steps),
           "--dx", repr(dx)]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def figures(short: list[dict], long: list[dict]) -> dict:
    """The per-step figures of the (short, long) pairs of one code."""
    per_step = statistics.median((b["cpu_s"] - a["cpu_s"]) / (b["steps"] - a["steps"]) for a, b in zip(short, long))
    dt = statistics.median((b["t"] - a["t"]) / (b["steps"] - a["steps"]) for a, b in zip(short, long))
    r = long[-1]
    n, nbr, evals = r["particles"], r["mean_neighbours"], r["force_evals"] / r["steps"]
    keep = ("h_over_dr", "c0", "kernel", "scheme", "integrator", "dt_rule", "particles", "wall_particles")
    return {**{k: r[k] for k in keep}, "mean_dt_s": dt, "mean_neighbours": round(nbr, 2),
            "force_evals_per_step": evals, "cpu_s_per_step": per_step,
            "cpu_s_per_step_pairs": [round((b["cpu_s"] - a["cpu_s"]) / (b["steps"] - a["steps"]), 4)
                                     for a, b in zip(short, long)],
            "us_per_particle_step": per_step / n * 1e6,
            "us_per_particle_force_eval": per_step / evals / n * 1e6,
            "ns_per_pair": per_step / evals / (n * nbr) * 1e9,
            "s_per_particle_per_simulated_s": per_step / n / dt}


FIGURES = ("us_per_particle_step", "us_per_particle_force_eval", "ns_per_pair", "s_per_particle_per_simulated_s")


def bench(a) -> dict:
    cases = {}
    for case in ("3d", "2d"):
        dx = DX[case] * a.scale
        for code in ("slosh", "pysph"):  # warm-up: numba's cache loaded, PySPH's extension compiled
            print(f"{case}: warm-up {code}", file=sys.stderr)
            one_run(code, case, 1, dx, a.core)
        runs = {("slosh", "short"): [], ("pysph", "short"): [], ("slosh", "long"): [], ("pysph", "long"): []}
        for k in range(a.pairs):
            for length in ("short", "long"):
                for code in ("slosh", "pysph"):
                    steps = a.short if length == "short" else a.long
                    t0 = time.monotonic()
                    runs[code, length].append(one_run(code, case, steps, dx, a.core))
                    print(f"{case} pair {k + 1}: {code} {steps} steps, {runs[code, length][-1]['cpu_s']:.1f} CPU s "
                          f"({time.monotonic() - t0:.0f} s wall)", file=sys.stderr)
        res = {code: figures(runs[code, "short"], runs[code, "long"]) for code in ("slosh", "pysph")}
        res["slosh_over_pysph"] = {f: res["slosh"][f] / res["pysph"][f] for f in FIGURES}
        cases[case] = {"dx": dx, **res}
    return cases


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("code", nargs="?", choices=("slosh", "pysph"), help="one run of one code (internal)")
    ap.add_argument("--case", choices=("3d", "2d"), default="3d")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--dx", type=float, default=None, help="one run: particle spacing [m]")
    ap.add_argument("--pairs", type=int, default=3, help="interleaved (short, long) pairs per code")
    ap.add_argument("--short", type=int, default=50, help="steps of the short runs")
    ap.add_argument("--long", type=int, default=100, help="steps of the long runs")
    ap.add_argument("--core", type=int, default=1, help="the core the runs are pinned to")
    ap.add_argument("--scale", type=float, default=1.0, help="dx x this (a quick look: 2 is 1/8 of the 3D particles)")
    ap.add_argument("--python", default="python3", help="the Python the PySPH venv is made with")
    a = ap.parse_args()
    if a.code is not None:
        run = run_slosh if a.code == "slosh" else run_pysph
        print(json.dumps(run(a.case, a.steps, a.dx or DX[a.case])))
        return
    reason = ensure_pysph(a.python)
    if reason is not None:
        print(f"skipped: {reason}")
        return
    t0 = time.monotonic()
    cases = bench(a)
    print(json.dumps({"bench": "peers", "pysph": PYSPH_VERSION, "pairs": a.pairs, "steps": [a.short, a.long],
                      "core": a.core, "threads": 1, "machine": _cpu_model(), "wall_s": round(time.monotonic() - t0),
                      **cases}))


def _cpu_model() -> str:
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


if __name__ == "__main__":
    main()
