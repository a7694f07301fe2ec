"""How a learned policy's paired gain over a reference is spread over the episodes (docs/learning.md, "Across
training seeds").

    python docs/scripts/paired_tail.py agents/models/ppo_residual agents/models/replicas/ppo_residual/seed1 \
        agents/models/replicas/ppo_residual/seed2 --episodes 1000 --seed 41000

Flies the reference (``--reference``, default ``smo_ftc``) and each policy (an ``agents`` name or a run folder) on
the first ``--episodes`` episodes of the test split (seed ``--seed``) of ``--scenario`` (default ``severe_faults``)
and prints, per policy, the paired per-episode difference of ``--metric`` (default the faulty followers' height
RMSE after the first onset, cm): its mean (what the benchmark's table reports), its median, the fraction of the
episodes where the policy is better, and the share of the sum of the differences' magnitudes held by the 10
largest.
"""

from __future__ import annotations

import argparse

import numpy as np


def per_episode(policy: str, scenario: str, episodes: int, seed: int, metric: str) -> np.ndarray:
    import agents
    from baselines.batched_eval import run_batch

    spec = policy if policy in agents.POLICIES else (lambda v: agents.load(policy, v))
    return run_batch(spec, scenario, episodes, seed=seed, split="test").per_episode()[metric]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--reference", default="smo_ftc")
    ap.add_argument("--scenario", default="severe_faults")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=41000)
    ap.add_argument("--metric", default="after_first_onset_height_rmse_m")
    args = ap.parse_args()
    scale = 100.0 if args.metric.endswith("_m") else 1.0
    ref = per_episode(args.reference, args.scenario, args.episodes, args.seed, args.metric)
    for policy in args.policies:
        d = (per_episode(policy, args.scenario, args.episodes, args.seed, args.metric) - ref) * scale
        d = d[np.isfinite(d)]
        top = np.sort(np.abs(d))[::-1]
        print(
            f"{policy} - {args.reference}, {d.size} episodes: mean {d.mean():+.3f}, median {np.median(d):+.3f}, "
            f"better in {np.mean(d < 0):.0%}, the 10 largest |differences| hold {top[:10].sum() / top.sum():.0%}"
        )


if __name__ == "__main__":
    main()
