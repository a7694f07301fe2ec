"""Copy a training run into the package as a shipped model (``agents/models/<name>/``), slimmed.

    python -m baselines.ship runs/ppo_residual --name ppo_residual [--model eval/best_model.zip]

Writes ``model.zip`` (SB3's zip without the last rollout's observations and episode buffers, which only a
resumed run needs), ``vecnormalize.pkl`` (the observation statistics without
the last step's buffers) and the run's ``config.json`` (with the command that trained it, and which model file
of the run was shipped). ``agents.make(name, env)`` then loads it (``agents.learned.SHIPPED``).
"""

from __future__ import annotations

import argparse
import json
import pickle
import shutil
from pathlib import Path

# attributes of an SB3 model that only a resumed training run needs
_TRAINING_STATE = ["_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer", "ep_success_buffer",
                   "replay_buffer", "rollout_buffer"]  # fmt: skip


def ship(run: Path, name: str, model_file: str = "model.zip") -> Path:
    import agents
    from agents.learned import MODELS, SHIPPED

    if name not in SHIPPED:
        raise SystemExit(f"ship: unknown shipped model {name!r}; valid: {', '.join(SHIPPED)}")
    cfg = json.loads((run / "config.json").read_text())
    src_model = run / model_file
    stats = run / ("eval/best_vecnormalize.pkl" if model_file == "eval/best_model.zip" else "vecnormalize.pkl")
    if not (src_model.is_file() and stats.is_file()):
        raise SystemExit(f"ship: {src_model} or {stats} missing")
    dest = MODELS / SHIPPED[name]
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    cls = agents.learned.algo_classes()[cfg["args"]["algo"]]
    model = cls.load(src_model, device="cpu")
    model.save(tmp / "model.zip", exclude=_TRAINING_STATE)
    with open(stats, "rb") as f:
        vn = pickle.load(f)
    for attr in ("old_obs", "old_reward"):  # the last step's buffers (VecNormalize.set_venv makes new ones)
        setattr(vn, attr, None)
    vn.venv, vn.class_attributes, vn.returns = None, {}, None  # what its __getstate__ drops
    with open(tmp / "vecnormalize.pkl", "wb") as f:
        pickle.dump(vn, f)
    cfg["shipped"] = {"from": model_file, "timesteps": int(model.num_timesteps)}
    (tmp / "config.json").write_text(json.dumps(cfg, indent=2))
    shutil.rmtree(dest, ignore_errors=True)
    tmp.replace(dest)
    return dest


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m baselines.ship", description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a baselines.train run folder")
    ap.add_argument("--name", required=True, help="shipped model name (ppo, ppo_residual)")
    ap.add_argument("--model", default="model.zip", choices=("model.zip", "eval/best_model.zip"))
    args = ap.parse_args(argv)
    if not (args.run / "config.json").is_file():
        ap.error(f"{args.run} is not a baselines.train run folder (no config.json)")
    dest = ship(args.run, args.name, args.model)
    sizes = ", ".join(f"{p.name} {p.stat().st_size / 1024:.0f} KiB" for p in sorted(dest.iterdir()))
    print(f"shipped {args.run / args.model} as {args.name}: {dest} ({sizes})")
    return dest


if __name__ == "__main__":
    main()
