"""The paper's fault-tolerant cascade as policies: formation PI law -> integral SMC -> allocation ->
compensation with the observer's fault estimate (Eq. 55-56).

Policies (``agents.make(name, env)``):

* ``smo_ftc``: the reference policy, reduced-order SMO fault estimates (``agents.quad_observer``).
* ``nominal``: the same cascade without observer and compensation.
* ``oracle_ftc``: compensates with the true fault read from ``infos`` (privileged upper bound).

Compensation, the well-posed form of Eq. 55-56 for thrust faults: a motor with effectiveness
``lambda`` and bias ``b`` produces ``lambda F + b``, so commanding ``(F_des - b_hat) / lambda_hat`` restores
the desired thrust; for the motors it has flagged the observer supplies ``(lambda_hat, b_hat)`` by fault kind
(a gain, an offset, a motor that does not respond, an intermittent one; ``QuadReducedOrderSMO.model``), the
command is saturated to ``[0, F_max]``, and the allocation works within the produced-thrust range each fault
leaves. The paper's ``-B^T (B B^T)^-1 (D Phi + E f)``
needs ``B B^T`` invertible, which fails for the tall ``B`` (16 x 4); the per-motor inverse is the exact
solution for faults on the thrusts.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from swarm_env import OBS_LAYOUT

from .allocation import SAT_NONE, SAT_YAW, allocate_one, tilt_thrust_one
from .base import Policy, applied_thrust, per_slot, split_observation
from .ismc import IntegralSMC, ISMCGains, ismc_step_one
from .outer_loop import FormationGains, FormationLoop, formation_step_one, slot_tracking
from .quad_observer import ObserverGains, QuadReducedOrderSMO
from .relaxed_hover import RelaxedHoverGains, design, lag_tilt_torques, relaxed_hover_one
from .safety import SeparationGains, separation_filter

# observation columns used by the cascade kernel (swarm_env.OBS_LAYOUT), passed as an argument
_COLS = np.array(
    [OBS_LAYOUT[k].start for k in ("position", "velocity", "attitude", "rates", "formation_error", "leader_position",
                                   "leader_heading", "leader_speed", "leader_turn_rate", "slot")],
    dtype=np.int64,
)  # fmt: skip


LAM_DEAD = 0.05
"""Below this effectiveness a motor is treated as not responding to its command (stuck, float, hard-over):
its produced thrust is fixed at its bias."""


@nb.njit(cache=True)
def fault_limits_one(lam, bias, active, fmax, lo, hi):
    """Produced-thrust limits (4,) of each motor: ``[b, lambda F_max + b]`` where a fault is compensated
    (``active``), the single value ``b`` for a motor that no longer responds, ``[0, F_max]`` otherwise."""
    for i in range(4):
        if not active[i]:
            lo[i] = 0.0
            hi[i] = fmax
        elif lam[i] < LAM_DEAD:
            lo[i] = max(bias[i], 0.0)
            hi[i] = lo[i]
        else:
            lo[i] = max(bias[i], 0.0)
            hi[i] = max(min(lam[i], 2.0) * fmax + bias[i], lo[i])


@nb.njit(cache=True)
def compensate_one(F_eff, lam, bias, active, fmax, hold, out):
    """Eq. 55-56 for thrust faults: the commands that make motors with effectiveness ``lam`` and bias ``bias``
    produce ``F_eff`` where ``active``, ``(F_eff - b) / lambda``; saturated to ``[0, F_max]``. A motor taken for
    one that no longer responds is commanded ``hold`` (the hover thrust): its command does not matter if it is
    right, and if it is wrong a steady command keeps the motor at a steady thrust that the observer then reads
    (commanding the thrust it was believed to produce would walk a responding weak motor down to zero), or shows
    it switching (an intermittent one), which releases the latch (``agents.quad_observer``)."""
    for i in range(4):
        c = F_eff[i]
        if active[i]:
            c = hold if lam[i] < LAM_DEAD else (F_eff[i] - bias[i]) / min(lam[i], 2.0)
        out[i] = min(max(c, 0.0), fmax)


def compensate(F_eff, lam_hat, bias_hat, active, fmax: float, hold: float):
    """Array form of :func:`compensate_one`: commands (k, 4) [N]; ``hold`` [N] the command of a motor that does
    not respond (the cascade uses the nominal hover thrust ``m g / 4``)."""
    F_eff = np.asarray(F_eff, dtype=float)
    out = np.empty_like(F_eff)
    for k in range(out.shape[0]):
        compensate_one(F_eff[k], lam_hat[k], bias_hat[k], active[k], fmax, hold, out[k])
    return out


@nb.njit(cache=True)
def _outer_kernel(idx, obs, cols, d, dt, fg, f_int, f_psi, f_init, acc_out, psi_ref_out, vw_out):
    """Outer loop (Eq. 22-24) of the rows: ``(V*, w*)``, the heading reference and the horizontal acceleration
    command of each (the separation filter may change the latter before the inner loop)."""
    p0, v0, a0, r0, e0, lp0, lh0, ls0, lw0, s0 = cols
    for j in range(idx.size):
        o = obs[j]
        ax, ay, psi_ref, vs, ws = formation_step_one(
            idx[j], o[e0], o[e0 + 1], o[s0], o[s0 + 1], o[a0 + 2], o[lh0], o[ls0], o[lw0], o[v0], o[v0 + 1], f_int,
            f_psi, f_init, d, dt, fg,
        )  # fmt: skip
        acc_out[j, 0] = ax
        acc_out[j, 1] = ay
        psi_ref_out[j] = psi_ref
        vw_out[j, 0] = vs
        vw_out[j, 1] = ws


@nb.njit(cache=True, nogil=True)
def _inner_kernel(row0, row1, idx, obs, cols, acc, psi_refs, vw, lam, bias, active, pinned, dt, fg, ig, iunc, ilim,
                  i_int, i_started, saturated, tau_hat, spins, K, lag, m, g, J, kw, L, Minv, fmax, yaw_max, cmd_out,
                  S_out, Fdes_out, yref_out):  # fmt: skip
    """Tilt references from the accelerations, inner loop (Eq. 26-31), allocation and compensation (Eq. 55-56);
    rows with a pinned motor (``pinned >= 0``) fly the thrust direction in relaxed hover (``agents.relaxed_hover``),
    the height loop's thrust with it."""
    p0, v0, a0, r0, e0, lp0, lh0, ls0, lw0, s0 = cols
    y_ref = np.empty(4)
    dy_ref = np.zeros(4)
    wrench = np.empty(4)
    lo = np.empty(4)
    hi = np.empty(4)
    layer = np.empty(4)
    for j in range(row0, row1):
        k = idx[j]
        o = obs[j]
        _, phi_ref, theta_ref = tilt_thrust_one(acc[j, 0], acc[j, 1], 0.0, o[a0 + 2], m, g, fg[9])
        y_ref[0] = -o[lp0 + 2]  # the leader's height
        y_ref[1] = phi_ref
        y_ref[2] = theta_ref
        y_ref[3] = psi_refs[j]
        dy_ref[3] = vw[j, 1]
        s = pinned[j]
        if s >= 0:  # relaxed hover: the attitude channels are not flown by the ISMC (no reference, no windup)
            for c in range(1, 4):
                y_ref[c] = o[a0 + c - 1]
            dy_ref[3] = 0.0
        ismc_step_one(k, o[p0 + 2], o[v0 + 2], o[a0 : a0 + 3], o[r0 : r0 + 3], y_ref, dy_ref, i_int, i_started,
                      saturated[k], ig, iunc, ilim, dt, m, g, J, kw, S_out[j], layer, wrench)  # fmt: skip
        # saturation-aware allocation in produced thrust, within the limits the estimated faults leave
        fault_limits_one(lam[j], bias[j], active[j], fmax, lo, hi)
        if s >= 0:
            relaxed_hover_one(s, o[a0 : a0 + 3], o[r0 : r0 + 3], acc[j, 0], acc[j, 1], wrench[0], tau_hat[k], spins, K,
                              fg[9], m, L, lag, lo, hi, lo[s], Fdes_out[j])  # fmt: skip
            saturated[k] = 1  # yaw free (SAT_YAW): its integrator holds
        else:
            mz = min(max(wrench[3], -yaw_max), yaw_max)  # the yaw headroom (ISMCGains.yaw_headroom)
            saturated[k] = allocate_one(wrench[0], wrench[1], wrench[2], mz, Minv, lo, hi, Fdes_out[j])
            if mz != wrench[3] and saturated[k] == SAT_NONE:
                saturated[k] = SAT_YAW  # its integrator holds
            # the tilt torques the thrusts asked produce, through the rotors' lag (relaxed hover starts from them)
            lag_tilt_torques(tau_hat[k], Fdes_out[j], L, lag)
        compensate_one(Fdes_out[j], lam[j], bias[j], active[j], fmax, 0.25 * m * g, cmd_out[j])
        for c in range(4):
            yref_out[j, c] = y_ref[c]


