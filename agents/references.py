"""Formation-slot references from the leader's (possibly stale) message.

A follower that holds offsets ``(f*, l*)`` in the leader frame with control-point offset ``d``
(Eq. 19) has its centre at ``p_L + (f* - d) e_L + l* n_L`` when it faces the leader's heading, with
``e_L = (cos psi_L, sin psi_L)`` and ``n_L = (sin psi_L, -cos psi_L)`` (the leader's left in the z-down
frame). The message is extrapolated by its age with the leader's unicycle model (Eq. 18).

A point at ``(f, l)`` in the leader's frame moves rigidly with the leader (:func:`offset_point_one`): with
``r = f e_L + l n_L``, ``de_L/dt = w e_perp`` and ``dn_L/dt = w e_L`` (``e_perp = (-sin, cos)``, ``w`` the turn rate)
its velocity is ``v_L + w (f e_perp + l e_L)`` and its acceleration ``V w e_perp - w^2 r`` (the leader's own
centripetal acceleration and the offset's; the speed and the turn rate are taken constant: the scripted
leader's are piecewise constant).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def extrapolate_one(x, y, psi, v, w, age):
    """The leader's ``(x, y, psi)`` now from a message ``age`` [s] old: exact unicycle motion (Eq. 18) over the
    age, with the speed ``v`` and turn rate ``w`` held."""
    if abs(w * age) < 1e-9:
        return x + v * age * math.cos(psi), y + v * age * math.sin(psi), psi + w * age
    return (
        x + v / w * (math.sin(psi + w * age) - math.sin(psi)),
        y - v / w * (math.cos(psi + w * age) - math.cos(psi)),
        psi + w * age,
    )


@nb.njit(cache=True)
def offset_point_one(x, y, psi, v, w, f, l):
    """Position, velocity and acceleration ``(px, py, vx, vy, ax, ay)`` of the point at ``(f, l)`` (forward,
    left) [m] in the frame of a leader at ``(x, y, psi)`` driving at speed ``v`` [m/s] and turn rate ``w``
    [rad/s] (see the module docstring)."""
    c, s = math.cos(psi), math.sin(psi)
    rx, ry = f * c + l * s, f * s - l * c
    return (
        x + rx,
        y + ry,
        v * c - w * ry,
        v * s + w * rx,
        -v * w * s - w * w * rx,
        v * w * c - w * w * ry,
    )


@nb.njit(cache=True)
def _slot_reference_rows(msg, offsets, d, pos, vel, yaw, rate):
    for j in range(msg.shape[0]):
        m, o = msg[j], offsets[j]
        x, y, psi = extrapolate_one(m[0], m[1], m[6], m[7], m[8], m[9])
        px, py, vx, vy, _, _ = offset_point_one(x, y, psi, m[7], m[8], o[0] - d, o[1])
        pos[j, 0], pos[j, 1], pos[j, 2] = px, py, m[2]
        vel[j, 0], vel[j, 1], vel[j, 2] = vx, vy, 0.0
        yaw[j], rate[j] = psi, m[8]


def slot_reference(msg, offsets, d: float):
    """Position, velocity, yaw and yaw-rate references of each follower's formation slot.

    Args:
        msg: (..., N, 10) last received leader messages.
        offsets: (N, 2) desired ``(f*, l*)`` [m].
        d: control-point offset of Eq. 19 [m].
    Returns:
        ``pos (..., N, 3)``, ``vel (..., N, 3)`` [m/s], ``yaw (..., N)`` [rad], ``yaw_rate (..., N)`` [rad/s].
    """
    msg = np.asarray(msg, dtype=float)
    lead = msg.shape[:-1]
    flat = np.ascontiguousarray(msg.reshape(-1, 10))
    offsets = np.ascontiguousarray(np.broadcast_to(np.asarray(offsets, dtype=float), (*lead, 2)).reshape(-1, 2))
    k = flat.shape[0]
    pos, vel, yaw, rate = np.empty((k, 3)), np.empty((k, 3)), np.empty(k), np.empty(k)
    _slot_reference_rows(flat, offsets, float(d), pos, vel, yaw, rate)
    return pos.reshape(*lead, 3), vel.reshape(*lead, 3), yaw.reshape(lead), rate.reshape(lead)
