"""Classical 4th-order Runge-Kutta (sec. 4.4) as fused, allocation-free array updates."""

from numba import njit, prange

#: stage nodes c_s (for the next stage) and weights b_s of RK4
RK4_NEXT = (0.5, 0.5, 1.0, 0.0)
RK4_WEIGHTS = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


@njit(cache=True, parallel=True)
def rk_stage(pos0, vel0, vol0, pos_s, vel_s, vol_s, dudt, dvdt, acc_pos, acc_vel, acc_vol, b, c, dt):
    """acc += b dt k_s, then Y_s <- Y_0 + c dt k_s, where k_s = (vel_s, dudt, dvdt)."""
    for i in prange(pos0.shape[0]):
        for a in range(3):
            v = vel_s[i, a]
            acc_pos[i, a] += b * dt * v
            acc_vel[i, a] += b * dt * dudt[i, a]
            pos_s[i, a] = pos0[i, a] + c * dt * v
            vel_s[i, a] = vel0[i, a] + c * dt * dudt[i, a]
        acc_vol[i] += b * dt * dvdt[i]
        vol_s[i] = vol0[i] + c * dt * dvdt[i]