_P, _V = OBS_LAYOUT["position"].start, OBS_LAYOUT["velocity"].start
_LP, _LV = OBS_LAYOUT["leader_position"].start, OBS_LAYOUT["leader_velocity"].start
_LH, _LS, _LW = (OBS_LAYOUT[k].start for k in ("leader_heading", "leader_speed", "leader_turn_rate"))
_SL = OBS_LAYOUT["slot"].start


class FTCCascade(Policy):
    """``agents.make("nominal", env, formation_gains=..., ismc_gains=..., separation=SeparationGains(...),
    relaxed_hover=RelaxedHoverGains(...))``: the paper's cascade without fault compensation, with the inter-vehicle
    separation filter (``agents.safety``) between its outer and inner loops (``SeparationGains(enabled=False)``: the
    cascade as published). Subclasses add an observer (``smo_ftc``) or the true fault (``oracle_ftc``), and with
    it relaxed hover around a motor that does not respond (the nominal cascade never knows of one)."""

    name = "nominal"
    observer_cls = None
    slot_state = ("saturated", "lam_hat", "bias_hat", "detected", "acc_prev", "vel_prev", "dist_hat", "dist_started",
                  "fdes_prev", "tau_hat", "pinned", "acc_meas")

    def __init__(self, env, formation_gains: FormationGains | None = None, ismc_gains: ISMCGains | None = None,
                 observer_gains: ObserverGains | None = None, separation: SeparationGains | None = None,
                 relaxed_hover: RelaxedHoverGains | None = None, **params) -> None:  # fmt: skip
        self._fg, self._ig, self._og = formation_gains, ismc_gains, observer_gains
        self.separation = separation or SeparationGains()
        self._sep = self.separation.vector()
        self.relaxed_hover = relaxed_hover or RelaxedHoverGains()
        super().__init__(env, **params)
        self._followers = int(self.config.num_followers)
        p = self.params
        self._model = (p.mass, p.gravity, p.inertia_matrix(), np.array(p.drag_angular), p.mixer_inverse())
        self._spins, self._spin_K = design(p, self.dt, self.relaxed_hover)
        self._lag = float(np.exp(-self.dt * p.motor_bandwidth))

    def _reset_state(self) -> None:
        n = self.num_slots
        self.outer = FormationLoop(self.d, self.dt, self._fg)
        self.outer.reset(n)
        self.ismc = IntegralSMC(self.params, self.dt, self._ig)
        self.ismc.reset(n)
        self.saturated = np.zeros(n, dtype=np.int64)
        self.observer = self.observer_cls(self.params, self.dt, self._og) if self.observer_cls else None
        if self.observer is not None:
            self.observer.threaded = self.threaded
            self.observer.reset(n)
        self.lam_hat = np.ones((n, 4))
        self.bias_hat = np.zeros((n, 4))
        self.detected = np.zeros((n, 4), dtype=bool)
        self.acc_prev = np.zeros((n, 2))  # the last filtered horizontal acceleration command [m/s^2]
        self.vel_prev = np.zeros((n, 2))  # the horizontal velocity measured with it [m/s]
        self.dist_hat = np.zeros((n, 2))  # estimated disturbance acceleration: achieved - commanded [m/s^2]
        self.dist_started = np.zeros(n, dtype=bool)
        self.acc_meas = np.zeros((n, 2))  # measured horizontal acceleration, filtered with impaired_tau [m/s^2]
        self.fdes_prev = np.full((n, 4), np.nan)  # the thrusts the allocation asked for at the last step [N]
        self.tau_hat = np.zeros((n, 2))  # the tilt torques the last commands produce, through the rotors' lag [N m]
        self.pinned = np.full(n, -1, dtype=np.int64)  # the motor flown around in relaxed hover, -1: none
        self.last = {}

    def _components(self):
        return (self.outer, self.ismc) + ((self.observer,) if self.observer is not None else ())

    def _act(self, idx, obs, truth):
        lam, bias, active = self._fault_estimate(idx, obs, truth)
        k = len(idx)
        cmd, S, F_des, vw, y_ref = (np.empty((k, 4)), np.empty((k, 4)), np.empty((k, 4)), np.empty((k, 2)),
                                    np.empty((k, 4)))  # fmt: skip
        acc, psi_refs = np.empty((k, 2)), np.empty(k)
        m, g, J, kw, Minv = self._model
        _outer_kernel(idx, obs, _COLS, self.d, self.dt, self.outer.vector, self.outer.integral, self.outer.psi_ref,
                      self.outer.initialized, acc, psi_refs, vw)  # fmt: skip
        dead = np.asarray(active, dtype=bool) & (lam < LAM_DEAD)  # motors that do not respond, allocated around
        pinned = self._pinned(dead)
        spin = pinned >= 0
        if spin.any():  # relaxed hover: the slot is tracked holonomically (the heading spins)
            o = obs[spin]
            acc[spin] = slot_tracking(o[:, _P : _P + 2], o[:, _V : _V + 2], o[:, _LP : _LP + 2], o[:, _LV : _LV + 2],
                                      o[:, _LH], o[:, _LW], o[:, _SL : _SL + 2], self.d, self.outer.gains)  # fmt: skip
        self.pinned[idx] = pinned
        separating = np.zeros(k, dtype=np.int64)
        vel = np.ascontiguousarray(obs[:, _V : _V + 2])
        if self.separation.enabled:
            # the disturbance acceleration each follower has had: measured minus commanded, low-pass filtered
            started = self.dist_started[idx]
            d_new = (vel - self.vel_prev[idx]) / self.dt - self.acc_prev[idx]
            beta = self.dt / (self.separation.disturbance_tau + self.dt)
            d = np.where(started[:, None], self.dist_hat[idx] + beta * (d_new - self.dist_hat[idx]), 0.0)
            amax = self.separation.max_acc
            achieved = self.acc_prev[idx] + self.dist_hat[idx]
            self.dist_hat[idx] = d = np.clip(d, -amax, amax)
            # the measured acceleration, filtered fast: what a follower that does not follow its commands does
            a_new = d_new + self.acc_prev[idx]
            beta_f = self.dt / (self.separation.impaired_tau + self.dt)
            self.acc_meas[idx] = a_meas = np.where(started[:, None], self.acc_meas[idx] + beta_f * (a_new -
                                                   self.acc_meas[idx]), 0.0)  # fmt: skip
            self.dist_started[idx] = True
            # followers that cannot follow their commands: a motor that does not respond, allocated around
            impaired = dead.any(axis=1)
            achieved = np.where(impaired[:, None], np.clip(a_meas, -amax, amax), achieved)
            speed, turn, heading = obs[:, _LS], obs[:, _LW], obs[:, _LH]
            leader_acc = np.stack([-speed * turn * np.sin(heading), speed * turn * np.cos(heading)], axis=1)
            leader = np.concatenate([obs[:, _LP : _LP + 2], obs[:, _LV : _LV + 2]], axis=1)
            separation_filter(idx, self._followers, np.ascontiguousarray(obs[:, _P : _P + 2]), vel, leader, leader_acc,
                              np.ascontiguousarray(d), impaired, np.ascontiguousarray(achieved), acc, self._sep,
                              separating)  # fmt: skip
        self.acc_prev[idx] = acc
        self.vel_prev[idx] = vel
        per_slot(_inner_kernel, k, idx, obs, _COLS, acc, psi_refs, vw, lam, bias, active, pinned, self.dt,
                 self.outer.vector, self.ismc.G, self.ismc.unc, self.ismc.gains.integral_limit, self.ismc.integral,
                 self.ismc.started, self.saturated, self.tau_hat, self._spins, self._spin_K, self._lag, m, g, J, kw,
                 self.params.arm_length, Minv, self.fmax, self.ismc.yaw_max, cmd, S, F_des, y_ref,
                 threaded=self.threaded)  # fmt: skip
        # the last step's internals, rows in the order of the slots acted for (``slots``)
        self.fdes_prev[idx] = F_des
        self.last = {"slots": idx.copy(), "S": S, "F_des": F_des, "v_star": vw[:, 0], "w_star": vw[:, 1],
                     "y_ref": y_ref, "acc_ref": acc, "separating": separating}  # fmt: skip
        return cmd

    def _pinned(self, dead):
        """(k,) the motor each row flies around in relaxed hover (``agents.relaxed_hover``): the one motor that does
        not respond (``dead``: ``lambda < LAM_DEAD`` where compensated), -1 for none or two."""
        ok = self.relaxed_hover.enabled & (dead.sum(axis=1) == 1)
        return np.where(ok, np.argmax(dead, axis=1), -1).astype(np.int64)

    def _fault_estimate(self, idx, obs, truth):
        """``(lambda, bias, active)`` (k, 4) used for compensation; none for the nominal cascade."""
        k = len(idx)
        return np.ones((k, 4)), np.zeros((k, 4)), np.zeros((k, 4), dtype=np.bool_)


