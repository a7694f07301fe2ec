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

Each step of :meth:`QuadReducedOrderSMO.update` runs the SMO (:func:`smo_step`) and then the fault diagnosis
on its reconstruction (:func:`agents.diagnosis.diagnose`: detection, fault kind, latching), one numba kernel
per batch; the nominal model both predict with is :mod:`agents.quad_model`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numba as nb
import numpy as np

from swarm_env._deprecation import moved, renamed_kwargs
from swarm_env._validate import check_bool, check_real
from swarm_env.dynamics import ground_factor, rotation
from swarm_env.errors import ConfigError
from swarm_env.params import QuadParams

from .base import kernel_args, per_slot
from .diagnosis import DiagnosisConfig, DiagnosisOutput, DiagnosisState, diagnose, diagnosis_state
from .quad_model import (
    ATT,
    MEASURED,
    RATES,
    VEL,
    Y_DIM,
    NominalModel,
    nominal_model,
    rb_rates_one,
    reaction_torque,
    rotor_lag,
    rotor_step,
)
from .smo import SMODesign, design_reduced_order_smo

OUTPUT_BLOCKS = tuple(tuple(range(3 * b, 3 * b + 3)) for b in range(len(MEASURED)))
"""Rows of the measured state ``y`` with one switching term each: position, ground velocity, Euler angles, rates
(:data:`agents.quad_model.MEASURED`)."""

N_PHI = 2
"""The reconstruction ``w = [Phi (2); f (4)]``: the horizontal disturbance accelerations first, then the thrust
faults from ``w[N_PHI]``."""


def _linear_model(params: QuadParams):
    """Hover linearisation reordered to ``x = [F (4); y (12)]`` plus ``C, D, E, B`` of the design."""
    A16, B16 = params.hover_linearization(0.0)
    order = [12, 13, 14, 15] + list(range(12))  # motors first, then the rigid body
    A = A16[np.ix_(order, order)]
    B = B16[order]
    C = np.hstack([np.zeros((Y_DIM, 4)), np.eye(Y_DIM)])
    E = A[:, 0:4].copy()  # a thrust fault enters like the thrust itself...
    E[0:4] = 0.0  # ...but not the motor dynamics
    D = np.zeros((16, N_PHI))
    D[4 + VEL, 0] = D[4 + VEL + 1, 1] = 1.0  # horizontal accelerations
    return A, B, C, D, E


def quadrotor_smo_design(
    params: QuadParams, gamma_fault: float | None = None, gamma_dist: float = 2.0, margin: float = 0.1
) -> SMODesign:
    """The reduced-order SMO design (and its checked conditions) for a quadrotor of nominal ``params``.

    ``gamma_fault`` bounds ``||f||`` [N] (default ``2 F_max``: two motors each off by up to ``F_max``,
    ``sqrt(2) F_max``, plus what +-20 % mass can add, ``0.2 m g``), ``gamma_dist`` the horizontal disturbance
    acceleration [m/s^2], ``margin`` is Eq. 39's ``W``; ``rho_blocks`` holds Eq. 39's gain per
    :data:`OUTPUT_BLOCKS` (position and attitude carry no unknown input: ``W`` only).
    """
    A, B, C, D, E = _linear_model(params)
    return design_reduced_order_smo(
        A,
        C,
        D=D,
        E=E,
        B=B,
        lipschitz=0.0,
        gamma1=gamma_dist,
        gamma2=params.max_thrust * 2.0 if gamma_fault is None else gamma_fault,
        W=margin,
        blocks=OUTPUT_BLOCKS,
    )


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
        ground_height: below this measured height [m] the vehicle is taken to rest on the ground (after a landing
            or a descent the thrust could not stop): the ground carries part of its weight and holds its attitude,
            which the free-flight model reads as faults on every motor; no alarm is raised or cleared and no motor
            latched or released meanwhile (a weight-on-ground hold).
        ground_effect: the nominal rotors lift more near the ground (Cheeseman-Bennett, ``1 / (1 - (R / 4h)^2)``
            at the measured height ``h``, the nominal rotor radius ``R``): 11 % at 0.1 m, three times the detection
            threshold, and on every motor alike (False: free-air rotors, which read a low vehicle's healthy motors
            as over-effective).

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
    ground_height: float = 0.05
    ground_effect: bool = True

    def __post_init__(self) -> None:
        h = check_real(
            "ObserverGains", "ground_height", self.ground_height, 0.0, 10.0, unit="m", hint="0 turns the hold off"
        )
        object.__setattr__(self, "ground_height", h)
        object.__setattr__(self, "ground_effect", check_bool("ObserverGains", "ground_effect", self.ground_effect))


