"""Controllers for ``swarm_env``: the paper's reduced-order SMO fault-tolerant controller and baselines.

``agents.make(name, env, **params)`` builds a policy acting through the env's observation/action
interface (see :mod:`agents.base`). Names: :data:`POLICIES`.
"""

from __future__ import annotations

from swarm_env.errors import ConfigError

from .base import Policy
from .ftc import SMOFTC, FTCCascade, OracleFTC, SMOFTCFullOrder
from .pid import PIDCascade, PIDGains, PIDPolicy

POLICIES: dict[str, type[Policy]] = {
    "smo_ftc": SMOFTC,
    "nominal": FTCCascade,
    "pid": PIDPolicy,
    "oracle_ftc": OracleFTC,
    "smo_ftc_full_order": SMOFTCFullOrder,
}
"""Registered policy names -> classes."""


def make(name: str, env, **params) -> Policy:
    """A policy by name for ``env`` (a ``swarm_env.parallel_env()``); ``params`` go to its constructor."""
    try:
        cls = POLICIES[name]
    except KeyError:
        raise ConfigError(f"unknown policy {name!r}; valid policies are {', '.join(POLICIES)}") from None
    return cls(env, **params)


__all__ = [
    "FTCCascade",
    "OracleFTC",
    "PIDCascade",
    "PIDGains",
    "PIDPolicy",
    "POLICIES",
    "Policy",
    "SMOFTC",
    "SMOFTCFullOrder",
    "make",
]
