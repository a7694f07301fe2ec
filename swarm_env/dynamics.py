"""Batched 6-DOF quadrotor dynamics and the RK4 physics kernel (numba).

The right-hand side is the paper's nonlinear model, written once in :func:`rhs` and used by both the
batched kernel and the single-vehicle :func:`derivative` that tests and linearisation call:

* translational dynamics in the body frame, Eq. 11 (with the sign of Eq. 10 for ``dv``, see
  ``docs/deviations.md``): ``du = v r - w q - g sin(theta) + F_xb/m`` etc.;
* rotational dynamics with the product of inertia ``Ixz``, Eq. 15 (gyroscopic ``omega x J omega``
  terms included; Eq. 15's ``dq`` sign slip corrected);
* Euler kinematics, Eq. 16; position kinematics ``d(x,y,z)/dt = R(phi,theta,psi) [u,v,w]``;
* first-order motor lag ``dF/dt = omega_m (F_cmd - F)``;
* actuator faults on the produced thrust ``F_eff = max(0, lambda * gain * F + b)`` (see ``faults.py``);
* linear drag on the air-relative body velocity and rotational drag.

Layout and speed: vehicles are processed in tiles of :data:`TILE`. Each tile is copied into a flat
work buffer whose row offsets are compile-time constants, so LLVM can prove that the rows do not alias
and vectorise every loop across the tile (SIMD over vehicles). Trigonometric functions use
:func:`sincos`, a branch-free fdlibm-style polynomial, because numba's pip build has no vector math
library (SVML) and a scalar ``libm`` call would stop the vectoriser. A tile is padded with copies of
its first vehicle, so every vehicle takes the same instruction path whatever its batch position:
batched and unbatched runs are bit-identical.

State per vehicle: see :data:`swarm_env.params.STATE_NAMES` (16 entries).
"""

from __future__ import annotations

import numba as nb
import numpy as np

# fastmath without 'nnan'/'ninf': the validity guards below must see NaN and inf.
_FM = {"contract", "arcp", "nsz", "afn"}
_JIT = dict(fastmath=_FM, error_model="numpy", cache=True)

TILE = 16
"""Vehicles per SIMD tile (a multiple of the AVX2/AVX-512 double width)."""

# Row offsets of the per-tile work buffer (each row holds TILE doubles).
_X = 0  # state (16 rows)
_Y = 16  # stage state / candidate state (16)
_K1 = 32  # RK4 stage derivatives (16 each)
_K2 = 48
_K3 = 64
_K4 = 80
_CMD = 96  # motor thrust command [N] (4)
_VP = 100  # true parameters m, Jx, Jy, Jz, Ixz, gain1..4 (9)
_LAM = 109  # effective fault effectiveness for the current substep (4)
_BIA = 113  # effective fault bias [N] for the current substep (4)
_WIND = 117  # wind velocity, ground frame [m/s] (3)
_FLT = 120  # fault: target effectiveness (4)
_FBT = 124  # fault: target bias [N] (4)
_FON = 128  # fault: onset time [s] (4)
_FIR = 132  # fault: 1 / ramp time [1/s] (4)
_FA0 = 136  # fault: ramp start fraction (1 for abrupt faults, 0 for incipient) (4)
_FGT = 140  # fault: intermittent gate (4)
_FST = 144  # fault: stuck-at-onset pending flag (4)
_ALIVE = 148  # 1 while the vehicle is simulated, 0 once it crashed (1)
_TB = 149  # physics-step index at the start of this control step (1)
_STAT = 150  # crash status code (1)
_NROWS = 151

NUM_VEHICLE_PARAMS = 9
"""Per-vehicle true parameters: ``[m, Jx, Jy, Jz, Ixz, gain_rear, gain_front, gain_left, gain_right]``."""

# Indices of the kernel constants vector (see ``make_constants``).
C_PHYSICS_HZ, C_L, C_KQ, C_WM, C_KU, C_KV, C_KW, C_KP, C_KQR, C_KR, C_G, C_VCRASH, C_RATEMAX, C_PITCHMAX = range(14)
NUM_CONSTANTS = 14

