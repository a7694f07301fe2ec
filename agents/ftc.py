"""The paper's fault-tolerant cascade as policies: formation PI law -> integral SMC -> allocation ->
compensation with the observer's fault estimate (Eq. 55-56, :mod:`agents.compensation`).

Policies (``agents.make(name, env)``):

* ``smo_ftc``: the reference policy, reduced-order SMO fault estimates (``agents.quad_observer``).
* ``nominal``: the same cascade without observer and compensation.
* ``oracle_ftc``: compensates with the true fault read from ``infos`` (privileged upper bound).

Between the outer and inner loops the inter-vehicle separation layer (:mod:`agents.safety`) filters the horizontal
acceleration commands; a vehicle with one motor that does not respond flies in relaxed hover
(:mod:`agents.relaxed_hover`).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

from swarm_env import OBS_LAYOUT
from swarm_env._deprecation import moved, renamed_attribute, renamed_kwargs
from swarm_env._validate import check_choice
from swarm_env.errors import ConfigError

from .allocation import SAT_NONE, SAT_YAW, allocate_one, tilt_thrust_one
from .base import Policy, kernel_args, per_slot
from .compensation import LAM_DEAD, compensate_one, fault_limits_one
from .ismc import IntegralSMC, ISMCConfig, ISMCGains, ismc_step_one
from .observation import applied_thrust, split_observation
from .outer_loop import (
    FORMATION_LAWS,
    FormationGains,
    FormationLoop,
    SlotTrackingGains,
    formation_step_one,
    slot_tracking_one,
)
from .quad_model import Y_DIM
from .quad_observer import ObserverGains, QuadReducedOrderSMO
from .relaxed_hover import (
    RelaxedHoverConfig,
    RelaxedHoverGains,
    kernel_config,
    lag_tilt_torques,
    relaxed_hover_one,
)
from .safety import SeparationGains, SeparationLayer

ObsColumns = namedtuple(
    "ObsColumns",
    "position velocity attitude rates formation_error leader_position leader_velocity leader_heading leader_speed "
    "leader_turn_rate leader_age slot",
)
"""First column of each observation block the cascade reads."""
COLS = ObsColumns(*(OBS_LAYOUT[name].start for name in ObsColumns._fields))
"""The columns of ``swarm_env.OBS_LAYOUT``, passed to the kernels as an argument."""
_COLS_ARGS = kernel_args(COLS)

InnerConfig = namedtuple("InnerConfig", "cols max_tilt yaw_max ismc hover Minv fmax")
"""The inner kernel's fixed arrays and constants: the observation columns (:data:`COLS`), the tilt limit [rad]
(``FormationGains.max_tilt_deg``), the largest yaw torque asked [N m] (``ISMCGains.yaw_headroom``), the integral
SMC's (:class:`agents.ismc.ISMCConfig`) and relaxed hover's (:class:`agents.relaxed_hover.RelaxedHoverConfig`)
kernel configurations, the inverse mixer and ``F_max`` [N]."""

InnerState = namedtuple("InnerState", "integral started saturated tau_hat")
"""The per-slot arrays the inner kernel updates: the ISMC's integrators and start flags, the allocation's saturation
code, the tilt torques the last commands produce [N m]."""

InnerOutput = namedtuple("InnerOutput", "cmd S F_des y_ref")
"""Per-row results (k, 4) of the inner kernel: thrust commands [N], sliding variables, the produced thrusts asked
of the allocation [N], the references ``(h, phi, theta, psi)``."""


LAW_CODES = {law: c for c, law in enumerate(FORMATION_LAWS)}
"""The kernels' code of each formation law (``agents.outer_loop.FORMATION_LAWS``)."""
_HOLONOMIC = LAW_CODES["holonomic"]


