"""Tank-frame kinematics and motion input."""

import math

import numpy as np
import pytest

from solver.case import build_case
from solver.motion import MotionError, Motion, frame_kinematics, motion_from_case, rotation
from solver.physics import frame_force


def world_point(q, pivot, r):
    R = rotation(q[3], q[4], q[5])
    return q[:3] + R @ (r - pivot)


def test_fictitious_forces_match_world_acceleration():
    """A point fixed in the tank frame: f(r, u=0) = R^T (g_world - d2X/dt2) to 1e-6 relative.

    The world acceleration is a centred second difference of the world position; the
    motion is a smooth 6-DOF history, so this checks rotation order, omega and domega.
    """
    g = 9.81
    pivot = np.array([0.3, 0.2, 0.1])
    r = np.array([1.1, -0.4, 0.7])

    def q_of(t):
        return np.array([0.1 * math.sin(1.3 * t), 0.2 * math.sin(0.7 * t + 1), 0.15 * math.cos(0.9 * t),
                         0.2 * math.sin(1.1 * t), 0.1 * math.cos(0.8 * t), 0.3 * math.sin(0.6 * t + 0.5)])

    t, eps = 0.77, 1e-4
    x = [world_point(q_of(t + k * eps), pivot, r) for k in (-1, 0, 1)]
    acc = (x[2] - 2 * x[1] + x[0]) / eps**2
    dq = (q_of(t + eps) - q_of(t - eps)) / (2 * eps)
    ddq = (q_of(t + eps) - 2 * q_of(t) + q_of(t - eps)) / eps**2
    frame = frame_kinematics(q_of(t), dq, ddq, g, pivot)
    R = rotation(*q_of(t)[3:])
    expected = R.T @ (np.array([0, 0, -g]) - acc)
    got = np.array(frame_force(frame, *r, 0.0, 0.0, 0.0, True))
    assert np.allclose(got, expected, rtol=1e-5, atol=1e-5 * g)


def test_coriolis_term():
    frame = frame_kinematics(np.zeros(6), np.array([0, 0, 0, 0, 0, 0.5]), np.zeros(6), 0.0, np.zeros(3))
    f = frame_force(frame, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, True)
    assert np.allclose(f, [0.0, -1.0, 0.0])  # -2 omega x u with omega = 0.5 z, u = x


def test_harmonic_ramp_is_c2():
    m = Motion(harmonic=(1, 0.05, 1.0, 0.5))
    for t in (0.0, 0.5):
        a = m(t - 1e-7)[2][1]
        b = m(t + 1e-7)[2][1]
        assert abs(a - b) < 1e-4


def csv_case(tmp_path, rows, header="t,surge,sway,heave,roll,pitch,yaw", comments="", **motion):
    (tmp_path / "m.csv").write_text(comments + header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return build_case({"dims": 2, "tank": {"breadth": 1.0, "height": 0.6}, "water": {"H": 0.3},
                       "resolution": {"H_over_dr": 10}, "time": {"t_end": 1.0},
                       "output": {"report_scale": motion.pop("lam", 1.0)},
                       "motion": {"kind": "file", "path": str(tmp_path / "m.csv"), **motion}})


def test_file_motion_is_interpolated_smoothly(tmp_path):
    ts = np.linspace(0, 2, 41)
    rows = [[t, 0, 0.02 * math.sin(2 * t), 0, 3 * math.sin(t), 0, 0] for t in ts]
    m = motion_from_case(csv_case(tmp_path, rows))
    q, dq, ddq = m(0.5)
    assert q[1] == pytest.approx(0.02 * math.sin(1.0), abs=1e-6)
    assert q[3] == pytest.approx(math.radians(3 * math.sin(0.5)), abs=1e-6)
    assert ddq[1] == pytest.approx(-0.08 * math.sin(1.0), rel=2e-2)


def test_ship_scale_file_is_froude_scaled(tmp_path):
    lam = 50.0
    ts = np.linspace(0, 20, 201)  # ship-scale seconds
    rows = [[t, 0, 1.0 * math.sin(0.5 * t), 0, 2.0, 0, 0] for t in ts]
    m = motion_from_case(csv_case(tmp_path, rows, comments="# scale = ship\n# lambda = 50\n", lam=lam))
    t_model = 1.0
    q = m(t_model)[0]
    assert q[1] == pytest.approx(math.sin(0.5 * t_model * math.sqrt(lam)) / lam, abs=1e-5)
    assert q[3] == pytest.approx(math.radians(2.0))


def test_declared_lambda_contradicting_the_case(tmp_path):
    rows = [[t, 0, 0, 0, 0, 0, 0] for t in range(20)]
    with pytest.raises(MotionError, match="declares lambda = 40, the case has output.report_scale = 50"):
        motion_from_case(csv_case(tmp_path, rows, comments="# scale = ship\n# lambda = 40\n", lam=50.0))


def test_history_too_short(tmp_path):
    rows = [[t * 0.1, 0, 0, 0, 0, 0, 0] for t in range(5)]
    with pytest.raises(MotionError, match="the run needs 0 .. 1 s"):
        motion_from_case(csv_case(tmp_path, rows))


def test_hdf5_motion_file(tmp_path):
    import h5py

    ts = np.linspace(0, 2, 81)
    path = tmp_path / "m.h5"
    with h5py.File(path, "w") as f:
        f["t"] = ts
        for name in ("surge", "heave", "roll", "pitch", "yaw"):
            f[name] = np.zeros_like(ts)
        f["sway"] = 0.01 * np.sin(3 * ts)
        f.attrs["scale"] = "model"
    case = build_case({"dims": 2, "tank": {"breadth": 1.0, "height": 0.6}, "water": {"H": 0.3},
                       "resolution": {"H_over_dr": 10}, "time": {"t_end": 1.0},
                       "motion": {"kind": "file", "path": str(path)}})
    q = motion_from_case(case)(0.7)[0]
    assert q[1] == pytest.approx(0.01 * math.sin(2.1), abs=1e-6)
    with h5py.File(path, "a") as f:
        del f["yaw"]
    with pytest.raises(MotionError, match="lacks the column"):
        motion_from_case(case)


def test_declared_scale_contradicting_the_case(tmp_path):
    rows = [[t, 0, 0, 0, 0, 0, 0] for t in range(20)]
    with pytest.raises(MotionError, match="the case says 'model', m.csv declares scale = ship"):
        motion_from_case(csv_case(tmp_path, rows, comments="# scale = ship\n", scale="model"))
