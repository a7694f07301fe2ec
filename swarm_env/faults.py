"""Actuator fault models, fixed fault schedules and the stochastic fault process.

Faults act where they physically occur in the rotor-level actuator (``dynamics.py``, ``docs/model.md``).
The ESC turns the thrust command ``F_cmd`` into a rotor speed command, the rotor speed follows it with its
own spin-up/spin-down lag, and the rotor produces thrust ``k_f w^2`` (plus aerodynamic terms). With
``a(t)`` the activation (0 before onset, 1 after; ramps for incipient faults, a Markov gate for
intermittent ones), a motor's effectiveness ``lambda(t) = 1 + (lambda_target - 1) a(t)`` and bias
``b(t) = b_target a(t)`` act:

* on the **command** (ESC / motor faults): ``F_c = clip(lambda F_cmd + b, 0, F_max)`` and
  ``w_cmd = sqrt(F_c / k_f)``; the rotor then reaches the faulty speed at its own rate, so in steady state
  the produced thrust is ``lambda F_cmd + b`` (the paper's Eq. 21 fault, ``F_eff = lambda F``), never more
  than the rotor's maximum ``k_f w_max^2 = F_max`` (times its true gain);
* on the **propeller** (``propeller``): ``k_f``, ``k_m`` and the rotor's aerodynamic coefficients are
  scaled by ``lambda`` immediately (a chipped or broken blade changes the thrust at the current speed).

===================== ================================= ==========================================
kind                  after onset                       magnitude
===================== ================================= ==========================================
loss_of_effectiveness ESC/motor: lambda = m             0 < m < 1 (paper: rear motor 0.9)
over_effectiveness    ESC/motor: lambda = m             m > 1 (paper: right motor 1.05); capped by w_max
bias                  ESC/motor: b = m                  newtons of command, |m| <= F_max
stuck                 command frozen at its onset value (lambda = 0, b = F_cmd(onset)); the rotor settles
float                 command 0: the motor spins down at its spin-down rate
hard_over             command F_max: the motor spins up to w_max at its spin-up rate
intermittent          ESC/motor: lambda = 1 + (m - 1) g  0 <= m < 1; g a two-state Markov gate
incipient             ESC/motor: lambda = 1 + (m - 1) r  0 <= m, r ramps 0 -> 1 over ``ramp_s``
propeller             k_f, k_m x m (chipped/broken)     0 < m < 1 (remaining thrust per rotor speed^2)
===================== ================================= ==========================================

The intermittent gate starts active at onset and switches at control-step boundaries with
probabilities ``1 - exp(-dt / mean_active_s)`` (active -> healthy) and ``1 - exp(-dt / mean_inactive_s)``
(healthy -> active). Each motor carries at most one fault per episode.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields

import numba as nb
import numpy as np

from ._validate import MAX_EPISODE_S, check_int, check_pair, check_real, from_dict, is_bool, is_real, to_float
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
    "propeller",
)
"""Fault kind names; the index is the integer code used in arrays (0 = healthy)."""

KIND_CODE = {k: i for i, k in enumerate(FAULT_KINDS)}
NONE, LOE, OVER, BIAS, STUCK, FLOAT, HARD_OVER, INTERMITTENT, INCIPIENT, PROPELLER = range(len(FAULT_KINDS))

_NEEDS_MAGNITUDE = {LOE, OVER, BIAS, INTERMITTENT, INCIPIENT, PROPELLER}
COMMAND_FAULTS = frozenset({LOE, OVER, BIAS, STUCK, FLOAT, HARD_OVER, INTERMITTENT, INCIPIENT})
"""Kinds that act on the motor's command (ESC/motor); the other, ``propeller``, acts on the rotor's k_f and k_m."""


MAX_TIME_S = MAX_EPISODE_S
"""Upper bound [s] of every time in a fault config (the longest episode, ``ScenarioConfig.episode_seconds``)."""

MAX_OVER_EFFECTIVENESS = 10.0
"""Upper bound of an over-effectiveness (and incipient final) magnitude: 1000 % of the commanded thrust."""


def _check_kind(kind, where: str) -> int:
    if not isinstance(kind, str) or kind not in KIND_CODE or kind == "none":
        valid = ", ".join(FAULT_KINDS[1:])
        raise ConfigError(f"{where}: unknown fault kind {kind!r}; valid kinds are {valid}")
    return KIND_CODE[kind]


def _check_magnitude(code: int, magnitude, where: str, max_thrust: float | None = None) -> float | None:
    """Validate a fault's magnitude for its kind; returns it as a float (None for kinds without one)."""
    kind = FAULT_KINDS[code]
    if code not in _NEEDS_MAGNITUDE:
        if magnitude is not None:
            raise ConfigError(f"{where}: a {kind!r} fault takes no magnitude (got {magnitude!r}); omit it")
        return None
    if not is_real(magnitude) or not math.isfinite(to_float(magnitude)):
        raise ConfigError(
            f"{where}: FaultSpec.magnitude: a {kind!r} fault needs a finite magnitude, got {magnitude!r}"
            + ("" if magnitude is None or is_real(magnitude) else f" ({type(magnitude).__name__})")
        )
    magnitude = float(magnitude)
    ok = {
        LOE: 0.0 < magnitude < 1.0,
        OVER: 1.0 < magnitude <= MAX_OVER_EFFECTIVENESS,
        BIAS: max_thrust is None or abs(magnitude) <= max_thrust,
        INTERMITTENT: 0.0 <= magnitude < 1.0,
        INCIPIENT: 0.0 <= magnitude <= MAX_OVER_EFFECTIVENESS and magnitude != 1.0,
        PROPELLER: 0.0 < magnitude < 1.0,
    }[code]
    if not ok:
        rule = {
            LOE: "0 < magnitude < 1 (remaining effectiveness)",
            OVER: f"magnitude > 1 (e.g. 1.05 for the paper's 105 %) and <= {MAX_OVER_EFFECTIVENESS:g}",
            BIAS: f"|magnitude| <= F_max = {max_thrust} N",
            INTERMITTENT: "0 <= magnitude < 1 (effectiveness while the gate is active)",
            INCIPIENT: f"magnitude >= 0 and != 1 (final effectiveness of the ramp), <= {MAX_OVER_EFFECTIVENESS:g}",
            PROPELLER: "0 < magnitude < 1 (remaining thrust coefficient of the damaged propeller)",
        }[code]
        raise ConfigError(f"{where}: FaultSpec.magnitude {magnitude!r} is invalid for a {kind!r} fault; need {rule}")
    return magnitude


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
        where = f"FaultSpec(vehicle={self.vehicle!r}, motor={self.motor!r}, kind={self.kind!r})"
        set_ = object.__setattr__
        code = _check_kind(self.kind, f"{where}: FaultSpec.kind")
        set_(self, "kind", str(self.kind))
        if is_bool(self.motor):
            raise ConfigError(f"{where}: FaultSpec.motor must be an index 0..3 or a motor name, got {self.motor!r}")
        try:
            set_(self, "motor", motor_index(self.motor))
        except ConfigError as e:
            raise ConfigError(f"{where}: FaultSpec.motor: {e}") from None
        set_(self, "vehicle", check_int("FaultSpec", "vehicle", self.vehicle, 0,
                                        hint=f"a follower index (uav_<vehicle>) in {where}"))  # fmt: skip
        onset = check_real("FaultSpec", "onset_s", self.onset_s, 0.0, MAX_TIME_S, unit="s",
                           hint=f"the simulation time at which the fault starts, in {where}")  # fmt: skip
        set_(self, "onset_s", onset)
        set_(self, "magnitude", _check_magnitude(code, self.magnitude, where))
        if code == INCIPIENT and not (is_real(self.ramp_s) and 0 < to_float(self.ramp_s) <= MAX_TIME_S):
            raise ConfigError(
                f"{where}: FaultSpec.ramp_s: an incipient fault needs ramp_s > 0 [s] (at most {MAX_TIME_S:g}), "
                f"got {self.ramp_s!r}"
            )
        set_(self, "ramp_s", check_real("FaultSpec", "ramp_s", self.ramp_s, 0.0, MAX_TIME_S, unit="s",
                                        hint=f"in {where}"))  # fmt: skip
        for name in ("mean_active_s", "mean_inactive_s"):
            set_(self, name, check_real("FaultSpec", name, getattr(self, name), 0.0, MAX_TIME_S, lo_open=True,
                                        unit="s", hint=f"intermittent dwell time, in {where}"))  # fmt: skip

    @property
    def code(self) -> int:
        return KIND_CODE[self.kind]

    @classmethod
    def _drawn(cls, **fields) -> FaultSpec:
        """A spec drawn by :func:`sample_faults` from a validated :class:`FaultProcess`: every value already
        lies in its valid range, so the per-field checks (the bulk of an episode reset) are skipped."""
        spec = object.__new__(cls)
        for f in _SPEC_FIELDS:
            object.__setattr__(spec, f.name, fields.get(f.name, f.default))
        return spec


