"""The Qbot 2 ground robot: a differential-drive unicycle follower beside the quadrotors (paper Section 4).

The paper's experiments fly a heterogeneous formation: the leader Qbot2-L and the follower Qbot2-F are Quanser
Qbot 2 ground robots (a Yujin Kobuki base), the Qball-X4 is the quadrotor follower. A follower of type ``"qbot"``
(``SimConfig.followers``) is this robot:

* **Kinematics** (Eq. 18, the unicycle): ``dx/dt = V cos(psi)``, ``dy/dt = V sin(psi)``, ``dpsi/dt = w`` with
  ``V = R (w_l + w_r) / 2`` and ``w = R (w_r - w_l) / L`` from the wheel speeds ``w_l, w_r`` [rad/s], wheel
  radius ``R`` and wheel base ``L``. It stays on the ground (``z = 0``, level: roll and pitch are 0); the wheels
  roll without slipping.
* **Wheels**: first-order speed loops, ``dw_k/dt = (w_c,k - w_k) / tau``, from the base's commands ``w_c,k``.
* **Base firmware** (what the host's command goes through before the motors): each wheel command is limited to
  ``|w_c| <= V_max / R`` and the turn rate ``R |w_c,r - w_c,l| / L`` to ``w_max`` (the differential part is
  scaled down, the common part kept: the robot slows its turn, not its drive).
* **Wheel faults** act on the command the motor driver gets, as the quadrotors' ESC faults do
  (:mod:`swarm_env.faults`): ``loss_of_effectiveness`` (``w_c = lambda w_c``) and ``stuck`` (the wheel's command
  freezes at its value at the onset). They are drawn by the same :class:`~swarm_env.faults.FaultProcess` as the
  motor faults, restricted to the two wheels and to these kinds (:data:`WHEEL_FAULT_KINDS`).

The state of a ground follower uses the simulator's state layout (``params.STATE_NAMES``): position with
``z = 0``, the body velocity ``(V, 0, 0)``, the yaw quaternion, the body rates ``(0, 0, w)``, and the wheel speeds
``w_l, w_r`` [rad/s] in the first two rotor-speed entries (the other two are 0). Its commands (``SwarmSim.step``)
are wheel speeds [rad/s] in the first two motor entries (left, right).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba as nb

from ._validate import check_real
from .faults import LOE, STUCK
from .params import S_P, S_Q, S_QW, S_QX, S_QY, S_QZ, S_R, S_ROTOR, S_U, S_V, S_W, S_X, S_Y, S_Z

FOLLOWER_TYPES: tuple[str, str] = ("qball", "qbot")
"""Follower types of ``SimConfig.followers``: ``"qball"`` (the Qball-X4 quadrotor), ``"qbot"`` (the Qbot 2 ground
robot)."""

AGENT_PREFIX = {"qball": "uav", "qbot": "ugv"}
"""Agent name prefix per follower type: ``uav_<i>`` for a quadrotor, ``ugv_<i>`` for a ground robot (``i`` the
follower's index in the formation)."""

WHEEL_NAMES: tuple[str, str] = ("left_wheel", "right_wheel")
"""The ground robot's actuators in index order (motor entries 0 and 1 of the simulator's arrays)."""

WHEEL_FAULT_KINDS: tuple[str, str] = ("loss_of_effectiveness", "stuck")
"""Fault kinds a wheel can have."""

WHEEL_FAULT_CODES = (LOE, STUCK)


@dataclass(frozen=True)
class QbotParams:
    """Physical parameters of the Qbot 2 ground robot (SI units), with their sources.

    Attributes:
        wheel_radius: ``R`` [m]; Kobuki: 35 mm (Yujin Robot, Kobuki user guide and ``kobuki_driver``'s
            ``wheel_radius = 0.035``).
        wheel_base: distance between the wheels ``L`` [m]; Kobuki: 230 mm (``kobuki_driver``'s
            ``bias = 0.23``, the Kobuki user guide).
        max_speed: ``V_max`` [m/s], which limits each wheel to ``V_max / R``; Kobuki: 0.7 m/s (Kobuki user guide,
            "maximum translational velocity 70 cm/s"; the Quanser Qbot 2 data sheet quotes the same 0.7 m/s).
        max_turn_rate: ``w_max`` [rad/s]; Kobuki: 180 deg/s (Kobuki user guide, "maximum rotational velocity
            180 deg/s").
        wheel_time_constant: ``tau`` [s] of each wheel's speed loop. Not published for the Kobuki; 0.1 s is an
            assumption, a small geared DC motor's closed speed loop (it reaches the Kobuki's 0.7 m/s in about
            0.3 s, within its motors' stall torque for the robot's 2.35 kg).
        radius: the body's radius [m] (Kobuki: 351.5 mm diameter); drawn in figures (collisions use
            ``Limits.collision_distance``, centre to centre, as for every vehicle).

    Validation: every field is positive and bounded (``wheel_radius`` and ``radius`` in (0, 1] m, ``wheel_base``
    in (0, 2] m, ``max_speed`` in (0, 10] m/s, ``max_turn_rate`` in (0, 50] rad/s, ``wheel_time_constant`` in
    [1e-3, 10] s).
    """

    wheel_radius: float = 0.035
    wheel_base: float = 0.23
    max_speed: float = 0.7
    max_turn_rate: float = math.pi
    wheel_time_constant: float = 0.1
    radius: float = 0.176

    def __post_init__(self) -> None:
        bounds = {
            "wheel_radius": (0.0, 1.0, "m"),
            "wheel_base": (0.0, 2.0, "m"),
            "max_speed": (0.0, 10.0, "m/s"),
            "max_turn_rate": (0.0, 50.0, "rad/s"),
            "wheel_time_constant": (1e-3, 10.0, "s"),
            "radius": (0.0, 1.0, "m"),
        }
        for f in fields(self):
            lo, hi, unit = bounds[f.name]
            value = check_real("QbotParams", f.name, getattr(self, f.name), lo, hi, lo_open=lo == 0.0, unit=unit)
            object.__setattr__(self, f.name, value)

    @property
    def max_wheel_speed(self) -> float:
        """``V_max / R`` [rad/s]: the most a wheel is commanded (the normalised action's scale)."""
        return self.max_speed / self.wheel_radius

    def as_vector(self) -> tuple[float, float, float, float, float]:
        """``(R, L, w_wheel_max, w_max, tau)`` for the kernels."""
        return (self.wheel_radius, self.wheel_base, self.max_wheel_speed, self.max_turn_rate, self.wheel_time_constant)

    def wheel_speeds(self, speed: float, turn_rate: float) -> tuple[float, float]:
        """The wheel speeds ``(w_l, w_r)`` [rad/s] that drive at ``speed`` [m/s] and turn at ``turn_rate``
        [rad/s] (the inverse of Eq. 18's input map)."""
        half = 0.5 * turn_rate * self.wheel_base
        return (speed - half) / self.wheel_radius, (speed + half) / self.wheel_radius


@nb.njit(inline="always", cache=True)
def firmware_limit(cl, cr, wheel_max, turn_max, radius, base):
    """The base firmware's limits on a wheel-speed command ``(cl, cr)`` [rad/s]: each wheel within
    ``wheel_max``, then the turn rate ``radius (cr - cl) / base`` within ``turn_max`` (the differential part
    scaled down). Returns the limited ``(cl, cr)``."""
    cl = min(max(cl, -wheel_max), wheel_max)
    cr = min(max(cr, -wheel_max), wheel_max)
    diff = 0.5 * (cr - cl)
    mean = 0.5 * (cr + cl)
    dmax = 0.5 * turn_max * base / radius
    if diff > dmax:
        diff = dmax
    elif diff < -dmax:
        diff = -dmax
    return mean - diff, mean + diff


@nb.njit(inline="always", cache=True)
def unicycle_rates(psi, wl, wr, radius, base):
    """Eq. 18: ``(dx/dt, dy/dt, dpsi/dt, V)`` of the unicycle from its heading and wheel speeds."""
    v = 0.5 * radius * (wl + wr)
    return v * math.cos(psi), v * math.sin(psi), radius * (wr - wl) / base, v


@nb.njit(inline="always", cache=True)
def _wheel_command(b, k, c, t, faults, wheel_max):
    """Wheel ``k``'s speed command [rad/s] at time ``t`` from the base's command ``c`` under its fault (the flat
    :class:`~swarm_env.fault_arrays.FaultArrays`): ``clip(lambda c + bias, -wheel_max, wheel_max)``; a stuck wheel
    captures ``c`` into its bias at the onset."""
    _, f_lam, f_bias, f_onset, f_invramp, f_a0, f_gate, f_stuck, _, _, _, _ = faults
    on = f_onset[b, k]
    act = t >= on
    if act and f_stuck[b, k] > 0.5:  # stuck: the command at the onset, held
        f_bias[b, k] = c
        f_lam[b, k] = 0.0
        f_stuck[b, k] = 0.0
    a = min(1.0, (t - on) * f_invramp[b, k] + f_a0[b, k]) * f_gate[b, k] if act else 0.0
    lam = 1.0 + (f_lam[b, k] - 1.0) * a
    return min(max(lam * c + f_bias[b, k] * a, -wheel_max), wheel_max)


@nb.njit(cache=True)
def ground_physics(rows, state, cmd, faults, step_base, env_of, alive, specific_force, hz, nsub, qv, g):
    """Advance the ground followers ``rows`` (flat vehicle indices) by ``nsub`` RK4 substeps of ``1 / hz`` s.

    ``state`` (B, 17) in/out (layout in the module docstring), ``cmd`` (B, 4) wheel-speed commands [rad/s] in
    entries 0-1, ``faults`` the flat (B, 4) :class:`~swarm_env.fault_arrays.FaultArrays` (wheels 0-1; a stuck
    wheel's target bias captures its command at the onset, as the motors' do), ``qv`` :meth:`QbotParams.as_vector`.
    Each substep evaluates the wheel faults at its time, as the quadrotor kernel does; ``specific_force`` (B, 3)
    gets the accelerometer's true reading ``(dV/dt, V w, -g)`` in body axes.
    """
    radius, base, wheel_max, turn_max, tau = qv
    dt = 1.0 / hz
    for b in rows:
        if not alive[b]:
            continue
        s = state[b]
        psi = 2.0 * math.atan2(s[S_QZ], s[S_QW])  # a yaw-only quaternion (qw, 0, 0, qz)
        x, y, wl, wr = s[S_X], s[S_Y], s[S_ROTOR], s[S_ROTOR + 1]
        cl, cr = firmware_limit(cmd[b, 0], cmd[b, 1], wheel_max, turn_max, radius, base)
        dvdt = 0.0
        for sub in range(nsub):
            t = (step_base[env_of[b]] + sub) / hz
            wc0 = _wheel_command(b, 0, cl, t, faults, wheel_max)
            wc1 = _wheel_command(b, 1, cr, t, faults, wheel_max)
            # RK4 of (x, y, psi, w_l, w_r); the wheel loops are linear, the pose follows them
            x1, y1, p1, _ = unicycle_rates(psi, wl, wr, radius, base)
            al1, ar1 = (wc0 - wl) / tau, (wc1 - wr) / tau
            wl2, wr2 = wl + 0.5 * dt * al1, wr + 0.5 * dt * ar1
            x2, y2, p2, _ = unicycle_rates(psi + 0.5 * dt * p1, wl2, wr2, radius, base)
            al2, ar2 = (wc0 - wl2) / tau, (wc1 - wr2) / tau
            wl3, wr3 = wl + 0.5 * dt * al2, wr + 0.5 * dt * ar2
            x3, y3, p3, _ = unicycle_rates(psi + 0.5 * dt * p2, wl3, wr3, radius, base)
            al3, ar3 = (wc0 - wl3) / tau, (wc1 - wr3) / tau
            wl4, wr4 = wl + dt * al3, wr + dt * ar3
            x4, y4, p4, _ = unicycle_rates(psi + dt * p3, wl4, wr4, radius, base)
            al4, ar4 = (wc0 - wl4) / tau, (wc1 - wr4) / tau
            h6 = dt / 6.0
            x += h6 * (x1 + 2.0 * x2 + 2.0 * x3 + x4)
            y += h6 * (y1 + 2.0 * y2 + 2.0 * y3 + y4)
            psi += h6 * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
            wl += h6 * (al1 + 2.0 * al2 + 2.0 * al3 + al4)
            wr += h6 * (ar1 + 2.0 * ar2 + 2.0 * ar3 + ar4)
            dvdt = 0.5 * radius * ((wc0 - wl) + (wc1 - wr)) / tau
        psi = (psi + math.pi) % (2.0 * math.pi) - math.pi
        _, _, r, v = unicycle_rates(psi, wl, wr, radius, base)
        s[S_X], s[S_Y], s[S_Z] = x, y, 0.0
        s[S_U], s[S_V], s[S_W] = v, 0.0, 0.0
        s[S_QW], s[S_QX], s[S_QY], s[S_QZ] = math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)
        s[S_P], s[S_Q], s[S_R] = 0.0, 0.0, r
        s[S_ROTOR], s[S_ROTOR + 1], s[S_ROTOR + 2], s[S_ROTOR + 3] = wl, wr, 0.0, 0.0
        specific_force[b, 0] = dvdt
        specific_force[b, 1] = v * r
        specific_force[b, 2] = -g


def agent_names(types) -> list[str]:
    """The agent name of each follower of ``types`` (``SimConfig.follower_types``): ``uav_<i>`` for a quadrotor,
    ``ugv_<i>`` for a ground robot, ``i`` its index in the formation."""
    return [f"{AGENT_PREFIX[t]}_{i}" for i, t in enumerate(types)]
