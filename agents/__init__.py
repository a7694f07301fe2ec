"""Controllers for ``swarm_env``: the paper's reduced-order SMO fault-tolerant controller and baselines.

``agents.make(name, env, **params)`` builds a policy acting through the env's observation/action
interface (see :mod:`agents.base`). Names: :data:`POLICIES`. ``agents.load(path, env)`` loads a policy trained
by ``baselines/train.py`` behind the same interface.
"""

from __future__ import annotations

from swarm_env._deprecation import legacy_positional, moved
from swarm_env.errors import ConfigError

from .base import Policy
from .classical import CLASSICAL_POLICIES
from .errors import DesignError
from .ftc import SMOFTC, FTCCascade, OracleFTC
from .ismc import ISMCGains
from .learned import LearnedPolicy, LearnedResidualPolicy, ShippedPolicy, ShippedResidualPolicy, load
from .outer_loop import FORMATION_LAWS, FormationGains, SlotTrackingGains
from .pid import PIDCascade, PIDGains, PIDPolicy
from .quad_observer import ObserverGains
from .relaxed_hover import RelaxedHoverGains
from .safety import SeparationGains

POLICIES: dict[str, type[Policy]] = {
    **CLASSICAL_POLICIES,
    "ppo": ShippedPolicy,
    "ppo_residual": ShippedResidualPolicy,
}
"""Registered policy names -> classes (``ppo`` and ``ppo_residual`` load the shipped learned models)."""

CLASSICAL = tuple(CLASSICAL_POLICIES)
"""The model-based policies (no learned weights)."""


def make(name: str, env, **params) -> Policy:
    """A policy by name for ``env`` (a ``swarm_env.parallel_env()``); ``params`` go to its constructor."""
    try:
        cls = POLICIES[name]
    except KeyError:
        raise ConfigError(f"unknown policy {name!r}; valid policies are {', '.join(POLICIES)}") from None
    return cls(env, **params)


@legacy_positional("base", "render_mode")
def residual_env(scenario="random_faults", *, base: str = "smo_ftc", render_mode: str | None = None, **overrides):
    """``swarm_env.parallel_env(scenario, action_mode="residual", **overrides)`` whose actions correct the
    command of the policy ``base`` (designed for that env, from its nominal model): residual RL over a
    model-based controller, composed here so that ``swarm_env`` stays free of ``agents``. An all-zero action
    flies ``base``."""
    import swarm_env

    if base not in POLICIES:
        raise ConfigError(f"unknown base policy {base!r}; valid policies are {', '.join(POLICIES)}")
    return swarm_env.parallel_env(
        scenario, render_mode=render_mode, action_mode="residual", base_policy=lambda env: make(base, env), **overrides
    )


@legacy_positional("num_envs", "base")
def residual_vec_env(scenario="random_faults", *, num_envs: int = 1, base: str = "smo_ftc", **overrides):
    """``swarm_env.vec_env(scenario, num_envs=num_envs, action_mode="residual", **overrides)`` (an SB3 VecEnv with
    ``num_envs x num_followers`` slots) whose actions correct the command of the batched policy ``base``, built
    for that vec env: residual RL at the batched simulator's speed. An all-zero action flies ``base``."""
    import swarm_env

    if base not in POLICIES:
        raise ConfigError(f"unknown base policy {base!r}; valid policies are {', '.join(POLICIES)}")
    return swarm_env.vec_env(
        scenario, num_envs=num_envs, action_mode="residual", base_policy=lambda venv: make(base, venv), **overrides
    )


__all__ = [
    "DesignError",
    "FTCCascade",
    "FORMATION_LAWS",
    "FormationGains",
    "ISMCGains",
    "ObserverGains",
    "RelaxedHoverGains",
    "SeparationGains",
    "SlotTrackingGains",
    "LearnedPolicy",
    "OracleFTC",
    "PIDCascade",
    "PIDGains",
    "PIDPolicy",
    "CLASSICAL",
    "POLICIES",
    "LearnedResidualPolicy",
    "ShippedPolicy",
    "ShippedResidualPolicy",
    "Policy",
    "SMOFTC",
    "load",
    "make",
    "residual_env",
    "residual_vec_env",
]

__getattr__ = moved(
    __name__,
    {"ShippedPPO": "agents.learned:ShippedPolicy", "ResidualLearnedPolicy": "agents.learned:ShippedResidualPolicy"},
)
