"""Held-out, paired comparison of policies on the batched core (``baselines.batched_eval``).

    python -m baselines.compare --policies smo_ftc nominal ppo ppo_residual --scenarios random_faults \\
        severe_faults --episodes 100 --seed 0 [--split test] [--reference smo_ftc] [--out results/compare.json]

Every policy flies the same ``--episodes`` episodes of each scenario (episode ``k`` of the test split under
``--seed``, ``swarm_env.episode_seed("test", seed, k)``, the benchmark's episodes: never flown in training;
identical fault schedules, parameter draws, wind, turbulence, noise and packet losses), all episodes of one policy
as one batch. Prints one table per scenario: mean and 95 % bootstrap interval over episodes of the crash rate
(fraction of followers), the faulty followers' crash rate, formation and height RMSE after the fault onset (faulty
followers only, to the end of the episode; ``baselines.batched_eval``), the swarm formation RMSE (t >= 5 s)
and the mean follower return; then the paired difference of each policy to ``--reference`` on the same
episodes (negative: fewer crashes / smaller error than the reference), with its interval. ``policy=PATH``
loads a training run (``agents.load``) under the name ``policy``; ``policy=RUN_A,RUN_B,RUN_C`` the training seeds of
one recipe, each flown as ``policy[k]``, then their row: the mean of the seeds' means with a 95 % t-interval across
seeds (``baselines.stats.across_seeds``). ``--reference`` must name one of the policies
(default: ``smo_ftc`` when it is one, else the first); every argument is checked before anything runs or is
written.
"""

from __future__ import annotations

import argparse
import json
import math
import time

from ._cli import make_dir, planned_file, positive_int, seed
from .plan import DEFAULT_SPLIT, SPLITS

METRICS = (
    ("crash_rate", "crash rate", 1.0, "{:.3f}"),
    ("faulty_crash_rate", "faulty crash rate", 1.0, "{:.3f}"),
    ("after_first_onset_formation_rmse_m", "formation RMSE after 1st onset [cm]", 100.0, "{:.1f}"),
    ("after_first_onset_height_rmse_m", "height RMSE after 1st onset [cm]", 100.0, "{:.2f}"),
    ("formation_rmse_m", "formation RMSE [cm]", 100.0, "{:.1f}"),
    ("return", "return", 1.0, "{:.0f}"),
)


def _fmt(ci, scale, fmt) -> str:
    m, lo, hi = ci
    if math.isnan(m):
        return "-"
    return f"{fmt.format(m * scale)} [{fmt.format(lo * scale)}, {fmt.format(hi * scale)}]"


def compare(
    policies: list[str], scenarios: list[str], episodes: int, seed: int, reference: str | None, split="test"
) -> dict:
    """Every policy on ``episodes`` episodes of each scenario: episode ``k`` of ``split`` under ``seed`` (default
    the test split, the benchmark's episodes; ``None``, the plain seeds ``seed + k``, is deprecated)."""
    from .batched_eval import run_batch
    from .plan import check_split, make_policy, policy_name
    from .stats import across_seeds, paired_difference

    split = check_split(split, "compare")
    out: dict = {"episodes": episodes, "split": split, "seed": seed, "reference": reference, "scenarios": {}}
    for scenario in scenarios:
        per: dict = {}
        groups: dict[str, list[str]] = {}
        for spec in policies:
            name = policy_name(spec)
            seeds = seed_runs(spec)
            if len(seeds) > 1:
                groups[name] = [f"{name}[{k}]" for k in range(len(seeds))]
            for flown, sub in zip(groups.get(name, [name]), seeds, strict=True):
                t0 = time.perf_counter()
                res = run_batch(lambda v, sub=sub: make_policy(sub, v), scenario, episodes, seed=seed, split=split)
                per[flown] = {
                    "per_episode": {k: v.tolist() for k, v in res.per_episode().items()},
                    "summary": res.summary(),
                    "wall_s": time.perf_counter() - t0,
                    "us_per_agent_step": 1e6 * res.wall_s / max(res.agent_steps, 1),
                }
        if reference in per:
            ref = per[reference]["per_episode"]
            for r in per.values():
                r["vs_reference"] = {k: paired_difference(r["per_episode"][k], ref[k]) for k, *_ in METRICS}
        for name, members in groups.items():  # the seeds of one recipe: their means, a t-interval across seeds
            rows = [per[m] for m in members]
            agg = {"seeds": members, "wall_s": sum(r["wall_s"] for r in rows)}
            # a rate stays in [0, 1] (its difference in [-1, 1]) and an RMSE [m] >= 0, as the bootstrap keeps them
            rate = {k: k.endswith("crash_rate") for k, *_ in METRICS}
            bounds = {k: (0.0, 1.0) if rate[k] else (0.0, math.inf) if k.endswith("_m") else None for k, *_ in METRICS}
            agg["summary"] = {k: across_seeds([r["summary"][k][0] for r in rows], bounds=bounds[k]) for k, *_ in METRICS}
            if reference in per:
                agg["vs_reference"] = {
                    k: across_seeds([r["vs_reference"][k][0] for r in rows], bounds=(-1.0, 1.0) if rate[k] else None)
                    for k, *_ in METRICS
                }
            per[name] = agg
        out["scenarios"][scenario] = per
    return out


