"""Train a learned policy with Stable-Baselines3 on the batched VecEnv (one policy for every follower).

    python -m baselines.train --algo ppo --scenario nominal --timesteps 2000000 --num-envs 1024 --seed 0 \\
        --out runs/ppo_nominal
    python -m baselines.train --resume runs/ppo_nominal/checkpoints/rl_model_1048576_steps.zip --timesteps 1000000

The environment is ``swarm_env.vec_env(scenario, num_envs, action_mode)`` (E x N slots) under ``VecMonitor``
and ``VecNormalize``; hyperparameters come from ``baselines/configs/train.toml`` (``--config FILE`` merges a
file of the same shape over it). DIR receives:

* ``config.json``: the exact resolved configuration (arguments, hyperparameters, scenario, versions);
* ``tb/``: TensorBoard logs (``tensorboard --logdir DIR/tb``);
* ``checkpoints/``: periodic ``rl_model_<steps>_steps.zip`` with their ``rl_model_vecnormalize_<steps>_steps.pkl``;
* ``eval/``: the evaluation callback's log (``evaluations.npz``) on held-out seeds (``seed + 10000 + k``),
  and ``best_model.zip``;
* ``model.zip`` and ``vecnormalize.pkl``: the final model and its normalisation statistics, which
  ``agents.load(DIR, env)`` turns into a policy acting like any other.

``--resume`` continues a run from one of its checkpoints (model, optimiser state, normalisation statistics,
timestep counter) into the same DIR.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import tomllib
from pathlib import Path

from ._cli import output_dir, positive_float, positive_int

ALGOS = ("ppo", "sac", "td3")
DEFAULT_CONFIG = Path(__file__).with_name("configs") / "train.toml"
EVAL_SEED_OFFSET = 10_000


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: Path | None) -> dict:
    """The default hyperparameters with ``path`` (TOML) merged over them."""
    cfg = tomllib.loads(DEFAULT_CONFIG.read_text())
    cfg.setdefault("env", {})
    if path is not None:
        try:
            cfg = _merge(cfg, tomllib.loads(Path(path).read_text()))
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise SystemExit(f"train.py: error: cannot read --config {path}: {e}") from None
    return cfg


def _toml_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"config file {text!r} does not exist")
    return path


def _checkpoint(text: str) -> Path:
    path = Path(text)
    if not (path.is_file() and path.suffix == ".zip" and path.parent.name == "checkpoints"):
        raise argparse.ArgumentTypeError(
            f"--resume needs a checkpoint DIR/checkpoints/rl_model_<steps>_steps.zip of an earlier run, got {text!r}"
        )
    return path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    import swarm_env

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=ALGOS, default="ppo")
    ap.add_argument("--scenario", choices=swarm_env.scenarios(), default="nominal")
    ap.add_argument("--action-mode", choices=("motors", "residual"), default="motors")
    ap.add_argument("--base", choices=_policy_names(), default="smo_ftc",
                    help="residual mode: the policy whose command the action corrects")
    ap.add_argument("--timesteps", type=positive_int, default=2_000_000, help="environment steps of all slots")
    ap.add_argument("--num-envs", type=positive_int, default=1024, help="swarms stepped together (x followers)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=output_dir, default=None, help="run folder (default runs/<algo>_<scenario>)")
    ap.add_argument("--config", type=_toml_file, default=None, help="TOML merged over baselines/configs/train.toml")
    ap.add_argument("--resume", type=_checkpoint, default=None, help="continue from DIR/checkpoints/<ckpt>.zip")
    ap.add_argument("--checkpoint-freq", type=positive_int, default=500_000, help="environment steps")
    ap.add_argument("--eval-freq", type=positive_int, default=250_000, help="environment steps")
    ap.add_argument("--eval-episodes", type=positive_int, default=20)
    ap.add_argument("--max-minutes", type=positive_float, default=None,
                    help="stop after this much training: wall time less the held-out evaluations' (the model "
                         "and statistics are saved as at the end)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.resume is not None:
        run = args.resume.parent.parent
        saved = json.loads((run / "config.json").read_text())
        for key in ("algo", "scenario", "action_mode", "num_envs", "seed", "base"):
            setattr(args, key, saved["args"].get(key, "smo_ftc" if key == "base" else None))
        args.out = run
    if args.out is None:
        args.out = output_dir(f"runs/{args.algo}_{args.scenario}")
    return args


def _policy_names() -> list[str]:
    import agents

    return [n for n in agents.CLASSICAL if not agents.POLICIES[n].privileged]


def task_vec_env(args, num_envs: int, overrides: dict, stagger_resets: bool = False):
    """``swarm_env.vec_env`` of the run (``agents.residual_vec_env`` over ``--base`` in residual mode), with the
    config's ``[env]`` overrides of the scenario; ``stagger_resets`` (the config's ``[vec]``, training only) spreads
    the envs' episodes over the route (``swarm_env.SwarmVecEnv``)."""
    import agents
    import swarm_env

    if args.action_mode == "residual":
        return agents.residual_vec_env(args.scenario, num_envs=num_envs, base=args.base, stagger_resets=stagger_resets,
                                       **overrides)  # fmt: skip
    return swarm_env.vec_env(args.scenario, num_envs=num_envs, action_mode=args.action_mode,
                             stagger_resets=stagger_resets, **overrides)  # fmt: skip


