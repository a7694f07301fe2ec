"""Scenario configs of the environment: :class:`ScenarioConfig` and the named scenarios.

A scenario is data, a frozen :class:`ScenarioConfig` (the simulator's :class:`~swarm_env.config.SimConfig`
plus the episode, action and reward settings). ``swarm_env.parallel_env(scenario, **overrides)`` starts
from a named scenario and replaces fields; an unknown field raises
:class:`~swarm_env.errors.UnknownConfigKeyError` listing the valid ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from ._validate import MAX_EPISODE_S, build, check_bool, check_choice, check_int, check_real
from .battery import Battery
from .config import Limits, SimConfig, replace_checked
from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .errors import ConfigError, UnknownConfigKeyError
from .faults import FaultProcess, FaultSpec
from .formation import Formation
from .leader import PAPER_ROUTE, LeaderRoute

ACTION_MODES = ("motors", "residual")

MAX_REWARD_WEIGHT = 1e6
"""Bound of ``|RewardWeights.*|`` (weights) and of ``1 / RewardWeights.*_scale`` times 1e3 (scales in [1e-3, 1e3])."""

MIN_REWARD_SCALE, MAX_REWARD_SCALE = 1e-3, 1e3
"""Range of ``RewardWeights.formation_scale``, ``height_scale`` [m] and ``tilt_scale`` [rad]."""

COST_WEIGHTS = ("formation", "height", "tilt", "effort", "effort_rate")
"""The weights inside the cost ``c``: non-negative, so ``c >= 0`` (``RewardWeights``)."""


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward terms (all computed from the true state).

    With the cost ``c = formation ||(e_f, e_l)|| / formation_scale + height |e_h| / height_scale
    + tilt (phi^2 + theta^2) / tilt_scale^2 + effort mean(((F_cmd - F_hover) / F_max)^2)
    + effort_rate mean(((F_cmd - F_cmd,prev) / F_max)^2)`` (every term dimensionless, the weights scale-free):

    * ``shape="exponential"`` (default): ``r = alive exp(-c)`` while flying, in ``(0, alive]``, and ``-crash``
      (``-collision``) on the step an agent crashes. Every step in the air earns something and a crash ends
      the earning and costs a penalty, so staying alive is always better than crashing, and flying in
      formation (``c ~ 0``) best; a policy cannot gain by ending a poorly flown episode early.
    * ``shape="inverse"``: ``r = alive / (1 + c)``, in ``(0, alive]`` like the exponential form (the same
      ordering of flight over crashes) but with heavy tails: far from its slot (``c >> 1``) a vehicle still
      earns ``~alive / c``, so moving back towards the slot pays where ``exp(-c)`` is flat (a learning signal
      for early policies that drift away).
    * ``shape="linear"``: the original ``r = alive - c`` (the scales then multiply the weights; use
      :meth:`linear` for the original weights), minus ``crash``/``collision`` on the crash step. Its per-step
      reward turns negative in drifting flight, which taught early policies to crash.

    A ground robot (``SimConfig.followers``) has ``e_h = 0`` and no tilt, and its effort terms are over its two
    wheels' speed commands as fractions of their limit: ``mean((w_c / w_max)^2)`` and
    ``mean(((w_c - w_c,prev) / w_max)^2)``.

    Units: ``formation_scale`` and ``height_scale`` [m], ``tilt_scale`` [rad] (the error that costs
    ``exp(-1)`` of the step's reward with a unit weight); the effort terms are fractions of ``F_max``.

    Sign conventions and validation (a :class:`~swarm_env.errors.ConfigError` names the field, the value and the
    fix): the cost weights ``formation``, ``height``, ``tilt``, ``effort``, ``effort_rate`` are in ``[0, 1e6]``,
    so ``c >= 0`` (a negative one would reward the error without bound: ``exp(-c)`` overflows to ``inf``, and
    ``1 / (1 + c)`` has a pole at ``c = -1``); ``alive``, ``crash`` and ``collision`` are bounded terms of either
    sign in ``[-1e6, 1e6]`` (the usual ones are positive: ``crash`` is subtracted); the scales are in
    ``[1e-3, 1e3]`` (smaller ones make ``1 / scale^2`` overflow, and ``0 x inf`` is NaN); ``shape`` is one of
    ``"exponential"``, ``"linear"``, ``"inverse"``.

    Bound: every accepted configuration gives finite rewards. With ``P = max(|crash|, |collision|)``:

    * exponential and inverse: ``|r| <= max(|alive|, P) <= 1e6``, by construction (``exp(-c)`` and
      ``1 / (1 + c)`` lie in ``[0, 1]`` for any ``c >= 0``, ``inf`` included);
    * linear: ``alive - c - P <= r <= alive + P`` (``<= alive`` while flying) with
      ``0 <= c <= 1e9 (||(e_f, e_l)|| + |e_h|) + 1e12 (phi^2 + theta^2) + 2e6`` (errors in m, angles in rad; the
      effort terms are at most 1 since commands lie in ``[0, F_max]``): finite for the simulator's finite state,
      e.g. ``|r| < 1e15`` inside an arena of 1e4 m;
    * an agent that crashed on an earlier step (a frozen vec-env slot) gets 0 from the faces.
    """

    alive: float = 1.0
    formation: float = 1.0
    height: float = 1.0
    tilt: float = 1.0
    effort: float = 0.5
    effort_rate: float = 2.0
    crash: float = 10.0
    collision: float = 10.0
    shape: str = "exponential"
    formation_scale: float = 0.25
    height_scale: float = 0.1
    tilt_scale: float = 0.35

    def __post_init__(self) -> None:
        owner, set_ = "RewardWeights", object.__setattr__
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "shape":
                set_(self, "shape", check_choice(owner, "shape", value, REWARD_SHAPES, "shapes"))
            elif f.name.endswith("_scale"):
                hint = "below 1e-3 the term's coefficient 1/scale overflows; lower the weight instead"
                set_(
                    self,
                    f.name,
                    check_real(
                        owner,
                        f.name,
                        value,
                        MIN_REWARD_SCALE,
                        MAX_REWARD_SCALE,
                        hint=hint,
                        unit="rad" if f.name == "tilt_scale" else "m",
                    ),
                )
            elif f.name in COST_WEIGHTS:
                hint = (
                    "a cost weight must be >= 0: a negative one rewards the error without bound (exp(-c) "
                    "overflows, 1/(1+c) has a pole); use 0 to drop the term"
                )
                set_(self, f.name, check_real(owner, f.name, value, 0.0, MAX_REWARD_WEIGHT, hint=hint))
            else:
                set_(self, f.name, check_real(owner, f.name, value, -MAX_REWARD_WEIGHT, MAX_REWARD_WEIGHT))

    @property
    def shape_code(self) -> float:
        """The reward kernel's code of ``shape`` (0 linear, 1 exponential, 2 inverse)."""
        return _SHAPE_CODES[self.shape]

    @classmethod
    def linear(cls) -> RewardWeights:
        """The original linear reward: ``r = 1 - ||e|| - 2 |e_h| - 0.5 (phi^2 + theta^2) - 0.1 effort
        - 0.5 effort_rate``, ``-50`` on a crash or collision."""
        return cls(
            alive=1.0,
            formation=1.0,
            height=2.0,
            tilt=0.5,
            effort=0.1,
            effort_rate=0.5,
            crash=50.0,
            collision=50.0,
            shape="linear",
            formation_scale=1.0,
            height_scale=1.0,
            tilt_scale=1.0,
        )


