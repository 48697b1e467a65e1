"""Tank geometry: convex prismatic tanks as sets of planes, and particle generation.

Coordinates are always 3-vectors (x, y, z): x along the tank length, y across, z up.
A 2D run lives in the transverse plane x = 0 and uses only the (y, z) components.
A tank is a convex polygonal cross-section in (y, z), extruded along x in 3D.
Each wall plane k has an inward unit normal n_k and offset d_k; the signed distance
s_k(r) = n_k . r - d_k is positive inside the tank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def polygon_ccw(vertices) -> np.ndarray:
    """Vertices as an (n, 2) array in counter-clockwise order; raise if not convex."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        raise ValueError("a polygon needs at least 3 (y, z) vertices")
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    if abs(area2) < 1e-12:
        raise ValueError("the polygon has zero area")
    if area2 < 0:
        v = v[::-1].copy()
    e = np.roll(v, -1, axis=0) - v
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if np.any(cross < -1e-12 * np.max(np.abs(e)) ** 2):
        raise ValueError("the polygon is not convex")
    if np.any(np.linalg.norm(e, axis=1) < 1e-12):
        raise ValueError("the polygon has repeated vertices")
    return v


@dataclass(frozen=True)
class TankGeometry:
    """A convex prismatic tank in the tank frame."""

    dims: int
    polygon: np.ndarray  # (n, 2) CCW (y, z) vertices [m]
    length: float  # along x, 3D only [m]
    normals: np.ndarray  # (K, 3) inward unit normals
    offsets: np.ndarray  # (K,) plane offsets d_k [m]

    @property
    def zmin(self) -> float:
        return float(self.polygon[:, 1].min())

    @property
    def zmax(self) -> float:
        return float(self.polygon[:, 1].max())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([0.0, self.polygon[:, 0].min(), self.polygon[:, 1].min()])
        hi = np.array([self.length if self.dims == 3 else 0.0, self.polygon[:, 0].max(), self.polygon[:, 1].max()])
        return lo, hi

    def wall_names(self) -> list[str]:
        """A name per wall plane, in the order of ``normals``."""
        return segment_names(self.polygon) + (["end wall x = 0", "end wall x = L"] if self.dims == 3 else [])

    def signed(self, pts: np.ndarray) -> np.ndarray:
        """(n, K) signed distances, positive inside."""
        return pts @ self.normals.T - self.offsets

    def outside(self, pts: np.ndarray) -> np.ndarray:
        """Largest plane violation, positive outside [m]."""
        return np.max(-self.signed(pts), axis=1)

    def distance_outside(self, pts: np.ndarray) -> np.ndarray:
        """Euclidean distance from outside points to the tank (0 inside) [m]."""
        d2 = _polygon_distance(pts[:, 1:], self.polygon)
        if self.dims == 3:
            dx = np.maximum(np.maximum(-pts[:, 0], pts[:, 0] - self.length), 0.0)
            return np.sqrt(d2**2 + dx**2)
        return d2

    def volume_below(self, z: float) -> float:
        """The tank's volume below height ``z`` (2D: its area, per unit depth) [m^3 or m^2]."""
        return polygon_area_below(self.polygon, z) * (self.length if self.dims == 3 else 1.0)

    def fill_level(self, volume: float) -> float:
        """The height of a still free surface over ``volume`` of water in the tank (2D: an area
        per unit depth), the inverse of ``volume_below`` (bisection to 1e-12 of the tank's height)."""
        lo, hi = self.zmin, self.zmax
        if not 0.0 <= volume <= self.volume_below(hi):
            raise ValueError(f"fill_level: {volume:g} is not between 0 and the tank's volume {self.volume_below(hi):g}")
        while hi - lo > 1e-12 * (self.zmax - self.zmin):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.volume_below(mid) < volume else (lo, mid)
        return 0.5 * (lo + hi)

    def wall_area(self) -> float:
        """Wetted-wall area scale: perimeter (2D, per unit depth) or surface (3D) [m or m^2]."""
        per = float(np.sum(np.linalg.norm(np.roll(self.polygon, -1, 0) - self.polygon, axis=1)))
        if self.dims == 2:
            return per
        return per * self.length + 2.0 * polygon_area(self.polygon)


def polygon_area(poly: np.ndarray) -> float:
    return 0.5 * float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))


