"""Batched 6-DOF quadrotor dynamics and the RK4 physics kernel (numba).

The right-hand side is the paper's nonlinear model, written once in :func:`rhs` and used by both the
batched kernel and the single-vehicle :func:`derivative` that tests and linearisation call:

* translational dynamics in the body frame, Eq. 11 (with the sign of Eq. 10 for ``dv``, see
  ``docs/deviations.md``): ``dV_b = -Omega x V_b + R^T g e3 + F_b / m``;
* rotational dynamics with the product of inertia ``Ixz``, Eq. 15 (gyroscopic ``omega x J omega``
  terms included; Eq. 15's ``dq`` sign slip corrected), plus the rotors' gyroscopic torque
  ``-Omega x h_r`` (``h_r = J_r sum(+-w_k) e3``, the spinning rotors' angular momentum) and their reaction torque;
* attitude as a unit quaternion, ``dq/dt = q (0, Omega) / 2`` (:mod:`swarm_env.attitude`; no singularity,
  unlike Eq. 16's Euler rates); position kinematics ``d(x,y,z)/dt = R(q) [u,v,w]``;
* a rotor-level actuator: the ESC maps the thrust command to a rotor speed command
  ``w_cmd = sqrt(F_c / k_f)`` (:func:`rotor_command`, where ESC/motor faults and the battery act) and its speed
  loop asks the motor for the torque that makes the rotor follow ``w_cmd`` with separate spin-up/spin-down lags,
  against the rotor's drag torque ``k_q k_f w^2``: ``tau_m = J_r (w_cmd - w) / tau + k_q k_f w^2``, limited to
  ``[-tau_brake, tau_max]`` (the ESC's current limits; ``tau_brake = 0``: an ESC that does not brake). The rotor
  then obeys ``J_r dw/dt = tau_m - k_q k_f w^2``: inside the limits exactly the first-order lag, outside them
  a slew limit; a dead motor (a ``float`` fault) makes no torque and coasts down on its drag. The body feels
  the reaction ``tau_m`` of each motor about z. Each rotor produces ``k_f w^2`` thrust (propeller faults
  scale ``k_f`` and ``k_q``);
* RotorPy's rotor aerodynamics on each hub's air velocity (the wind plus the downwash of the vehicles above at
  that hub): rotor drag (H-force), thrust from the axial inflow and translational lift (capped at the advance
  ratio :data:`MAX_ADVANCE_RATIO`, so a slowing rotor's lift vanishes with its speed), quadratic body drag,
  plus optional linear and rotational drag; Cheeseman-Bennett ground effect per rotor, evaluated at every RK4
  stage (``docs/model.md`` has the equations and sources).

Layout and speed: vehicles are processed in tiles of :data:`TILE`. Each tile is copied into a flat
work buffer whose row offsets are compile-time constants, so LLVM can prove that the rows do not alias
and vectorise every loop across the tile (SIMD over vehicles). The right-hand side has no transcendental
function (the quaternion's rotation is polynomial), so nothing stops the vectoriser; a tile is padded with
copies of its first vehicle, so every vehicle takes the same instruction path whatever its batch position:
batched and unbatched runs are bit-identical.

State per vehicle: see :data:`swarm_env.params.STATE_NAMES` (17 entries; the quaternion in 6-9, rotor speeds
in 13-16).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .attitude import rotation, rotation_q, sincos  # noqa: F401  (sincos, rotation: re-exported for callers)
from .faults import FLOAT
from .params import S_P, S_Q, S_QW, S_QX, S_QY, S_QZ, S_R, S_ROTOR, S_U, S_V, S_W, S_X, S_Y, S_Z, STATE_DIM

# fastmath without 'nnan'/'ninf': the validity guards below must see NaN and inf.
_FM = {"contract", "arcp", "nsz", "afn"}
_JIT = dict(fastmath=_FM, error_model="numpy", cache=True)

TILE = 16
"""Vehicles per SIMD tile (a multiple of the AVX2/AVX-512 double width)."""

MAX_ADVANCE_RATIO = 0.3
"""Translational lift ``k_h V^2`` is RotorPy's fit for a rotor at low advance ratio ``mu = V / (w R)``; above
``mu = 0.3`` (the usual limit of the quasi-static rotor model, Leishman 2006, ch. 5) it is held at its value
there, ``k_h (0.3 w R)^2``, so it vanishes with the rotor's speed (a stopped rotor makes no lift)."""

# Layout of the true-parameter vector of each vehicle (``QuadParams.as_vector``, ``ParamUncertainty.sample``).
P_MASS, P_JX, P_JY, P_JZ, P_JXZ, P_GAIN = range(6)  # P_GAIN + k: the gain of motor k (rear, front, left, right)
NUM_VEHICLE_PARAMS = P_GAIN + 4
"""Per-vehicle true parameters: ``[m, Jx, Jy, Jz, Ixz, gain_rear, gain_front, gain_left, gain_right]``."""

