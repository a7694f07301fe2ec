"""Formation-slot references from the leader's (possibly stale) message.

A follower that holds offsets ``(f*, l*)`` in the leader frame with control-point offset ``d``
(Eq. 19) has its centre at ``p_L + (f* - d) e_L + l* n_L`` when it faces the leader's heading, with
``e_L = (cos psi_L, sin psi_L)`` and ``n_L = (sin psi_L, -cos psi_L)`` (the leader's left in the z-down
frame). The message is extrapolated by its age with the leader's unicycle model (Eq. 18).
"""

from __future__ import annotations

import numpy as np


def extrapolate_leader(msg):
    """Leader ``(x, y, z, psi, speed, omega)`` now, from a message (..., 10) (``swarm_env.MESSAGE_NAMES``)."""
    age = msg[..., 9]
    psi0, v, w = msg[..., 6], msg[..., 7], msg[..., 8]
    # exact unicycle motion over the age, assuming the speed and turn rate stayed constant
    small = np.abs(w * age) < 1e-9
    w_safe = np.where(small, 1.0, w)
    dx = np.where(small, v * age * np.cos(psi0), v / w_safe * (np.sin(psi0 + w * age) - np.sin(psi0)))
    dy = np.where(small, v * age * np.sin(psi0), -v / w_safe * (np.cos(psi0 + w * age) - np.cos(psi0)))
    return msg[..., 0] + dx, msg[..., 1] + dy, msg[..., 2], psi0 + w * age, v, w


def slot_reference(msg, offsets, d: float):
    """Position, velocity, yaw and yaw-rate references of each follower's formation slot.

    Args:
        msg: (..., N, 10) last received leader messages.
        offsets: (N, 2) desired ``(f*, l*)`` [m].
        d: control-point offset of Eq. 19 [m].
    Returns:
        ``pos (..., N, 3)``, ``vel (..., N, 3)`` [m/s], ``yaw (..., N)`` [rad], ``yaw_rate (..., N)`` [rad/s].
    """
    x, y, z, psi, v, w = extrapolate_leader(msg)
    c, s = np.cos(psi), np.sin(psi)
    fwd = offsets[:, 0] - d
    lat = offsets[:, 1]
    rx = fwd * c + lat * s
    ry = fwd * s - lat * c
    pos = np.stack([x + rx, y + ry, z], axis=-1)
    # slot velocity: leader velocity plus the rotation of the offset, d/dt r = w (-r_y, r_x)
    vel = np.stack([v * c - w * ry, v * s + w * rx, np.zeros_like(x)], axis=-1)
    return pos, vel, psi, w
