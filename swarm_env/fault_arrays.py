"""The faults of a batch as arrays: :class:`FaultArrays`, drawing them from a :class:`~swarm_env.faults.FaultProcess`
and evaluating them now.

:mod:`swarm_env.faults` describes faults (the user's :class:`~swarm_env.faults.FaultSpec` and
:class:`~swarm_env.faults.FaultProcess`, the kind codes and the model); this module holds what the simulator runs
on: one :class:`FaultArrays` per batch, written at every episode reset from a fixed schedule
(:meth:`FaultArrays.set_fault`) or from the process's draw (:func:`draw_faults`, :func:`write_drawn_faults`), read
by the physics kernel every substep and by :func:`fault_now` for the readouts.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .faults import (
    BIAS,
    FLOAT,
    HARD_OVER,
    INCIPIENT,
    INTERMITTENT,
    KIND_CODE,
    LOE,
    NONE,
    OVER,
    PROPELLER,
    STUCK,
    FaultProcess,
    FaultSpec,
)
from .ground import WHEEL_FAULT_KINDS

FAULT_UNIFORMS = 27
"""Uniforms in [0, 1) per vehicle that one episode's fault draw consumes (:func:`draw_faults`):
``[0]`` faulty?, ``[1]`` cap key, ``[2]`` number of motors, ``[3:7]`` motor keys, then 5 per motor
(rear, front, left, right) ``[7 + 5 k : 12 + 5 k]``: kind, onset, magnitude, two dwell/ramp durations."""


class FaultArrays(NamedTuple):
    """Per-episode fault description of a batch, arrays of shape (E, N, 4) (env, follower, motor), or (B, 4)
    flat per vehicle as the kernels take them (a named tuple: numba kernels take it as one argument).

    ``lam``/``bias`` are the fault targets (the kernel updates them for stuck faults at onset),
    ``onset`` is inf for healthy motors, ``inv_ramp``/``a0`` shape the incipient ramp, ``gate`` is the
    intermittent Markov gate, ``stuck`` flags a pending stuck capture, ``p_off``/``p_on`` are the
    per-control-step switching probabilities of intermittent gates, ``prop`` is 1 where the fault acts on
    the propeller (``k_f``, ``k_m``) and 0 where it acts on the command.
    """

    kind: np.ndarray
    lam: np.ndarray
    bias: np.ndarray
    onset: np.ndarray
    inv_ramp: np.ndarray
    a0: np.ndarray
    gate: np.ndarray
    stuck: np.ndarray
    magnitude: np.ndarray
    p_off: np.ndarray
    p_on: np.ndarray
    prop: np.ndarray

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The array fields, in declaration order."""
        return cls._fields

    @classmethod
    def empty(cls, num_envs: int, num_vehicles: int) -> FaultArrays:
        """Healthy motors everywhere."""
        shape = (num_envs, num_vehicles, 4)
        return cls(
            kind=np.zeros(shape, dtype=np.int8),
            lam=np.ones(shape),
            bias=np.zeros(shape),
            onset=np.full(shape, np.inf),
            inv_ramp=np.zeros(shape),
            a0=np.ones(shape),
            gate=np.ones(shape),
            stuck=np.zeros(shape),
            magnitude=np.full(shape, np.nan),
            p_off=np.zeros(shape),
            p_on=np.zeros(shape),
            prop=np.zeros(shape),
        )

    def flat(self) -> FaultArrays:
        """Views of the fields as (B, 4) arrays, one row per vehicle (the kernels' layout)."""
        return FaultArrays(*(a.reshape(-1, 4) for a in self))

    def set_fault(self, e: int, spec: FaultSpec, control_dt: float, max_thrust: float) -> None:
        """Write one fault into env ``e`` (``max_thrust``: the command a hard-over motor is pinned at)."""
        v, k, code = spec.vehicle, spec.motor, spec.code
        self.kind[e, v, k] = code
        self.onset[e, v, k] = spec.onset_s
        self.magnitude[e, v, k] = np.nan if spec.magnitude is None else spec.magnitude
        self.inv_ramp[e, v, k] = 0.0
        self.a0[e, v, k] = 1.0
        self.gate[e, v, k] = 1.0
        self.stuck[e, v, k] = 0.0
        self.lam[e, v, k] = 1.0
        self.bias[e, v, k] = 0.0
        self.prop[e, v, k] = 1.0 if code == PROPELLER else 0.0
        if code in (LOE, OVER, INTERMITTENT, INCIPIENT, PROPELLER):
            self.lam[e, v, k] = spec.magnitude
        if code == BIAS:
            self.bias[e, v, k] = spec.magnitude
        elif code in (STUCK, FLOAT, HARD_OVER):
            self.lam[e, v, k] = 0.0
            self.bias[e, v, k] = max_thrust if code == HARD_OVER else 0.0
            self.stuck[e, v, k] = 1.0 if code == STUCK else 0.0
        if code == INCIPIENT:
            self.inv_ramp[e, v, k] = 1.0 / spec.ramp_s
            self.a0[e, v, k] = 0.0
        if code == INTERMITTENT:
            self.p_off[e, v, k] = 1.0 - math.exp(-control_dt / spec.mean_active_s)
            self.p_on[e, v, k] = 1.0 - math.exp(-control_dt / spec.mean_inactive_s)


