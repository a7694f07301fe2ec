"""swarm_env: leader-follower quadrotor swarm with actuator faults, as a PettingZoo env over a batched simulator.

Entry points: :func:`parallel_env` (PettingZoo ParallelEnv), :func:`env` (AEC), :func:`raw_env`,
:class:`SwarmSim` (the batched core), :class:`SingleVehicleEnv` (Gymnasium), :func:`scenarios`.
"""

from .config import Limits, SimConfig
from .core import LEADER_NAMES, MEASUREMENT_NAMES, MESSAGE_NAMES, SwarmSim
from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .dynamics import STATUS_NAMES
from .env import OBS_LAYOUT, OBS_NAMES, SwarmParallelEnv, env, parallel_env, raw_env
from .errors import (
    ActionError,
    ConfigError,
    DesignError,
    EpisodeEndedError,
    NotResetError,
    SwarmEnvError,
    UnknownConfigKeyError,
)
from .faults import FAULT_KINDS, FaultProcess, FaultSpec
from .formation import Formation
from .gym_env import SingleVehicleEnv
from .leader import PAPER_ROUTE, LeaderRoute
from .params import MOTOR_NAMES, STATE_NAMES, QuadParams
from .scenarios import SCENARIOS, RewardWeights, ScenarioConfig, make_scenario, scenarios

PARALLEL_ENV_ID = "swarm_env/Formation-v0"
"""PettingZoo registry id (``pettingzoo.make("parallel", PARALLEL_ENV_ID, scenario=...)``; also ``"aec"``)."""
SINGLE_ENV_ID = "swarm_env/SingleFollower-v0"
"""Gymnasium registry id of :class:`SingleVehicleEnv` (``gymnasium.make(SINGLE_ENV_ID, scenario=...)``)."""


def _register() -> None:
    import gymnasium
    import pettingzoo

    if PARALLEL_ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", PARALLEL_ENV_ID, entry_point="swarm_env.env:parallel_env")
        pettingzoo.register("aec", PARALLEL_ENV_ID, entry_point="swarm_env.env:env")
    if SINGLE_ENV_ID not in gymnasium.registry:
        gymnasium.register(SINGLE_ENV_ID, entry_point="swarm_env.gym_env:SingleVehicleEnv")


_register()

__all__ = [
    "OBS_LAYOUT",
    "OBS_NAMES",
    "PARALLEL_ENV_ID",
    "RewardWeights",
    "SCENARIOS",
    "SINGLE_ENV_ID",
    "ScenarioConfig",
    "SingleVehicleEnv",
    "SwarmParallelEnv",
    "env",
    "make_scenario",
    "parallel_env",
    "raw_env",
    "scenarios",
    "ActionError",
    "ConfigError",
    "DesignError",
    "EpisodeEndedError",
    "FAULT_KINDS",
    "FaultProcess",
    "FaultSpec",
    "Formation",
    "LEADER_NAMES",
    "LeaderRoute",
    "Limits",
    "MEASUREMENT_NAMES",
    "MESSAGE_NAMES",
    "MOTOR_NAMES",
    "NotResetError",
    "PAPER_ROUTE",
    "ParamUncertainty",
    "QuadParams",
    "STATE_NAMES",
    "STATUS_NAMES",
    "SensorNoise",
    "SimConfig",
    "SwarmEnvError",
    "SwarmSim",
    "Turbulence",
    "UnknownConfigKeyError",
]