def center_initial_action(model, algo: str, action: float) -> None:
    """Start the policy's mean action at ``action`` (every motor) with small output weights: in motors mode
    the hover command, so the first rollouts fly instead of falling (``a = 0`` is half of ``F_max``, below
    hover). PPO's Gaussian mean is affine; SAC's and TD3's actions are tanh-squashed (bias ``atanh``)."""
    import numpy as np
    import torch

    with torch.no_grad():
        if algo == "ppo":
            layer, bias = model.policy.action_net, action
        elif algo == "sac":
            layer, bias = model.actor.mu, float(np.arctanh(action))
        else:  # td3: the last Linear before the Tanh
            layer, bias = model.actor.mu[-2], float(np.arctanh(action))
        layer.weight.mul_(0.01)
        layer.bias.fill_(bias)
        if algo == "td3":
            model.actor_target.load_state_dict(model.actor.state_dict())


def _features_wrapper():
    import gymnasium
    import numpy as np
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from agents.features import feature_dim, features

    class VecFeatures(VecEnvWrapper):
        """The policy's observation features (``agents.features``) in place of the env's observations (also in
        ``infos[i]["terminal_observation"]``), before normalisation."""

        def __init__(self, venv, version: str) -> None:
            self.version = version
            n = feature_dim(venv.observation_space.shape[0], version)
            super().__init__(venv, observation_space=gymnasium.spaces.Box(-np.inf, np.inf, (n,), np.float32))

        def reset(self):
            return features(self.venv.reset(), self.version)

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            for info in infos:
                if "terminal_observation" in info:
                    info["terminal_observation"] = features(info["terminal_observation"][None], self.version)[0]
            return features(obs, self.version), rew, done, infos

    return VecFeatures


