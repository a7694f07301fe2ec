"""Typed, frozen configuration of the simulator (:class:`SimConfig`) and its limits.

One place for defaults. Fields that switch a feature on or off accept shorthands, coerced in
``__post_init__``: ``turbulence=True`` (defaults), ``turbulence=0.3`` (sigma [m/s]), ``False``/``None``
(off); ``sensor_noise`` and ``param_uncertainty`` take ``True``/``False`` or their dataclass; ``faults``
takes a :class:`~swarm_env.faults.FaultProcess`, a sequence of :class:`~swarm_env.faults.FaultSpec`,
or ``None``. Any dataclass field also accepts a dict of its fields.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.spatial import cKDTree

from ._validate import (
    MAX_COORDINATE,
    MAX_EPISODE_S,
    build,
    check_bool,
    check_int,
    check_real,
    check_vector,
    from_dict,
    is_bool,
    is_real,
)
from .battery import Battery
from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .errors import ConfigError, UnknownConfigKeyError, unknown_keys_message
from .faults import FaultProcess, FaultSpec, normalize_faults
from .formation import Formation
from .ground import FOLLOWER_TYPES, WHEEL_FAULT_KINDS, WHEEL_NAMES, QbotParams, agent_names
from .leader import LeaderRoute
from .params import QuadParams


@dataclass(frozen=True)
class Limits:
    """Crash and termination limits (each ends a follower's episode as a crash).

    Attributes:
        tilt_max_deg: loss of control when the tilt (the angle between the body z axis and the vertical,
            ``acos(cos(phi) cos(theta))``) exceeds this [deg]; 180: never (upsets and flips are flown out).
        arena_half_size: the follower leaves the arena when ``|x|`` or ``|y|`` exceeds this [m].
        ceiling: the follower leaves the arena above this height [m].
        ground_crash_speed: touching the ground faster than this is a crash [m/s]; slower contact
            leaves the vehicle resting on the ground.
        collision_distance: two vehicles (followers or a follower and the leader) closer than this,
            centre to centre, collide [m].
        rate_max: loss of control when a body rate exceeds this [rad/s].
        tip_over_deg: touching the ground tilted by more than this tips the vehicle over (a crash) [deg].

    Validation: ``tilt_max_deg`` in (0, 180] deg, ``arena_half_size`` and ``ceiling`` in (0, 1e4] m,
    ``ground_crash_speed`` in (0, 100] m/s, ``collision_distance`` in [0, 100] m (0: no collisions),
    ``rate_max`` in (0, 1e4] rad/s, ``tip_over_deg`` in (0, 90] deg.
    """

    tilt_max_deg: float = 60.0
    arena_half_size: float = 4.0
    ceiling: float = 4.0
    ground_crash_speed: float = 1.0
    collision_distance: float = 0.3
    rate_max: float = 25.0
    tip_over_deg: float = 30.0

    def __post_init__(self) -> None:
        for name, lo, hi, lo_open, hi_open, unit in (
            ("tip_over_deg", 0.0, 90.0, True, False, "deg"),
            ("tilt_max_deg", 0.0, 180.0, True, False, "deg"),
            ("arena_half_size", 0.0, MAX_COORDINATE, True, False, "m"),
            ("ceiling", 0.0, MAX_COORDINATE, True, False, "m"),
            ("ground_crash_speed", 0.0, 100.0, True, False, "m/s"),
            ("collision_distance", 0.0, 100.0, False, False, "m"),
            ("rate_max", 0.0, 1e4, True, False, "rad/s"),
        ):
            value = check_real("Limits", name, getattr(self, name), lo, hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
            object.__setattr__(self, name, value)


def _coerce(value, cls, owner: str, name: str, number_field: str | None = None):
    """Shorthand coercion for optional feature configs."""
    if value is None or (is_bool(value) and not value):
        return None
    if is_bool(value):
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        return from_dict(cls, value, f"{owner}.{name}")
    if number_field is not None and is_real(value):
        return cls(**{number_field: value})
    number = f", a number ({cls.__name__}.{number_field})" if number_field else ""
    raise ConfigError(
        f"{owner}.{name} must be None/False, True{number}, a {cls.__name__} or a dict of its fields, got "
        f"{value!r} ({type(value).__name__})"
    )


MAX_WIND = 30.0
"""Bound [m/s] of the mean wind speed ``|SimConfig.wind|`` (a storm; far beyond what a small quadrotor flies in)."""


RK4_STABLE = 2.5
"""Bound of ``|lambda|_max / physics_hz`` for the vehicle's fastest hover mode (RK4 is stable up to ~2.8)."""

MAX_FOLLOWERS = 10_000
"""Bound of ``SimConfig.num_followers``."""


@dataclass(frozen=True)
class SimConfig:
    """Configuration of the batched simulator (physics, leader, formation, faults, disturbances).

    Attributes:
        vehicle: nominal vehicle parameters (what controllers may know).
        num_followers: number of follower quadrotors (the agents), 1..10000.
        physics_hz: RK4 integration rate [Hz], in [1, 1e5] and fast enough for the vehicle's fastest
            mode (``|lambda|_max / physics_hz <= 2.5``; the motor lag ``motor_bandwidth`` usually).
        control_hz: control (action) rate [Hz], in [1, 1e4]; ``physics_hz / control_hz`` must be an integer.
        leader: the scripted leader's route (waypoints inside the arena, height below the ceiling).
        formation: desired offsets, control-point offset ``d`` and start positions.
        faults: a :class:`~swarm_env.faults.FaultProcess`, a fixed schedule of
            :class:`~swarm_env.faults.FaultSpec`, or ``None``. Bias faults are bounded by
            ``vehicle.max_thrust``; scheduled faults must name existing followers.
        wind: mean wind velocity in the ground frame [m/s] (the direction the air moves to; z down);
            three finite numbers with ``|wind| <= 30`` m/s.
        turbulence: Dryden turbulence on top of the mean wind, or ``None``.
        sensor_noise: measurement noise model, or ``None`` (exact measurements).
        param_uncertainty: per-episode uncertainty of mass, inertia and motor gains, or ``None``.
        comm_drop_prob: probability that a leader->follower packet is lost, per control step, in [0, 1).
        comm_delay_steps: latency of leader->follower packets [control steps], an integer in [0, 1e5].
        limits: crash and termination limits.
        aerodynamics: rotor drag (H-force), inflow-dependent thrust, translational lift and quadratic body
            drag (``docs/model.md``); off leaves thrust ``k_f w^2`` and ``vehicle.drag_linear``.
        ground_effect: Cheeseman-Bennett thrust increase near the ground.
        downwash: the wake of each follower acts on the followers below it (momentum-theory jet,
            :mod:`swarm_env.wake`).
        battery: a :class:`~swarm_env.battery.Battery` whose voltage sag scales the available rotor speed,
            or ``None`` (an ideal supply).
        ground_friction: Coulomb friction coefficient of a vehicle on the ground, in [0, 5].
        followers: the type of each follower, a tuple of ``num_followers`` names from
            :data:`~swarm_env.ground.FOLLOWER_TYPES` (``"qball"``: the quadrotor, ``"qbot"``: the Qbot 2 ground
            robot of :mod:`swarm_env.ground`), or ``None``: every follower a quadrotor.
        qbot: the ground robot's parameters (:class:`~swarm_env.ground.QbotParams`).

    Every field is validated here (:class:`~swarm_env.errors.ConfigError` naming the field, the value
    and the valid range), including the start of the episode: every follower's start position
    (``formation.start_positions`` or its slot around the leader's start pose), widened by
    ``formation.start_jitter``, must lie inside the arena, and no two vehicles (followers, or a
    follower and the leader) may start closer than ``limits.collision_distance``, whatever the jitter.
    """

    vehicle: QuadParams = field(default_factory=QuadParams)
    num_followers: int = 2
    physics_hz: float = 500.0
    control_hz: float = 50.0
    leader: LeaderRoute = field(default_factory=LeaderRoute)
    formation: Formation = field(default_factory=Formation)
    faults: FaultProcess | tuple[FaultSpec, ...] | None = None
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: Turbulence | None = None
    sensor_noise: SensorNoise | None = None
    param_uncertainty: ParamUncertainty | None = None
    comm_drop_prob: float = 0.0
    comm_delay_steps: int = 0
    limits: Limits = field(default_factory=Limits)
    aerodynamics: bool = True
    ground_effect: bool = True
    downwash: bool = True
    battery: Battery | None = None
    ground_friction: float = 0.5
    followers: tuple[str, ...] | None = None
    qbot: QbotParams = field(default_factory=QbotParams)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        owner = type(self).__name__
        set_(self, "qbot", build(QbotParams, self.qbot, owner, "qbot"))
        for name in ("aerodynamics", "ground_effect", "downwash"):
            set_(self, name, check_bool(owner, name, getattr(self, name)))
        set_(self, "battery", _coerce(self.battery, Battery, owner, "battery"))
        set_(self, "ground_friction", check_real(owner, "ground_friction", self.ground_friction, 0.0, 5.0))
        set_(self, "vehicle", build(QuadParams, self.vehicle, owner, "vehicle"))
        set_(self, "leader", build(LeaderRoute, self.leader, owner, "leader"))
        set_(self, "formation", build(Formation, self.formation, owner, "formation"))
        set_(self, "limits", build(Limits, self.limits, owner, "limits"))
        set_(self, "turbulence", _coerce(self.turbulence, Turbulence, owner, "turbulence", "sigma"))
        set_(self, "sensor_noise", _coerce(self.sensor_noise, SensorNoise, owner, "sensor_noise"))
        set_(self, "param_uncertainty", _coerce(self.param_uncertainty, ParamUncertainty, owner, "param_uncertainty"))
        set_(self, "faults", normalize_faults(self.faults))
        n = check_int(owner, "num_followers", self.num_followers, 1, MAX_FOLLOWERS)
        set_(self, "num_followers", n)
        set_(self, "followers", _check_followers(owner, self.followers, n))
        set_(self, "physics_hz", check_real(owner, "physics_hz", self.physics_hz, 1.0, 1e5, unit="Hz"))
        set_(self, "control_hz", check_real(owner, "control_hz", self.control_hz, 1.0, 1e4, unit="Hz"))
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"{owner}.physics_hz / control_hz must be a positive integer (substeps per control step), got "
                f"{self.physics_hz} / {self.control_hz} = {ratio:g}; e.g. physics_hz=500, control_hz=50"
            )
        wind = check_vector(
            owner, "wind", self.wind, 3, -MAX_WIND, MAX_WIND, unit="m/s", hint="a ground-frame (x, y, z) velocity"
        )
        if math.hypot(*wind) > MAX_WIND:
            raise ConfigError(
                f"{owner}.wind speed |{wind}| = {math.hypot(*wind):g} m/s exceeds {MAX_WIND:g} m/s; give a "
                f"smaller mean wind"
            )
        set_(self, "wind", wind)
        set_(self, "comm_drop_prob", check_real(owner, "comm_drop_prob", self.comm_drop_prob, 0.0, 1.0, hi_open=True))
        set_(
            self,
            "comm_delay_steps",
            check_int(owner, "comm_delay_steps", self.comm_delay_steps, 0, int(MAX_EPISODE_S), unit="control steps"),
        )
        self._check_physics(owner)
        self._check_faults(owner, n)
        self._check_geometry(owner, n)

    # ----------------------------------------------------------------- cross-field checks
    def _check_physics(self, owner: str) -> None:
        p = self.vehicle
        A, _ = p.hover_linearization()
        # the linearisation holds the spin-up lag; a slowing rotor follows the spin-down one
        fastest = max(float(np.max(np.abs(np.linalg.eigvals(A)))), 1.0 / p.spin_down_time_constant)
        if fastest / self.physics_hz > RK4_STABLE:
            raise ConfigError(
                f"{owner}.physics_hz = {self.physics_hz:g} Hz is too low for the vehicle: its fastest mode is "
                f"{fastest:.4g} rad/s (rotor lags 1/spin_up_time_constant = {1 / p.spin_up_time_constant:g} and "
                f"1/spin_down_time_constant = {1 / p.spin_down_time_constant:g} rad/s) and RK4 needs "
                f"physics_hz >= {fastest / RK4_STABLE:.4g} Hz; raise physics_hz (a multiple of control_hz)"
            )
        pu = self.param_uncertainty
        if pu is not None:
            jx, _, jz = p.inertia
            worst = jx * jz * (1.0 - pu.inertia_rel) ** 2 - p.inertia_xz**2
            if worst <= 0:
                raise ConfigError(
                    f"{owner}.param_uncertainty.inertia_rel = {pu.inertia_rel:g} can make the inertia tensor "
                    f"singular: Jx Jz (1 - inertia_rel)^2 - Ixz^2 = {worst:g} <= 0; lower inertia_rel or "
                    f"|vehicle.inertia_xz|"
                )
        # the turbulence filters are discretised exactly for any step/time-constant ratio (swarm_env.dryden)
        bat = self.battery
        if bat is not None:
            bat.reference_voltage(p.hover_shaft_power)  # the pack must be able to hover the vehicle at all

    def _check_faults(self, owner: str, n: int) -> None:
        fmax = self.vehicle.max_thrust
        if isinstance(self.faults, tuple):
            types = self.follower_types
            for spec in self.faults:
                if spec.vehicle >= n:
                    raise ConfigError(
                        f"{owner}.faults: fault schedule names vehicle {spec.vehicle} but there are only {n} followers "
                        f"(0..{n - 1}); fix FaultSpec.vehicle or num_followers"
                    )
                if types[spec.vehicle] == "qbot" and (spec.motor > 1 or spec.kind not in WHEEL_FAULT_KINDS):
                    raise ConfigError(
                        f"{owner}.faults: follower {spec.vehicle} is a ground robot (followers[{spec.vehicle}] = "
                        f"'qbot'); its faults act on its wheels: FaultSpec.motor 0 or 1 ({WHEEL_NAMES}) and a kind "
                        f"in {WHEEL_FAULT_KINDS}, got motor {spec.motor}, kind {spec.kind!r}"
                    )
                if spec.kind == "bias" and abs(spec.magnitude) > fmax:
                    raise ConfigError(
                        f"{owner}.faults: bias fault of {spec.magnitude} N on vehicle {spec.vehicle} exceeds F_max = "
                        f"{fmax} N (vehicle.max_thrust); need |FaultSpec.magnitude| <= {fmax}"
                    )
        elif isinstance(self.faults, FaultProcess):
            lo, hi = self.faults.bias
            if max(abs(lo), abs(hi)) > fmax:
                raise ConfigError(
                    f"{owner}.faults: FaultProcess.bias = {self.faults.bias} N exceeds F_max = {fmax} N "
                    f"(vehicle.max_thrust); need -{fmax} <= low <= high <= {fmax}"
                )

    def _check_geometry(self, owner: str, n: int) -> None:
        lim, leader, form = self.limits, self.leader, self.formation
        arena = lim.arena_half_size
        for x, y in leader.waypoints:
            if abs(x) >= arena or abs(y) >= arena:
                raise ConfigError(
                    f"{owner}.leader.waypoints: waypoint ({x}, {y}) is outside the arena |x|, |y| < {arena} m; "
                    f"enlarge limits.arena_half_size or shrink the route"
                )
        if leader.height >= lim.ceiling:
            raise ConfigError(
                f"{owner}.leader.height {leader.height} m is not below limits.ceiling {lim.ceiling} m; lower "
                f"leader.height or raise limits.ceiling"
            )
        form.desired_offsets(n)  # validates explicit offsets against num_followers
        sp = form.start_positions
        if sp is not None and len(sp) != n:
            raise ConfigError(
                f"{owner}.formation.start_positions has {len(sp)} entries for {n} followers; give one (x, y) per "
                f"follower or None to start at the formation slots"
            )
        # the start positions exactly as SwarmSim.__init__ computes them
        sched = leader.schedule()
        lxy = np.array([sched.x0[0], sched.y0[0]])
        if sp is not None:
            xy, where = np.array(sp, dtype=float), "formation.start_positions"
        else:
            xy, where = form.slot_positions(n, lxy, float(sched.psi0[0])), "the formation slots"
        jitter = form.start_jitter
        wj = f" widened by formation.start_jitter = {jitter:g} m" if jitter > 0 else ""
        reach = np.abs(xy).max(axis=1) + jitter
        out = np.flatnonzero(reach >= arena)
        if out.size:
            need = f"enlarge limits.arena_half_size (> {float(reach.max()):.3g} m)"
            fix = (
                f"move formation.start_positions inside, {need} or reduce formation.start_jitter"
                if sp is not None
                else f"{need}, reduce formation.spacing or start_jitter, use another formation.shape (e.g. 'grid'), "
                f"or give formation.start_positions"
            )
            raise ConfigError(
                f"{owner}: {out.size} of {n} followers start outside the arena |x|, |y| < {arena:g} m (starts from "
                f"{where}{wj}): {_list_followers(out, xy, agent_names(self.follower_types))}; {fix}"
            )
        dcol = lim.collision_distance
        if dcol <= 0:
            return
        names = agent_names(self.follower_types)
        shrink = 2.0 * math.sqrt(2.0) * jitter
        too_close = []
        tree = cKDTree(xy)
        for i, j in sorted(tree.query_pairs(dcol + shrink)):
            dist = float(np.hypot(*(xy[i] - xy[j])))
            if dist - shrink < dcol:
                too_close.append(f"{names[i]} at {_xy(xy[i])} and {names[j]} at {_xy(xy[j])} are {dist:.3g} m apart")
        to_leader = np.hypot(*(xy - lxy).T)
        for i in np.flatnonzero(to_leader - shrink / 2.0 < dcol):
            too_close.append(f"{names[i]} at {_xy(xy[i])} is {to_leader[i]:.3g} m from the leader's start {_xy(lxy)}")
        if too_close:
            worst = (
                f" (with start_jitter = {jitter:g} m two followers may start {shrink:.3g} m closer, a follower and "
                f"the leader {shrink / 2:.3g} m)"
                if jitter > 0
                else ""
            )
            more = f" and {len(too_close) - 5} more" if len(too_close) > 5 else ""
            fix = "move formation.start_positions apart" if sp is not None else "increase formation.spacing"
            raise ConfigError(
                f"{owner}: vehicles would start closer than limits.collision_distance = {dcol:g} m{worst}: "
                f"{'; '.join(too_close[:5])}{more}; {fix}, reduce formation.start_jitter, or lower "
                f"limits.collision_distance"
            )

    @property
    def follower_types(self) -> tuple[str, ...]:
        """The type of each follower (``followers``, or ``"qball"`` for every follower when it is None)."""
        return self.followers if self.followers is not None else ("qball",) * self.num_followers

    @property
    def ground_followers(self) -> np.ndarray:
        """(N,) bool: which followers are ground robots."""
        return np.array([t == "qbot" for t in self.follower_types], dtype=bool)

    @property
    def substeps(self) -> int:
        return int(round(self.physics_hz / self.control_hz))

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    def replace(self, **changes) -> SimConfig:
        return replace_checked(self, changes)


