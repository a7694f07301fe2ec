"""Inter-vehicle separation as a safety layer on the formation references: a control-barrier-function filter.

The formation law (Eq. 22-24) steers each follower to its slot with no regard for the others; when the leader
turns in place or a follower loses its slot after a fault, paths cross. The filter keeps every pair of
vehicles of a swarm (followers, and each follower and the leader) at least ``D_s`` apart in the horizontal
plane, with the smallest change to each follower's horizontal acceleration command.

For a pair ``(i, j)`` with horizontal relative position ``dp = p_i - p_j`` and velocity ``dv = v_i - v_j``, the
barrier ``h = |dp|^2 - D_s^2`` has relative degree two in the accelerations (double-integrator model of the
closed velocity loop): ``h'' = 2 |dv|^2 + 2 dp . (a_i - a_j)``. Requiring the exponential CBF condition
``h'' + 2 lam h' + lam^2 h >= 0`` (critically damped, rate ``lam``; Nguyen & Sreenath's exponential CBFs) gives
one half-space per pair,

    dp . a_i >= dp . a_j - |dv|^2 - 2 lam dp . dv - lam^2 h / 2,

and a follower takes the whole right-hand side against the scripted leader (``a_j`` its centripetal
acceleration from the message, ``~0`` on straight legs) and half of it against another follower, which takes
the other half (Wang, Ames and Egerstedt's reciprocal safety barrier certificates, IEEE T-RO 2017). The
acceleration a follower gets is its command plus what the closed loops leave of the disturbances (a mean wind
the velocity loop holds against with a steady error): each follower's disturbance acceleration ``d_i``, estimated
from its measured velocity (the achieved minus the commanded acceleration, low-pass filtered), enters its
constraints as ``a_i + d_i`` (a disturbance-observer CBF: Alan, Taylor, He, Ames and Orosz, IEEE L-CSS 2022).
A follower that cannot hold its slot after a fault (a motor that does not respond, allocated around) is given
room: its neighbours treat it like the leader, taking the whole requirement against its last
achieved acceleration, and keep their own slots otherwise (the least change). Each
follower's command is projected onto the intersection of its half-spaces by cyclic projections (Dykstra's
method, a few sweeps: the exact least-change solution of the small QP when they converge); the command may
exceed the formation loop's acceleration limit by the safety margin ``max_acc``. Pairs farther apart than
``D_s + horizon`` are skipped (the constraint is slack there for the speeds of these scenarios).

Inputs are what the followers exchange in a real swarm: each one's measured position and velocity (rows of
the policy's observation batch, grouped by env), and the leader's broadcast message.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numba as nb
import numpy as np

from swarm_env import OBS_LAYOUT

from .base import kernel_args

SeparationVector = namedtuple("SeparationVector", "distance rate max_acc horizon sweeps")
""":class:`SeparationGains` packed for the numba kernels (floats)."""

_P, _V = OBS_LAYOUT["position"].start, OBS_LAYOUT["velocity"].start
_LP, _LV = OBS_LAYOUT["leader_position"].start, OBS_LAYOUT["leader_velocity"].start
_LH, _LS, _LW = (OBS_LAYOUT[k].start for k in ("leader_heading", "leader_speed", "leader_turn_rate"))


@dataclass(frozen=True)
class SeparationGains:
    """Parameters of the separation filter.

    Attributes:
        distance: the separation ``D_s`` kept between any two vehicles [m] (the env's collision distance is
            0.3 m; the default leaves 0.15 m for tracking errors).
        rate: the CBF rate ``lam`` [1/s] (how early the filter starts braking an approach).
        max_acc: limit of the filtered horizontal acceleration [m/s^2].
        horizon: pairs farther apart than ``distance + horizon`` are not constrained [m].
        sweeps: cyclic-projection sweeps of Dykstra's method.
        disturbance_tau: time constant [s] of the low-pass filter of each follower's disturbance acceleration.
        impaired_tau: time constant [s] of the low-pass filter of an impaired follower's measured acceleration,
            which its neighbours plan against (it does not follow its commands, so the slow disturbance estimate
            of a follower that does would lag what it does).
        enabled: False turns the layer off (the paper's cascade as published).
    """

    distance: float = 0.45
    rate: float = 2.0
    max_acc: float = 4.0
    horizon: float = 1.5
    sweeps: int = 8
    disturbance_tau: float = 0.5
    impaired_tau: float = 0.1
    enabled: bool = True

    def vector(self) -> SeparationVector:
        """The parameters packed for the numba kernels (:class:`SeparationVector`)."""
        return SeparationVector(
            *(float(v) for v in (self.distance, self.rate, self.max_acc, self.horizon, self.sweeps))
        )


@nb.njit(cache=True)
def _constraints_one(i, rows, pos, vel, leader, leader_acc, dist, impaired, achieved, nominal, g, normals, bounds):
    """The half-spaces ``n . a_i >= b`` of row ``i`` against the other ``rows`` of its env and the leader;
    returns their number."""
    ds, lam, horizon = g.distance, g.rate, g.horizon
    m = 0
    for r in range(rows.size + 1):
        if r < rows.size:
            j = rows[r]
            if j == i:
                continue
            dpx, dpy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
            dvx, dvy = vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1]
            if impaired[j] and not impaired[i]:  # it cannot be relied on to do its half: take all of it
                share, ajx, ajy = 1.0, achieved[j, 0] - dist[i, 0], achieved[j, 1] - dist[i, 1]
            else:  # each takes half of what the pair's nominal commands leave to do
                share = 0.5
                ajx = nominal[i, 0] + nominal[j, 0] + dist[j, 0] - dist[i, 0]
                ajy = nominal[i, 1] + nominal[j, 1] + dist[j, 1] - dist[i, 1]
        else:  # the leader (scripted, non-cooperative): the follower takes all of it
            dpx, dpy = pos[i, 0] - leader[i, 0], pos[i, 1] - leader[i, 1]
            dvx, dvy = vel[i, 0] - leader[i, 2], vel[i, 1] - leader[i, 3]
            share, ajx, ajy = 1.0, leader_acc[i, 0] - dist[i, 0], leader_acc[i, 1] - dist[i, 1]
        d2 = dpx * dpx + dpy * dpy
        if d2 > (ds + horizon) ** 2:
            continue
        h = d2 - ds * ds
        rhs = -(dvx * dvx + dvy * dvy) - 2.0 * lam * (dpx * dvx + dpy * dvy) - 0.5 * lam * lam * h
        b = share * (dpx * ajx + dpy * ajy + rhs)
        normals[m, 0] = dpx
        normals[m, 1] = dpy
        bounds[m] = b
        m += 1
    return m


@nb.njit(cache=True)
def separation_filter(idx, N, pos, vel, leader, leader_acc, dist, impaired, achieved, acc, g, active_out):
    """Filter the horizontal acceleration commands ``acc`` (k, 2) in place.

    Args:
        idx: slot index of each row (env ``idx // N``); rows of one env constrain each other.
        N: followers per env.
        pos, vel: (k, 2) measured horizontal positions and velocities of the rows.
        leader: (k, 4) the leader's position and velocity ``(x, y, vx, vy)`` in each row's last message.
        leader_acc: (k, 2) the leader's acceleration from that message.
        dist: (k, 2) each row's estimated disturbance acceleration (achieved minus commanded; wind the velocity
            loop has not rejected): the barrier is on the acceleration the vehicle will have, ``a_i + d_i``.
        impaired: (k,) rows that cannot be relied on to follow their command (a motor that does not respond):
            their neighbours take each pair's whole requirement against them.
        achieved: (k, 2) each row's last achieved acceleration (command plus disturbance), what an impaired
            neighbour is taken to keep doing.
        g: :class:`SeparationVector` (:meth:`SeparationGains.vector`), or as a plain tuple.
        active_out: (k,) set to the number of constraints the row's unfiltered command violated.
    """
    g = SeparationVector(*g)
    k = idx.size
    env = idx // N
    order = np.argsort(env, kind="mergesort")
    sweeps = int(g.sweeps)
    amax = g.max_acc
    normals = np.empty((k + 1, 2))
    bounds = np.empty(k + 1)
    corr = np.zeros((k + 1, 2))
    nominal = acc.copy()  # the unfiltered commands: the pairs' shares are taken from them, not from the results
    start = 0
    while start < k:
        e = env[order[start]]
        stop = start
        while stop < k and env[order[stop]] == e:
            stop += 1
        rows = order[start:stop]
        for i in rows:
            m = _constraints_one(
                i, rows, pos, vel, leader, leader_acc, dist, impaired, achieved, nominal, g, normals, bounds
            )
            active_out[i] = 0
            if m == 0:
                continue
            ax, ay = acc[i, 0], acc[i, 1]
            for c in range(m):
                if normals[c, 0] * ax + normals[c, 1] * ay < bounds[c]:
                    active_out[i] += 1
            if active_out[i] == 0:
                continue
            # Dykstra's cyclic projections onto the half-spaces: the closest point of their intersection
            for c in range(m):
                corr[c, 0] = 0.0
                corr[c, 1] = 0.0
            x, y = ax, ay
            for _ in range(sweeps):
                for c in range(m):
                    nx, ny = normals[c, 0], normals[c, 1]
                    px, py = x + corr[c, 0], y + corr[c, 1]
                    nn = nx * nx + ny * ny
                    s = nx * px + ny * py
                    if s < bounds[c] and nn > 1e-12:
                        t = (bounds[c] - s) / nn
                        qx, qy = px + t * nx, py + t * ny
                    else:
                        qx, qy = px, py
                    corr[c, 0] = px - qx
                    corr[c, 1] = py - qy
                    x, y = qx, qy
            norm = np.sqrt(x * x + y * y)
            if norm > amax:
                x *= amax / norm
                y *= amax / norm
            acc[i, 0] = x
            acc[i, 1] = y
        start = stop


class SeparationLayer:
    """Per-slot state of the separation layer (each follower's disturbance and measured acceleration estimates) and
    the filter applied to a batch of observations, between a cascade's outer and inner loops."""

    slot_state = ("acc_prev", "vel_prev", "dist_hat", "dist_started", "acc_meas")

    def __init__(self, gains: SeparationGains, dt: float, followers: int) -> None:
        self.gains = gains
        self.vector = kernel_args(gains.vector())
        self.dt = dt
        self.followers = followers

    def reset(self, n: int) -> None:
        self.acc_prev = np.zeros((n, 2))  # the last filtered horizontal acceleration command [m/s^2]
        self.vel_prev = np.zeros((n, 2))  # the horizontal velocity measured with it [m/s]
        self.dist_hat = np.zeros((n, 2))  # estimated disturbance acceleration: achieved - commanded [m/s^2]
        self.dist_started = np.zeros(n, dtype=bool)
        self.acc_meas = np.zeros((n, 2))  # measured horizontal acceleration, filtered with impaired_tau [m/s^2]

    def __call__(self, idx, obs, acc, impaired) -> np.ndarray:
        """Filter the horizontal acceleration commands ``acc`` (k, 2) of the slots ``idx`` with observations ``obs``
        (k, D) in place (:func:`separation_filter`; unchanged with ``SeparationGains(enabled=False)``);
        ``impaired`` (k,): the followers that cannot follow their commands (a motor that does not respond, allocated
        around). Returns the number of constraints each row's unfiltered command violated (k,)."""
        g = self.gains
        dt = self.dt
        separating = np.zeros(len(idx), dtype=np.int64)
        vel = np.ascontiguousarray(obs[:, _V : _V + 2])
        if g.enabled:
            # the disturbance acceleration each follower has had: measured minus commanded, low-pass filtered
            started = self.dist_started[idx]
            d_new = (vel - self.vel_prev[idx]) / dt - self.acc_prev[idx]
            beta = dt / (g.disturbance_tau + dt)
            d = np.where(started[:, None], self.dist_hat[idx] + beta * (d_new - self.dist_hat[idx]), 0.0)
            amax = g.max_acc
            achieved = self.acc_prev[idx] + self.dist_hat[idx]
            self.dist_hat[idx] = d = np.clip(d, -amax, amax)
            # the measured acceleration, filtered fast: what a follower that does not follow its commands does
            a_new = d_new + self.acc_prev[idx]
            beta_f = dt / (g.impaired_tau + dt)
            self.acc_meas[idx] = a_meas = np.where(
                started[:, None], self.acc_meas[idx] + beta_f * (a_new - self.acc_meas[idx]), 0.0
            )
            self.dist_started[idx] = True
            # an impaired follower is planned against at what it measurably does
            achieved = np.where(impaired[:, None], np.clip(a_meas, -amax, amax), achieved)
            speed, turn, heading = obs[:, _LS], obs[:, _LW], obs[:, _LH]
            leader_acc = np.stack([-speed * turn * np.sin(heading), speed * turn * np.cos(heading)], axis=1)
            leader = np.concatenate([obs[:, _LP : _LP + 2], obs[:, _LV : _LV + 2]], axis=1)
            separation_filter(
                idx,
                self.followers,
                np.ascontiguousarray(obs[:, _P : _P + 2]),
                vel,
                leader,
                leader_acc,
                np.ascontiguousarray(d),
                impaired,
                np.ascontiguousarray(achieved),
                acc,
                self.vector,
                separating,
            )
        self.acc_prev[idx] = acc
        self.vel_prev[idx] = vel
        return separating