def _pair(value, name: str, lo: float | None = None, hi: float | None = None, unit: str = "") -> tuple[float, float]:
    return check_pair("FaultProcess", name, value, lo, hi, unit=unit)


def _check_kinds(value) -> tuple[tuple[str, float], ...]:
    what = "FaultProcess.kinds must be a non-empty sequence of (kind, weight) pairs (or a dict kind -> weight)"
    if isinstance(value, Mapping):
        items = list(value.items())
    elif isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise ConfigError(f"{what}, got {value!r} ({type(value).__name__})")
    else:
        items = list(value)
    kinds = []
    for item in items:
        if isinstance(item, (str, bytes)) or not isinstance(item, Iterable) or len(item := tuple(item)) != 2:
            raise ConfigError(f"{what}, got the item {item!r} in {value!r}")
        k, w = item
        _check_kind(k, "FaultProcess.kinds")
        w = check_real("FaultProcess", "kinds", w, 0.0, 1e6, hint=f"the relative weight of {k!r}")
        kinds.append((str(k), w))
    if not kinds or sum(w for _, w in kinds) <= 0:
        raise ConfigError("FaultProcess.kinds needs at least one kind with a positive weight")
    return tuple(kinds)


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
        propeller: remaining thrust-coefficient range of damaged propellers.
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
        ("propeller", 1.0),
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
    propeller: tuple[float, float] = (0.6, 0.9)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "vehicle_fault_prob", check_real("FaultProcess", "vehicle_fault_prob", self.vehicle_fault_prob,
                                                    0.0, 1.0))  # fmt: skip
        set_(self, "max_faulty_vehicles", check_int("FaultProcess", "max_faulty_vehicles", self.max_faulty_vehicles,
                                                    0, allow_none=True, hint="None for no cap"))  # fmt: skip
        set_(self, "motors_per_vehicle", check_pair("FaultProcess", "motors_per_vehicle", self.motors_per_vehicle,
                                                    1, 4, integer=True, hint="numbers of failing motors"))  # fmt: skip
        set_(self, "kinds", _check_kinds(self.kinds))
        set_(self, "onset_s", _pair(self.onset_s, "onset_s", 0.0, MAX_TIME_S, "s"))
        set_(self, "loss_of_effectiveness", _pair(self.loss_of_effectiveness, "loss_of_effectiveness", 1e-9, 1 - 1e-9))
        set_(self, "over_effectiveness", _pair(self.over_effectiveness, "over_effectiveness", 1 + 1e-9,
                                               MAX_OVER_EFFECTIVENESS))  # fmt: skip
        # |bias| <= F_max is checked by SimConfig, which knows the vehicle
        set_(self, "bias", _pair(self.bias, "bias", -1e5, 1e5, "N"))
        set_(self, "intermittent_effectiveness",
             _pair(self.intermittent_effectiveness, "intermittent_effectiveness", 0.0, 1 - 1e-9))  # fmt: skip
        for name in ("intermittent_mean_active_s", "intermittent_mean_inactive_s", "incipient_ramp_s"):
            set_(self, name, _pair(getattr(self, name), name, 1e-6, MAX_TIME_S, "s"))
        set_(self, "incipient_final", _pair(self.incipient_final, "incipient_final", 0.0, 1 - 1e-9))
        set_(self, "propeller", _pair(self.propeller, "propeller", 1e-9, 1 - 1e-9))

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
    if isinstance(faults, Mapping):
        return from_dict(FaultProcess, faults, "faults")
    if isinstance(faults, Sequence) and not isinstance(faults, (str, bytes)):
        specs = tuple(from_dict(FaultSpec, f, "faults") if isinstance(f, Mapping) else f for f in faults)
        for s in specs:
            if not isinstance(s, FaultSpec):
                raise ConfigError(
                    f"faults: a schedule must contain FaultSpec items (or dicts of their fields), got {s!r}"
                )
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
            prop=np.zeros(shape),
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
        self.prop[e] = 0.0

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