@nb.njit(cache=True)
def _outer_kernel(idx, obs, cols, d, dt, law, fg, sg, hg, pinned, f_int, f_psi, f_init, acc_out, psi_ref_out, vw_out):
    """Outer loop of the rows: the horizontal acceleration command (the separation filter may change it before
    the inner loop), the heading reference and the yaw-rate feed-forward of each. ``law`` (:data:`LAW_CODES`):
    holonomic slot tracking (``agents.outer_loop.slot_tracking_one``, gains ``sg``) or the paper's Eq. 22-24
    (``formation_step_one``, gains ``fg``; ``vw_out`` gets its ``(V*, w*)``). A row flying in relaxed hover
    (``pinned >= 0``: it spins in yaw, its heading means nothing) has its centre track the slot's under either law
    (gains ``hg``, ``agents.outer_loop.hover_tracking``)."""
    cols = ObsColumns(*cols)
    e0, s0, p0, v0, a0 = cols.formation_error, cols.slot, cols.position, cols.velocity, cols.attitude
    lp0, lh, ls, lw, la = (
        cols.leader_position,
        cols.leader_heading,
        cols.leader_speed,
        cols.leader_turn_rate,
        cols.leader_age,
    )
    msg = np.empty(6)
    for j in range(idx.size):
        o = obs[j]
        k = idx[j]
        msg[0], msg[1], msg[2], msg[3], msg[4], msg[5] = o[lp0], o[lp0 + 1], o[lh], o[ls], o[lw], o[la]
        ax = ay = heading = 0.0
        if law == _HOLONOMIC or pinned[j] >= 0:
            if pinned[j] >= 0:
                f, l, dcp, g = o[s0] - d, o[s0 + 1], 0.0, hg
            else:
                f, l, dcp, g = o[s0], o[s0 + 1], d, sg
            ax, ay, heading = slot_tracking_one(
                k, o[p0], o[p0 + 1], o[v0], o[v0 + 1], o[a0 + 2], msg, f, l, dcp, dt, f_int, g
            )
        if law == _HOLONOMIC:
            psi_ref = (heading + math.pi) % (2.0 * math.pi) - math.pi
            vs, ws = o[ls], o[lw]  # the leader's speed and turn rate: the yaw-rate feed-forward
        else:
            bx, by, psi_ref, vs, ws = formation_step_one(
                k,
                o[e0],
                o[e0 + 1],
                o[s0],
                o[s0 + 1],
                o[a0 + 2],
                o[lh],
                o[ls],
                o[lw],
                o[v0],
                o[v0 + 1],
                f_int,
                f_psi,
                f_init,
                d,
                dt,
                fg,
            )
            if pinned[j] < 0:
                ax, ay = bx, by
        acc_out[j, 0] = ax
        acc_out[j, 1] = ay
        psi_ref_out[j] = psi_ref
        vw_out[j, 0] = vs
        vw_out[j, 1] = ws


@nb.njit(cache=True, nogil=True)
def _inner_kernel(row0, row1, idx, obs, acc, psi_refs, vw, fault, pinned, st, cfg, out):
    """Tilt references from the accelerations, inner loop (Eq. 26-31), allocation and compensation (Eq. 55-56);
    rows with a pinned motor (``pinned >= 0``) fly the thrust direction in relaxed hover (``agents.relaxed_hover``),
    the height loop's thrust with it. ``fault``: the compensation model ``(lambda, bias, active)`` (k, 4) each;
    ``st``: :class:`InnerState`, ``cfg``: :class:`InnerConfig`, ``out``: :class:`InnerOutput`."""
    st, cfg, out = InnerState(*st), InnerConfig(*cfg), InnerOutput(*out)
    cols, ismc, hover = ObsColumns(*cfg.cols), ISMCConfig(*cfg.ismc), RelaxedHoverConfig(*cfg.hover)
    # the bundles' arrays and constants as locals
    lam, bias, active = fault
    integral, started, saturated, tau_hat = st.integral, st.started, st.saturated, st.tau_hat
    cmd_out, S_out, Fdes_out, yref_out = out.cmd, out.S, out.F_des, out.y_ref
    max_tilt, yaw_max, Minv, fmax = cfg.max_tilt, cfg.yaw_max, cfg.Minv, cfg.fmax
    a0, r0, p0, v0, lp0 = cols.attitude, cols.rates, cols.position, cols.velocity, cols.leader_position
    m, g, L, lag = ismc.m, ismc.g, hover.L, hover.lag
    y_ref = np.empty(4)
    dy_ref = np.zeros(4)
    wrench = np.empty(4)
    lo = np.empty(4)
    hi = np.empty(4)
    layer = np.empty(4)
    for j in range(row0, row1):
        k = idx[j]
        o = obs[j]
        _, phi_ref, theta_ref = tilt_thrust_one(acc[j, 0], acc[j, 1], 0.0, o[a0 + 2], m, g, max_tilt)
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
        ismc_step_one(
            k,
            o[p0 + 2],
            o[v0 + 2],
            o[a0 : a0 + 3],
            o[r0 : r0 + 3],
            y_ref,
            dy_ref,
            integral,
            started,
            saturated[k],
            ismc,
            S_out[j],
            layer,
            wrench,
        )
        # saturation-aware allocation in produced thrust, within the limits the estimated faults leave
        fault_limits_one(lam[j], bias[j], active[j], fmax, lo, hi)
        if s >= 0:
            relaxed_hover_one(
                s,
                o[a0 : a0 + 3],
                o[r0 : r0 + 3],
                acc[j, 0],
                acc[j, 1],
                wrench[0],
                tau_hat[k],
                hover,
                lo,
                hi,
                lo[s],
                Fdes_out[j],
            )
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