class FaultDraw(NamedTuple):
    """The faults of ``n`` episodes drawn by :func:`draw_faults`, arrays of shape (n, N, 4): ``failed`` (bool),
    ``kind`` (index into ``process.kinds``), ``code`` (the kind's code, NONE where healthy), ``onset`` (inf where
    healthy), ``magnitude`` (NaN where healthy or the kind has none), ``extra1`` (intermittent mean_active_s,
    incipient ramp_s), ``extra2`` (intermittent mean_inactive_s), NaN where unused."""

    failed: np.ndarray
    kind: np.ndarray
    code: np.ndarray
    onset: np.ndarray
    magnitude: np.ndarray
    extra1: np.ndarray
    extra2: np.ndarray

    def rows(self, k: int) -> FaultDraw:
        """The draw of episode ``k`` alone (arrays of shape (1, N, 4), views)."""
        return FaultDraw(*(a[k : k + 1] for a in self))


class _KindTables(NamedTuple):
    """Per kind of a process's ``kinds`` (index ``k``): the weights' CDF, the CDF of the kinds a ground robot's
    wheel can have (:data:`~swarm_env.ground.WHEEL_FAULT_KINDS`; all 2.0, never reached, when the process has
    none), the kind codes, (low, span) of the magnitude and the two durations (NaN where the kind has none)."""

    cdf: np.ndarray
    wheel_cdf: np.ndarray
    codes: np.ndarray
    magnitude_lo: np.ndarray
    magnitude_span: np.ndarray
    extra1_lo: np.ndarray
    extra1_span: np.ndarray
    extra2_lo: np.ndarray
    extra2_span: np.ndarray


class _DrawRule(NamedTuple):
    """A process's scalar draw rules: faulty probability, the cap (N without one), motors ``lo..hi``, onset range,
    whether a wheel can draw a kind of the process."""

    prob: float
    cap: int
    lo: int
    hi: int
    onset_lo: float
    onset_hi: float
    wheels: bool


def draw_faults(process: FaultProcess, u: np.ndarray, ground: np.ndarray | None = None) -> FaultDraw:
    """The faults of ``n`` episodes drawn from ``process``, from uniforms ``u`` of shape ``(n, N,
    FAULT_UNIFORMS)`` (layout at :data:`FAULT_UNIFORMS`); every episode only uses its own row.

    * a vehicle is faulty if ``u0 < vehicle_fault_prob``; above ``max_faulty_vehicles`` faulty vehicles, those
      with the smallest cap keys ``u1`` stay faulty (a uniformly random subset of the faulty ones);
    * it fails ``lo + floor(u2 (hi - lo + 1))`` motors (uniform in ``motors_per_vehicle``), those with the
      smallest motor keys ``u3..u6`` (a uniformly random set of distinct motors);
    * a failing motor's kind is ``kinds[searchsorted(cdf, u, "right")]`` (as ``rng.choice(p=weights)``), and
      its onset, magnitude and durations are ``low + (high - low) u`` (as ``rng.uniform``) in their ranges;
    * a ground robot (``ground[v]``, (N,) bool; :mod:`swarm_env.ground`) fails at most its two wheels (motor
      entries 0-1: the smallest of the keys ``u3, u4``), each with a kind drawn over the process's wheel kinds
      alone (their weights renormalised, from the same uniform); a process without a wheel kind leaves it
      healthy. The other followers' draws do not change.
    """
    n, N, _ = u.shape
    ground = np.zeros(N, dtype=np.bool_) if ground is None else np.asarray(ground, dtype=np.bool_)
    cap = process.max_faulty_vehicles
    lo, hi = process.motors_per_vehicle
    olo, ohi = process.onset_s
    rule = _DrawRule(
        float(process.vehicle_fault_prob),
        N if cap is None else min(int(cap), N),
        int(lo),
        int(hi),
        float(olo),
        float(ohi),
        bool(_kind_tables(process)[0].wheel_cdf[-1] <= 1.0),
    )
    shape = (n, N, 4)
    out = FaultDraw(
        failed=np.empty(shape, dtype=np.bool_),
        kind=np.empty(shape, dtype=np.int64),
        code=np.empty(shape, dtype=np.int8),
        onset=np.empty(shape),
        magnitude=np.empty(shape),
        extra1=np.empty(shape),
        extra2=np.empty(shape),
    )
    _draw_kernel(u, rule, _kind_tables(process)[0], ground, out)
    return out