# The per-tile work buffer, a layout table: each block starts where the previous one ends (its row count in the
# comment); each row holds TILE doubles, one per lane (vehicle).
_X = 0  # state (STATE_DIM rows, params.STATE_NAMES)
_Y = _X + STATE_DIM  # stage state / candidate state (STATE_DIM)
_K1 = _Y + STATE_DIM  # RK4 stage derivatives (STATE_DIM each)
_K2 = _K1 + STATE_DIM
_K3 = _K2 + STATE_DIM
_K4 = _K3 + STATE_DIM
_CMD = _K4 + STATE_DIM  # thrust command [N] from the controller (4)
_VP = _CMD + 4  # true parameters, P_MASS..P_GAIN + 3 (NUM_VEHICLE_PARAMS)
_WC = _VP + NUM_VEHICLE_PARAMS  # rotor speed command [rad/s] for the current substep, after ESC faults and battery (4)
_KAP = _WC + 4  # propeller factor on k_f, k_m and the rotor's aerodynamic coefficients for the substep (4)
_WIND = _KAP + 4  # wind velocity, ground frame [m/s] (3)
_FLT = _WIND + 3  # fault: target effectiveness (4)
_FBT = _FLT + 4  # fault: target bias [N] (4)
_FON = _FBT + 4  # fault: onset time [s] (4)
_FIR = _FON + 4  # fault: 1 / ramp time [1/s] (4)
_FA0 = _FIR + 4  # fault: ramp start fraction (1 for abrupt faults, 0 for incipient) (4)
_FGT = _FA0 + 4  # fault: intermittent gate (4)
_FST = _FGT + 4  # fault: stuck-at-onset pending flag (4)
_ALIVE = _FST + 4  # 1 while the vehicle is simulated, 0 once it crashed (1)
_TB = _ALIVE + 1  # physics-step index at the start of this control step (1)
_STAT = _TB + 1  # crash status code (1)
_FPR = _STAT + 1  # fault: 1 where the fault is a propeller fault (acts on k_f, k_m), 0 where it acts on the command (4)
_FDM = _FPR + 4  # fault: 1 where the fault is a dead motor (``float``), 0 otherwise (4)
_DEAD = _FDM + 4  # 1 where the motor is dead in the current substep (a float fault past its onset) (4)
_VF = _DEAD + 4  # battery: rotor speed command scale V / V_ref (1)
_VCAP = _VF + 1  # battery: maximum rotor speed scale V / V_ref (1)
_THR = _VCAP + 1  # produced thrust of each rotor at the last stage evaluated [N] (4, an output for readouts)
_GE = _THR + 4  # ground-effect factor of each rotor at the last stage evaluated (4)
_RW = _GE + 4  # downwash at each rotor hub, ground-frame z (down) [m/s] (4)
_SF = _RW + 4  # specific force (accelerometer's true reading) at the last stage evaluated, body axes [m/s^2] (3)
_NROWS = _SF + 3

# Indices of the kernel constants vector (see ``make_constants``).
(
    C_PHYSICS_HZ,
    C_L,
    C_KQ,
    C_KF,
    C_TUP,
    C_TDN,
    C_WMAX,
    C_FMAX,
    C_KU,
    C_KV,
    C_KW,
    C_KP,
    C_KQR,
    C_KR,
    C_G,
    C_KD,
    C_KZ,
    C_KH,
    C_CDX,
    C_CDY,
    C_CDZ,
    C_RGE,
    C_MU,
    C_COSTIP,
    C_VCRASH,
    C_JR,
    C_TMAX,
    C_TBRK,
    C_VTL,
) = range(29)  # NUM_CONSTANTS
NUM_CONSTANTS = 29

# Crash status codes (shared with ``core``).
STATUS_OK = 0
STATUS_GROUND = 1
STATUS_TILT = 2
STATUS_ARENA = 3
STATUS_COLLISION = 4
STATUS_DIVERGED = 5
STATUS_TIPOVER = 6
STATUS_NAMES = ("ok", "ground_impact", "tilt_limit", "arena_exit", "collision", "loss_of_control", "tip_over")

DIVERGENCE_BOUND = 1e6
"""A state entry beyond this magnitude (or non-finite) is a numerical divergence: the vehicle is lost."""


def make_constants(
    params,
    physics_hz: float,
    ground_crash_speed: float,
    *,
    aerodynamics: bool = True,
    ground_effect: bool = True,
    ground_friction: float = 0.5,
    tip_over_deg: float = 30.0,
):
    """Constants vector of the kernel from a :class:`~swarm_env.params.QuadParams` (nominal geometry).

    ``aerodynamics=False`` zeroes the rotor drag, inflow, translational lift and body drag coefficients
    (thrust ``k_f w^2`` and the linear drag ``drag_linear`` remain); ``ground_effect=False`` removes the
    Cheeseman-Bennett factor; ``ground_friction`` is the Coulomb coefficient of a landed vehicle; touching
    the ground tilted beyond ``tip_over_deg`` is a tip-over crash. The tilt and rate limits are task rules
    (:class:`~swarm_env.config.Limits`, checked per control step by the simulator), not physics.
    """
    c = np.zeros(NUM_CONSTANTS)
    c[C_PHYSICS_HZ] = physics_hz
    c[C_L] = params.arm_length
    c[C_KQ] = params.yaw_coefficient
    c[C_KF] = params.thrust_coefficient
    c[C_TUP] = 1.0 / params.spin_up_time_constant
    c[C_TDN] = 1.0 / params.spin_down_time_constant
    c[C_WMAX] = params.max_rotor_speed
    c[C_FMAX] = params.max_thrust
    c[C_KU], c[C_KV], c[C_KW] = params.drag_linear
    c[C_KP], c[C_KQR], c[C_KR] = params.drag_angular
    c[C_G] = params.gravity
    if aerodynamics:
        c[C_KD] = params.rotor_drag_coefficient
        c[C_KZ] = params.inflow_coefficient
        c[C_KH] = params.translational_lift_coefficient
        c[C_CDX], c[C_CDY], c[C_CDZ] = params.body_drag
    c[C_RGE] = params.rotor_radius if ground_effect else 0.0
    c[C_MU] = ground_friction
    c[C_COSTIP] = math.cos(math.radians(tip_over_deg))
    c[C_VCRASH] = ground_crash_speed
    c[C_JR] = params.rotor_inertia
    c[C_TMAX] = params.max_motor_torque
    c[C_TBRK] = params.max_brake_torque
    c[C_VTL] = MAX_ADVANCE_RATIO * params.rotor_radius  # tip speed per rad/s times the advance-ratio cap [m]
    return c