SMOConfig = namedtuple("SMOConfig", "model lag a a_inj rho delta alpha dt JM rge")
"""The SMO's fixed arrays and constants (built once per observer): the nominal model
(:class:`agents.quad_model.NominalModel`) and rotor lag (:class:`agents.quad_model.RotorLag`), the linear
output-error gain ``a`` [1/s] and its share ``a_inj`` in the equivalent injection (the boundary-layer correction),
Eq. 39's switching gain ``rho`` and its layer ``delta`` per row of ``y`` (12,), the injection filter's coefficient
``alpha``, ``dt`` [s], ``JM`` (3, 4) ``J^-1`` times the mixer's torque rows (a thrust fault's angular
acceleration), and the rotor radius ``rge`` [m] of the nominal rotors' ground effect (0: none;
``ObserverGains.ground_effect``)."""

SMOState = namedtuple("SMOState", "started F F_bar y_prev y_hat e v u_eq f_hat phi_hat")
"""Per-slot arrays of the SMO (first axis: the slot), see :func:`smo_state`."""


def smo_state(n: int) -> SMOState:
    """Fresh per-slot SMO arrays for ``n`` slots."""
    return SMOState(
        started=np.zeros(n, dtype=np.bool_),
        F=np.zeros((n, 4)),  # z1: the nominal rotors' thrust [N] (Eq. 36-37)
        F_bar=np.zeros((n, 4)),  # their interval-average thrust over the last step [N]
        y_prev=np.zeros((n, Y_DIM)),  # the last measured state
        y_hat=np.zeros((n, Y_DIM)),  # the output estimate
        e=np.zeros((n, Y_DIM)),  # the output error e_y
        v=np.zeros((n, Y_DIM)),  # the switching term (Eq. 54)
        u_eq=np.zeros((n, Y_DIM)),  # the filtered equivalent output injection
        f_hat=np.zeros((n, 4)),  # the reconstructed thrust faults [N] (Eq. 53)
        phi_hat=np.zeros((n, N_PHI)),  # the reconstructed horizontal disturbance accelerations [m/s^2] (Eq. 52)
    )