REWARD_SHAPES = ("exponential", "linear", "inverse")
_SHAPE_CODES = {"linear": 0.0, "exponential": 1.0, "inverse": 2.0}


@dataclass(frozen=True)
class ScenarioConfig(SimConfig):
    """Everything that defines an episode of the environment (a :class:`SimConfig` plus the fields below).

    Attributes:
        episode_seconds: episode length [s]; agents are truncated when it is reached.
        max_cycles: PettingZoo's episode length in control steps; overrides ``episode_seconds`` when set.
        action_mode: ``"motors"`` (normalised motor thrusts) or ``"residual"`` (a bounded correction on top
            of a base policy's command, for residual RL; the env gets the base policy from outside,
            ``agents.residual_env``).
        residual_scale: half-range of the residual correction as a fraction of ``F_max``.
        reward_weights: :class:`RewardWeights`.
        oracle_observations: append the true fault state (effectiveness and bias of each motor) to the
            observation. Privileged: for upper-bound experiments only.

    Validation (besides :class:`SimConfig`'s): ``episode_seconds`` in (0, 1e5] s, ``max_cycles`` None
    or an integer in [1, 1e5 * control_hz] (at most 1e5 s), ``action_mode`` one of
    :data:`ACTION_MODES`, ``residual_scale``
    in (0, 1], ``oracle_observations`` a bool.
    """

    episode_seconds: float = 30.0
    max_cycles: int | None = None
    action_mode: str = "motors"
    residual_scale: float = 0.2
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    oracle_observations: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        owner = type(self).__name__
        set_(
            self,
            "episode_seconds",
            check_real(owner, "episode_seconds", self.episode_seconds, 0.0, MAX_EPISODE_S, lo_open=True, unit="s"),
        )
        max_steps = int(MAX_EPISODE_S * self.control_hz)
        hint = f"at most {MAX_EPISODE_S:g} s at control_hz = {self.control_hz:g}; None uses episode_seconds"
        cycles = check_int(
            owner, "max_cycles", self.max_cycles, 1, max_steps, unit="control steps", allow_none=True, hint=hint
        )
        set_(self, "max_cycles", cycles)
        set_(self, "action_mode", check_choice(owner, "action_mode", self.action_mode, ACTION_MODES, "modes"))
        set_(
            self,
            "residual_scale",
            check_real(
                owner, "residual_scale", self.residual_scale, 0.0, 1.0, lo_open=True, hint="a fraction of F_max"
            ),
        )
        set_(self, "reward_weights", build(RewardWeights, self.reward_weights, owner, "reward_weights"))
        set_(self, "oracle_observations", check_bool(owner, "oracle_observations", self.oracle_observations))

    @property
    def episode_steps(self) -> int:
        """Episode length in control steps."""
        if self.max_cycles is not None:
            return self.max_cycles
        return max(1, int(round(self.episode_seconds * self.control_hz)))

    def replace(self, **changes) -> ScenarioConfig:
        return replace_checked(self, changes)


