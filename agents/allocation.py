"""Shared pieces of the quadrotor cascades: acceleration -> thrust and tilt, wrench -> motor thrusts.

Frames as the paper (z down, body x forward / y right / z down). All functions are batched over any
leading shape.
"""

from __future__ import annotations

import numpy as np

from swarm_env.params import QuadParams


def tilt_thrust_from_acceleration(acc, yaw, params: QuadParams, max_tilt: float):
    """Collective thrust [N] and roll/pitch references [rad] that produce a ground-frame acceleration.

    Thrust acts along ``-z_b``: ``m a = m g e3 - T R e3``; for a yaw ``psi`` the small-angle inverse is
    ``theta* = -a_fwd / (g - a_z)``, ``phi* = a_right / (g - a_z)`` (pitching nose-down accelerates
    forward, rolling right accelerates right), the references are limited to ``max_tilt`` and
    ``T = m (g - a_z) / (cos phi* cos theta*)``.

    Args:
        acc: (..., 3) desired ground-frame acceleration [m/s^2].
        yaw: (...) current yaw [rad].
    Returns:
        ``(thrust, phi_ref, theta_ref)`` arrays of shape (...).
    """
    g, m = params.gravity, params.mass
    c, s = np.cos(yaw), np.sin(yaw)
    a_fwd = c * acc[..., 0] + s * acc[..., 1]
    a_right = -s * acc[..., 0] + c * acc[..., 1]
    lift = np.maximum(g - acc[..., 2], 0.2 * g)  # never ask for less than 20 % of hover lift
    theta = np.clip(np.arctan2(-a_fwd, lift), -max_tilt, max_tilt)
    phi = np.clip(np.arctan2(a_right * np.cos(theta), lift), -max_tilt, max_tilt)
    thrust = m * lift / (np.cos(phi) * np.cos(theta))
    return thrust, phi, theta


def allocate(thrust, torques, params: QuadParams):
    """Motor thrust commands (..., 4) [N] for a collective thrust (...) and body torques (..., 3).

    Inverse mixer with a saturation policy that keeps attitude authority: the commands are split into
    the mean ``T / 4`` and the torque-producing differential ``D``. If ``D`` spans more than ``F_max``
    the yaw torque is dropped first; then ``D`` is scaled by ``k = min(1, F_max / span(D))`` and the mean
    is moved into ``[-k min(D), F_max - k max(D)]`` (attitude before altitude before yaw).
    """
    Minv = params.mixer_inverse()
    fmax = params.max_thrust
    thrust = np.asarray(thrust, dtype=float)
    torques = np.asarray(torques, dtype=float)
    zero = np.zeros_like(thrust)[..., None]
    D = np.concatenate([zero, torques], axis=-1) @ Minv.T
    span = D.max(-1) - D.min(-1)
    no_yaw = np.concatenate([zero, torques[..., :2], zero], axis=-1) @ Minv.T
    D = np.where((span > fmax)[..., None], no_yaw, D)
    dmin, dmax = D.min(-1), D.max(-1)
    k = np.minimum(1.0, fmax / np.maximum(dmax - dmin, 1e-12))
    mean = np.clip(thrust / 4.0, -k * dmin, fmax - k * dmax)
    return np.clip(mean[..., None] + k[..., None] * D, 0.0, fmax)