@nb.njit(cache=True, nogil=True)
def smo_step(row0, row1, idx, Y, U, st, cfg, first, Fb, dw, f):
    """One SMO step of the rows ``row0..row1-1`` (slots ``idx``; ``st``: :class:`SMOState`, ``cfg``:
    :class:`SMOConfig`, as plain tuples or named) with the measured states ``Y`` (k, 12) taken after the commands
    ``U`` (k, 4) [N] were held over the last step: the nominal rotors (``z1``, Eq. 37 with K = 0), the output
    estimator with the switching term per block (Eq. 54), the filtered equivalent injection and the reconstruction
    of ``[Phi; f]`` (Eq. 49-53) into ``st.phi_hat``, ``st.f_hat``. Per row, for the diagnosis: ``first`` (k,) the
    slot's first step, ``Fb`` (k, 4) the rotors' interval-average thrust [N], ``dw`` (k, 3) the nominal model's
    angular acceleration over the interval [rad/s^2], ``f`` (k, 4) the reconstructed thrust faults [N]."""
    st, cfg = SMOState(*st), SMOConfig(*cfg)
    # the bundles' arrays as locals
    started, F, F_bar, y_prev, y_hat = st.started, st.F, st.F_bar, st.y_prev, st.y_hat
    e_prev, v_prev, u_eq, f_hat, phi_hat = st.e, st.v, st.u_eq, st.f_hat, st.phi_hat
    model, lag, a, a_inj, rho, delta = NominalModel(*cfg.model), cfg.lag, cfg.a, cfg.a_inj, cfg.rho, cfg.delta
    alpha, dt, JM = cfg.alpha, cfg.dt, cfg.JM
    rates = np.empty(Y_DIM)
    F0 = np.empty(4)
    R = np.empty((3, 3))
    err = np.empty(Y_DIM)
    G6 = np.zeros((6, 6))
    b6 = np.empty(6)
    for j in range(row0, row1):
        k = idx[j]
        y = Y[j]
        u = U[j]
        first[j] = not started[k]
        if not started[k]:
            for i in range(4):
                F[k, i] = u[i]
            for i in range(Y_DIM):
                y_prev[k, i] = y[i]
                y_hat[k, i] = y[i]
                e_prev[k, i] = 0.0
                v_prev[k, i] = 0.0
                u_eq[k, i] = 0.0
        # the nominal rotors' ground effect at the measured height (Cheeseman-Bennett; the rotors taken at the centre's
        # height): near the ground every rotor lifts more than in free air, which is not a fault
        ge = ground_factor(-y_prev[k, 2], cfg.rge) if started[k] else 1.0
        for i in range(4):  # the nominal rotor driven by the command (z1)
            F0[i] = F[k, i]
            Fb[j, i], F[k, i] = rotor_step(u[i], F[k, i], lag)
            Fb[j, i] *= ge
            F_bar[k, i] = Fb[j, i]
        # prediction over the last interval: the known dynamics at the measured state (the reduced-order form),
        # with the motors' mean reaction torque over it
        rb_rates_one(y_prev[k], Fb[j], model, rates, R)
        mz = reaction_torque(F0, F[k], model.react, dt)
        for i in range(3):
            rates[RATES + i] += model.Jinv[i, 2] * mz
        if started[k]:
            for i in range(Y_DIM):  # A22s = -a I
                y_hat[k, i] += dt * (rates[i] + v_prev[k, i] + a * e_prev[k, i])
        for i in range(Y_DIM):
            err[i] = y[i] - y_hat[k, i]
        err[ATT + 2] = (err[ATT + 2] + math.pi) % (2.0 * math.pi) - math.pi
        # smooth switching term per block (Eq. 54; the blocks of OUTPUT_BLOCKS)
        for blk in range(len(MEASURED)):
            nrm = 0.0
            for i in range(3 * blk, 3 * blk + 3):
                nrm += err[i] * err[i]
            nrm = math.sqrt(nrm)
            for i in range(3 * blk, 3 * blk + 3):
                v_prev[k, i] = rho[i] * err[i] / (nrm + delta[i])
        # equivalent injection with the boundary-layer correction, low-pass filtered
        for i in range(Y_DIM):
            inj = v_prev[k, i] + a_inj * err[i]
            u_eq[k, i] += alpha * (inj - u_eq[k, i])
            e_prev[k, i] = err[i]
            y_prev[k, i] = y[i]
        started[k] = True
        # reconstruction (Eq. 49-53) at the measured attitude: rows vx, vy, vz, p, q, r; each thrust fault
        # pushes along -R e3 (the third column of R) and torques like its thrust
        r = rotation(y[ATT], y[ATT + 1], y[ATT + 2])
        G6[:, :] = 0.0
        G6[0, 0] = 1.0
        G6[1, 1] = 1.0
        for c in range(4):
            for i in range(3):
                G6[i, N_PHI + c] = -r[3 * i + 2] / model.m
                G6[3 + i, N_PHI + c] = JM[i, c]
        for i in range(3):
            b6[i] = u_eq[k, VEL + i]
            b6[3 + i] = u_eq[k, RATES + i]
        w = np.linalg.solve(G6, b6)
        for i in range(N_PHI):
            phi_hat[k, i] = w[i]
        for c in range(4):
            f_hat[k, c] = f[j, c] = w[N_PHI + c]
        for i in range(3):
            dw[j, i] = rates[RATES + i]