# Crash status codes (shared with ``core``).
STATUS_OK = 0
STATUS_GROUND = 1
STATUS_TILT = 2
STATUS_ARENA = 3
STATUS_COLLISION = 4
STATUS_DIVERGED = 5
STATUS_NAMES = ("ok", "ground_impact", "tilt_limit", "arena_exit", "collision", "loss_of_control")

_TWO_OVER_PI = 0.6366197723675814
_PIO2_HI = 1.5707963267341256e00
_PIO2_LO = 6.0771005065061922e-11


def make_constants(params, physics_hz: float, ground_crash_speed: float, rate_max: float, pitch_max: float):
    """Constants vector of the kernel from a :class:`~swarm_env.params.QuadParams` (nominal geometry)."""
    c = np.zeros(NUM_CONSTANTS)
    c[C_PHYSICS_HZ] = physics_hz
    c[C_L] = params.arm_length
    c[C_KQ] = params.yaw_coefficient
    c[C_WM] = params.motor_bandwidth
    c[C_KU], c[C_KV], c[C_KW] = params.drag_linear
    c[C_KP], c[C_KQR], c[C_KR] = params.drag_angular
    c[C_G] = params.gravity
    c[C_VCRASH] = ground_crash_speed
    c[C_RATEMAX] = rate_max
    c[C_PITCHMAX] = pitch_max
    return c


@nb.njit(inline="always", **_JIT)
def sincos(x):
    """``(sin(x), cos(x))`` to about 1 ulp for |x| < 1e5, branch-free (vectorisable).

    Cody-Waite reduction by pi/2 and the fdlibm ``__kernel_sin``/``__kernel_cos`` minimax polynomials
    on [-pi/4, pi/4]; the quadrant is applied with selects instead of branches.
    """
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - k * _PIO2_HI) - k * _PIO2_LO
    z = r * r
    s = r + r * z * (
        -1.66666666666666324348e-01
        + z
        * (
            8.33333333332248946124e-03
            + z
            * (
                -1.98412698298579493134e-04
                + z * (2.75573137070700676789e-06 + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10))
            )
        )
    )
    c = (
        1.0
        - 0.5 * z
        + z
        * z
        * (
            4.16666666666666019037e-02
            + z
            * (
                -1.38888888888741095749e-03
                + z
                * (
                    2.48015872894767294178e-05
                    + z
                    * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09 + z * -1.13596475577881948265e-11))
                )
            )
        )
    )
    q = k - 4.0 * np.floor(k * 0.25)
    swap = (q == 1.0) or (q == 3.0)
    sn = c if swap else s
    cs = s if swap else c
    sn = -sn if q >= 2.0 else sn
    cs = -cs if (q == 1.0 or q == 2.0) else cs
    return sn, cs


@nb.njit(inline="always", **_JIT)
def rotation_from_sincos(sph, cph, sth, cth, sps, cps):
    """Elements ``(r11, r12, r13, r21, r22, r23, r31, r32, r33)`` of the body -> ground rotation
    ``R = Rz(psi) Ry(theta) Rx(phi)`` (Z-Y-X Euler angles, Eq. 16's convention) from the angles' sines and
    cosines."""
    return (
        cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps,
        cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps,
        -sth, sph * cth, cph * cth,
    )  # fmt: skip


@nb.njit(inline="always", **_JIT)
def rotation(phi, theta, psi):
    """:func:`rotation_from_sincos` of the Euler angles ``(phi, theta, psi)`` [rad]."""
    sph, cph = sincos(phi)
    sth, cth = sincos(theta)
    sps, cps = sincos(psi)
    return rotation_from_sincos(sph, cph, sth, cth, sps, cps)


