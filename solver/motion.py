"""Imposed 6-DOF tank motion and the tank-frame kinematics it induces.

Convention (system spec, "Conventions"): DOFs (surge, sway, heave) [m] of the pivot and
Cardan angles (roll, pitch, yaw) [deg in files, rad inside] with R = Rz(yaw) Ry(pitch) Rx(roll),
about the case's pivot. The solver works in the tank frame, so the motion enters as
gravity rotated into the tank axes plus the fictitious forces (physics.frame_force).
"""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
from scipy.interpolate import CubicSpline

from solver.case import DOFS, Case, FileMotion, HarmonicMotion, SeaStateMotion
from solver.seastate import synthesize
from solver.scaling import Froude
from solver.textfile import read_text

ROTATIONS = (3, 4, 5)


class MotionError(ValueError):
    """A motion history that cannot be used; the message says what is wrong."""


class Motion:
    """DOF history q(t), q'(t), q''(t) at the simulated scale (translations m, angles rad)."""

    def __init__(self, spline: CubicSpline | None = None, harmonic: tuple | None = None, t_max: float = math.inf):
        self._spline = spline
        self._harmonic = harmonic
        self.t_max = t_max

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._spline is not None:
            return self._spline(t), self._spline(t, 1), self._spline(t, 2)
        q = np.zeros(6)
        dq = np.zeros(6)
        ddq = np.zeros(6)
        if self._harmonic is not None:
            dof, amp, period, ramp = self._harmonic
            w = 2.0 * math.pi / period
            r, dr_, ddr = _quintic_ramp(t, ramp)
            s, c = math.sin(w * t), math.cos(w * t)
            q[dof] = amp * r * s
            dq[dof] = amp * (dr_ * s + r * w * c)
            ddq[dof] = amp * (ddr * s + 2.0 * dr_ * w * c - r * w * w * s)
        return q, dq, ddq


def _quintic_ramp(t: float, ramp: float) -> tuple[float, float, float]:
    """C2 ramp 10s^3 - 15s^4 + 6s^5 and its first two time derivatives."""
    if ramp <= 0.0 or t >= ramp:
        return 1.0, 0.0, 0.0
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    s = t / ramp
    return (s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2 / ramp, 60 * s * (1 - s) * (1 - 2 * s) / ramp**2)


def motion_from_case(case: Case) -> Motion:
    m = case.motion
    if isinstance(m, HarmonicMotion):
        dof = DOFS.index(m.dof)
        amp = math.radians(m.amplitude) if dof in ROTATIONS else m.amplitude
        return Motion(harmonic=(dof, amp, m.period, m.ramp))
    if isinstance(m, FileMotion):
        t, q = read_motion_file(Path(m.path), case=case, declared=m.scale)
        t = t - m.time_offset
        if t[0] > 1e-12 or t[-1] < case.time.t_end:
            raise MotionError(
                f"motion.path: the history covers t = {t[0]:.6g} .. {t[-1]:.6g} s after time_offset, "
                f"the run needs 0 .. {case.time.t_end:.6g} s (simulated scale)"
            )
        return _spline_motion(case, t, q)
    if isinstance(m, SeaStateMotion):
        t, q = seastate_history(m, case.time.t_end)
        return _spline_motion(case, t - m.time_offset, q)
    return Motion()


