"""``baselines/train.py`` smoke-tested by subprocess on tiny budgets (CleanRL's habit); the saved models reload
through ``agents.load`` and act like the SB3 model on normalised observations. No learning quality is asserted
(that is the benchmark's job)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import agents
import swarm_env

TINY = """
[ppo]
n_steps = 16
batch_size = 64
n_epochs = 1
[sac]
learning_starts = 64
buffer_size = 2000
batch_size = 32
gradient_steps = 1
[td3]
learning_starts = 64
buffer_size = 2000
batch_size = 32
gradient_steps = 1
"""


def train(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "baselines.train", "--no-progress", *args], capture_output=True,
                          text=True, check=check, timeout=300)  # fmt: skip


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    cfg = root / "tiny.toml"
    cfg.write_text(TINY)
    out = {}
    for algo in ("ppo", "sac", "td3"):
        run = root / algo
        train("--algo", algo, "--scenario", "nominal", "--timesteps", "512", "--num-envs", "4", "--seed", "3",
              "--out", str(run), "--config", str(cfg), "--checkpoint-freq", "256", "--eval-freq", "256",
              "--eval-episodes", "1")  # fmt: skip
        out[algo] = run
    run = root / "residual"
    train("--algo", "ppo", "--scenario", "paper_single_fault", "--action-mode", "residual", "--base", "smo_ftc",
          "--timesteps", "512", "--num-envs", "4", "--seed", "3", "--out", str(run), "--config", str(cfg),
          "--checkpoint-freq", "512", "--eval-freq", "512", "--eval-episodes", "2")  # fmt: skip
    out["residual"] = run
    return out


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_each_algorithm_trains_and_writes_the_run(runs, algo):
    run = runs[algo]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["args"]["algo"] == algo and cfg["args"]["num_envs"] == 4 and cfg["slots"] == 8
    assert "batch_size" in cfg["hyperparameters"] and "baselines.train" in cfg["command"]
    assert (run / "model.zip").is_file() and (run / "vecnormalize.pkl").is_file()
    assert sorted(p.name for p in (run / "checkpoints").glob("*.zip")) == ["rl_model_256_steps.zip",
                                                                         "rl_model_512_steps.zip"]  # fmt: skip
    assert (run / "checkpoints" / "rl_model_vecnormalize_512_steps.pkl").is_file()
    assert list((run / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    assert (run / "eval" / "evaluations.npz").is_file()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_saved_model_reloads_and_acts_like_the_trained_one(runs, algo):
    from stable_baselines3.common.vec_env import VecNormalize

    env = swarm_env.parallel_env("nominal")
    obs, _ = env.reset(seed=0)
    a = agents.load(runs[algo], env)
    b = agents.load(runs[algo] / "model.zip", env)
    assert isinstance(a, agents.LearnedPolicy)
    from agents.features import VERSION, features
    from baselines.train import _features_wrapper

    vec = _features_wrapper()(swarm_env.vec_env("nominal", num_envs=1), VERSION)  # the training run's observation
    stats = VecNormalize.load(str(runs[algo] / "vecnormalize.pkl"), vec)
    for _ in range(20):
        act_a, act_b = a.act(obs), b.act(obs)
        x = stats.normalize_obs(features(np.stack(list(obs.values())), VERSION))
        ref, _ = a.model.predict(x, deterministic=True)
        for k, agent in enumerate(obs):
            np.testing.assert_array_equal(act_a[agent], act_b[agent])
            np.testing.assert_allclose(act_a[agent], np.clip(ref[k], -1, 1), rtol=0, atol=1e-6)
            assert act_a[agent].shape == (4,) and np.all(np.abs(act_a[agent]) <= 1.0)
        obs, *_ = env.step({k: act_a[k] for k in env.agents})
        if not env.agents:
            break
    # a checkpoint loads with its own normalisation statistics
    ckpt = agents.load(runs[algo] / "checkpoints" / "rl_model_256_steps.zip", env)
    assert ckpt.model.num_timesteps == 256


def test_resume_continues_a_run(runs, tmp_path):
    import shutil

    run = tmp_path / "ppo"
    shutil.copytree(runs["ppo"], run)
    res = train("--resume", str(run / "checkpoints" / "rl_model_256_steps.zip"), "--timesteps", "512",
                "--checkpoint-freq", "512", "--eval-freq", "100000")  # fmt: skip
    assert "for 768 steps" in res.stdout  # 256 from the checkpoint + 512 more
    env = swarm_env.parallel_env("nominal")
    assert agents.load(run, env).model.num_timesteps == 768


def test_cli_rejects_bad_arguments_before_any_compute(tmp_path):
    for args, message in (
        (["--algo", "dqn"], "invalid choice: 'dqn'"),
        (["--base", "oracle_ftc"], "invalid choice: 'oracle_ftc'"),
        (["--timesteps", "0"], "expected an integer >= 1"),
        (["--resume", str(tmp_path / "x.zip")], "--resume needs a checkpoint"),
        (["--config", str(tmp_path / "none.toml")], "does not exist"),
    ):
        res = train(*args, "--out", str(tmp_path / "o"), check=False)
        assert res.returncode == 2 and message in res.stderr, (args, res.stderr[-300:])


def test_eval_progress_is_the_task_metrics_on_held_out_seeds(runs):
    lines = (runs["ppo"] / "eval" / "progress.csv").read_text().splitlines()
    assert lines[0] == "timesteps,wall_s,train_s,return,crash_rate,formation_rmse_m,height_rmse_m,mean_crash_s"
    wall, train = (np.array([float(r.split(",")[k]) for r in lines[1:]]) for k in (1, 2))
    assert np.all(train <= wall) and np.all(train > 0)  # the evaluations' own time is not training time
    assert [int(r.split(",")[0]) for r in lines[1:]] == [256, 512]
    assert (runs["ppo"] / "eval" / "best_model.zip").is_file()
    cfg = json.loads((runs["ppo"] / "config.json").read_text())
    from agents.features import VERSION

    assert cfg["features"]["version"] == VERSION and cfg["init"]["motors_at_hover"] and cfg["vec"]["stagger_resets"]


def test_initial_policy_hovers_in_motors_mode(runs, tmp_path):
    """--timesteps below one rollout: the saved policy is the initial one, its mean action the hover command."""
    run = tmp_path / "init"
    train("--algo", "ppo", "--scenario", "nominal", "--timesteps", "1", "--num-envs", "2", "--out", str(run),
          "--config", str(runs["ppo"].parent / "tiny.toml"), "--eval-freq", "100000")  # fmt: skip
    env = swarm_env.parallel_env("nominal")
    obs, _ = env.reset(seed=0)
    act = agents.load(run, env).act(obs)
    hover = 2 * env.params.hover_thrust / env.params.max_thrust - 1
    for a in act.values():
        np.testing.assert_allclose(a, hover, atol=0.05)


def test_residual_run_loads_as_one_policy_on_a_motors_env(runs):
    """agents.make("ppo_residual", env, path=run) on a motors env flies what the residual env flies with the
    same model: smo_ftc's command plus the learned correction."""
    run = runs["residual"]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["args"]["action_mode"] == "residual" and cfg["args"]["base"] == "smo_ftc"
    motors = swarm_env.parallel_env("paper_single_fault")
    composed = agents.make("ppo_residual", motors, path=run)
    res_env = agents.residual_env("paper_single_fault")
    correction = agents.load(run, res_env)
    with pytest.raises(swarm_env.ConfigError, match="trained with action_mode='residual'"):
        agents.LearnedPolicy(motors, run)
    assert isinstance(agents.load(run, motors), agents.ResidualLearnedPolicy)  # composed with its base
    o1, _ = motors.reset(seed=2)
    o2, _ = res_env.reset(seed=2)
    composed.reset(seed=2)
    for _ in range(100):
        np.testing.assert_allclose(np.stack(list(o1.values())), np.stack(list(o2.values())), atol=2e-4)
        o1, *_ = motors.step(composed.act(o1))
        o2, *_ = res_env.step(correction.act(o2))