@nb.njit(inline="always", **_JIT)
def _rotor(om, ux, uy, uz, ga, ge, kf, kh, kz, vtl):
    """Thrust [N] of a rotor at speed ``om`` with hub air velocity ``(ux, uy, uz)`` (body axes):
    ``ga GE (k_f w^2 + k_h min(ux^2 + uy^2, (mu_max w R)^2) + k_z w uz)``, at least 0."""
    vt = vtl * om
    vh = ux * ux + uy * uy
    vh = vh if vh < vt * vt else vt * vt
    t = ga * ge * (kf * om * om + kh * vh + kz * om * uz)
    return t if t > 0.0 else 0.0


@nb.njit(inline="always", **_JIT)
def _motor_torque(wc, om, q_drag, jr, tup, tdn, tmax, tbrk, live):
    """The ESC's motor torque [N m]: what makes ``om`` follow ``wc`` with the lag ``1/tup`` (up) or ``1/tdn``
    (down) against the drag torque ``q_drag``, within ``[-tbrk, tmax]``; ``live = 0`` (a dead motor): none."""
    tau = jr * (wc - om) * (tup if wc > om else tdn) + q_drag
    lo = -tbrk * live
    hi = tmax * live
    tau = tau if tau > lo else lo
    return tau if tau < hi else hi


@nb.njit(inline="always", **_JIT)
def ground_factor(h, rge):
    """Cheeseman-Bennett factor ``1 / (1 - (R / 4h)^2)`` at rotor height ``h`` (clipped at ``R / 2``, where it is
    4/3); 1 where ``rge = 0`` (off). Also what a controller's nominal model may take for its rotors (the law and
    the rotor radius are known; ``agents.quad_observer``)."""
    hmin = 0.5 * rge + 1e-9
    x = rge / (4.0 * (h if h > hmin else hmin))
    return 1.0 / (1.0 - x * x)