@nb.njit(inline="always", **_JIT)
def rhs(W, so, ko, i, L, kq, wm, ku, kv, kw, kp, kqr, kr, g):
    """Time derivative of one vehicle's 16-state vector, lane ``i`` of a tile work buffer.

    Reads the state rows at ``so`` and the command, fault, parameter and wind rows of lane ``i`` of
    ``W`` (layout in the module's row constants) and writes the derivative rows at ``ko``.
    Constants (SI): arm ``L``, yaw coefficient ``kq``, motor bandwidth ``wm``, linear drag
    ``ku, kv, kw`` [N s/m], rotational drag ``kp, kqr, kr`` [N m s/rad], gravity ``g``.
    """
    u = W[(so + 3) * TILE + i]
    v = W[(so + 4) * TILE + i]
    w = W[(so + 5) * TILE + i]
    p = W[(so + 9) * TILE + i]
    q = W[(so + 10) * TILE + i]
    r = W[(so + 11) * TILE + i]
    sph, cph = sincos(W[(so + 6) * TILE + i])
    sth, cth = sincos(W[(so + 7) * TILE + i])
    sps, cps = sincos(W[(so + 8) * TILE + i])
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = rotation_from_sincos(sph, cph, sth, cth, sps, cps)
    # produced thrust of each motor after faults, F_eff = max(0, lambda * gain * F + b)
    e1 = W[_LAM * TILE + i] * W[(_VP + 5) * TILE + i] * W[(so + 12) * TILE + i] + W[_BIA * TILE + i]
    e2 = W[(_LAM + 1) * TILE + i] * W[(_VP + 6) * TILE + i] * W[(so + 13) * TILE + i] + W[(_BIA + 1) * TILE + i]
    e3 = W[(_LAM + 2) * TILE + i] * W[(_VP + 7) * TILE + i] * W[(so + 14) * TILE + i] + W[(_BIA + 2) * TILE + i]
    e4 = W[(_LAM + 3) * TILE + i] * W[(_VP + 8) * TILE + i] * W[(so + 15) * TILE + i] + W[(_BIA + 3) * TILE + i]
    e1 = e1 if e1 > 0.0 else 0.0
    e2 = e2 if e2 > 0.0 else 0.0
    e3 = e3 if e3 > 0.0 else 0.0
    e4 = e4 if e4 > 0.0 else 0.0
    thrust = e1 + e2 + e3 + e4
    # mixer (params.QuadParams.mixer) plus rotational drag
    mx = L * (e3 - e4) - kp * p
    my = L * (e2 - e1) - kqr * q
    mz = kq * (e1 + e2 - e3 - e4) - kr * r
    # air-relative body velocity: V_b - R^T W
    wx = W[_WIND * TILE + i]
    wy = W[(_WIND + 1) * TILE + i]
    wz = W[(_WIND + 2) * TILE + i]
    ua = u - (r11 * wx + r21 * wy + r31 * wz)
    va = v - (r12 * wx + r22 * wy + r32 * wz)
    wa = w - (r13 * wx + r23 * wy + r33 * wz)
    im = 1.0 / W[_VP * TILE + i]
    # Eq. 11 with F_xb = -ku ua, F_yb = -kv va, F_zb = -T - kw wa
    W[(ko + 3) * TILE + i] = v * r - w * q - g * sth - ku * ua * im
    W[(ko + 4) * TILE + i] = w * p - u * r + g * sph * cth - kv * va * im
    W[(ko + 5) * TILE + i] = u * q - v * p + g * cph * cth - (thrust + kw * wa) * im
    W[(ko + 0) * TILE + i] = r11 * u + r12 * v + r13 * w
    W[(ko + 1) * TILE + i] = r21 * u + r22 * v + r23 * w
    W[(ko + 2) * TILE + i] = r31 * u + r32 * v + r33 * w
    # Eq. 16
    ic = 1.0 / cth
    a = q * sph + r * cph
    W[(ko + 6) * TILE + i] = p + a * sth * ic
    W[(ko + 7) * TILE + i] = q * cph - r * sph
    W[(ko + 8) * TILE + i] = a * ic
    # Eq. 15 (with the dq sign of the Euler equations; see docs/deviations.md)
    jx = W[(_VP + 1) * TILE + i]
    jy = W[(_VP + 2) * TILE + i]
    jz = W[(_VP + 3) * TILE + i]
    jxz = W[(_VP + 4) * TILE + i]
    igam = 1.0 / (jx * jz - jxz * jxz)
    s = jx - jy + jz
    W[(ko + 9) * TILE + i] = (jz * mx + jxz * mz + jxz * s * p * q - (jz * (jz - jy) + jxz * jxz) * q * r) * igam
    W[(ko + 10) * TILE + i] = (my - (jx - jz) * p * r - jxz * (p * p - r * r)) / jy
    W[(ko + 11) * TILE + i] = (jxz * mx + jx * mz + (jx * (jx - jy) + jxz * jxz) * p * q - jxz * s * q * r) * igam
    # motor lag
    for k in range(4):
        W[(ko + 12 + k) * TILE + i] = wm * (W[(_CMD + k) * TILE + i] - W[(so + 12 + k) * TILE + i])


