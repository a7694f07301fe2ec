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
from dataclasses import dataclass, field, fields

from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .errors import ConfigError, UnknownConfigKeyError, unknown_keys_message
from .faults import FaultProcess, FaultSpec, normalize_faults
from .formation import Formation
from .leader import LeaderRoute
from .params import QuadParams


@dataclass(frozen=True)
class Limits:
    """Crash and termination limits (each ends a follower's episode as a crash).

    Attributes:
        tilt_max_deg: loss of control when the tilt ``acos(cos(phi) cos(theta))`` exceeds this [deg].
        arena_half_size: the follower leaves the arena when ``|x|`` or ``|y|`` exceeds this [m].
        ceiling: the follower leaves the arena above this height [m].
        ground_crash_speed: touching the ground faster than this is a crash [m/s]; slower contact
            leaves the vehicle resting on the ground.
        collision_distance: two vehicles (followers or a follower and the leader) closer than this,
            centre to centre, collide [m].
        rate_max: loss of control when a body rate exceeds this [rad/s].
    """

    tilt_max_deg: float = 60.0
    arena_half_size: float = 4.0
    ceiling: float = 4.0
    ground_crash_speed: float = 1.0
    collision_distance: float = 0.3
    rate_max: float = 25.0

    def __post_init__(self) -> None:
        if not (0 < self.tilt_max_deg < 85):
            raise ConfigError(f"Limits.tilt_max_deg must be in (0, 85) degrees, got {self.tilt_max_deg!r}")
        for name in ("arena_half_size", "ceiling", "ground_crash_speed", "rate_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"Limits.{name} must be > 0, got {v!r}")
        if not (math.isfinite(self.collision_distance) and self.collision_distance >= 0):
            raise ConfigError(f"Limits.collision_distance must be >= 0 [m], got {self.collision_distance!r}")


def _coerce(value, cls, name: str, number_field: str | None = None):
    """Shorthand coercion for optional feature configs."""
    if value is None or value is False:
        return None
    if value is True:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        return cls(**value)
    if number_field is not None and isinstance(value, (int, float)):
        return cls(**{number_field: value})
    raise ConfigError(f"{name} must be None/False, True, a {cls.__name__} or a dict of its fields, got {value!r}")


def _as_dataclass(value, cls, name: str):
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        return cls(**value)
    raise ConfigError(f"{name} must be a {cls.__name__} (or a dict of its fields), got {type(value).__name__}")


@dataclass(frozen=True)
class SimConfig:
    """Configuration of the batched simulator (physics, leader, formation, faults, disturbances).

    Attributes:
        vehicle: nominal vehicle parameters (what controllers may know).
        num_followers: number of follower quadrotors (the agents), >= 1.
        physics_hz: RK4 integration rate [Hz].
        control_hz: control (action) rate [Hz]; ``physics_hz / control_hz`` must be an integer.
        leader: the scripted leader's route.
        formation: desired offsets, control-point offset ``d`` and start positions.
        faults: a :class:`~swarm_env.faults.FaultProcess`, a fixed schedule of
            :class:`~swarm_env.faults.FaultSpec`, or ``None``.
        wind: mean wind velocity in the ground frame [m/s] (the direction the air moves to; z down).
        turbulence: Dryden turbulence on top of the mean wind, or ``None``.
        sensor_noise: measurement noise model, or ``None`` (exact measurements).
        param_uncertainty: per-episode uncertainty of mass, inertia and motor gains, or ``None``.
        comm_drop_prob: probability that a leader->follower packet is lost, per control step.
        comm_delay_steps: latency of leader->follower packets [control steps].
        limits: crash and termination limits.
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

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "vehicle", _as_dataclass(self.vehicle, QuadParams, "vehicle"))
        set_(self, "leader", _as_dataclass(self.leader, LeaderRoute, "leader"))
        set_(self, "formation", _as_dataclass(self.formation, Formation, "formation"))
        set_(self, "limits", _as_dataclass(self.limits, Limits, "limits"))
        set_(self, "turbulence", _coerce(self.turbulence, Turbulence, "turbulence", "sigma"))
        set_(self, "sensor_noise", _coerce(self.sensor_noise, SensorNoise, "sensor_noise"))
        set_(self, "param_uncertainty", _coerce(self.param_uncertainty, ParamUncertainty, "param_uncertainty"))
        set_(self, "faults", normalize_faults(self.faults))
        n = self.num_followers
        if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
            raise ConfigError(f"num_followers must be an integer >= 1, got {n!r}")
        for name in ("physics_hz", "control_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive rate [Hz], got {v!r}")
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"physics_hz / control_hz must be a positive integer (substeps per control step), got "
                f"{self.physics_hz} / {self.control_hz} = {ratio:g}; e.g. physics_hz=500, control_hz=50"
            )
        try:
            wind = tuple(float(w) for w in self.wind)
        except TypeError:
            raise ConfigError(f"wind must be a ground-frame (x, y, z) velocity [m/s], got {self.wind!r}") from None
        if len(wind) != 3 or not all(math.isfinite(w) for w in wind):
            raise ConfigError(f"wind must be three finite numbers [m/s], got {self.wind!r}")
        set_(self, "wind", wind)
        if not (isinstance(self.comm_drop_prob, (int, float)) and 0.0 <= self.comm_drop_prob < 1.0):
            raise ConfigError(f"comm_drop_prob must be in [0, 1), got {self.comm_drop_prob!r}")
        d = self.comm_delay_steps
        if not (isinstance(d, int) and not isinstance(d, bool) and d >= 0):
            raise ConfigError(f"comm_delay_steps must be an integer >= 0 [control steps], got {d!r}")
        if isinstance(self.faults, tuple):
            for spec in self.faults:
                if spec.vehicle >= n:
                    raise ConfigError(
                        f"fault schedule names vehicle {spec.vehicle} but there are only {n} followers "
                        f"(uav_0..uav_{n - 1}); fix FaultSpec.vehicle or num_followers"
                    )
                if spec.kind == "bias" and abs(spec.magnitude) > self.vehicle.max_thrust:
                    raise ConfigError(
                        f"bias fault of {spec.magnitude} N on vehicle {spec.vehicle} exceeds F_max = "
                        f"{self.vehicle.max_thrust} N"
                    )
        arena = self.limits.arena_half_size
        for x, y in self.leader.waypoints:
            if abs(x) >= arena or abs(y) >= arena:
                raise ConfigError(
                    f"leader waypoint ({x}, {y}) is outside the arena |x|, |y| < {arena} m; enlarge "
                    f"limits.arena_half_size or shrink the route"
                )
        if self.leader.height >= self.limits.ceiling:
            raise ConfigError(
                f"leader.height {self.leader.height} m is not below limits.ceiling {self.limits.ceiling} m"
            )
        self.formation.desired_offsets(n)  # validates explicit offsets against num_followers
        sp = self.formation.start_positions
        if sp is not None and len(sp) != n:
            raise ConfigError(
                f"formation.start_positions has {len(sp)} entries for {n} followers; give one (x, y) per "
                f"follower or None to start at the formation slots"
            )

    @property
    def substeps(self) -> int:
        return int(round(self.physics_hz / self.control_hz))

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    def replace(self, **changes) -> SimConfig:
        return replace_checked(self, changes)


def replace_checked(cfg, changes: dict):
    """``dataclasses.replace`` that rejects unknown keys with a message listing the valid ones."""
    valid = [f.name for f in fields(cfg)]
    unknown = set(changes) - set(valid)
    if unknown:
        raise UnknownConfigKeyError(unknown_keys_message(type(cfg).__name__, unknown, valid))
    return dataclasses.replace(cfg, **changes)
