"""Observation features for learned policies: the env's observation made continuous and frame-aligned.

The env's observation (``swarm_env.OBS_NAMES``) carries headings as angles in ``[-pi, pi)``. On the paper's
route the leader drives its second leg at a heading of ``pi``, so the measured heading of a follower in
formation flips between ``+pi`` and ``-pi`` from one step to the next (sensor noise of 2 mrad is enough): a
jump of ``2 pi`` in two inputs of a neural network, where a controller that wraps its heading error sees
nothing. Ground-frame velocities also need the heading to mean anything to a vehicle. :func:`features`
rewrites the observation without discontinuities and in the vehicle's yaw frame (version ``"v1"``, 31 entries,
plus the 8 oracle entries when present):

====== ==================================== ===================================================================
index  name                                 from the observation
====== ==================================== ===================================================================
0      h                                    height ``-z`` [m]
1      vz                                   vertical velocity [m/s]
2-3    phi, theta                           roll, pitch [rad]
4-6    p, q, r                              body rates [rad/s]
7-9    e_f, e_l, e_h                        formation errors [m]
10     heading_error                        ``wrap(psi - psi_L)`` [rad]
11-12  sin psi, cos psi                     the vehicle's heading, continuous
13-14  v_fwd, v_lat                         velocity in the vehicle's yaw frame [m/s]
15-16  leader_v_fwd, leader_v_lat           the leader's velocity in the vehicle's yaw frame [m/s]
17-19  leader_omega, leader_speed, age      as observed
20-23  cmd_rear .. cmd_right                previous applied command, normalised
24-25  slot_f, slot_l                       the agent's offsets [m]
26-27  x - leader_x, y - leader_y           position relative to the leader, ground frame [m]
28-30  x, y, h_leader                       position in the arena [m], the leader's height [m]
31-38  oracle entries                       unchanged (``oracle_observations=True`` only)
====== ==================================== ===================================================================

Version ``"v2"`` (36 entries, plus the oracle entries) appends what a tracking controller computes first, so that
a network does not have to learn the frame changes and the rotating slot from samples:

====== ==================================== ===================================================================
31-32  err_fwd, err_lat                     ``(e_f, e_l)`` turned from the leader's frame into the vehicle's
                                            yaw frame (the direction the tilt must correct) [m]
33-34  vrel_fwd, vrel_lat                   velocity relative to the formation frame at the vehicle's position,
                                            ``v - (v_L + w_L k x (p - p_L))``, in the vehicle's yaw frame [m/s]
35     yaw_rate_error                       ``r - w_L`` (body yaw rate against the leader's turn rate) [rad/s]
====== ==================================== ===================================================================

(in ``v2`` the oracle entries follow entry 35). In formation during one of the leader's in-place turns the
vehicle must move at ``w_L k x (p - p_L)``: entries 33-34 are zero there, while ``v_fwd, v_lat`` are not.

Version ``"v3"`` (43 entries) appends the nearest swarm-mate, what the reference's separation filter reads from the
other followers' observations (a policy acting on a swarm sees them all: ``act_array`` on an env's slots, ``act``
on a ParallelEnv's agents). With ``d`` the distance to the nearest other follower of the same env and the proximity
weight ``w = max(0, 1 - d / NEIGHBOUR_RANGE)`` (1 at contact, 0 beyond 1.5 m or without a swarm-mate):

====== ==================================== ===================================================================
36-38  near_dx, near_dy, near_dz            ``w (p_j - p)``, in the vehicle's yaw frame (z down) [m]
39-41  near_dvx, near_dvy, near_dvz         ``w (v_j - v)``, in the vehicle's yaw frame [m/s]
42     near_weight                          ``w``
====== ==================================== ===================================================================

Which rows are swarm-mates is given by ``groups`` (one env id per row: the followers of one env); without it (one
row alone, e.g. a terminal observation) the block is 0, as for a follower far from the others.

A learned policy records its feature version in its run's ``config.json``; ``agents.load`` applies the same map.
"""

from __future__ import annotations

import numpy as np

from swarm_env import OBS_DIM, OBS_LAYOUT
from swarm_env.errors import ConfigError

VERSION = "v2"
"""The version new runs use (``baselines/configs/train.toml``)."""
VERSIONS = {"v1": 31, "v2": 36, "v3": 43}
"""Every version :func:`features` computes, with its length before the oracle entries."""
FEATURE_DIM = VERSIONS["v1"]
_P, _V, _A, _W, _E = (OBS_LAYOUT[k].start for k in ("position", "velocity", "attitude", "rates", "formation_error"))
_LP, _LV, _LH = (OBS_LAYOUT[k].start for k in ("leader_position", "leader_velocity", "leader_heading"))
_LW, _LS, _AGE = (OBS_LAYOUT[k].start for k in ("leader_turn_rate", "leader_speed", "leader_age"))
_CMD, _SLOT = OBS_LAYOUT["prev_command"].start, OBS_LAYOUT["slot"].start
NEIGHBOUR_RANGE = 1.5
"""Distance [m] beyond which a swarm-mate leaves the ``v3`` neighbour block (its proximity weight is 0)."""


def _check(version: str) -> int:
    if version not in VERSIONS:
        raise ConfigError(
            f"agents.features: unknown feature version {version!r}; this version of agents has "
            f"{sorted(VERSIONS)} (a model trained with another one must be retrained)"
        )
    return VERSIONS[version]


