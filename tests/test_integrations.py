"""The env under the MARL libraries users bring, each with the real library: SuperSuit + SB3, TorchRL, Gymnasium's
vector modes, RLlib; and the constant-agent-set mode (``crashed="freeze"``) they rely on."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from _guards import HANG_GUARD_S
from pettingzoo.test import parallel_api_test

import swarm_env
from swarm_env import STATUS_NAMES, ActionError, ConfigError

OFF = np.full(4, -1.0, np.float32)


def _hover(env):
    return {a: np.full(4, 2 * env.params.hover_thrust / env.params.max_thrust - 1, np.float32) for a in env.agents}


def test_freeze_mode_keeps_a_constant_agent_set():
    env = swarm_env.parallel_env("nominal", crashed="freeze", episode_seconds=3.0)
    obs, _ = env.reset(seed=0)
    crash = env.config.reward_weights.crash
    seen = []
    while env.agents:
        act = _hover(env)
        act["uav_0"] = OFF  # uav_0 falls; its later actions are ignored, as is their absence
        if seen and seen[-1][1]["uav_0"]["frozen"]:
            act.pop("uav_0") if len(seen) % 2 else None
        obs, rew, term, trunc, infos = env.step(act)
        assert env.agents in (list(env.possible_agents), [])  # nobody leaves before the end
        seen.append((rew, infos, term, trunc, obs))
    frozen = [i for i, (_, infos, *_) in enumerate(seen) if infos["uav_0"]["frozen"]]
    k = frozen[0]  # the crash step
    assert STATUS_NAMES[seen[k][1]["uav_0"]["status"]] == "ground_impact"
    assert seen[k][0]["uav_0"] == -crash and all(seen[j][0]["uav_0"] == 0.0 for j in frozen[1:])
    assert all(not np.any(seen[j][4]["uav_0"]) for j in frozen)  # zero observation while frozen
    assert all(0.0 < seen[j][0]["uav_1"] <= 1.0 for j in range(len(seen)))  # uav_1 flies on
    *_, last = seen
    rew, infos, term, trunc, _ = last
    assert all(term.values()) and all(trunc.values())  # the team's episode ends on one step for every agent
    assert infos["uav_1"]["time_limit"] and not infos["uav_1"]["frozen"] and infos["uav_0"]["frozen"]
    assert not any(any(t.values()) for _, _, t, _, _ in seen[:-1])
    assert len(seen) == env.config.episode_steps


def test_freeze_mode_ends_when_every_follower_has_crashed_and_passes_the_api_test():
    env = swarm_env.parallel_env("nominal", crashed="freeze", episode_seconds=5.0)
    env.reset(seed=1)
    steps = 0
    while env.agents:
        _, _, term, trunc, infos = env.step({a: OFF for a in env.agents})
        steps += 1
    assert steps < env.config.episode_steps and all(term.values()) and all(trunc.values())
    assert not any(i["time_limit"] for i in infos.values()) and all(i["frozen"] for i in infos.values())
    parallel_api_test(swarm_env.parallel_env("random_faults", crashed="freeze", episode_seconds=2.0), num_cycles=200)
    with pytest.raises(ConfigError, match=r"crashed='vanish' is not a mode; use 'remove'"):
        swarm_env.parallel_env("nominal", crashed="vanish")
    with pytest.raises(ActionError, match=r"unknown agent 'uav_9'"):
        env.reset(seed=0)
        env.step({**_hover(env), "uav_9": OFF})


def test_unknown_keywords_read_like_pythons_own_type_error():
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'frameskip'") as exc:
        gymnasium.make(swarm_env.SINGLE_ENV_ID, scenario="nominal", frameskip=1)
    assert isinstance(exc.value, ConfigError) and "valid keys are" in str(exc.value)


@pytest.mark.parametrize("black_death", [False, True])
def test_supersuit_recipe_trains_sb3_ppo_unmodified(black_death):
    ss = pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    env = swarm_env.parallel_env("random_faults", crashed="freeze", episode_seconds=1.0)
    if black_death:
        env = ss.black_death_v3(env)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, verbose=0)  # (seed=: SuperSuit lacks seed())
    model.learn(400)  # past several episode ends (50 steps each): the vec env resets by itself
    assert model.num_timesteps >= 400


def test_supersuit_pads_the_mixed_formations_spaces_and_trains_sb3_ppo():
    """The paper scenarios' Qball-X4 (4 motors, 33 observations) and Qbot2-F (2 wheels, 21): SuperSuit refuses
    the mixed spaces with its own hint, and its padding wrappers (the documented recipe) make them one."""
    ss = pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    env = swarm_env.parallel_env("paper_single_fault", crashed="freeze", episode_seconds=1.0)
    with pytest.raises(AssertionError, match="pad_observations"):
        ss.pettingzoo_env_to_vec_env_v1(env)
    env = ss.pad_action_space_v0(ss.pad_observations_v0(env))
    assert env.observation_space("ugv_1").shape == (swarm_env.OBS_DIM,) and env.action_space("ugv_1").shape == (4,)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=0, base_class="stable_baselines3")
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, verbose=0)
    model.learn(300)  # past episode ends: the wheels' actions come back cut to their own space (no ActionError)
    assert model.num_timesteps >= 300


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested using version")
def test_torchrl_groups_the_mixed_formation_by_type():
    torchrl_pz = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    env = torchrl_pz.PettingZooWrapper(
        swarm_env.parallel_env("paper_single_fault", episode_seconds=1.0, crashed="freeze"), done_on_any=False
    )
    assert env.group_map == {"uav": ["uav_0"], "ugv": ["ugv_1"]}
    td = env.rollout(60, break_when_any_done=False)
    assert td["next", "uav", "observation"].shape == (60, 1, swarm_env.OBS_DIM)
    assert td["next", "ugv", "observation"].shape == (60, 1, len(swarm_env.GROUND_OBS_NAMES))
    assert td["ugv", "action"].shape == (60, 1, 2)


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested using version")
@pytest.mark.parametrize("crashed", ["remove", "freeze"])
@pytest.mark.parametrize("done_on_any", [False, True])
def test_torchrl_pettingzoo_wrapper_rolls_out(crashed, done_on_any):
    torchrl_pz = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    # agents that leave need TorchRL's mask; the frozen mode's constant agent set needs none
    kw = {"use_mask": True} if crashed == "remove" else {}
    env = torchrl_pz.PettingZooWrapper(
        swarm_env.parallel_env("random_faults", episode_seconds=1.0, crashed=crashed), done_on_any=done_on_any, **kw
    )
    td = env.rollout(120, break_when_any_done=False)  # random actions: crashes, ends and resets
    assert td.batch_size == (120,)
    info = td["next", "uav", "info"]
    assert info["fault_kind"].shape[-1] == 4 and info["state"].shape[-1] == len(swarm_env.STATE_NAMES)
    assert 0 < float(info["status"].max()) < len(STATUS_NAMES)  # crash codes came through (as numbers)
    assert bool(td["next", "done"].any())


def test_torchrl_gym_env():
    gym_lib = pytest.importorskip("torchrl.envs.libs.gym")
    env = gym_lib.GymEnv(swarm_env.SINGLE_ENV_ID, scenario="nominal")
    td = env.rollout(20)
    assert td["next", "observation"].shape == (20, swarm_env.OBS_DIM)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_make_vec_modes(mode):
    venv = gymnasium.make_vec(swarm_env.SINGLE_ENV_ID, num_envs=2, vectorization_mode=mode, scenario="nominal")
    obs, _ = venv.reset(seed=0)
    for _ in range(5):
        obs, rew, term, trunc, _ = venv.step(venv.action_space.sample())
    assert obs.shape == (2, swarm_env.OBS_DIM) and np.isfinite(obs).all() and rew.shape == (2,)
    venv.close()


def test_rllib_smoke_training(tmp_path):
    pytest.importorskip("ray.rllib")
    out = tmp_path / "rllib"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "baselines.train_rllib",
            "--scenario",
            "nominal",
            "--num-env-runners",
            "1",
            "--iterations",
            "1",
            "--episode-seconds",
            "1.0",
            "--train-batch-size",
            "200",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=HANG_GUARD_S,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    config = json.loads((out / "config.json").read_text())
    assert config["scenario"] == "nominal" and config["num_env_runners"] == 1
    assert any(out.glob("checkpoint*")), sorted(p.name for p in out.iterdir())
    assert "iteration 1" in proc.stdout


def test_evaluation_jobs_as_ray_tasks_give_the_same_results():
    pytest.importorskip("ray")
    from baselines import evaluate as ev
    from baselines.outputs import json_safe

    jobs = ev.plan(["nominal"], ["random_faults"], episodes=2, seed=4, chunk=1)
    here = ev.summarize(ev.run_jobs(jobs, progress_bar=False))
    on_ray = ev.summarize(ev.run_jobs(jobs, workers=2, progress_bar=False, engine="ray"))
    a, b = here["random_faults"]["nominal"], on_ray["random_faults"]["nominal"]
    assert json.dumps(json_safe(a["episodes"])) == json.dumps(json_safe(b["episodes"]))