@nb.njit(inline="always", **_JIT)
def rhs(W, so, ko, i, C):
    """Time derivative of one vehicle's 17-state vector, lane ``i`` of a tile work buffer.

    Reads the state rows at ``so`` and the rotor-command, propeller, parameter, wind and downwash rows of lane
    ``i`` of ``W`` (layout in the module's row constants), writes the derivative rows at ``ko`` and, as
    readouts, the four produced thrusts (``_THR``), the ground-effect factors (``_GE``) and the specific force
    (``_SF``). Constants ``C`` (SI, :func:`make_constants`): arm ``L``, yaw coefficient ``kq = k_m / k_f`` [m],
    thrust coefficient ``kf`` [N s^2/rad^2], inverse spin-up/-down time constants ``tup, tdn`` [1/s], rotor
    inertia ``jr`` [kg m^2] and motor torque limit ``tmax`` [N m], extra linear drag ``ku, kv, kw`` [N s/m],
    rotational drag ``kp, kqr, kr`` [N m s/rad], gravity ``g``, rotor drag ``kd`` and inflow ``kz``
    [N s/(rad m)], translational lift ``kh`` [N s^2/m^2], body drag ``cdx, cdy, cdz`` [N s^2/m^2], rotor radius
    for the ground effect ``rge`` [m]. See ``docs/model.md``.
    """
    L = C[C_L]
    kq = C[C_KQ]
    kf = C[C_KF]
    kd = C[C_KD]
    kz = C[C_KZ]
    kh = C[C_KH]
    jr = C[C_JR]
    u = W[(so + S_U) * TILE + i]
    v = W[(so + S_V) * TILE + i]
    w = W[(so + S_W) * TILE + i]
    p = W[(so + S_P) * TILE + i]
    q = W[(so + S_Q) * TILE + i]
    r = W[(so + S_R) * TILE + i]
    qa = W[(so + S_QW) * TILE + i]
    qb = W[(so + S_QX) * TILE + i]
    qc = W[(so + S_QY) * TILE + i]
    qd = W[(so + S_QZ) * TILE + i]
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = rotation_q(qa, qb, qc, qd)
    # air-relative body velocity: V_b - R^T W
    wx = W[_WIND * TILE + i]
    wy = W[(_WIND + 1) * TILE + i]
    wz = W[(_WIND + 2) * TILE + i]
    ua = u - (r11 * wx + r21 * wy + r31 * wz)
    va = v - (r12 * wx + r22 * wy + r32 * wz)
    wa = w - (r13 * wx + r23 * wy + r33 * wz)
    # airspeed of each rotor hub, V_air + omega x r_k - R^T (0, 0, downwash_k) (rear (-L,0), front (L,0),
    # left (0,-L), right (0,L))
    rl = r * L
    ql = q * L
    pl = p * L
    om1 = W[(so + S_ROTOR) * TILE + i]
    om2 = W[(so + S_ROTOR + 1) * TILE + i]
    om3 = W[(so + S_ROTOR + 2) * TILE + i]
    om4 = W[(so + S_ROTOR + 3) * TILE + i]
    om1 = om1 if om1 > 0.0 else 0.0
    om2 = om2 if om2 > 0.0 else 0.0
    om3 = om3 if om3 > 0.0 else 0.0
    om4 = om4 if om4 > 0.0 else 0.0
    d1 = W[_RW * TILE + i]
    d2 = W[(_RW + 1) * TILE + i]
    d3 = W[(_RW + 2) * TILE + i]
    d4 = W[(_RW + 3) * TILE + i]
    u1, v1, w1 = ua - d1 * r31, va - rl - d1 * r32, wa + ql - d1 * r33
    u2, v2, w2 = ua - d2 * r31, va + rl - d2 * r32, wa - ql - d2 * r33
    u3, v3, w3 = ua + rl - d3 * r31, va - d3 * r32, wa - pl - d3 * r33
    u4, v4, w4 = ua - rl - d4 * r31, va - d4 * r32, wa + pl - d4 * r33
    # ground effect at each rotor's height above the ground, -z - r31 x_k - r32 y_k
    z = W[(so + S_Z) * TILE + i]
    rge = C[C_RGE]
    ge1 = ground_factor(-z + r31 * L, rge)
    ge2 = ground_factor(-z - r31 * L, rge)
    ge3 = ground_factor(-z + r32 * L, rge)
    ge4 = ground_factor(-z - r32 * L, rge)
    W[_GE * TILE + i] = ge1
    W[(_GE + 1) * TILE + i] = ge2
    W[(_GE + 2) * TILE + i] = ge3
    W[(_GE + 3) * TILE + i] = ge4
    # rotor thrust (along -z_b): gain * kappa * GE * (kf w^2 + kh V_h^2 + kz w w_air), RotorPy's rotor model
    ka1 = W[_KAP * TILE + i]
    ka2 = W[(_KAP + 1) * TILE + i]
    ka3 = W[(_KAP + 2) * TILE + i]
    ka4 = W[(_KAP + 3) * TILE + i]
    ga1 = W[(_VP + P_GAIN) * TILE + i] * ka1
    ga2 = W[(_VP + P_GAIN + 1) * TILE + i] * ka2
    ga3 = W[(_VP + P_GAIN + 2) * TILE + i] * ka3
    ga4 = W[(_VP + P_GAIN + 3) * TILE + i] * ka4
    vtl = C[C_VTL]
    t1 = _rotor(om1, u1, v1, w1, ga1, ge1, kf, kh, kz, vtl)
    t2 = _rotor(om2, u2, v2, w2, ga2, ge2, kf, kh, kz, vtl)
    t3 = _rotor(om3, u3, v3, w3, ga3, ge3, kf, kh, kz, vtl)
    t4 = _rotor(om4, u4, v4, w4, ga4, ge4, kf, kh, kz, vtl)
    W[_THR * TILE + i] = t1
    W[(_THR + 1) * TILE + i] = t2
    W[(_THR + 2) * TILE + i] = t3
    W[(_THR + 3) * TILE + i] = t4
    # rotor drag (H-force) in the rotor plane, -kappa kd w v_hub
    hx1 = -ka1 * kd * om1 * u1
    hy1 = -ka1 * kd * om1 * v1
    hx2 = -ka2 * kd * om2 * u2
    hy2 = -ka2 * kd * om2 * v2
    hx3 = -ka3 * kd * om3 * u3
    hy3 = -ka3 * kd * om3 * v3
    hx4 = -ka4 * kd * om4 * u4
    hy4 = -ka4 * kd * om4 * v4
    # quadratic body (parasitic) drag plus the optional linear drag, on the CoM airspeed
    vair = np.sqrt(ua * ua + va * va + wa * wa)
    fx = hx1 + hx2 + hx3 + hx4 - (C[C_CDX] * vair + C[C_KU]) * ua
    fy = hy1 + hy2 + hy3 + hy4 - (C[C_CDY] * vair + C[C_KV]) * va
    fz = -(t1 + t2 + t3 + t4) - (C[C_CDZ] * vair + C[C_KW]) * wa
    # the motors: drag torque kq kf w^2 (gain * kappa: a weak motor's rotor turns a weaker propeller too), the
    # ESC's torque and the rotor's acceleration J_r dw/dt = tau_m - drag
    tup = C[C_TUP]
    tdn = C[C_TDN]
    tmax = C[C_TMAX]
    tbrk = C[C_TBRK]
    qd1 = kq * kf * ga1 * om1 * om1
    qd2 = kq * kf * ga2 * om2 * om2
    qd3 = kq * kf * ga3 * om3 * om3
    qd4 = kq * kf * ga4 * om4 * om4
    tm1 = _motor_torque(W[_WC * TILE + i], om1, qd1, jr, tup, tdn, tmax, tbrk, 1.0 - W[_DEAD * TILE + i])
    tm2 = _motor_torque(W[(_WC + 1) * TILE + i], om2, qd2, jr, tup, tdn, tmax, tbrk, 1.0 - W[(_DEAD + 1) * TILE + i])
    tm3 = _motor_torque(W[(_WC + 2) * TILE + i], om3, qd3, jr, tup, tdn, tmax, tbrk, 1.0 - W[(_DEAD + 2) * TILE + i])
    tm4 = _motor_torque(W[(_WC + 3) * TILE + i], om4, qd4, jr, tup, tdn, tmax, tbrk, 1.0 - W[(_DEAD + 3) * TILE + i])
    ijr = 1.0 / jr
    W[(ko + S_ROTOR) * TILE + i] = (tm1 - qd1) * ijr
    W[(ko + S_ROTOR + 1) * TILE + i] = (tm2 - qd2) * ijr
    W[(ko + S_ROTOR + 2) * TILE + i] = (tm3 - qd3) * ijr
    W[(ko + S_ROTOR + 3) * TILE + i] = (tm4 - qd4) * ijr
    # moments: thrust about the arms (params.QuadParams.mixer); about z the motors' reaction torques (rear/front
    # spin CCW seen from above: they push the body's nose right) and the H-forces' yaw moment; the rotors'
    # gyroscopic torque -Omega x h_r with h_r = J_r (w3 + w4 - w1 - w2) e3; rotational drag
    hr = jr * (om3 + om4 - om1 - om2)
    mx = L * (t3 - t4) - hr * q - C[C_KP] * p
    my = L * (t2 - t1) + hr * p - C[C_KQR] * q
    mz = tm1 + tm2 - tm3 - tm4 + L * (hy2 - hy1 + hx3 - hx4) - C[C_KR] * r
    im = 1.0 / W[(_VP + P_MASS) * TILE + i]
    # Eq. 11 with the body-frame forces above (z down: thrust is -z_b); gravity in body axes g R^T e3
    sfx = fx * im
    sfy = fy * im
    sfz = fz * im
    W[_SF * TILE + i] = sfx
    W[(_SF + 1) * TILE + i] = sfy
    W[(_SF + 2) * TILE + i] = sfz
    g = C[C_G]
    W[(ko + S_U) * TILE + i] = v * r - w * q + g * r31 + sfx
    W[(ko + S_V) * TILE + i] = w * p - u * r + g * r32 + sfy
    W[(ko + S_W) * TILE + i] = u * q - v * p + g * r33 + sfz
    W[(ko + S_X) * TILE + i] = r11 * u + r12 * v + r13 * w
    W[(ko + S_Y) * TILE + i] = r21 * u + r22 * v + r23 * w
    W[(ko + S_Z) * TILE + i] = r31 * u + r32 * v + r33 * w
    # quaternion kinematics dq/dt = q (0, Omega) / 2
    W[(ko + S_QW) * TILE + i] = -0.5 * (qb * p + qc * q + qd * r)
    W[(ko + S_QX) * TILE + i] = 0.5 * (qa * p + qc * r - qd * q)
    W[(ko + S_QY) * TILE + i] = 0.5 * (qa * q - qb * r + qd * p)
    W[(ko + S_QZ) * TILE + i] = 0.5 * (qa * r + qb * q - qc * p)
    # Eq. 15 (with the dq sign of the Euler equations; see docs/deviations.md)
    jx = W[(_VP + P_JX) * TILE + i]
    jy = W[(_VP + P_JY) * TILE + i]
    jz = W[(_VP + P_JZ) * TILE + i]
    jxz = W[(_VP + P_JXZ) * TILE + i]
    igam = 1.0 / (jx * jz - jxz * jxz)
    s = jx - jy + jz
    W[(ko + S_P) * TILE + i] = (jz * mx + jxz * mz + jxz * s * p * q - (jz * (jz - jy) + jxz * jxz) * q * r) * igam
    W[(ko + S_Q) * TILE + i] = (my - (jx - jz) * p * r - jxz * (p * p - r * r)) / jy
    W[(ko + S_R) * TILE + i] = (jxz * mx + jx * mz + (jx * (jx - jy) + jxz * jxz) * p * q - jxz * s * q * r) * igam