@nb.njit(cache=True, nogil=True)
def _observer_kernel(row0, row1, idx, Y, U, D, smo, smo_cfg, diag, diag_cfg, out):
    """Rows ``row0..row1-1``: the SMO step (:func:`smo_step`), then the diagnosis of its reconstruction
    (:func:`agents.diagnosis.diagnose`), for the slots ``idx`` with measurements ``Y``, applied commands ``U``
    and the thrusts ``D`` asked with them. The bundles come as plain tuples (:func:`agents.base.kernel_args`)."""
    n = Y.shape[0]  # the SMO's per-row results the diagnosis reads (this call's rows only are written)
    first, Fb, dw, f = np.empty(n, dtype=np.bool_), np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 4))
    smo_step(row0, row1, idx, Y, U, smo, smo_cfg, first, Fb, dw, f)
    grounded = np.empty(n, dtype=np.bool_)
    ground_h = DiagnosisConfig(*diag_cfg).ground_h
    for j in range(row0, row1):
        grounded[j] = -Y[j, 2] < ground_h  # the measured height, h = -z
    diagnose(row0, row1, idx, D, first, Fb, dw, f, grounded, diag, diag_cfg, out)


class QuadReducedOrderSMO:
    """Reduced-order SMO fault observer (batched over agents); see the module docstring.

    ``QuadReducedOrderSMO(params, dt, observer_gains=ObserverGains(...))`` (``gains=`` is the deprecated name).
    The per-slot arrays of the SMO (:class:`SMOState`) and of the diagnosis
    (:class:`agents.diagnosis.DiagnosisState`) are attributes of the same names, and ``kind`` (the fault kind
    reported, ``swarm_env.FAULT_KINDS`` codes)."""

    slot_state = (*SMOState._fields, *DiagnosisState._fields, "kind")

    @renamed_kwargs(gains="observer_gains")
    def __init__(
        self,
        params: QuadParams,
        dt: float,
        observer_gains: ObserverGains | None = None,
        correct_boundary_layer: bool = True,
    ) -> None:
        self.params = params
        self.dt = dt
        self.gains = g = observer_gains or ObserverGains()
        self.correct = correct_boundary_layer
        self.threaded = False  # big batches: the kernel in chunks on the worker pool (set by the owning policy)
        if not 0.0 <= g.a * dt < 1.0:
            raise ConfigError(f"ObserverGains.a = {g.a} with dt = {dt} s: need 0 <= a dt < 1 (a < {1.0 / dt:g} /s)")
        self.design = quadrotor_smo_design(params, g.fault_bound, g.disturbance_bound, g.margin)
        # Eq. 39 per block from the design, and the layer in which the sampled switching term is dead-beat
        self.rho = self.design.rho_blocks.copy()
        self.layer = dt * self.rho / (1.0 - g.a * dt)
        alpha = dt / (g.lpf_tau + dt)
        model = nominal_model(params)
        lag = rotor_lag(params, dt)
        fmax = params.max_thrust
        self._smo_cfg = SMOConfig(
            model=model,
            lag=lag,
            a=g.a,
            # error dynamics de = -a e + E f + D Phi - v, so E f + D Phi = v + a e where e is steady (the
            # boundary-layer correction of the equivalent injection)
            a_inj=g.a if self.correct else 0.0,
            rho=np.repeat(self.rho, 3),
            delta=np.repeat(self.layer, 3),
            alpha=alpha,
            dt=dt,
            rge=params.rotor_radius if g.ground_effect else 0.0,
            JM=np.linalg.solve(params.inertia_matrix(), params.mixer()[1:]),
        )
        gam = dt / (g.id_window_s + dt)
        k_cal0, k_cal1 = (int(round(t / dt)) for t in g.calibration_s)
        self._diag_cfg = DiagnosisConfig(
            J=model.J,
            lag=lag,
            alpha=alpha,
            alpha_r=dt / (g.report_tau + dt),
            dt=dt,
            thr=g.detect_threshold,
            hold=g.detect_hold_s,
            fmin=0.05 * fmax,
            fmax=fmax,
            eps_j=g.inertia_uncertainty / (1.0 - g.inertia_uncertainty),
            Mtau=np.ascontiguousarray(params.mixer_inverse()[:, 1:]),  # torques -> motor thrusts (4, 3)
            beta=dt / (g.common_tau + dt),
            k_cal0=k_cal0,
            k_cal1=k_cal1,
            thr_cal=g.gain_uncertainty,
            calm_s=g.intermittent_calm_s,
            beta_lo=dt / (g.intermittent_level_s + dt),
            settle=g.id_settle_s,
            gam=gam,
            s1_min=1.0 - (1.0 - gam) ** max(1, int(round(g.id_min_s / dt))),
            var_min=(g.excitation_min * fmax) ** 2,
            dead_slope=g.dead_slope,
            dead_hold=g.dead_hold_s,
            react=0.5 * model.react,  # J_r dw/dt = J_r dF/dt / (2 sqrt(k_f F))
            ground_h=g.ground_height,
        )
        self._smo_cfg_args, self._diag_cfg_args = kernel_args(self._smo_cfg), kernel_args(self._diag_cfg)

    def reset(self, n: int) -> None:
        self.n = n
        self._smo = smo_state(n)
        self._diag = diagnosis_state(n)
        self.kind = np.zeros((n, 4), dtype=np.int64)  # the fault kind reported (swarm_env.FAULT_KINDS codes)
        # the arrays under their names (slot_state): the bundles hold the same arrays, reset in place
        vars(self).update(self._smo._asdict())
        vars(self).update(self._diag._asdict())
        self._smo_args, self._diag_args = kernel_args(self._smo), kernel_args(self._diag)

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
        out = DiagnosisOutput(
            lam=np.empty((k, 4)),
            bias=np.empty((k, 4)),
            detected=np.empty((k, 4), dtype=np.bool_),
            comp_lam=np.empty((k, 4)),
            comp_bias=np.empty((k, 4)),
            compensate=np.empty((k, 4), dtype=np.bool_),
            kind=np.empty((k, 4), dtype=np.int64),
        )
        u_applied = np.ascontiguousarray(u_applied, dtype=float)
        desired = u_applied if desired is None else np.ascontiguousarray(desired, dtype=float)
        if desired.shape != u_applied.shape or not np.isfinite(desired).all():
            what = f"shape {desired.shape}" if desired.shape != u_applied.shape else "a non-finite value"
            raise ConfigError(
                f"QuadReducedOrderSMO.update: desired has {what} (the commands: {u_applied.shape}); "
                f"pass one finite thrust [N] per motor and agent, or None"
            )
        y = np.ascontiguousarray(y, dtype=float)
        per_slot(
            _observer_kernel,
            k,
            idx,
            y,
            u_applied,
            desired,
            self._smo_args,
            self._smo_cfg_args,
            self._diag_args,
            self._diag_cfg_args,
            tuple(out),
            threaded=self.threaded,
        )
        self.kind[idx] = out.kind
        self.model = (out.comp_lam, out.comp_bias, out.compensate)
        return out.lam, out.bias, out.detected


__getattr__ = moved(__name__, {"LAM_MIN": "agents.diagnosis:LAM_MIN"})
