"""Wall models: the wall-plane reconstruction of the normal velocity and the wall pressure."""

import numpy as np
import pytest

from solver.names import WALL_MODELS
from solver.physics import wall_normal_velocity, wall_pressure

N = (0.0, 0.0, 1.0)  # a floor: inward normal +z


def _grad(duz_dz=0.0, dux_dx=0.0):
    g = np.zeros((1, 9))
    g[0, 0] = dux_dx
    g[0, 8] = duz_dz
    return g


@pytest.mark.parametrize("wall", sorted(WALL_MODELS))
def test_uniform_approach_keeps_its_whole_jump(wall):
    """Water arriving uniformly (no gradient) meets the wall with its own normal velocity:
    the acoustic impedance rho c0 u (water hammer) is kept by every wall model."""
    assert wall_normal_velocity(WALL_MODELS[wall], -0.7, 0.01, _grad(), 0, *N) == -0.7


def test_muscl_wall_sees_no_jump_in_a_field_that_vanishes_at_the_wall():
    """u_z = a z (zero on the plane z = 0) at s = 0.01 m: reconstructed to 0 at the plane,
    where the first-order wall keeps u_z(s) and damps the flow with rho c0 u_z."""
    a, s = -3.0, 0.01
    assert wall_normal_velocity(WALL_MODELS["riemann-muscl"], a * s, s, _grad(duz_dz=a), 0, *N) == pytest.approx(0.0)
    assert wall_normal_velocity(WALL_MODELS["riemann-first-order"], a * s, s, _grad(duz_dz=a), 0, *N) == a * s


@pytest.mark.parametrize("un,dn", [(-0.1, -50.0), (-0.1, 5.0), (0.2, 100.0), (0.2, -1.0)])
def test_muscl_wall_value_lies_between_zero_and_the_particle_value(un, dn):
    """minmod: the reconstruction never reverses the jump (that would pull water into the wall)."""
    uw = wall_normal_velocity(WALL_MODELS["riemann-muscl"], un, 0.01, _grad(duz_dz=dn), 0, *N)
    assert min(0.0, un) <= uw <= max(0.0, un)


def test_wall_pressure_is_linear_along_the_wall_and_hydrostatic_across():
    """Along the wall the particle's gradient carries the dynamic pressure; across it the
    free-slip condition dp/dn = rho f.n replaces whatever the one-sided gradient says."""
    rho, g = 1000.0, -9.81
    gradp = np.array([[0.0, 250.0, 7.0e4]])  # along-wall 250 Pa/m; a wrong normal gradient
    d = (0.0, 0.02, -0.015)  # to a boundary particle below and along the floor
    p = wall_pressure(1000.0, rho, gradp, 0, 0.0, 0.0, g, *((0.0,) + N[1:]), *d)
    assert p == pytest.approx(1000.0 + 0.5 * (250.0 * 0.02 + rho * g * -0.015))


def _floor_push(wall: str, un: float, c0: float = 20.0) -> float:
    """Wall-normal acceleration of one particle dr/2 above a floor of boundary particles,
    approaching it at speed ``un`` with zero pressure (no gravity): the impedance part alone."""
    from solver.kernels import kernel_norm
    from solver.physics import Params, wall_forces

    dr, hdr = 0.01, 1.5
    h = hdr * dr
    ys = np.arange(-8, 9) * dr
    wpos = np.array([[0.0, y, -(k + 0.5) * dr] for k in range(4) for y in ys])
    nw = len(wpos)
    wnrm = np.tile([0.0, 0.0, 1.0], (nw, 1))
    prm = Params(dims=2, kernel=0, riemann=0, limiter=0, wall=WALL_MODELS[wall], h=h, alpha=kernel_norm(0, 2, h),
                 c0=c0, rho0=1000.0, mu=0.0, smag=0.0, kvisc=8.0)
    pos = np.array([[0.0, 0.0, 0.5 * dr]])
    vel = np.array([[0.0, 0.0, -un]])
    dudt, dvdt = np.zeros((1, 3)), np.zeros(1)
    wall_forces(pos, vel, np.full(1, dr * dr), np.full(1, 1000.0), np.zeros(1), np.zeros((1, 3)), np.zeros((1, 9)),
                wpos, wnrm, np.zeros(nw), np.full(nw, dr * dr), np.array([0, nw]), np.array([nw]), np.arange(nw), prm, np.zeros(15),
                dudt, dvdt)
    return float(dudt[0, 2])


