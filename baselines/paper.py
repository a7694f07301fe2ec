"""The paper's experiments reproduced: figures in the spirit of Fig. 4-15 (PNG).

For each experiment (``paper_single_fault``: Fig. 4-9; ``paper_dual_fault``: Fig. 10-15) and the faulty
follower ``uav_0`` (the paper's Qball-X4): pitch, roll and height tracking (actual vs reference), the
fault estimate vs the truth, the four motor commands (percent of full thrust), and the top view of the
formation (the Qball-X4 and the Qbot2-F ground robot ``ugv_1`` beside it) with the fault onsets marked.
It also prints, per experiment, the Qbot2-F's formation error after the first onset with and without the
quadrotor's faults (the paper: "the failure of the UAV Qball-X4 does not affect the tracking of the Qbot2-F").

    python -m baselines.paper --out results/paper          # runs smo_ftc (and nominal for comparison)

The episode is the benchmark's episode 0 of each experiment: the test split's episode 0 under ``--seed``
(``swarm_env.episode_seed("test", seed, 0)``, ``swarm_env.splits``), flown through the PettingZoo env.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from swarm_env import MOTOR_NAMES
from swarm_env.splits import MAX_SEED

from ._cli import nonnegative_int, output_dir
from .plan import DEFAULT_SPLIT, SPLITS, check_split
from .rollout import Trace, rollout

EXPERIMENTS = {"paper_single_fault": "single", "paper_dual_fault": "dual"}
FIGURES = ("pitch", "roll", "height", "fault_estimate", "motor_commands", "top_view")


def _onsets(tr: Trace):
    return sorted({s.onset_s for s in tr.fault_specs})


def _mark(ax, tr: Trace):
    for t0 in _onsets(tr):
        ax.axvline(t0, color="r", lw=0.8, ls="--")


def figures(tr: Trace, out: Path, prefix: str, compare: Trace | None = None) -> list[Path]:
    """Write the six figures of one experiment; ``compare`` (e.g. the nominal cascade) is overlaid dashed.

    Renders with matplotlib's object-oriented API on Agg canvases: pyplot's state and the user's backend
    are left alone."""
    from .report import agg_figure as subplots

    out.mkdir(parents=True, exist_ok=True)
    t = tr.time
    v = 0  # the faulty follower (Qball-X4)
    paths = []

    def save(fig, name):
        path = out / f"{prefix}_{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        paths.append(path)

    for name, col, ref_col, label in (("pitch", 1, 2, "pitch angle"), ("roll", 0, 1, "roll angle")):
        fig, ax = subplots(figsize=(7, 3.2))
        ax.plot(t, np.degrees(tr.y_ref[:, v, ref_col]), color="0.4", lw=1, label="reference")
        ax.plot(t, np.degrees(tr.euler[:, v, col]), color="tab:blue", lw=1, label=f"{tr.policy}")
        if compare is not None:
            ax.plot(
                compare.time,
                np.degrees(compare.euler[:, v, col]),
                color="tab:orange",
                lw=0.8,
                ls="--",
                label=compare.policy,
            )
        _mark(ax, tr)
        ax.set(xlabel="time [s]", ylabel=f"{label} [deg]", title=f"{label} tracking, uav_0 ({prefix} fault)")
        ax.legend(loc="upper right", fontsize=8)
        save(fig, name)

    fig, ax = subplots(figsize=(7, 3.2))
    ax.plot(t, tr.y_ref[:, v, 0], color="0.4", lw=1, label="reference")
    ax.plot(t, -tr.state[:, v, 2], color="tab:blue", lw=1, label=tr.policy)
    if compare is not None:
        ax.plot(compare.time, -compare.state[:, v, 2], color="tab:orange", lw=0.8, ls="--", label=compare.policy)
    _mark(ax, tr)
    ax.set(xlabel="time [s]", ylabel="height [m]", title=f"height tracking, uav_0 ({prefix} fault)")
    ax.legend(loc="lower right", fontsize=8)
    save(fig, "height")

    faulty = sorted({s.motor for s in tr.fault_specs if s.vehicle == v})
    fig, axes = subplots(len(faulty), 1, figsize=(7, 2.6 * len(faulty)), squeeze=False)
    for ax, m in zip(axes[:, 0], faulty, strict=True):
        ax.plot(t, tr.lam_true[:, v, m], color="k", lw=1.2, label="true effectiveness")
        ax.plot(t, tr.lam_hat[:, v, m], color="tab:blue", lw=0.8, label="SMO estimate")
        _mark(ax, tr)
        ax.set(ylabel=f"{MOTOR_NAMES[m]} (u{m + 1})", ylim=(0.8, 1.15))
        ax.legend(loc="lower left", fontsize=8)
    axes[0, 0].set_title(f"fault estimation, uav_0 ({prefix} fault)")
    axes[-1, 0].set_xlabel("time [s]")
    save(fig, "fault_estimate")

    fmax = tr.config.vehicle.max_thrust
    fig, axes = subplots(2, 2, figsize=(9, 5), sharex=True)
    for m, ax in enumerate(axes.ravel()):
        ax.plot(t, 100 * tr.command[:, v, m] / fmax, color="tab:blue", lw=0.6)
        _mark(ax, tr)
        ax.set(title=f"{'abcd'[m]}) u{m + 1} ({MOTOR_NAMES[m]})", ylabel="command [% of full thrust]")
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    save(fig, "motor_commands")

    fig, ax = subplots(figsize=(6, 6))
    ax.plot(tr.leader[:, 0], tr.leader[:, 1], "k-", lw=1.5, label="leader")
    kinds = {"qball": "Qball-X4", "qbot": "Qbot2-F"}
    for i, a in enumerate(tr.agents):
        label = f"{a} ({kinds[tr.config.follower_types[i]]}{', faulty' if i == v else ''})"
        ax.plot(tr.state[:, i, 0], tr.state[:, i, 1], lw=1, label=label)
        ax.plot(tr.state[0, i, 0], tr.state[0, i, 1], "o", color=f"C{i}")
    for t0 in _onsets(tr):
        k = min(np.searchsorted(t, t0), t.size - 1)
        ax.plot(*tr.state[k, v, :2], "rx", ms=10, mew=2)
        ax.annotate(f"{t0:.0f} s", tr.state[k, v, :2], textcoords="offset points", xytext=(6, 6), color="r")
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"top view ({prefix} fault), seen from above (z down)")
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "top_view")
    return paths


def ground_follower_effect(scenario: str, seed: int = 0, split=DEFAULT_SPLIT, policy: str = "smo_ftc") -> dict:
    """The ground followers' formation RMSE [m] from the scenario's first fault onset to the end, flown with the
    quadrotor's faults and without them (``faults=None``), on the same episode: ``{agent: (with, without)}``."""
    split = check_split(split, "ground_follower_effect")
    faulty = rollout(policy, scenario, seed=seed, split=split)
    healthy = rollout(policy, scenario, seed=seed, split=split, faults=None)
    onset = min(_onsets(faulty), default=0.0)
    out = {}
    for i, a in enumerate(faulty.agents):
        if faulty.config.follower_types[i] != "qbot":
            continue
        pair = []
        for tr in (faulty, healthy):
            e = tr.formation_error[tr.time >= onset, i, :2]
            pair.append(float(np.sqrt(np.nanmean(np.sum(e**2, axis=1)))))
        out[a] = tuple(pair)
    return out