class FTCCascade(Policy):
    """``agents.make("nominal", env, formation_law="holonomic", slot_tracking_gains=SlotTrackingGains(...),
    formation_gains=FormationGains(...), ismc_gains=ISMCGains(...), separation_gains=SeparationGains(...),
    relaxed_hover_gains=RelaxedHoverGains(...))``: the paper's cascade without fault compensation, with the
    inter-vehicle separation filter (``agents.safety``) between its outer and inner loops
    (``SeparationGains(enabled=False)``: the cascade as published). ``formation_law`` (``agents.FORMATION_LAWS``):
    ``"holonomic"`` slot tracking (the default, ``slot_tracking_gains``) or the paper's unicycle law Eq. 22-24
    (``"paper"``, ``formation_gains``); ``last["v_star"]``, ``last["w_star"]`` are the paper law's ``(V*, w*)``,
    under the holonomic law the leader's speed and turn rate (the yaw-rate feed-forward). Subclasses add an observer
    (``smo_ftc``, ``observer_gains=ObserverGains(...)``) or the true fault (``oracle_ftc``), and with it relaxed
    hover around a motor that does not respond (the nominal cascade never knows of one). ``separation=`` and
    ``relaxed_hover=`` are the deprecated names of ``separation_gains=`` and ``relaxed_hover_gains=``."""

    name = "nominal"
    observer_cls = None
    slot_state = ("saturated", "lam_hat", "bias_hat", "detected", "fdes_prev", "tau_hat", "pinned")

    separation = renamed_attribute("separation", "separation_gains")
    relaxed_hover = renamed_attribute("relaxed_hover", "relaxed_hover_gains")

    @renamed_kwargs(separation="separation_gains", relaxed_hover="relaxed_hover_gains")
    def __init__(
        self,
        env,
        formation_gains: FormationGains | None = None,
        ismc_gains: ISMCGains | None = None,
        observer_gains: ObserverGains | None = None,
        separation_gains: SeparationGains | None = None,
        relaxed_hover_gains: RelaxedHoverGains | None = None,
        formation_law: str = "holonomic",
        slot_tracking_gains: SlotTrackingGains | None = None,
        **params,
    ) -> None:
        self.formation_law = check_choice(self.name, "formation_law", formation_law, FORMATION_LAWS, "formation laws")
        self._fg, self._ig, self._og = formation_gains, ismc_gains, observer_gains
        self.slot_tracking_gains = slot_tracking_gains or SlotTrackingGains()
        if self.formation_law == "holonomic":  # the position loop must be slower than the tilt it commands
            self.slot_tracking_gains.check_separation(min((ismc_gains or ISMCGains()).lam[1:3]))
        self.separation_gains = separation_gains or SeparationGains()
        self.relaxed_hover_gains = relaxed_hover_gains or RelaxedHoverGains()
        super().__init__(env, **params)

    def _reset_state(self) -> None:
        n = self.num_slots
        p = self.params
        self.outer = FormationLoop(self.d, self.dt, self._fg, self.slot_tracking_gains)
        self.outer.reset(n)
        self.ismc = IntegralSMC(p, self.dt, self._ig)
        self.ismc.reset(n)
        self.separation_layer = SeparationLayer(self.separation_gains, self.dt, int(self.config.num_followers))
        self.separation_layer.reset(n)
        self.saturated = np.zeros(n, dtype=np.int64)
        self.observer = self.observer_cls(p, self.dt, self._og) if self.observer_cls else None
        if self.observer is not None:
            self.observer.threaded = self.threaded
            self.observer.reset(n)
        self.lam_hat = np.ones((n, 4))
        self.bias_hat = np.zeros((n, 4))
        self.detected = np.zeros((n, 4), dtype=bool)
        self.fdes_prev = np.full((n, 4), np.nan)  # the thrusts the allocation asked for at the last step [N]
        self.tau_hat = np.zeros((n, 2))  # the tilt torques the last commands produce, through the rotors' lag [N m]
        self.pinned = np.full(n, -1, dtype=np.int64)  # the motor flown around in relaxed hover, -1: none
        self.last = {}
        max_tilt = math.radians(self.outer.gains.max_tilt_deg)
        self._inner_cfg = InnerConfig(
            cols=COLS,
            max_tilt=max_tilt,
            yaw_max=self.ismc.yaw_max,
            # the cascade's feedback linearisation: the airframe's angular drag only (IntegralSMC's own array
            # interface adds the rotors' aerodynamic damping, QuadParams.equivalent_angular_drag)
            ismc=self.ismc.kernel_config(p.inertia_matrix(), np.array(p.drag_angular)),
            hover=kernel_config(p, self.dt, self.relaxed_hover_gains, max_tilt),
            Minv=p.mixer_inverse(),
            fmax=self.fmax,
        )
        self._inner_state = InnerState(self.ismc.integral, self.ismc.started, self.saturated, self.tau_hat)
        self._inner_args = kernel_args(self._inner_state), kernel_args(self._inner_cfg)
        self._outer_gains = kernel_args((self.outer.vector, self.outer.slot_vector, self.outer.hover_vector))

    def _components(self):
        return (self.outer, self.ismc, self.separation_layer) + ((self.observer,) if self.observer is not None else ())

    def _act(self, idx, obs, truth):
        lam, bias, active = self._fault_estimate(idx, obs, truth)
        k = len(idx)
        out = InnerOutput(np.empty((k, 4)), np.empty((k, 4)), np.empty((k, 4)), np.empty((k, 4)))
        vw = np.empty((k, 2))
        acc, psi_refs = np.empty((k, 2)), np.empty(k)
        dead = np.asarray(active, dtype=bool) & (lam < LAM_DEAD)  # motors that do not respond, allocated around
        pinned = self._pinned(dead)
        _outer_kernel(
            idx,
            obs,
            _COLS_ARGS,
            self.d,
            self.dt,
            LAW_CODES[self.formation_law],
            *self._outer_gains,
            pinned,
            self.outer.integral,
            self.outer.psi_ref,
            self.outer.initialized,
            acc,
            psi_refs,
            vw,
        )
        self.pinned[idx] = pinned
        # followers that cannot follow their commands: a motor that does not respond, allocated around
        separating = self.separation_layer(idx, obs, acc, dead.any(axis=1))
        per_slot(
            _inner_kernel,
            k,
            idx,
            obs,
            acc,
            psi_refs,
            vw,
            (lam, bias, active),
            pinned,
            *self._inner_args,
            tuple(out),
            threaded=self.threaded,
        )
        # the last step's internals, rows in the order of the slots acted for (``slots``)
        self.fdes_prev[idx] = out.F_des
        self.last = {
            "slots": idx.copy(),
            "S": out.S,
            "F_des": out.F_des,
            "v_star": vw[:, 0],
            "w_star": vw[:, 1],
            "y_ref": out.y_ref,
            "acc_ref": acc,
            "separating": separating,
        }
        return out.cmd

    def _pinned(self, dead):
        """(k,) the motor each row flies around in relaxed hover (``agents.relaxed_hover``): the one motor that does
        not respond (``dead``: ``lambda < LAM_DEAD`` where compensated), -1 for none or two."""
        ok = self.relaxed_hover_gains.enabled & (dead.sum(axis=1) == 1)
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
    flies in relaxed hover (``agents.relaxed_hover``; ``relaxed_hover_gains=RelaxedHoverGains(enabled=False)``: the
    Euler-angle loop with yaw given up): yaw spins free, the thrust direction is flown by a gain-scheduled LQR and
    the slot's centre is tracked holonomically (``agents.outer_loop.slot_tracking_one``).
    """

    name = "smo_ftc"
    observer_cls = QuadReducedOrderSMO

    def _fault_estimate(self, idx, obs, truth):
        o = split_observation(obs)
        applied = applied_thrust(o, self.fmax)
        asked = self.fdes_prev[idx]  # what the commands just applied were to produce (a new slot: the commands)
        asked = np.where(np.isnan(asked), applied, asked)
        lam, bias, det = self.observer.update(idx, obs[:, :Y_DIM], applied, desired=asked)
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
            a: {
                "effectiveness_hat": self.lam_hat[i].copy(),
                "bias_hat": self.bias_hat[i].copy(),
                "fault_detected": self.detected[i].copy(),
                "relaxed_hover_motor": int(self.pinned[i]),
            }
            for a, i in self.index.items()
        }


__getattr__ = moved(__name__, {"compensate": "agents.compensation:compensate"})
