"""The policies' batched core (``act_array``, ``reset(slots=)``, SB3 ``predict``) and residual RL on the vector
faces: the same numbers as the ParallelEnv's dict interface, slot for slot."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecMonitor

import agents
import swarm_env
from swarm_env import ConfigError

KW = dict(num_followers=2, max_cycles=300)


@pytest.mark.parametrize("name", agents.CLASSICAL)
def test_act_array_on_a_vec_env_equals_act_on_each_parallel_env(name):
    """E envs in one vec env, one policy over all E x N slots == E ParallelEnvs, one policy each (dict interface),
    on faulty, noisy, uncertain episodes: identical actions and observations, bit for bit."""
    E, N = 3, 2
    vec = swarm_env.vec_env("random_faults", num_envs=E, **KW)
    batched = agents.make(name, vec)
    assert batched.num_slots == E * N
    pars = [swarm_env.parallel_env("random_faults", **KW) for _ in range(E)]
    singles = [agents.make(name, p) for p in pars]
    vec.seed(11)
    vobs = vec.reset()
    obs, infos = zip(*(p.reset(seed=11 + e) for e, p in enumerate(pars)), strict=True)
    obs, infos = list(obs), list(infos)
    for _ in range(200):
        truth = None
        if batched.privileged:
            f = vec.sim.fault_state()
            truth = {k: f[k].reshape(-1, 4) for k in ("effectiveness", "bias")}
        va = batched.act_array(vobs, truth=truth)
        assert va.shape == (E * N, 4) and va.dtype == np.float32
        for e, (p, pol) in enumerate(zip(pars, singles, strict=True)):
            if not p.agents:
                continue
            act = pol.act(obs[e], infos[e])
            for a, u in act.items():
                assert np.array_equal(u, va[e * N + p.agent_name_mapping[a]]), (name, a)
            obs[e], _, _, _, infos[e] = p.step(act)
        vobs, _, dones, _ = vec.step(va)
        for e, p in enumerate(pars):
            for a in p.agents:
                assert np.array_equal(vobs[e * N + p.agent_name_mapping[a]], obs[e][a])
        if dones.any():
            break


def test_reset_slots_restores_a_fresh_state_and_leaves_the_others():
    vec = swarm_env.vec_env("paper_single_fault", num_envs=3, **KW)
    vec.seed(0)
    obs = vec.reset()
    pol = agents.make("smo_ftc", vec)
    for _ in range(60):
        obs, *_ = vec.step(pol.act_array(obs))
    twin = agents.make("smo_ftc", vec)  # same history for slots 0, 1, 4, 5, fresh for 2, 3
    twin.reset()
    ref = agents.make("smo_ftc", vec)
    ref.reset()
    vec.seed(0)
    obs = vec.reset()
    for _ in range(60):
        a = ref.act_array(obs)
        twin.act_array(obs)
        obs, *_ = vec.step(a)
    ref.reset(slots=[2, 3])
    fresh = agents.make("smo_ftc", vec)
    out_ref = ref.act_array(obs)
    out_fresh = fresh.act_array(obs)
    out_twin = twin.act_array(obs)
    assert np.array_equal(out_ref[2:4], out_fresh[2:4])
    assert np.array_equal(out_ref[[0, 1, 4, 5]], out_twin[[0, 1, 4, 5]])
    assert not np.array_equal(out_fresh[[0, 1]], out_twin[[0, 1]])  # the state matters, so the test can fail
    with pytest.raises(ConfigError, match=r"slots must be integers in 0..5"):
        ref.reset(slots=[6])
    with pytest.raises(ConfigError, match=rf"observations must be a real array \(k, {swarm_env.OBS_DIM}\)"):
        ref.act_array(obs[:, :10])
    with pytest.raises(ConfigError, match=r"5 observation rows for 6 slots"):
        ref.act_array(obs[:5])


class _MotorsOff:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full((obs.shape[0], 4), -1.0, np.float32), None


def test_predict_lets_sb3_evaluate_policy_score_a_reference_policy():
    vec = VecMonitor(swarm_env.vec_env("nominal", num_envs=2, max_cycles=100))
    vec.seed(0)
    pol = agents.make("smo_ftc", vec)  # built through the wrapper (VecEnv.unwrapped)
    returns, lengths = evaluate_policy(pol, vec, n_eval_episodes=4, return_episode_rewards=True)
    assert lengths == [100] * 4 and min(returns) > 50  # flying the formation earns up to 1 per step
    off, off_lengths = evaluate_policy(_MotorsOff(), vec, n_eval_episodes=4, return_episode_rewards=True)
    assert max(off) < 0 and max(off_lengths) < 100  # motors off: a crash, the crash penalty


def test_residual_vec_env_equals_residual_parallel_env_over_a_faulty_episode():
    par = agents.residual_env("random_faults", num_followers=2)
    vec = agents.residual_vec_env("random_faults", num_envs=1, num_followers=2)
    assert isinstance(vec.base_policy, agents.SMOFTC) and vec.base_policy.num_slots == 2
    rng = np.random.default_rng(0)
    obs, _ = par.reset(seed=3)
    vec.seed(3)
    vobs = vec.reset()
    steps = 0
    while par.agents and steps < 1000:
        u = rng.uniform(-0.3, 0.3, (2, 4)).astype(np.float32)
        live = list(par.agents)
        obs, rew, term, trunc, infos = par.step({a: u[par.agent_name_mapping[a]] for a in live})
        vobs, vrew, vdone, _ = vec.step(u)
        for a in live:
            i = par.agent_name_mapping[a]
            assert vrew[i] == rew[a]
            assert bool(vdone[i]) == (term[a] or trunc[a])
            if not vdone[i]:
                assert np.array_equal(vobs[i], obs[a])
        steps += 1
    assert steps == 1000


def test_residual_vec_env_zero_action_flies_the_base_policy_and_resets_it_with_its_env():
    vec = agents.residual_vec_env("paper_single_fault", num_envs=2, base="smo_ftc", max_cycles=150)
    ref_env = swarm_env.vec_env("paper_single_fault", num_envs=2, max_cycles=150)
    ref = agents.make("smo_ftc", ref_env)
    vec.seed(4)
    ref_env.seed(4)
    o1, o2 = vec.reset(), ref_env.reset()
    zero = np.zeros((4, 4), np.float32)
    for k in range(400):  # two auto-resets: the base policy's slots are reset with their env
        assert np.array_equal(o1, o2), k
        starts = None
        o1, r1, d1, _ = vec.step(zero)
        a2, _ = ref.predict(o2, episode_start=starts)
        o2, r2, d2, _ = ref_env.step(a2)
        assert np.array_equal(d1, d2) and np.array_equal(r1, r2)
        if d2.any():
            ref.reset(slots=np.flatnonzero(d2))


def test_gymnasium_vector_env_residual_mode():
    envs = gymnasium.make_vec(
        "swarm_env/SingleFollower-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        scenario="nominal",
        action_mode="residual",
        base_policy=lambda v: agents.make("smo_ftc", v),
    )
    obs, _ = envs.reset(seed=0)
    total = np.zeros(3)
    for _ in range(100):
        obs, rew, term, trunc, _ = envs.step(np.zeros((3, 4), np.float32))
        total += rew
        assert not term.any()
    assert (total > 50).all()  # the reference policy holds the slot: near the maximum reward of 1 per step


@pytest.mark.parametrize("name", agents.CLASSICAL)
def test_slot_state_lists_every_per_slot_array(name):
    """reset(slots=) restores exactly the arrays named in slot_state: every array with one row per slot (7 slots,
    a size no constant matrix of the policies has) must be listed, or a partial reset would miss it."""
    vec = swarm_env.vec_env("nominal", num_envs=7, num_followers=1)
    pol = agents.make(name, vec)
    for holder in (pol, *pol._components()):
        per_slot = {k for k, v in vars(holder).items() if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == 7}
        per_slot -= {"_all_slots", "_ground_slot"}  # constants: the slots, which are ground robots
        assert per_slot == set(holder.slot_state), (type(holder).__name__, per_slot ^ set(holder.slot_state))


def test_big_batches_run_the_per_slot_kernels_in_chunks_with_the_same_result(monkeypatch):
    """>= THREADED_MIN_SLOTS slots: the observer and inner-loop kernels run over chunks of rows on the worker pool;
    the episode (observations, estimates, fault kinds) is the one-call run's, bit for bit."""
    import agents.base

    def run():
        vec = agents.residual_vec_env("severe_faults", num_envs=300, base="smo_ftc")
        pol = vec.base_policy
        vec.seed(3)
        vec.reset()
        rng = np.random.default_rng(0)
        out = []
        for _ in range(400):  # 8 s: onsets of severe_faults start at 5 s, so detection and compensation too
            obs, *_ = vec.step(rng.uniform(-0.05, 0.05, (vec.num_envs, 4)).astype(np.float32))
            out.append((obs, pol.lam_hat.copy(), pol.observer.kind.copy()))
        return pol, out

    chunked, a = run()
    assert chunked.threaded and chunked.observer.threaded
    assert a[-1][2].any()  # some motors are flagged by then
    monkeypatch.setattr(agents.base, "THREADED_MIN_SLOTS", 10**9)
    whole, b = run()
    assert not whole.threaded
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


def test_learned_policies_act_on_their_own_torch_threads_and_restore_the_callers():
    """A shipped policy runs its network on ``INFERENCE_THREADS`` (1) torch threads and gives the caller's setting
    back after each call; ``torch_threads=None`` leaves the caller's; a bad value is refused by name."""
    import torch

    from agents.learned import INFERENCE_THREADS

    env = swarm_env.parallel_env("nominal")
    obs, _ = env.reset(seed=0)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        for name, threads, inside in (("ppo", INFERENCE_THREADS, 1), ("ppo_residual", None, 2)):
            pol = agents.make(name, env, torch_threads=threads)
            net = (pol.learned if hasattr(pol, "learned") else pol).network
            seen = []

            def spy(x, _predict=net.predict, _seen=seen, **kw):
                _seen.append(torch.get_num_threads())
                return _predict(x, **kw)

            net.predict = spy
            pol.act(obs)
            assert seen == [inside] and torch.get_num_threads() == 2
        with pytest.raises(ConfigError, match="torch_threads must be an integer >= 1 or None, got 0"):
            agents.make("ppo", env, torch_threads=0)
    finally:
        torch.set_num_threads(before)