class SMOFTC(FTCCascade):
    """``agents.make("smo_ftc", env, observer_gains=ObserverGains(...), ...)``: the reference policy.

    The reduced-order SMO runs on every agent's measured state and applied command (both in the
    observation); flagged motors are compensated with the observer's produced-thrust model ``lambda F + b``
    (``QuadReducedOrderSMO.model``): the multiplicative reading of the estimate for a loss or gain, the additive one
    for a bias, a fixed produced thrust for a motor that does not respond (stuck, float, hard-over: allocated
    around), and an intermittent motor only while its fault shows. A vehicle with one motor that does not respond
    flies in relaxed hover (``agents.relaxed_hover``; ``relaxed_hover=RelaxedHoverGains(enabled=False)``: the
    Euler-angle loop with yaw given up): yaw spins free, the thrust direction is flown by a gain-scheduled LQR and
    the slot is tracked holonomically (``agents.outer_loop.slot_tracking``).
    """

    name = "smo_ftc"
    observer_cls = QuadReducedOrderSMO

    def _fault_estimate(self, idx, obs, truth):
        o = split_observation(obs)
        applied = applied_thrust(o, self.fmax)
        asked = self.fdes_prev[idx]  # what the commands just applied were to produce (a new slot: the commands)
        asked = np.where(np.isnan(asked), applied, asked)
        lam, bias, det = self.observer.update(idx, obs[:, :12], applied, desired=asked)
        self.lam_hat[idx], self.bias_hat[idx], self.detected[idx] = lam, bias, det
        return self.observer.model

    def fault_estimates(self):
        return self.lam_hat, self.detected

    def diagnostics(self) -> dict[str, dict[str, np.ndarray]]:
        return {
            a: {
                "effectiveness_hat": self.lam_hat[i].copy(),
                "bias_hat": self.bias_hat[i].copy(),
                "fault_detected": self.detected[i].copy(),
                "fault_kind": self.observer.kind[i].copy(),
                "thrust_hat": self.observer.F[i].copy(),
                "disturbance_hat": self.observer.phi_hat[i].copy(),
                "relaxed_hover_motor": int(self.pinned[i]),
            }
            for a, i in self.index.items()
        }