def _check_followers(owner: str, followers, n: int) -> tuple[str, ...] | None:
    """``SimConfig.followers`` validated: None, or one type name of FOLLOWER_TYPES per follower."""
    if followers is None:
        return None
    if isinstance(followers, str) or not hasattr(followers, "__len__"):
        raise ConfigError(
            f"{owner}.followers must be None or a tuple of {n} follower types from {FOLLOWER_TYPES}, got "
            f"{followers!r}; e.g. followers=('qball', 'qbot')"
        )
    types = tuple(followers)
    bad = [(i, t) for i, t in enumerate(types) if t not in FOLLOWER_TYPES]
    if bad:
        i, t = bad[0]
        raise ConfigError(
            f"{owner}.followers[{i}] = {t!r} is not a follower type; use one of {FOLLOWER_TYPES} ('qball': the "
            f"quadrotor, 'qbot': the Qbot 2 ground robot)"
        )
    if len(types) != n:
        raise ConfigError(
            f"{owner}.followers has {len(types)} entries for num_followers = {n}; give one type per follower, or "
            f"set num_followers = {len(types)}"
        )
    return types


def _xy(p) -> str:
    return f"({p[0]:.3g}, {p[1]:.3g})"


def _list_followers(idx, xy, names, limit: int = 5) -> str:
    shown = ", ".join(f"{names[i]} at {_xy(xy[i])}" for i in idx[:limit])
    return shown + (f" and {len(idx) - limit} more" if len(idx) > limit else "")


def replace_checked(cfg, changes: dict):
    """``dataclasses.replace`` that rejects unknown keys with a message listing the valid ones."""
    valid = [f.name for f in fields(cfg)]
    unknown = set(changes) - set(valid)
    if unknown:
        raise UnknownConfigKeyError(unknown_keys_message(type(cfg).__name__, unknown, valid))
    return dataclasses.replace(cfg, **changes)