_SPEC_FIELDS = fields(FaultSpec)


FAULT_UNIFORMS = 27
"""Uniforms in [0, 1) per vehicle that one episode's fault draw consumes (:func:`_faults_from_uniforms`):
``[0]`` faulty?, ``[1]`` cap key, ``[2]`` number of motors, ``[3:7]`` motor keys, then 5 per motor
(rear, front, left, right) ``[7 + 5 k : 12 + 5 k]``: kind, onset, magnitude, two dwell/ramp durations."""


def sample_faults(process: FaultProcess, num_vehicles: int, rng: np.random.Generator) -> tuple[FaultSpec, ...]:
    """Draw one episode's faults from ``process`` with ``rng``: one call ``rng.random((num_vehicles,
    FAULT_UNIFORMS))``, turned into faults by :func:`_faults_from_uniforms`."""
    u = rng.random((1, num_vehicles, FAULT_UNIFORMS))
    return _fault_specs(process, _faults_from_uniforms(process, u))[0]


def _faults_from_uniforms(process: FaultProcess, u: np.ndarray) -> dict[str, np.ndarray]:
    """The faults of ``n`` episodes drawn from ``process``, from uniforms ``u`` of shape ``(n, N,
    FAULT_UNIFORMS)`` (layout at :data:`FAULT_UNIFORMS`); every episode only uses its own row.

    * a vehicle is faulty if ``u0 < vehicle_fault_prob``; above ``max_faulty_vehicles`` faulty vehicles, those
      with the smallest cap keys ``u1`` stay faulty (a uniformly random subset of the faulty ones);
    * it fails ``lo + floor(u2 (hi - lo + 1))`` motors (uniform in ``motors_per_vehicle``), those with the
      smallest motor keys ``u3..u6`` (a uniformly random set of distinct motors);
    * a failing motor's kind is ``kinds[searchsorted(cdf, u, "right")]`` (as ``rng.choice(p=weights)``), and
      its onset, magnitude and durations are ``low + (high - low) u`` (as ``rng.uniform``) in their ranges.

    Returns arrays of shape (n, N, 4): ``failed`` (bool), ``kind`` (index into ``process.kinds``), ``code``
    (the kind's code, NONE where healthy), ``onset`` (inf where healthy), ``magnitude`` (NaN where healthy
    or the kind has none), ``extra1`` (intermittent mean_active_s, incipient ramp_s), ``extra2``
    (intermittent mean_inactive_s), NaN where unused.
    """
    n, N, _ = u.shape
    tables = _kind_tables(process)
    cap = process.max_faulty_vehicles
    lo, hi = process.motors_per_vehicle
    olo, ohi = process.onset_s
    shape = (n, N, 4)
    out = {"failed": np.empty(shape, dtype=np.bool_), "kind": np.empty(shape, dtype=np.int64),
           "code": np.empty(shape, dtype=np.int8), "onset": np.empty(shape), "magnitude": np.empty(shape),
           "extra1": np.empty(shape), "extra2": np.empty(shape)}  # fmt: skip
    _draw_kernel(u, float(process.vehicle_fault_prob), N if cap is None else min(int(cap), N), int(lo), int(hi),
                 tables["cdf"], tables["codes"], float(olo), float(ohi), *tables["magnitude"], *tables["extra1"],
                 *tables["extra2"], *out.values())  # fmt: skip
    return out


