"""Actuator fault models, fixed fault schedules and the stochastic fault process.

Every fault acts on the thrust a motor produces (DESIGN.md section 2; paper Eq. 21 with thrust faults)::

    F_eff,k(t) = max(0, lambda_k(t) * F_k(t) + b_k(t))

where ``F_k`` is the motor's lagged thrust (times its true gain under parameter uncertainty) and
``(lambda, b) = (1, 0)`` while healthy. The kinds, with ``a(t)`` the activation (0 before onset):

===================== ============================== ==========================================
kind                  lambda(t), b(t) after onset    magnitude
===================== ============================== ==========================================
loss_of_effectiveness lambda = m                      0 < m < 1 (paper: rear motor 0.9)
over_effectiveness    lambda = m                      m > 1 (paper: right motor 1.05)
bias                  b = m                           newtons, |m| <= F_max
stuck                 lambda = 0, b = F_eff(onset)    produced thrust frozen at its onset value
float                 lambda = 0, b = 0               motor produces nothing
hard_over             lambda = 0, b = F_max * gain    motor pinned at full thrust
intermittent          lambda = 1 + (m - 1) g(t)       0 <= m < 1; g a two-state Markov gate
incipient             lambda = 1 + (m - 1) r(t)       0 <= m, r ramps 0 -> 1 over ``ramp_s``
===================== ============================== ==========================================

The intermittent gate starts active at onset and switches at control-step boundaries with
probabilities ``1 - exp(-dt / mean_active_s)`` (active -> healthy) and ``1 - exp(-dt / mean_inactive_s)``
(healthy -> active). Each motor carries at most one fault per episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from .errors import ConfigError
from .params import MOTOR_NAMES, motor_index

FAULT_KINDS: tuple[str, ...] = (
    "none",
    "loss_of_effectiveness",
    "over_effectiveness",
    "bias",
    "stuck",
    "float",
    "hard_over",
    "intermittent",
    "incipient",
)
"""Fault kind names; the index is the integer code used in arrays (0 = healthy)."""

KIND_CODE = {k: i for i, k in enumerate(FAULT_KINDS)}
NONE, LOE, OVER, BIAS, STUCK, FLOAT, HARD_OVER, INTERMITTENT, INCIPIENT = range(len(FAULT_KINDS))

_NEEDS_MAGNITUDE = {LOE, OVER, BIAS, INTERMITTENT, INCIPIENT}


def _check_kind(kind: str, where: str) -> int:
    if kind not in KIND_CODE or kind == "none":
        valid = ", ".join(FAULT_KINDS[1:])
        raise ConfigError(f"{where}: unknown fault kind {kind!r}; valid kinds are {valid}")
    return KIND_CODE[kind]


def _check_magnitude(code: int, magnitude: float | None, where: str, max_thrust: float | None = None) -> None:
    kind = FAULT_KINDS[code]
    if code not in _NEEDS_MAGNITUDE:
        if magnitude is not None:
            raise ConfigError(f"{where}: a {kind!r} fault takes no magnitude (got {magnitude!r}); omit it")
        return
    if magnitude is None or not math.isfinite(magnitude):
        raise ConfigError(f"{where}: a {kind!r} fault needs a finite magnitude, got {magnitude!r}")
    ok = {
        LOE: 0.0 < magnitude < 1.0,
        OVER: magnitude > 1.0,
        BIAS: max_thrust is None or abs(magnitude) <= max_thrust,
        INTERMITTENT: 0.0 <= magnitude < 1.0,
        INCIPIENT: magnitude >= 0.0 and magnitude != 1.0,
    }[code]
    if not ok:
        rule = {
            LOE: "0 < magnitude < 1 (remaining effectiveness)",
            OVER: "magnitude > 1 (e.g. 1.05 for the paper's 105 %)",
            BIAS: f"|magnitude| <= F_max = {max_thrust} N",
            INTERMITTENT: "0 <= magnitude < 1 (effectiveness while the gate is active)",
            INCIPIENT: "magnitude >= 0 and != 1 (final effectiveness of the ramp)",
        }[code]
        raise ConfigError(f"{where}: magnitude {magnitude!r} is invalid for a {kind!r} fault; need {rule}")


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled actuator fault.

    Attributes:
        vehicle: follower index (``uav_<vehicle>``).
        motor: motor index 0..3 or name (``"rear"``, ``"front"``, ``"left"``, ``"right"``, ``"u1"``..``"u4"``).
        kind: one of :data:`FAULT_KINDS` (not ``"none"``).
        onset_s: simulation time [s] at which the fault starts.
        magnitude: effectiveness (loss/over-effectiveness, intermittent, incipient final value) or bias
            [N]; must be omitted for ``stuck``, ``float`` and ``hard_over``.
        ramp_s: incipient faults: time [s] for lambda to ramp from 1 to ``magnitude``.
        mean_active_s, mean_inactive_s: intermittent faults: mean dwell times [s] of the gate.
    """

    vehicle: int
    motor: int | str
    kind: str
    onset_s: float
    magnitude: float | None = None
    ramp_s: float = 0.0
    mean_active_s: float = 0.5
    mean_inactive_s: float = 1.0

    def __post_init__(self) -> None:
        where = f"FaultSpec(vehicle={self.vehicle}, motor={self.motor!r}, kind={self.kind!r})"
        code = _check_kind(self.kind, where)
        object.__setattr__(self, "motor", motor_index(self.motor))
        if not isinstance(self.vehicle, (int, np.integer)) or self.vehicle < 0:
            raise ConfigError(f"{where}: vehicle must be a follower index >= 0, got {self.vehicle!r}")
        if not (math.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ConfigError(f"{where}: onset_s must be a finite time >= 0 [s], got {self.onset_s!r}")
        _check_magnitude(code, self.magnitude, where)
        if code == INCIPIENT and not (self.ramp_s > 0 and math.isfinite(self.ramp_s)):
            raise ConfigError(f"{where}: an incipient fault needs ramp_s > 0 [s], got {self.ramp_s!r}")
        if code == INTERMITTENT and not (self.mean_active_s > 0 and self.mean_inactive_s > 0):
            raise ConfigError(
                f"{where}: intermittent dwell times must be > 0 [s], got mean_active_s={self.mean_active_s}, "
                f"mean_inactive_s={self.mean_inactive_s}"
            )

    @property
    def code(self) -> int:
        return KIND_CODE[self.kind]


def _pair(value, name: str, lo: float = -math.inf, hi: float = math.inf) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"FaultProcess.{name} must be a (low, high) pair, got {value!r}") from None
    if not (lo <= a <= b <= hi) or not (math.isfinite(a) and math.isfinite(b)):
        raise ConfigError(f"FaultProcess.{name} must satisfy {lo} <= low <= high <= {hi}, got {value!r}")
    return a, b