def test_ship_slims_a_run_into_the_package_and_make_loads_it(runs, tmp_path, monkeypatch):
    import agents.learned
    from baselines.ship import ship

    monkeypatch.setattr(agents.learned, "MODELS", tmp_path / "models")
    dest = ship(runs["residual"], "ppo_residual")
    assert sorted(p.name for p in dest.iterdir()) == ["config.json", "model.zip", "vecnormalize.pkl"]
    assert (dest / "model.zip").stat().st_size < (runs["residual"] / "model.zip").stat().st_size
    assert json.loads((dest / "config.json").read_text())["shipped"]["timesteps"] == 512
    env = swarm_env.parallel_env("paper_single_fault")
    shipped, run = agents.make("ppo_residual", env), agents.make("ppo_residual", env, path=runs["residual"])
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        a, b = shipped.act(obs), run.act(obs)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        obs, *_ = env.step(a)
    with pytest.raises(swarm_env.ConfigError, match="the shipped model 'ppo' is missing"):
        agents.make("ppo", env)


@pytest.mark.parametrize("name", ["ppo", "ppo_residual"])
def test_shipped_models_load_match_the_code_and_act_on_every_face(name):
    """The models committed in agents/models: trained with this code's observation features and action mode,
    small, with the command that reproduces them; they act on a ParallelEnv and on a vec env."""
    from agents.features import VERSION
    from agents.learned import MODELS, SHIPPED

    folder = MODELS / SHIPPED[name]
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["features"]["version"] == VERSION and "baselines.train" in cfg["command"]
    assert cfg["args"]["action_mode"] == ("motors" if name == "ppo" else "residual")
    assert sum(p.stat().st_size for p in folder.iterdir()) < 1_000_000
    env = swarm_env.parallel_env("random_faults")
    pol = agents.make(name, env)
    obs, _ = env.reset(seed=0)
    act = pol.act(obs)
    assert all(a.shape == (4,) and np.all(np.abs(a) <= 1) for a in act.values())
    vec = swarm_env.vec_env("random_faults", num_envs=3)
    vpol = agents.make(name, vec)
    vec.seed(0)
    out = vpol.act_array(vec.reset())
    assert out.shape == (6, 4) and np.isfinite(out).all()


def test_max_minutes_counts_training_time_not_the_held_out_evaluations(monkeypatch):
    """--max-minutes (WallClockLimit) stops on wall time less the time the TaskEval callback spent evaluating."""
    import time
    import types

    from baselines import train

    clock = [100.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    evaluator = types.SimpleNamespace(eval_s=0.0)
    limit = train._wall_clock_limit()(60.0, evaluator)
    limit._on_training_start()
    clock[0] += 59.0
    assert limit._on_step()
    clock[0] += 30.0
    evaluator.eval_s = 30.0  # 89 s of wall time, 30 of them in evaluations: 59 s of training
    assert limit._on_step()
    clock[0] += 2.0
    assert not limit._on_step()
    plain = train._wall_clock_limit()(60.0)  # no evaluator: plain wall time
    plain._on_training_start()
    clock[0] += 61.0
    assert not plain._on_step()
