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
    mixer's one remaining direction. If no yaw torque makes that feasible, the thrusts are split into the
    mean ``T / 4`` and the torque differentials ``D_rp`` and ``D_y`` (each sums to zero): the yaw part is
    scaled by the largest ``s in [0, 1]`` for which some mean fits every motor's range, roll/pitch by the
    largest feasible ``k`` if they alone do not fit, and the mean is moved into the feasible range (both
    searches bisect a concave feasibility margin).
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
    # 2) infeasible: keep the attitude torques, give up yaw and then altitude
    drp = np.empty(4)
    dy = np.empty(4)
    for i in range(4):
        drp[i] = Minv[i, 1] * mx + Minv[i, 2] * my
        dy[i] = Minv[i, 3] * mz
    k, s = 1.0, 1.0
    if _margin(drp, dy, 1.0, 1.0, lo, hi) < 0.0:
        if _margin(drp, dy, 1.0, 0.0, lo, hi) < 0.0:
            s = 0.0
            a, b = 0.0, 1.0
            for _ in range(30):
                mid = 0.5 * (a + b)
                if _margin(drp, dy, mid, 0.0, lo, hi) >= 0.0:
                    a = mid
                else:
                    b = mid
            k = a
        else:
            a, b = 0.0, 1.0
            for _ in range(30):
                mid = 0.5 * (a + b)
                if _margin(drp, dy, 1.0, mid, lo, hi) >= 0.0:
                    a = mid
                else:
                    b = mid
            s = a
    m_lo, m_hi = -1e300, 1e300
    for i in range(4):
        out[i] = k * drp[i] + s * dy[i]
        m_lo = max(m_lo, lo[i] - out[i])
        m_hi = min(m_hi, hi[i] - out[i])
    mean = min(max(thrust * 0.25, m_lo), max(m_lo, m_hi))
    for i in range(4):
        out[i] = min(max(mean + out[i], lo[i]), hi[i])
    return SAT_ALL


@nb.njit(cache=True)
def _margin(drp, dy, k, s, lo, hi):
    """Width of the range of means that keeps every motor in its limits (negative: infeasible)."""
    m_lo, m_hi = -1e300, 1e300
    for i in range(4):
        d = k * drp[i] + s * dy[i]
        m_lo = max(m_lo, lo[i] - d)
        m_hi = min(m_hi, hi[i] - d)
    return m_hi - m_lo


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
