"""swarm_env: leader-follower quadrotor swarm with actuator faults, as a PettingZoo env over a batched simulator.

Entry points: :func:`parallel_env` (PettingZoo ParallelEnv), :func:`env` (AEC), :func:`raw_env`,
:class:`SwarmSim` (the batched core), :class:`SingleVehicleEnv` (Gymnasium), :func:`vec_env` (SB3 VecEnv,
``E x N`` slots), :class:`SwarmVectorEnv` (Gymnasium VectorEnv), :func:`scenarios`.
"""

from .config import Limits, SimConfig
from .core import LEADER_NAMES, MEASUREMENT_NAMES, MESSAGE_NAMES, SwarmSim
from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .dynamics import STATUS_NAMES
from .env import (
    CRASHED_MODES,
    OBS_DIM,
    OBS_LAYOUT,
    OBS_NAMES,
    SwarmParallelEnv,
    TaskLayer,
    env,
    parallel_env,
    raw_env,
    readable_info,
)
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
        gymnasium.register(SINGLE_ENV_ID, entry_point="swarm_env.gym_env:SingleVehicleEnv",
                           vector_entry_point="swarm_env.vector:make_vector_env")  # fmt: skip


def vec_env(scenario="random_faults", num_envs: int = 1, action_mode: str = "motors", **overrides):
    """The task as a Stable-Baselines3 VecEnv with ``num_envs x num_followers`` slots; see
    :func:`swarm_env.vector.vec_env` (imported on first use: it needs stable_baselines3 and torch)."""
    from .vector import vec_env as _vec_env

    return _vec_env(scenario, num_envs=num_envs, action_mode=action_mode, **overrides)


def __getattr__(name: str):
    if name in ("SwarmVecEnv", "SwarmVectorEnv"):  # lazily: swarm_env.vector imports stable_baselines3 (torch)
        from . import vector

        return getattr(vector, name)
    raise AttributeError(f"module 'swarm_env' has no attribute {name!r}")


_register()

__all__ = [
    "CRASHED_MODES",
    "OBS_DIM",
    "OBS_LAYOUT",
    "OBS_NAMES",
    "PARALLEL_ENV_ID",
    "RewardWeights",
    "SCENARIOS",
    "SINGLE_ENV_ID",
    "ScenarioConfig",
    "SingleVehicleEnv",
    "SwarmParallelEnv",
    "SwarmVecEnv",
    "SwarmVectorEnv",
    "TaskLayer",
    "vec_env",
    "env",
    "make_scenario",
    "parallel_env",
    "readable_info",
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
