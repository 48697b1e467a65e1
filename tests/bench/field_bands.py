"""A settled 2D field read in bands of height (issue 34: where has a long run's water spread?).

Per band of 0.1 H: the particle count, the mean and smallest nearest neighbour in dr, the mean
Voronoi cell over the particle's volume (closed cells within 1.5 dr, ``long.cell_volumes``), the
pressure its volume gives (``p = c0^2 (m/V - rho0)``, the masses the case's initial ones by global
id) over rho g H against the hydrostatic 1 - z/H, and the mean initial height of the band's
particles (0.5 everywhere: fully mixed). The t = 0 lattice reads 1, 1, 1 and the hydrostatic.

    python -m tests.bench.field_bands STATE.npz [--case lng-sw-2d] [--set KEY=VALUE ...]

STATE.npz holds ``pos``, ``vol`` and ``gid`` (``tests.bench.settle_from --states``). Prints one
JSON line per band.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.spatial import cKDTree

from solver.library import load_case
from solver.simulation import Simulation
from solver.validation.long import cell_volumes


def bands(pos, vol, mass, z0, case, width: float = 0.1) -> list[dict]:
    pos2 = pos[:, 1:]
    dr, H, fl = case.dr, case.water_depth, case.fluid
    dd, _ = cKDTree(pos2).query(pos2, k=2)
    nn = dd[:, 1] / dr
    ratio = cell_volumes(pos, dr, 2) / vol
    p = fl.c0**2 * (mass / vol - fl.rho0) / (fl.rho0 * fl.g * H)
    z = pos2[:, 1] / H
    out = []
    for a in np.arange(0.0, z.max() + width, width):
        s = (z >= a) & (z < a + width)
        if not s.any():
            continue
        c = ratio[s][np.isfinite(ratio[s])]
        out.append({"z_over_H": [round(a, 3), round(a + width, 3)], "n": int(s.sum()),
                    "nn_dr": float(nn[s].mean()), "nn_min_dr": float(nn[s].min()),
                    "cell_over_vol": float(c.mean()) if len(c) else None, "closed": int(len(c)),
                    "p_over_rho_g_H": float(p[s].mean()), "hydrostatic": 1.0 - (a + 0.5 * width),
                    "origin_z_over_H": float(z0[s].mean() / H)})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("state")
    ap.add_argument("--case", default="lng-sw-2d")
    ap.add_argument("--set", action="append", default=["resolution.H_over_dr=20"])
    a = ap.parse_args(argv)
    case = load_case(a.case, a.set)
    if case.dims != 2:
        raise SystemExit("field_bands reads 2D fields")
    sim = Simulation(case)
    n = sim.n
    mass, z0 = np.empty(n), np.empty(n)
    mass[sim.p.gid[:n]] = sim.p.mass[:n]
    z0[sim.p.gid[:n]] = sim.p.pos[:n, 2]
    d = np.load(a.state)
    gid = d["gid"]
    for row in bands(d["pos"], d["vol"], mass[gid], z0[gid], case):
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
