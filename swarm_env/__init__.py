"""swarm_env: leader-follower quadrotor swarm with actuator faults, as a PettingZoo env over a batched simulator.

Entry points, each ``factory(scenario, *, keyword arguments, **overrides)``: :func:`parallel_env` (PettingZoo
ParallelEnv), :func:`env` (AEC), :func:`raw_env`, :class:`SingleVehicleEnv` (Gymnasium), :func:`vec_env` (SB3
VecEnv :class:`SwarmVecEnv`, ``E x N`` slots), :func:`vector_env` (Gymnasium VectorEnv :class:`SwarmVectorEnv`);
:class:`SwarmSim` (the batched core); :func:`scenarios`; :func:`episode_seed` (the training, validation and test
splits' episodes, :mod:`swarm_env.splits`). ``__all__`` is the user-facing API; the layers under it
are reached from their modules (``swarm_env.task.TaskLayer``, ``swarm_env.core.MESSAGE_NAMES``, ...).
"""

from . import _deprecation
from .config import Limits, SimConfig
from .core import LEADER_NAMES, MEASUREMENT_NAMES, MESSAGE_NAMES, SwarmSim  # noqa: F401 (the last two: not in __all__)
from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .dynamics import STATUS_NAMES
from .env import CRASHED_MODES, SwarmParallelEnv, env, parallel_env, raw_env, readable_info
from .errors import (
    ActionError,
    ArgumentError,
    ConfigError,
    EpisodeEndedError,
    NotResetError,
    SwarmEnvError,
    UnknownConfigKeyError,
)
from .faults import FAULT_KINDS, FaultProcess, FaultSpec
from .formation import Formation
from .ground import FOLLOWER_TYPES, WHEEL_NAMES, QbotParams
from .gym_env import SingleVehicleEnv
from .leader import PAPER_ROUTE, LeaderRoute
from .params import MOTOR_NAMES, STATE_NAMES, QuadParams
from .scenarios import SCENARIOS, RewardWeights, ScenarioConfig, make_scenario, scenarios
from .splits import Split, episode_seed, episode_seeds
from .task import GROUND_OBS_NAMES, OBS_DIM, OBS_LAYOUT, OBS_NAMES

PARALLEL_ENV_ID = "swarm_env/Formation-v0"
"""PettingZoo registry id (``pettingzoo.make("parallel", PARALLEL_ENV_ID, scenario=...)``; also ``"aec"``)."""
SINGLE_ENV_ID = "swarm_env/SingleFollower-v0"
"""Gymnasium registry id of :class:`SingleVehicleEnv` (``gymnasium.make(SINGLE_ENV_ID, scenario=...)``) and of
:class:`SwarmVectorEnv` (``gymnasium.make_vec(SINGLE_ENV_ID, num_envs=E, vectorization_mode="vector_entry_point",
scenario=...)``)."""


def _register() -> None:
    import gymnasium
    import pettingzoo

    if PARALLEL_ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", PARALLEL_ENV_ID, entry_point="swarm_env.env:parallel_env")
        pettingzoo.register("aec", PARALLEL_ENV_ID, entry_point="swarm_env.env:env")
    if SINGLE_ENV_ID not in gymnasium.registry:
        gymnasium.register(
            SINGLE_ENV_ID,
            entry_point="swarm_env.gym_env:SingleVehicleEnv",
            vector_entry_point="swarm_env.vector:vector_env",  # called as vector_env(num_envs=E, **kwargs)
        )


_VECTOR = ("SwarmVecEnv", "SwarmVectorEnv", "vec_env", "vector_env")
"""Served from :mod:`swarm_env.vector` on first use: it imports stable_baselines3 (and torch)."""
_MOVED = _deprecation.moved(__name__, {"TaskLayer": "swarm_env.task", "DesignError": "agents.errors"}, stacklevel=4)


def __getattr__(name: str):
    if name in _VECTOR:
        from . import vector

        value = globals()[name] = getattr(vector, name)
        return value
    return _MOVED(name)


_register()

__all__ = [
    # factories and faces
    "parallel_env",
    "env",
    "raw_env",
    "SingleVehicleEnv",
    "vec_env",
    "vector_env",
    "SwarmParallelEnv",
    "SwarmVecEnv",
    "SwarmVectorEnv",
    "CRASHED_MODES",
    "readable_info",
    "SwarmSim",
    # registry ids
    "PARALLEL_ENV_ID",
    "SINGLE_ENV_ID",
    # scenarios and configuration
    "SCENARIOS",
    "scenarios",
    "make_scenario",
    "ScenarioConfig",
    "RewardWeights",
    "SimConfig",
    "Limits",
    "QuadParams",
    "QbotParams",
    "FOLLOWER_TYPES",
    "Formation",
    "LeaderRoute",
    "PAPER_ROUTE",
    "FaultSpec",
    "FaultProcess",
    "ParamUncertainty",
    "SensorNoise",
    "Turbulence",
    # episode splits (training, validation, test: disjoint seed streams)
    "Split",
    "episode_seed",
    "episode_seeds",
    # name tables of the spaces and infos
    "OBS_DIM",
    "OBS_LAYOUT",
    "OBS_NAMES",
    "GROUND_OBS_NAMES",
    "MOTOR_NAMES",
    "WHEEL_NAMES",
    "STATE_NAMES",
    "LEADER_NAMES",
    "STATUS_NAMES",
    "FAULT_KINDS",
    # errors
    "SwarmEnvError",
    "ConfigError",
    "UnknownConfigKeyError",
    "ActionError",
    "ArgumentError",
    "EpisodeEndedError",
    "NotResetError",
]
