"""Ship a training run as a packaged model (``agents/models/<name>/``), or convert a pickled run to data-only files.

    python -m baselines.ship runs/ppo_residual --name ppo_residual [--model eval/best_model.pt]
    python -m baselines.ship runs/ppo_residual_s1 --name ppo_residual --replica
    python -m baselines.ship --convert runs/old_run [runs/other_run ...]

Shipping copies the run's data-only weights (``policy.pt``: the network's weights only, no optimiser state),
statistics (``vecnormalize.npz``) and ``config.json`` (with the command that trained it, and which model file of
the run was shipped) into the package, replacing the folder in one rename. ``agents.make(name, env)`` then loads
it (``agents.learned.SHIPPED``). ``--replica`` ships a run of the same recipe with another training seed beside it
(``agents/models/replicas/``), the seeds that results across seeds are computed from (``baselines.leaderboard``).

``--convert`` turns a folder of an older version (SB3's pickled ``model.zip`` and ``vecnormalize.pkl`` only) into
one that ``agents.load`` reads without unpickling: it writes ``policy.pt``, ``vecnormalize.npz`` and config.json's
``"network"`` entry beside the pickles (checkpoints and ``eval/best_model.zip`` too). Converting UNPICKLES the
folder's files, which runs any code they contain: convert only folders from a trusted source (SECURITY.md). The
converted weights and statistics are bit-identical, so the policy acts exactly as before.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from agents import run_files

RUN_ARGUMENTS = ("--seed", "--out")
"""The ``baselines.train`` arguments that may differ between training seeds of one recipe."""
DISPLAY_FLAGS = ("--no-progress",)
"""``baselines.train`` flags that change what a run prints, not what it trains: no part of a recipe."""

RECIPE_TABLES = (
    "scenario",
    "slots",
    "hyperparameters",
    "network",
    "normalize",
    "init",
    "vec",
    "env",
    "residual_scale",
)
"""The resolved entries of a run's config.json that the training seeds of one recipe share (besides the command,
the inputs and the imitation: :func:`recipe`)."""


def recipe(cfg: dict) -> dict:
    """What the training seeds of one recipe share, from a run's config.json ``cfg``: its command without the
    interpreter, :data:`RUN_ARGUMENTS` and :data:`DISPLAY_FLAGS`, the resolved :data:`RECIPE_TABLES`, its inputs
    (:class:`agents.inputs.InputSpec`) and its ``[imitation]`` table without the run's record (a run of an older
    version, without ``expert_integrators``, imitated an expert whose integrators ran: ``True``; one without
    ``scenarios`` flew its training scenario alone: ``[]``). The same command
    under other defaults is another recipe."""
    from agents.inputs import InputSpec

    words, skip = [], False
    for w in cfg["command"].split(" -m ", 1)[-1].split():
        if skip:
            skip = False
        elif w in RUN_ARGUMENTS:
            skip = True
        elif w in DISPLAY_FLAGS:
            continue
        elif not w.startswith(tuple(a + "=" for a in RUN_ARGUMENTS)):
            words.append(w)
    imitation = {k: v for k, v in (cfg.get("imitation") or {}).items() if k != "run"}
    if imitation.get("expert"):
        imitation.setdefault("expert_integrators", True)
        imitation.setdefault("scenarios", [])
    return {
        "command": " ".join(words),
        **{k: cfg.get(k) for k in RECIPE_TABLES},
        "inputs": InputSpec.of(cfg.get("features")),
        "imitation": imitation,
    }


def _recipe_difference(mine: dict, theirs: dict) -> str:
    a, b = recipe(mine), recipe(theirs)
    return "; ".join(f"{k}: shipped {a[k]!r}, this run {b[k]!r}" for k in a if a[k] != b[k])


def _check_replica(cfg: dict, shipped: Path, run: Path, model_file: str) -> int:
    """The training seed of ``run`` (config ``cfg``), after checking that it trained the shipped model's recipe
    with another seed and ships the same model file of its run."""
    mine = run_files.read_config(shipped / run_files.CONFIG)
    theirs = mine.get("shipped", {}).get("from", run_files.POLICY)
    if model_file != theirs:
        raise SystemExit(f"ship --replica: the shipped model is its run's {theirs}; ship the replica's {theirs} too")
    differ = _recipe_difference(mine, cfg)
    if differ:
        raise SystemExit(
            f"ship --replica: {run} was not trained with the shipped model's recipe (beyond "
            f"{', '.join(RUN_ARGUMENTS)}): {differ}\nship it as the model itself (without --replica), or train the "
            f"shipped command with another --seed"
        )
    seed = int(cfg["args"]["seed"])
    if seed == int(mine["args"]["seed"]):
        raise SystemExit(f"ship --replica: {run} has the shipped model's own training seed {seed}; use another --seed")
    return seed


def ship(run: Path, name: str, model_file: str = run_files.POLICY, replica: bool = False) -> Path:
    """Copy the data-only model ``run/model_file`` (with its statistics and the run's config.json) to
    ``agents/models/<SHIPPED[name]>``, replacing the folder there with one rename. ``replica``: ship it as another
    training seed of the shipped model's recipe instead (``agents/models/replicas/<SHIPPED[name]>/seed<k>``,
    :data:`agents.learned.REPLICAS`; the run's command must equal the shipped model's but for
    :data:`RUN_ARGUMENTS`, and its resolved tables the same: :func:`recipe`). Shipping the model itself removes
    the replicas that no longer share its recipe."""
    from agents import learned
    from agents.learned import MODELS, SHIPPED

    if name not in SHIPPED:
        raise SystemExit(f"ship: unknown shipped model {name!r}; valid: {', '.join(SHIPPED)}")
    files = run_files.locate(run / model_file)
    if files.pickled or files.statistics is None or files.config is None:
        raise SystemExit(
            f"ship: {run} needs data-only {model_file} with its statistics and config.json; convert "
            f"an older run first: python -m baselines.ship --convert {run}"
        )
    blob = run_files.read_policy(files.weights)
    stats = run_files.read_statistics(files.statistics)
    cfg = run_files.read_config(files.config)
    dest = MODELS / SHIPPED[name]
    if replica:
        seed = _check_replica(cfg, learned.shipped_model(name), run, model_file)
        dest = MODELS / learned.REPLICAS / SHIPPED[name] / f"seed{seed}"
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    run_files.save_statistics(stats, tmp / run_files.STATISTICS)
    run_files.save_policy(tmp / run_files.POLICY, blob["algo"], blob["num_timesteps"], blob["parameters"]["policy"])
    cfg["shipped"] = {"from": model_file, "timesteps": blob["num_timesteps"]}
    run_files.write_text(tmp / run_files.CONFIG, json.dumps(cfg, indent=2))
    old = dest.with_name(dest.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if dest.exists():
        dest.replace(old)
    tmp.replace(dest)
    shutil.rmtree(old, ignore_errors=True)
    if not replica:
        for other in learned.replicas(name)[1:]:
            differ = _recipe_difference(cfg, run_files.read_config(other / run_files.CONFIG))
            if differ:
                shutil.rmtree(other)
                print(f"ship: removed the replica {other}, trained with another recipe: {differ}", file=sys.stderr)
    return dest


def convert(folder: Path) -> list[Path]:
    """TRUSTED FOLDERS ONLY (unpickles them): write data-only ``.pt``/``.npz`` files beside every SB3 ``.zip`` of a
    run folder (the final model, checkpoints, ``eval/best_model.zip``) and config.json's ``"network"`` entry.
    Returns the weights files written."""
    cfg_path = folder / run_files.CONFIG
    cfg = run_files.read_config(cfg_path if cfg_path.is_file() else None)
    zips = [
        folder / run_files.SB3_MODEL,
        *sorted((folder / "checkpoints").glob("*.zip")),
        folder / "eval" / "best_model.zip",
    ]
    written = []
    for z in zips:
        if not z.is_file():
            continue
        files = run_files.locate(z)
        network, stats, steps, spec = run_files.read_pickled(files, cfg.get("args", {}).get("algo"))
        if stats is not None:
            run_files.save_statistics(stats, run_files.statistics_of(z.with_suffix(".pt")))
        run_files.save_policy(
            z.with_suffix(".pt") if z.name != run_files.SB3_MODEL else folder / run_files.POLICY,
            spec["algo"],
            steps,
            network.state_dict(),
        )
        cfg["network"] = spec
        written.append(z)
    if not written:
        raise SystemExit(f"ship --convert: no SB3 model.zip in {folder}")
    run_files.write_text(cfg_path, json.dumps(cfg, indent=2))
    return written


def main(argv: list[str] | None = None) -> Path | None:
    ap = argparse.ArgumentParser(prog="python -m baselines.ship", description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, nargs="*", help="a baselines.train run folder (several with --convert)")
    ap.add_argument("--name", help="shipped model name (ppo, ppo_residual)")
    ap.add_argument("--model", default=run_files.POLICY, choices=(run_files.POLICY, "eval/best_model.pt"))
    ap.add_argument(
        "--replica",
        action="store_true",
        help="ship the run as another training seed of the shipped model's recipe (agents/models/replicas/)",
    )
    ap.add_argument(
        "--convert",
        action="store_true",
        help="convert pickled run folders to data-only files in place (unpickles them: trusted only)",
    )
    args = ap.parse_args(argv)
    for run in args.run:
        if not run.is_dir():
            ap.error(f"{run} is not a folder")
    if args.convert:
        if not args.run or args.name:
            ap.error("--convert takes one or more run folders and no --name")
        for run in args.run:
            done = convert(run)
            print(f"converted {', '.join(str(z) for z in done)} to data-only files")
        return None
    if len(args.run) != 1 or args.name is None:
        ap.error("ship takes one run folder and --name")
    run = args.run[0]
    if not (run / run_files.CONFIG).is_file():
        ap.error(f"{run} is not a baselines.train run folder (no config.json)")
    dest = ship(run, args.name, args.model, replica=args.replica)
    sizes = ", ".join(f"{p.name} {p.stat().st_size / 1024:.0f} KiB" for p in sorted(dest.iterdir()))
    what = f"a replica of {args.name}" if args.replica else args.name
    print(f"shipped {run / args.model} as {what}: {dest} ({sizes})", file=sys.stdout)
    return dest


if __name__ == "__main__":
    main()
