"""``baselines/train.py`` smoke-tested by subprocess on tiny budgets (CleanRL's habit); the saved models reload
through ``agents.load`` and act like the SB3 model on normalised observations. No learning quality is asserted
(that is the benchmark's job). Also the run folder's safety: no overwrite, atomic saves, clean interrupts, resume
with the run's own settings, and every argument and config value checked before any compute.

Subprocess timeouts are hang guards (30 min), not speed checks: a loaded machine must not fail the suite."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _faces import assert_faces_act_alike, assert_policies_act_alike
from _guards import HANG_GUARD_S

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
[recurrent_ppo]
n_steps = 16
batch_size = 64
n_epochs = 1
"""


def train(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "baselines.train", "--no-progress", *args],
        capture_output=True,
        text=True,
        check=check,
        timeout=HANG_GUARD_S,
    )


def _residual_run(run: Path, cfg: Path, seed: int) -> tuple[str, ...]:
    """The arguments of a tiny residual run (over smo_ftc) with training seed ``seed``."""
    return (
        *("--algo", "ppo", "--scenario", "paper_single_fault", "--action-mode", "residual", "--base", "smo_ftc"),
        *("--timesteps", "512", "--num-envs", "4", "--seed", str(seed), "--out", str(run), "--config", str(cfg)),
        *("--checkpoint-freq", "512", "--eval-freq", "512", "--eval-episodes", "2"),
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    cfg = root / "tiny.toml"
    cfg.write_text(TINY)
    out = {}
    for algo in ("ppo", "sac", "td3", "recurrent_ppo"):
        run = root / algo
        train(
            "--algo",
            algo,
            "--scenario",
            "nominal",
            "--timesteps",
            "512",
            "--num-envs",
            "4",
            "--seed",
            "3",
            "--out",
            str(run),
            "--config",
            str(cfg),
            "--checkpoint-freq",
            "256",
            "--eval-freq",
            "256",
            "--eval-episodes",
            "1",
        )
        out[algo] = run
    run = root / "residual"
    train(*_residual_run(run, cfg, seed=3))
    out["residual"] = run
    return out


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "recurrent_ppo"])
def test_each_algorithm_trains_and_writes_the_run(runs, algo):
    run = runs[algo]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["args"]["algo"] == algo and cfg["args"]["num_envs"] == 4 and cfg["slots"] == 8
    assert "batch_size" in cfg["hyperparameters"] and "baselines.train" in cfg["command"]
    assert (run / "policy.pt").is_file() and (run / "vecnormalize.npz").is_file()
    assert (run / "model.zip").is_file() and (run / "vecnormalize.pkl").is_file()  # SB3's, for SB3 users
    assert cfg["network"]["algo"] == algo and cfg["network"]["observation_shape"] == [36]
    checkpoints = sorted(p.name for p in (run / "checkpoints").glob("*.pt"))
    assert checkpoints == ["rl_model_256_steps.pt", "rl_model_512_steps.pt"]
    assert (run / "checkpoints" / "rl_model_vecnormalize_512_steps.npz").is_file()
    assert not list(run.rglob(".*.tmp-*")), "a temporary file was left behind"
    assert list((run / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    assert (run / "eval" / "evaluations.npz").is_file()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_saved_model_reloads_and_acts_like_the_trained_one(runs, algo):
    from stable_baselines3.common.vec_env import VecNormalize

    env = swarm_env.parallel_env("nominal")
    obs, _ = env.reset(seed=0)
    a = agents.load(runs[algo], env)
    b = agents.load(runs[algo] / "policy.pt", env)
    c = agents.load(runs[algo] / "model.zip", env, trust_pickles=True)  # SB3's pickles, for a trusted folder
    with pytest.raises(swarm_env.ConfigError, match="are pickles"):
        agents.load(runs[algo] / "model.zip", env)
    assert isinstance(a, agents.LearnedPolicy)
    from agents.features import VERSION, features
    from agents.inputs import InputSpec
    from baselines.train import _features_wrapper

    vec = _features_wrapper()(swarm_env.vec_env("nominal", num_envs=1), InputSpec(VERSION))  # the run's inputs
    stats = VecNormalize.load(str(runs[algo] / "vecnormalize.pkl"), vec)
    for _ in range(20):
        act_a, act_b, act_c = a.act(obs), b.act(obs), c.act(obs)
        x = stats.normalize_obs(features(np.stack(list(obs.values())), VERSION))
        ref, _ = c.network.predict(x, deterministic=True)  # the SB3 model's own network
        for k, agent in enumerate(obs):
            np.testing.assert_array_equal(act_a[agent], act_b[agent])
            np.testing.assert_array_equal(act_a[agent], act_c[agent])
            np.testing.assert_allclose(act_a[agent], np.clip(ref[k], -1, 1), rtol=0, atol=1e-6)
            assert act_a[agent].shape == (4,) and np.all(np.abs(act_a[agent]) <= 1.0)
        obs, *_ = env.step({k: act_a[k] for k in env.agents})
        if not env.agents:
            break
    # a checkpoint loads with its own normalisation statistics
    ckpt = agents.load(runs[algo] / "checkpoints" / "rl_model_256_steps.pt", env)
    assert ckpt.num_timesteps == 256


def test_recurrent_run_reloads_with_its_lstm_state_per_slot(runs):
    """``--algo recurrent_ppo`` (sb3_contrib.RecurrentPPO): ``agents.load`` carries the LSTM state of every slot from
    step to step, acting like sb3-contrib's own ``model.predict`` with its state (the dict face like the vec env);
    ``reset(slots=...)`` restarts the state of those slots only."""
    import pickle

    from sb3_contrib import RecurrentPPO

    from agents.inputs import InputSpec, PolicyInputs

    run = runs["recurrent_ppo"]
    assert json.loads((run / "config.json").read_text())["network"]["policy_class"] == "RecurrentActorCriticPolicy"
    env, vec = swarm_env.parallel_env("nominal"), swarm_env.vec_env("nominal", num_envs=2)
    pol, vpol = agents.load(run, env), agents.load(run, vec)
    assert pol.recurrent and vpol._lstm[0].shape == (1, 4, 64)
    model = RecurrentPPO.load(run / "model.zip", device="cpu")  # the tiny run's own pickles (a trusted folder)
    with open(run / "vecnormalize.pkl", "rb") as f:
        stats = pickle.load(f)
    inputs = PolicyInputs(InputSpec("v2"), vec)
    pilot, pilot_dict = agents.make("smo_ftc", vec), agents.make("smo_ftc", env)  # fly both the same way
    obs, _ = env.reset(seed=4)
    vec.seed(4)
    vobs = vec.reset()
    state, starts = None, np.ones(vec.num_envs, dtype=bool)
    for t in range(40):
        if t == 20:  # env 1 restarts its state (as after an auto-reset): the others keep theirs
            vpol.reset(slots=[2, 3])
            starts[2:] = True
        act, vact = pol.act(obs), vpol.act_array(vobs)
        ref, state = model.predict(stats.normalize_obs(inputs(vobs)), state, starts, deterministic=True)
        starts[:] = False
        np.testing.assert_allclose(vact, np.clip(ref, -1.0, 1.0), rtol=0, atol=1e-5)
        np.testing.assert_allclose(np.stack([act[a] for a in env.possible_agents]), vact[:2], atol=1e-5)
        obs, *_ = env.step(pilot_dict.act(obs))
        vobs, *_ = vec.step(pilot.act_array(vobs))
    assert np.abs(vpol._lstm[0]).max() > 0  # the state is carried (not zero at every step)


def test_resume_continues_a_run_with_its_own_settings_and_progress(runs, tmp_path):
    import shutil

    run = tmp_path / "ppo"
    shutil.copytree(runs["ppo"], run)
    res = train(
        "--resume", str(run / "checkpoints" / "rl_model_256_steps.pt"), "--timesteps", "512", "--checkpoint-freq", "512"
    )
    assert "for 768 steps" in res.stdout  # 256 from the checkpoint + 512 more
    env = swarm_env.parallel_env("nominal")
    assert agents.load(run, env).num_timesteps == 768
    # the run's own eval frequency (256) and episodes (1), not the CLI defaults; the rows up to 256 kept
    rows = (run / "eval" / "progress.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [256, 512, 768]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["args"]["eval_freq"] == 256 and cfg["args"]["eval_episodes"] == 1
    assert cfg["resumed"][-1]["from_step"] == 256 and "--resume" in cfg["resumed"][-1]["command"]
    assert (run / "checkpoints" / "rl_model_768_steps.pt").is_file()


def test_cli_rejects_bad_arguments_before_any_compute(tmp_path):
    (tmp_path / "x.zip").write_text("")
    for args, message in (
        (["--algo", "dqn"], "invalid choice: 'dqn'"),
        (["--base", "oracle_ftc"], "invalid choice: 'oracle_ftc'"),
        (["--timesteps", "0"], "expected an integer >= 1"),
        (["--seed", "-1"], "argument --seed: expected an integer in [0, 2147483647], got -1"),
        (["--resume", str(tmp_path / "x.zip")], "--resume needs a checkpoint"),
        (["--resume", str(tmp_path / "none.pt")], "--resume needs a checkpoint"),
        (["--config", str(tmp_path / "none.toml")], "does not exist"),
    ):
        res = train(*args, "--out", str(tmp_path / "o"), check=False)
        assert res.returncode == 2 and message in res.stderr, (args, res.stderr[-300:])
        assert not (tmp_path / "o").exists(), args  # a rejected call creates nothing


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("[ppo]\nn_steps = 'x'", "[ppo] n_steps must be an integer >= 1, got 'x' (str)"),
        ("ppo = 5", "ppo = 5 must be a table"),
        ("[features]\nversion = 'v9'", "[features] version must be one of"),
        ("[ppo]\ngamma = 1.5", "[ppo] gamma must be a finite number in (0, 1], got 1.5"),
        ("[ppo]\nbogus = 1", "[ppo] bogus: unknown key; valid keys are"),
        ("[ppo.policy_kwargs]\nnet_arch = [0]", "[ppo.policy_kwargs] net_arch must be a list of layer sizes"),
        ("[normalize]\nnorm_obs = 1", "[normalize] norm_obs must be true or false, got 1"),
        ("[env]\nepisode_seconds = -1", "the [env] overrides of the config do not make a scenario"),
        ("[envs]\nx = 1", "[envs]: unknown table"),
        ("[ppo\n", "cannot read --config"),
    ],
)
def test_config_values_and_types_are_checked_with_the_key_named(tmp_path, capsys, toml, message):
    from baselines.train import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    with pytest.raises(SystemExit) as e:
        main(["--config", str(cfg), "--out", str(tmp_path / "o"), "--no-progress"])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_config_errors_reach_the_user(tmp_path, capsys):
    from baselines.train import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text("[ppo]\nn_steps = 'x'")
    with pytest.raises(SystemExit):
        main(["--config", str(cfg), "--out", str(tmp_path / "o")])
    assert "--config: [ppo] n_steps must be an integer >= 1, got 'x' (str)" in capsys.readouterr().err


def test_an_existing_run_is_never_overwritten(runs, tmp_path):
    before = {p: p.stat().st_mtime_ns for p in runs["ppo"].rglob("*")}
    res = train("--algo", "ppo", "--scenario", "nominal", "--timesteps", "1", "--out", str(runs["ppo"]), check=False)
    assert res.returncode == 2 and "already holds a run" in res.stderr and "--overwrite" in res.stderr
    assert {p: p.stat().st_mtime_ns for p in runs["ppo"].rglob("*")} == before
    res = train("--resume", str(runs["ppo"] / "checkpoints" / "rl_model_256_steps.pt"), "--seed", "9", check=False)
    assert res.returncode == 2 and "continues the run with its own --seed 3" in res.stderr
    # --overwrite replaces the run: none of the old files stay beside the new ones
    run = tmp_path / "old"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "checkpoints" / "rl_model_999_steps.pt").write_text("stale")
    train(
        "--algo",
        "ppo",
        "--scenario",
        "nominal",
        "--timesteps",
        "1",
        "--num-envs",
        "2",
        "--out",
        str(run),
        "--config",
        str(runs["ppo"].parent / "tiny.toml"),
        "--eval-freq",
        "100000",
        "--overwrite",
    )
    assert not (run / "checkpoints" / "rl_model_999_steps.pt").exists()
    assert json.loads((run / "config.json").read_text())["args"]["timesteps"] == 1


