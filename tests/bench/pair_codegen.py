"""What the compiler made of the pair loops (``physics.pair_kernels``, ``wall_kernel``, ``shift_kernel``), in 2D
and 3D.

    python -m tests.bench.pair_codegen

Compiles the kernels afresh (numba's cache pointed at a temporary folder, since cached code
cannot be inspected) and counts, in each kernel's generated x86 code, the instructions that
matter for a pair loop: divisions and square roots, scalar and packed multiply/FMA/add, blends,
compares and conditional jumps. The counts cover the whole compiled function (every
kernel/solver/limiter branch and numba's wrappers), so they compare versions rather than give
the work per pair. Prints one JSON line per (dims, kernel).
"""

from __future__ import annotations

import collections
import json
import os
import re
import sys
import tempfile

OPS = ("vdivsd", "vdivpd", "vsqrtsd", "vsqrtpd", "vmulsd", "vmulpd", "vaddsd", "vaddpd", "vsubsd", "vsubpd",
       "vfmadd", "vfmsub", "vfnmadd", "vblendvpd", "vcmpltsd", "vucomisd")


def counts(asm: str) -> dict:
    ops = collections.Counter(m.group(1) for m in re.finditer(r"^\s+([a-z][a-z0-9]*)\s", asm, re.M))
    out = {}
    for op in OPS:
        if op in ("vfmadd", "vfmsub", "vfnmadd"):  # vfmadd231sd, vfmadd213pd, ...: scalar and packed apart
            out[op + "_sd"] = sum(v for k, v in ops.items() if k.startswith(op) and k.endswith("sd"))
            out[op + "_pd"] = sum(v for k, v in ops.items() if k.startswith(op) and k.endswith("pd"))
        else:
            out[op] = ops[op]
    out["jcc"] = sum(v for k, v in ops.items() if k.startswith("j") and k != "jmp")
    out["instructions"] = sum(ops.values())
    return {k: v for k, v in out.items() if v}


def main() -> None:
    if "solver" in sys.modules:
        raise SystemExit("run as its own process: python -m tests.bench.pair_codegen")
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="slosh-codegen-")
    from solver.bench import bench_case
    from solver.case import build_case
    from solver.simulation import Simulation

    for dims in (2, 3):
        sim = Simulation(build_case(bench_case(dims, 500, 2.0 if dims == 2 else 1.5, "delta-plus")))
        sim.advance(0.0)  # compiles the kernels for the case's argument types
        loops = {name: getattr(sim.pairs, name) for name in ("within_support", "gradients", "fluid_forces")}
        loops.update(wall_forces=sim.wall_forces, shifting_field=sim.shifting_field)
        for name, loop in loops.items():
            asm = "\n".join(loop.inspect_asm().values())
            print(json.dumps({"dims": dims, "kernel": name, **counts(asm)}))


if __name__ == "__main__":
    main()
