"""Train a learned policy with Stable-Baselines3 on the batched VecEnv (one policy for every follower).

    python -m baselines.train --algo ppo --scenario nominal --timesteps 2000000 --num-envs 1024 --seed 0 \\
        --out runs/ppo_nominal
    python -m baselines.train --resume runs/ppo_nominal/checkpoints/rl_model_1048576_steps.pt --timesteps 1000000

The environment is ``swarm_env.vec_env(scenario, num_envs, action_mode)`` (E x N slots) under ``VecMonitor``
and ``VecNormalize``; hyperparameters come from ``baselines/configs/train.toml`` (``--config FILE`` merges a
file of the same shape over it; ``baselines.train_config`` checks every key). DIR receives, in data-only formats
(``agents.run_files``; loading them runs no code):

* ``config.json``: the exact resolved configuration (arguments, hyperparameters, scenario, versions, and
  ``network``: what rebuilds the policy network);
* ``tb/``: TensorBoard logs (``tensorboard --logdir DIR/tb``);
* ``checkpoints/``: periodic ``rl_model_<steps>_steps.pt`` (weights and optimiser state) with their
  ``rl_model_vecnormalize_<steps>_steps.npz``;
* ``eval/``: the evaluation callback's log (``progress.csv``, ``evaluations.npz``) on held-out episodes (the
  validation split's), and ``best_model.pt`` with ``best_vecnormalize.npz``;
* ``policy.pt`` and ``vecnormalize.npz``: the final weights and normalisation statistics, which
  ``agents.load(DIR, env)`` turns into a policy acting like any other; beside them SB3's own ``model.zip`` and
  ``vecnormalize.pkl`` for SB3 users (pickles: ``agents.load`` does not read them).

Safety of the run folder: an ``--out`` that already holds a run is refused (exit status 2, nothing written) unless
``--resume`` continues it or ``--overwrite`` replaces it (its old files are removed first). Every file is written
atomically (a temporary name, then ``os.replace``). SIGINT or SIGTERM stops training at the next step, saves the
final model and a checkpoint (atomically) and exits with status 130 (SIGINT) or 143 (SIGTERM); a second signal
stops at once (the files on disk stay whole). Exit status 0 after a complete run, 2 for a bad argument or config.

Episodes (``swarm_env.splits``): the training envs fly the train split (env ``k`` starts with episode
``swarm_env.episode_seed("train", seed, k)`` and its later episodes continue that episode's generators), the
held-out evaluations the first ``--eval-episodes`` episodes of the validation split under the same seed, and the
benchmark (``baselines.evaluate``) the test split: three streams that share no episode by construction, for any
seeds. ``config.json`` records them (``"splits"``, ``baselines.train_config.split_record``). The held-out
evaluations fly what the benchmark flies: the scenario as named, without the config's ``[env]`` overrides (the
training reward's shape among them; a residual run keeps its ``residual_scale``, which ``agents.load`` applies on
the benchmark too), and report the benchmark's task metrics (``baselines.metrics``).

``--resume`` continues a run from one of its checkpoints (weights, optimiser state, normalisation statistics,
timestep counter) into the same DIR with the run's own settings: the scenario, algorithm, seed and configuration
always, and ``--checkpoint-freq``, ``--eval-freq``, ``--eval-episodes`` and ``--max-minutes`` unless given again;
the progress rows up to the checkpoint are kept.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import signal
import sys
import time
from pathlib import Path

from agents import run_files
from swarm_env import _deprecation

from ._cli import make_dir, planned_dir, positive_float, positive_int, seed
from .train_config import (
    ALGOS,
    EVAL_SPLIT,
    TRAIN_SPLIT,
    TrainConfigError,
    check_config,
    input_spec,
    load_config,
    split_record,
    validation_overrides,
)

SCHEDULE = {"checkpoint_freq": 500_000, "eval_freq": 250_000, "eval_episodes": 20, "max_minutes": None}
"""Arguments a resumed run takes from its config.json unless given again (with their defaults for a new run)."""
RUN_DEFINING = ("algo", "scenario", "action_mode", "num_envs", "seed", "base", "config")

TORCH_THREADS = None
"""torch's intra-op threads for training unless ``--torch-threads`` says otherwise; None: torch's own default (one
per core). Measured on the 2-core development machine with PPO on ``random_faults`` (1024 envs x 2 followers,
docs/learning.md, "Compute"): on free cores 2 threads ran 24,800 steps/s and 1 thread 18,500; with another
process busy on a core, 2 threads 8,500 and 1 thread 17,500 (``--torch-threads 1`` on a shared machine)."""
"""Arguments that define a run: a resumed run always has its own (giving another is an error)."""
SAVED_TABLES = ("normalize", "init", "features", "vec", "env")
"""The config tables a run's config.json keeps (besides its algorithm's hyperparameters)."""
RUN_ENTRIES = (
    "config.json",
    "policy.pt",
    "vecnormalize.npz",
    "model.zip",
    "vecnormalize.pkl",
    "checkpoints",
    "eval",
    "tb",
)
"""What a run folder holds: any of them marks an existing run (``--overwrite`` removes them)."""


def _toml_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"config file {text!r} does not exist")
    return path


def _checkpoint(text: str) -> Path:
    path = Path(text)
    if not (path.is_file() and path.suffix == ".pt" and path.parent.name == "checkpoints"):
        hint = " (a pickled .zip of an older version: convert the run with python -m baselines.ship --convert)"
        raise argparse.ArgumentTypeError(
            f"--resume needs a checkpoint DIR/checkpoints/rl_model_<steps>_steps.pt of an earlier run, got "
            f"{text!r}{hint if path.suffix == '.zip' else ''}"
        )
    return path


def _check_device(ap: argparse.ArgumentParser, device: str) -> None:
    """Exit status 2 (``ap.error``) unless ``device`` names a torch device that this machine has."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        ap.error(f"--device {device!r} is not a torch device; use cpu, cuda or cuda:N")
    if dev.type == "cuda" and not torch.cuda.is_available():
        ap.error(f"--device {device}: this torch build or machine has no CUDA device; use --device cpu")
    if dev.type not in ("cpu", "cuda"):
        ap.error(f"--device {device}: only cpu and cuda devices are supported")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The arguments, every one checked (exit status 2 on a bad one) before anything is computed or created."""
    import swarm_env

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=ALGOS, default=None, help="default ppo")
    ap.add_argument("--scenario", choices=swarm_env.scenarios(), default=None, help="default nominal")
    ap.add_argument("--action-mode", choices=("motors", "residual"), default=None, help="default motors")
    ap.add_argument(
        "--base",
        choices=_policy_names(),
        default=None,
        help="residual mode: the policy whose command the action corrects (default smo_ftc)",
    )
    ap.add_argument("--timesteps", type=positive_int, default=2_000_000, help="environment steps of all slots")
    ap.add_argument("--num-envs", type=positive_int, default=None, help="swarms stepped together (x followers)")
    ap.add_argument("--seed", type=seed, default=None, help="default 0")
    ap.add_argument("--out", type=planned_dir, default=None, help="run folder (default runs/<algo>_<scenario>)")
    ap.add_argument("--overwrite", action="store_true", help="replace the run in --out (its files are removed)")
    ap.add_argument("--config", type=_toml_file, default=None, help="TOML merged over baselines/configs/train.toml")
    ap.add_argument("--resume", type=_checkpoint, default=None, help="continue from DIR/checkpoints/<ckpt>.pt")
    ap.add_argument("--checkpoint-freq", type=positive_int, default=None, help="environment steps (default 500000)")
    ap.add_argument("--eval-freq", type=positive_int, default=None, help="environment steps (default 250000)")
    ap.add_argument("--eval-episodes", type=positive_int, default=None, help="default 20")
    ap.add_argument(
        "--max-minutes",
        type=positive_float,
        default=None,
        help="stop after this much training: wall time less the held-out evaluations' (the model "
        "and statistics are saved as at the end)",
    )
    ap.add_argument(
        "--torch-threads",
        type=positive_int,
        default=None,
        help="torch's intra-op threads for the updates and the rollouts' inference (default: torch's, one per core; "
        "1 is faster on a machine another process keeps busy)",
    )
    ap.add_argument("--device", default="cpu", help="torch device of the networks: cpu (default), cuda, cuda:1, ...")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.torch_threads is None:
        args.torch_threads = TORCH_THREADS
    _check_device(ap, args.device)
    new = {
        "algo": "ppo",
        "scenario": "nominal",
        "action_mode": "motors",
        "base": "smo_ftc",
        "num_envs": 1024,
        "seed": 0,
        **SCHEDULE,
    }
    if args.resume is not None:
        if args.overwrite:
            ap.error("--resume continues a run; --overwrite replaces one: pass one of them")
        run = args.resume.parent.parent
        try:
            saved = run_files.read_config(run / "config.json")
            stats = run_files.statistics_of(args.resume)
        except swarm_env.ConfigError as e:
            ap.error(f"--resume: {e}")
        if not isinstance(saved.get("args"), dict) or "network" not in saved:
            ap.error(
                f"--resume: {run / 'config.json'} is not the config of a run of this version (no args or "
                f"network entry); convert it with python -m baselines.ship --convert {run}"
            )
        if not stats.is_file():
            ap.error(f"--resume: the checkpoint's statistics {stats} are missing")
        for key in RUN_DEFINING:
            given, own = getattr(args, key), saved["args"].get(key, new.get(key))
            if given is not None and str(given) != str(own):
                ap.error(
                    f"--resume continues the run with its own --{key.replace('_', '-')} {own}; do not pass "
                    f"{given} (start a new run in another --out for that)"
                )
            setattr(args, key, own if key != "config" else None)
        for key, default in SCHEDULE.items():
            if getattr(args, key) is None:
                setattr(args, key, saved["args"].get(key, default))
        if args.out is not None and args.out.resolve() != run.resolve():
            ap.error(f"--resume writes into the checkpoint's own run {run}; do not pass --out {args.out}")
        args.out = run
        args.saved = saved
        try:  # the run's own configuration
            args.cfg = {args.algo: saved["hyperparameters"], **{k: saved[k] for k in SAVED_TABLES}}
            # keys added after a run was saved, with what that run did: no zero-centred residual, no imitation, no
            # observer estimates or command history among the inputs
            args.cfg["init"] = {"residual_at_zero": False, **args.cfg["init"]}
            args.cfg["features"] = {"observer": False, "history": 0, **args.cfg["features"]}
            default_imitation = {**load_config(None)["imitation"], "expert": ""}
            recorded = {k: v for k, v in saved.get("imitation", {}).items() if k != "run"}
            args.cfg["imitation"] = {**default_imitation, **recorded}
            check_config(args.cfg)
        except (KeyError, TrainConfigError) as e:
            ap.error(f"--resume: the configuration in {run / 'config.json'} is incomplete or invalid: {e}")
        return args
    for key, default in new.items():
        if getattr(args, key) is None:
            setattr(args, key, default)
    if args.out is None:
        try:
            args.out = planned_dir(f"runs/{args.algo}_{args.scenario}")
        except argparse.ArgumentTypeError as e:
            ap.error(str(e))
    held = [name for name in RUN_ENTRIES if (args.out / name).exists()]
    if held and not args.overwrite:
        ap.error(
            f"--out {args.out} already holds a run ({', '.join(held)}); pass --resume "
            f"{args.out}/checkpoints/<ckpt>.pt to continue it, --overwrite to replace it, or another --out"
        )
    try:
        args.cfg = load_config(args.config)
    except TrainConfigError as e:
        ap.error(f"--config: {e}")
    expert = args.cfg["imitation"]["expert"]
    if expert and (args.algo != "ppo" or args.action_mode != "motors"):
        ap.error(
            f"--config: [imitation] expert = {expert!r} warm-starts PPO in motors mode (the policy's mean action is "
            f"fitted to the expert's motor commands); got --algo {args.algo} --action-mode {args.action_mode}: set "
            f'expert = "" or train PPO in motors mode'
        )
    extra = args.cfg["imitation"]["scenarios"]
    if expert and args.scenario in extra:
        ap.error(
            f"--config: [imitation] scenarios = {extra!r} repeats the training scenario {args.scenario!r} "
            "(--scenario), which the imitation flies anyway; list only the others"
        )
    args.saved = None
    from swarm_env.errors import SwarmEnvError

    try:
        swarm_scenario(args.scenario, args.cfg["env"])
    except (SwarmEnvError, TypeError) as e:
        ap.error(f"the [env] overrides of the config do not make a scenario: {e}")
    return args


def _policy_names() -> list[str]:
    import agents

    return [n for n in agents.CLASSICAL if not agents.POLICIES[n].privileged]


def task_vec_env(
    args, num_envs: int, overrides: dict, stagger_resets: bool = False, split: str | None = None, scenario=None
):
    """``swarm_env.vec_env`` of the run (``agents.residual_vec_env`` over ``--base`` in residual mode), with the
    config's ``[env]`` overrides of the scenario; ``stagger_resets`` (the config's ``[vec]``, training only) spreads
    the envs' episodes over the route (``swarm_env.SwarmVecEnv``); ``split``: the episodes an int seed selects
    (``swarm_env.splits``; the training envs: ``"train"``); ``scenario``: another scenario than ``--scenario``
    (the imitation's further ones)."""
    import agents
    import swarm_env

    scenario = args.scenario if scenario is None else scenario
    if args.action_mode == "residual":
        return agents.residual_vec_env(
            scenario, num_envs=num_envs, base=args.base, stagger_resets=stagger_resets, split=split, **overrides
        )
    return swarm_env.vec_env(
        scenario,
        num_envs=num_envs,
        action_mode=args.action_mode,
        stagger_resets=stagger_resets,
        split=split,
        **overrides,
    )


def imitation_vec_envs(args, im: dict, overrides: dict) -> list:
    """The envs DAgger flies (``baselines.imitation``), on the train split, staggered: ``im["num_envs"]`` swarms of
    the training scenario, then each scenario of ``im["scenarios"]`` on as many quadrotor slots, the samples the
    imitation records (``num_envs`` times the training scenario's quadrotor followers, at least one swarm: a
    16-follower swarm on fewer envs, a mixed formation with one Qball-X4 on more), with the config's ``[env]``
    overrides."""
    import numpy as np

    def quadrotors(config) -> int:
        return int(config.num_followers - np.count_nonzero(config.ground_followers))

    venvs = [task_vec_env(args, im["num_envs"], overrides, stagger_resets=True, split=TRAIN_SPLIT)]
    slots = im["num_envs"] * quadrotors(venvs[0].config)
    for name in im.get("scenarios", []):  # a run saved before the key existed flew its training scenario alone
        envs = max(1, round(slots / quadrotors(swarm_scenario(name, overrides))))
        venvs.append(task_vec_env(args, envs, overrides, stagger_resets=True, split=TRAIN_SPLIT, scenario=name))
    return venvs


def center_initial_action(model, algo: str, action: float) -> None:
    """Start the policy's mean action at ``action`` (every motor) with small output weights: in motors mode
    the hover command, so the first rollouts fly instead of falling (``a = 0`` is half of ``F_max``, below
    hover). PPO's Gaussian mean is affine; SAC's and TD3's actions are tanh-squashed (bias ``atanh``)."""
    import numpy as np
    import torch

    with torch.no_grad():
        if algo in ("ppo", "recurrent_ppo"):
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

    from agents.inputs import PolicyInputs

    class VecFeatures(VecEnvWrapper):
        """The policy's inputs (``agents.inputs``: features, observer estimates, command history) in place of the
        env's observations (also in ``infos[i]["terminal_observation"]``), before normalisation. Stateful inputs
        of a slot are cleared when its env starts an episode; a slot that ends its episode on that step gets the
        inputs of its terminal observation first."""

        def __init__(self, venv, spec) -> None:
            self.inputs = PolicyInputs(spec, venv.unwrapped)
            n = spec.dim(venv.observation_space.shape[0])
            super().__init__(venv, observation_space=gymnasium.spaces.Box(-np.inf, np.inf, (n,), np.float32))

        def reset(self):
            obs = self.venv.reset()
            self.inputs.reset()
            return self.inputs(obs)

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            started = self.venv.unwrapped.episode_starts
            restarted = np.flatnonzero(started)
            if restarted.size:
                ended = restarted[done[restarted]]
                if ended.size:
                    last = np.stack([infos[i]["terminal_observation"] for i in ended.tolist()])
                    for i, row in zip(ended.tolist(), self.inputs(last, ended), strict=True):
                        infos[i]["terminal_observation"] = row
                self.inputs.reset(restarted)
            out = self.inputs(obs)
            for i in np.flatnonzero(done & ~started).tolist():  # ended, not restarted: the observation is terminal
                infos[i]["terminal_observation"] = out[i].copy()
            return out, rew, done, infos

    return VecFeatures


def make_envs(args, cfg: dict):
    """The training VecEnv (VecNormalize over VecMonitor over swarm_env.vec_env) on the train split: seeding it
    with ``s`` (here, and SB3's own ``env.seed(s)`` when it builds the model) starts env ``k`` with
    ``swarm_env.episode_seed("train", s, k)``."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    norm = cfg["normalize"]
    stagger = cfg["vec"]["stagger_resets"]
    train = VecMonitor(task_vec_env(args, args.num_envs, cfg["env"], stagger_resets=stagger, split=TRAIN_SPLIT))
    spec = input_spec(cfg)
    if spec.version or spec.stateful:
        train = _features_wrapper()(train, spec)
    train.seed(args.seed)
    train = VecNormalize(
        train,
        norm_obs=norm["norm_obs"],
        norm_reward=norm["norm_reward"],
        clip_obs=norm["clip_obs"],
        gamma=norm["gamma"],
    )
    return train


def algo_class(name: str):
    return run_files.algo_classes()[name]


def save_model(model, folder: Path, weights: str, checkpoint: bool = False, sb3: bool = False) -> Path:
    """The model's data-only files in ``folder``: statistics (``.npz``) first, then weights (``weights``, with the
    optimiser state for a ``checkpoint``), each atomic; ``sb3``: also SB3's ``model.zip`` and ``vecnormalize.pkl``
    (atomic too)."""
    path = folder / weights
    vn = model.get_vec_normalize_env()
    steps = int(model.num_timesteps)
    run_files.save_statistics(run_files.statistics_dict(vn, steps), run_files.statistics_of(path))
    training = run_files.training_state(model) if checkpoint else None
    algo = next(k for k in ALGOS if isinstance(model, algo_class(k)))
    run_files.save_policy(path, algo, steps, model.policy.state_dict(), training)
    if sb3:
        run_files.atomic_write(folder / run_files.SB3_STATISTICS, lambda tmp: vn.save(str(tmp)))
        run_files.atomic_write(folder / run_files.SB3_MODEL, lambda tmp: _save_zip(model, tmp))
    return path


def _save_zip(model, tmp: Path) -> None:
    with open(tmp, "wb") as f:  # an open file: SB3's save would append ".zip" to a temporary name
        model.save(f)


class Interrupt:
    """SIGINT/SIGTERM during training: the first signal sets :attr:`signum` (training stops at the next step,
    then the model is saved); a second one restores the default handlers' effect (stop at once)."""

    CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

    def __init__(self) -> None:
        self.signum = None
        self._old = {}

    def __enter__(self):
        for s in self.CODES:
            self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(argv)
    cfg = args.cfg
    import numpy as np
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.noise import NormalActionNoise

    out: Path = args.out
    if args.overwrite:
        for name in RUN_ENTRIES:
            target = out / name
            shutil.rmtree(target) if target.is_dir() else target.unlink(missing_ok=True)
    make_dir(out)
    train = make_envs(args, cfg)
    slots = train.num_envs
    cls = algo_class(args.algo)
    hyper = dict(cfg[args.algo])
    if args.algo == "td3":
        hyper["action_noise"] = NormalActionNoise(np.zeros(4), 0.1 * np.ones(4))
    if args.algo in ("ppo", "recurrent_ppo"):  # a mini-batch no larger than a rollout (small --num-envs)
        hyper["batch_size"] = min(hyper.get("batch_size", 64), hyper.get("n_steps", 2048) * slots)
    if args.torch_threads is not None:
        torch.set_num_threads(args.torch_threads)
    policy = run_files.POLICY_ALIAS.get(args.algo, "MlpPolicy")
    model = cls(policy, train, seed=args.seed, tensorboard_log=str(out / "tb"), verbose=0, device=args.device, **hyper)
    resumed_at = None
    if args.resume is not None:
        blob = run_files.read_policy(args.resume)
        run_files.restore_training(model, blob, args.resume)
        run_files.restore_statistics(train, run_files.read_statistics(run_files.statistics_of(args.resume)))
        resumed_at = model.num_timesteps
    elif args.action_mode == "motors" and cfg["init"]["motors_at_hover"]:
        p = swarm_scenario(args.scenario, cfg["env"]).vehicle
        center_initial_action(model, args.algo, 2.0 * p.hover_thrust / p.max_thrust - 1.0)
    elif args.action_mode == "residual" and args.algo in ("sac", "td3") and cfg["init"].get("residual_at_zero", False):
        # SAC's and TD3's actors start with SB3's default output layer (corrections of several tenths of the range);
        # PPO's action net starts at a zero bias with weights of gain 0.01 already. A run saved before the key
        # existed was not centred: False
        center_initial_action(model, args.algo, 0.0)
    imitation = anchor = None
    if args.resume is None and cfg.get("imitation", {}).get("expert"):
        from .imitation import anchor_callback, dagger

        im = cfg["imitation"]
        venvs = imitation_vec_envs(args, im, cfg["env"])
        log = (lambda *a: None) if args.no_progress else print
        imitation, data = dagger(model, train, venvs, im, input_spec(cfg), args.seed, log=log)
        anchor = anchor_callback(model, train, data, im)
    command = " ".join([sys.executable, "-m", "baselines.train", *(argv if argv is not None else sys.argv[1:])])
    if args.saved is None:
        scenario = swarm_scenario(args.scenario, cfg["env"])
        run_args = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        for key in ("cfg", "saved", "overwrite"):
            run_args.pop(key)
        resolved = {
            "args": run_args,
            "hyperparameters": cfg[args.algo],
            **{k: cfg[k] for k in SAVED_TABLES},
            "residual_scale": scenario.residual_scale,
            "scenario": repr(scenario),
            "slots": slots,
            "versions": {
                "python": platform.python_version(),
                "stable_baselines3": stable_baselines3.__version__,
                "torch": torch.__version__,
                "numpy": np.__version__,
            },
            "command": command,
            "network": run_files.network_spec(model),
            "splits": split_record(args.seed, args.num_envs, args.eval_episodes),
        }
        resolved["imitation"] = {**cfg["imitation"], **({"run": imitation} if imitation is not None else {})}
    else:
        resolved = dict(args.saved)
        entry = {"from_step": resumed_at, "command": command}
        if "splits" not in resolved:  # a run of an earlier version (plain seeds): it goes on on the splits
            entry["splits"] = split_record(args.seed, args.num_envs, args.eval_episodes)
        resolved["resumed"] = [*resolved.get("resumed", []), entry]
    interrupt = Interrupt()
    with interrupt:  # from the first file written: a signal stops training at the next step, after any save
        run_files.write_text(out / "config.json", json.dumps(resolved, indent=2, default=str))
        evaluator = _task_eval()(
            args,
            eval_freq=max(1, args.eval_freq // slots),
            out=out / "eval",
            spec=input_spec(cfg),
            overrides=validation_overrides(cfg["env"]),
            resumed_at=resumed_at,
            same_returns=args.saved is None or "splits" in args.saved,
        )
        callbacks = CallbackList(
            [
                *([_wall_clock_limit()(60.0 * args.max_minutes, evaluator)] if args.max_minutes else []),
                _checkpoints()(max(1, args.checkpoint_freq // slots), out / "checkpoints"),
                evaluator,
                *([anchor] if anchor is not None else []),
                _stop_on_signal()(interrupt),
            ]
        )
        t0 = time.perf_counter()
        model.learn(
            total_timesteps=args.timesteps,
            callback=callbacks,
            progress_bar=not args.no_progress,
            reset_num_timesteps=args.resume is None,
            tb_log_name=args.algo,
        )
        wall = time.perf_counter() - t0
        final = save_model(model, out, run_files.POLICY, sb3=True)
        if interrupt.signum is not None:  # a checkpoint too, so that --resume continues from here
            save_model(model, out / "checkpoints", f"rl_model_{model.num_timesteps}_steps.pt", checkpoint=True)
    train.close()
    how = "trained" if interrupt.signum is None else f"interrupted by {signal.Signals(interrupt.signum).name}:"
    print(
        f"{how} {args.algo} on {args.scenario} for {model.num_timesteps} steps ({slots} slots) in "
        f"{wall - evaluator.eval_s:.0f} s (and {evaluator.eval_s:.0f} s of held-out evaluation, {wall:.0f} s in "
        f"all); wrote {final}, {out / run_files.STATISTICS}, {out / 'config.json'} (and SB3's model.zip, "
        f"vecnormalize.pkl)",
        flush=True,
    )
    if interrupt.signum is not None:
        raise SystemExit(Interrupt.CODES[interrupt.signum])
    return out


def _checkpoints():
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoints(BaseCallback):
        """Every ``every`` calls: ``rl_model_<steps>_steps.pt`` (weights and optimiser state) with its
        ``rl_model_vecnormalize_<steps>_steps.npz`` in ``folder`` (:func:`save_model`, atomic)."""

        def __init__(self, every: int, folder: Path) -> None:
            super().__init__()
            self.every, self.folder = every, folder

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                save_model(self.model, self.folder, f"rl_model_{self.num_timesteps}_steps.pt", checkpoint=True)
            return True

    return Checkpoints


def _stop_on_signal():
    from stable_baselines3.common.callbacks import BaseCallback

    class StopOnSignal(BaseCallback):
        """Ends training at the step after an :class:`Interrupt` caught a signal."""

        def __init__(self, interrupt: Interrupt) -> None:
            super().__init__()
            self.interrupt = interrupt

        def _on_step(self) -> bool:
            return self.interrupt.signum is None

    return StopOnSignal


PROGRESS_COLUMNS = (
    "timesteps",
    "wall_s",
    "train_s",
    "return",
    "crash_rate",
    "formation_rmse_m",
    "height_rmse_m",
    "mean_crash_s",
    "fault_crashed",
    "fault_formation_rmse_m",
    "fault_height_rmse_m",
)
"""The columns of ``eval/progress.csv``: steps, times, then the held-out episodes' means of the benchmark's
metrics (``baselines.metrics``: ``swarm.return``, ``swarm.crash_rate``, ``swarm.formation_rmse_m``,
``swarm.height_rmse_m``; ``fault.crashed``, ``fault.formation_rmse_m``, ``fault.height_rmse_m`` after each onset,
over the episodes with one) and the mean crash time of the followers that crashed."""
EVAL_METRICS = {
    "return": "swarm.return",
    "crash_rate": "swarm.crash_rate",
    "formation_rmse_m": "swarm.formation_rmse_m",
    "height_rmse_m": "swarm.height_rmse_m",
    "fault_crashed": "fault.crashed",
    "fault_formation_rmse_m": "fault.formation_rmse_m",
    "fault_height_rmse_m": "fault.height_rmse_m",
}
"""Progress columns and the benchmark metric (``baselines.metrics.metric_id``) each is the mean of."""


def _read_progress(folder: Path, upto: int) -> tuple[list[dict], list, list]:
    """The rows of ``progress.csv`` and ``evaluations.npz`` up to step ``upto`` (a resumed run keeps them)."""
    import numpy as np

    path = folder / "progress.csv"
    if not path.is_file():
        return [], [], []
    lines = path.read_text().splitlines()
    rows = []
    for line in lines[1:]:
        values = [None if v == "" else int(v) if k == 0 else float(v) for k, v in enumerate(line.split(","))]
        row = dict(zip(lines[0].split(","), values, strict=True))
        if row["timesteps"] <= upto:
            rows.append(row)
    results, lengths = [], []
    if (folder / "evaluations.npz").is_file():
        with np.load(folder / "evaluations.npz", allow_pickle=False) as z:
            results, lengths = list(z["results"][: len(rows)]), list(z["ep_lengths"][: len(rows)])
    return rows, results, lengths


def _task_eval():
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.inputs import PolicyInputs

    from .batched_eval import run_batch

    class _ModelPolicy:
        """The model in training as a batched policy on the eval env ``venv``: its inputs (``agents.inputs``)
        normalised with the current statistics."""

        def __init__(self, model, spec, venv) -> None:
            self.model, self.inputs = model, PolicyInputs(spec, venv)
            self.state, self.starts = None, np.ones(venv.num_envs, dtype=bool)  # a recurrent policy's LSTM state

        def reset(self, seed=None, slots=None) -> None:
            self.inputs.reset(slots)
            self.starts[slice(None) if slots is None else slots] = True

        def act_array(self, obs, truth=None):
            x = self.model.get_vec_normalize_env().normalize_obs(self.inputs(obs))
            actions, self.state = self.model.predict(x, state=self.state, episode_start=self.starts, deterministic=True)
            self.starts[:] = False
            return np.clip(actions, -1.0, 1.0)

    class TaskEval(BaseCallback):
        """Every ``eval_freq`` calls: the first ``--eval-episodes`` episodes of the validation split under the run's
        seed (``swarm_env.episode_seed("validation", seed, k)``, the same each time; never flown in training nor
        by the benchmark) flown by the deterministic policy on the batched core (``baselines.batched_eval``) in
        the benchmark's configuration (``overrides``: ``train_config.validation_overrides``). Writes
        ``progress.csv`` (:data:`PROGRESS_COLUMNS`: timesteps, wall time, training time (the wall time less the
        evaluations'), then the means of the benchmark's metrics over the episodes: return, crash rate, formation
        and height RMSE, and after each fault onset), the same values as TensorBoard scalars ``eval/<column>``,
        ``evaluations.npz`` (SB3's layout: timesteps, results, ep_lengths) and ``best_model.pt`` with its
        ``best_vecnormalize.npz`` (the highest mean return, the benchmark's reward), each atomically. A resumed
        run (``resumed_at``) keeps the rows up to its checkpoint and continues their wall and training times
        (``same_returns`` False: its rows' returns came from another reward or other episodes, a run of an earlier
        version; the best model is then picked among the new rows)."""

        def __init__(
            self,
            args,
            eval_freq: int,
            out: Path,
            spec,
            overrides: dict,
            resumed_at: int | None = None,
            same_returns: bool = True,
        ) -> None:
            super().__init__()
            self.args, self.eval_freq, self.out, self.spec = args, eval_freq, out, spec
            self.overrides = overrides
            self.rows, self.results, self.lengths = (
                ([], [], []) if resumed_at is None else _read_progress(out, resumed_at)
            )
            returns = [r["return"] for r in self.rows if same_returns and r.get("return") is not None]
            self.best = max(returns, default=-np.inf)
            self._wall0 = self.rows[-1]["wall_s"] if self.rows else 0.0
            self._train0 = self.rows[-1]["train_s"] if self.rows else 0.0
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
            res = run_batch(
                lambda v: _ModelPolicy(self.model, self.spec, v),
                a.scenario,
                a.eval_episodes,
                seed=a.seed,
                split=EVAL_SPLIT,
                record=True,
                **extra,
            )
            steps = self.model.num_timesteps
            lengths = np.where(np.isfinite(res.crash_s), res.crash_s, np.nan)
            # training time: the wall time to this evaluation's start less the earlier evaluations'
            row = {
                "timesteps": steps,
                "wall_s": round(self._wall0 + time.perf_counter() - self.t0, 1),
                "train_s": round(self._train0 + t_start - self.t0 - self.eval_s, 1),
                **_benchmark_means(res),
                "mean_crash_s": float(np.nanmean(lengths)) if np.isfinite(lengths).any() else None,
            }
            row = {k: row[k] for k in PROGRESS_COLUMNS}
            self.rows.append(row)

            def cell(v) -> str:
                return "" if v is None else str(v) if isinstance(v, int) else f"{v:.6g}"

            text = (
                ",".join(PROGRESS_COLUMNS)
                + "\n"
                + "".join(",".join(cell(r.get(k)) for k in PROGRESS_COLUMNS) + "\n" for r in self.rows)
            )
            run_files.write_text(self.out / "progress.csv", text)
            self.results.append(res.returns.mean(axis=1))
            # an episode lasts until its last follower crashed, or the full length (the held-out episodes' own: the
            # benchmark's scenario, not the training envs' [env] overrides)
            flown = res.series["flying"].shape[0]  # control steps of a whole held-out episode
            self.lengths.append(np.minimum(res.crash_s.max(axis=1) / res.dt, flown))

            def write(tmp):
                with open(tmp, "wb") as f:
                    np.savez(
                        f,
                        timesteps=np.array([r["timesteps"] for r in self.rows]),
                        results=np.array(self.results),
                        ep_lengths=np.array(self.lengths),
                    )

            run_files.atomic_write(self.out / "evaluations.npz", write)
            for k, v in row.items():
                if v is not None and k != "timesteps":
                    self.logger.record(f"eval/{k}", v)
            if row["return"] is not None and row["return"] > self.best:
                self.best = row["return"]
                save_model(self.model, self.out, "best_model.pt")
            self.eval_s += time.perf_counter() - t_start

    return TaskEval


def _benchmark_means(res) -> dict:
    """The held-out episodes' means of the benchmark's metrics (:data:`EVAL_METRICS`): each episode's values by
    ``baselines.metrics`` from the recorded run ``res`` (``run_batch(..., record=True)``), their mean over the
    episodes where defined (``None`` where none is: no fault onset in any episode)."""
    import numpy as np

    from .metrics import METRICS, episode_value, metric_id

    by_id = {metric_id(m): m for m in METRICS}
    episodes = []
    for e in range(res.episodes):
        swarm, onsets = res.episode_metrics(e)
        episodes.append({**swarm, "onsets": onsets})
    out = {}
    for column, mid in EVAL_METRICS.items():
        values = np.array([episode_value(ep, by_id[mid]) for ep in episodes], dtype=float)
        finite = values[np.isfinite(values)]
        out[column] = float(finite.mean()) if finite.size else None
    return out


def __getattr__(name: str):
    if name == "EVAL_SEED_OFFSET":  # held-out seeds seed + 10000 + k before splits
        _deprecation.warn(
            "baselines.train.EVAL_SEED_OFFSET: the held-out episodes are the validation split's now, "
            "swarm_env.episode_seed('validation', seed, k); the offset 10000 no longer selects them"
        )
        return 10_000
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