@nb.njit(inline="always", **_JIT)
def _stage(W, so, ko, C):
    """One RK4 stage over a tile: derivative of the state rows at ``so`` written to rows at ``ko``."""
    for i in range(TILE):
        rhs(W, so, ko, i, C)


@nb.njit(inline="always", **_JIT)
def rotor_command(cmd, lam, bias, prop, kf, fmax, wmax, vf, vcap):
    """Rotor speed command [rad/s] and propeller factor of one motor under its current fault state.

    The ESC turns the thrust command ``cmd`` [N] into a speed command ``sqrt(F_c / k_f)`` (a calibrated
    thrust curve). An ESC/motor fault (``prop == 0``) acts on the command: ``F_c = clip(lam cmd + bias, 0,
    F_max)``; a propeller fault (``prop == 1``) leaves the command alone and returns ``kappa = lam`` to scale
    the rotor's ``k_f``, ``k_m`` and aerodynamic coefficients. The battery scales the command by ``vf`` and
    caps it at ``vcap * w_max`` (``docs/model.md``). Returns ``(w_cmd, kappa)``.
    """
    kap = 1.0 + prop * (lam - 1.0)
    fc = (lam + prop * (1.0 - lam)) * cmd + (1.0 - prop) * bias
    fc = fc if fc > 0.0 else 0.0
    fc = fc if fc < fmax else fmax
    wc = np.sqrt(fc / kf) * vf
    cap = wmax * vcap
    return (wc if wc < cap else cap), kap


@nb.njit(inline="always", **_JIT)
def _evaluate_faults(W, sub, hz, kf, fmax, wmax):
    """Rotor speed commands and propeller factors of every motor for one substep, at time (t0 + sub) / hz.

    A stuck fault freezes the motor's command at its value when the fault starts: the first substep at or
    after onset captures the command into the bias and clears the pending flag.
    """
    for k in range(4):
        for i in range(TILE):
            t = (W[_TB * TILE + i] + sub) / hz
            on = W[(_FON + k) * TILE + i]
            act = t >= on
            cap = act and W[(_FST + k) * TILE + i] > 0.5
            cmd = W[(_CMD + k) * TILE + i]
            W[(_FBT + k) * TILE + i] = cmd if cap else W[(_FBT + k) * TILE + i]
            W[(_FLT + k) * TILE + i] = 0.0 if cap else W[(_FLT + k) * TILE + i]
            W[(_FST + k) * TILE + i] = 0.0 if cap else W[(_FST + k) * TILE + i]
            frac = min(1.0, (t - on) * W[(_FIR + k) * TILE + i] + W[(_FA0 + k) * TILE + i])
            a = frac * W[(_FGT + k) * TILE + i] if act else 0.0
            lam = 1.0 + (W[(_FLT + k) * TILE + i] - 1.0) * a
            bia = W[(_FBT + k) * TILE + i] * a
            wc, kap = rotor_command(
                cmd, lam, bia, W[(_FPR + k) * TILE + i], kf, fmax, wmax, W[_VF * TILE + i], W[_VCAP * TILE + i]
            )
            W[(_WC + k) * TILE + i] = wc
            W[(_KAP + k) * TILE + i] = kap
            W[(_DEAD + k) * TILE + i] = 1.0 if (act and W[(_FDM + k) * TILE + i] > 0.5) else 0.0