def ground_follower_lines(seed: int, split) -> list[str]:
    """The paper's claim that the quadrotor's failure leaves the Qbot2-F's tracking unaffected, measured: per paper
    experiment, the ground follower's formation RMSE after the first onset with and without the quadrotor's faults
    (``baselines.paper.ground_follower_effect``, episode 0 of the benchmark's split, smo_ftc)."""
    lines = []
    for scenario in EXPERIMENTS:
        for agent, (with_fault, without) in ground_follower_effect(scenario, seed, split).items():
            lines.append(
                f"{scenario}: {agent} (Qbot2-F) formation RMSE after the first onset {100 * with_fault:.2f} cm with "
                f"the Qball-X4's faults, {100 * without:.2f} cm without (paper: the UAV's failure does not affect "
                f"the Qbot2-F's tracking)"
            )
    return lines


def reproduce(out: Path, seed: int = 0, split=DEFAULT_SPLIT) -> list[Path]:
    """Fly both experiments with ``smo_ftc`` (and ``nominal`` for comparison) and write all figures to ``out``:
    episode 0 of ``split`` under ``seed`` (default the test split, the benchmark's episode 0; ``None``, the plain
    seed ``seed`` as before splits, is deprecated)."""
    split = check_split(split, "reproduce")
    paths = []
    for scenario, prefix in EXPERIMENTS.items():
        tr = rollout("smo_ftc", scenario, seed=seed, split=split)
        ref = rollout("nominal", scenario, seed=seed, split=split)
        paths += figures(tr, out, prefix, compare=ref)
    return paths


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=output_dir, default="results/paper", help="output folder")
    ap.add_argument("--seed", type=nonnegative_int, default=0, help="the split's seed (episode 0 of it is flown)")
    ap.add_argument("--split", choices=SPLITS, default=DEFAULT_SPLIT, help="the episode's split (default test)")
    args = ap.parse_args(argv)
    if args.seed > MAX_SEED:
        ap.error(f"argument --seed: a split's seed is at most {MAX_SEED}, got {args.seed}")
    for p in reproduce(args.out, args.seed, args.split):
        print(f"wrote {p}")
    for line in ground_follower_lines(args.seed, args.split):
        print(line)


if __name__ == "__main__":
    main()
