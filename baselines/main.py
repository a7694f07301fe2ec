"""Main job (``make run``): the default benchmark, then the paper's figures.

Every classical policy and the shipped learned ones (``baselines.plan.DEFAULT_POLICIES``) on the paper's two
experiments (``paper_single_fault``: rear motor at 90 % from 35 s; ``paper_dual_fault``: plus the right motor at
105 % from 49 s) and the stochastic ``random_faults`` and ``severe_faults``, 100 paired episodes each (the test
split's, which no training run flies: ``swarm_env.splits``), flown as batches (``baselines.evaluate``). Writes
into ``--out`` (default ``results/``): ``summary.md`` / ``.csv``, ``episodes/``, ``figures/``, ``run.json``, and the
paper's Fig. 4-15 reproduced for the reference policy to
``paper/`` (``baselines.paper``); prints the tables and the comparison with the paper's reported results.

    python -m baselines.main [--episodes 100] [--policies ...] [--scenarios ...] [--workers W] [--out results]
"""

from __future__ import annotations

import argparse
import math

from . import evaluate as ev

PAPER_CLAIMS = (
    "Paper (Section 4, hardware): height back at 0.7 m within 2-3 s of the 35 s fault; pitch back after about 8 s; "
    "the faulty wingman strays about 0.4 m and rejoins; both faults estimated, the dual case slightly worse."
)


def paper_comparison(table: dict) -> list[str]:
    """One line per paper experiment: this run's smo_ftc next to the paper's claims."""
    lines = []
    for scenario in ("paper_single_fault", "paper_dual_fault"):
        cell = table.get(scenario, {}).get("smo_ftc")
        if cell is None:
            continue
        s = cell["summary"]

        def v(key, scale=1.0, fmt="{:.2f}", s=s):
            m = s[key][0]
            return "-" if math.isnan(m) else fmt.format(m * scale)

        lines.append(
            f"This run, smo_ftc, {scenario}, faulty follower after each onset (mean of {s['fault.crashed'][3]} "
            f"episodes): peak formation deviation {v('fault.peak_formation_m', 100, '{:.1f}')} cm, height dip "
            f"{v('fault.peak_height_m', 100)} cm, height recovered in {v('fault.height_recovery_s')} s, "
            f"detected after {v('observer.detection_delay_s')} s, isolated {v('observer.isolated', 100, '{:.0f}')} %."
        )
    return lines


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        prog="python -m baselines.main", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ev.add_arguments(ap, out="results")
    ap.add_argument("--no-paper-figures", action="store_true", help="skip the paper's Fig. 4-15")
    args = ap.parse_args(argv)
    ev.validate(ap, args)
    table = ev.evaluate_args(args, argv)
    print((args.out / "summary.md").read_text())
    print(PAPER_CLAIMS)
    for line in paper_comparison(table):
        print(line)
    if not args.no_paper_figures:
        from .paper import reproduce

        paths = reproduce(args.out / "paper", seed=args.seed, split=args.split)
        print(f"wrote {len(paths)} figures (paper Fig. 4-15, smo_ftc vs nominal) to {args.out / 'paper'}")
    from .paper import ground_follower_lines

    for line in ground_follower_lines(args.seed, args.split):
        print(line)
    print(f"wrote {args.out}/summary.md, summary.csv, episodes/, figures/, run.json")
    return table


if __name__ == "__main__":
    main()
