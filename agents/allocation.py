"""Shared pieces of the quadrotor cascades: acceleration -> thrust and tilt, wrench -> motor thrusts.

Frames as the paper (z down, body x forward / y right / z down). The per-vehicle functions are numba
kernels (the policies call them in their batched loops); the array functions wrap them for any leading
shape.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from swarm_env.params import QuadParams


@nb.njit(cache=True)
def tilt_thrust_one(ax, ay, az, yaw, m, g, max_tilt):
    """Collective thrust [N] and ``(phi_ref, theta_ref)`` [rad] producing the ground acceleration ``(ax, ay, az)``.

    Thrust acts along ``-z_b``: ``m a = m g e3 - T R e3``. For a yaw ``psi`` (``a_fwd``, ``a_right`` the
    acceleration along and to the right of the heading): ``theta* = atan2(-a_fwd, g - a_z)`` (nose-down
    accelerates forward), ``phi* = atan2(a_right cos(theta*), g - a_z)``, limited to ``max_tilt``, and
    ``T = m (g - a_z) / (cos phi* cos theta*)``. The lift is kept above 20 % of hover.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    a_fwd = c * ax + s * ay
    a_right = -s * ax + c * ay
    lift = max(g - az, 0.2 * g)
    theta = min(max(math.atan2(-a_fwd, lift), -max_tilt), max_tilt)
    phi = min(max(math.atan2(a_right * math.cos(theta), lift), -max_tilt), max_tilt)
    thrust = m * lift / (math.cos(phi) * math.cos(theta))
    return thrust, phi, theta


SAT_NONE, SAT_YAW, SAT_ALL = 0, 1, 2
"""Saturation codes of :func:`allocate_one` (the integral SMC stops integrating the limited channels)."""


@nb.njit(cache=True)
def allocate_one(thrust, mx, my, mz, Minv, lo, hi, out):
    """Produced motor thrusts ``out`` (4,) [N] for a collective thrust and body torques within per-motor
    limits ``lo <= out <= hi`` (``[0, F_max]`` for a healthy motor, ``[b, lambda F_max + b]`` for a faulty
    one). Returns :data:`SAT_NONE`, :data:`SAT_YAW` (the yaw torque was limited) or :data:`SAT_ALL` (the
    thrust or the roll/pitch torques were limited too).

    Priorities: attitude (roll, pitch), then altitude (collective thrust), then yaw. First the thrust and
    roll/pitch torques are met exactly and the yaw torque is the value closest to the request along the
    mixer's one remaining direction. If no yaw torque makes that feasible, yaw is given up (left free: a motor
    pinned at its fault, or a weak one, then sets it), roll/pitch are scaled by the largest feasible ``k`` if they
    do not fit even so (a bisection on a concave margin), and the collective thrust is the nearest to the request
    that remains.
    """
    # 1) collective thrust and roll/pitch torques exactly, the yaw torque as close as the limits allow:
    #    F(t) = Minv [T, Mx, My, 0] + Minv[:, 3] t, one free direction t (the yaw torque)
    t_lo, t_hi = -1e300, 1e300
    for i in range(4):
        f0 = Minv[i, 0] * thrust + Minv[i, 1] * mx + Minv[i, 2] * my
        y = Minv[i, 3]
        a, b = (lo[i] - f0) / y, (hi[i] - f0) / y
        t_lo = max(t_lo, min(a, b))
        t_hi = min(t_hi, max(a, b))
    if t_lo <= t_hi:
        t = min(max(mz, t_lo), t_hi)
        for i in range(4):
            f = Minv[i, 0] * thrust + Minv[i, 1] * mx + Minv[i, 2] * my + Minv[i, 3] * t
            out[i] = min(max(f, lo[i]), hi[i])
        return SAT_YAW if t != mz else SAT_NONE
    # 2) infeasible: keep the attitude torques, give up yaw (free, not zero: a motor pinned at its fault, or a weak
    #    one, leaves yaw to whatever keeps the others in range) and then altitude. With F_i = m + k D_rp,i + y_i t
    #    (mean m, yaw parameter t, y_i = +-c the mixer's yaw column), u = m + c t is shared by the motors with
    #    y_i > 0 and w = m - c t by the others: each group's limits give an interval, the roll/pitch scale k is the
    #    largest for which both are non-empty, m is the closest to T/4 of the reachable (u + w)/2, and t the closest
    #    to the request that m leaves.
    drp = np.empty(4)
    for i in range(4):
        drp[i] = Minv[i, 1] * mx + Minv[i, 2] * my
    k = 1.0
    if _margin(drp, Minv, 1.0, lo, hi) < 0.0:
        a, b = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (a + b)
            if _margin(drp, Minv, mid, lo, hi) >= 0.0:
                a = mid
            else:
                b = mid
        k = a
    u_lo, u_hi, w_lo, w_hi = _groups(drp, Minv, k, lo, hi)
    u_hi, w_hi = max(u_hi, u_lo), max(w_hi, w_lo)  # (k = 0 still infeasible: the nearest point)
    m = min(max(thrust * 0.25, 0.5 * (u_lo + w_lo)), 0.5 * (u_hi + w_hi))
    c = abs(Minv[0, 3])
    t_lo = max(u_lo - m, m - w_hi) / c
    t_hi = min(u_hi - m, m - w_lo) / c
    t = min(max(mz, t_lo), max(t_lo, t_hi))
    for i in range(4):
        out[i] = min(max(m + k * drp[i] + Minv[i, 3] * t, lo[i]), hi[i])
    return SAT_ALL


