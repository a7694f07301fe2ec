"""Vehicle parameters, motor naming, mixer and the hover linearisation.

Frames follow the paper (Section 2.1): ground frame x, y horizontal and z down (towards the Earth's
centre); body frame x forward (nose), y right, z down. The simulator's attitude is a unit quaternion
``(q_w, q_x, q_y, q_z)`` (body -> ground, :mod:`swarm_env.attitude`); the measurements and the controllers use
the paper's Euler angles roll ``phi``, pitch ``theta``, yaw ``psi`` (Z-Y-X order, Eq. 16). Height is ``h = -z``.

Motors are named as in the paper's experiments (Section 4): ``u1`` rear, ``u2`` front, ``u3`` left,
``u4`` right, in this index order everywhere (actions, thrusts, fault arrays). In the plus
configuration the rotors sit at body positions

====== ======= =============== =========================
index  name    position (x, y) spin seen from above
====== ======= =============== =========================
0      rear    (-L, 0)         counter-clockwise
1      front   (+L, 0)         counter-clockwise
2      left    (0, -L)         clockwise
3      right   (0, +L)         clockwise
====== ======= =============== =========================

Each rotor's thrust ``F_k`` acts along ``-z_b`` (up). The mixer maps the four thrusts to the
collective thrust and the body torques (see ``docs/model.md``)::

    T  = F1 + F2 + F3 + F4
    Mx = L (F3 - F4)            left pushes up -> roll right (+phi)
    My = L (F2 - F1)            front pushes up -> nose up (+theta)
    Mz = k_q (F1 + F2 - F3 - F4)  reaction torque of the CCW pair -> nose right (+psi)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ._validate import check_real, check_vector
from .errors import ConfigError, UnknownConfigKeyError, unknown_keys_message

MOTOR_NAMES: tuple[str, str, str, str] = ("rear", "front", "left", "right")
"""Motor names in index order (the paper's u1..u4)."""

# an alignment table (one line per physical quantity, its entries side by side): not reformatted
# fmt: off
STATE_NAMES: tuple[str, ...] = (
    "x", "y", "z",            # ground-frame position [m] (z down)
    "u", "v", "w",            # body-frame velocity [m/s] (Eq. 5, 11)
    "qw", "qx", "qy", "qz",   # attitude, unit quaternion body -> ground (scalar first)
    "p", "q", "r",            # body rates [rad/s] (Eq. 6, 15)
    "w1", "w2", "w3", "w4",   # rotor speeds [rad/s] (rear, front, left, right)
)
# fmt: on
"""Per-vehicle state vector layout of the simulator (17 entries)."""

STATE_DIM = len(STATE_NAMES)
STATE_INDEX = {name: i for i, name in enumerate(STATE_NAMES)}

# Named rows of the state vector (from STATE_NAMES; the kernels index states with these).
S_X, S_Y, S_Z = STATE_INDEX["x"], STATE_INDEX["y"], STATE_INDEX["z"]
S_U, S_V, S_W = STATE_INDEX["u"], STATE_INDEX["v"], STATE_INDEX["w"]
S_QW, S_QX, S_QY, S_QZ = STATE_INDEX["qw"], STATE_INDEX["qx"], STATE_INDEX["qy"], STATE_INDEX["qz"]
S_P, S_Q, S_R = STATE_INDEX["p"], STATE_INDEX["q"], STATE_INDEX["r"]
S_ROTOR = STATE_INDEX["w1"]
"""First rotor speed; rotor ``k`` (0..3, rear, front, left, right) is ``S_ROTOR + k``."""
POSITION = slice(S_X, S_Z + 1)
VELOCITY = slice(S_U, S_W + 1)
ATTITUDE = slice(S_QW, S_QZ + 1)
RATES = slice(S_P, S_R + 1)
ROTOR_SPEEDS = slice(S_ROTOR, S_ROTOR + 4)

LINEARIZATION_NAMES: tuple[str, ...] = (
    *("x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r"),
    *("w1", "w2", "w3", "w4"),
)
"""Coordinates of :meth:`QuadParams.hover_linearization`: the state with the attitude as Z-Y-X Euler angles."""


def motor_index(motor: int | str) -> int:
    """Index 0..3 of a motor given by index or by name (``"rear"``, ``"front"``, ``"left"``, ``"right"``,
    or the paper's ``"u1"``..``"u4"``; a ground robot's wheels: ``"left_wheel"`` 0, ``"right_wheel"`` 1)."""
    if isinstance(motor, str):
        key = motor.lower()
        if key in MOTOR_NAMES:
            return MOTOR_NAMES.index(key)
        if key in ("left_wheel", "right_wheel"):
            return 0 if key == "left_wheel" else 1
        if key in ("u1", "u2", "u3", "u4"):
            return int(key[1]) - 1
        raise ConfigError(
            f"unknown motor name {motor!r}; use one of {MOTOR_NAMES} or 'u1'..'u4' (u1 rear, u2 front, "
            f"u3 left, u4 right)"
        )
    if isinstance(motor, (int, np.integer)) and not isinstance(motor, (bool, np.bool_)):
        if 0 <= int(motor) < 4:
            return int(motor)
        raise ConfigError(f"motor index {motor!r} out of range; use 0..3 (rear, front, left, right) or a name")
    raise ConfigError(
        f"motor must be an integer index 0..3 or a name, got {motor!r} ({type(motor).__name__}); use 0..3 "
        f"(rear, front, left, right), 'rear'..'right' or 'u1'..'u4'"
    )


_POSITIVE_BOUNDS = (
    ("mass", 1e3, "kg"),
    ("arm_length", 10.0, "m"),
    ("max_thrust", 1e5, "N"),
    ("max_rotor_speed", 1e5, "rad/s"),
    ("spin_up_time_constant", 10.0, "s"),
    ("spin_down_time_constant", 10.0, "s"),
    ("yaw_coefficient", 1.0, "m"),
    ("rotor_inertia", 1.0, "kg m^2"),
    ("max_motor_torque", 1e3, "N m"),
    ("rotor_radius", 10.0, "m"),
    ("gravity", 100.0, "m/s^2"),
)
"""QuadParams fields that must lie in (0, upper bound], with the bound and unit."""


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of one quadrotor (SI units). Defaults: Quanser Qball-X4-like.

    Attributes:
        mass: total mass ``m`` [kg].
        inertia: principal moments ``(Jx, Jy, Jz)`` [kg m^2].
        inertia_xz: product of inertia ``Ixz`` [kg m^2] (kept by Eq. 15; 0 for a symmetric airframe).
        arm_length: rotor distance from the centre ``L`` [m].
        max_thrust: static thrust of one rotor at its maximum speed ``F_max`` [N] (Qball-X4: 120 N x 0.05 PWM
            span); with ``max_rotor_speed`` it sets the thrust coefficient ``k_f = F_max / w_max^2``.
        max_rotor_speed: maximum rotor speed ``w_max`` [rad/s] (10-inch propeller, ~6700 rpm); the rotor
            physically cannot exceed it, so no command or fault produces more than ``F_max`` statically.
        spin_up_time_constant, spin_down_time_constant: first-order rotor-speed lag ``tau`` [s] when the
            rotor speeds up and slows down, ``dw/dt = (w_cmd - w) / tau``. Both default to the Qball-X4's
            15 rad/s motor bandwidth (its only published lag figure); RotorS' firefly uses a 2:1 ratio.
        yaw_coefficient: rotor drag torque per newton of thrust ``k_q = k_m / k_f`` [m].
        rotor_inertia: moment of inertia ``J_r`` of one rotor (propeller and motor bell) about its shaft
            [kg m^2]: the ESC's torque spins it up against the drag torque, ``J_r dw/dt = tau_m - k_q k_f w^2``;
            its reaction ``J_r dw/dt`` and the gyroscopic torque of its angular momentum act on the body.
        max_motor_torque: the most torque the motor delivers (its ESC's current limit) [N m]; with
            ``rotor_inertia`` it sets the rotor's slew limit on spin-up.
        max_brake_torque: the most braking torque the ESC applies (active braking, "damped light") [N m]; 0
            for an ESC that does not brake (a rotor then slows down no faster than its drag allows). A dead
            motor (a ``float`` fault) makes no torque either way and coasts down on its drag.
        rotor_radius: propeller radius ``R`` [m] (ground effect).
        rotor_drag_coefficient: rotor drag (H-force) ``k_d`` [N s/(rad m)]: in-plane force
            ``-k_d w v_hub`` per rotor (RotorPy's model).
        inflow_coefficient: thrust change with axial inflow ``k_z`` [N s/(rad m)]: ``+k_z w w_hub`` per rotor
            (RotorPy's induced-inflow term).
        translational_lift_coefficient: thrust gain in edgewise flow ``k_h`` [N s^2/m^2] (RotorPy).
        body_drag: quadratic parasitic drag ``(c_x, c_y, c_z)`` [N s^2/m^2] on the air-relative velocity.

    The aerodynamic defaults are RotorPy's identified AscTec Hummingbird coefficients scaled to this vehicle:
    ``k_d w_h / T_h``, ``k_z w_h / T_h`` and ``k_h / T_h`` kept (``T_h``, ``w_h``: hover thrust and rotor
    speed per rotor), the body drag with the frontal area (``m^(2/3)``); see ``docs/model.md``.
        drag_linear: extra body-axis linear drag ``(k_u, k_v, k_w)`` [N s/m] (0 by default: the rotor drag is
            the physical linear term).
        drag_angular: body-axis rotational drag ``(k_p, k_q, k_r)`` [N m s/rad].
        gravity: gravitational acceleration ``g`` [m/s^2].

    Validation (``ConfigError`` naming the field): ``mass`` in (0, 1000] kg, each ``inertia`` in
    (0, 1000] kg m^2 with ``Jx Jz - Ixz^2 > 0``, ``|inertia_xz| <= 1000``, ``arm_length`` in (0, 10] m,
    ``max_thrust`` in (0, 1e5] N and above the hover thrust ``m g / 4``, ``max_rotor_speed`` in (0, 1e5]
    rad/s, the rotor time constants in (0, 10] s, ``yaw_coefficient`` in (0, 1] m, ``rotor_inertia`` in (0, 1]
    kg m^2, ``max_motor_torque`` in (0, 1000] N m and above the drag torque at ``max_rotor_speed``,
    ``max_brake_torque`` in [0, 1000] N m, ``rotor_radius`` in
    (0, 10] m, aerodynamic and drag coefficients in [0, 1000], ``gravity`` in (0, 100] m/s^2.
    """

    mass: float = 1.4
    inertia: tuple[float, float, float] = (0.03, 0.03, 0.04)
    inertia_xz: float = 0.0
    arm_length: float = 0.2
    max_thrust: float = 6.0
    max_rotor_speed: float = 700.0
    spin_up_time_constant: float = 1.0 / 15.0
    spin_down_time_constant: float = 1.0 / 15.0
    yaw_coefficient: float = 0.0164
    rotor_inertia: float = 4.0e-5
    max_motor_torque: float = 0.156
    max_brake_torque: float = 0.156
    rotor_radius: float = 0.127
    rotor_drag_coefficient: float = 2.95e-4
    inflow_coefficient: float = 5.76e-4
    translational_lift_coefficient: float = 9.49e-3
    body_drag: tuple[float, float, float] = (1e-2, 1e-2, 2e-2)
    drag_linear: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_angular: tuple[float, float, float] = (2e-3, 2e-3, 2e-3)
    gravity: float = 9.81

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name, hi, unit in _POSITIVE_BOUNDS:
            set_(self, name, check_real("QuadParams", name, getattr(self, name), 0.0, hi, lo_open=True, unit=unit))
        set_(
            self,
            "inertia",
            check_vector(
                "QuadParams",
                "inertia",
                self.inertia,
                3,
                0.0,
                1e3,
                lo_open=True,
                unit="kg m^2",
                hint="principal moments (Jx, Jy, Jz)",
            ),
        )
        set_(
            self,
            "max_brake_torque",
            check_real("QuadParams", "max_brake_torque", self.max_brake_torque, 0.0, 1e3, unit="N m"),
        )
        set_(self, "inertia_xz", check_real("QuadParams", "inertia_xz", self.inertia_xz, -1e3, 1e3, unit="kg m^2"))
        for name, unit in (
            ("rotor_drag_coefficient", "N s/(rad m)"),
            ("inflow_coefficient", "N s/(rad m)"),
            ("translational_lift_coefficient", "N s^2/m^2"),
        ):
            set_(self, name, check_real("QuadParams", name, getattr(self, name), 0.0, 1e3, unit=unit))
        set_(self, "body_drag", check_vector("QuadParams", "body_drag", self.body_drag, 3, 0.0, 1e3, unit="N s^2/m^2"))
        set_(
            self, "drag_linear", check_vector("QuadParams", "drag_linear", self.drag_linear, 3, 0.0, 1e3, unit="N s/m")
        )
        set_(
            self,
            "drag_angular",
            check_vector("QuadParams", "drag_angular", self.drag_angular, 3, 0.0, 1e3, unit="N m s/rad"),
        )
        jx, _, jz = self.inertia
        if jx * jz - self.inertia_xz**2 <= 0:
            raise ConfigError(
                f"QuadParams.inertia_xz: inertia tensor is not positive definite: Jx*Jz - Ixz^2 = "
                f"{jx * jz - self.inertia_xz**2:g} <= 0; reduce |inertia_xz| (got {self.inertia_xz})"
            )
        if self.max_motor_torque <= self.yaw_coefficient * self.max_thrust:
            raise ConfigError(
                f"QuadParams.max_motor_torque: the motor cannot hold its maximum speed: max_motor_torque = "
                f"{self.max_motor_torque} N m <= drag torque at max_rotor_speed, yaw_coefficient * max_thrust = "
                f"{self.yaw_coefficient * self.max_thrust:.4g} N m; raise max_motor_torque"
            )
        if self.hover_thrust >= self.max_thrust:
            raise ConfigError(
                f"QuadParams.max_thrust: the vehicle cannot hover: hover thrust per motor m*g/4 = "
                f"{self.hover_thrust:.3f} N >= max_thrust = {self.max_thrust} N; raise max_thrust or lower mass"
            )

    def replace(self, **changes) -> QuadParams:
        """A copy with ``changes``; an unknown field raises :class:`~swarm_env.errors.UnknownConfigKeyError`."""
        valid = [f.name for f in dataclasses.fields(self)]
        unknown = set(changes) - set(valid)
        if unknown:
            raise UnknownConfigKeyError(unknown_keys_message("QuadParams", unknown, valid))
        return dataclasses.replace(self, **changes)

    @property
    def hover_thrust(self) -> float:
        """Thrust per motor at hover, ``m g / 4`` [N]."""
        return self.mass * self.gravity / 4.0

    @property
    def thrust_coefficient(self) -> float:
        """``k_f = F_max / w_max^2`` [N s^2/rad^2]: static rotor thrust ``k_f w^2``."""
        return self.max_thrust / self.max_rotor_speed**2

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at hover, ``sqrt(m g / (4 k_f))`` [rad/s]."""
        return math.sqrt(self.hover_thrust / self.thrust_coefficient)

    @property
    def motor_bandwidth(self) -> float:
        """Small-signal bandwidth of the thrust lag, ``1 / spin_up_time_constant`` [rad/s]: near an operating
        point ``dF/dt = omega_m (F_cmd - F)`` with ``F = k_f w^2`` (the model the controllers use)."""
        return 1.0 / self.spin_up_time_constant

    @property
    def hover_shaft_power(self) -> float:
        """Aerodynamic shaft power of the four rotors at hover, ``4 k_q F_h w_h`` [W] (torque times speed)."""
        return 4.0 * self.yaw_coefficient * self.hover_thrust * self.hover_rotor_speed

    def equivalent_angular_drag(self) -> np.ndarray:
        """(3,) rotational damping at hover [N m s/rad]: ``drag_angular`` plus the aerodynamic rate damping of
        the rotors, ``2 k_z w_h L^2`` in roll and pitch (the inflow ``w -/+ (p, q) L`` differs across an arm)
        and ``4 k_d w_h L^2`` in yaw (the H-forces of the hubs' tangential velocity ``r L``)."""
        wh, L = self.hover_rotor_speed, self.arm_length
        return np.array(self.drag_angular) + wh * L * L * np.array(
            [2.0 * self.inflow_coefficient, 2.0 * self.inflow_coefficient, 4.0 * self.rotor_drag_coefficient]
        )

    def equivalent_drag(self) -> np.ndarray:
        """(3,) body-axis linear drag at hover [N s/m]: ``drag_linear`` plus the rotors' drag ``4 k_d w_h``
        in x and y and the inflow damping ``4 k_z w_h`` in z (the linear terms of the aerodynamics at hover)."""
        wh = self.hover_rotor_speed
        return np.array(self.drag_linear) + 4.0 * wh * np.array(
            [self.rotor_drag_coefficient, self.rotor_drag_coefficient, self.inflow_coefficient]
        )

    @property
    def weight(self) -> float:
        return self.mass * self.gravity

    def mixer(self) -> np.ndarray:
        """Mixer matrix ``M`` (4, 4): ``[T, Mx, My, Mz] = M @ [F1, F2, F3, F4]`` (rear, front, left, right)."""
        L, kq = self.arm_length, self.yaw_coefficient
        return np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [0.0, 0.0, L, -L],
                [-L, L, 0.0, 0.0],
                [kq, kq, -kq, -kq],
            ]
        )

    def mixer_inverse(self) -> np.ndarray:
        """Inverse mixer (4, 4): motor thrusts [N] from ``[T, Mx, My, Mz]`` (closed form of ``inv(M)``)."""
        L, kq = self.arm_length, self.yaw_coefficient
        a, b, c = 0.25, 0.5 / L, 0.25 / kq
        return np.array(
            [
                [a, 0.0, -b, c],
                [a, 0.0, b, c],
                [a, b, 0.0, -c],
                [a, -b, 0.0, -c],
            ]
        )

    def inertia_matrix(self) -> np.ndarray:
        """Body inertia tensor (3, 3) [kg m^2] with the Eq. 13 sign convention for ``Ixz``."""
        jx, jy, jz = self.inertia
        jxz = self.inertia_xz
        return np.array([[jx, 0.0, -jxz], [0.0, jy, 0.0], [-jxz, 0.0, jz]])

    def as_vector(self) -> np.ndarray:
        """Per-vehicle true-parameter vector used by the kernel: ``[m, Jx, Jy, Jz, Ixz, g1..g4]``
        with motor gains ``g = 1``."""
        return np.array([self.mass, *self.inertia, self.inertia_xz, 1.0, 1.0, 1.0, 1.0])

    def hover_linearization(self, yaw: float = 0.0, coordinates: str = "thrust") -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time linearisation of the model about hover at yaw ``psi0``, in the 16 coordinates
        :data:`LINEARIZATION_NAMES` (the simulator's state with its attitude quaternion written as the Z-Y-X Euler
        angles, which are regular at hover: the coordinates the controllers and observers are designed in).

        The operating point is ``phi = theta = 0``, zero velocity and rates, every rotor at the hover speed
        ``w_h`` (thrust ``m g / 4``), no wind, nominal parameters, aerodynamics on, ground effect off (out of
        ground effect). The input is the thrust command ``F_cmd`` [N] of the four motors.

        Args:
            yaw: the yaw angle ``psi0`` of the operating point [rad].
            coordinates: ``"speed"``: :data:`LINEARIZATION_NAMES` (rotor speeds [rad/s] in entries 12-15);
                ``"thrust"``: the same with the rotor states expressed as thrusts
                ``F_k = k_f w_k^2`` [N] (the similarity transform ``dF = 2 k_f w_h dw``), so the motors read
                ``dF/dt = omega_m (F_cmd - F)``: the model controllers and observers use.

        Returns:
            ``(A, B)`` with ``A`` of shape (16, 16) and ``B`` of shape (16, 4) such that
            ``d(dx)/dt = A dx + B du``.
        """
        if coordinates not in ("speed", "thrust"):
            raise ConfigError(f"hover_linearization: coordinates must be 'speed' or 'thrust', got {coordinates!r}")
        m, g = self.mass, self.gravity
        jx, jy, jz = self.inertia
        jxz = self.inertia_xz
        gam = jx * jz - jxz**2
        ku, kv, kw = self.equivalent_drag()
        kp, kqd, kr = self.equivalent_angular_drag()
        dF = 2.0 * self.thrust_coefficient * self.hover_rotor_speed  # thrust per rotor speed at hover [N s/rad]
        A = np.zeros((16, 16))
        c, s = math.cos(yaw), math.sin(yaw)
        # position kinematics: d(x,y,z)/dt = R(psi0) [u, v, w]
        A[0:3, 3:6] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        # Eq. 11 at hover: du = -g theta - ku/m u, dv = g phi - kv/m v, dw = -sum(F)/m - kw/m w
        A[3, 7] = -g
        A[3, 3] = -ku / m
        A[4, 6] = g
        A[4, 4] = -kv / m
        A[5, 5] = -kw / m
        A[5, 12:16] = -dF / m
        # Eq. 16 at hover: Euler rates equal body rates
        A[6, 9] = A[7, 10] = A[8, 11] = 1.0
        # Eq. 15 at hover (gyroscopic terms vanish): [dp, dr] = Jinv [Mx - kp p, Mz - kr r]
        mix = self.mixer() * dF
        mx, my, mz = mix[1], mix[2], mix[3]
        A[9, 12:16] = (jz * mx + jxz * mz) / gam
        A[11, 12:16] = (jxz * mx + jx * mz) / gam
        A[10, 12:16] = my / jy
        A[9, 9] = -jz * kp / gam
        A[9, 11] = -jxz * kr / gam
        A[11, 9] = -jxz * kp / gam
        A[11, 11] = -jx * kr / gam
        A[10, 10] = -kqd / jy
        # rotor speed lag towards the ESC's command w_cmd = sqrt(F_cmd / k_f) (inside the motor's torque limits)
        tup = 1.0 / self.spin_up_time_constant
        A[12:16, 12:16] = -tup * np.eye(4)
        B = np.zeros((16, 4))
        B[12:16, :] = (tup / dF) * np.eye(4)
        # the motors' reaction torque J_r dw_k/dt about z (rear/front +, left/right -) into dp and dr
        react = self.rotor_inertia * np.array([1.0, 1.0, -1.0, -1.0])  # Mz per unit of dw/dt [N m s^2/rad]
        A[9, 12:16] += jxz * react @ A[12:16, 12:16] / gam
        A[11, 12:16] += jx * react @ A[12:16, 12:16] / gam
        B[9, :] += jxz * react @ B[12:16, :] / gam
        B[11, :] += jx * react @ B[12:16, :] / gam
        if coordinates == "thrust":
            S = np.ones(16)
            S[12:16] = dF
            A = A * S[:, None] / S[None, :]
            B = B * S[:, None]
        return A, B


DEFAULT_PARAMS = QuadParams()