class OracleFTC(FTCCascade):
    """``agents.make("oracle_ftc", env)``: PRIVILEGED. Compensates with the true fault from ``infos``
    (``infos[agent]["fault_effectiveness"]``, ``["fault_bias"]``); an upper bound for what perfect fault
    estimation would give."""

    name = "oracle_ftc"
    privileged = True

    def _fault_estimate(self, idx, obs, truth):
        if truth is None:
            from swarm_env.errors import ConfigError

            raise ConfigError(
                "oracle_ftc reads the true fault: call policy.act(observations, infos), or policy.act_array(obs, "
                "truth={'effectiveness': ..., 'bias': ...})"
            )
        lam, bias = truth["effectiveness"], truth["bias"]
        active = (lam != 1.0) | (bias != 0.0)
        self.lam_hat[idx], self.bias_hat[idx], self.detected[idx] = lam, bias, active
        return lam, bias, active.astype(np.bool_)

    def diagnostics(self) -> dict[str, dict[str, np.ndarray]]:
        return {
            a: {"effectiveness_hat": self.lam_hat[i].copy(), "bias_hat": self.bias_hat[i].copy(),
                "fault_detected": self.detected[i].copy(), "relaxed_hover_motor": int(self.pinned[i])}
            for a, i in self.index.items()
        }  # fmt: skip