@nb.njit(cache=True)
def _draw_kernel(u, rule, tables, ground, out):
    """:func:`draw_faults`'s draw. A rank is the number of smaller keys (ties by index, as a stable sort;
    continuous uniforms never tie)."""
    n, N, _ = u.shape
    prob, cap, lo, hi, olo, ohi, wheels = rule
    all_cdf, wheel_cdf, codes, m_lo, m_span, x1_lo, x1_span, x2_lo, x2_span = tables
    failed, kind, code, onset, magnitude, extra1, extra2 = out
    nk = codes.size
    for e in range(n):
        for v in range(N):
            faulty = u[e, v, 0] < prob
            if faulty and cap < N:
                rank = 0
                for w in range(N):
                    if u[e, w, 0] < prob and (u[e, w, 1] < u[e, v, 1] or (u[e, w, 1] == u[e, v, 1] and w < v)):
                        rank += 1
                faulty = rank < cap
            n_motors = min(lo + np.int64(u[e, v, 2] * (hi - lo + 1)), hi)
            actuators = 4
            cdf = all_cdf
            if ground[v]:  # two wheels, wheel kinds only
                actuators = 2
                n_motors = min(n_motors, 2)
                cdf = wheel_cdf
                faulty = faulty and wheels
            for m in range(4):
                rank = 0
                for j in range(actuators):
                    if u[e, v, 3 + j] < u[e, v, 3 + m] or (u[e, v, 3 + j] == u[e, v, 3 + m] and j < m):
                        rank += 1
                f = faulty and m < actuators and rank < n_motors
                b = 7 + 5 * m
                k = 0
                while k < nk and cdf[k] <= u[e, v, b]:
                    k += 1
                k = min(k, nk - 1)
                failed[e, v, m] = f
                kind[e, v, m] = k
                if f:
                    code[e, v, m] = codes[k]
                    onset[e, v, m] = olo + (ohi - olo) * u[e, v, b + 1]
                    magnitude[e, v, m] = m_lo[k] + m_span[k] * u[e, v, b + 2]
                    extra1[e, v, m] = x1_lo[k] + x1_span[k] * u[e, v, b + 3]
                    extra2[e, v, m] = x2_lo[k] + x2_span[k] * u[e, v, b + 4]
                else:
                    code[e, v, m] = NONE
                    onset[e, v, m] = np.inf
                    magnitude[e, v, m] = np.nan
                    extra1[e, v, m] = np.nan
                    extra2[e, v, m] = np.nan


@functools.lru_cache(maxsize=64)
def _kind_tables(process: FaultProcess) -> tuple[_KindTables, list[str], list[tuple[str, ...]]]:
    """The kernel's :class:`_KindTables` of ``process.kinds``, the kinds' names and, per kind, the FaultSpec
    fields drawn (cached per process value; read only)."""
    kinds = [k for k, _ in process.kinds]
    cdf = np.cumsum([w for _, w in process.kinds])
    cdf /= cdf[-1]
    wheel_cdf = np.cumsum([w if k in WHEEL_FAULT_KINDS else 0.0 for k, w in process.kinds])
    wheel_cdf = wheel_cdf / wheel_cdf[-1] if wheel_cdf[-1] > 0 else np.full(len(kinds), 2.0)
    nan = (math.nan, math.nan)
    mag_range = {
        LOE: process.loss_of_effectiveness,
        OVER: process.over_effectiveness,
        BIAS: process.bias,
        INTERMITTENT: process.intermittent_effectiveness,
        INCIPIENT: process.incipient_final,
        PROPELLER: process.propeller,
    }
    x1_range = {INTERMITTENT: process.intermittent_mean_active_s, INCIPIENT: process.incipient_ramp_s}
    x2_range = {INTERMITTENT: process.intermittent_mean_inactive_s}
    codes = np.array([KIND_CODE[k] for k in kinds], dtype=np.int64)
    ranges = []
    for table in (mag_range, x1_range, x2_range):
        r = np.array([table.get(c, nan) for c in codes], dtype=float).reshape(len(codes), 2)
        ranges += [r[:, 0], r[:, 1] - r[:, 0]]
    drawn = {INTERMITTENT: ("magnitude", "mean_active_s", "mean_inactive_s"), INCIPIENT: ("magnitude", "ramp_s")}
    fields_drawn = [drawn.get(c, ("magnitude",) if c in mag_range else ()) for c in codes]
    return _KindTables(cdf, wheel_cdf, codes, *ranges), kinds, fields_drawn