# The paper's experiments (Section 4): its heterogeneous formation, the Qball-X4 quadrotor (uav_0) and the Qbot2-F
# ground robot (ugv_1) following the leader's square route, the quadrotor at 0.7 m; the first 15 s for forming up
# (the paper's take-off); faults on the quadrotor. followers=("qball", "qball") flies two quadrotors instead.
_PAPER_LEADER = LeaderRoute(waypoints=PAPER_ROUTE, speed=0.1, turn_rate=0.5, height=0.7, start_delay_s=15.0)
PAPER_REAR_FAULT = FaultSpec(vehicle=0, motor="rear", kind="loss_of_effectiveness", onset_s=35.0, magnitude=0.9)
_PAPER_FOLLOWERS = ("qball", "qbot")  # Fig. 9 and Fig. 15: the Qball-X4 and the Qbot2-F
PAPER_RIGHT_FAULT = FaultSpec(vehicle=0, motor="right", kind="over_effectiveness", onset_s=49.0, magnitude=1.05)

_LOOP = LeaderRoute(waypoints=PAPER_ROUTE, speed=0.2, turn_rate=0.8, height=0.7, loop=True)
# start_jitter 0.1 m (was 0.15): with 0.15 m, followers 0 and 2 of a vee of 3 or more at 0.5 m spacing
# (0.71 m apart) could start 2 sqrt(2) * 0.15 = 0.42 m closer, inside the 0.3 m collision distance
# (SimConfig rejects that); 0.1 m keeps them at least 0.42 m apart.
_SLOTS = Formation(shape="vee", spacing=0.5, control_offset=0.2, start_jitter=0.1)


# The stochastic scenarios fly the full measurement chain and a battery: OptiTrack over Wi-Fi (the paper's
# set-up, Section 4) delivers the motion-capture sample one 20 ms control step late, and a pack that starts
# between 70 % and 100 % charge sags under load (a slow common-mode loss of thrust the paper blames for its
# degraded dual-fault estimates). The paper scenarios keep an ideal supply and fresh samples.
_MOCAP = SensorNoise(mocap_latency_steps=1)
_BATTERY = Battery(initial_soc=(0.7, 1.0))


def _scaled_route(scale: float) -> tuple[tuple[float, float], ...]:
    return tuple((scale * x, scale * y) for x, y in PAPER_ROUTE)