@nb.njit(cache=True)
def _draw_kernel(u, prob, cap, lo, hi, cdf, codes, olo, ohi, m_lo, m_span, x1_lo, x1_span, x2_lo, x2_span,
                 failed, kind, code, onset, magnitude, extra1, extra2):  # fmt: skip
    """:func:`_faults_from_uniforms`'s draw (``cap`` = N without a cap). A rank is the number of smaller keys
    (ties by index, as a stable sort; continuous uniforms never tie)."""
    n, N, _ = u.shape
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
            for m in range(4):
                rank = 0
                for j in range(4):
                    if u[e, v, 3 + j] < u[e, v, 3 + m] or (u[e, v, 3 + j] == u[e, v, 3 + m] and j < m):
                        rank += 1
                f = faulty and rank < n_motors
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
def _kind_tables(process: FaultProcess) -> dict:
    """Per kind of ``process.kinds``: codes, the weights' CDF, (low, span) of magnitude and durations, the
    FaultSpec fields drawn (cached per process value; read only)."""
    kinds = [k for k, _ in process.kinds]
    cdf = np.cumsum([w for _, w in process.kinds])
    cdf /= cdf[-1]
    nan = (math.nan, math.nan)
    mag_range = {LOE: process.loss_of_effectiveness, OVER: process.over_effectiveness, BIAS: process.bias,
                 INTERMITTENT: process.intermittent_effectiveness, INCIPIENT: process.incipient_final,
                 PROPELLER: process.propeller}  # fmt: skip
    x1_range = {INTERMITTENT: process.intermittent_mean_active_s, INCIPIENT: process.incipient_ramp_s}
    x2_range = {INTERMITTENT: process.intermittent_mean_inactive_s}
    codes = np.array([KIND_CODE[k] for k in kinds], dtype=np.int64)
    tables: dict = {"cdf": cdf, "codes": codes, "names": kinds}
    for name, ranges in (("magnitude", mag_range), ("extra1", x1_range), ("extra2", x2_range)):
        r = np.array([ranges.get(c, nan) for c in codes], dtype=float).reshape(len(codes), 2)
        tables[name] = (r[:, 0], r[:, 1] - r[:, 0])
    drawn = {INTERMITTENT: ("magnitude", "mean_active_s", "mean_inactive_s"), INCIPIENT: ("magnitude", "ramp_s")}
    tables["fields"] = [drawn.get(c, ("magnitude",) if c in mag_range else ()) for c in codes]
    return tables