def seastate_history(m: SeaStateMotion, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """The synthesized record: time [s], DOFs [m, rad]; it must cover time_offset + t_end."""
    if m.time_offset + t_end > m.record:
        raise MotionError(f"motion.record: the record ({m.record:g} s) is shorter than time_offset + t_end "
                          f"({m.time_offset + t_end:g} s)")
    raos = {dof: (r.gain, r.period, r.damping, r.phase) for dof, r in m.rao.items()}
    table = Path(m.rao_table) if m.rao_table else None
    try:
        t, _, q = synthesize(m.hs, m.tz, m.heading, m.seed, m.record, m.sample_dt, raos, table)
    except ValueError as err:  # the RAO table's, naming motion.rao_table
        raise MotionError(str(err)) from None
    q = q * amplification(m)
    q[:, 3:] = np.radians(q[:, 3:])
    return t, q


def amplification(m: SeaStateMotion) -> np.ndarray:
    return np.array([m.amplify.get(dof, 1.0) for dof in DOFS])


def _spline_motion(case: Case, t: np.ndarray, q: np.ndarray) -> Motion:
    if case.dims == 2:
        q = q.copy()
        q[:, [0, 4, 5]] = 0.0  # a (y, z) section moves in sway, heave and roll only
    return Motion(spline=CubicSpline(t, q, axis=0), t_max=float(t[-1]))


def _read_csv_header(path: Path) -> dict:
    meta = {}
    for line in read_text(path, "motion.path", MotionError).splitlines():
        if not line.startswith("#"):
            break
        if "=" in line:
            k, v = line[1:].split("=", 1)
            meta[k.strip().lower()] = v.strip().lower()
    return meta


def read_motion_file(path: Path, *, case: Case, declared: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV or HDF5 motion history, checked, converted to the simulated scale.

    Returns time [s] (n,) and DOFs (n, 6) with translations [m] and angles [rad].
    """
    if not path.exists():
        raise MotionError(f"motion.path: no such file {path}")
    if path.suffix.lower() in (".h5", ".hdf5"):
        meta, cols = _read_h5(path)
    else:
        meta, cols = _read_csv(path)
    missing = [c for c in ("t",) + DOFS if c not in cols]
    if missing:
        raise MotionError(f"motion.path: {path.name} lacks the column(s) {', '.join(missing)}")
    t = np.asarray(cols["t"], dtype=np.float64)
    q = np.stack([np.asarray(cols[c], dtype=np.float64) for c in DOFS], axis=1)
    if len(t) < 4:
        raise MotionError(f"motion.path: {path.name} needs at least 4 samples, has {len(t)}")
    bad = ~np.isfinite(np.column_stack([t, q]))
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise MotionError(f"motion.path: {path.name} has a non-finite value in data row {row + 1}")
    if np.any(np.diff(t) <= 0):
        row = int(np.argmax(np.diff(t) <= 0))
        raise MotionError(f"motion.path: time is not strictly increasing at data row {row + 2} of {path.name}")
    if declared and meta.get("scale") and declared != meta["scale"]:
        raise MotionError(f"motion.scale: the case says {declared!r}, {path.name} declares scale = {meta['scale']}")
    scale = declared or meta.get("scale")
    lam_case = case.output.report_scale
    if "lambda" in meta:
        lam_file = float(meta["lambda"])
        if abs(lam_file - lam_case) > 1e-9 * lam_case:
            raise MotionError(
                f"motion.path: {path.name} declares lambda = {lam_file:g}, the case has output.report_scale = {lam_case:g}"
            )
    if scale not in (None, "model", "ship"):
        raise MotionError(f"motion.path: scale must be model or ship, {path.name} says {scale!r}")
    if scale == "ship" and lam_case > 1.0:
        fr = Froude(lam_case)
        t = t / fr.time
        q[:, :3] /= fr.length
    q[:, 3:] = np.radians(q[:, 3:])
    return t, q


def _read_csv(path: Path) -> tuple[dict, dict]:
    meta = _read_csv_header(path)
    lines = [ln for ln in read_text(path, "motion.path", MotionError).splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise MotionError(f"motion.path: {path.name} has no header line")
    header = [h.strip().lower() for h in lines[0].split(",")]
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        parts = ln.split(",")
        if len(parts) != len(header):
            raise MotionError(f"motion.path: line {n} of {path.name} has {len(parts)} fields, the header {len(header)}")
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            raise MotionError(f"motion.path: line {n} of {path.name} is not numeric") from None
    data = np.array(rows, dtype=np.float64).reshape(-1, len(header))
    return meta, {h: data[:, k] for k, h in enumerate(header)}


def _read_h5(path: Path) -> tuple[dict, dict]:
    try:
        with h5py.File(path, "r") as f:
            meta = {k.lower(): (v.decode() if isinstance(v, bytes) else str(v)).lower() for k, v in f.attrs.items()}
            cols = {k.lower(): f[k][()] for k in f.keys()}
    except OSError as err:
        raise MotionError(f"motion.path: {path.name} is not a readable HDF5 file ({err})") from None
    return meta, cols


def rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) [angles in rad]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def frame_kinematics(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, g: float, pivot) -> np.ndarray:
    """The ``physics.FRAME_LAYOUT`` array: gravity, pivot acceleration, omega, domega (tank axes), pivot."""
    phi, th, psi = q[3], q[4], q[5]
    dphi, dth, dpsi = dq[3], dq[4], dq[5]
    ddphi, ddth, ddpsi = ddq[3], ddq[4], ddq[5]
    R = rotation(phi, th, psi)
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    omega = np.array([dphi - dpsi * st, dth * cf + dpsi * ct * sf, -dth * sf + dpsi * ct * cf])
    domega = np.array([
        ddphi - ddpsi * st - dpsi * dth * ct,
        ddth * cf - dth * dphi * sf + ddpsi * ct * sf - dpsi * dth * st * sf + dpsi * dphi * ct * cf,
        -ddth * sf - dth * dphi * cf + ddpsi * ct * cf - dpsi * dth * st * cf - dpsi * dphi * ct * sf,
    ])
    frame = np.empty(15)
    frame[0:3] = R.T @ np.array([0.0, 0.0, -g])
    frame[3:6] = R.T @ ddq[:3]
    frame[6:9] = omega
    frame[9:12] = domega
    frame[12:15] = pivot
    return frame
