"""Throughput benchmarks. Prints tables (and JSON lines with ``--json``); never run by the tests.

    python -m baselines.bench_speed                 # every section
    python -m baselines.bench_speed --only core     # the batched physics core
    python -m baselines.bench_speed --only env      # the PettingZoo env
    python -m baselines.bench_speed --only policy   # per-agent-step cost of each policy
    python -m baselines.bench_speed --only vec      # the SB3 VecEnv (1024 envs x 2) against the ParallelEnv
    python -m baselines.bench_speed --only ppo      # PPO's training samples/s beside SB3's own ceiling

Counting follows ``../shared/peerbench`` so the figures compare with PyFlyt's and VMAS's: an
agent-physics-step is one vehicle advanced by one physics substep; an agent-step one vehicle advanced
by one control step. Each measurement warms up (numba compilation, caches), then runs for at least
``--seconds`` of wall time; the median of ``--repeats`` runs is reported.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numba
import numpy as np

from ._cli import output_file, positive_float, positive_int


def _timed(fn: Callable[[], int], seconds: float, repeats: int) -> float:
    """Median over ``repeats`` of (work units / wall second); ``fn`` does some work and returns its units.
    Warms up (numba compilation, caches) for ``min(0.5 s, seconds)`` first."""
    warmup = min(0.5, seconds)
    fn()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < warmup:
        fn()
    rates = []
    for _ in range(repeats):
        units = 0
        t0 = time.perf_counter()
        while True:
            units += fn()
            el = time.perf_counter() - t0
            if el >= seconds:
                break
        rates.append(units / el)
    return statistics.median(rates)


def bench_core(seconds: float, repeats: int, emit) -> None:
    from swarm_env import FaultSpec, SensorNoise, SimConfig, SwarmSim, Turbulence
    from swarm_env.battery import Battery
    from swarm_env.formation import Formation

    print("\n== batched physics core: SwarmSim.step, RK4 500 Hz physics / 50 Hz control (10 substeps) ==")
    print("   17 states/vehicle (quaternion, rotor speeds with rotor inertia), a fault on every vehicle (the kernel's")
    print("   cost does not depend on onset), rotor aerodynamics, ground effect per RK4 stage, downwash per rotor,")
    print("   mean wind + MIL-F-8785C Dryden turbulence; 'full' adds the battery and the measurement chain (motion")
    print("   capture with 1 step latency and 2 % dropouts, IMU and accelerometer noise).")
    print("   Episodes of 100 control steps with hover commands; reset time included.")
    print(
        f"{'vehicles':>9} {'envs x followers':>17} {'threads':>7} {'physics: agent-physics-steps/s':>31}"
        f" {'full: agent-physics-steps/s':>28} {'full control step':>18}"
    )
    cores = numba.config.NUMBA_NUM_THREADS
    for vehicles, (E, N) in ((1, (1, 1)), (16, (4, 4)), (256, (64, 4)), (4096, (1024, 4))):
        specs = tuple(
            FaultSpec(vehicle=v, motor=v % 4, kind="loss_of_effectiveness", onset_s=1.5, magnitude=0.95)
            for v in range(N)
        )
        base = SimConfig(
            num_followers=N,
            faults=specs,
            wind=(0.3, 0.1, 0.0),
            turbulence=Turbulence(sigma=0.2),
            formation=Formation(shape="grid", spacing=0.6),
        )
        for threads in sorted({1, cores}):
            numba.set_num_threads(threads)
            rates = {}
            full = base.replace(
                sensor_noise=SensorNoise(mocap_latency_steps=1, mocap_dropout_prob=0.02), battery=Battery()
            )
            for label, cfg in (("physics", base), ("full", full)):
                sim = SwarmSim(cfg, num_envs=E, threads=threads)
                sim.reset(seed=0)
                cmd = np.full((E, N, 4), sim.params.hover_thrust)
                count = [0]

                def work(sim=sim, cmd=cmd, count=count, E=E, N=N) -> int:
                    sim.step(cmd)
                    count[0] += 1
                    if count[0] % 100 == 0:
                        sim.reset()
                    return E * N * sim.substeps

                rates[label] = _timed(work, seconds, repeats)
            step_us = E * N * 10 / rates["full"] * 1e6
            print(
                f"{vehicles:>9} {f'{E} x {N}':>17} {threads:>7} {rates['physics']:>31,.0f} {rates['full']:>28,.0f}"
                f" {step_us:>15.1f} us"
            )
            emit(
                dict(
                    bench="core",
                    vehicles=vehicles,
                    envs=E,
                    followers=N,
                    threads=threads,
                    physics_agent_physics_steps_per_s=rates["physics"],
                    full_agent_physics_steps_per_s=rates["full"],
                    full_control_step_us=step_us,
                )
            )
    numba.set_num_threads(cores)
    # the 3-vehicle control step the env uses: 1 env, 3 followers
    cfg = SimConfig(num_followers=3, wind=(0.3, 0.0, 0.0), turbulence=True, sensor_noise=True)
    sim = SwarmSim(cfg, num_envs=1)
    sim.reset(seed=0)
    cmd = np.full((1, 3, 4), sim.params.hover_thrust)
    n = [0]

    def one() -> int:
        sim.step(cmd)
        n[0] += 1
        if n[0] % 100 == 0:
            sim.reset()
        return 1

    rate = _timed(one, seconds, repeats)
    print(f"3-vehicle control step (1 env x 3 followers, 10 substeps, everything on): {1e6 / rate:.1f} us")
    emit(dict(bench="core_3_vehicle_step", control_step_us=1e6 / rate))


def _parallel_env_rates(env, seconds: float, repeats: int) -> tuple[float, float]:
    """(env-steps/s, agent-steps/s) of a ParallelEnv under uniform random actions, reset when no agent is left."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    counts = [0, 0]  # env-steps, agent-steps

    def work() -> int:
        if not env.agents:
            env.reset()
        u = rng.uniform(-1.0, 1.0, (len(env.agents), 4)).astype(np.float32)
        counts[0] += 1
        counts[1] += len(env.agents)
        env.step(dict(zip(env.agents, u, strict=True)))
        return 1

    rate = _timed(work, seconds, repeats)
    return rate, rate * counts[1] / counts[0]  # live agents per env-step (random actions crash within ~1 s)