def _fault_specs(process: FaultProcess, draw: dict[str, np.ndarray]) -> list[tuple[FaultSpec, ...]]:
    """The FaultSpec tuples (by vehicle, then motor) of the episodes of :func:`_faults_from_uniforms`."""
    tables = _kind_tables(process)
    names, drawn = tables["names"], tables["fields"]
    specs: list[list[FaultSpec]] = [[] for _ in range(draw["failed"].shape[0])]
    idx = np.nonzero(draw["failed"])
    cols = [a.tolist() for a in idx] + [draw[k][idx].tolist() for k in ("kind", "onset", "magnitude", "extra1",
                                                                          "extra2")]  # fmt: skip
    for e, v, m, ki, onset, mag, x1, x2 in zip(*cols, strict=True):
        kw = dict(zip(drawn[ki], (mag, x1, x2), strict=False))
        specs[e].append(FaultSpec._drawn(vehicle=v, motor=m, kind=names[ki], onset_s=onset, **kw))
    return [tuple(s) for s in specs]


def _write_fault_fields(draw: dict[str, np.ndarray], control_dt: float, max_thrust: float, faults: FaultArrays,
                       ids: np.ndarray) -> None:  # fmt: skip
    """Write the :class:`FaultArrays` fields of the episodes of :func:`_faults_from_uniforms` into envs ``ids``
    of ``faults``, as :meth:`FaultArrays.set_fault` writes each fault into a cleared env."""
    _fault_fields_kernel(draw["code"], draw["magnitude"], draw["onset"], draw["extra1"], draw["extra2"],
                         control_dt, max_thrust, ids, faults.kind, faults.lam, faults.bias, faults.onset,
                         faults.inv_ramp, faults.a0, faults.gate, faults.stuck, faults.magnitude, faults.p_off,
                         faults.p_on, faults.prop)  # fmt: skip