@nb.njit(inline="always", **_JIT)
def _stage(W, so, ko, C):
    """One RK4 stage over a tile: derivative of the state rows at ``so`` written to rows at ``ko``."""
    L = C[C_L]
    kq = C[C_KQ]
    wm = C[C_WM]
    ku = C[C_KU]
    kv = C[C_KV]
    kw = C[C_KW]
    kp = C[C_KP]
    kqr = C[C_KQR]
    kr = C[C_KR]
    g = C[C_G]
    for i in range(TILE):
        rhs(W, so, ko, i, L, kq, wm, ku, kv, kw, kp, kqr, kr, g)


@nb.njit(inline="always", **_JIT)
def _evaluate_faults(W, sub, hz):
    """Effective (lambda, b) of every motor for one substep, at time (t0 + sub) / hz.

    A stuck fault freezes the produced thrust at its value when the fault starts: the first substep
    at or after onset captures ``gain * F`` into the bias and clears the pending flag.
    """
    for k in range(4):
        for i in range(TILE):
            t = (W[_TB * TILE + i] + sub) / hz
            on = W[(_FON + k) * TILE + i]
            act = t >= on
            cap = act and W[(_FST + k) * TILE + i] > 0.5
            prod = W[(_VP + 5 + k) * TILE + i] * W[(_X + 12 + k) * TILE + i]
            W[(_FBT + k) * TILE + i] = prod if cap else W[(_FBT + k) * TILE + i]
            W[(_FLT + k) * TILE + i] = 0.0 if cap else W[(_FLT + k) * TILE + i]
            W[(_FST + k) * TILE + i] = 0.0 if cap else W[(_FST + k) * TILE + i]
            frac = min(1.0, (t - on) * W[(_FIR + k) * TILE + i] + W[(_FA0 + k) * TILE + i])
            a = frac * W[(_FGT + k) * TILE + i] if act else 0.0
            W[(_LAM + k) * TILE + i] = 1.0 + (W[(_FLT + k) * TILE + i] - 1.0) * a
            W[(_BIA + k) * TILE + i] = W[(_FBT + k) * TILE + i] * a


@nb.njit(**_JIT)
def _commit(W, C):
    """Accept the candidate state rows ``_Y`` of each live vehicle after checking it.

    Guards instead of numerical blow-up: a non-finite or runaway candidate (rates over ``rate_max``,
    pitch beyond ``pitch_max`` where Eq. 16 becomes singular) is rejected, the last valid state is kept
    and the vehicle is marked crashed. Ground contact (z > 0, i.e. below the ground) clamps the
    vehicle to the ground and removes its downward velocity; touching down faster than
    ``ground_crash_speed`` is a crash.
    """
    rate_max = C[C_RATEMAX]
    pitch_max = C[C_PITCHMAX]
    vcrash = C[C_VCRASH]
    for i in range(TILE):
        if W[_ALIVE * TILE + i] < 0.5:
            continue
        ok = True
        for j in range(16):
            if not (abs(W[(_Y + j) * TILE + i]) < 1e6):
                ok = False
        if ok:
            for j in range(9, 12):
                if not (abs(W[(_Y + j) * TILE + i]) < rate_max):
                    ok = False
            if not (abs(W[(_Y + 7) * TILE + i]) < pitch_max):
                ok = False
        if not ok:
            W[_ALIVE * TILE + i] = 0.0
            W[_STAT * TILE + i] = STATUS_DIVERGED
            continue
        if W[(_Y + 2) * TILE + i] > 0.0:
            # below the ground: vertical ground-frame speed from the body velocity
            r11, r12, r13, r21, r22, r23, r31, r32, r33 = rotation(
                W[(_Y + 6) * TILE + i], W[(_Y + 7) * TILE + i], W[(_Y + 8) * TILE + i]
            )
            u = W[(_Y + 3) * TILE + i]
            v = W[(_Y + 4) * TILE + i]
            w = W[(_Y + 5) * TILE + i]
            vxg = r11 * u + r12 * v + r13 * w
            vyg = r21 * u + r22 * v + r23 * w
            vzg = r31 * u + r32 * v + r33 * w
            W[(_Y + 2) * TILE + i] = 0.0
            if vzg > vcrash:
                W[_ALIVE * TILE + i] = 0.0
                W[_STAT * TILE + i] = STATUS_GROUND
            vzg = min(vzg, 0.0)
            # back to the body frame: V_b = R^T V_g
            W[(_Y + 3) * TILE + i] = r11 * vxg + r21 * vyg + r31 * vzg
            W[(_Y + 4) * TILE + i] = r12 * vxg + r22 * vyg + r32 * vzg
            W[(_Y + 5) * TILE + i] = r13 * vxg + r23 * vyg + r33 * vzg
        for j in range(16):
            W[(_X + j) * TILE + i] = W[(_Y + j) * TILE + i]


