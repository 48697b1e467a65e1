"""Probe layout files: the probes of a tank in a CSV a user can read and edit.

Format: optional leading comment lines (``# scale = model|ship``, ``# lambda = 50``), then
the header ``name,x,y,z,nx,ny,nz`` (position [m] and inward wall normal in the tank frame),
optionally followed by ``size`` (the sensor face: length along the wall in 2D, diameter in
3D [m], at the file's scale; 0 = a point).
Positions are converted to the simulated scale by Froude scaling; a 2D case keeps the
probes that lie on its section x = ``section_x`` (simulated scale) as (y, z).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from solver.scaling import Froude
from solver.textfile import read_text

COLUMNS = ("name", "x", "y", "z", "nx", "ny", "nz")
OPTIONAL = ("size",)


class LayoutError(ValueError):
    pass


def read_layout(path: Path) -> tuple[dict, list[dict]]:
    if not path.is_file():
        raise LayoutError(f"probe_layout.path: no such file {path}")
    meta, lines = {}, []
    for line in read_text(path, "probe_layout.path", LayoutError).splitlines():
        if line.startswith("#"):
            if "=" in line:
                k, v = line[1:].split("=", 1)
                meta[k.strip().lower()] = v.strip().lower()
        elif line.strip():
            lines.append(line)
    rows = list(csv.DictReader(lines))
    header = [c.strip() for c in rows[0].keys()] if rows else []
    if header not in (list(COLUMNS), list(COLUMNS + OPTIONAL)):
        raise LayoutError(f"probe_layout.path: {path.name} needs the header {','.join(COLUMNS)}[,size]")
    cols = COLUMNS[1:] + OPTIONAL if len(header) > len(COLUMNS) else COLUMNS[1:]
    probes = []
    for n, r in enumerate(rows, start=2):
        try:
            vals = [float(r[c]) for c in cols]
        except (TypeError, ValueError):
            raise LayoutError(f"probe_layout.path: row {n} of {path.name} is not numeric") from None
        size = vals[6] if len(vals) > 6 else 0.0
        if size < 0:
            raise LayoutError(f"probe_layout.path: row {n} of {path.name} has a negative size")
        probes.append({"name": r["name"].strip(), "pos": np.array(vals[:3]), "normal": np.array(vals[3:6]),
                       "size": size})
    return meta, probes


def layout_probes(path: Path, *, dims: int, lam: float, scale: str | None, section_x: float | None) -> list[dict]:
    """Case-model probe entries from a layout file, at the simulated scale."""
    meta, probes = read_layout(path)
    scale = scale or meta.get("scale") or "model"
    if "lambda" in meta and abs(float(meta["lambda"]) - lam) > 1e-9 * lam:
        raise LayoutError(f"probe_layout.path: {path.name} declares lambda = {meta['lambda']}, "
                          f"the case has output.report_scale = {lam:g}")
    factor = 1.0 / Froude(lam).length if scale == "ship" else 1.0
    out = []
    for p in probes:
        pos = p["pos"] * factor
        nrm = p["normal"] / np.linalg.norm(p["normal"])
        size = p["size"] * factor
        if dims == 3:
            out.append({"name": p["name"], "position": pos.tolist(), "normal": nrm.tolist(), "size": size})
        elif section_x is not None and abs(pos[0] - section_x) <= 1e-6 * max(abs(section_x), 1e-3) and abs(nrm[0]) < 1e-9:
            out.append({"name": p["name"], "position": pos[1:].tolist(), "normal": nrm[1:].tolist(), "size": size})
    if dims == 2 and section_x is None:
        raise LayoutError("probe_layout.section_x: a 2D case needs the section x to pick its probes")
    return out