@nb.njit(**_JIT)
def _commit(W, C):
    """Accept the candidate state rows ``_Y`` of each live vehicle after checking it.

    The quaternion is renormalised. A non-finite or diverged candidate (an entry beyond
    :data:`DIVERGENCE_BOUND`) is rejected, the last valid state kept and the vehicle marked lost (loss of
    control); the tilt and rate limits are task rules checked per control step by the simulator. Ground contact
    (z > 0, i.e. below the ground) clamps the vehicle to the ground and removes its downward velocity; touching
    down faster than ``ground_crash_speed`` is a ground impact, touching down tilted beyond the tip-over angle a
    tip-over. While the ground carries weight (thrust below weight), Coulomb friction ``mu N`` brakes the
    horizontal velocity.
    """
    vcrash = C[C_VCRASH]
    mu = C[C_MU]
    costip = C[C_COSTIP]
    kf = C[C_KF]
    g = C[C_G]
    dt = 1.0 / C[C_PHYSICS_HZ]
    for i in range(TILE):
        if W[_ALIVE * TILE + i] < 0.5:
            continue
        ok = True
        for j in range(STATE_DIM):
            if not (abs(W[(_Y + j) * TILE + i]) < DIVERGENCE_BOUND):
                ok = False
        qa = W[(_Y + S_QW) * TILE + i]
        qb = W[(_Y + S_QX) * TILE + i]
        qc = W[(_Y + S_QY) * TILE + i]
        qd = W[(_Y + S_QZ) * TILE + i]
        qn = qa * qa + qb * qb + qc * qc + qd * qd
        if not (qn > 1e-12):
            ok = False
        if not ok:
            W[_ALIVE * TILE + i] = 0.0
            W[_STAT * TILE + i] = STATUS_DIVERGED
            continue
        qs = 1.0 / np.sqrt(qn)
        W[(_Y + S_QW) * TILE + i] = qa * qs
        W[(_Y + S_QX) * TILE + i] = qb * qs
        W[(_Y + S_QY) * TILE + i] = qc * qs
        W[(_Y + S_QZ) * TILE + i] = qd * qs
        if W[(_Y + S_Z) * TILE + i] > 0.0:
            # below the ground: vertical ground-frame speed from the body velocity
            r11, r12, r13, r21, r22, r23, r31, r32, r33 = rotation_q(qa, qb, qc, qd)
            u = W[(_Y + S_U) * TILE + i]
            v = W[(_Y + S_V) * TILE + i]
            w = W[(_Y + S_W) * TILE + i]
            vxg = r11 * u + r12 * v + r13 * w
            vyg = r21 * u + r22 * v + r23 * w
            vzg = r31 * u + r32 * v + r33 * w
            W[(_Y + S_Z) * TILE + i] = 0.0
            if vzg > vcrash:
                W[_ALIVE * TILE + i] = 0.0
                W[_STAT * TILE + i] = STATUS_GROUND
            elif r33 < costip:
                W[_ALIVE * TILE + i] = 0.0
                W[_STAT * TILE + i] = STATUS_TIPOVER
            vzg = min(vzg, 0.0)
            # normal force per unit mass: weight minus the thrust's vertical part (rotor thrust k_f w^2 in ground
            # effect; the aerodynamic terms are small at touchdown speeds)
            thrust = 0.0
            for k in range(4):
                om = W[(_Y + S_ROTOR + k) * TILE + i]
                gk = W[(_VP + P_GAIN + k) * TILE + i] * W[(_KAP + k) * TILE + i] * W[(_GE + k) * TILE + i]
                thrust += gk * kf * om * om
            normal = g - thrust * r33 / W[(_VP + P_MASS) * TILE + i]
            vh = np.sqrt(vxg * vxg + vyg * vyg)
            if normal > 0.0 and vh > 0.0:
                scale = max(0.0, 1.0 - mu * normal * dt / vh)
                vxg *= scale
                vyg *= scale
            # back to the body frame: V_b = R^T V_g
            W[(_Y + S_U) * TILE + i] = r11 * vxg + r21 * vyg + r31 * vzg
            W[(_Y + S_V) * TILE + i] = r12 * vxg + r22 * vyg + r32 * vzg
            W[(_Y + S_W) * TILE + i] = r13 * vxg + r23 * vyg + r33 * vzg
        for j in range(STATE_DIM):
            W[(_X + j) * TILE + i] = W[(_Y + j) * TILE + i]