def polygon_area_below(poly: np.ndarray, z: float) -> float:
    """Area of the part of a CCW (y, z) polygon below height ``z`` (the polygon clipped at z)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        if a[1] <= z:
            out.append(a)
        if (a[1] <= z) != (b[1] <= z):
            out.append(a + (z - a[1]) / (b[1] - a[1]) * (b - a))
    return polygon_area(np.array(out)) if len(out) >= 3 else 0.0


def _polygon_distance(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of (n, 2) points to a convex polygon (0 inside)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", p[:, None, :] - a[None], ab) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    d = np.min(np.linalg.norm(p[:, None, :] - closest, axis=2), axis=1)
    inside = np.all((ab[None, :, 0] * (p[:, None, 1] - a[None, :, 1]) - ab[None, :, 1] * (p[:, None, 0] - a[None, :, 0])) >= 0, axis=1)
    return np.where(inside, 0.0, d)


def segment_names(poly) -> list[str]:
    """A name per edge of a (y, z) polygon (vertex k to k+1) from its direction: bottom, roof,
    walls, chamfers, left and right of the polygon's mean y."""
    yz = np.asarray(poly, dtype=float)
    cy = yz[:, 0].mean()
    zmin, zmax = yz[:, 1].min(), yz[:, 1].max()
    names = []
    for k in range(len(yz)):
        (y0, z0), (y1, z1) = yz[k], yz[(k + 1) % len(yz)]
        side = "right" if (y0 + y1) / 2 > cy else "left"
        ang = abs(math.degrees(math.atan2(z1 - z0, y1 - y0))) % 180
        if ang < 10 or ang > 170:
            names.append("bottom" if max(z0, z1) < (zmin + zmax) / 2 else "roof")
        elif 80 < ang < 100:
            names.append(f"{side} wall")
        else:
            names.append(f"{'lower' if (z0 + z1) / 2 < (zmin + zmax) / 2 else 'upper'} chamfer {side}")
    return names


def make_tank(dims: int, vertices, length: float) -> TankGeometry:
    poly = polygon_ccw(vertices)
    normals, offsets = [], []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        t = (b - a) / np.linalg.norm(b - a)
        n = np.array([0.0, -t[1], t[0]])  # inward for a CCW polygon
        normals.append(n)
        offsets.append(n[1] * a[0] + n[2] * a[1])
    if dims == 3:
        normals += [np.array([1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])]
        offsets += [0.0, -length]
    return TankGeometry(dims, poly, float(length), np.array(normals), np.array(offsets))


