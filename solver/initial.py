"""Initial particles: water at rest on a lattice with hydrostatic pressure (sec. 4).

Volumes start at dr^d, the density follows from the EOS of the hydrostatic pressure
and the mass is m_i = rho_i(t0) V_0, as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solver.case import Case, ColumnWater
from solver.geometry import TankGeometry, lattice


@dataclass
class Particles:
    """Fluid particle state (SoA, float64) with global ids that stay with the particles."""

    pos: np.ndarray  # (n, 3) [m]
    vel: np.ndarray  # (n, 3) [m/s]
    vol: np.ndarray  # (n,) [m^d]
    mass: np.ndarray  # (n,) [kg or kg/m in 2D]
    gid: np.ndarray  # (n,) int64

    def __len__(self) -> int:
        return len(self.gid)

    def permute(self, order: np.ndarray) -> None:
        for name in ("pos", "vel", "vol", "mass", "gid"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))


def initial_particles(case: Case, tank: TankGeometry) -> Particles:
    dr = case.dr
    d = case.dims
    w = case.water
    lo, hi = tank.bounds()
    if isinstance(w, ColumnWater):
        clo = np.array([0.0 if w.x is None else w.x[0], w.y[0], w.z[0]])
        chi = np.array([tank.length if w.x is None else w.x[1], w.y[1], w.z[1]])
        pts = lattice(clo, chi, dr, d)
        surface = np.full(len(pts), w.z[1])
    else:
        pts = lattice(lo, hi, dr, d)
        pts = pts[pts[:, 2] < tank.zmin + w.H]
        surface = np.full(len(pts), tank.zmin + w.H)
    inside = np.min(tank.signed(pts), axis=1) >= 0.5 * dr * (1.0 - 1e-6)
    pts = pts[inside]
    surface = surface[inside]
    vol = np.full(len(pts), dr**d)
    if not isinstance(w, ColumnWater) and w.mode1_amplitude != 0.0:
        surface = stretch_to_mode1(case, tank, pts, vol)
    if len(pts) == 0:
        raise ValueError("resolution: no fluid particle fits in the water region at this dr")
    n = len(pts)
    return Particles(
        pos=np.ascontiguousarray(pts),
        vel=np.zeros((n, 3)),
        vol=vol,
        mass=hydrostatic_mass(case, pts, vol, surface),
        gid=np.arange(n, dtype=np.int64),
    )


def stretch_to_mode1(case: Case, tank: TankGeometry, pts: np.ndarray, vol: np.ndarray) -> np.ndarray:
    """First sloshing mode: stretches each column (in place, positions and volumes) to the
    surface H + A cos(pi y'/B) of ``water.mode1_amplitude``; returns that surface height [m]."""
    w = case.water
    y0, y1 = tank.polygon[:, 0].min(), tank.polygon[:, 0].max()
    eta = w.mode1_amplitude * np.cos(math.pi * (pts[:, 1] - y0) / (y1 - y0))
    stretch = (w.H + eta) / w.H
    pts[:, 2] = tank.zmin + (pts[:, 2] - tank.zmin) * stretch
    vol *= stretch
    return tank.zmin + w.H + eta


def hydrostatic_mass(case: Case, pts: np.ndarray, vol: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """m = rho V with rho from the EOS of the hydrostatic pressure under ``surface`` [kg or kg/m]."""
    f = case.fluid
    p = f.rho0 * f.g * (surface - pts[:, 2])
    rho = f.rho0 + p / f.c0**2
    return rho * vol