def bench_env(seconds: float, repeats: int, emit) -> None:
    import swarm_env

    print("\n== PettingZoo ParallelEnv: swarm_env.parallel_env('random_faults'), uniform random actions ==")
    print("   50 Hz control / 500 Hz physics, faults, turbulence, sensor noise, parameter uncertainty; actions drawn")
    print("   with a numpy Generator as in ../shared/peerbench; the env is reset when no agent is left (included)")
    print(f"{'followers':>9} {'env-steps/s':>12} {'agent-steps/s':>14} {'us/env-step':>12}")
    for n in (2, 16):
        # the default 4 m arena holds the vee of 2 followers; 16 need a larger one to start inside it
        env = swarm_env.parallel_env("random_faults", num_followers=n, limits=swarm_env.Limits(arena_half_size=8.0))
        rate, agent_rate = _parallel_env_rates(env, seconds, repeats)
        print(f"{n:>9} {rate:>12,.0f} {agent_rate:>14,.0f} {1e6 / rate:>12.1f}")
        emit(dict(bench="env", followers=n, env_steps_per_s=rate, agent_steps_per_s=agent_rate))


def bench_policy(seconds: float, repeats: int, emit) -> None:
    import agents
    import swarm_env
    from agents.quad_observer import QuadReducedOrderSMO

    print("\n== policies: policy.act() per agent-step (recorded observations of paper_dual_fault / large_swarm) ==")
    print(f"{'policy':>20} {'2 followers [us]':>17} {'16 followers [us]':>18}")
    recorded = {}
    for n, scenario in ((2, "paper_dual_fault"), (16, "large_swarm")):
        env = swarm_env.parallel_env(scenario)
        pid = agents.make("pid", env)
        obs, infos = env.reset(seed=0)
        frames = []
        for _ in range(200):
            frames.append((obs, infos))
            obs, _, _, _, infos = env.step(pid.act(obs))
        recorded[n] = (env, frames)
    names = list(agents.CLASSICAL)
    for name in ("ppo", "ppo_residual"):  # the shipped learned models, where present
        try:
            agents.make(name, recorded[2][0])
            names.append(name)
        except swarm_env.ConfigError:
            print(f"{name:>20} (no shipped model)")
    for name in names:
        cost = {}
        for n, (env, frames) in recorded.items():
            pol = agents.make(name, env)
            pol.reset()
            i = [0]

            def work(pol=pol, frames=frames, i=i, n=n) -> int:
                o, inf = frames[i[0] % len(frames)]
                pol.act(o, inf)
                i[0] += 1
                return n

            cost[n] = 1e6 / _timed(work, seconds / 2, repeats)
        print(f"{name:>20} {cost[2]:>17.1f} {cost[16]:>18.1f}")
        emit(dict(bench="policy", policy=name, us_per_agent_step_2=cost[2], us_per_agent_step_16=cost[16]))
    # the observer alone, one update per agent
    print("observer update alone (SMO step, reconstruction, detection), per agent:")
    env, frames = recorded[16]
    p = env.params
    for batch in (2, 64, 1024):
        ob = QuadReducedOrderSMO(p, env.sim.control_dt)
        ob.reset(batch)
        idx = np.arange(batch)
        y = np.tile(np.stack(list(frames[50][0].values()))[:, :12], (batch // 16 + 1, 1))[:batch]
        u = np.full((batch, 4), p.hover_thrust)

        def work(ob=ob, idx=idx, y=y, u=u, batch=batch) -> int:
            ob.update(idx, y, u)
            return batch

        us = 1e6 / _timed(work, seconds / 2, repeats)
        print(f"  batch {batch:>4}: {us:6.2f} us per agent")
        emit(dict(bench="observer", batch=batch, us_per_agent=us))


def bench_vec(seconds: float, repeats: int, emit) -> None:
    import swarm_env

    E, N = 1024, 2
    print(
        f"\n== SB3 VecEnv: swarm_env.vec_env('random_faults', num_envs={E}) ({E} envs x {N} followers = "
        f"{E * N} slots) vs the ParallelEnv =="
    )
    print("   uniform random actions (numpy Generator, as the env section); auto-resets included (random actions crash")
    print("   within ~1 s, so SwarmSim.reset of the ended envs is part of every step). agent-steps count the slots")
    print("   in an episode (frozen slots of crashed followers excluded); slot-steps count all E x N slots.")
    vec = swarm_env.vec_env("random_faults", num_envs=E)
    vec.seed(0)
    vec.reset()
    rng = np.random.default_rng(0)
    vcounts = [0, 0, 0]  # slot-steps, agent-steps, env resets

    def vwork(vec=vec, rng=rng, vcounts=vcounts) -> int:
        u = rng.uniform(-1.0, 1.0, (E * N, 4)).astype(np.float32)
        active = int(vec.in_episode.sum())
        vec.step_async(u)
        vec.step_wait()
        vcounts[0] += E * N
        vcounts[1] += active
        vcounts[2] += int((vec.task.t == 0).sum())
        return 1

    vrate = _timed(vwork, seconds, repeats)
    v_agent = vrate * vcounts[1] / vcounts[0] * E * N
    v_slot = vrate * E * N
    prate, p_agent = _parallel_env_rates(swarm_env.parallel_env("random_faults", num_followers=N), seconds, repeats)
    # mostly the step path: open-loop hover actions with small noise crash far less often (few auto-resets)
    hvec = swarm_env.vec_env("random_faults", num_envs=E)
    hvec.seed(0)
    hvec.reset()
    hover = 2 * hvec.params.hover_thrust / hvec.params.max_thrust - 1
    hcount = [0, 0, 0]  # steps, agent-steps, env resets

    def hwork(hvec=hvec, rng=rng, hcount=hcount) -> int:
        u = (hover + rng.normal(0.0, 0.01, (E * N, 4))).astype(np.float32)
        active = int(hvec.in_episode.sum())
        hvec.step(u)
        hcount[0] += 1
        hcount[1] += active
        hcount[2] += int((hvec.task.t == 0).sum())
        return 1

    hsteps = _timed(hwork, seconds, repeats)
    hrate = hsteps * hcount[1] / hcount[0]
    print(f"{'face':>34} {'agent-steps/s':>14} {'slot-steps/s':>13} {'us/step':>9} {'env resets/step':>16}")
    print(
        f"{f'vec_env {E} x {N}, random actions':>34} {v_agent:>14,.0f} {v_slot:>13,.0f} {1e6 / vrate:>9.1f}"
        f" {vcounts[2] / (vcounts[0] / (E * N)):>16.1f}"
    )
    print(
        f"{f'vec_env {E} x {N}, hover + noise':>34} {hrate:>14,.0f} {hsteps * E * N:>13,.0f} {1e6 / hsteps:>9.1f}"
        f" {hcount[2] / hcount[0]:>16.1f}"
    )
    print(f"{f'parallel_env {N} followers, random':>34} {p_agent:>14,.0f} {'':>13} {1e6 / prate:>9.1f}")
    print(f"ratio vec_env / parallel_env (agent-steps/s, random actions): {v_agent / p_agent:.1f}x")
    # residual RL: the batched smo_ftc acts on all 2048 slots every step (act_array), the action corrects it
    import agents

    rvec = agents.residual_vec_env("random_faults", num_envs=E, base="smo_ftc")
    rvec.seed(0)
    rvec.reset()
    rcount = [0, 0]

    def rwork(rvec=rvec, rng=rng, rcount=rcount) -> int:
        u = rng.uniform(-0.1, 0.1, (E * N, 4)).astype(np.float32)
        rcount[1] += int(rvec.in_episode.sum())
        rvec.step(u)
        rcount[0] += 1
        return 1

    rsteps = _timed(rwork, seconds, repeats)
    rrate = rsteps * rcount[1] / rcount[0]
    label = f"residual vec_env {E} x {N} (smo_ftc)"
    print(f"{label:>34} {rrate:>14,.0f} {rsteps * E * N:>13,.0f} {1e6 / rsteps:>9.1f}")
    obs = rvec.reset()
    pol = agents.make("smo_ftc", rvec)
    psteps = _timed(lambda: (pol.act_array(obs), 1)[1], seconds / 2, repeats)
    print(f"smo_ftc act_array over {E * N} slots: {1e6 / psteps:.0f} us/call, {psteps * E * N:,.0f} agent-steps/s")
    emit(
        dict(
            bench="vec",
            envs=E,
            followers=N,
            vec_agent_steps_per_s=v_agent,
            vec_slot_steps_per_s=v_slot,
            vec_hover_agent_steps_per_s=hrate,
            parallel_agent_steps_per_s=p_agent,
            ratio=v_agent / p_agent,
            residual_agent_steps_per_s=rrate,
            smo_ftc_act_array_agent_steps_per_s=psteps * E * N,
        )
    )


def _zero_cost_vec_env(observation_space, action_space, num_envs: int):
    """An SB3 VecEnv that costs nothing: zero observations, zero rewards, no episode end (SB3's ceiling)."""
    from stable_baselines3.common.vec_env import VecEnv

    class ZeroCost(VecEnv):
        def __init__(self) -> None:
            super().__init__(num_envs, observation_space, action_space)
            self._obs = np.zeros((num_envs, *observation_space.shape), np.float32)
            self._rew, self._done = np.zeros(num_envs, np.float32), np.zeros(num_envs, bool)
            self._infos = [{} for _ in range(num_envs)]

        def reset(self):
            return self._obs.copy()

        def step_async(self, actions) -> None:
            pass

        def step_wait(self):
            return self._obs.copy(), self._rew.copy(), self._done.copy(), [{} for _ in self._infos]

        def close(self) -> None:
            pass

        def get_attr(self, attr_name, indices=None):
            return [None] * num_envs

        def set_attr(self, attr_name, value, indices=None) -> None:
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * num_envs

    return ZeroCost()


def bench_ppo(seconds: float, repeats: int, emit) -> None:
    """PPO's end-to-end training throughput on the training stack of ``baselines.train`` (the vec env of
    ``random_faults`` with its inputs wrapper, VecMonitor and VecNormalize; ``train.toml``'s PPO hyperparameters)
    beside SB3's own ceiling: the same PPO over a VecEnv that costs nothing."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    import swarm_env
    from agents.inputs import InputSpec

    from .train import _features_wrapper
    from .train_config import DEFAULT_CONFIG, load_config

    CONFIGS = DEFAULT_CONFIG.parent

    cfg = load_config(None)
    hyper = dict(cfg["ppo"])
    E, N = 1024, 2
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    spec = InputSpec.of(cfg["features"])
    print(
        f"\n== PPO training throughput: train.toml's PPO ({hyper['n_steps']} steps x {E * N} slots per rollout, "
        f"{hyper['n_epochs']} epochs, minibatch {hyper['batch_size']}, MLP {hyper['policy_kwargs']['net_arch']}), "
        f"1 torch thread =="
    )
    print("   samples/s of model.learn over whole rollouts+updates (the first one, compilation and warm-up, excluded);")
    print("   the ceiling is the same PPO over a zero-cost VecEnv of the same spaces (SB3's own overheads, torch)")
    rollout = hyper["n_steps"] * E * N
    rates = {}
    shipped = InputSpec.of(load_config(CONFIGS / "ppo_generalist.toml")["features"])
    try:
        envs = {}
        for label, inputs in ((f"inputs {spec.version}", spec), (f"shipped ppo's inputs {shipped.version}", shipped)):
            venv = swarm_env.vec_env("random_faults", num_envs=E, stagger_resets=True, split="train")
            wrapped = _features_wrapper()(VecMonitor(venv), inputs)
            envs[f"swarm_env vec_env, {label}"] = VecNormalize(wrapped, gamma=cfg["normalize"]["gamma"])
        first = next(iter(envs.values()))
        envs["zero-cost VecEnv (SB3 ceiling)"] = _zero_cost_vec_env(first.observation_space, first.action_space, E * N)
        for name, env in envs.items():
            model = PPO("MlpPolicy", env, seed=0, verbose=0, device="cpu", **hyper)
            model.learn(total_timesteps=rollout, reset_num_timesteps=True)  # warm-up: one rollout and update

            def work(model=model) -> int:
                model.learn(total_timesteps=rollout, reset_num_timesteps=False)
                return rollout

            rates[name] = _timed(work, seconds, repeats)
    finally:
        torch.set_num_threads(threads)
    ceil = rates.pop("zero-cost VecEnv (SB3 ceiling)")
    print(f"{'VecEnv':>46} {'samples/s':>12} {'of ceiling':>11}")
    for name, r in rates.items():
        print(f"{name:>46} {r:>12,.0f} {r / ceil:>11.0%}")
        emit(dict(bench="ppo", env=name, slots=E * N, samples_per_s=r, ceiling_samples_per_s=ceil))
    print(f"{'zero-cost VecEnv (SB3 ceiling)':>46} {ceil:>12,.0f}")


SECTIONS = {"core": bench_core, "env": bench_env, "policy": bench_policy, "vec": bench_vec, "ppo": bench_ppo}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    ap.add_argument("--seconds", type=positive_float, default=2.0, help="timed wall time per measurement (s)")
    ap.add_argument("--repeats", type=positive_int, default=3, help="repetitions; the median is reported")
    ap.add_argument("--json", type=output_file, default=None, help="append one JSON line per measurement to this file")
    args = ap.parse_args(argv)

    def emit(record: dict) -> None:
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(record) + "\n")

    print(f"numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads available")
    for name in args.only or list(SECTIONS):
        SECTIONS[name](args.seconds, args.repeats, emit)


if __name__ == "__main__":
    main()