@nb.njit(cache=True)
def _groups(drp, Minv, k, lo, hi):
    """The intervals of ``u = m + c t`` (motors with a positive yaw column) and ``w = m - c t`` (the others) that
    keep every motor in its limits at roll/pitch scale ``k``."""
    u_lo, u_hi, w_lo, w_hi = -1e300, 1e300, -1e300, 1e300
    for i in range(4):
        a, b = lo[i] - k * drp[i], hi[i] - k * drp[i]
        if Minv[i, 3] > 0.0:
            u_lo, u_hi = max(u_lo, a), min(u_hi, b)
        else:
            w_lo, w_hi = max(w_lo, a), min(w_hi, b)
    return u_lo, u_hi, w_lo, w_hi


@nb.njit(cache=True)
def _margin(drp, Minv, k, lo, hi):
    """The narrower of the two group intervals at roll/pitch scale ``k`` (negative: infeasible); concave in k."""
    u_lo, u_hi, w_lo, w_hi = _groups(drp, Minv, k, lo, hi)
    return min(u_hi - u_lo, w_hi - w_lo)


def tilt_thrust_from_acceleration(acc, yaw, params: QuadParams, max_tilt: float):
    """Array form of :func:`tilt_thrust_one`: ``acc`` (..., 3), ``yaw`` (...) -> thrust, phi_ref, theta_ref (...)."""
    acc = np.asarray(acc, dtype=float)
    yaw = np.broadcast_to(np.asarray(yaw, dtype=float), acc.shape[:-1])
    flat_acc, flat_yaw = acc.reshape(-1, 3), yaw.reshape(-1)
    out = np.empty((flat_yaw.size, 3))
    for i in range(flat_yaw.size):
        out[i] = tilt_thrust_one(*flat_acc[i], flat_yaw[i], params.mass, params.gravity, max_tilt)
    out = out.reshape(*acc.shape[:-1], 3)
    return out[..., 0], out[..., 1], out[..., 2]


def allocate(thrust, torques, params: QuadParams, lo=None, hi=None):
    """Array form of :func:`allocate_one`: thrust (...), torques (..., 3) -> produced motor thrusts (..., 4) [N],
    within ``lo``/``hi`` (..., 4) (``[0, F_max]`` by default)."""
    torques = np.asarray(torques, dtype=float)
    thrust = np.broadcast_to(np.asarray(thrust, dtype=float), torques.shape[:-1])
    Minv = params.mixer_inverse()
    t, m = thrust.reshape(-1), torques.reshape(-1, 3)
    lo = np.broadcast_to(0.0 if lo is None else lo, (*torques.shape[:-1], 4)).reshape(-1, 4).astype(float)
    hi = np.broadcast_to(params.max_thrust if hi is None else hi, (*torques.shape[:-1], 4)).reshape(-1, 4)
    hi = hi.astype(float)
    out = np.empty((t.size, 4))
    for i in range(t.size):
        allocate_one(t[i], m[i, 0], m[i, 1], m[i, 2], Minv, lo[i], hi[i], out[i])
    return out.reshape(*torques.shape[:-1], 4)