def lattice(lo: np.ndarray, hi: np.ndarray, dr: float, dims: int) -> np.ndarray:
    """Cell-centred lattice points (i + 1/2) dr from ``lo`` that lie below ``hi``."""
    axes = []
    for k in range(3):
        if dims == 2 and k == 0:
            axes.append(np.array([0.0]))
            continue
        n = int(np.floor((hi[k] - lo[k]) / dr + 1e-9))
        axes.append(lo[k] + (np.arange(n) + 0.5) * dr)
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def wall_particles(tank: TankGeometry, dr: float, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Fixed boundary particles in layers parallel to each wall plane, out to ``reach``.

    Each plane owns the outside points for which it is the most violated plane, so that
    the layers of neighbouring planes tile the corner wedges (chamfers included)
    without overlap. Lattices are aligned with the fluid lattice along the axes.
    Returns positions (M, 3) and the inward normal of each particle's plane (M, 3).
    """
    lo, hi = tank.bounds()
    lo_g = lo - reach - dr
    hi_g = hi + reach + dr
    n_layers = int(np.ceil(reach / dr)) + 1
    out, normals = [], []
    for k, n in enumerate(tank.normals):
        t1, t2 = _plane_basis(n, tank.dims)
        p0 = n * tank.offsets[k]
        corners = np.array(np.meshgrid(*zip(lo_g, hi_g), indexing="ij")).reshape(3, -1).T
        c1 = (corners - p0) @ t1
        # align the in-plane lattice with the fluid lattice (origin at lo + dr/2)
        s1 = _aligned_range(c1.min(), c1.max(), ((lo + 0.5 * dr) - p0) @ t1, dr)
        grids = [s1]
        if t2 is not None:
            c2 = (corners - p0) @ t2
            grids.append(_aligned_range(c2.min(), c2.max(), ((lo + 0.5 * dr) - p0) @ t2, dr))
        for layer in range(n_layers):
            base = p0 - (layer + 0.5) * dr * n
            if t2 is None:
                pts = base + s1[:, None] * t1
            else:
                a, b = np.meshgrid(grids[0], grids[1], indexing="ij")
                pts = base + a.ravel()[:, None] * t1 + b.ravel()[:, None] * t2
            viol = -tank.signed(pts)
            vmax = viol.max(axis=1)
            tol = 1e-6 * dr
            owner = np.argmax(viol >= (vmax - tol)[:, None], axis=1)
            keep = (owner == k) & (vmax > 0) & (tank.distance_outside(pts) <= reach + 1e-9)
            out.append(pts[keep])
            normals.append(np.tile(n, (int(keep.sum()), 1)))
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    keep = _dedupe(pts, 0.3 * dr)
    return pts[keep], np.concatenate(normals)[keep] if normals else np.zeros((0, 3))


def _plane_basis(n: np.ndarray, dims: int):
    if dims == 2 or abs(n[0]) < 0.5:
        t1 = np.array([0.0, n[2], -n[1]])
        t1 /= np.linalg.norm(t1)
        return t1, (np.array([1.0, 0.0, 0.0]) if dims == 3 else None)
    return np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])


def _aligned_range(cmin: float, cmax: float, anchor: float, dr: float) -> np.ndarray:
    i0 = int(np.floor((cmin - anchor) / dr)) - 1
    i1 = int(np.ceil((cmax - anchor) / dr)) + 1
    return anchor + np.arange(i0, i1 + 1) * dr


def _dedupe(pts: np.ndarray, tol: float) -> np.ndarray:
    """Mask keeping one point of every cluster closer than ``tol``."""
    drop = np.zeros(len(pts), dtype=bool)
    if len(pts) == 0:
        return ~drop
    for i, j in cKDTree(pts).query_pairs(tol, output_type="ndarray"):
        if not drop[i]:
            drop[j] = True
    return ~drop


#: quadrature of a sensor face: 3-point Gauss-Legendre on a segment (2D, exact to degree 5);
#: on a disk the 7-point rule with the centre at weight 1/4 and six points at sqrt(2/3) R at
#: weight 1/8 (3D, exact to degree 3)
_GAUSS3 = ((-math.sqrt(0.6), 5.0 / 18.0), (0.0, 8.0 / 18.0), (math.sqrt(0.6), 5.0 / 18.0))


def face_basis(n: np.ndarray, dims: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Orthonormal directions in the wall plane of unit normal ``n``: the one along a 2D wall
    (t2 None), or two spanning the plane in 3D."""
    if dims == 2:
        return np.array([0.0, -n[2], n[1]]), None
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def sensor_points(positions: np.ndarray, normals: np.ndarray, sizes: np.ndarray, dims: int):
    """Quadrature points on each sensor face (in the wall plane, centred on the probe).

    Returns (points (Q, 3), owner probe of each point (Q,), weight of each point (Q,)); the
    weights of a probe sum to 1. A probe of size 0 is its centre alone.
    """
    pts, owner, wts = [], [], []
    for k, (c, n, size) in enumerate(zip(positions, normals, sizes)):
        n = n / np.linalg.norm(n)
        if size <= 0.0:
            pts.append(c), owner.append(k), wts.append(1.0)
            continue
        t1, t2 = face_basis(n, dims)
        if dims == 2:
            for x, w in _GAUSS3:
                pts.append(c + 0.5 * size * x * t1), owner.append(k), wts.append(w)
            continue
        pts.append(c), owner.append(k), wts.append(0.25)
        r = math.sqrt(2.0 / 3.0) * 0.5 * size
        for j in range(6):
            a = math.pi * j / 3.0
            pts.append(c + r * (math.cos(a) * t1 + math.sin(a) * t2)), owner.append(k), wts.append(0.125)
    return (np.array(pts, dtype=np.float64).reshape(-1, 3), np.array(owner, dtype=np.int64),
            np.array(wts, dtype=np.float64))


@dataclass
class LoadMap:
    """How sensor points collect the wall's load (``physics.wall_load``).

    Each sensor point lies on one wall plane; the boundary particles of that plane (all
    layers) within one spacing of the point along the wall carry hat weights
    prod (1 - |d.t|/dr) over the plane's lattice axes t, divided by dr^(d-1) times the sum
    of the weights over the first layer (1 away from the plane's edges), and by ``unit``: a
    column's load [N, per metre in 2D] becomes a pressure [Pa] that a uniform pressure reads
    exactly. ``start``/``point``/``weight``: CSR by boundary particle.
    ``plane_start``/``plane_points``: the sensor points of each tank plane (CSR by plane).
    ``scale``: the same normalisation per point, for loads not carried by a boundary particle
    (the wall repulsion of a particle, spread with the same hat).
    """

    start: np.ndarray
    point: np.ndarray
    weight: np.ndarray
    plane_start: np.ndarray
    plane_points: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    scale: np.ndarray
    #: each point's reading in a uniform unit pressure before the division by it: next to a
    #: corner the kernel support of the boundary particles is cut by the other wall (the column
    #: at dr/2 from a right-angle corner carries 0.68 of the load of the others, the next 0.93),
    #: which a transducer calibrated in still water does not show
    unit: np.ndarray


def plane_lattice(anchor: np.ndarray, n: np.ndarray, t1: np.ndarray, t2: np.ndarray, reach: float, dr: float,
                  tank: TankGeometry) -> np.ndarray:
    """Fluid points on the lattice of a wall plane, as water settled against it lies: layers
    dr/2, 3 dr/2, ... inside the plane, in line with the boundary particle ``anchor`` (a first
    layer one) along the wall (``t2`` zero in 2D), within ``reach`` of the anchor's column,
    and at least dr/2 inside every other wall."""
    k = int(np.ceil(reach / dr)) + 1
    layers = np.arange(1, k + 2) * dr
    along = np.arange(-k, k + 1) * dr
    across = along if np.any(t2) else np.zeros(1)
    m, a, b = np.meshgrid(layers, along, across, indexing="ij")
    pts = anchor + m.reshape(-1, 1) * n + a.reshape(-1, 1) * t1 + b.reshape(-1, 1) * t2
    return pts[np.min(tank.signed(pts), axis=1) >= 0.5 * dr * (1.0 - 1e-6)]


def load_map(points: np.ndarray, point_normals: np.ndarray, tank: TankGeometry, wall_pos: np.ndarray,
             wall_nrm: np.ndarray, dr: float, support: float, unit_load) -> LoadMap:
    """The ``LoadMap`` of sensor points (Q, 3) with their probes' inward normals (Q, 3).

    ``unit_load(boundary particles, fluid points)`` is the normal load of each boundary
    particle from fluid points at rest in a uniform unit pressure; each sensor point is
    calibrated by its reading over the water settled against its wall (``plane_lattice``, out
    to the kernel ``support`` and a spacing beyond the point's columns)."""
    q_n, m = len(points), len(wall_pos)
    planes = np.zeros(q_n, dtype=np.int64)
    t1 = np.zeros((q_n, 3))
    t2 = np.zeros((q_n, 3))
    scale = np.zeros(q_n)
    unit = np.zeros(q_n)
    rows_w, rows_p, rows_h = [], [], []
    for c in range(q_n):
        dist = np.abs(tank.normals @ points[c] - tank.offsets)
        on = dist <= dist.min() + 1e-9 * max(1.0, float(np.abs(tank.offsets).max()))
        cand = np.nonzero(on)[0]
        q = int(cand[np.argmax(tank.normals[cand] @ point_normals[c])])  # a corner point: the probe's own wall
        planes[c] = q
        n = tank.normals[q]
        a, b = _plane_basis(n, tank.dims)
        t1[c] = a
        if b is not None:
            t2[c] = b
        sel = np.nonzero(np.abs(wall_nrm @ n - 1.0) < 1e-12)[0]
        d = wall_pos[sel] - points[c]
        hat = np.clip(1.0 - np.abs(d @ t1[c]) / dr, 0.0, None) * np.clip(1.0 - np.abs(d @ t2[c]) / dr, 0.0, None)
        depth = tank.offsets[q] - wall_pos[sel] @ n
        first = np.abs(depth - 0.5 * dr) < 0.25 * dr
        norm = dr ** (tank.dims - 1) * hat[first].sum()
        if norm <= 0.0:
            raise ValueError(f"sensor point {points[c].tolist()} has no boundary particle behind it")
        keep = hat > 0.0
        w = sel[keep]
        weight = hat[keep] / norm
        anchor = wall_pos[sel[np.argmax(first & keep)]]  # a first-layer particle of the point's columns
        water = plane_lattice(anchor, n, t1[c], t2[c], support + 2.0 * dr, dr, tank)
        unit[c] = float(np.sum(weight * unit_load(w, water)))
        if unit[c] <= 0.0:
            raise ValueError(f"sensor point {points[c].tolist()} carries no load in a uniform pressure")
        scale[c] = 1.0 / norm / unit[c]
        rows_w.append(w), rows_p.append(np.full(len(w), c)), rows_h.append(weight / unit[c])
    w = np.concatenate(rows_w) if rows_w else np.zeros(0, dtype=np.int64)
    p = np.concatenate(rows_p) if rows_p else np.zeros(0, dtype=np.int64)
    h = np.concatenate(rows_h) if rows_h else np.zeros(0)
    order = np.lexsort((p, w))
    start = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(w, minlength=m), out=start[1:])
    porder = np.argsort(planes, kind="stable")
    pstart = np.zeros(len(tank.normals) + 1, dtype=np.int64)
    np.cumsum(np.bincount(planes, minlength=len(tank.normals)), out=pstart[1:])
    return LoadMap(start, p[order].astype(np.int64), h[order], pstart, porder.astype(np.int64), t1, t2, scale, unit)