@dataclass(frozen=True)
class FaultProcess:
    """Seeded stochastic fault process: what fails, how and when, drawn at every episode reset.

    For each follower, with probability ``vehicle_fault_prob`` (up to ``max_faulty_vehicles``), a number
    of distinct motors drawn uniformly from ``motors_per_vehicle`` fail. Each failing motor draws a kind
    from ``kinds`` (weights), an onset uniformly from ``onset_s`` and a magnitude uniformly from the
    range of its kind.

    Attributes:
        vehicle_fault_prob: probability that a follower has any fault in an episode.
        max_faulty_vehicles: cap on faulty followers per episode (``None``: no cap).
        motors_per_vehicle: (min, max) number of failing motors of a faulty follower, 1..4.
        kinds: ``((kind, weight), ...)`` relative weights of the fault kinds.
        onset_s: (low, high) onset time range [s].
        loss_of_effectiveness, over_effectiveness: effectiveness ranges.
        bias: bias range [N].
        intermittent_effectiveness: effectiveness while an intermittent gate is active.
        intermittent_mean_active_s, intermittent_mean_inactive_s: dwell-time ranges [s].
        incipient_final: final effectiveness range of incipient ramps; ``incipient_ramp_s`` their duration.
    """

    vehicle_fault_prob: float = 0.5
    max_faulty_vehicles: int | None = None
    motors_per_vehicle: tuple[int, int] = (1, 1)
    kinds: tuple[tuple[str, float], ...] = (
        ("loss_of_effectiveness", 4.0),
        ("over_effectiveness", 1.0),
        ("bias", 1.0),
        ("stuck", 1.0),
        ("intermittent", 1.0),
        ("incipient", 1.0),
    )
    onset_s: tuple[float, float] = (5.0, 25.0)
    loss_of_effectiveness: tuple[float, float] = (0.55, 0.9)
    over_effectiveness: tuple[float, float] = (1.03, 1.15)
    bias: tuple[float, float] = (-0.6, 0.6)
    intermittent_effectiveness: tuple[float, float] = (0.3, 0.8)
    intermittent_mean_active_s: tuple[float, float] = (0.2, 1.0)
    intermittent_mean_inactive_s: tuple[float, float] = (0.5, 2.0)
    incipient_final: tuple[float, float] = (0.5, 0.85)
    incipient_ramp_s: tuple[float, float] = (2.0, 10.0)

    def __post_init__(self) -> None:
        if not (0.0 <= self.vehicle_fault_prob <= 1.0):
            raise ConfigError(f"FaultProcess.vehicle_fault_prob must be in [0, 1], got {self.vehicle_fault_prob!r}")
        if self.max_faulty_vehicles is not None and self.max_faulty_vehicles < 0:
            raise ConfigError(f"FaultProcess.max_faulty_vehicles must be >= 0 or None, got {self.max_faulty_vehicles}")
        lo, hi = _pair(self.motors_per_vehicle, "motors_per_vehicle", 1, 4)
        if lo != int(lo) or hi != int(hi):
            raise ConfigError(f"FaultProcess.motors_per_vehicle must be integers, got {self.motors_per_vehicle}")
        object.__setattr__(self, "motors_per_vehicle", (int(lo), int(hi)))
        kinds = tuple(
            (str(k), float(w)) for k, w in (self.kinds.items() if isinstance(self.kinds, dict) else self.kinds)
        )
        for k, w in kinds:
            _check_kind(k, "FaultProcess.kinds")
            if not (w >= 0 and math.isfinite(w)):
                raise ConfigError(f"FaultProcess.kinds: weight of {k!r} must be >= 0, got {w}")
        if not kinds or sum(w for _, w in kinds) <= 0:
            raise ConfigError("FaultProcess.kinds needs at least one kind with a positive weight")
        object.__setattr__(self, "kinds", kinds)
        object.__setattr__(self, "onset_s", _pair(self.onset_s, "onset_s", 0.0))
        object.__setattr__(
            self, "loss_of_effectiveness", _pair(self.loss_of_effectiveness, "loss_of_effectiveness", 1e-9, 1 - 1e-9)
        )
        object.__setattr__(self, "over_effectiveness", _pair(self.over_effectiveness, "over_effectiveness", 1 + 1e-9))
        object.__setattr__(self, "bias", _pair(self.bias, "bias"))
        object.__setattr__(
            self,
            "intermittent_effectiveness",
            _pair(self.intermittent_effectiveness, "intermittent_effectiveness", 0.0, 1 - 1e-9),
        )
        for name in ("intermittent_mean_active_s", "intermittent_mean_inactive_s", "incipient_ramp_s"):
            object.__setattr__(self, name, _pair(getattr(self, name), name, 1e-6))
        object.__setattr__(self, "incipient_final", _pair(self.incipient_final, "incipient_final", 0.0, 1 - 1e-9))

    @property
    def possible_kinds(self) -> set[int]:
        return {KIND_CODE[k] for k, w in self.kinds if w > 0}


