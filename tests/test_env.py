"""The PettingZoo env: ecosystem checkers, determinism, input errors, episode end, spaces."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import swarm_env
from swarm_env import (
    FAULT_KINDS,
    OBS_LAYOUT,
    STATUS_NAMES,
    ActionError,
    ConfigError,
    EpisodeEndedError,
    FaultSpec,
    NotResetError,
    SingleVehicleEnv,
    UnknownConfigKeyError,
)
from swarm_env.attitude import euler
from swarm_env.params import ATTITUDE, RATES, STATE_DIM

HOVER_ACTION = np.float32(2 * 1.4 * 9.81 / 4 / 6.0 - 1)

CHECK_SCENARIOS = ["nominal", "paper_single_fault", "random_faults", "severe_faults", "wind", "comm_faults"]


def hover(env) -> dict:
    """Hover for the quadrotors; a ground robot (ugv_*) stands still."""
    return {
        a: np.zeros(2, np.float32) if a.startswith("ugv") else np.full(4, HOVER_ACTION, dtype=np.float32)
        for a in env.agents
    }


def test_scenarios_are_the_documented_ones():
    assert set(swarm_env.scenarios()) == {
        "nominal",
        "paper_single_fault",
        "paper_dual_fault",
        "random_faults",
        "severe_faults",
        "wind",
        "comm_faults",
        "large_swarm",
    }
    assert swarm_env.SCENARIOS["nominal"].faults is None and swarm_env.SCENARIOS["nominal"].wind == (0, 0, 0)
    dual = swarm_env.SCENARIOS["paper_dual_fault"]
    assert [(f.motor, f.onset_s, f.magnitude) for f in dual.faults] == [(0, 35.0, 0.9), (3, 49.0, 1.05)]
    assert dual.leader.height == 0.7 and dual.num_followers == 2 and dual.episode_seconds >= 80


@pytest.mark.parametrize("scenario", CHECK_SCENARIOS)
def test_pettingzoo_parallel_api(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings
        parallel_api_test(swarm_env.parallel_env(scenario), num_cycles=400)


@pytest.mark.parametrize("overrides", [{}, {"oracle_observations": True}, {"num_followers": 5, "max_cycles": 50}])
def test_pettingzoo_parallel_api_configurations(overrides):
    parallel_api_test(swarm_env.parallel_env("random_faults", **overrides), num_cycles=200)


def test_residual_mode_composes_a_base_policy_from_outside():
    import agents

    parallel_api_test(agents.residual_env("random_faults"), num_cycles=200)
    # swarm_env never imports agents: the base policy is given, not built inside
    with pytest.raises(
        ConfigError,
        match=r"action_mode='residual' corrects a base policy's command.*"
        r"agents.residual_env",
    ):
        swarm_env.parallel_env("random_faults", action_mode="residual")
    with pytest.raises(ConfigError, match=r"base_policy is only used with action_mode='residual'"):
        swarm_env.parallel_env("random_faults", base_policy=object())
    with pytest.raises(ConfigError, match=r"base_policy must have reset\(seed=...\) and act\(obs\)"):
        swarm_env.parallel_env("random_faults", action_mode="residual", base_policy=lambda env: 3)
    with pytest.raises(ConfigError, match=r"unknown base policy 'smo'"):
        agents.residual_env("random_faults", base="smo")
    env = agents.residual_env("nominal", base="pid")
    assert type(env.base_policy).__name__ == "PIDPolicy"
    code = "import sys, swarm_env; swarm_env.parallel_env('nominal').reset(seed=0); print('agents' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_residual_mode_seed_test_and_pickling():
    import agents

    parallel_seed_test(lambda: agents.residual_env("paper_single_fault"))
    env = agents.residual_env("paper_single_fault")
    env.reset(seed=0)
    zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    for _ in range(10):
        env.step(zero)
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        a, *_ = env.step(zero)
        b, *_ = clone.step(zero)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.parametrize("scenario", ["random_faults", "comm_faults"])
def test_pettingzoo_seed_test(scenario):
    parallel_seed_test(lambda: swarm_env.parallel_env(scenario))


def test_pettingzoo_aec_api_and_max_cycles():
    api_test(swarm_env.env("random_faults"), num_cycles=100)
    max_cycles_test(swarm_env)  # swarm_env.parallel_env(max_cycles=4) and swarm_env.env(max_cycles=4)


def test_pettingzoo_render_test():
    render_test(lambda render_mode=None: swarm_env.env("paper_dual_fault", render_mode=render_mode))
    env = swarm_env.parallel_env("paper_dual_fault", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(hover(env))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.shape[0] > 100
    assert img.std() > 10  # something was drawn


def test_registries():
    env = pettingzoo.make("parallel", swarm_env.PARALLEL_ENV_ID, scenario="nominal")
    assert isinstance(env, swarm_env.SwarmParallelEnv)
    aec = pettingzoo.make("aec", swarm_env.PARALLEL_ENV_ID, scenario="nominal")
    aec.reset(seed=0)
    assert aec.agent_selection == "uav_0"
    single = gymnasium.make(swarm_env.SINGLE_ENV_ID, scenario="paper_single_fault")
    obs, _ = single.reset(seed=0)
    assert obs.shape == (33,) == (swarm_env.OBS_DIM,)


@pytest.mark.parametrize("scenario", ["nominal", "random_faults"])
def test_single_vehicle_env_passes_gymnasium_and_sb3_checkers(scenario):
    gym_check_env(SingleVehicleEnv(scenario), skip_render_check=True)
    sb3_check_env(SingleVehicleEnv(scenario), warn=True)


def test_determinism_over_1000_steps_including_infos_and_faults():
    import agents

    overrides = dict(
        faults=swarm_env.FaultProcess(vehicle_fault_prob=1.0, onset_s=(1.0, 10.0)),
        num_followers=3,
        comm_drop_prob=0.2,
        turbulence=0.2,
        episode_seconds=25.0,
    )
    e1, e2 = swarm_env.parallel_env("random_faults", **overrides), swarm_env.parallel_env("random_faults", **overrides)
    pid = agents.make("pid", e1)  # a flying controller, so the episode lasts
    o1, i1 = e1.reset(seed=123)
    o2, i2 = e2.reset(seed=123)
    pid.reset()
    rng = np.random.default_rng(0)
    kinds_seen = set()
    steps = 0
    while e1.agents:
        for a in o1:
            np.testing.assert_array_equal(o1[a], o2[a])
            assert gymnasium.utils.env_checker.data_equivalence(i1[a], i2[a], exact=True)
            kinds_seen.update(int(k) for k in i1[a]["fault_kind"] if k != 0)
        act = pid.act({a: o1[a] for a in e1.agents})
        act = {a: np.clip(v + 0.05 * rng.standard_normal(4), -1, 1).astype(np.float32) for a, v in act.items()}
        o1, r1, t1, tr1, i1 = e1.step(act)
        o2, r2, t2, tr2, i2 = e2.step(act)
        assert r1 == r2 and t1 == t2 and tr1 == tr2
        assert e1.agents == e2.agents
        steps += 1
    assert steps == 1250 and kinds_seen  # the whole episode flown, faults drawn and reported
    # and a different seed gives a different episode
    _, i3 = e1.reset(seed=124)
    _, i4 = e2.reset(seed=123)
    assert any(not np.array_equal(i3[a]["fault_onset_s"], i4[a]["fault_onset_s"]) for a in i3)


def test_fresh_arrays_every_step_and_pickling():
    env = swarm_env.parallel_env("random_faults")
    obs0, _ = env.reset(seed=1)
    obs1, *_, infos1 = env.step(hover(env))
    for a in obs0:
        assert obs0[a] is not obs1[a] and not np.shares_memory(obs0[a], obs1[a])
    obs0["uav_0"][:] = 1e9  # mutating a returned array must not corrupt the env
    obs2, *_ = env.step(hover(env))
    assert np.abs(obs2["uav_0"]).max() < 1e3
    clone = pickle.loads(pickle.dumps(env))
    a, *_ = env.step(hover(env))
    b, *_ = clone.step(hover(clone))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_observation_layout_and_ground_truth_separation():
    env = swarm_env.parallel_env("paper_single_fault", sensor_noise=None)
    obs, infos = env.reset(seed=0)
    o = obs["uav_0"]
    assert o.dtype == np.float32 and o.shape == (len(swarm_env.OBS_NAMES),)
    s = infos["uav_0"]["state"]
    np.testing.assert_allclose(o[OBS_LAYOUT["position"]], s[:3], atol=1e-6)
    np.testing.assert_allclose(o[OBS_LAYOUT["attitude"]], euler(s[ATTITUDE]), atol=1e-6)
    np.testing.assert_allclose(o[OBS_LAYOUT["rates"]], s[RATES], atol=1e-6)
    # the accelerometer's true reading, hovering at reset: about (0, 0, -g) in body axes
    np.testing.assert_allclose(o[OBS_LAYOUT["specific_force"]], env.sim.specific_force[0, 0], atol=1e-5)
    np.testing.assert_allclose(o[OBS_LAYOUT["specific_force"]], [0.0, 0.0, -env.sim.params.gravity], atol=0.05)
    np.testing.assert_allclose(o[OBS_LAYOUT["formation_error"]], infos["uav_0"]["formation_error"], atol=1e-6)
    np.testing.assert_allclose(o[OBS_LAYOUT["slot"]], [-0.3, -0.25], atol=1e-7)
    np.testing.assert_allclose(o[OBS_LAYOUT["prev_command"]], HOVER_ACTION, atol=1e-6)
    # the observation never carries the fault: before and after onset it is the same function of the state
    assert "oracle_effectiveness" not in env.obs_names[-8:][0]
    oracle = swarm_env.parallel_env("paper_single_fault", oracle_observations=True)
    oo, _ = oracle.reset(seed=0)
    assert oo["uav_0"].shape == (33 + 8,)
    np.testing.assert_array_equal(oo["uav_0"][OBS_LAYOUT["oracle_effectiveness"]], 1.0)


def test_info_reports_the_true_fault():
    env = swarm_env.parallel_env(
        "paper_single_fault", faults=(FaultSpec(0, "rear", "loss_of_effectiveness", 0.1, 0.9),)
    )
    _, infos = env.reset(seed=0)
    info = infos["uav_0"]
    assert info["fault_kind"].tolist() == [FAULT_KINDS.index("loss_of_effectiveness"), 0, 0, 0]
    assert info["fault_onset_s"][0] == 0.1 and np.isinf(info["fault_onset_s"][1:]).all()
    np.testing.assert_array_equal(info["fault_effectiveness"], 1.0)
    for _ in range(5):
        _, _, _, _, infos = env.step(hover(env))
    np.testing.assert_allclose(infos["uav_0"]["fault_effectiveness"], [0.9, 1, 1, 1])
    assert infos["ugv_1"]["fault_kind"].tolist() == [0] * 4
    assert infos["uav_0"]["time_s"] == pytest.approx(0.1)
    # flat and numeric (tensor libraries stack them), with the names a call away
    for value in infos["uav_0"].values():
        assert isinstance(value, (int, float, np.ndarray)) and np.asarray(value).dtype.kind in "biuf"
    readable = swarm_env.readable_info(infos["uav_0"])
    assert readable["status"] == "ok" and readable["fault"]["kind"] == ["loss_of_effectiveness", "none", "none", "none"]


def test_action_mapping_and_clipping():
    env = swarm_env.parallel_env("nominal")
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"uav_0": np.array([-1, 1, 0, 5.0], np.float32), "uav_1": hover(env)["uav_1"]})
    np.testing.assert_allclose(infos["uav_0"]["thrust_command"], [0.0, 6.0, 3.0, 6.0])


def test_bad_inputs_raise_typed_errors_naming_agent_value_and_fix():
    env = swarm_env.parallel_env("nominal")
    with pytest.raises(NotResetError, match=r"step\(\) called before reset\(\)"):
        env.step({})
    env.reset(seed=0)
    good = hover(env)
    with pytest.raises(ActionError, match=r"missing actions for live agent\(s\) \['uav_1'\]"):
        env.step({"uav_0": good["uav_0"]})
    with pytest.raises(ActionError, match=r"unknown agent 'uav_7'.*exactly one action per agent"):
        env.step({**good, "uav_7": good["uav_0"]})
    with pytest.raises(ActionError, match=r"action of 'uav_1' has shape \(3,\); expected \(4,\)"):
        env.step({**good, "uav_1": np.zeros(3, np.float32)})
    with pytest.raises(ActionError, match=r"action of 'uav_0' has dtype <U1"):
        env.step({**good, "uav_0": np.array(list("abcd"))})
    with pytest.raises(ActionError, match=r"action of 'uav_0' contains a non-finite value \[0.0, nan, 0.0, 0.0\]"):
        env.step({**good, "uav_0": np.array([0, np.nan, 0, 0], np.float32)})
    with pytest.raises(ActionError, match=r"non-finite value \[inf"):
        env.step({**good, "uav_1": np.array([np.inf, 0, 0, 0])})
    with pytest.raises(ActionError, match=r"actions must be a dict"):
        env.step([good["uav_0"], good["uav_1"]])
    # the errors left the env untouched
    assert env.sim.time[0] == 0.0
    with pytest.raises(
        UnknownConfigKeyError,
        match=r"unknown ScenarioConfig key\(s\) \['num_folowers'\]; valid keys are.*num_followers",
    ):
        swarm_env.parallel_env("nominal", num_folowers=3)
    assert issubclass(UnknownConfigKeyError, TypeError)
    with pytest.raises(ConfigError, match=r"unknown scenario 'papr'; valid scenarios are nominal"):
        swarm_env.parallel_env("papr")
    with pytest.raises(ConfigError, match=r"comm_drop_prob must be in \[0, 1\), got 1.5"):
        swarm_env.parallel_env("nominal", comm_drop_prob=1.5)
    with pytest.raises(ConfigError, match=r"physics_hz / control_hz must be a positive integer"):
        swarm_env.parallel_env("nominal", control_hz=60)
    with pytest.raises(ConfigError, match=r"action_mode 'torques' is unknown; valid modes are motors, residual"):
        swarm_env.parallel_env("nominal", action_mode="torques")
    with pytest.raises(ConfigError, match=r"render_mode 'ascii' is not supported"):
        swarm_env.parallel_env("nominal", render_mode="ascii")


def test_crash_terminates_the_agent_and_the_episode_then_ends():
    env = swarm_env.parallel_env("nominal", episode_seconds=2.0)
    env.reset(seed=0)
    off = np.full(4, -1.0, np.float32)
    rewards = []
    while "uav_0" in env.agents:
        _, r, term, trunc, infos = env.step({"uav_0": off, "uav_1": hover(env)["uav_1"]})
        rewards.append(r["uav_0"])
    assert term["uav_0"] and not trunc["uav_0"] and STATUS_NAMES[infos["uav_0"]["status"]] == "ground_impact"
    assert rewards[-1] == -env.config.reward_weights.crash and env.agents == ["uav_1"]
    assert all(0.0 < r <= 1.0 for r in rewards[:-1])  # every step in the air earns, the crash costs
    # a finished agent's action is ignored (PettingZoo's aec_to_parallel does the same); a stranger's is an error
    _, r, _, _, _ = env.step({"uav_0": off, "uav_1": hover(env)["uav_1"]})
    assert list(r) == ["uav_1"]
    with pytest.raises(ActionError, match=r"unknown agent 'uav_7'"):
        env.step({"uav_7": off, "uav_1": hover(env)["uav_1"]})
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step(hover(env))
        steps += 1
    assert trunc["uav_1"] and not term["uav_1"]
    assert env.sim.time[0] == pytest.approx(2.0)
    with pytest.raises(EpisodeEndedError, match=r"after the episode ended.*call env.reset\(\)"):
        env.step({})


def test_fuzz_random_and_extreme_actions_under_severe_faults_never_give_nan():
    env = swarm_env.parallel_env("severe_faults", num_followers=4, turbulence=1.0, wind=(2.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    for episode in range(4):
        obs, _ = env.reset(seed=episode)
        while env.agents:
            kind = rng.integers(4)
            act = {}
            for a in env.agents:
                if kind == 0:
                    act[a] = rng.uniform(-1, 1, 4).astype(np.float32)
                elif kind == 1:
                    act[a] = rng.choice([-1.0, 1.0], 4).astype(np.float32)
                elif kind == 2:
                    act[a] = rng.uniform(-1e6, 1e6, 4)
                else:
                    act[a] = np.clip(HOVER_ACTION + 0.1 * rng.standard_normal(4), -1, 1)
            obs, rew, *_ = env.step(act)
            for a in obs:
                assert np.isfinite(obs[a]).all() and np.isfinite(rew[a])


def test_comm_faults_show_in_the_leader_age():
    env = swarm_env.parallel_env("comm_faults", faults=None, param_uncertainty=None)  # open-loop hover holds
    env.reset(seed=0)
    ages = []
    for k in range(200):
        obs, *_ = env.step(hover(env))
        if k >= 5:  # after the start, where the first packet (t = 0) is still in flight
            ages.extend(float(obs[a][OBS_LAYOUT["leader_age"]][0]) for a in obs)
    ages = np.array(ages)
    assert ages.min() == pytest.approx(3 * 0.02) and ages.max() > 0.1


def test_large_swarm_runs():
    env = swarm_env.parallel_env("large_swarm")
    obs, _ = env.reset(seed=0)
    assert len(obs) == 16
    for _ in range(20):
        obs, *_ = env.step(hover(env))
    assert len(env.agents) == 16
    assert env.state().shape == (16 * STATE_DIM + 9,)


def test_reward_makes_staying_alive_better_than_crashing_and_keeps_the_linear_form():
    from swarm_env import RewardWeights

    def episode(env, action_fn, seed=0):
        env.reset(seed=seed)
        total = 0.0
        while "uav_0" in env.agents:
            _, r, *_ = env.step({a: action_fn(env, a) for a in env.agents})
            total += r["uav_0"]
        return total

    stay = lambda env, a: hover(env)[a]  # noqa: E731  hovers in place: the leader flies away, errors grow to metres
    crash = lambda env, a: np.full(4, -1.0, np.float32)  # noqa: E731  motors off: ground impact within half a second
    env = swarm_env.parallel_env("nominal", episode_seconds=30.0, sensor_noise=None)
    assert episode(env, stay) > 0.0 > episode(env, crash)
    # the original linear reward (still reachable by override) made that crash the better return: -42 against
    # about -1450, what taught early policies to crash
    old = swarm_env.parallel_env(
        "nominal", episode_seconds=30.0, sensor_noise=None, reward_weights=RewardWeights.linear()
    )
    assert episode(old, crash) > episode(old, stay) + 1000.0
    with pytest.raises(ConfigError, match=r"RewardWeights.shape"):
        RewardWeights(shape="quadratic")


def test_reward_shapes_are_functions_of_one_cost():
    """exponential r = exp(-c), inverse r = 1 / (1 + c), linear r = 1 - c for the same cost c, step by step."""
    from swarm_env import RewardWeights

    def rewards(shape):
        w = RewardWeights(
            shape=shape,
            formation_scale=1.0,
            height_scale=1.0,
            tilt_scale=1.0,
            height=2.0,
            tilt=0.5,
            effort=0.1,
            effort_rate=0.5,
        )
        env = swarm_env.parallel_env("nominal", reward_weights=w, max_cycles=200)
        env.reset(seed=4)
        out = []
        for k in range(200):
            act = {a: np.full(4, 0.1 + 0.05 * np.sin(k / 7.0), np.float32) for a in env.agents}
            out.append([r for _, r in sorted(env.step(act)[1].items())])
        return np.array(out)

    exp, inv, lin = rewards("exponential"), rewards("inverse"), rewards("linear")
    cost = -np.log(exp)
    assert cost.max() > 1.0  # drifting flight: the cost spans the interesting range
    np.testing.assert_allclose(inv, 1.0 / (1.0 + cost), rtol=1e-9)
    np.testing.assert_allclose(lin, 1.0 - cost, rtol=1e-9, atol=1e-9)


# ----------------------------------------------------------------------------- public API and deprecations
# (the import graph's DAG and layering: tests/test_layering.py)


def test_top_level_api_is_the_user_facing_one():
    assert len(swarm_env.__all__) == len(set(swarm_env.__all__))
    for name in ("TaskLayer", "MESSAGE_NAMES", "MEASUREMENT_NAMES", "DesignError"):
        assert name not in swarm_env.__all__
    for name in ("parallel_env", "vec_env", "vector_env", "SwarmVecEnv", "SwarmVectorEnv", "ArgumentError"):
        assert name in swarm_env.__all__
    assert swarm_env.ArgumentError is swarm_env.errors.ArgumentError
    assert swarm_env.vec_env is swarm_env.vector.vec_env and swarm_env.vector_env is swarm_env.vector.vector_env
    assert swarm_env.MESSAGE_NAMES is swarm_env.core.MESSAGE_NAMES  # not in __all__, still an attribute
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ns: dict = {}
        exec("from swarm_env import *", ns)  # every name of __all__ exists and none is deprecated
    assert {k for k in ns if not k.startswith("__")} == set(swarm_env.__all__)


def test_observation_layout_is_one_table():
    from swarm_env import task

    names = task.obs_names(oracle=True)
    assert names[: swarm_env.OBS_DIM] == swarm_env.OBS_NAMES and len(names) == swarm_env.OBS_DIM + task.ORACLE_DIM
    covered = [i for s in swarm_env.OBS_LAYOUT.values() for i in range(s.start, s.stop)]
    assert covered == list(range(len(names)))  # contiguous blocks in order, no gap, no overlap
    for key, block in task._OBS_BLOCKS + task._ORACLE_BLOCKS:
        assert names[swarm_env.OBS_LAYOUT[key]] == block


def test_moved_names_warn_and_still_work():
    from swarm_env import task

    with pytest.warns(DeprecationWarning, match=r"swarm_env.env.TaskLayer moved to swarm_env.task.TaskLayer"):
        from swarm_env.env import TaskLayer
    assert TaskLayer is task.TaskLayer
    env_module = sys.modules["swarm_env.env"]  # (the attribute swarm_env.env is the AEC factory)
    for name in ("OBS_LAYOUT", "OBS_NAMES", "OBS_DIM", "obs_names"):
        with pytest.warns(DeprecationWarning, match=rf"swarm_env.env.{name} moved to swarm_env.task"):
            assert getattr(env_module, name) is getattr(task, name)
    with pytest.warns(DeprecationWarning, match=r"swarm_env.TaskLayer moved to swarm_env.task.TaskLayer"):
        assert swarm_env.TaskLayer is task.TaskLayer
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        env_module.nope  # noqa: B018


def test_positional_arguments_after_the_scenario_are_deprecated():
    with pytest.warns(DeprecationWarning, match=r"parallel_env\(\): passing render_mode positionally"):
        env = swarm_env.parallel_env("nominal", "rgb_array")
    assert env.render_mode == "rgb_array"
    for factory in (swarm_env.env, swarm_env.raw_env, SingleVehicleEnv):
        with pytest.warns(DeprecationWarning, match=r"passing render_mode positionally"):
            assert factory("nominal", "rgb_array").unwrapped.render_mode == "rgb_array"
    with pytest.warns(DeprecationWarning, match=r"SwarmParallelEnv\(\): passing render_mode, base_policy, crashed"):
        env = swarm_env.SwarmParallelEnv(swarm_env.make_scenario("nominal"), None, None, "freeze")
    assert env.crashed == "freeze"
    with pytest.raises(TypeError, match="multiple values for argument 'render_mode'"):
        swarm_env.parallel_env("nominal", "rgb_array", render_mode="human")
    with pytest.raises(TypeError, match="at most 2 positional arguments"):
        swarm_env.parallel_env("nominal", "rgb_array", "freeze")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the keyword forms do not warn
        swarm_env.parallel_env("nominal", render_mode="rgb_array", crashed="freeze")
        swarm_env.env(scenario="nominal", render_mode="rgb_array")
        SingleVehicleEnv("nominal", render_mode="rgb_array")