def test_lowdiss_wall_keeps_the_water_hammer_and_spares_slow_motion():
    """``riemann-lowdiss``: an impact at c0/2 meets the first-order wall's impedance (within
    10 %); a wave's wall-normal motion next to a wall, 1e-4 c0 (the 2D standing wave's at
    H/dr 20), meets less than 1 % of it."""
    for un, lo, hi in ((10.0, 0.9, 1.0 + 1e-12), (0.002, 0.0, 0.01)):
        fo, ld = _floor_push("riemann-first-order", un), _floor_push("riemann-lowdiss", un)
        assert fo > 0.0
        assert lo <= ld / fo <= hi, (un, ld / fo)


@pytest.mark.parametrize("wall", sorted(WALL_MODELS))
def test_wall_pair_is_the_acoustic_solver_between_mirrored_states(wall):
    """``wall_pair`` writes the acoustic solver with both sides at the midpoint pressure out (so
    that its vectorized loop compiles the same afresh and from numba's cache): P_E and U_E equal
    ``riemann`` between (pm, u_L, rho_i) and (pm, u_R, rho_i), the low-dissipation wall's
    impedance part scaled, P_E clipped at zero, at random approaching and receding states."""
    from solver.kernels import kernel_norm
    from solver.physics import WALL_LOWDISS_K, Params, wall_pair
    from solver.riemann import riemann

    rng = np.random.default_rng(7)
    code, dr, c0 = WALL_MODELS[wall], 0.01, 20.0
    h = 1.5 * dr
    prm = Params(dims=3, kernel=0, riemann=0, limiter=0, wall=code, h=h, alpha=kernel_norm(0, 3, h), c0=c0,
                 rho0=1000.0, mu=0.0, smag=0.0, kvisc=10.0)
    wpos, wnrm, woff, wvol = np.array([[0.0, 0.0, -0.5 * dr]]), np.array([[0.0, 0.0, 1.0]]), np.zeros(1), np.full(1, dr**3)
    checked = 0
    for _ in range(200):
        pos = np.array([[rng.uniform(-dr, dr), rng.uniform(-dr, dr), rng.uniform(0.2, 1.2) * dr]])
        vel = rng.normal(0.0, 2.0, (1, 3))
        rho, p = np.array([rng.uniform(990.0, 1010.0)]), np.array([rng.uniform(-200.0, 5000.0)])
        gradp, gradu = rng.normal(0.0, 1e4, (1, 3)), rng.normal(0.0, 50.0, (1, 9))
        f = (0.0, 0.0, -9.81)
        inside, pe, ue, ul, un, uw, ex, ey, ez, gw = wall_pair(code, 0, pos, vel, rho, p, gradp, gradu, wpos, wnrm, woff,
                                                               wvol, prm, 1.0 / h, 1.0 / c0, *f, 4 * h * h, 0, 0)
        if inside == 0.0:
            assert gw == 0.0
            continue
        d = wpos[0] - pos[0]
        if code == WALL_MODELS["riemann-muscl"]:
            pm = wall_pressure(p[0], rho[0], gradp, 0, *f, *wnrm[0], *d)
        else:
            pm = p[0] + 0.5 * rho[0] * float(np.dot(f, d))
        ur = ul - 2.0 * uw * (ez * wnrm[0, 2])
        want_pe, want_ue = riemann(0, pm, ul, rho[0], pm, ur, rho[0], c0)
        if code == WALL_MODELS["riemann-lowdiss"]:
            want_pe = pm + (want_pe - pm) * min(WALL_LOWDISS_K * max(ul - ur, 0.0), c0) / c0
        assert pe == pytest.approx(max(want_pe, 0.0), rel=1e-12, abs=1e-9)
        assert ue == pytest.approx(want_ue, rel=1e-12, abs=1e-12)
        checked += 1
    assert checked > 100