def normalize_faults(faults) -> FaultProcess | tuple[FaultSpec, ...] | None:
    """Coerce the user-facing ``faults`` value: ``None``/``()`` -> None, a FaultSpec or sequence of them
    -> a tuple, dicts -> FaultSpec/FaultProcess."""
    if faults is None or faults is False:
        return None
    if isinstance(faults, FaultProcess):
        return faults
    if isinstance(faults, FaultSpec):
        return (faults,)
    if isinstance(faults, dict):
        return FaultProcess(**faults)
    if isinstance(faults, Sequence) and not isinstance(faults, str):
        specs = tuple(FaultSpec(**f) if isinstance(f, dict) else f for f in faults)
        for s in specs:
            if not isinstance(s, FaultSpec):
                raise ConfigError(f"faults: a schedule must contain FaultSpec items, got {s!r}")
        seen = set()
        for s in specs:
            if (s.vehicle, s.motor) in seen:
                raise ConfigError(
                    f"faults: vehicle {s.vehicle} motor {MOTOR_NAMES[s.motor]!r} has more than one fault; "
                    f"each motor carries at most one fault per episode"
                )
            seen.add((s.vehicle, s.motor))
        return specs or None
    raise ConfigError(
        f"faults must be None, a FaultProcess, or a sequence of FaultSpec, got {type(faults).__name__}: {faults!r}"
    )


