"""The reduced-order sliding-mode fault observer of the quadrotor (the paper's Section 3), batched.

Partition (Section 3, Eq. 32): the unmeasured part ``x1`` is the 4 motor thrusts, the measured part
``y = x2`` the rigid-body state ``(position, ground velocity, Euler angles, body rates)`` (12). The
thrust faults ``f = F_eff - F`` (4) enter the measured velocity and rate dynamics exactly where the thrusts
do; horizontal disturbance accelerations ``Phi`` (2, wind and drag mismatch) enter the horizontal velocity
rows. :func:`quadrotor_smo_design` checks the design conditions on the hover linearisation
(``docs/observer.md``): rank(C [D E]) = rank([D E]) = 6, detectable, invariant zeros at ``-omega_m``
(minimum phase), Theorem 1 (the ``z1`` dynamics, the motor lag, are linear: ``L_g = 0``), and ``K = 0``.

Discrete-time implementation at the control rate, batched over agents:

* ``z1``: the motor-lag model driven by the applied commands (exact zero-order-hold step), Eq. 37 with K = 0;
* output estimator: ``y_hat+ = y_hat + dt (f2(y, F_bar) + a e_y + v)``, ``v = rho e/(||e|| + delta)`` per block
  (Eq. 54), with ``f2`` the nominal nonlinear rigid-body model evaluated at the measured state and the
  interval-average thrust ``F_bar`` (Eq. 37's ``G2(T^-1 z, u)`` with the measured part of ``z``);
* equivalent output injection with the boundary-layer correction ``v_eq = LPF(v + a e_y)``, and
  reconstruction ``[Phi; f] = [D2 E2](y)^+ v_eq`` (Eq. 49-53; the input matrix at the measured attitude).

The switching gain of each output block is Eq. 39 from the design (``SMODesign.rho_blocks``, for the stated fault
and disturbance bounds of :class:`ObserverGains`); its layer is the narrowest in which the sampled switching term
does not chatter. "Reduced order": of the 16 states ``[F; y]`` only the unmeasured ``x1 = F`` has an observer state
(``z1``, Eq. 36-37); the measured ``y`` enters the known dynamics directly, and ``y_hat`` exists only to produce
the output error whose equivalent injection carries the faults (``docs/observer.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from swarm_env.dynamics import rotation
from swarm_env.errors import ConfigError
from swarm_env.faults import BIAS, FLOAT, HARD_OVER, INTERMITTENT, LOE, OVER, STUCK
from swarm_env.params import QuadParams

from .base import per_slot
from .smo import SMODesign, design_reduced_order_smo

LAM_MIN = 0.2
"""The lowest effectiveness an intermittent motor is compensated for (5x its command at most)."""

# measured-state layout (rows of y), also the four blocks of the switching term: position 0-2, ground
# velocity 3-5, Euler angles 6-8, body rates 9-11


def _linear_model(params: QuadParams):
    """Hover linearisation reordered to ``x = [F (4); y (12)]`` plus ``C, D, E, B`` of the design."""
    A16, B16 = params.hover_linearization(0.0)
    order = [12, 13, 14, 15] + list(range(12))  # motors first, then the rigid body
    A = A16[np.ix_(order, order)]
    B = B16[order]
    C = np.hstack([np.zeros((12, 4)), np.eye(12)])
    E = A[:, 0:4].copy()  # a thrust fault enters like the thrust itself...
    E[0:4] = 0.0  # ...but not the motor dynamics
    D = np.zeros((16, 2))
    D[4 + 3, 0] = D[4 + 4, 1] = 1.0  # horizontal accelerations
    return A, B, C, D, E


OUTPUT_BLOCKS = ((0, 1, 2), (3, 4, 5), (6, 7, 8), (9, 10, 11))
"""Rows of the measured state ``y`` with one switching term each: position, ground velocity, Euler angles, rates."""


def quadrotor_smo_design(params: QuadParams, gamma_fault: float | None = None, gamma_dist: float = 2.0,
                         margin: float = 0.1) -> SMODesign:  # fmt: skip
    """The reduced-order SMO design (and its checked conditions) for a quadrotor of nominal ``params``.

    ``gamma_fault`` bounds ``||f||`` [N] (default ``2 F_max``: two motors each off by up to ``F_max``,
    ``sqrt(2) F_max``, plus what +-20 % mass can add, ``0.2 m g``), ``gamma_dist`` the horizontal disturbance
    acceleration [m/s^2], ``margin`` is Eq. 39's ``W``; ``rho_blocks`` holds Eq. 39's gain per
    :data:`OUTPUT_BLOCKS` (position and attitude carry no unknown input: ``W`` only).
    """
    A, B, C, D, E = _linear_model(params)
    return design_reduced_order_smo(
        A, C, D=D, E=E, B=B, lipschitz=0.0, gamma1=gamma_dist,
        gamma2=params.max_thrust * 2.0 if gamma_fault is None else gamma_fault, W=margin, blocks=OUTPUT_BLOCKS,
    )  # fmt: skip


@nb.njit(cache=True)
def rb_rates_one(y, F, m, g, J, Jinv, mix, kd, kw, out, R):
    """Nominal model ``dy/dt`` of one vehicle into ``out`` (12,) at measured state ``y`` (12,) with motor
    thrusts ``F`` (4,); the body->ground rotation goes into ``R`` (3, 3)."""
    phi, theta = y[6], y[7]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    r = rotation(phi, theta, y[8])
    for i in range(3):
        for j in range(3):
            R[i, j] = r[3 * i + j]
    T = F[0] + F[1] + F[2] + F[3]
    M = np.zeros(3)
    for i in range(3):
        M[i] = mix[1 + i, 0] * F[0] + mix[1 + i, 1] * F[1] + mix[1 + i, 2] * F[2] + mix[1 + i, 3] * F[3]
    db = np.zeros(3)
    for i in range(3):  # body drag on R^T v
        db[i] = -kd[i] * (R[0, i] * y[3] + R[1, i] * y[4] + R[2, i] * y[5])
    for i in range(3):
        out[i] = y[3 + i]
        out[3 + i] = (R[i, 0] * db[0] + R[i, 1] * db[1] + R[i, 2] * db[2] - R[i, 2] * T) / m
    out[5] += g
    w0, w1, w2 = y[9], y[10], y[11]
    Jw0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    Jw1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    Jw2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    t0 = M[0] - (w1 * Jw2 - w2 * Jw1) - kw[0] * w0
    t1 = M[1] - (w2 * Jw0 - w0 * Jw2) - kw[1] * w1
    t2 = M[2] - (w0 * Jw1 - w1 * Jw0) - kw[2] * w2
    for i in range(3):
        out[9 + i] = Jinv[i, 0] * t0 + Jinv[i, 1] * t1 + Jinv[i, 2] * t2
    a = w1 * sf + w2 * cf
    out[6] = w0 + a * st / ct
    out[7] = w1 * cf - w2 * sf
    out[8] = a / ct


def _model_arrays(params: QuadParams):
    J = params.inertia_matrix()
    # the linear terms of the rotor aerodynamics at hover (rotor drag, inflow damping) are part of the nominal model
    return (params.mass, params.gravity, J, np.linalg.inv(J), params.mixer(), params.equivalent_drag(),
            params.equivalent_angular_drag())  # fmt: skip


@dataclass(frozen=True)
class ObserverGains:
    """The observer's stated bounds and design choices (the switching gains and layers follow from them).

    Attributes:
        a: stable linear output-error gain (``A22^s = -a I``) [1/s]; ``a dt < 1``.
        fault_bound: ``gamma_2`` of Eq. 39, the bound on ``||f||`` [N] (None: ``2 F_max``, see
            :func:`quadrotor_smo_design`).
        disturbance_bound: ``gamma_1`` of Eq. 39, the bound on the horizontal disturbance acceleration [m/s^2].
        margin: ``W`` of Eq. 39 (in each block's units per s).
            The switching gain of each output block is Eq. 39's ``rho_b = ||D2_b|| gamma_1 + ||E2_b|| gamma_2 + W``
            (``SMODesign.rho_blocks``); its layer ``delta_b = dt rho_b / (1 - a dt)`` is the narrowest one in which the
            sampled smooth term ``rho e/(||e|| + delta)`` does not chatter (dead-beat inside: ``dt (a + rho/delta) =
            1``), so the discrete sliding band is reached and kept for every fault within the bound.
        lpf_tau: time constant of the equivalent-injection low-pass filter [s] (the estimate the detector and the
            compensation use: a lagging estimate keeps the allocator trusting thrust a failing motor no longer has;
            measured on ``severe_faults``, docs/observer.md).
        report_tau: time constant [s] of the further smoothing of the reported effectiveness estimate
            (``effectiveness_hat``, the metrics and figures); decisions do not wait for it.
        detect_threshold: the differential relative thrust error ``|d_i|`` (after the take-off trim) above which
            a motor is flagged faulty: the noise and unmodelled-dynamics margin.
        detect_hold_s: the CUSUM's alarm level ``h`` [s]: a motor is flagged once the integral of its excess
            ``|d_i| - threshold`` reaches ``h`` (a 10 % loss against the 3.5 % threshold: 0.08 s), and cleared when
            the sum has decayed to 0 (Page's test on the excess; the sum is capped at ``6 h``).
        inertia_uncertainty: the stated bound ``eps_J`` on the relative error of each principal moment of inertia;
            the threshold grows by what it can explain: ``|M^+| (eps_J / (1 - eps_J)) |J omega_dot|`` per motor,
            low-pass filtered like the residual, relative to the motor's thrust.
        gain_uncertainty: the stated bound on each motor's relative thrust-gain error: added to the threshold
            until the take-off trim has measured it (``calibration_s``).
        common_tau: time constant [s] of the common-mode reference ``c`` (mass and collective thrust-gain
            mismatch, battery sag, vertical drag), frozen while any motor is flagged or pending.
        calibration_s: the window ``[t1, t2)`` [s] after the observer's first step over which each motor's
            differential offset (its thrust-gain error, up to ``gain_uncertainty``) is averaged, then removed
            (a take-off trim); until ``t2`` the threshold is raised by ``gain_uncertainty`` instead. A fault
            already present in the window is partly taken for an offset (no scenario has one before 5 s).
        id_window_s: time constant [s] of the exponentially weighted least-squares fit of a flagged motor's produced
            thrust against its nominal thrust, ``z = lambda x + b``, restarted at each alarm.
        id_settle_s: the fit starts this long [s] after the alarm (the estimate's own transient, about 2.5 filter
            time constants, would otherwise read as a thrust that does not follow its command).
        id_min_s: the fit's minimum data span [s] after an alarm before it is used.
        excitation_min: the minimum standard deviation of the nominal thrust over the fit, relative to ``F_max``,
            for the slope to mean anything (the command must have moved); also the least spread of the thrust
            asked of a motor for the non-responding test, and of a latched motor's produced thrust that releases it.
        dead_slope: a flagged motor whose produced thrust spreads less than this fraction of the spread of the
            thrust asked of it (``update(..., desired=)``; at least ``excitation_min``) over the fit, for
            ``dead_hold_s`` [s], does not respond to its command (so does one that produces more than 1.5 times its
            nominal thrust plus 20 % of ``F_max``, or under 5 % of ``F_max`` while its command is over 30 %):
            latched as stuck, float (produced thrust below 10 % of ``F_max``) or hard-over (above 90 %), allocated
            around at its produced thrust and commanded a steady thrust; released if its produced thrust then
            spreads as much as ``excitation_min`` (it responds after all).
        intermittent_calm_s: a motor raised again after looking healthy (``|d_i|`` below half the threshold) for at
            least this long [s] since its last alarm is intermittent.
        intermittent_level_s: time constant [s] of the average of an intermittent motor's effectiveness over its
            active spells. Each step its gate is read from the estimate against the midpoint between 1 and that
            level; while it reads active the motor is compensated halfway to the level (``(1 + level) / 2``: the
            reading lags each switch, and a wrong one then costs at most half the fault), otherwise not at all.

    Detection (``docs/observer.md``): the relative thrust errors ``r_i = f_hat_i / F_i`` of the four motors are
    split into a common mode (a heavier vehicle or weaker battery scales every thrust alike) and a differential
    part ``d_i = (1 + r_i) / (1 + c) - 1``; ``c`` is the median of the ``r_i`` (robust to one faulty motor) while
    no motor is flagged or pending, else its slow average ``c`` before the alarm (so two faulty motors do not shift
    it). After the take-off trim removes each motor's constant offset, a motor is flagged when the CUSUM of
    ``|d_i|`` over ``detect_threshold`` plus the inertia term reaches ``detect_hold_s``.
    """

    a: float = 10.0
    fault_bound: float | None = None
    disturbance_bound: float = 2.0
    margin: float = 0.1
    lpf_tau: float = 0.03
    report_tau: float = 0.12
    detect_threshold: float = 0.035
    detect_hold_s: float = 0.005
    inertia_uncertainty: float = 0.2
    gain_uncertainty: float = 0.03
    common_tau: float = 1.0
    calibration_s: tuple[float, float] = (1.0, 4.0)
    id_window_s: float = 1.0
    id_settle_s: float = 0.3
    id_min_s: float = 0.3
    excitation_min: float = 0.1
    dead_slope: float = 0.25
    dead_hold_s: float = 0.04
    intermittent_level_s: float = 0.3
    intermittent_calm_s: float = 0.2


@nb.njit(cache=True)
def _rotor_step(u, F, decay, avg):
    """The nominal rotor over one step with the command ``u`` [N] held: its speed (proportional to ``sqrt(F)``)
    lags the command first order (spin-up or spin-down time constant), thrust ``k_f w^2``. Exact: returns the
    interval-average thrust and the thrust at the end of the step."""
    sa = math.sqrt(max(u, 0.0))
    sb = math.sqrt(max(F, 0.0)) - sa
    r = 0 if sb < 0.0 else 1  # below the command: spinning up
    s1 = sa + sb * decay[r]
    return sa * sa + 2.0 * sa * sb * avg[r, 0] + sb * sb * avg[r, 1], s1 * s1


@nb.njit(cache=True, nogil=True)
def _observer_kernel(row0, row1, idx, Y, U, D, started, F, Fd, xd_lpf, y_prev, y_hat, e_prev, v_prev, u_eq, f_hat,
                     phi_hat, F_bar, over, detected, common, thr_dyn, age, offset, model, JM, a_gain, a_inj, rho,
                     delta, alpha, decay, avg, dt, thr, hold, fmin, eps_j, Mtau, beta, k_cal0, k_cal1, thr_cal, x_lpf,
                     S, dead, dead_t, onsets, shape, recur, calm_t, calm_s, lam_rep, alpha_r, lam_lo, was_showing,
                     beta_lo, alarm_t, settle, gam, s1_min, var_min, dead_slope, dead_hold, fmax, lam_out, bias_out,
                     det_out, clam_out, cbias_out, act_out, kind_out):  # fmt: skip
    m, g, J, Jinv, mix, kd, kw = model
    rel = np.empty(4)
    srt = np.empty(4)
    tau_unc = np.empty(3)
    rates = np.empty(12)
    R = np.empty((3, 3))
    G6 = np.zeros((6, 6))
    b6 = np.empty(6)
    Fb = np.empty(4)
    e = np.empty(12)
    for j in range(row0, row1):
        k = idx[j]
        y = Y[j]
        u = U[j]
        ud = D[j]
        if not started[k]:
            for i in range(4):
                F[k, i] = u[i]
                Fd[k, i] = ud[i]
            for i in range(12):
                y_prev[k, i] = y[i]
                y_hat[k, i] = y[i]
                e_prev[k, i] = 0.0
                v_prev[k, i] = 0.0
                u_eq[k, i] = 0.0
        for i in range(4):
            # the nominal rotor driven by the command (z1), and by the thrust the controller asked for (what a
            # responding motor produces once compensated: the reference of the non-responding test)
            Fb[i], F[k, i] = _rotor_step(u[i], F[k, i], decay, avg)
            F_bar[k, i] = Fb[i]
            fbd, Fd[k, i] = _rotor_step(ud[i], Fd[k, i], decay, avg)
            xd_lpf[k, i] += alpha * (fbd - xd_lpf[k, i])
        # prediction over the last interval: the known dynamics at the measured state (the reduced-order form)
        rb_rates_one(y_prev[k], Fb, m, g, J, Jinv, mix, kd, kw, rates, R)
        # the torque the inertia uncertainty can explain: eps_J / (1 - eps_J) |J omega_dot| per axis, at the
        # model's angular acceleration over the interval
        # (the inertia error is a constant factor, so the low-pass filter acts on the signed torque: the bound is
        # eps_J |LPF(J omega_dot)| per axis, not the much larger LPF(|J omega_dot|) of a noisy command)
        for i in range(3):
            thr_dyn[k, i] += alpha * (J[i, 0] * rates[9] + J[i, 1] * rates[10] + J[i, 2] * rates[11] - thr_dyn[k, i])
            tau_unc[i] = eps_j * abs(thr_dyn[k, i])
        if started[k]:
            for i in range(12):  # A22s = -a I
                y_hat[k, i] += dt * (rates[i] + v_prev[k, i] + a_gain * e_prev[k, i])
        for i in range(12):
            e[i] = y[i] - y_hat[k, i]
        e[8] = (e[8] + math.pi) % (2.0 * math.pi) - math.pi
        # smooth switching term per block (Eq. 54)
        for blk in range(4):
            nrm = 0.0
            for i in range(3 * blk, 3 * blk + 3):
                nrm += e[i] * e[i]
            nrm = math.sqrt(nrm)
            for i in range(3 * blk, 3 * blk + 3):
                v_prev[k, i] = rho[i] * e[i] / (nrm + delta[i])
        # equivalent injection with the boundary-layer correction, low-pass filtered
        for i in range(12):
            inj = v_prev[k, i] + a_inj * e[i]
            u_eq[k, i] += alpha * (inj - u_eq[k, i])
            e_prev[k, i] = e[i]
            y_prev[k, i] = y[i]
        started[k] = True
        # reconstruction (Eq. 49-53) at the measured attitude: rows vx, vy, vz, p, q, r; each thrust fault
        # pushes along -R e3 (the third column of R) and torques like its thrust
        r = rotation(y[6], y[7], y[8])
        G6[:, :] = 0.0
        G6[0, 0] = 1.0
        G6[1, 1] = 1.0
        for c in range(4):
            for i in range(3):
                G6[i, 2 + c] = -r[3 * i + 2] / m
                G6[3 + i, 2 + c] = JM[i, c]
        for i in range(3):
            b6[i] = u_eq[k, 3 + i]
            b6[3 + i] = u_eq[k, 9 + i]
        w = np.linalg.solve(G6, b6)
        phi_hat[k, 0], phi_hat[k, 1] = w[0], w[1]
        pending = 0
        for c in range(4):
            f_hat[k, c] = w[2 + c]
            rel[c] = w[2 + c] / max(Fb[c], fmin)
            srt[c] = rel[c]
            if over[k, c] > 0.0 or detected[k, c]:
                pending += 1
        # a motor pending: the common mode is held at its slow average (a fault must not move it); not before the
        # take-off trim has ended (held there, an unsettled reference reads a heavier vehicle as four faults, which
        # then keep it held)
        alarm = pending > 0 and age[k] >= k_cal1
        srt.sort()
        med = 0.5 * (srt[1] + srt[2])  # the median of four: robust to one faulty motor
        if math.isnan(common[k]):
            common[k] = med
        if alarm:
            base = common[k]  # frozen at its value before the alarm
        else:
            common[k] += beta * (med - common[k])
            base = med
        for c in range(4):
            unc = 0.0
            for i in range(3):
                unc += abs(Mtau[c, i]) * tau_unc[i]
            unc /= max(Fb[c], fmin)
            lam = (1.0 + rel[c]) / (1.0 + base)  # the motor's own effectiveness, without the common mode
            a_k = age[k]
            extra = 0.0
            if a_k < k_cal1:  # take-off trim: average the motor's offset, detect with a wider threshold meanwhile
                if a_k >= k_cal0:
                    offset[k, c] += (lam - 1.0) / (k_cal1 - k_cal0)
                extra = thr_cal
            else:
                lam /= 1.0 + offset[k, c]
            lam_rep[k, c] += alpha_r * (lam - lam_rep[k, c])
            lam_out[j, c] = lam_rep[k, c]
            bias_out[j, c] = w[2 + c]
            was = detected[k, c]
            # detection and isolation: a CUSUM of the excess over the threshold (Page's test), raised at ``hold``
            # (relative thrust x seconds), cleared when the sum is back at 0; capped at 6 hold, so a flagged fault
            # rides through a manoeuvre's raised threshold and an ended one (intermittent) clears within ~1 s
            dev = abs(lam - 1.0)
            over[k, c] = min(max(over[k, c] + dt * (dev - thr - extra - unc), 0.0), 6.0 * hold)
            if over[k, c] >= hold:
                detected[k, c] = True
            elif over[k, c] <= 0.0:
                detected[k, c] = False
            det_out[j, c] = detected[k, c]
            # the produced-thrust model lambda F + b of a flagged motor (docs/observer.md, "Fault kinds"): a weighted
            # least-squares line through (x, z) since the alarm (after its transient), x = LPF(F_bar) (filtered like
            # the injection), z = LPF(produced) = x + f_hat in the frame of the healthy motors (common mode and trim
            # removed, so z / x is the motor's own effectiveness); a motor whose z stays put while the thrust asked
            # of it moves (below) is not responding (stuck, float, hard-over) and is latched as such
            scale = (1.0 + base) * ((1.0 + offset[k, c]) if a_k >= k_cal1 else 1.0)
            x_lpf[k, c] += alpha * (Fb[c] - x_lpf[k, c])
            xc = x_lpf[k, c]  # a healthy motor's produced thrust in that frame (lambda = (1 + r) / scale = z / x)
            zc = (x_lpf[k, c] + w[2 + c]) / scale
            if not detected[k, c] and dev < 0.5 * thr:
                calm_t[k, c] += dt  # looked healthy since the last alarm (an intermittent fault's healthy spell)
            if detected[k, c] and not was:
                if onsets[k, c] > 0 and calm_t[k, c] >= calm_s:
                    recur[k, c] += 1
                calm_t[k, c] = 0.0
                onsets[k, c] += 1
                shape[k, c] = 0
                alarm_t[k, c] = 0.0
                S[k, c, :] = 0.0
            if detected[k, c]:
                alarm_t[k, c] += dt
            if dead[k, c] or (detected[k, c] and alarm_t[k, c] > settle):  # after the estimate's transient
                S[k, c, 0] += gam * (1.0 - S[k, c, 0])
                S[k, c, 1] += gam * (xc - S[k, c, 1])
                S[k, c, 2] += gam * (zc - S[k, c, 2])
                S[k, c, 3] += gam * (xc * xc - S[k, c, 3])
                S[k, c, 4] += gam * (xc * zc - S[k, c, 4])
                S[k, c, 5] += gam * (zc * zc - S[k, c, 5])
                S[k, c, 6] += gam * (xd_lpf[k, c] - S[k, c, 6])
                S[k, c, 7] += gam * (xd_lpf[k, c] ** 2 - S[k, c, 7])
            s1 = S[k, c, 0]
            fitted = s1 >= s1_min
            mx = mz = 0.0
            excited = False
            still = False
            sse_mult = 0.0
            sse_add = 0.0
            if fitted:
                mx, mz = S[k, c, 1] / s1, S[k, c, 2] / s1
                vx = S[k, c, 3] / s1 - mx * mx
                excited = vx >= var_min
                # the produced thrust stays put while the thrust asked of it moves: its spread (line or not) is a
                # small fraction of that one's. Not against the command: compensation moves the command to keep
                # the produced thrust where it was asked (an intermittent fault switching, an estimate settling),
                # so a command that moves under a steady produced thrust is what a responding motor shows too
                md = S[k, c, 6] / s1
                vd = S[k, c, 7] / s1 - md * md
                if vd >= var_min:
                    still = S[k, c, 5] / s1 - mz * mz < dead_slope * dead_slope * vd
                if excited:
                    sse_mult = S[k, c, 5] / s1 - (S[k, c, 4] / s1) ** 2 / max(S[k, c, 3] / s1, 1e-12)
                    sse_add = (S[k, c, 5] - 2.0 * S[k, c, 4] + S[k, c, 3]) / s1 - (mz - mx) ** 2
            # a motor producing far more than any credible gain or offset gives from its command (1.5 times it plus
            # 20 % of F_max; the shipped faults reach 1.15 and 0.6 N) is not responding either: stuck high or
            # hard-over, its command driven down by a compensation that reads it as over-effective; nor is one
            # that produces (almost) nothing from a substantial command (float: a 95 % loss and a motor that has
            # let go cannot be told apart, and neither can be compensated)
            high = zc > 1.5 * xc + 0.2 * fmax
            limp = xc > 0.3 * fmax and zc < 0.05 * fmax
            if detected[k, c] and (still or high or limp):
                dead_t[k, c] += dt
            else:
                dead_t[k, c] = max(dead_t[k, c] - dt, 0.0)
            if not dead[k, c] and dead_t[k, c] >= dead_hold:
                dead[k, c] = True  # latched; its command is held steady from now on (agents.ftc.compensate_one)
                S[k, c, :] = 0.0  # the fit restarts: the produced thrust's spread under that steady command
            elif dead[k, c] and fitted and S[k, c, 5] / s1 - mz * mz >= var_min:
                # under a steady command a stuck, float or hard-over motor's thrust stays put; this one's moved as
                # much as a fit's excitation (an intermittent fault switching, a weak motor settling at its
                # command): it responds, the latch is released and its fit restarts
                dead[k, c] = False
                dead_t[k, c] = 0.0
                shape[k, c] = 0
                alarm_t[k, c] = 0.0
                S[k, c, :] = 0.0
            # what compensation uses, and the kind reported
            kind = 0
            # an intermittent motor (raised again after a healthy spell): its gate, read each step against the midpoint
            # between healthy and its faulty level, that level averaged over its active spells
            showing = detected[k, c] and dev > thr
            if recur[k, c] < 1 and showing:
                lam_lo[k, c] = lam if was_showing[k, c] == 0 else lam_lo[k, c] + beta_lo * (lam - lam_lo[k, c])
            was_showing[k, c] = 1 if showing else 0
            if recur[k, c] >= 1 and not dead[k, c]:
                gate = lam < 0.5 * (1.0 + lam_lo[k, c])
                if gate:
                    lam_lo[k, c] += beta_lo * (lam - lam_lo[k, c])
                # halfway between healthy and the faulty level: the gate reading lags each switch by the filter,
                # and a wrong reading then costs at most half the fault either way (the robust inner loop the rest)
                clam_out[j, c] = 0.5 * (1.0 + max(lam_lo[k, c], LAM_MIN)) if gate else 1.0
                cbias_out[j, c] = 0.0
                act_out[j, c] = gate
                kind = INTERMITTENT
            elif dead[k, c]:
                clam_out[j, c] = 0.0
                cbias_out[j, c] = max(zc, 0.0)
                act_out[j, c] = True
                kind = FLOAT if zc < 0.1 * fmax else (HARD_OVER if zc > 0.9 * fmax else STUCK)
            elif detected[k, c]:
                if excited:  # the fit tells an offset from a gain only while the command moves; kept in between
                    shape[k, c] = 2 if sse_add < sse_mult else 1
                bias_kind = shape[k, c] == 2
                if bias_kind:  # an offset, not a gain: lambda = 1, b at the current operating point
                    clam_out[j, c] = 1.0
                    cbias_out[j, c] = zc - xc
                else:
                    clam_out[j, c] = lam
                    cbias_out[j, c] = 0.0
                act_out[j, c] = dev > thr  # compensated only while the fault shows (not while its alarm decays)
                if bias_kind:
                    kind = BIAS
                else:
                    kind = LOE if lam < 1.0 else OVER
            else:
                clam_out[j, c] = 1.0
                cbias_out[j, c] = 0.0
                act_out[j, c] = False
            kind_out[j, c] = kind
        age[k] += 1


class QuadReducedOrderSMO:
    """Reduced-order SMO fault observer (batched over agents); see the module docstring."""

    slot_state = (
        "started",
        "F",
        "F_bar",
        "y_prev",
        "y_hat",
        "e",
        "v",
        "u_eq",
        "f_hat",
        "phi_hat",
        "over",
        "detected",
        "common",
        "thr_dyn",
        "age",
        "offset",
        "x_lpf",
        "Fd",
        "xd_lpf",
        "S",
        "dead",
        "dead_t",
        "onsets",
        "shape",
        "recur",
        "calm_t",
        "lam_rep",
        "lam_lo",
        "was_showing",
        "alarm_t",
        "kind",
    )


    def __init__(self, params: QuadParams, dt: float, gains: ObserverGains | None = None,
                 correct_boundary_layer: bool = True) -> None:  # fmt: skip
        self.params = params
        self.dt = dt
        self.gains = g = gains or ObserverGains()
        self.correct = correct_boundary_layer
        self.threaded = False  # big batches: the kernel in chunks on the worker pool (set by the owning policy)
        if not 0.0 <= g.a * dt < 1.0:
            raise ConfigError(f"ObserverGains.a = {g.a} with dt = {dt} s: need 0 <= a dt < 1 (a < {1.0 / dt:g} /s)")
        self.design = quadrotor_smo_design(params, g.fault_bound, g.disturbance_bound, g.margin)
        # the rotor-speed lag over a step, spinning up (row 0) and down (row 1): sqrt(F) = a + b e^(-t/tau), so
        # F(dt) = (a + b e^(-dt/tau))^2 and the interval average a^2 + 2 a b m1 + b^2 m2 (m1, m2 below)
        taus = np.array([params.spin_up_time_constant, params.spin_down_time_constant])
        self._decay = np.exp(-dt / taus)
        self._avg = np.stack([(1.0 - self._decay) * taus / dt, (1.0 - self._decay**2) * taus / (2.0 * dt)], axis=1)
        # Eq. 39 per block from the design, and the layer in which the sampled switching term is dead-beat
        self.rho = self.design.rho_blocks.copy()
        self.layer = dt * self.rho / (1.0 - g.a * dt)
        self._rho = np.repeat(self.rho, 3)
        self._delta = np.repeat(self.layer, 3)
        self._alpha = dt / (g.lpf_tau + dt)
        self._alpha_r = dt / (g.report_tau + dt)
        self._model = _model_arrays(params)
        self._JM = np.linalg.solve(params.inertia_matrix(), params.mixer()[1:])
        self._Mtau = np.ascontiguousarray(params.mixer_inverse()[:, 1:])  # torques -> motor thrusts (4, 3)
        self._beta = dt / (g.common_tau + dt)
        self._eps_j = g.inertia_uncertainty / (1.0 - g.inertia_uncertainty)
        self._k_cal = tuple(int(round(t / dt)) for t in g.calibration_s)
        self._gam = dt / (g.id_window_s + dt)
        self._beta_lo = dt / (g.intermittent_level_s + dt)
        self._s1_min = 1.0 - (1.0 - self._gam) ** max(1, int(round(g.id_min_s / dt)))
        # error dynamics de = -a e + E f + D Phi - v, so E f + D Phi = v + a e where e is steady (the boundary-layer
        # correction of the equivalent injection)
        self._a_inj = g.a if self.correct else 0.0

    def reset(self, n: int) -> None:
        self.n = n
        self.started = np.zeros(n, dtype=np.bool_)
        self.F = np.zeros((n, 4))
        self.F_bar = np.zeros((n, 4))
        self.y_prev = np.zeros((n, 12))
        self.y_hat = np.zeros((n, 12))
        self.e = np.zeros((n, 12))
        self.v = np.zeros((n, 12))
        self.u_eq = np.zeros((n, 12))
        self.f_hat = np.zeros((n, 4))
        self.phi_hat = np.zeros((n, 2))
        self.over = np.zeros((n, 4))
        self.detected = np.zeros((n, 4), dtype=np.bool_)
        self.common = np.full(n, np.nan)  # set from the first reconstruction
        self.thr_dyn = np.zeros((n, 3))  # low-passed J omega_dot of the model [N m]
        self.age = np.zeros(n, dtype=np.int64)  # observer steps since the slot's start
        self.offset = np.zeros((n, 4))  # each motor's take-off trim (relative)
        self.x_lpf = np.zeros((n, 4))  # LPF(F_bar), the regressor of the produced-thrust line [N]
        self.Fd = np.zeros((n, 4))  # the nominal rotor driven by the thrust asked for [N]
        self.xd_lpf = np.zeros((n, 4))  # its LPF(F_bar): the reference of the non-responding test [N]
        # the weighted moments since the alarm: 1, x, z, x^2, x z, z^2, and of the thrust asked for: xd, xd^2
        self.S = np.zeros((n, 4, 8))
        self.dead = np.zeros((n, 4), dtype=np.bool_)  # latched: not responding to its command
        self.dead_t = np.zeros((n, 4))  # evidence for it [s]
        self.onsets = np.zeros((n, 4), dtype=np.int64)  # alarms raised so far
        self.shape = np.zeros((n, 4), dtype=np.int64)  # the current alarm's fit: 0 undecided, 1 a gain, 2 an offset
        self.recur = np.zeros((n, 4), dtype=np.int64)  # alarms raised again after a healthy spell (intermittent)
        self.calm_t = np.zeros((n, 4))  # time looking healthy since the last alarm [s]
        self.alarm_t = np.zeros((n, 4))  # time since the current alarm was raised [s]
        self.lam_rep = np.ones((n, 4))  # the reported (smoothed) effectiveness estimate
        self.lam_lo = np.ones((n, 4))  # an intermittent motor's effectiveness in its active spells
        self.was_showing = np.zeros((n, 4), dtype=np.int64)
        self.kind = np.zeros((n, 4), dtype=np.int64)  # the fault kind reported (swarm_env.FAULT_KINDS codes)

    def update(self, idx, y, u_applied, desired=None):
        """Process the measurements ``y`` (k, 12) of agents ``idx`` taken after the commands ``u_applied``
        (k, 4) [N] were held over the last control step. ``desired`` (k, 4) [N]: the thrust the controller asked
        each motor to produce with those commands (before compensation; None: the commands themselves, for a
        controller that does not compensate). A flagged motor whose produced thrust stays put while this moves
        does not respond to its command.

        Returns ``(effectiveness_hat, bias_hat [N], detected)``, each (k, 4): ``f_hat`` in multiplicative
        (``1 + f_hat / F``) and additive form, and the detection/isolation flags. The produced-thrust model for
        compensation, ``(lambda, b, compensate)`` (k, 4) each, is left in ``self.model``, and the fault kind of
        every motor (``swarm_env.FAULT_KINDS`` codes, 0 while not flagged) in ``self.kind``.
        """
        idx = np.asarray(idx, dtype=np.int64)
        k = len(idx)
        lam, bias, det = np.empty((k, 4)), np.empty((k, 4)), np.empty((k, 4), dtype=np.bool_)
        clam, cbias, act = np.empty((k, 4)), np.empty((k, 4)), np.empty((k, 4), dtype=np.bool_)
        kind = np.empty((k, 4), dtype=np.int64)
        g = self.gains
        fmax = self.params.max_thrust
        fmin = 0.05 * fmax
        u_applied = np.ascontiguousarray(u_applied, dtype=float)
        desired = u_applied if desired is None else np.ascontiguousarray(desired, dtype=float)
        if desired.shape != u_applied.shape or not np.isfinite(desired).all():
            what = f"shape {desired.shape}" if desired.shape != u_applied.shape else "a non-finite value"
            raise ConfigError(f"QuadReducedOrderSMO.update: desired has {what} (the commands: {u_applied.shape}); "
                              f"pass one finite thrust [N] per motor and agent, or None")
        per_slot(_observer_kernel, k, idx, np.ascontiguousarray(y, dtype=float), u_applied, desired, self.started,
                 self.F, self.Fd, self.xd_lpf, self.y_prev, self.y_hat, self.e, self.v, self.u_eq,
                 self.f_hat, self.phi_hat, self.F_bar, self.over, self.detected, self.common, self.thr_dyn,
                 self.age, self.offset, self._model, self._JM, g.a, self._a_inj, self._rho, self._delta,
                 self._alpha, self._decay, self._avg, self.dt, g.detect_threshold, g.detect_hold_s, fmin,
                 self._eps_j, self._Mtau, self._beta, self._k_cal[0], self._k_cal[1], g.gain_uncertainty,
                 self.x_lpf, self.S, self.dead, self.dead_t, self.onsets, self.shape, self.recur, self.calm_t,
                 g.intermittent_calm_s, self.lam_rep, self._alpha_r, self.lam_lo, self.was_showing,
                 self._beta_lo, self.alarm_t, g.id_settle_s, self._gam, self._s1_min,
                 (g.excitation_min * fmax) ** 2, g.dead_slope, g.dead_hold_s, fmax, lam, bias, det, clam, cbias,
                 act, kind, threaded=self.threaded)  # fmt: skip
        self.kind[idx] = kind
        self.model = (clam, cbias, act)
        return lam, bias, det