def drawn_fault_specs(process: FaultProcess, draw: FaultDraw) -> list[tuple[FaultSpec, ...]]:
    """The FaultSpec tuples (by vehicle, then motor) of the episodes of :func:`draw_faults`."""
    _, names, drawn = _kind_tables(process)
    specs: list[list[FaultSpec]] = [[] for _ in range(draw.failed.shape[0])]
    idx = np.nonzero(draw.failed)
    values = (draw.kind, draw.onset, draw.magnitude, draw.extra1, draw.extra2)
    cols = [a.tolist() for a in idx] + [a[idx].tolist() for a in values]
    for e, v, m, ki, onset, mag, x1, x2 in zip(*cols, strict=True):
        kw = dict(zip(drawn[ki], (mag, x1, x2), strict=False))
        specs[e].append(FaultSpec._drawn(vehicle=v, motor=m, kind=names[ki], onset_s=onset, **kw))
    return [tuple(s) for s in specs]


@nb.njit(cache=True)
def write_drawn_faults(draw, control_dt, max_thrust, ids, faults):
    """Write the :class:`FaultArrays` fields of the episodes of :func:`draw_faults` (a :class:`FaultDraw`) into
    envs ``ids`` of ``faults`` (E, N, 4), as :meth:`FaultArrays.set_fault` writes each fault into a healthy env."""
    _, _, code, onset, magnitude, extra1, extra2 = draw
    f_kind, f_lam, f_bias, f_onset, f_inv_ramp, f_a0, f_gate, f_stuck, f_magnitude, f_p_off, f_p_on, f_prop = faults
    n, N, _ = code.shape
    for r in range(n):
        e = ids[r]
        for v in range(N):
            for m in range(4):
                c = code[r, v, m]
                mag = magnitude[r, v, m]
                f_kind[e, v, m] = c
                if c == LOE or c == OVER or c == INTERMITTENT or c == INCIPIENT or c == PROPELLER:
                    f_lam[e, v, m] = mag
                elif c == STUCK or c == FLOAT or c == HARD_OVER:
                    f_lam[e, v, m] = 0.0
                else:
                    f_lam[e, v, m] = 1.0
                f_bias[e, v, m] = max_thrust if c == HARD_OVER else (mag if c == BIAS else 0.0)
                f_onset[e, v, m] = onset[r, v, m]
                f_inv_ramp[e, v, m] = 1.0 / extra1[r, v, m] if c == INCIPIENT else 0.0
                f_a0[e, v, m] = 0.0 if c == INCIPIENT else 1.0
                f_gate[e, v, m] = 1.0
                f_stuck[e, v, m] = 1.0 if c == STUCK else 0.0
                f_magnitude[e, v, m] = mag
                if c == INTERMITTENT:  # math.exp, as set_fault (a fixed schedule of the same faults: the same gates)
                    f_p_off[e, v, m] = 1.0 - math.exp(-control_dt / extra1[r, v, m])
                    f_p_on[e, v, m] = 1.0 - math.exp(-control_dt / extra2[r, v, m])
                else:
                    f_p_off[e, v, m] = 0.0
                    f_p_on[e, v, m] = 0.0
                f_prop[e, v, m] = 1.0 if c == PROPELLER else 0.0


@nb.njit(cache=True)
def fault_now(steps, control_hz, N, faults, cmd, lam_out, bias_out):
    """Current ``(lambda, b)`` of every motor into ``lam_out``, ``bias_out`` (B, 4), from the flat (B, 4)
    :class:`FaultArrays` ``faults`` at each env's time ``steps / control_hz`` and the commands ``cmd`` (B, 4)
    (see ``SwarmSim.fault_state``)."""
    _, lam_t, bias_t, onset, inv_ramp, a0, gate, stuck, _, _, _, _ = faults
    for b in range(lam_t.shape[0]):
        t = steps[b // N] / control_hz
        for k in range(4):
            a = 0.0
            bt = bias_t[b, k]
            if t >= onset[b, k]:
                a = min(1.0, (t - onset[b, k]) * inv_ramp[b, k] + a0[b, k]) * gate[b, k]
                if stuck[b, k] > 0.5:
                    # onset after the last substep: the kernel captures the command at the next substep, the
                    # command the motor holds now
                    bt = cmd[b, k]
            lam_out[b, k] = 1.0 + (lam_t[b, k] - 1.0) * a
            bias_out[b, k] = bt * a