def _yaw_frame(c, s, x, y):
    """Ground-frame vectors ``(x, y)`` in the yaw frame of headings with cosine ``c`` and sine ``s``: forward
    ``(c, s)`` and lateral ``(-s, c)``."""
    return c * x + s * y, -s * x + c * y


def feature_dim(obs_dim: int, version: str = "v1") -> int:
    """Length of the ``version`` features of an observation of length ``obs_dim`` (30, or 38 with oracle
    entries). ``version`` defaults to ``"v1"``, the first map (a run records its own; new runs use
    :data:`VERSION`)."""
    return _check(version) + (obs_dim - OBS_DIM)


def features(obs: np.ndarray, version: str = "v1", groups: np.ndarray | None = None) -> np.ndarray:
    """Features (k, :func:`feature_dim`) float32 of observations ``obs`` (k, D) in ``version`` (default ``"v1"``,
    as for :func:`feature_dim`); see the module docstring. ``groups`` (k,) ints: the env of each row (``v3``'s
    swarm-mates; rows of one env are swarm-mates). An unknown version raises ConfigError."""
    base = _check(version)
    o = np.asarray(obs, dtype=np.float64)
    k = o.shape[0]
    psi, psi_l = o[:, _A + 2], o[:, _LH]
    c, s = np.cos(psi), np.sin(psi)
    vx, vy = o[:, _V], o[:, _V + 1]
    lvx, lvy = o[:, _LV], o[:, _LV + 1]
    out = np.empty((k, feature_dim(o.shape[1], version)), dtype=np.float32)
    out[:, 0] = -o[:, _P + 2]
    out[:, 1] = o[:, _V + 2]
    out[:, 2:4] = o[:, _A : _A + 2]
    out[:, 4:7] = o[:, _W : _W + 3]
    out[:, 7:10] = o[:, _E : _E + 3]
    out[:, 10] = (psi - psi_l + np.pi) % (2.0 * np.pi) - np.pi
    out[:, 11] = s
    out[:, 12] = c
    out[:, 13], out[:, 14] = _yaw_frame(c, s, vx, vy)
    out[:, 15], out[:, 16] = _yaw_frame(c, s, lvx, lvy)
    out[:, 17] = o[:, _LW]
    out[:, 18] = o[:, _LS]
    out[:, 19] = o[:, _AGE]
    out[:, 20:24] = o[:, _CMD : _CMD + 4]
    out[:, 24:26] = o[:, _SLOT : _SLOT + 2]
    out[:, 26] = o[:, _P] - o[:, _LP]
    out[:, 27] = o[:, _P + 1] - o[:, _LP + 1]
    out[:, 28:30] = o[:, _P : _P + 2]
    out[:, 30] = -o[:, _LP + 2]
    if version in ("v2", "v3"):
        # (e_f, e_l) are along the leader's forward and left axes (n_L = (sin, -cos) in the z-down frame)
        cl, sl = np.cos(psi_l), np.sin(psi_l)
        ex = o[:, _E] * cl + o[:, _E + 1] * sl
        ey = o[:, _E] * sl - o[:, _E + 1] * cl
        out[:, 31], out[:, 32] = _yaw_frame(c, s, ex, ey)
        w_l = o[:, _LW]
        rx, ry = o[:, _P] - o[:, _LP], o[:, _P + 1] - o[:, _LP + 1]
        out[:, 33], out[:, 34] = _yaw_frame(c, s, vx - (lvx - w_l * ry), vy - (lvy + w_l * rx))
        out[:, 35] = o[:, _W + 2] - w_l
    if version == "v3":
        out[:, 36:43] = 0.0
        if groups is not None and k > 1:
            out[:, 36:43] = _neighbours(o, np.asarray(groups), c, s)
    out[:, base:] = o[:, OBS_DIM:]
    return out


def _neighbours(o: np.ndarray, groups: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The ``v3`` neighbour block (k, 7) of rows ``o`` whose swarm-mates share their ``groups`` entry."""
    k = o.shape[0]
    out = np.zeros((k, 7))
    pos, vel = o[:, _P : _P + 3], o[:, _V : _V + 3]
    order = np.argsort(groups, kind="stable")
    g = groups[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    sizes = np.diff(np.r_[starts, k])
    for n in np.unique(sizes[sizes > 1]):  # groups of equal size together: one (G, n, n) distance array
        rows = (starts[sizes == n][:, None] + np.arange(n)).ravel()
        idx = order[rows].reshape(-1, n)
        p, v = pos[idx], vel[idx]
        d = np.linalg.norm(p[:, None, :, :] - p[:, :, None, :], axis=-1)
        d[:, np.arange(n), np.arange(n)] = np.inf
        j = np.argmin(d, axis=2)
        near = np.take_along_axis(d, j[..., None], axis=2)[..., 0]
        w = np.maximum(0.0, 1.0 - near / NEIGHBOUR_RANGE)
        dp = np.take_along_axis(p, j[..., None], axis=1) - p
        dv = np.take_along_axis(v, j[..., None], axis=1) - v
        flat = idx.ravel()
        cc, ss, ww = c[flat], s[flat], w.ravel()
        dp, dv = dp.reshape(-1, 3), dv.reshape(-1, 3)
        for col, vec in ((0, dp), (3, dv)):
            fx, fy = _yaw_frame(cc, ss, vec[:, 0], vec[:, 1])
            out[flat, col], out[flat, col + 1], out[flat, col + 2] = ww * fx, ww * fy, ww * vec[:, 2]
        out[flat, 6] = ww
    return out
