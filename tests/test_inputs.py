"""The learned policies' inputs (``agents.inputs``): each entry against its definition (the observer's estimates
against injected faults, the command history against the observations it came from), the per-slot state and its
clearing on every face (the training wrapper, ``agents.load``), and the spec's checks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from _faces import assert_faces_act_alike
from _guards import HANG_GUARD_S

import agents
import swarm_env
from agents.features import features
from agents.inputs import OBSERVER_DIM, OBSERVER_NAMES, InputSpec, PolicyInputs
from swarm_env import OBS_LAYOUT, FaultSpec
from swarm_env.errors import ConfigError

REAR, LEFT = swarm_env.MOTOR_NAMES.index("rear"), swarm_env.MOTOR_NAMES.index("left")


def _fly(venv, policy, inputs, seconds):
    """Fly ``policy`` for ``seconds``; the inputs of every step (T, slots, dim) and the observations they came
    from."""
    venv.seed(3)
    obs = venv.reset()
    xs, os_ = [], []
    for _ in range(int(seconds * venv.config.control_hz)):
        xs.append(inputs(obs))
        os_.append(obs)
        obs, *_ = venv.step(policy.act_array(obs))
    return np.stack(xs), np.stack(os_)


def test_observer_entries_converge_to_the_injected_faults():
    """A 50 % loss on follower 0's rear motor at 5 s (the cascade without compensation flies): 3 s later its
    effectiveness entry reads 0.5 +- 0.05, its bias entry the same loss in additive form, the motor is flagged and
    no other is; follower 1 (no fault) reads no fault. A floating motor is flagged unresponsive within 1 s."""
    loss = FaultSpec(vehicle=0, motor="rear", kind="loss_of_effectiveness", magnitude=0.5, onset_s=5.0)
    venv = swarm_env.vec_env("nominal", num_envs=1, faults=(loss,))
    spec = InputSpec("", observer=True)
    D = venv.observation_space.shape[0]
    x, obs = _fly(venv, agents.make("nominal", venv), PolicyInputs(spec, venv), 8.0)
    est = x[-1, :, D:]
    lam, bias, det, dead = est[:, 0:4], est[:, 4:8], est[:, 8:12], est[:, 12:16]
    assert abs(lam[0, REAR] - 0.5) < 0.05 and np.abs(np.delete(lam[0], REAR) - 1.0).max() < 0.05
    thrust = (obs[-1, 0, OBS_LAYOUT["prev_command"]][REAR] + 1.0) / 2.0  # the applied command over F_max
    assert abs(bias[0, REAR] - (0.5 - 1.0) * thrust) < 0.05  # f = (lambda - 1) F
    np.testing.assert_array_equal(det[0], np.eye(4)[REAR])
    np.testing.assert_array_equal(det[1], 0.0)
    assert np.abs(lam[1] - 1.0).max() < 0.05 and np.abs(bias[1]).max() < 0.05 and not dead.any()
    assert not x[: int(5.0 * venv.config.control_hz), :, D + 8 :].any()  # no flag before the onset

    floating = FaultSpec(vehicle=0, motor="left", kind="float", onset_s=5.0)
    venv = swarm_env.vec_env("nominal", num_envs=1, faults=(floating,))
    x, _ = _fly(venv, agents.make("smo_ftc", venv), PolicyInputs(spec, venv), 6.0)
    flagged = np.flatnonzero(x[:, 0, D + 12 + LEFT])
    assert flagged.size and 5.0 <= flagged[0] / venv.config.control_hz < 6.0
    assert not x[:, 1, D + 8 :].any()


def test_history_holds_the_earlier_applied_commands_newest_first():
    """``history = 3``: at step t the entries are the ``prev_command`` of steps t-1, t-2, t-3 (the commands applied
    before the observation's own); the first steps repeat the first command. The feature part is agents.features'."""
    venv = swarm_env.vec_env("random_faults", num_envs=2)
    spec = InputSpec("v3", history=3)
    x, obs = _fly(venv, agents.make("smo_ftc", venv), PolicyInputs(spec, venv), 1.0)
    cmd = obs[..., OBS_LAYOUT["prev_command"]]
    base = spec.dim(obs.shape[-1]) - 12
    for t in (0, 1, 2, 3, 17, 49):
        want = np.concatenate([cmd[max(t - k, 0)] for k in (1, 2, 3)], axis=1)
        np.testing.assert_array_equal(x[t, :, base:], want)
        groups = np.arange(obs.shape[1]) // venv.num_followers
        np.testing.assert_array_equal(x[t, :, :base], features(obs[t], "v3", groups))
    assert np.abs(np.diff(cmd, axis=0)).max() > 0  # the commands move: the test can tell steps apart


def test_reset_clears_only_the_given_slots():
    """``reset(slots)``: those slots continue like a fresh map fed from that step on, the others untouched."""
    spec = InputSpec("v2", observer=True, history=2)
    venv = swarm_env.vec_env("severe_faults", num_envs=2)
    pol = agents.make("smo_ftc", venv)
    venv.seed(5)
    obs = venv.reset()
    a, ref, fresh = PolicyInputs(spec, venv), PolicyInputs(spec, venv), PolicyInputs(spec, venv)
    for t in range(300):
        if t == 150:
            a.reset(slots=[1, 2])
        xa, xr = a(obs), ref(obs)
        if t >= 150:
            np.testing.assert_array_equal(xa[[1, 2]], fresh(obs[[1, 2]], slots=[1, 2]))
        np.testing.assert_array_equal(xa[[0, 3]], xr[[0, 3]])
        obs, *_ = venv.step(pol.act_array(obs))
    assert not np.array_equal(xa[[1, 2]], xr[[1, 2]])  # the clearing mattered


def test_ground_robots_read_no_fault_and_no_history():
    """The Qbot2 of the paper's formation (slot 1) gets the no-fault values; the Qball-X4 (slot 0) its estimates."""
    venv = swarm_env.vec_env("paper_single_fault", num_envs=1)
    spec = InputSpec("", observer=True, history=2)
    D = venv.observation_space.shape[0]
    x, _ = _fly(venv, agents.make("smo_ftc", venv), PolicyInputs(spec, venv), 2.0)
    want = np.r_[np.ones(4), np.zeros(OBSERVER_DIM - 4 + 8)]
    np.testing.assert_array_equal(x[:, 1, D:], np.broadcast_to(want, x[:, 1, D:].shape))
    assert np.abs(x[:, 0, D + OBSERVER_DIM :]).max() > 0


def test_the_training_wrapper_clears_restarted_envs_and_keeps_terminal_inputs():
    """``baselines.train``'s wrapper over a vec env of 2 s episodes (staggered, crashes under severe faults): its
    inputs are those of a map fed by hand with the raw observations, cleared where an env restarts; a slot that ends
    its episode gets the inputs of its terminal observation, continuing the old episode's state."""
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

    from baselines.train import _features_wrapper

    class Raw(VecEnvWrapper):  # keeps the raw observations the wrapper above it maps
        def reset(self):
            self.obs = self.venv.reset().copy()
            return self.obs

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            self.obs, self.terminal = obs.copy(), {i: f["terminal_observation"].copy() for i, f in enumerate(infos)
                                                   if "terminal_observation" in f}  # fmt: skip
            return obs, rew, done, infos

    spec = InputSpec("v3", observer=True, history=2)
    venv = swarm_env.vec_env("severe_faults", num_envs=3, episode_seconds=2.0, stagger_resets=True)
    raw = Raw(VecMonitor(venv))
    wrapped = _features_wrapper()(raw, spec)
    mirror = PolicyInputs(spec, venv)
    pol = agents.make("smo_ftc", venv)
    venv.seed(2)
    out = wrapped.reset()
    np.testing.assert_array_equal(out, mirror(raw.obs))
    restarts = terminal = 0
    for _ in range(250):
        out, _, done, infos = wrapped.step(pol.act_array(raw.obs))
        started = np.flatnonzero(venv.episode_starts)
        ended = [i for i in started if done[i]]
        if ended:
            want = mirror(np.stack([raw.terminal[i] for i in ended]), ended)
            for row, i in zip(want, ended, strict=True):
                np.testing.assert_array_equal(infos[i]["terminal_observation"], row)
                terminal += 1
        if started.size:
            restarts += 1
            mirror.reset(started)
            pol.reset(slots=started)
        np.testing.assert_array_equal(out, mirror(raw.obs))
        for i in np.flatnonzero(done):
            if i not in started:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], out[i])
    assert restarts >= 2 and terminal >= 2