_INTERRUPT_DURING_SAVE = """
import os, signal, sys
import agents.run_files as rf
calls = [0]
write = rf.atomic_write
def atomic_write(path, fn):
    calls[0] += 1
    if calls[0] == int(sys.argv[1]):  # the signal arrives with a file half-saved (written, not yet renamed)
        def partial(tmp):
            fn(tmp)
            os.kill(os.getpid(), signal.SIGINT)
        return write(path, partial)
    return write(path, fn)
rf.atomic_write = atomic_write
from baselines.train import main
main(sys.argv[2:])
"""


@pytest.mark.parametrize("at_write", [1, 2, 3])
def test_sigint_during_a_save_leaves_whole_files_and_a_resumable_run(runs, tmp_path, at_write):
    """SIGINT while a checkpoint is being written (its statistics, its weights, the config): the save completes,
    training stops, the final model and a checkpoint are saved atomically, the exit status is 130, every file on
    disk loads, and --resume continues the run."""
    run = tmp_path / "run"
    args = [
        "--algo",
        "ppo",
        "--scenario",
        "nominal",
        "--timesteps",
        "100000",
        "--num-envs",
        "2",
        "--out",
        str(run),
        "--config",
        str(runs["ppo"].parent / "tiny.toml"),
        "--checkpoint-freq",
        "64",
        "--eval-freq",
        "100000",
        "--no-progress",
    ]
    res = subprocess.run(
        [sys.executable, "-c", _INTERRUPT_DURING_SAVE, str(at_write), *args],
        capture_output=True,
        text=True,
        timeout=HANG_GUARD_S,
    )
    assert res.returncode == 130, res.stderr[-2000:]
    assert "interrupted by SIGINT" in res.stdout
    assert not list(run.rglob(".*.tmp-*"))
    env = swarm_env.parallel_env("nominal")
    final = agents.load(run, env)
    assert 0 < final.num_timesteps < 100000
    for ckpt in (run / "checkpoints").glob("*.pt"):
        assert agents.load(ckpt, env).num_timesteps == int(ckpt.stem.split("_")[-2])
    last = run / "checkpoints" / f"rl_model_{final.num_timesteps}_steps.pt"
    assert last.is_file()
    res = train("--resume", str(last), "--timesteps", "64")
    assert f"for {final.num_timesteps + 64} steps" in res.stdout


