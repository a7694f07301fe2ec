"""Learning curves of training runs from their held-out evaluations (``DIR/eval/progress.csv``).

    python -m baselines.learning_curve runs/ppo_nominal [more runs ...] [--reference smo_ftc] [--target-rmse 0.1] \
        --out docs/figures/learning_nominal.png
    python -m baselines.learning_curve runs/a,runs/a_s1,runs/a_s2 runs/b,runs/b_s1,runs/b_s2 --labels A B ...

Two rows of panels per figure, against environment steps (top) and training minutes (bottom): mean follower
return, crash rate and formation RMSE of the held-out episodes, one line per run (labelled ``--labels`` or by folder
name). Runs joined by commas are the training seeds of one recipe: their mean (each seed's curve interpolated
linearly onto a common axis, up to the shortest seed's end) with a band from the lowest to the highest seed.
``--reference POLICY`` draws that policy's formation RMSE on the first run's scenario and held-out episodes (the
validation split's, in the benchmark's configuration, as ``baselines.train`` evaluates; for a run of a version
before splits its plain seeds ``seed + 10000 + k`` with its ``[env]`` overrides).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from ._cli import output_file

METRICS = (
    ("return", "mean follower return (held-out episodes)", 1.0),
    ("crash_rate", "crash rate (fraction of followers)", 1.0),
    ("formation_rmse_m", "formation RMSE [cm] (t >= 5 s)", 100.0),
)
"""The panels: ``progress.csv`` column, axis label, scale."""
AXES = (("timesteps", "environment steps [M]", 1e-6), ("train_s", "training time [min]", 1.0 / 60.0))
"""The rows: the x column, its label and scale."""


def read_progress(run: Path) -> dict[str, list[float]]:
    """The columns of ``run/eval/progress.csv`` as float lists (empty cells NaN)."""
    path = Path(run) / "eval" / "progress.csv"
    if not path.is_file():
        raise SystemExit(f"learning_curve: {path} not found (is {run} a baselines.train run folder?)")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) if r[k] else float("nan") for r in rows] for k in rows[0]} if rows else {}


def seed_band(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 200):
    """The seeds' curves ``(x, y)`` on a common axis: ``(grid, mean, low, high)``, each seed interpolated linearly
    from the latest first evaluation to the earliest last one (a single curve is returned as it is)."""
    if len(curves) == 1:
        x, y = curves[0]
        return x, y, y, y
    lo, hi = max(float(x[0]) for x, _ in curves), min(float(x[-1]) for x, _ in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.stack([np.interp(grid, x, y) for x, y in curves])
    return grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0)


def plot(
    groups: list[list[Path]],
    labels: list[str],
    out: Path,
    target_rmse: float | None = None,
    reference: tuple[str, float] | None = None,
) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 6.4), layout="constrained")
    axes = fig.subplots(2, 3)
    for runs, label in zip(groups, labels, strict=True):
        progress = [p for p in map(read_progress, runs) if p]
        if not progress:
            continue
        name = label if len(progress) == 1 else f"{label} ({len(progress)} seeds: mean, range)"
        for row, (xcol, _, xs) in enumerate(AXES):
            for col, (ycol, _, ys) in enumerate(METRICS):
                # training time (wall time less the evaluations'), or the wall time of runs recorded before it
                curves = [(np.asarray(p.get(xcol, p["wall_s"])) * xs, np.asarray(p[ycol]) * ys) for p in progress]
                x, mean, low, high = seed_band(curves)
                (line,) = axes[row, col].plot(x, mean, marker="." if len(progress) == 1 else None, label=name)
                if len(progress) > 1:
                    axes[row, col].fill_between(x, low, high, color=line.get_color(), alpha=0.25, lw=0)
    for row, (_, xlabel, _) in enumerate(AXES):
        for col, (_, ylabel, _) in enumerate(METRICS):
            ax = axes[row, col]
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.grid(alpha=0.3)
        axes[row, 1].set_ylim(-0.05, 1.05)
        axes[row, 2].set_yscale("log")
        if target_rmse is not None:
            axes[row, 2].axhline(
                100 * target_rmse, color="k", lw=0.8, ls="--", label=f"{100 * target_rmse:.0f} cm target"
            )
        if reference is not None:
            label = f"{reference[0]}: {100 * reference[1]:.1f} cm"
            axes[row, 2].axhline(100 * reference[1], color="g", lw=0.8, ls=":", label=label)
    axes[0, 2].legend(fontsize=7, loc="best")
    fig.suptitle(
        "held-out evaluation episodes during training (baselines.train, 2-core CPU; training time is the "
        "wall time less the evaluations')"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m baselines.learning_curve", description=__doc__.splitlines()[0])
    ap.add_argument(
        "runs", nargs="+", help="run folders of baselines.train; the seeds of one recipe joined by commas (a,b,c)"
    )
    ap.add_argument("--labels", nargs="+", default=None)
    ap.add_argument("--out", type=output_file, default=Path("docs/figures/learning_curve.png"))
    ap.add_argument("--target-rmse", type=float, default=None, help="draw a formation-RMSE target [m]")
    ap.add_argument(
        "--reference",
        default=None,
        metavar="POLICY",
        help="draw this policy's formation RMSE on the runs' scenario and held-out seeds",
    )
    args = ap.parse_args(argv)
    groups = [[Path(p) for p in str(item).split(",") if p] for item in args.runs]
    labels = args.labels or [g[0].name for g in groups]
    if len(labels) != len(groups):
        ap.error(f"{len(labels)} labels for {len(groups)} runs (seeds of one recipe are joined by commas)")
    for r in (r for g in groups for r in g):
        if not (r / "eval" / "progress.csv").is_file():
            ap.error(f"{r} has no eval/progress.csv (not a baselines.train run folder)")
    reference = None
    if args.reference is not None:
        import json

        from .batched_eval import run_batch
        from .train_config import EVAL_SPLIT, trained_split

        cfg = json.loads((groups[0][0] / "config.json").read_text())
        a = cfg["args"]
        episodes = a.get("eval_episodes", 20)
        if trained_split(cfg) is not None:  # the run's held-out episodes: the validation split, as the benchmark flies
            res = run_batch(args.reference, a["scenario"], episodes, seed=a["seed"], split=EVAL_SPLIT)
        else:  # a run of a version before splits: its held-out seeds seed + 10000 + k, with its [env] overrides
            res = run_batch(args.reference, a["scenario"], episodes, seed=a["seed"] + 10000, **cfg.get("env", {}))
        reference = (args.reference, res.summary()["formation_rmse_m"][0])
    out = plot(groups, labels, args.out, target_rmse=args.target_rmse, reference=reference)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