@nb.njit(cache=True)
def _fault_fields_kernel(code, mag, onset, extra1, extra2, control_dt, max_thrust, ids, f_kind, f_lam, f_bias,
                         f_onset, f_inv_ramp, f_a0, f_gate, f_stuck, f_magnitude, f_p_off, f_p_on, f_prop):  # fmt: skip
    """:func:`_write_fault_fields`; ``f_*`` are the FaultArrays fields in declaration order."""
    n, N, _ = code.shape
    for r in range(n):
        e = ids[r]
        for v in range(N):
            for m in range(4):
                c = code[r, v, m]
                f_kind[e, v, m] = c
                if c == LOE or c == OVER or c == INTERMITTENT or c == INCIPIENT or c == PROPELLER:
                    f_lam[e, v, m] = mag[r, v, m]
                elif c == STUCK or c == FLOAT or c == HARD_OVER:
                    f_lam[e, v, m] = 0.0
                else:
                    f_lam[e, v, m] = 1.0
                f_bias[e, v, m] = max_thrust if c == HARD_OVER else (mag[r, v, m] if c == BIAS else 0.0)
                f_onset[e, v, m] = onset[r, v, m]
                f_inv_ramp[e, v, m] = 1.0 / extra1[r, v, m] if c == INCIPIENT else 0.0
                f_a0[e, v, m] = 0.0 if c == INCIPIENT else 1.0
                f_gate[e, v, m] = 1.0
                f_stuck[e, v, m] = 1.0 if c == STUCK else 0.0
                f_magnitude[e, v, m] = mag[r, v, m]
                if c == INTERMITTENT:  # math.exp, as set_fault (a fixed schedule of the same faults: the same gates)
                    f_p_off[e, v, m] = 1.0 - math.exp(-control_dt / extra1[r, v, m])
                    f_p_on[e, v, m] = 1.0 - math.exp(-control_dt / extra2[r, v, m])
                else:
                    f_p_off[e, v, m] = 0.0
                    f_p_on[e, v, m] = 0.0
                f_prop[e, v, m] = 1.0 if c == PROPELLER else 0.0


def reference_command(spec: FaultSpec, t: float, command: float, gate: float = 1.0, stuck_command: float = 0.0,
                      max_thrust: float = 6.0) -> tuple[float, float]:  # fmt: skip
    """Plain-Python reference of a fault at time ``t``: ``(F_c, kappa)``, the thrust-equivalent command the
    ESC turns into a rotor speed (``sqrt(F_c / k_f)``) and the propeller factor on ``k_f``, ``k_m``.

    ``command`` is the controller's thrust command [N], ``gate`` the intermittent gate, ``stuck_command``
    the command at the stuck fault's onset. In steady state the rotor produces ``gain * kappa * F_c``.
    The simulator's kernel must agree with this function.
    """
    clip = lambda f: min(max_thrust, max(0.0, f))  # noqa: E731
    if t < spec.onset_s:
        return clip(command), 1.0
    m = spec.magnitude
    code = spec.code
    if code in (LOE, OVER):
        return clip(m * command), 1.0
    if code == BIAS:
        return clip(command + m), 1.0
    if code == STUCK:
        return clip(stuck_command), 1.0
    if code == FLOAT:
        return 0.0, 1.0
    if code == HARD_OVER:
        return max_thrust, 1.0
    if code == INTERMITTENT:
        return clip((1.0 + (m - 1.0) * gate) * command), 1.0
    if code == INCIPIENT:
        frac = min(1.0, (t - spec.onset_s) / spec.ramp_s)
        return clip((1.0 + (m - 1.0) * frac) * command), 1.0
    if code == PROPELLER:
        return clip(command), m
    raise AssertionError(code)
