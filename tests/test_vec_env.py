"""The vector faces (swarm_env.vector): SB3 VecEnv and Gymnasium VectorEnv over the batched task layer."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv, VecMonitor, VecNormalize

import agents
import swarm_env
from swarm_env import OBS_DIM, OBS_LAYOUT, ConfigError
from swarm_env.errors import ActionError

HOVER = 0.144  # normalised hover command of the default vehicle


def _hover_actions(n: int) -> np.ndarray:
    return np.full((n, 4), HOVER, dtype=np.float32)


# ---------------------------------------------------------------------- slot k == agent k
def test_slot_equals_agent_over_a_faulty_noisy_episode():
    kw = dict(num_followers=2, max_cycles=400)  # random_faults: stochastic faults, turbulence, sensor noise
    par = swarm_env.parallel_env("random_faults", **kw)
    vec = swarm_env.vec_env("random_faults", num_envs=1, **kw)
    pid = agents.make("pid", par)
    rng = np.random.default_rng(3)
    obs, _ = par.reset(seed=7)
    pid.reset(seed=7)
    vec.seed(7)
    vobs = vec.reset()
    names = par.possible_agents
    for k, a in enumerate(names):
        assert np.array_equal(vobs[k], obs[a])
    frozen_seen = crashes = timeouts = episodes = 0
    for _ in range(1000):
        act = pid.act(obs)
        u = np.zeros((2, 4), dtype=np.float32)
        for k, a in enumerate(names):
            if a in act:
                u[k] = np.clip(act[a] + rng.normal(0.0, 0.05, 4), -1, 1)
        if episodes == 1 and par._t >= 100:
            u[1] = rng.uniform(-1.0, -0.5, 4)  # second episode: uav_1 loses thrust and crashes, uav_0 flies on
        live = list(par.agents)
        obs, rew, term, trunc, _ = par.step({a: u[k] for k, a in enumerate(names) if a in live})
        vobs, vrew, vdone, vinfo = vec.step(u)
        for k, a in enumerate(names):
            if a in live:
                assert vrew[k] == rew[a]  # bit-identical (float64 both)
                assert not vinfo[k].get("frozen", False)
                assert bool(vdone[k]) == (term[a] or trunc[a])
                if vdone[k]:
                    assert np.array_equal(vinfo[k]["terminal_observation"], obs[a])
                    assert vinfo[k]["TimeLimit.truncated"] == trunc[a]
                    crashes += term[a]
                    timeouts += trunc[a]
                elif par.agents:
                    assert np.array_equal(vobs[k], obs[a])
            else:
                assert vinfo[k]["frozen"] and vrew[k] == 0.0 and not vdone[k]
                frozen_seen += 1
        if not par.agents:  # the vec env auto-reset this step; the parallel env resets with continued generators
            episodes += 1
            obs, _ = par.reset()
            pid.reset()
            for k, a in enumerate(names):
                assert np.array_equal(vobs[k], obs[a])
    assert episodes >= 2 and crashes >= 1 and timeouts >= 2 and frozen_seen >= 100, (
        episodes,
        crashes,
        timeouts,
        frozen_seen,
    )


# ---------------------------------------------------------------------- SB3 semantics
def test_is_a_vec_env_with_slots_and_spaces():
    v = swarm_env.vec_env(num_envs=3)
    assert isinstance(v, VecEnv) and v.num_envs == 6
    par = swarm_env.parallel_env()
    assert v.observation_space == par.observation_space("uav_0")
    assert v.action_space == gymnasium.spaces.Box(-1, 1, (4,), np.float32)
    obs = v.reset()
    assert obs.shape == (6, OBS_DIM) and obs.dtype == np.float32
    obs, rew, done, infos = v.step(_hover_actions(6))
    assert obs.shape == (6, OBS_DIM) and rew.shape == (6,) and done.shape == (6,) and len(infos) == 6
    with pytest.raises(ActionError, match="shape"):
        v.step(_hover_actions(5))
    bad = _hover_actions(6)
    bad[2, 1] = np.nan
    with pytest.raises(ActionError, match="slot 2"):
        v.step(bad)
    v.close()


def test_residual_mode_needs_a_batched_base_policy():
    with pytest.raises(ConfigError, match=r"agents.residual_vec_env\(scenario, num_envs, base='smo_ftc'"):
        swarm_env.vec_env(num_envs=2, action_mode="residual")
    with pytest.raises(ConfigError, match="base_policy is only used with action_mode='residual'"):
        swarm_env.vec_env(num_envs=2, base_policy=lambda v: agents.make("pid", v))
    other = swarm_env.vec_env("nominal", num_envs=3)
    with pytest.raises(ConfigError, match="built for 6 slots, this env has 4"):
        swarm_env.vec_env("nominal", num_envs=2, action_mode="residual", base_policy=agents.make("pid", other))
    with pytest.raises(ConfigError, match="act_array"):
        swarm_env.vec_env("nominal", num_envs=2, action_mode="residual", base_policy=lambda v: object())


def test_timeouts_autoreset_and_terminal_observation():
    v = swarm_env.vec_env("nominal", num_envs=2, max_cycles=5)
    v.seed(0)
    first = v.reset()
    for _ in range(4):
        _, _, done, infos = v.step(_hover_actions(4))
        assert not done.any()
    obs, _, done, infos = v.step(_hover_actions(4))
    assert done.all()
    for i in range(4):
        assert infos[i]["TimeLimit.truncated"] is True and infos[i]["episode_steps"] == 5
        assert infos[i]["terminal_observation"].shape == (OBS_DIM,)
        assert not np.array_equal(infos[i]["terminal_observation"], obs[i])
    # auto-reset: the returned observation is the new episode's first one (near the start of the first episode)
    leader = OBS_LAYOUT["leader_position"]
    assert np.allclose(obs[:, leader], first[:, leader], atol=1e-6)  # leader message at t = 0 again
    _, _, done, _ = v.step(_hover_actions(4))
    assert not done.any()


def _episode_ends(v, steps: int):
    """(step, slot, episode_steps, truncated) of every done over ``steps`` hover steps of ``v``."""
    ends = []
    for k in range(1, steps + 1):
        _, _, done, infos = v.step(_hover_actions(v.num_envs))
        ends += [(k, i, infos[i]["episode_steps"], infos[i]["TimeLimit.truncated"]) for i in np.flatnonzero(done)]
    return ends


def test_staggered_resets_spread_the_first_episodes_then_run_full_length():
    T, E = 20, 16
    v = swarm_env.vec_env("nominal", num_envs=E, max_cycles=T, stagger_resets=True)
    v.seed(3)
    first = v.reset()
    ends = _episode_ends(v, 2 * T)
    per_env = {}
    for k, i, n, trunc in ends:
        assert trunc is True  # a time-out, not a crash
        per_env.setdefault(i // 2, []).append((k, n))
    lengths = np.array([per_env[e][0][0] for e in range(E)])
    assert lengths.min() >= 1 and lengths.max() <= T and len(set(lengths.tolist())) >= 8  # spread over [1, T]
    for e in range(E):  # both followers end together; the first episode's length is exact, the next is whole
        k1 = per_env[e][0][0]
        assert per_env[e] == [(k1, k1), (k1, k1), (k1 + T, T), (k1 + T, T)]
    # the same seed draws the same lengths; the staggering changes nothing else of the first step
    w = swarm_env.vec_env("nominal", num_envs=E, max_cycles=T, stagger_resets=True)
    w.seed(3)
    w.reset()
    assert [x[:3] for x in _episode_ends(w, 2 * T)] == [x[:3] for x in ends]
    plain = swarm_env.vec_env("nominal", num_envs=E, max_cycles=T)
    plain.seed(3)
    np.testing.assert_array_equal(plain.reset(), first)
    assert {k for k, *_ in _episode_ends(plain, 2 * T)} == {T, 2 * T}  # unstaggered: all envs together
    with pytest.raises(ConfigError, match="stagger_resets"):
        swarm_env.vec_env("nominal", stagger_resets="yes")


def test_crash_then_frozen_slot_until_env_reset():
    v = swarm_env.vec_env("random_faults", num_envs=2, max_cycles=60)
    v.seed(1)
    v.reset()
    u = _hover_actions(4)
    u[0] = -1.0  # env 0, follower 0: motors off -> falls and crashes
    crashed_at = None
    for t in range(60):
        obs, rew, done, infos = v.step(u)
        if done[0]:
            crashed_at = t
            assert infos[0]["TimeLimit.truncated"] is False
            term = infos[0]["terminal_observation"]
            assert np.array_equal(obs[0], term) and rew[0] < -1.0  # crash penalty
            break
    assert crashed_at is not None
    for t in range(crashed_at + 1, 59):
        u[0] = np.random.default_rng(t).uniform(-1, 1, 4)  # ignored
        obs, rew, done, infos = v.step(u)
        assert infos[0]["frozen"] and rew[0] == 0.0 and not done[0] and np.array_equal(obs[0], term)
        assert not infos[1].get("frozen", False) and not done[1]
    obs, rew, done, infos = v.step(u)  # step 60: the other slots time out, env 0 resets
    assert done.tolist() == [False, True, True, True]
    assert infos[0]["frozen"] and rew[0] == 0.0 and "terminal_observation" not in infos[0]
    assert not np.array_equal(obs[0], term)
    obs, rew, done, infos = v.step(_hover_actions(4))  # the slot continues in the new episode
    assert "frozen" not in infos[0] and rew[0] != 0.0
    assert v.in_episode.all()


def test_seed_is_deterministic_and_returns_per_env_seeds():
    def rollout(seed):
        v = swarm_env.vec_env(num_envs=3, max_cycles=20)
        assert v.seed(seed) == [seed, seed + 1, seed + 2]
        out = [v.reset()]
        rng = np.random.default_rng(0)
        for _ in range(40):
            out.append(v.step(rng.uniform(-0.2, 0.5, (6, 4)).astype(np.float32))[0])
        return np.array(out)

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # env k of a seeded vec env is parallel_env().reset(seed=s + k)
    v = swarm_env.vec_env(num_envs=3)
    v.seed(10)
    obs = v.reset()
    par = swarm_env.parallel_env()
    pobs, _ = par.reset(seed=12)
    assert np.array_equal(obs[4], pobs["uav_0"]) and np.array_equal(obs[5], pobs["uav_1"])


def test_attr_methods_wrapped_and_render():
    v = swarm_env.vec_env(num_envs=2)
    v.reset()
    assert v.get_attr("num_followers") == [2] * 4
    assert v.get_attr("num_followers", indices=[1, 3]) == [2, 2]
    v.set_attr("my_flag", 3)
    assert v.get_attr("my_flag", indices=0) == [3]
    assert v.env_method("seed", 4, indices=[0, 1]) == [[4, 5], [4, 5]]
    assert v.env_is_wrapped(VecMonitor) == [False] * 4
    img = v.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    with pytest.raises(swarm_env.errors.ArgumentError):
        v.render("human")
    v.close()


def test_works_under_sb3_wrappers():
    v = VecCheckNan(VecNormalize(VecMonitor(swarm_env.vec_env(num_envs=4, max_cycles=30))), raise_exception=True)
    v.seed(0)
    obs = v.reset()
    assert obs.shape == (8, OBS_DIM)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(80):
        obs, rew, done, infos = v.step(rng.uniform(-0.3, 0.6, (8, 4)).astype(np.float32))
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        for i in np.flatnonzero(done):
            assert "episode" in infos[i] and "terminal_observation" in infos[i]
            episodes += 1
    assert episodes >= 8
    v.close()


def test_sb3_ppo_learns_a_little():
    from stable_baselines3 import PPO

    v = VecMonitor(swarm_env.vec_env(num_envs=4, max_cycles=50))
    model = PPO("MlpPolicy", v, n_steps=64, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    v.close()


# ---------------------------------------------------------------------- Gymnasium VectorEnv
def _make_vec(n=3, **kw):
    return gymnasium.make_vec(swarm_env.SINGLE_ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def test_gymnasium_make_vec_spaces_and_shapes():
    envs = _make_vec(3)
    assert isinstance(envs.unwrapped, swarm_env.SwarmVectorEnv)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    single = swarm_env.SingleVehicleEnv()
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, OBS_DIM) and obs.dtype == np.float32 and isinstance(info, dict)
    assert obs in envs.observation_space
    obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
    assert obs in envs.observation_space
    assert rew.shape == term.shape == trunc.shape == (3,) and term.dtype == trunc.dtype == bool
    assert envs.render().ndim == 3
    envs.close()


def test_gymnasium_env0_equals_single_vehicle_env():
    envs = _make_vec(2, max_cycles=50)
    single = swarm_env.SingleVehicleEnv(max_cycles=50)
    obs, _ = envs.reset(seed=4)
    sobs, _ = single.reset(seed=4)
    assert np.array_equal(obs[0], sobs)
    for _ in range(30):
        obs, rew, term, trunc, _ = envs.step(_hover_actions(2))
        sobs, srew, sterm, strunc, _ = single.step(_hover_actions(1)[0])
        assert np.array_equal(obs[0], sobs) and rew[0] == srew and term[0] == sterm and trunc[0] == strunc


def test_gymnasium_next_step_autoreset():
    envs = _make_vec(2, max_cycles=5, faults=None)
    obs0, _ = envs.reset(seed=0)
    for _ in range(4):
        _, _, term, trunc, _ = envs.step(_hover_actions(2))
        assert not (term | trunc).any()
    last, rew, term, trunc, _ = envs.step(_hover_actions(2))
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, _ = envs.step(_hover_actions(2))  # NEXT_STEP: reset step, action ignored
    assert (rew == 0).all() and not (term | trunc).any()
    assert not np.array_equal(obs, last)
    leader = OBS_LAYOUT["leader_position"]
    assert np.allclose(obs[:, leader], obs0[:, leader], atol=1e-6)
    # a crash terminates; the next step resets that env only
    envs = _make_vec(2, max_cycles=200)
    envs.reset(seed=0)
    u = _hover_actions(2)
    u[1] = -1.0
    for _ in range(200):
        _, _, term, trunc, _ = envs.step(u)
        if term[1]:
            break
    assert term[1]
    assert not term[0] and not trunc[0]
    obs, rew, term, trunc, _ = envs.step(u)
    assert rew[1] == 0 and not term[1] and rew[0] != 0
    assert abs(obs[1, 2] - obs0[1, 2]) < 0.05  # back at the start height


def test_gymnasium_determinism_with_seeds():
    def rollout(seed):
        envs = _make_vec(3, max_cycles=20)
        envs.action_space.seed(0)
        out = [envs.reset(seed=seed)[0]]
        for _ in range(45):
            out.append(envs.step(envs.action_space.sample())[0])
        return np.array(out)

    a, b, c = rollout(1), rollout(1), rollout(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    envs = _make_vec(2)
    o1, _ = envs.reset(seed=[3, 9])
    o2, _ = _make_vec(2).reset(seed=3)
    assert np.array_equal(o1[0], o2[0]) and not np.array_equal(o1[1], o2[1])


# ---------------------------------------------------------------------- ignored actions, factories, deprecations
def test_nan_action_of_a_frozen_slot_is_ignored_and_of_a_live_slot_raises():
    v = swarm_env.vec_env("nominal", num_envs=2, max_cycles=200)
    twin = swarm_env.vec_env("nominal", num_envs=2, max_cycles=200)
    for venv in (v, twin):
        venv.seed(2)
        venv.reset()
    u = _hover_actions(4)
    u[1] = -1.0  # env 0, follower 1 falls
    for _ in range(200):
        _, _, done, _ = v.step(u)
        twin.step(u)
        if done[1]:
            break
    assert done[1] and not v.in_episode[1]
    bad = u.copy()
    bad[1] = [np.nan, np.inf, -np.inf, np.nan]  # the frozen slot's action: ignored, as documented
    for _ in range(5):
        obs, rew, done, infos = v.step(bad)
        tobs, trew, _, _ = twin.step(u)
        assert infos[1]["frozen"] and rew[1] == 0.0
        np.testing.assert_array_equal(obs, tobs)
        np.testing.assert_array_equal(rew, trew)
    bad[2, 3] = np.nan  # a live slot's NaN still raises, naming the slot
    with pytest.raises(ActionError, match=r"action of slot 2 contains a non-finite value \[.*nan\]"):
        v.step(bad)


def test_gymnasium_nan_action_of_a_resetting_env_is_ignored():
    envs = swarm_env.vector_env("nominal", num_envs=2, max_cycles=5, faults=None)
    envs.reset(seed=0)
    for _ in range(5):
        _, _, _, trunc, _ = envs.step(_hover_actions(2))
    assert trunc.all()
    bad = _hover_actions(2)
    bad[1] = np.nan  # NEXT_STEP: this step resets both envs and ignores their actions
    obs, rew, term, trunc, _ = envs.step(bad)
    assert np.isfinite(obs).all() and (rew == 0).all() and not (term | trunc).any()
    with pytest.raises(ActionError, match=r"action of slot 1 contains a non-finite value"):
        envs.step(bad)


def test_vector_factories_take_the_scenario_then_keywords():
    envs = swarm_env.vector_env("nominal", num_envs=3, max_cycles=20)
    assert isinstance(envs, swarm_env.SwarmVectorEnv) and envs.num_envs == 3
    made = _make_vec(3, scenario="nominal", max_cycles=20)  # the registry's vector entry point is vector_env
    np.testing.assert_array_equal(envs.reset(seed=1)[0], made.reset(seed=1)[0])
    assert gymnasium.spec(swarm_env.SINGLE_ENV_ID).vector_entry_point == "swarm_env.vector:vector_env"
    with pytest.warns(DeprecationWarning, match=r"make_vector_env\(num_envs, scenario, ...\) is now"):
        old = swarm_env.vector.make_vector_env(3, "nominal", max_cycles=20)
    np.testing.assert_array_equal(old.reset(seed=1)[0], made.reset(seed=1)[0])
    with pytest.warns(DeprecationWarning, match=r"is now swarm_env.vector_env\(scenario, \*, num_envs=...\)"):
        old = swarm_env.gym_env.vector_env(3, "nominal", max_cycles=20)
    assert isinstance(old, swarm_env.SwarmVectorEnv) and old.num_envs == 3
    with pytest.warns(DeprecationWarning, match=r"vec_env\(\): passing num_envs, action_mode positionally"):
        v = swarm_env.vec_env("nominal", 3, "motors")
    assert v.num_envs == 6
    with pytest.warns(DeprecationWarning, match=r"SwarmVecEnv\(\): passing num_envs positionally"):
        assert swarm_env.SwarmVecEnv(swarm_env.make_scenario("nominal"), 2).num_envs == 4
    with pytest.warns(DeprecationWarning, match=r"SwarmVectorEnv\(\): passing num_envs positionally"):
        assert swarm_env.SwarmVectorEnv(swarm_env.make_scenario("nominal"), 2).num_envs == 2
    with pytest.raises(TypeError, match="positional"):
        swarm_env.vector_env("nominal", 3)


def test_global_state_per_env_for_centralised_critics():
    """Row e of venv.global_state() is env e's ParallelEnv.state() of the same episode (followers' true states,
    then the leader's), in the space venv.state_space."""
    venv = swarm_env.vec_env("random_faults", num_envs=3)
    with pytest.raises(swarm_env.NotResetError):
        venv.global_state()
    venv.seed(11)
    venv.reset()
    envs = [swarm_env.parallel_env("random_faults") for _ in range(3)]
    for k, env in enumerate(envs):
        env.reset(seed=11 + k)
    rng = np.random.default_rng(0)
    for _ in range(25):
        act = rng.uniform(-0.2, 0.4, (6, 4)).astype(np.float32)
        venv.step(act)
        for k, env in enumerate(envs):
            env.step({a: act[2 * k + i] for i, a in enumerate(env.possible_agents) if a in env.agents})
    g = venv.global_state()
    assert g.shape == (3, *venv.state_space.shape) and g.dtype == np.float32
    for k, env in enumerate(envs):
        np.testing.assert_array_equal(g[k], env.state())