SCENARIOS: dict[str, ScenarioConfig] = {
    "nominal": ScenarioConfig(
        leader=_LOOP,
        formation=_SLOTS,
        sensor_noise=SensorNoise(),
        episode_seconds=30.0,
    ),
    "paper_single_fault": ScenarioConfig(
        leader=_PAPER_LEADER,
        # echelon right: from the paper's start positions neither follower crosses the other's path
        formation=Formation(offsets=((-0.3, -0.25), (-0.3, -0.75)), start_positions=((0.8, 0.45), (0.1, 1.0))),
        followers=_PAPER_FOLLOWERS,
        faults=(PAPER_REAR_FAULT,),
        sensor_noise=SensorNoise(),
        episode_seconds=90.0,
    ),
    "paper_dual_fault": ScenarioConfig(
        leader=_PAPER_LEADER,
        formation=Formation(offsets=((-0.3, 0.25), (-0.3, -0.25)), start_positions=((-0.4, 0.0), (-0.5, 0.7))),
        followers=_PAPER_FOLLOWERS,
        faults=(PAPER_REAR_FAULT, PAPER_RIGHT_FAULT),
        sensor_noise=SensorNoise(),
        episode_seconds=90.0,
    ),
    "random_faults": ScenarioConfig(
        leader=_LOOP,
        formation=_SLOTS,
        faults=FaultProcess(),
        turbulence=Turbulence(sigma=(0.1, 0.1, 0.05)),
        sensor_noise=_MOCAP,
        battery=_BATTERY,
        param_uncertainty=ParamUncertainty(),
        episode_seconds=30.0,
    ),
    "severe_faults": ScenarioConfig(
        leader=_LOOP,
        formation=_SLOTS,
        faults=FaultProcess(
            vehicle_fault_prob=1.0,
            kinds=(("loss_of_effectiveness", 3.0), ("stuck", 1.0), ("incipient", 1.0), ("intermittent", 1.0)),
            loss_of_effectiveness=(0.55, 0.75),
            incipient_final=(0.5, 0.7),
            intermittent_effectiveness=(0.3, 0.6),
            onset_s=(5.0, 20.0),
        ),
        turbulence=Turbulence(sigma=(0.1, 0.1, 0.05)),
        sensor_noise=_MOCAP,
        battery=_BATTERY,
        param_uncertainty=ParamUncertainty(),
        episode_seconds=30.0,
    ),
    "wind": ScenarioConfig(
        leader=_LOOP,
        formation=_SLOTS,
        faults=FaultProcess(
            vehicle_fault_prob=0.5, kinds=(("loss_of_effectiveness", 1.0),), loss_of_effectiveness=(0.55, 0.75)
        ),
        wind=(1.0, 0.5, 0.0),
        turbulence=Turbulence(sigma=(0.3, 0.3, 0.15)),
        sensor_noise=_MOCAP,
        battery=_BATTERY,
        param_uncertainty=ParamUncertainty(),
        episode_seconds=30.0,
    ),
    "comm_faults": ScenarioConfig(
        leader=_LOOP,
        formation=_SLOTS,
        faults=FaultProcess(),
        comm_drop_prob=0.3,
        comm_delay_steps=3,
        sensor_noise=SensorNoise(mocap_latency_steps=1, mocap_dropout_prob=0.05),
        battery=_BATTERY,
        param_uncertainty=ParamUncertainty(),
        episode_seconds=30.0,
    ),
    "large_swarm": ScenarioConfig(
        num_followers=16,
        leader=LeaderRoute(waypoints=_scaled_route(4.0), speed=0.3, turn_rate=0.5, height=1.5, loop=True),
        formation=Formation(shape="grid", spacing=0.8, start_jitter=0.1),
        faults=FaultProcess(vehicle_fault_prob=0.25),
        turbulence=Turbulence(sigma=(0.1, 0.1, 0.05)),
        sensor_noise=_MOCAP,
        battery=_BATTERY,
        param_uncertainty=ParamUncertainty(),
        limits=Limits(arena_half_size=12.0, ceiling=6.0),
        episode_seconds=40.0,
    ),
}


def scenarios() -> tuple[str, ...]:
    """Names of the built-in scenarios."""
    return tuple(SCENARIOS)


def make_scenario(scenario: str | ScenarioConfig = "random_faults", **overrides) -> ScenarioConfig:
    """A :class:`ScenarioConfig` from a scenario name (or config) with ``overrides`` applied.

    Raises:
        UnknownConfigKeyError: an override is not a field (the message lists the valid ones).
        ConfigError: an unknown scenario name or an invalid value.
    """
    if isinstance(scenario, ScenarioConfig):
        base = scenario
    elif isinstance(scenario, str) and scenario in SCENARIOS:
        base = SCENARIOS[scenario]
    else:
        raise ConfigError(f"unknown scenario {scenario!r}; valid scenarios are {', '.join(SCENARIOS)}")
    if not overrides:
        return base
    try:
        return base.replace(**overrides)
    except UnknownConfigKeyError:
        raise
    except TypeError as e:  # a dataclass rejecting a value's type
        raise ConfigError(f"invalid override for scenario {scenario!r}: {e}") from e
