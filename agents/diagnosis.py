"""Fault diagnosis from the observer's thrust-fault estimate: detection (a CUSUM), fault kind, latching.

The reduced-order SMO (:mod:`agents.quad_observer`, Eq. 36-54) reconstructs each motor's thrust fault ``f_hat``
[N] from the equivalent output injection; this module decides what it means, per vehicle and motor, in the numba
kernel :func:`diagnose` (``docs/observer.md``, "Detection" and "Fault kinds"; the thresholds and time
constants are :class:`agents.quad_observer.ObserverGains`):

* the relative thrust errors ``r_i = f_hat_i / F_i`` are split into a common mode ``c`` (mass, collective gain) and
  a differential part ``d_i = (1 + r_i) / (1 + c) - 1``; a take-off trim removes each motor's constant offset;
* a motor is flagged when the CUSUM of ``|d_i|`` over the threshold (plus what the inertia bound explains) reaches
  the alarm level, and cleared when the sum has decayed to 0 (Page's test);
* a flagged motor's produced thrust is fitted against its nominal thrust (``z = lambda x + b``): a gain (loss of
  effectiveness, over-effective) or an offset (bias); one that does not respond to its command is latched as
  stuck, float or hard-over (released if it turns out to respond); one raised again after a healthy spell is
  intermittent;
* the result is the produced-thrust model ``(lambda, b, compensate)`` the cascade compensates with
  (:mod:`agents.compensation`) and the fault kind reported (``swarm_env.FAULT_KINDS`` codes).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

from swarm_env.faults import BIAS, FLOAT, HARD_OVER, INTERMITTENT, LOE, OVER, STUCK

from .quad_model import rotor_step

LAM_MIN = 0.2
"""The lowest effectiveness an intermittent motor is compensated for (5x its command at most)."""

DiagnosisConfig = namedtuple(
    "DiagnosisConfig",
    "J lag alpha alpha_r dt thr hold fmin fmax eps_j Mtau beta k_cal0 k_cal1 thr_cal calm_s beta_lo settle gam "
    "s1_min var_min dead_slope dead_hold react ground_h",
)
"""The diagnosis' fixed arrays and constants (built once per observer from :class:`ObserverGains`):
``J`` the nominal inertia, ``lag`` the rotor lag (:class:`agents.quad_model.RotorLag`), ``alpha``/``alpha_r`` the
estimate's and the report's filter coefficients, ``dt`` [s], ``thr`` the detection threshold, ``hold`` the CUSUM's
alarm level [s], ``fmin``/``fmax`` [N] the least thrust a relative error is taken against and ``F_max``, ``eps_j``
``eps_J / (1 - eps_J)``, ``Mtau`` (4, 3) torques -> motor thrusts, ``beta`` the common mode's filter coefficient,
``k_cal0``/``k_cal1`` the take-off trim's window [steps], ``thr_cal`` the threshold's rise until then, ``calm_s``
[s] the healthy spell that makes a motor intermittent, ``beta_lo`` its level's filter coefficient, ``settle`` [s]
the fit's start after an alarm, ``gam`` the fit's forgetting coefficient, ``s1_min`` its least weight, ``var_min``
[N^2] the least variance of an excited fit, ``dead_slope`` and ``dead_hold`` [s] the non-responding test,
``react`` (4,) the motors' reaction torque about z per rate of change of thrust over ``1 / sqrt(F)``,
``+-J_r / (2 sqrt(k_f))`` (``J_r dw/dt`` with ``w = sqrt(F / k_f)``), ``ground_h`` [m] the measured height below
which the vehicle rests on the ground (``ObserverGains.ground_height``)."""

DiagnosisState = namedtuple(
    "DiagnosisState",
    "Fd xd_lpf thr_dyn over detected common age offset x_lpf S dead dead_t onsets shape recur calm_t alarm_t "
    "lam_rep lam_lo was_showing f_prev thr_react",
)
"""Per-slot arrays of the diagnosis (first axis: the slot), see :func:`diagnosis_state`."""

DiagnosisOutput = namedtuple("DiagnosisOutput", "lam bias detected comp_lam comp_bias compensate kind")
"""Per-row results (k, 4) of one update: the reported effectiveness and bias [N] estimates, the flags, the
produced-thrust model ``(lambda, b, compensate)`` the cascade compensates with, and the fault kind."""


def diagnosis_state(n: int) -> DiagnosisState:
    """Fresh per-slot diagnosis arrays for ``n`` slots."""
    return DiagnosisState(
        Fd=np.zeros((n, 4)),  # the nominal rotor driven by the thrust asked for [N]
        xd_lpf=np.zeros((n, 4)),  # its LPF(F_bar): the reference of the non-responding test [N]
        thr_dyn=np.zeros((n, 3)),  # low-passed J omega_dot of the model [N m]
        over=np.zeros((n, 4)),  # the CUSUM of each motor's excess [s]
        detected=np.zeros((n, 4), dtype=np.bool_),
        common=np.full(n, np.nan),  # set from the first reconstruction
        age=np.zeros(n, dtype=np.int64),  # observer steps since the slot's start
        offset=np.zeros((n, 4)),  # each motor's take-off trim (relative)
        x_lpf=np.zeros((n, 4)),  # LPF(F_bar), the regressor of the produced-thrust line [N]
        # the weighted moments since the alarm: 1, x, z, x^2, x z, z^2, and of the thrust asked for: xd, xd^2
        S=np.zeros((n, 4, 8)),
        dead=np.zeros((n, 4), dtype=np.bool_),  # latched: not responding to its command
        dead_t=np.zeros((n, 4)),  # evidence for it [s]
        onsets=np.zeros((n, 4), dtype=np.int64),  # alarms raised so far
        shape=np.zeros(
            (n, 4), dtype=np.int64
        ),  # the alarm's fit: 0 undecided, 1 a gain, 2 an offset; latched: its kind
        recur=np.zeros((n, 4), dtype=np.int64),  # alarms raised again after a healthy spell (intermittent)
        calm_t=np.zeros((n, 4)),  # time looking healthy since the last alarm [s]
        alarm_t=np.zeros((n, 4)),  # time since the current alarm was raised [s]
        lam_rep=np.ones((n, 4)),  # the reported (smoothed) effectiveness estimate
        lam_lo=np.ones((n, 4)),  # an intermittent motor's effectiveness in its active spells
        was_showing=np.zeros((n, 4), dtype=np.int64),
        f_prev=np.zeros((n, 4)),  # the last step's reconstructed thrust faults [N]
        thr_react=np.zeros(n),  # low-passed reaction torque of the reconstructed thrust changes [N m]
    )


@nb.njit(cache=True, nogil=True)
def diagnose(row0, row1, idx, D, first, Fb, dw, f, grounded, st, cfg, out):
    """One diagnosis step of the rows ``row0..row1-1`` (slots ``idx``; rows of ``out``, a :class:`DiagnosisOutput`)
    after the SMO's step (:func:`agents.quad_observer.smo_step`): ``D`` (k, 4) [N] the thrust the controller asked
    of each motor with the commands just applied; per row ``first`` the slot's first step, ``Fb`` (k, 4) [N] the
    nominal rotors' interval-average thrust, ``dw`` (k, 3) the nominal model's angular acceleration over the interval
    [rad/s^2], ``f`` (k, 4) [N] the reconstructed thrust faults, ``grounded`` (k,) the rows resting on the ground
    (their alarms, latches and their timers hold). ``st``: :class:`DiagnosisState`, ``cfg``:
    :class:`DiagnosisConfig` (plain tuples or named)."""
    st, cfg, out = DiagnosisState(*st), DiagnosisConfig(*cfg), DiagnosisOutput(*out)
    # the bundles' arrays as locals (read once: an attribute read in the loops would count a reference each time)
    Fd, xd_lpf, thr_dyn, over, detected, common = st.Fd, st.xd_lpf, st.thr_dyn, st.over, st.detected, st.common
    age, offset, x_lpf, S, dead, dead_t = st.age, st.offset, st.x_lpf, st.S, st.dead, st.dead_t
    onsets, shape, recur, calm_t, alarm_t = st.onsets, st.shape, st.recur, st.calm_t, st.alarm_t
    lam_rep, lam_lo, was_showing = st.lam_rep, st.lam_lo, st.was_showing
    J, lag, alpha, alpha_r, dt, thr, hold = cfg.J, cfg.lag, cfg.alpha, cfg.alpha_r, cfg.dt, cfg.thr, cfg.hold
    fmin, fmax, eps_j, Mtau, beta, k_cal0, k_cal1 = (
        cfg.fmin,
        cfg.fmax,
        cfg.eps_j,
        cfg.Mtau,
        cfg.beta,
        cfg.k_cal0,
        cfg.k_cal1,
    )
    thr_cal, calm_s, beta_lo, settle, gam, s1_min = (
        cfg.thr_cal,
        cfg.calm_s,
        cfg.beta_lo,
        cfg.settle,
        cfg.gam,
        cfg.s1_min,
    )
    var_min, dead_slope, dead_hold, react = cfg.var_min, cfg.dead_slope, cfg.dead_hold, cfg.react
    f_prev, thr_react = st.f_prev, st.thr_react
    lam_out, bias_out, det_out, clam_out, cbias_out = out.lam, out.bias, out.detected, out.comp_lam, out.comp_bias
    act_out, kind_out = out.compensate, out.kind
    rel = np.empty(4)
    srt = np.empty(4)
    tau_unc = np.empty(3)
    for j in range(row0, row1):
        k = idx[j]
        ud = D[j]
        if first[j]:
            for i in range(4):
                Fd[k, i] = ud[i]
        for i in range(4):
            # the nominal rotor driven by the thrust the controller asked for (what a responding motor produces once
            # compensated: the reference of the non-responding test)
            fbd, Fd[k, i] = rotor_step(ud[i], Fd[k, i], lag)
            xd_lpf[k, i] += alpha * (fbd - xd_lpf[k, i])
        # the torque the inertia uncertainty can explain: eps_J / (1 - eps_J) |J omega_dot| per axis, at the model's
        # angular acceleration over the interval (the inertia error is a constant factor, so the low-pass filter acts
        # on the signed torque: the bound is eps_J |LPF(J omega_dot)| per axis, not the much larger LPF(|J omega_dot|)
        # of a noisy command)
        J = J
        for i in range(3):
            dyn = J[i, 0] * dw[j, 0] + J[i, 1] * dw[j, 1] + J[i, 2] * dw[j, 2]
            thr_dyn[k, i] += alpha * (dyn - thr_dyn[k, i])
            tau_unc[i] = eps_j * abs(thr_dyn[k, i])
        # the yaw torque the rotors' inertia can explain: a motor whose produced thrust moves away from the nominal
        # rotor's (a fault's onset) accelerates its rotor, J_r dw/dt about z, which the nominal model does not
        # know; at the reconstructed thrust changes, low-passed like the residual (a margin of the motors other than
        # the suspect, below)
        mzr = 0.0
        for c in range(4):
            if not first[j]:
                mzr += react[c] * (f[j, c] - f_prev[k, c]) / (math.sqrt(max(Fb[j, c], fmin)) * dt)
            f_prev[k, c] = f[j, c]
        thr_react[k] += alpha * (mzr - thr_react[k])
        pending = 0
        for c in range(4):
            rel[c] = f[j, c] / max(Fb[j, c], fmin)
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
        # the motor that deviates most is the suspect; the others may read the suspect's rotor-inertia reaction
        # torque (a yaw pattern +-(1, 1, -1, -1)) and get it as margin
        suspect = 0
        for c in range(1, 4):
            if abs(rel[c] - med) > abs(rel[suspect] - med):
                suspect = c
        for c in range(4):
            unc = 0.0
            for i in range(3):
                unc += abs(Mtau[c, i]) * tau_unc[i]
            if c != suspect:
                unc += abs(Mtau[c, 2]) * abs(thr_react[k])
            unc /= max(Fb[j, c], fmin)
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
            bias_out[j, c] = f[j, c]
            was = detected[k, c]
            # detection and isolation: a CUSUM of the excess over the threshold (Page's test), raised at ``hold``
            # (relative thrust x seconds), cleared when the sum is back at 0; capped at 6 hold, so a flagged fault
            # rides through a manoeuvre's raised threshold and an ended one (intermittent) clears within ~1 s
            dev = abs(lam - 1.0)
            if not grounded[j]:  # on the ground the free-flight model does not hold: the alarm holds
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
            x_lpf[k, c] += alpha * (Fb[j, c] - x_lpf[k, c])
            xc = x_lpf[k, c]  # a healthy motor's produced thrust in that frame (lambda = (1 + r) / scale = z / x)
            zc = (x_lpf[k, c] + f[j, c]) / scale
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
            if not grounded[j]:  # the latch test holds with the alarm on the ground
                if detected[k, c] and (still or high or limp):
                    dead_t[k, c] += dt
                else:
                    dead_t[k, c] = max(dead_t[k, c] - dt, 0.0)
                if not dead[k, c] and dead_t[k, c] >= dead_hold:
                    dead[k, c] = (
                        True  # latched; its command is held steady from now on (agents.compensation.compensate_one)
                    )
                    S[k, c, :] = 0.0  # the fit restarts: the produced thrust's spread under that steady command
                elif dead[k, c] and fitted and S[k, c, 5] / s1 - mz * mz >= var_min and abs(zc - xc) < abs(mz - mx):
                    # under a steady command a stuck motor's thrust stays put and a float or hard-over one's moves away
                    # from it (a dead rotor coasting down on its drag, a hard-over one spinning up at its slew limit);
                    # this one's moved as much as a fit's excitation towards what it is asked (an intermittent fault
                    # switching, a weak motor settling at its command): it responds, the latch is released and its fit
                    # restarts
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
                cbias_out[j, c] = min(max(zc, 0.0), fmax)  # what a motor can produce: [0, F_max]
                act_out[j, c] = True
                # read from its produced thrust, with hysteresis (a hard-over rotor hangs near the battery's maximum,
                # a dead one coasting down passes through the stuck band once): kept until the thrust is 10 % of
                # F_max beyond the boundary it crossed
                was_kind = shape[k, c]
                if was_kind == HARD_OVER and zc > 0.8 * fmax:
                    kind = HARD_OVER
                elif was_kind == FLOAT and zc < 0.2 * fmax:
                    kind = FLOAT
                else:
                    kind = FLOAT if zc < 0.1 * fmax else (HARD_OVER if zc > 0.9 * fmax else STUCK)
                shape[k, c] = kind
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