def seed_runs(spec: str) -> list[str]:
    """The policy specs of ``spec``: ``name=RUN_A,RUN_B,...`` (the training seeds of one recipe) gives one
    ``name=RUN`` per run; any other spec itself."""
    if "=" not in spec:
        return [spec]
    name, paths = spec.split("=", 1)
    return [f"{name}={p}" for p in paths.split(",") if p]


def table(result: dict) -> str:
    lines = []
    ref = result["reference"]
    seeds_note = (
        "; a recipe's row over its training seeds `name[k]`: the mean of the seeds' means [95 % t-interval across "
        "seeds]"
    )
    n, split = result["episodes"], result.get("split")
    if split is None:
        which = f"seeds {result['seed']}..{result['seed'] + n - 1}"
    else:
        which = f"episodes 0..{n - 1} of the {split} split, seed {result['seed']}"
    for scenario, per in result["scenarios"].items():
        grouped = any("seeds" in r for r in per.values())
        lines.append(
            f"\n### {scenario}: {n} episodes, {which} (mean [95 % bootstrap] over episodes"
            f"{seeds_note if grouped else ''})\n"
        )
        head = ["policy", *(label for _, label, *_ in METRICS), "wall [s]"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for name, r in per.items():
            cells = [_fmt(r["summary"][k], s, f) for k, _, s, f in METRICS]
            label = f"**{name}** ({len(r['seeds'])} seeds)" if "seeds" in r else name
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {r['wall_s']:.1f} |")
        if ref in per:
            lines.append(f"\npaired difference to {ref} (same episodes; negative = fewer crashes / smaller error):\n")
            lines.append("| " + " | ".join(head[:-1]) + " |")
            lines.append("|" + "---|" * (len(head) - 1))
            for name, r in per.items():
                if name != ref:
                    cells = [_fmt(r["vs_reference"][k], s, f) for k, _, s, f in METRICS]
                    label = f"**{name}** ({len(r['seeds'])} seeds)" if "seeds" in r else name
                    lines.append(f"| {label} - {ref} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m baselines.compare", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--policies", nargs="+", required=True, help="names (agents.POLICIES), name=RUN_PATH or name=RUN_A,RUN_B,..."
    )
    ap.add_argument("--scenarios", nargs="+", default=["random_faults", "severe_faults"])
    ap.add_argument("--episodes", type=positive_int, default=100)
    ap.add_argument("--seed", type=seed, default=0, help="episode k: the --split's episode k under this seed")
    ap.add_argument("--split", choices=SPLITS, default=DEFAULT_SPLIT, help="the episodes' split (default test)")
    ap.add_argument(
        "--reference",
        default=None,
        help="policy the paired differences are taken to (default smo_ftc if listed, else the first)",
    )
    ap.add_argument("--out", type=planned_file, default=None, help="JSON file with every per-episode value")
    args = ap.parse_args(argv)
    from .plan import check_specs, policy_name

    check_specs(ap, args.policies, args.scenarios, seeds=True)
    names = [policy_name(p) for p in args.policies]
    if args.reference is None:
        args.reference = "smo_ftc" if "smo_ftc" in names else names[0]
    elif args.reference not in names:
        ap.error(f"--reference {args.reference!r} is not one of the policies ({', '.join(names)})")
    if args.out is not None:
        make_dir(args.out.parent)
    result = compare(args.policies, args.scenarios, args.episodes, args.seed, args.reference, split=args.split)
    print(table(result))
    if args.out is not None:
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(json.dumps(result, indent=1, default=float))
        tmp.replace(args.out)
        print(f"\nwrote {args.out}")
    return result


if __name__ == "__main__":
    main()