@nb.njit(**_JIT)
def _run_tile(lo, hi, state, cmd, vparams, wind, env_of, step_base, alive, status, f_lam, f_bias, f_onset,
              f_invramp, f_a0, f_gate, f_stuck, C, nsub, W):  # fmt: skip
    n = hi - lo
    # load (padding lanes copy the tile's first vehicle so they follow a valid trajectory)
    for i in range(TILE):
        b = lo + i if i < n else lo
        e = env_of[b]
        for j in range(16):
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
        for j in range(NUM_VEHICLE_PARAMS):
            W[(_VP + j) * TILE + i] = vparams[b, j]
        for j in range(3):
            W[(_WIND + j) * TILE + i] = wind[b, j]
        W[_ALIVE * TILE + i] = 1.0 if alive[b] else 0.0
        W[_TB * TILE + i] = step_base[e]
        W[_STAT * TILE + i] = status[b]
    hz = C[C_PHYSICS_HZ]
    dt = 1.0 / hz
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for sub in range(nsub):
        _evaluate_faults(W, sub, hz)
        _stage(W, _X, _K1, C)
        for i in range(16 * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + h2 * W[_K1 * TILE + i]
        _stage(W, _Y, _K2, C)
        for i in range(16 * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + h2 * W[_K2 * TILE + i]
        _stage(W, _Y, _K3, C)
        for i in range(16 * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + dt * W[_K3 * TILE + i]
        _stage(W, _Y, _K4, C)
        for i in range(16 * TILE):
            W[_Y * TILE + i] = W[_X * TILE + i] + h6 * (
                W[_K1 * TILE + i] + 2.0 * W[_K2 * TILE + i] + 2.0 * W[_K3 * TILE + i] + W[_K4 * TILE + i]
            )
        _commit(W, C)
    # store back the real lanes
    for i in range(n):
        b = lo + i
        for j in range(16):
            state[b, j] = W[(_X + j) * TILE + i]
        for k in range(4):
            f_lam[b, k] = W[(_FLT + k) * TILE + i]
            f_bias[b, k] = W[(_FBT + k) * TILE + i]
            f_stuck[b, k] = W[(_FST + k) * TILE + i]
        alive[b] = W[_ALIVE * TILE + i] > 0.5
        status[b] = np.int8(W[_STAT * TILE + i])


@nb.njit(**_JIT)
def physics_serial(state, cmd, vparams, wind, env_of, step_base, alive, status, f_lam, f_bias, f_onset,
                   f_invramp, f_a0, f_gate, f_stuck, C, nsub):  # fmt: skip
    """Advance every vehicle by ``nsub`` RK4 substeps of ``1 / C[C_PHYSICS_HZ]`` seconds (one thread).

    Shapes (B vehicles, E envs): ``state`` (B, 16) in/out; ``cmd`` (B, 4) thrust commands [N], held
    over the control step; ``vparams`` (B, 9); ``wind`` (B, 3) ground frame [m/s]; ``env_of`` (B,)
    env index of each vehicle; ``step_base`` (E,) physics-step index at the start of the control step
    (time = (step_base + substep) / physics_hz); ``alive`` (B,) bool in/out; ``status`` (B,) int8 in/out;
    fault arrays (B, 4): target effectiveness and bias (in/out: stuck faults capture), onset [s],
    1/ramp [1/s], ramp start fraction, intermittent gate, stuck-pending flag (in/out).
    """
    W = np.empty(_NROWS * TILE)
    B = state.shape[0]
    for lo in range(0, B, TILE):
        _run_tile(lo, min(B, lo + TILE), state, cmd, vparams, wind, env_of, step_base, alive, status, f_lam,
                  f_bias, f_onset, f_invramp, f_a0, f_gate, f_stuck, C, nsub, W)  # fmt: skip


@nb.njit(parallel=True, **_JIT)
def physics_parallel(state, cmd, vparams, wind, env_of, step_base, alive, status, f_lam, f_bias, f_onset,
                     f_invramp, f_a0, f_gate, f_stuck, C, nsub):  # fmt: skip
    """Same as :func:`physics_serial`, tiles spread over numba's threads (bit-identical results)."""
    B = state.shape[0]
    ntiles = (B + TILE - 1) // TILE
    for t in nb.prange(ntiles):
        W = np.empty(_NROWS * TILE)
        lo = t * TILE
        _run_tile(lo, min(B, lo + TILE), state, cmd, vparams, wind, env_of, step_base, alive, status, f_lam,
                  f_bias, f_onset, f_invramp, f_a0, f_gate, f_stuck, C, nsub, W)  # fmt: skip


@nb.njit(**_JIT)
def _derivative(s, cmd, lam, bias, vp, wind, C):
    W = np.zeros(_NROWS * TILE)
    for j in range(16):
        W[(_X + j) * TILE] = s[j]
    for k in range(4):
        W[(_CMD + k) * TILE] = cmd[k]
        W[(_LAM + k) * TILE] = lam[k]
        W[(_BIA + k) * TILE] = bias[k]
    for j in range(NUM_VEHICLE_PARAMS):
        W[(_VP + j) * TILE] = vp[j]
    for j in range(3):
        W[(_WIND + j) * TILE] = wind[j]
    rhs(W, _X, _K1, 0, C[C_L], C[C_KQ], C[C_WM], C[C_KU], C[C_KV], C[C_KW], C[C_KP], C[C_KQR], C[C_KR], C[C_G])
    out = np.empty(16)
    for j in range(16):
        out[j] = W[(_K1 + j) * TILE]
    return out


def derivative(state, cmd, params, *, lam=None, bias=None, vparams=None, wind=None) -> np.ndarray:
    """Time derivative (16,) of one vehicle's state, the same function the kernel integrates.

    Args:
        state: (16,) state, see ``STATE_NAMES``.
        cmd: (4,) thrust commands [N].
        params: :class:`~swarm_env.params.QuadParams` (geometry, drag, gravity; and the true mass and
            inertia unless ``vparams`` is given).
        lam, bias: (4,) fault effectiveness and bias [N]; healthy by default.
        vparams: (9,) true parameters ``[m, Jx, Jy, Jz, Ixz, gains x4]``; ``params.as_vector()`` by default.
        wind: (3,) ground-frame wind [m/s]; zero by default.
    """
    C = make_constants(params, 1.0, 1.0, 1.0, 1.0)
    lam = np.ones(4) if lam is None else np.asarray(lam, dtype=float)
    bias = np.zeros(4) if bias is None else np.asarray(bias, dtype=float)
    vp = params.as_vector() if vparams is None else np.asarray(vparams, dtype=float)
    wind = np.zeros(3) if wind is None else np.asarray(wind, dtype=float)
    return _derivative(np.asarray(state, dtype=float), np.asarray(cmd, dtype=float), lam, bias, vp, wind, C)


@nb.njit(cache=True)
def sincos_array(x):
    """Vector form of :func:`sincos` (for tests)."""
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = sincos(x[i])
    return s, c