def test_spec_checks_name_the_key():
    with pytest.raises(ConfigError, match="history must be an integer in 0..16"):
        InputSpec("v3", history=17)
    with pytest.raises(ConfigError, match="observer must be true or false"):
        InputSpec("v3", observer=1)
    with pytest.raises(ConfigError, match="unknown feature version"):
        InputSpec("v9")
    with pytest.raises(ConfigError, match=r"unknown \[features\] key\(s\) \['histroy'\]"):
        InputSpec.of({"version": "v3", "histroy": 2})
    assert InputSpec.of({"version": "v2"}) == InputSpec("v2")  # a run of an earlier version
    assert len(OBSERVER_NAMES) == OBSERVER_DIM == 16 and OBSERVER_NAMES[4] == "bias_hat_rear"


def test_a_run_with_observer_and_history_reloads_and_acts_alike_on_both_faces(tmp_path):
    """A tiny PPO run with ``observer = true, history = 2`` (recorded in its config.json) loads through
    ``agents.load`` on a ParallelEnv and on a vec env, and both faces act alike over 60 steps of a fault (flown by
    ``smo_ftc``): the dict face's per-agent state advances like the vec env's per slot. A bad ``[features]`` value
    is refused before any compute, naming the table."""
    cfg = tmp_path / "c.toml"
    tiny = "[ppo]\nn_steps = 16\nbatch_size = 64\nn_epochs = 1\n"
    cfg.write_text(tiny + '[features]\nversion = "v3"\nobserver = true\nhistory = 2\n')
    run = tmp_path / "r"
    subprocess.run(
        [sys.executable, "-m", "baselines.train", "--no-progress", "--algo", "ppo", "--scenario", "severe_faults",
         "--timesteps", "256", "--num-envs", "4", "--out", str(run), "--config", str(cfg), "--eval-freq", "128",
         "--eval-episodes", "1"],
        check=True, capture_output=True, text=True, timeout=HANG_GUARD_S,
    )  # fmt: skip
    saved = json.loads((run / "config.json").read_text())["features"]
    assert saved == {"version": "v3", "observer": True, "history": 2}
    fault = FaultSpec(vehicle=1, motor="front", kind="loss_of_effectiveness", magnitude=0.6, onset_s=0.2)
    env = swarm_env.parallel_env("nominal", faults=(fault,))
    vec = swarm_env.vec_env("nominal", num_envs=1, faults=(fault,))
    pol, vpol = agents.load(run, env), agents.load(run, vec)
    assert pol.input_spec == InputSpec("v3", observer=True, history=2)
    pilots = agents.make("smo_ftc", env), agents.make("smo_ftc", vec)  # fly (the tiny model would crash)
    assert_faces_act_alike(pol, vpol, env, vec, steps=60, seed=4, pilots=pilots)
    assert pol.inputs.observer.detected[1].any()  # the fault was seen: the estimates took part
    bad = tmp_path / "bad.toml"
    bad.write_text("[features]\nhistory = 40\n")
    res = subprocess.run(
        [sys.executable, "-m", "baselines.train", "--out", str(tmp_path / "x"), "--config", str(bad)],
        capture_output=True, text=True, timeout=HANG_GUARD_S,
    )  # fmt: skip
    assert res.returncode == 2 and "[features] history must be an integer in 0..16, got 40" in res.stderr


def test_the_shipped_residual_clears_its_inputs_with_the_policy():
    """``ppo_residual`` observes the observer's estimates: ``reset()`` clears them with the base policy's state, so
    a second episode is flown exactly as by a fresh policy (a stale fault flag would change its corrections)."""
    fault = FaultSpec(vehicle=0, motor="rear", kind="loss_of_effectiveness", magnitude=0.5, onset_s=0.5)
    env = swarm_env.parallel_env("nominal", faults=(fault,))
    used = agents.make("ppo_residual", env)
    assert used.learned.input_spec.observer
    obs, _ = env.reset(seed=1)
    for _ in range(100):
        obs, *_ = env.step(used.act(obs))
    assert used.learned.inputs.observer.detected[0].any()
    obs, _ = env.reset(seed=2)
    used.reset()
    fresh = agents.make("ppo_residual", env)
    for _ in range(20):
        a, b = used.act(obs), fresh.act(obs)
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])
        obs, *_ = env.step(a)