def test_sigterm_from_outside_saves_and_exits_143(runs, tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "baselines.train",
            "--algo",
            "ppo",
            "--scenario",
            "nominal",
            "--timesteps",
            "10000000",
            "--num-envs",
            "2",
            "--out",
            str(run),
            "--config",
            str(runs["ppo"].parent / "tiny.toml"),
            "--checkpoint-freq",
            "32",
            "--eval-freq",
            "100000",
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + HANG_GUARD_S
    while not list((run / "checkpoints").glob("*.pt")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)  # typically while the next checkpoint is being written
    out, err = proc.communicate(timeout=HANG_GUARD_S)
    assert proc.returncode == 143, err[-2000:]
    env = swarm_env.parallel_env("nominal")
    assert agents.load(run, env).num_timesteps > 0
    for ckpt in (run / "checkpoints").glob("*.pt"):
        agents.load(ckpt, env)


def test_convert_turns_a_pickled_run_into_data_only_files_that_act_identically(runs, tmp_path):
    import shutil

    from baselines.ship import convert

    run = tmp_path / "old"
    shutil.copytree(runs["sac"], run)
    for p in [run / "policy.pt", run / "vecnormalize.npz", *run.rglob("*.pt"), *run.rglob("*.npz")]:
        if p.name != "evaluations.npz":
            p.unlink(missing_ok=True)
    cfg = json.loads((run / "config.json").read_text())
    del cfg["network"]  # as an older version wrote it
    (run / "config.json").write_text(json.dumps(cfg))
    env = swarm_env.parallel_env("nominal")
    with pytest.raises(swarm_env.ConfigError, match="are pickles"):
        agents.load(run, env)
    assert convert(run) == [run / "model.zip"]  # the SB3 zip beside the final model (checkpoints are data-only)
    trusted, converted = agents.load(run / "model.zip", env, trust_pickles=True), agents.load(run, env)
    assert_policies_act_alike(trusted, converted, env, steps=10, seed=0)


def test_eval_progress_is_the_task_metrics_on_held_out_seeds(runs):
    lines = (runs["ppo"] / "eval" / "progress.csv").read_text().splitlines()
    assert lines[0] == (
        "timesteps,wall_s,train_s,return,crash_rate,formation_rmse_m,height_rmse_m,mean_crash_s,"
        "fault_crashed,fault_formation_rmse_m,fault_height_rmse_m"
    )
    wall, train = (np.array([float(r.split(",")[k]) for r in lines[1:]]) for k in (1, 2))
    assert np.all(train <= wall) and np.all(train > 0)  # the evaluations' own time is not training time
    assert [int(r.split(",")[0]) for r in lines[1:]] == [256, 512]
    assert (runs["ppo"] / "eval" / "best_model.pt").is_file() and (
        runs["ppo"] / "eval" / "best_vecnormalize.npz"
    ).is_file()
    cfg = json.loads((runs["ppo"] / "config.json").read_text())
    from agents.features import VERSION

    assert cfg["features"]["version"] == VERSION and cfg["init"]["motors_at_hover"] and cfg["vec"]["stagger_resets"]
    # the run says which episodes it trained on and evaluated on (tests/test_splits.py: never the benchmark's)
    assert cfg["splits"]["train"] == {**cfg["splits"]["train"], "split": "train", "seed": 3, "envs": 4}
    assert cfg["splits"]["validation"] == {"split": "validation", "seed": 3, "episodes": 1}


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_residuals_start_at_a_zero_correction(runs, tmp_path, algo):
    """--timesteps below learning_starts: the saved actor is the initial one; in residual mode its actions on real
    observations are within 1 % of the residual range of zero, so the first rollouts fly the base policy."""
    run = tmp_path / algo
    train(
        "--algo",
        algo,
        "--scenario",
        "nominal",
        "--action-mode",
        "residual",
        "--base",
        "pid",
        "--timesteps",
        "1",
        "--num-envs",
        "2",
        "--out",
        str(run),
        "--config",
        str(runs["ppo"].parent / "tiny.toml"),
        "--eval-freq",
        "100000",
    )
    env = agents.residual_env("nominal", base="pid")
    obs, _ = env.reset(seed=0)
    policy = agents.load(run, env)
    for _ in range(20):
        act = policy.act(obs)
        assert max(float(np.abs(a).max()) for a in act.values()) < 0.01
        obs, *_ = env.step(act)


def test_initial_policy_hovers_in_motors_mode(runs, tmp_path):
    """--timesteps below one rollout: the saved policy is the initial one, its mean action the hover command."""
    run = tmp_path / "init"
    train(
        "--algo",
        "ppo",
        "--scenario",
        "nominal",
        "--timesteps",
        "1",
        "--num-envs",
        "2",
        "--out",
        str(run),
        "--config",
        str(runs["ppo"].parent / "tiny.toml"),
        "--eval-freq",
        "100000",
    )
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
    assert isinstance(agents.load(run, motors), agents.learned.LearnedResidualPolicy)  # composed with its base
    o1, _ = motors.reset(seed=2)
    o2, _ = res_env.reset(seed=2)
    composed.reset(seed=2)
    for _ in range(100):
        for a in o1:
            np.testing.assert_allclose(o1[a], o2[a], atol=2e-4)
        o1, *_ = motors.step(composed.act(o1))
        o2, *_ = res_env.step(correction.act(o2))


def test_ship_slims_a_run_into_the_package_and_make_loads_it(runs, tmp_path, monkeypatch):
    import agents.learned
    from baselines.ship import ship

    monkeypatch.setattr(agents.learned, "MODELS", tmp_path / "models")
    dest = ship(runs["residual"], "ppo_residual")
    assert sorted(p.name for p in dest.iterdir()) == ["config.json", "policy.pt", "vecnormalize.npz"]
    checkpoint = runs["residual"] / "checkpoints" / "rl_model_512_steps.pt"
    assert (dest / "policy.pt").stat().st_size < checkpoint.stat().st_size  # no optimiser state
    assert json.loads((dest / "config.json").read_text())["shipped"]["timesteps"] == 512
    env = swarm_env.parallel_env("paper_single_fault")
    shipped, run = agents.make("ppo_residual", env), agents.make("ppo_residual", env, path=runs["residual"])
    assert_policies_act_alike(shipped, run, env, steps=20, seed=1)
    with pytest.raises(swarm_env.ConfigError, match="the shipped model 'ppo' is missing"):
        agents.make("ppo", env)


def test_ship_replica_keeps_the_other_training_seeds_of_the_shipped_recipe(runs, tmp_path, monkeypatch):
    """``ship --replica`` puts another training seed of the shipped model's recipe beside it
    (``agents.learned.replicas``); a run of another recipe, or of the shipped seed, is refused; shipping a new
    recipe as the model removes the replicas it no longer shares."""
    import agents.learned
    from baselines.ship import recipe, ship

    monkeypatch.setattr(agents.learned, "MODELS", tmp_path / "models")
    shipped = ship(runs["residual"], "ppo_residual")
    assert agents.learned.replicas("ppo_residual") == [shipped]
    other = tmp_path / "seed4"
    train(*_residual_run(other, runs["residual"].parent / "tiny.toml", seed=4))
    dest = ship(other, "ppo_residual", replica=True)
    assert dest == tmp_path / "models" / "replicas" / "ppo_residual" / "seed4"
    stray = dest.with_name("seed4.tmp")  # what an interrupted ship leaves behind is no replica
    shutil.copytree(dest, stray)
    assert agents.learned.replicas("ppo_residual") == [shipped, dest]
    shutil.rmtree(stray)
    assert recipe(json.loads((dest / "config.json").read_text())) == recipe(
        json.loads((shipped / "config.json").read_text())
    )
    env = swarm_env.parallel_env("paper_single_fault")
    replica, run = agents.load(dest, env), agents.load(other, env)
    assert_policies_act_alike(replica, run, env, steps=10, seed=1)
    with pytest.raises(SystemExit, match="the shipped model's own training seed 3"):
        ship(runs["residual"], "ppo_residual", replica=True)
    with pytest.raises(SystemExit, match=r"not trained with the shipped model's recipe.*--scenario nominal"):
        ship(runs["ppo"], "ppo_residual", replica=True)
    ship(runs["ppo"], "ppo_residual")  # another recipe as the model: the seed-4 replica no longer replicates it
    assert agents.learned.replicas("ppo_residual") == [shipped] and not dest.exists()


def test_a_recipe_ignores_the_seed_the_folder_and_the_progress_bar_only():
    """``baselines.ship.recipe``: two runs differing in ``--seed``, ``--out`` or ``--no-progress`` share a recipe;
    any other argument, an ``[imitation]`` key (an older run's missing ones at what it did) makes another."""
    from baselines.ship import recipe

    def cfg(command, **imitation):
        return {"command": f"/usr/bin/python -m baselines.train {command}", "features": {"version": "v3"},
                "imitation": {"expert": "smo_ftc", **imitation}}  # fmt: skip

    base = recipe(cfg("--scenario nominal --seed 0 --out a", expert_integrators=True, scenarios=[]))
    assert recipe(cfg("--scenario nominal --seed 3 --out b --no-progress")) == base  # an older run's defaults
    assert recipe(cfg("--scenario nominal --seed=3 --out=b", expert_integrators=True, scenarios=[])) == base
    assert recipe(cfg("--scenario wind --seed 0 --out a")) != base
    assert recipe(cfg("--scenario nominal", expert_integrators=True, scenarios=["wind"])) != base
    assert recipe(cfg("--scenario nominal", expert_integrators=False, scenarios=[])) != base


@pytest.mark.parametrize("name", ["ppo", "ppo_residual"])
def test_shipped_models_load_match_the_code_and_act_on_every_face(name):
    """The models committed in agents/models: trained with this code's observation features and action mode,
    small, with the command that reproduces them; they act on a ParallelEnv and on a vec env. Their replicas (the
    recipe's other training seeds) share the command and the inputs."""
    import agents.learned
    from agents.features import VERSIONS
    from agents.learned import MODELS, SHIPPED
    from baselines.ship import recipe

    folder = MODELS / SHIPPED[name]
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["features"]["version"] in VERSIONS and "baselines.train" in cfg["command"]
    others = agents.learned.replicas(name)[1:]
    assert len(others) >= 2  # results across at least 3 training seeds (baselines.leaderboard)
    for other in others:  # the other seeds of the recipe: the same command, this code's features
        theirs = json.loads((other / "config.json").read_text())
        assert recipe(theirs) == recipe(cfg) and theirs["args"]["seed"] != cfg["args"]["seed"]
        assert theirs["versions"] == cfg["versions"]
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


@pytest.mark.parametrize(
    "args, message",
    [
        (["--device", "cuda:0"], "--device cuda:0: this torch build or machine has no CUDA device"),
        (["--device", "gpu"], "--device 'gpu' is not a torch device"),
        (["--torch-threads", "0"], "--torch-threads"),
    ],
)
def test_compute_arguments_are_checked_before_anything_runs(tmp_path, capsys, args, message):
    import torch

    from baselines.train import main

    if args[:2] == ["--device", "cuda:0"] and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(SystemExit) as e:
        main([*args, "--out", str(tmp_path / "o"), "--no-progress"])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_torch_threads_are_set_for_the_run_and_recorded(tmp_path):
    import torch

    from baselines.train import main

    before = torch.get_num_threads()
    try:
        out = main(
            ["--timesteps", "64", "--num-envs", "2", "--torch-threads", "1", "--eval-freq", "1000000000"]
            + ["--checkpoint-freq", "1000000000", "--out", str(tmp_path / "r"), "--no-progress"]
        )
        assert torch.get_num_threads() == 1
        cfg = json.loads((Path(out) / "config.json").read_text())
        assert cfg["args"]["torch_threads"] == 1 and cfg["args"]["device"] == "cpu"
    finally:
        torch.set_num_threads(before)


def test_dagger_warm_start_fits_the_expert_on_the_states_the_policy_visits(tmp_path):
    """[imitation] expert = "smo_ftc": the saved policy (below one rollout of RL) imitates the expert on held-out
    observations better than the hover-centred initial policy; the run records the imitation's budget."""
    cfg = tmp_path / "im.toml"
    cfg.write_text(
        TINY + '[imitation]\nexpert = "smo_ftc"\niterations = 3\nsteps = 300\nnum_envs = 32\nepochs = 10\n'
        'batch_size = 512\n[features]\nversion = "v3"\n'
    )
    runs = {}
    for name, extra in (("dagger", ["--config", str(cfg)]), ("plain", [])):
        runs[name] = tmp_path / name
        train(
            "--algo", "ppo", "--scenario", "nominal", "--timesteps", "1", "--num-envs", "2",
            "--out", str(runs[name]), "--eval-freq", "100000", *extra,
        )  # fmt: skip
    bad = train(
        "--algo", "sac", "--scenario", "nominal", "--out", str(tmp_path / "sac"), "--config", str(cfg), check=False
    )
    assert bad.returncode == 2 and "warm-starts PPO in motors mode" in bad.stderr
    rec = json.loads((runs["dagger"] / "config.json").read_text())["imitation"]
    assert rec["expert"] == "smo_ftc" and rec["run"]["iterations"] == 3 and rec["run"]["env_steps"] > 3000
    assert rec["expert_integrators"] is False  # the default: a Markov expert's labels
    assert rec["run"]["mse"][-1] < 0.05
    env = swarm_env.vec_env("nominal", num_envs=4, split="validation")
    env.seed(1)
    obs = env.reset()
    expert = agents.make("smo_ftc", env)
    learned = {k: agents.load(v, env) for k, v in runs.items()}
    err = dict.fromkeys(runs, 0.0)
    for _ in range(100):
        label = expert.act_array(obs)
        expert.clear_integrators()  # the expert as the imitation labels with it (expert_integrators = false)
        for k, pol in learned.items():
            err[k] += float(np.mean((pol.act_array(obs) - label) ** 2))
        obs, *_ = env.step(label)
    assert err["dagger"] < 0.6 * err["plain"], err  # (a small data set; the shipped run flies, docs)


def test_imitation_flies_its_further_scenarios_on_as_many_slots_and_refuses_bad_lists(tmp_path, capsys):
    """``[imitation] scenarios``: each further scenario's train split on the training scenario's quadrotor slots (a
    16-follower swarm on fewer envs, a mixed formation with one Qball-X4 on more), staggered; a name that is no
    scenario, a repeat, or the training scenario itself is refused before anything runs, naming the list."""
    from types import SimpleNamespace

    from baselines.train import imitation_vec_envs, main

    args = SimpleNamespace(scenario="severe_faults", action_mode="motors", base=None)
    im = {"num_envs": 8, "scenarios": ["large_swarm", "paper_single_fault"]}
    venvs = imitation_vec_envs(args, im, {})
    assert [(v.num_sim_envs, v.num_followers) for v in venvs] == [(8, 2), (1, 16), (16, 2)]  # 16 quadrotors each
    assert venvs[2].config.ground_followers.tolist() == [False, True]  # the Qball-X4 beside the paper's Qbot2
    for v in venvs:
        v.close()
    for toml, message in (
        ('scenarios = ["nope"]', "[imitation] scenarios must be a list of distinct scenario names"),
        ('scenarios = ["wind", "wind"]', "[imitation] scenarios must be a list of distinct scenario names"),
        ('scenarios = "wind"', "[imitation] scenarios must be a list of distinct scenario names"),
        ('expert = "smo_ftc"\nscenarios = ["nominal"]', "repeats the training scenario 'nominal'"),
    ):
        cfg = tmp_path / "bad.toml"
        cfg.write_text(f"[imitation]\n{toml}\n")
        with pytest.raises(SystemExit) as e:
            main(["--scenario", "nominal", "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-progress"])
        assert e.value.code == 2 and message in capsys.readouterr().err, toml
        assert not (tmp_path / "o").exists()


def test_dagger_on_a_mixed_formation_imitates_the_quadrotor_only():
    """A further scenario with the paper's Qbot2 (``baselines.imitation._Stream``): the ground robot flies the
    expert's wheel commands even where the network flies, and gives no sample; the Qball-X4's samples are the
    expert's labels of the states it visits."""
    from agents.inputs import InputSpec
    from baselines.imitation import _Stream

    venv = swarm_env.vec_env("paper_single_fault", num_envs=3, split="train")
    im = {"expert": "smo_ftc", "expert_integrators": False}
    st = _Stream(venv, im, InputSpec.of({"version": "v3", "observer": False, "history": 0}), seed=0, k=1)
    flown, labels = [], []
    step, act = venv.step, st.expert.act_array
    venv.step = lambda action: (flown.append(action.copy()), step(action))[1]
    st.expert.act_array = lambda obs, truth=None: (labels.append(act(obs, truth=truth)), labels[-1])[1]
    X, Y = [], []
    for _ in range(40):  # the network (all zeros: half thrust) flies the quadrotors from the start (beta = 0)
        st.step(1, 0.0, lambda f: np.zeros((len(f), 4), np.float32), X, Y)
    ground = np.tile([False, True], 3)  # uav_0, ugv_1
    assert all(len(x) == 3 for x in X)  # one sample per swarm: its Qball-X4
    for action, label, y in zip(flown, labels, Y):
        np.testing.assert_array_equal(action[~ground], 0.0)  # the quadrotors flew the network's commands
        np.testing.assert_array_equal(action[ground], label[ground])  # the Qbot2 its expert's wheel commands
        np.testing.assert_array_equal(y, label[~ground])  # the samples: the expert's labels of the Qball-X4
    assert np.abs(np.array(flown)[:, ground]).max() > 0


def test_clear_integrators_returns_only_the_integral_states_to_their_reset_value():
    """``Policy.clear_integrators``: the formation loop's and the ISMC's integrators (smo_ftc), the PID's position
    and attitude ones, of the slots given or of all; the observer's state is left alone."""
    env = swarm_env.vec_env("paper_single_fault", num_envs=2)
    env.seed(0)
    obs = env.reset()
    ftc, pid = agents.make("smo_ftc", env), agents.make("pid", env)
    for _ in range(300):
        ftc.act_array(obs)
        obs, *_ = env.step(pid.act_array(obs))
    held = {name: getattr(holder, name).copy() for holder, name in ((ftc.ismc, "integral"), (ftc.outer, "integral"))}
    assert all(np.abs(v).max() > 1e-3 for v in held.values())
    observer = ftc.observer.F.copy()
    ftc.clear_integrators(slots=[1])
    for holder in (ftc.ismc, ftc.outer):
        np.testing.assert_array_equal(holder.integral[1], 0.0)
        assert np.abs(holder.integral[0]).max() > 1e-3  # the other slots keep theirs
    np.testing.assert_array_equal(ftc.observer.F, observer)
    ftc.clear_integrators()
    assert not ftc.ismc.integral.any() and not ftc.outer.integral.any()
    assert np.abs(pid.cascade.integral).max() > 1e-3 and np.abs(pid.cascade.att_integral).max() > 0
    pid.clear_integrators()
    assert not pid.cascade.integral.any() and not pid.cascade.att_integral.any()


@pytest.mark.parametrize("clear", [False, True])
def test_a_shadowing_expert_winds_up_unless_its_integrators_are_cleared(clear):
    """DAgger's labels (``[imitation] expert_integrators = false``): ``smo_ftc`` shadowing another controller (the
    PID cascade flies ``nominal``) integrates errors its own commands never act on; after 6 s 30-50 % of its labels
    ask for a saturated motor. Cleared after each action it labels what it sees: under 2 %."""
    env = swarm_env.vec_env("nominal", num_envs=4, split="validation")
    env.seed(0)
    obs = env.reset()
    expert, flier = agents.make("smo_ftc", env), agents.make("pid", env)
    saturated = []
    for t in range(600):
        label = expert.act_array(obs)
        if clear:
            expert.clear_integrators()
        if t >= 300:
            saturated.append(np.abs(label) > 0.99)
        obs, *_ = env.step(flier.act_array(obs))
    frac = float(np.mean(saturated))
    assert frac < 0.02 if clear else frac > 0.2, frac


def test_shipped_ppo_sees_its_swarm_mate_alike_on_both_faces():
    """The shipped ppo's v3 features (the nearest swarm-mate) come from the other followers' rows: the dict face's
    agents and the vec env's slots of one env give the same actions."""
    env = swarm_env.parallel_env("nominal")
    vec = swarm_env.vec_env("nominal", num_envs=1)
    pol, vpol = agents.make("ppo", env), agents.make("ppo", vec)
    assert pol.feature_version == "v3"
    assert_faces_act_alike(pol, vpol, env, vec, steps=50, seed=4)
