"""swarm_env: batched leader-follower quadrotor swarm simulator with actuator faults."""

from .config import Limits, SimConfig
from .core import LEADER_NAMES, MEASUREMENT_NAMES, MESSAGE_NAMES, SwarmSim
from .disturbances import ParamUncertainty, SensorNoise, Turbulence
from .dynamics import STATUS_NAMES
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
from .leader import PAPER_ROUTE, LeaderRoute
from .params import MOTOR_NAMES, STATE_NAMES, QuadParams

__all__ = [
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
