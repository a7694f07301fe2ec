"""What a benchmark run flies: policy specs, the jobs they split into, and the checks of both before any compute.

A policy spec is a name in ``agents.POLICIES`` or ``name=RUN_PATH`` (a ``baselines.train`` run or model .zip).
A :class:`Job` is a chunk of consecutive episodes of one (policy, scenario); :func:`plan` splits a run into them
(``baselines.jobs`` flies them).

The benchmark's episodes are the test split's (:data:`DEFAULT_SPLIT`, ``swarm_env.splits``): episode ``k`` of a
run with ``--seed s`` is ``swarm_env.episode_seed("test", s, k)``, a stream that no training run's episodes
(``baselines.train``: the ``"train"`` split, its held-out evaluations the ``"validation"`` split) and no plain seed
can reproduce.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from swarm_env import _deprecation
from swarm_env.splits import split_value

DEFAULT_SCENARIOS = ("paper_single_fault", "paper_dual_fault", "random_faults", "severe_faults")
DEFAULT_POLICIES = ("smo_ftc", "nominal", "pid", "oracle_ftc", "ppo", "ppo_residual")
DEFAULT_SPLIT = "test"
"""The split the benchmark's episodes come from (``baselines.evaluate``, ``baselines.main``, ``baselines.compare``,
``baselines.paper``)."""
SPLITS = ("test", "validation", "train")
"""The values of the commands' ``--split``."""


def policy_name(spec: str) -> str:
    """``name`` of ``name`` or ``name=PATH``."""
    return spec.split("=", 1)[0]


def make_policy(spec: str, venv):
    """The policy ``spec`` (a name in ``agents.POLICIES`` or ``name=RUN_PATH``) built for ``venv``."""
    import agents

    if "=" in spec:
        return agents.load(spec.split("=", 1)[1], venv)
    return agents.make(spec, venv)


def is_privileged(spec: str) -> bool:
    """Whether the policy reads the true faults (a registered policy marked ``privileged``)."""
    import agents

    return "=" not in spec and getattr(agents.POLICIES.get(spec), "privileged", False)


@dataclass(frozen=True)
class Job:
    """Episodes ``first .. first + count - 1`` of ``split`` under ``seed`` (``swarm_env.episode_seed(split, seed,
    k)``; ``split`` None: the plain seeds ``seed + first ..``) of ``policy`` on ``scenario``."""

    policy: str
    scenario: str
    first: int
    count: int
    seed: int
    threads: int | None = None
    split: str | None = DEFAULT_SPLIT


def plan(
    policies, scenarios, episodes: int, seed: int, chunk: int, threads: int | None = None, split=DEFAULT_SPLIT
) -> list[Job]:
    """The jobs of a run: every (policy, scenario) split into chunks of at most ``chunk`` episodes of ``split``
    (None: plain seeds, deprecated for the benchmark, :func:`check_split`)."""
    split = None if split is None else str(split_value(split))
    return [
        Job(p, s, first, min(chunk, episodes - first), seed, threads, split)
        for s in scenarios
        for p in policies
        for first in range(0, episodes, chunk)
    ]


def check_split(split, where: str):
    """``split`` by name (a ``ValueError`` for an unknown one); None (plain seeds ``seed + k``, the episodes of the
    benchmark before splits, which a plain-seeded training run also flies) works with a ``DeprecationWarning``."""
    if split is None:
        _deprecation.warn(
            f"{where}(split=None): plain seeds seed + k are the benchmark's episodes before splits, the ones a "
            f"plain-seeded training run flies too; the benchmark's are the test split's (split={DEFAULT_SPLIT!r})",
            stacklevel=4,
        )
        return None
    return str(split_value(split))


def check_specs(ap: argparse.ArgumentParser, policies, scenarios, seeds: bool = False) -> None:
    """Argparse errors for unknown policies or scenarios, missing run paths and repeated names (shared by the
    evaluation and comparison commands); ``seeds``: ``NAME=RUN_A,RUN_B`` (the training seeds of one recipe) is
    allowed, each run checked."""
    import agents
    import swarm_env

    names = [policy_name(p) for p in policies]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        ap.error(f"policy names must be unique, {dup} repeat; rename one as NAME=RUN_PATH")
    for spec in policies:
        if "=" in spec:
            name, path = spec.split("=", 1)
            for one in path.split(",") if seeds else [path]:
                if not name or not Path(one).exists():
                    what = "NAME=RUN_PATH or NAME=RUN_A,RUN_B,... (seeds)" if seeds else "NAME=RUN_PATH"
                    ap.error(f"{spec!r}: no run at {one}; expected {what} with existing run folders or model .zip")
        elif spec not in agents.POLICIES:
            ap.error(f"unknown policy {spec!r}; valid: {', '.join(agents.POLICIES)} or NAME=RUN_PATH")
    for s in scenarios:
        if s not in swarm_env.scenarios():
            ap.error(f"unknown scenario {s!r}; valid: {', '.join(swarm_env.scenarios())}")
    if len(set(scenarios)) != len(scenarios):
        ap.error("each scenario may be given once")