@dataclass
class FaultArrays:
    """Per-episode fault description of a batch, arrays of shape (E, N, 4) (env, follower, motor).

    ``lam``/``bias`` are the fault targets (the kernel updates them for stuck faults at onset),
    ``onset`` is inf for healthy motors, ``inv_ramp``/``a0`` shape the incipient ramp, ``gate`` is the
    intermittent Markov gate, ``stuck`` flags a pending stuck capture, ``p_off``/``p_on`` are the
    per-control-step switching probabilities of intermittent gates.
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

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The array fields, in declaration order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def empty(cls, num_envs: int, num_vehicles: int) -> FaultArrays:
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
        )

    def clear_env(self, e: int) -> None:
        self.kind[e] = NONE
        self.lam[e] = 1.0
        self.bias[e] = 0.0
        self.onset[e] = np.inf
        self.inv_ramp[e] = 0.0
        self.a0[e] = 1.0
        self.gate[e] = 1.0
        self.stuck[e] = 0.0
        self.magnitude[e] = np.nan
        self.p_off[e] = 0.0
        self.p_on[e] = 0.0

    def set_fault(self, e: int, spec: FaultSpec, control_dt: float, max_thrust: float, gain: float) -> None:
        """Write one fault into env ``e``. ``gain`` is the motor's true gain (hard-over pins at its max)."""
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
        if code in (LOE, OVER, INTERMITTENT, INCIPIENT):
            self.lam[e, v, k] = spec.magnitude
        if code == BIAS:
            self.bias[e, v, k] = spec.magnitude
        elif code in (STUCK, FLOAT, HARD_OVER):
            self.lam[e, v, k] = 0.0
            self.bias[e, v, k] = max_thrust * gain if code == HARD_OVER else 0.0
            self.stuck[e, v, k] = 1.0 if code == STUCK else 0.0
        if code == INCIPIENT:
            self.inv_ramp[e, v, k] = 1.0 / spec.ramp_s
            self.a0[e, v, k] = 0.0
        if code == INTERMITTENT:
            self.p_off[e, v, k] = 1.0 - math.exp(-control_dt / spec.mean_active_s)
            self.p_on[e, v, k] = 1.0 - math.exp(-control_dt / spec.mean_inactive_s)


def sample_faults(process: FaultProcess, num_vehicles: int, rng: np.random.Generator) -> tuple[FaultSpec, ...]:
    """Draw one episode's faults from ``process`` with ``rng`` (the env's episode generator)."""
    kinds = [k for k, _ in process.kinds]
    weights = np.array([w for _, w in process.kinds])
    weights = weights / weights.sum()
    faulty = np.flatnonzero(rng.random(num_vehicles) < process.vehicle_fault_prob)
    if process.max_faulty_vehicles is not None and faulty.size > process.max_faulty_vehicles:
        faulty = np.sort(rng.choice(faulty, size=process.max_faulty_vehicles, replace=False))
    specs: list[FaultSpec] = []
    lo, hi = process.motors_per_vehicle
    for v in faulty:
        n_motors = int(rng.integers(lo, hi + 1))
        motors = np.sort(rng.choice(4, size=n_motors, replace=False))
        for k in motors:
            kind = kinds[int(rng.choice(len(kinds), p=weights))]
            onset = float(rng.uniform(*process.onset_s))
            code = KIND_CODE[kind]
            kw: dict = {}
            if code == LOE:
                kw["magnitude"] = float(rng.uniform(*process.loss_of_effectiveness))
            elif code == OVER:
                kw["magnitude"] = float(rng.uniform(*process.over_effectiveness))
            elif code == BIAS:
                kw["magnitude"] = float(rng.uniform(*process.bias))
            elif code == INTERMITTENT:
                kw["magnitude"] = float(rng.uniform(*process.intermittent_effectiveness))
                kw["mean_active_s"] = float(rng.uniform(*process.intermittent_mean_active_s))
                kw["mean_inactive_s"] = float(rng.uniform(*process.intermittent_mean_inactive_s))
            elif code == INCIPIENT:
                kw["magnitude"] = float(rng.uniform(*process.incipient_final))
                kw["ramp_s"] = float(rng.uniform(*process.incipient_ramp_s))
            specs.append(FaultSpec(vehicle=int(v), motor=int(k), kind=kind, onset_s=onset, **kw))
    return tuple(specs)


def reference_effect(spec: FaultSpec, t: float, thrust: float, gate: float = 1.0, stuck_value: float = 0.0,
                     max_thrust: float = 6.0, gain: float = 1.0) -> float:  # fmt: skip
    """Produced thrust [N] of a motor with fault ``spec`` at time ``t`` (plain-Python reference model).

    ``thrust`` is the motor's lagged thrust state, ``gate`` the intermittent gate, ``stuck_value`` the
    produced thrust at the stuck fault's onset. The simulator's kernel must agree with this function.
    """
    healthy = max(0.0, gain * thrust)
    if t < spec.onset_s:
        return healthy
    m = spec.magnitude
    code = spec.code
    if code in (LOE, OVER):
        return max(0.0, m * gain * thrust)
    if code == BIAS:
        return max(0.0, gain * thrust + m)
    if code == STUCK:
        return stuck_value
    if code == FLOAT:
        return 0.0
    if code == HARD_OVER:
        return max_thrust * gain
    if code == INTERMITTENT:
        lam = 1.0 + (m - 1.0) * gate
        return max(0.0, lam * gain * thrust)
    if code == INCIPIENT:
        frac = min(1.0, (t - spec.onset_s) / spec.ramp_s)
        return max(0.0, (1.0 + (m - 1.0) * frac) * gain * thrust)
    raise AssertionError(code)