@nb.njit(**_JIT)
def _run_tile(lo, hi, v, f, C, nsub, W):
    """The vehicles ``lo..hi-1`` of :func:`physics_serial` in the work buffer ``W``: load, integrate, store."""
    n = hi - lo
    # bound once (binding an array costs a reference-count update)
    state, cmd, vparams, wind, rotor_wind, env_of, step_base, alive, status, vfac, thrust_out, sf_out, ground = v
    f_kind, f_lam, f_bias, f_onset, f_invramp, f_a0, f_gate, f_stuck, _, _, _, f_prop = f  # a flat FaultArrays
    # load (padding lanes copy the tile's first vehicle so they follow a valid trajectory)
    for i in range(TILE):
        b = lo + i if i < n else lo
        e = env_of[b]
        for j in range(STATE_DIM):
            W[(_X + j) * TILE + i] = state[b, j]
        for k in range(4):
            W[(_CMD + k) * TILE + i] = cmd[b, k]
            W[(_FLT + k) * TILE + i] = f_lam[b, k]
            W[(_FBT + k) * TILE + i] = f_bias[b, k]
            W[(_FON + k) * TILE + i] = f_onset[b, k]
            W[(_FIR + k) * TILE + i] = f_invramp[b, k]
            W[(_FA0 + k) * TILE + i] = f_a0[b, k]
            W[(_FGT + k) * TILE + i] = f_gate[b, k]
            W[(_FST + k) * TILE + i] = f_stuck[b, k]
            W[(_FPR + k) * TILE + i] = f_prop[b, k]
            W[(_FDM + k) * TILE + i] = 1.0 if f_kind[b, k] == FLOAT else 0.0
            W[(_RW + k) * TILE + i] = rotor_wind[b, k]
        for j in range(NUM_VEHICLE_PARAMS):
            W[(_VP + j) * TILE + i] = vparams[b, j]
        for j in range(3):
            W[(_WIND + j) * TILE + i] = wind[b, j]
        W[_VF * TILE + i] = vfac[b, 0]
        W[_VCAP * TILE + i] = vfac[b, 1]
        # a ground robot's lane idles (its own kernel moves it: swarm_env.ground.ground_physics)
        W[_ALIVE * TILE + i] = 1.0 if alive[b] and not ground[b] else 0.0
        W[_TB * TILE + i] = step_base[e]
        W[_STAT * TILE + i] = status[b]
    hz = C[C_PHYSICS_HZ]
    kf = C[C_KF]
    fmax = C[C_FMAX]
    wmax = C[C_WMAX]
    dt = 1.0 / hz
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for sub in range(nsub):
        _evaluate_faults(W, sub, hz, kf, fmax, wmax)
        _stage(W, _X, _K1, C)
        for i in range(STATE_DIM * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + h2 * W[_K1 * TILE + i]
        _stage(W, _Y, _K2, C)
        for i in range(STATE_DIM * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + h2 * W[_K2 * TILE + i]
        _stage(W, _Y, _K3, C)
        for i in range(STATE_DIM * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + dt * W[_K3 * TILE + i]
        _stage(W, _Y, _K4, C)
        for i in range(STATE_DIM * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + h6 * (
                W[_K1 * TILE + i] + 2.0 * W[_K2 * TILE + i] + 2.0 * W[_K3 * TILE + i] + W[_K4 * TILE + i]
            )
        _commit(W, C)
    # store back the real lanes
    for i in range(n):
        b = lo + i
        if ground[b]:
            continue
        for j in range(STATE_DIM):
            state[b, j] = W[(_X + j) * TILE + i]
        for k in range(4):
            f_lam[b, k] = W[(_FLT + k) * TILE + i]
            f_bias[b, k] = W[(_FBT + k) * TILE + i]
            f_stuck[b, k] = W[(_FST + k) * TILE + i]
            thrust_out[b, k] = W[(_THR + k) * TILE + i]
        for j in range(3):
            sf_out[b, j] = W[(_SF + j) * TILE + i]
        alive[b] = W[_ALIVE * TILE + i] > 0.5
        status[b] = np.int8(W[_STAT * TILE + i])


class VehicleArrays(NamedTuple):
    """The per-vehicle arrays the physics kernel reads and writes (B vehicles, E envs; a named tuple: one argument
    of :func:`physics_serial`)."""

    state: np.ndarray
    """(B, STATE_DIM) in/out."""
    cmd: np.ndarray
    """(B, 4) thrust commands [N], held over the control step."""
    vparams: np.ndarray
    """(B, NUM_VEHICLE_PARAMS) true parameters."""
    wind: np.ndarray
    """(B, 3) ground frame [m/s]."""
    rotor_wind: np.ndarray
    """(B, 4) downwash of the vehicles above at each rotor hub, ground-frame z (down) [m/s]."""
    env_of: np.ndarray
    """(B,) env index of each vehicle."""
    step_base: np.ndarray
    """(E,) physics-step index at the start of the control step (time = (step_base + substep) / physics_hz)."""
    alive: np.ndarray
    """(B,) bool in/out."""
    status: np.ndarray
    """(B,) int8 in/out."""
    vfac: np.ndarray
    """(B, 2) battery speed-command scale and maximum-speed scale (1 without a battery)."""
    thrust: np.ndarray
    """(B, 4) out: each rotor's thrust [N] at the last RK4 stage of the step."""
    specific_force: np.ndarray
    """(B, 3) out: the specific force (non-gravitational force per unit mass, body axes) [m/s^2] at the last RK4
    stage of the step (an accelerometer's true reading in flight)."""
    ground: np.ndarray
    """(B,) bool: ground robots (``SimConfig.followers``), which this kernel leaves alone."""


@nb.njit(**_JIT)
def physics_serial(v, f, C, nsub):
    """Advance every vehicle by ``nsub`` RK4 substeps of ``1 / C[C_PHYSICS_HZ]`` seconds (one thread).

    ``v``: the :class:`VehicleArrays`; ``f``: the flat (B, 4) :class:`~swarm_env.fault_arrays.FaultArrays`
    (target effectiveness and bias in/out: stuck faults capture; the stuck-pending flag in/out).
    """
    W = np.empty(_NROWS * TILE)
    B = v.state.shape[0]
    for lo in range(0, B, TILE):
        _run_tile(lo, min(B, lo + TILE), v, f, C, nsub, W)


@nb.njit(parallel=True, **_JIT)
def physics_parallel(v, f, C, nsub):
    """Same as :func:`physics_serial`, tiles spread over numba's threads (bit-identical results)."""
    B = v.state.shape[0]
    ntiles = (B + TILE - 1) // TILE
    for t in nb.prange(ntiles):
        W = np.empty(_NROWS * TILE)
        lo = t * TILE
        _run_tile(lo, min(B, lo + TILE), v, f, C, nsub, W)


@nb.njit(**_JIT)
def _single(s, cmd, lam, bias, prop, dead, vp, wind, rotor_wind, vfac, C, out, thrust, sf):
    """Derivative ``out`` (17,), produced thrusts ``thrust`` (4,) and specific force ``sf`` (3,) of one vehicle
    (lane 0 of a work buffer)."""
    W = np.zeros(_NROWS * TILE)
    for j in range(STATE_DIM):
        W[(_X + j) * TILE] = s[j]
    for j in range(NUM_VEHICLE_PARAMS):
        W[(_VP + j) * TILE] = vp[j]
    for j in range(3):
        W[(_WIND + j) * TILE] = wind[j]
    for k in range(4):
        W[(_CMD + k) * TILE] = cmd[k]
        W[(_RW + k) * TILE] = rotor_wind[k]
        W[(_DEAD + k) * TILE] = dead[k]
        wc, kap = rotor_command(cmd[k], lam[k], bias[k], prop[k], C[C_KF], C[C_FMAX], C[C_WMAX], vfac[0], vfac[1])
        W[(_WC + k) * TILE] = wc
        W[(_KAP + k) * TILE] = kap
    rhs(W, _X, _K1, 0, C)
    for j in range(STATE_DIM):
        out[j] = W[(_K1 + j) * TILE]
    for k in range(4):
        thrust[k] = W[(_THR + k) * TILE]
    for j in range(3):
        sf[j] = W[(_SF + j) * TILE]


@nb.njit(**_JIT)
def rotor_readouts(rows, state, cmd, vparams, wind, rotor_wind, lam, bias, prop, dead, vfac, C, thrust, sf):
    """Produced thrust [N] of every rotor (k, 4) and specific force (k, 3) of the vehicles ``rows`` (k,) of the
    (B, ...) arrays (readouts for ``SwarmSim``)."""
    d = np.empty(STATE_DIM)
    for k in range(rows.size):
        b = rows[k]
        _single(
            state[b],
            cmd[b],
            lam[b],
            bias[b],
            prop[b],
            dead[b],
            vparams[b],
            wind[b],
            rotor_wind[b],
            vfac[b],
            C,
            d,
            thrust[k],
            sf[k],
        )


def derivative(
    state,
    cmd,
    params,
    *,
    lam=None,
    bias=None,
    prop=None,
    dead=None,
    vparams=None,
    wind=None,
    rotor_wind=None,
    speed_factors=None,
    constants=None,
    return_thrust=False,
    return_specific_force=False,
):
    """Time derivative (17,) of one vehicle's state, the same function the kernel integrates.

    Args:
        state: (17,) state, see ``STATE_NAMES`` (the attitude quaternion in entries 6-9, rotor speeds [rad/s] in
            13-16).
        cmd: (4,) thrust commands [N] (turned into rotor speed commands as by the ESC).
        params: :class:`~swarm_env.params.QuadParams` (geometry, rotor and aerodynamic coefficients, gravity;
            and the true mass and inertia unless ``vparams`` is given).
        lam, bias: (4,) fault effectiveness and bias [N] (on the command, or on the propeller where ``prop``
            is 1); healthy by default.
        prop: (4,) 1 where the fault is a propeller fault; zeros by default.
        dead: (4,) 1 where the motor is dead (a ``float`` fault: no motor torque); zeros by default.
        vparams: (9,) true parameters ``[m, Jx, Jy, Jz, Ixz, gains x4]``; ``params.as_vector()`` by default.
        wind: (3,) ground-frame wind [m/s]; zero by default.
        rotor_wind: (4,) downwash at each rotor hub, ground-frame z (down) [m/s]; zero by default.
        speed_factors: (2,) battery command scale and maximum-speed scale; ``(1, 1)`` by default.
        constants: a :func:`make_constants` vector (to switch effects off); from ``params`` by default.
        return_thrust: also return the (4,) produced rotor thrusts [N].
        return_specific_force: also return the (3,) specific force [m/s^2] (body axes).

    Returns:
        the derivative, followed by the thrusts and the specific force where asked for (a tuple then).
    """
    C = make_constants(params, 1.0, 1.0) if constants is None else np.asarray(constants, dtype=float)
    lam = np.ones(4) if lam is None else np.asarray(lam, dtype=float)
    bias = np.zeros(4) if bias is None else np.asarray(bias, dtype=float)
    prop = np.zeros(4) if prop is None else np.asarray(prop, dtype=float)
    dead = np.zeros(4) if dead is None else np.asarray(dead, dtype=float)
    vp = params.as_vector() if vparams is None else np.asarray(vparams, dtype=float)
    wind = np.zeros(3) if wind is None else np.asarray(wind, dtype=float)
    rw = np.zeros(4) if rotor_wind is None else np.asarray(rotor_wind, dtype=float)
    vf = np.ones(2) if speed_factors is None else np.asarray(speed_factors, dtype=float)
    out = np.empty(STATE_DIM)
    thrust = np.empty(4)
    sf = np.empty(3)
    s = np.asarray(state, dtype=float)
    _single(s, np.asarray(cmd, dtype=float), lam, bias, prop, dead, vp, wind, rw, vf, C, out, thrust, sf)
    extra = ((thrust,) if return_thrust else ()) + ((sf,) if return_specific_force else ())
    return (out, *extra) if extra else out