def make_envs(args, cfg: dict):
    """The training VecEnv (VecNormalize over VecMonitor over swarm_env.vec_env)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    norm = cfg["normalize"]
    train = VecMonitor(task_vec_env(args, args.num_envs, cfg["env"], stagger_resets=cfg["vec"]["stagger_resets"]))
    if cfg["features"]["version"]:
        train = _features_wrapper()(train, cfg["features"]["version"])
    train.seed(args.seed)
    train = VecNormalize(train, norm_obs=norm["norm_obs"], norm_reward=norm["norm_reward"],
                         clip_obs=norm["clip_obs"], gamma=norm["gamma"])  # fmt: skip
    return train


def algo_class(name: str):
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[name]


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(argv)
    cfg = load_config(args.config)
    if args.resume is not None:  # the run's own environment, features and initialisation
        saved = json.loads((args.out / "config.json").read_text())
        for key in ("env", "features", "init", "vec"):
            if key in saved:
                cfg[key] = saved[key]
    from swarm_env.errors import SwarmEnvError

    try:
        swarm_scenario(args.scenario, cfg["env"])
    except (SwarmEnvError, TypeError) as e:
        raise SystemExit(f"train.py: error: the [env] overrides of the config do not make a scenario: {e}") from None
    import numpy as np
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import VecNormalize

    WallClockLimit = _wall_clock_limit()
    TaskEval = _task_eval()
    out: Path = args.out
    train = make_envs(args, cfg)
    slots = train.num_envs
    cls = algo_class(args.algo)
    hyper = dict(cfg[args.algo])
    if args.resume is not None:
        steps = args.resume.stem.split("_")[-2]
        stats = args.resume.with_name(f"rl_model_vecnormalize_{steps}_steps.pkl")
        train = VecNormalize.load(str(stats), train.venv)
        model = cls.load(args.resume, env=train, tensorboard_log=str(out / "tb"))
    else:
        if args.algo == "td3":
            hyper["action_noise"] = NormalActionNoise(np.zeros(4), 0.1 * np.ones(4))
        if args.algo == "ppo":  # a mini-batch no larger than a rollout (small --num-envs)
            hyper["batch_size"] = min(hyper.get("batch_size", 64), hyper.get("n_steps", 2048) * slots)
        model = cls("MlpPolicy", train, seed=args.seed, tensorboard_log=str(out / "tb"), verbose=0, **hyper)
        if args.action_mode == "motors" and cfg["init"]["motors_at_hover"]:
            p = swarm_scenario(args.scenario, cfg["env"]).vehicle
            center_initial_action(model, args.algo, 2.0 * p.hover_thrust / p.max_thrust - 1.0)
    resolved = {
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "hyperparameters": cfg[args.algo],
        "normalize": cfg["normalize"],
        "init": cfg["init"],
        "features": cfg["features"],
        "vec": cfg["vec"],
        "env": cfg["env"],
        "residual_scale": swarm_scenario(args.scenario, cfg["env"]).residual_scale,
        "scenario": repr(swarm_scenario(args.scenario, cfg["env"])),
        "slots": slots,
        "versions": {"python": platform.python_version(), "stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__, "numpy": np.__version__},  # fmt: skip
        "command": " ".join([sys.executable, "-m", "baselines.train", *(argv if argv is not None else sys.argv[1:])]),
    }
    if args.resume is None:
        (out / "config.json").write_text(json.dumps(resolved, indent=2, default=str))
    evaluator = TaskEval(args, eval_freq=max(1, args.eval_freq // slots), out=out / "eval",
                         features=cfg["features"]["version"], overrides=cfg["env"])  # fmt: skip
    callbacks = CallbackList([
        *([WallClockLimit(60.0 * args.max_minutes, evaluator)] if args.max_minutes else []),
        CheckpointCallback(save_freq=max(1, args.checkpoint_freq // slots), save_path=str(out / "checkpoints"),
                           save_vecnormalize=True),
        evaluator,
    ])  # fmt: skip
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=callbacks, progress_bar=not args.no_progress,
                reset_num_timesteps=args.resume is None, tb_log_name=args.algo)  # fmt: skip
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    model.get_vec_normalize_env().save(str(out / "vecnormalize.pkl"))
    print(f"trained {args.algo} on {args.scenario} for {model.num_timesteps} steps ({slots} slots) in "
          f"{wall - evaluator.eval_s:.0f} s (and {evaluator.eval_s:.0f} s of held-out evaluation, {wall:.0f} s in "
          f"all); wrote {out / 'model.zip'}, {out / 'vecnormalize.pkl'}, {out / 'config.json'}")  # fmt: skip
    train.close()
    return out


def _task_eval():
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.features import features

    from .batched_eval import run_batch

    class _ModelPolicy:
        """The model in training as a batched policy: observations normalised with the current statistics."""

        def __init__(self, model, features: str) -> None:
            self.model, self.features = model, features  # the feature version, "" for the raw observation

        def reset(self, seed=None, slots=None) -> None:
            pass

        def act_array(self, obs, truth=None):
            if self.features:
                obs = features(obs, self.features)
            x = self.model.get_vec_normalize_env().normalize_obs(obs)
            return np.clip(self.model.predict(x, deterministic=True)[0], -1.0, 1.0)

    class TaskEval(BaseCallback):
        """Every ``eval_freq`` calls: ``--eval-episodes`` held-out episodes (seeds ``seed + 10000 + k``, the same
        each time) flown by the deterministic policy on the batched core (``baselines.batched_eval``).
        Writes ``progress.csv`` (timesteps, wall time, training time (the wall time less the evaluations'),
        mean follower return, crash rate, formation and height RMSE), ``evaluations.npz`` (SB3's layout:
        timesteps, results, ep_lengths) and ``best_model.zip`` with its ``best_vecnormalize.pkl`` (the highest
        mean return)."""

        def __init__(self, args, eval_freq: int, out: Path, features: str, overrides: dict) -> None:
            super().__init__()
            self.args, self.eval_freq, self.out, self.features = args, eval_freq, out, features
            self.overrides = overrides
            self.rows, self.results, self.lengths, self.best = [], [], [], -np.inf
            self.eval_s = 0.0  # wall time spent in evaluate(), not counted by --max-minutes (WallClockLimit)

        def _on_training_start(self) -> None:
            self.out.mkdir(parents=True, exist_ok=True)
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            if self.n_calls % self.eval_freq == 0:
                self.evaluate()
            return True

        def evaluate(self) -> None:
            t_start = time.perf_counter()
            a = self.args
            extra = dict(self.overrides)
            if a.action_mode == "residual":
                import agents

                extra.update(action_mode="residual", base_policy=lambda v: agents.make(a.base, v))
            res = run_batch(lambda v: _ModelPolicy(self.model, self.features), a.scenario, a.eval_episodes,
                            seed=a.seed + EVAL_SEED_OFFSET, **extra)  # fmt: skip
            s = res.summary()
            steps = self.model.num_timesteps
            lengths = np.where(np.isfinite(res.crash_s), res.crash_s, np.nan)
            # training time: the wall time to this evaluation's start less the earlier evaluations'
            row = {"timesteps": steps, "wall_s": round(time.perf_counter() - self.t0, 1),
                   "train_s": round(t_start - self.t0 - self.eval_s, 1), "return": s["return"][0],
                   "crash_rate": s["crash_rate"][0],
                   "formation_rmse_m": s["formation_rmse_m"][0], "height_rmse_m": s["height_rmse_m"][0],
                   "mean_crash_s": float(np.nanmean(lengths)) if np.isfinite(lengths).any() else None}  # fmt: skip
            self.rows.append(row)
            with open(self.out / "progress.csv", "w") as f:
                f.write(",".join(row) + "\n")
                for r in self.rows:
                    f.write(",".join("" if v is None else str(v) if isinstance(v, int) else f"{v:.6g}"
                                     for v in r.values()) + "\n")  # fmt: skip
            config = self.model.get_env().get_attr("config")[0]
            self.results.append(res.returns.mean(axis=1))
            # an episode lasts until its last follower crashed, or the full length
            self.lengths.append(np.minimum(res.crash_s.max(axis=1) * config.control_hz, config.episode_steps))
            np.savez(self.out / "evaluations.npz", timesteps=np.array([r["timesteps"] for r in self.rows]),
                     results=np.array(self.results), ep_lengths=np.array(self.lengths))  # fmt: skip
            for k, v in row.items():
                if v is not None and k != "timesteps":
                    self.logger.record(f"eval/{k}", v)
            if row["return"] > self.best:
                self.best = row["return"]
                self.model.save(self.out / "best_model.zip")
                self.model.get_vec_normalize_env().save(str(self.out / "best_vecnormalize.pkl"))
            self.eval_s += time.perf_counter() - t_start

    return TaskEval


def _wall_clock_limit():
    from stable_baselines3.common.callbacks import BaseCallback

    class WallClockLimit(BaseCallback):
        """Stops training once ``seconds`` of training have passed (checked every step): wall time less the time
        spent in the held-out evaluations of ``evaluator`` (a ``TaskEval``), so that evaluating more often does not
        shorten training."""

        def __init__(self, seconds: float, evaluator=None) -> None:
            super().__init__()
            self.seconds, self.evaluator = seconds, evaluator

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            spent = self.evaluator.eval_s if self.evaluator is not None else 0.0
            return time.perf_counter() - self.t0 - spent < self.seconds

    return WallClockLimit


def swarm_scenario(name: str, overrides: dict | None = None):
    import swarm_env

    return swarm_env.make_scenario(name, **(overrides or {}))


if __name__ == "__main__":
    main()
