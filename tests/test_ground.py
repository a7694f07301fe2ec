"""The Qbot 2 ground-robot follower (swarm_env.ground, agents.ground): the unicycle kernel against Eq. 18 and the
first-order wheels, the base's limits, wheel faults, the mixed formation's env faces and the paper's PI law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import agents
import swarm_env
from agents.ground import GroundFormationGains, poles
from swarm_env.config import SimConfig
from swarm_env.core import SwarmSim
from swarm_env.errors import ActionError, ConfigError
from swarm_env.fault_arrays import FAULT_UNIFORMS, draw_faults
from swarm_env.faults import KIND_CODE, NONE, FaultProcess, FaultSpec
from swarm_env.ground import QbotParams
from swarm_env.params import S_P, S_Q, S_QW, S_QZ, S_R, S_ROTOR, S_U, S_X, S_Y, S_Z
from swarm_env.task import ground_obs_names

# collisions off: the kernel tests drive the robot in circles around the waiting leader
MIXED = dict(num_followers=2, followers=("qball", "qbot"), faults=None, limits={"collision_distance": 0.0})


def _sim(faults=None, **kw) -> SwarmSim:
    sim = SwarmSim(SimConfig(**{**MIXED, "faults": faults, **kw}), num_envs=1)
    sim.reset(seed=0)
    return sim


def _drive(sim: SwarmSim, wheels, steps: int) -> None:
    cmd = np.full((1, 2, 4), sim.params.hover_thrust)
    cmd[0, 1] = (*wheels, 0.0, 0.0)
    for _ in range(steps):
        sim.step(cmd)


def _yaw(s) -> float:
    return 2.0 * math.atan2(s[S_QZ], s[S_QW])


def test_unicycle_kernel_follows_eq18_and_first_order_wheels():
    q = QbotParams()
    sim = _sim()
    s0 = sim.state[0, 1].copy()
    wl, wr = 8.0, 12.0
    _drive(sim, (wl, wr), 1)  # one control step, 0.02 s: the wheels' lag from rest, exactly first order
    t = sim.control_dt
    s = sim.state[0, 1]
    lag = 1.0 - math.exp(-t / q.wheel_time_constant)
    assert s[S_ROTOR] == pytest.approx(wl * lag, rel=1e-8) and s[S_ROTOR + 1] == pytest.approx(
        wr * lag, rel=1e-8
    )  # RK4
    _drive(sim, (wl, wr), 499)  # 10 s: the wheels at their commands, Eq. 18's steady turn
    s = sim.state[0, 1]
    v = q.wheel_radius * (wl + wr) / 2
    w = q.wheel_radius * (wr - wl) / q.wheel_base
    assert s[S_U] == pytest.approx(v, rel=1e-9) and s[S_R] == pytest.approx(w, rel=1e-9)
    # a circle of radius v / w: the distance from its centre stays v / w
    psi0 = _yaw(s0)
    centre = s0[[S_X, S_Y]] + (v / w) * np.array([-math.sin(psi0), math.cos(psi0)])
    lag_shift = q.wheel_time_constant  # the wheels' lag delays the motion by tau (an offset along the circle only)
    assert np.hypot(*(s[[S_X, S_Y]] - centre)) == pytest.approx(v / w, abs=2e-3 * lag_shift / 0.1)
    # on the ground and level throughout
    assert s[S_Z] == 0.0 and s[S_P] == 0.0 and s[S_Q] == 0.0 and sim.alive[0, 1]
    assert sim.formation_errors[0, 1, 2] == 0.0


def test_base_limits_wheel_speed_and_turn_rate():
    q = QbotParams()
    sim = _sim()
    _drive(sim, (100.0, 100.0), 200)  # far beyond the wheel limit: clipped to V_max / R each
    assert sim.state[0, 1, S_U] == pytest.approx(q.max_speed, rel=1e-9)
    sim = _sim()
    wmax = q.max_wheel_speed
    _drive(sim, (-wmax, wmax), 200)  # spin in place at full wheel speed: the firmware's turn-rate limit holds
    assert sim.state[0, 1, S_R] == pytest.approx(q.max_turn_rate, rel=1e-9)
    assert abs(sim.state[0, 1, S_U]) < 1e-12


@pytest.mark.parametrize("kind", ["loss_of_effectiveness", "stuck"])
def test_wheel_faults_act_on_the_wheel_command(kind):
    onset = 0.9  # during the first command: a stuck wheel holds it
    spec = FaultSpec(
        vehicle=1, motor="left_wheel", kind=kind, onset_s=onset, magnitude=0.5 if kind != "stuck" else None
    )
    sim = _sim(faults=(spec,))
    _drive(sim, (10.0, 10.0), 50)  # to the onset at 10 rad/s
    _drive(sim, (16.0, 16.0), 250)  # then 16 rad/s for 5 s
    wl, wr = sim.state[0, 1, S_ROTOR], sim.state[0, 1, S_ROTOR + 1]
    assert wr == pytest.approx(16.0, rel=1e-6)
    assert wl == pytest.approx(8.0 if kind == "loss_of_effectiveness" else 10.0, rel=1e-6)
    f = sim.fault_state()
    assert f["active"][0, 1, 0] and not f["active"][0, 1, 1:].any() and sim.alive[0, 1]


def test_fault_process_draws_only_wheel_faults_for_ground_robots_and_leaves_quadrotors_alone():
    proc = FaultProcess(vehicle_fault_prob=1.0, motors_per_vehicle=(1, 4), kinds=(("bias", 1.0), ("stuck", 1.0)))
    u = np.random.default_rng(0).random((400, 3, FAULT_UNIFORMS))
    mixed = draw_faults(proc, u, np.array([False, True, False]))
    quads = draw_faults(proc, u)
    for k in (0, 2):  # the quadrotors' draws are the same uniforms' as without a ground robot
        assert (mixed.code[:, k] == quads.code[:, k]).all()
    g = mixed.code[:, 1]
    assert (g[:, 2:] == NONE).all()  # two wheels
    assert set(np.unique(g[:, :2])) == {NONE, KIND_CODE["stuck"]}  # only the wheel kind of the process
    assert (mixed.failed[:, 1, :2].sum(axis=1) >= 1).all()
    # a process without a wheel kind leaves the ground robot healthy
    none = draw_faults(FaultProcess(vehicle_fault_prob=1.0, kinds=(("bias", 1.0),)), u, np.array([False, True, False]))
    assert not none.failed[:, 1].any() and none.failed[:, 0].any()


def test_config_rejects_bad_follower_types_and_motor_faults_on_a_ground_robot():
    with pytest.raises(ConfigError, match=r"followers\[1\] = 'tank' is not a follower type"):
        SimConfig(num_followers=2, followers=("qball", "tank"))
    with pytest.raises(ConfigError, match=r"followers has 1 entries for num_followers = 2"):
        SimConfig(num_followers=2, followers=("qbot",))
    with pytest.raises(ConfigError, match=r"follower 1 is a ground robot .* got motor 2, kind 'stuck'"):
        SimConfig(**{**MIXED, "faults": (FaultSpec(vehicle=1, motor="left", kind="stuck", onset_s=1.0),)})
    with pytest.raises(ConfigError, match=r"kind in \('loss_of_effectiveness', 'stuck'\), got motor 0, kind 'bias'"):
        SimConfig(**{**MIXED, "faults": (FaultSpec(vehicle=1, motor=0, kind="bias", onset_s=1.0, magnitude=1.0),)})
    with pytest.raises(ConfigError, match=r"wheel_time_constant"):
        QbotParams(wheel_time_constant=0.0)
    with pytest.raises(ConfigError, match="first follower .* is a ground robot"):
        swarm_env.vector_env("paper_single_fault", num_envs=1, followers=("qbot", "qball"))


def test_the_paper_scenarios_fly_the_papers_heterogeneous_formation():
    for name, start in (("paper_single_fault", (0.1, 1.0)), ("paper_dual_fault", (-0.5, 0.7))):
        env = swarm_env.parallel_env(name)
        assert env.possible_agents == ["uav_0", "ugv_1"]
        assert env.config.formation.start_positions[1] == start
        assert env.observation_space("ugv_1").shape == (len(ground_obs_names()),)
        assert env.action_space("ugv_1").shape == (2,) and env.action_space("uav_0").shape == (4,)
        quads = swarm_env.parallel_env(name, followers=("qball", "qball"))
        assert quads.possible_agents == ["uav_0", "uav_1"]


def test_mixed_parallel_env_passes_pettingzoos_tests():
    env = swarm_env.parallel_env("paper_single_fault", episode_seconds=4.0)
    parallel_api_test(env, num_cycles=250)
    parallel_seed_test(lambda: swarm_env.parallel_env("paper_single_fault", episode_seconds=2.0))
    api_test(swarm_env.env("paper_single_fault", episode_seconds=2.0), num_cycles=100)
    frozen = swarm_env.parallel_env("paper_single_fault", episode_seconds=2.0, crashed="freeze")
    parallel_api_test(frozen, num_cycles=150)


def test_ground_observation_and_reward_entries_match_their_definitions():
    env = swarm_env.parallel_env("paper_single_fault", sensor_noise=None)
    obs, _ = env.reset(seed=3)
    a = np.array([0.3, -0.2], dtype=np.float32)
    obs, rew, *_ = env.step({"uav_0": env.action_space("uav_0").sample() * 0 + 0.144, "ugv_1": a})
    o = dict(zip(ground_obs_names(), obs["ugv_1"], strict=True))
    s = env.sim.state[0, 1]
    assert o["x"] == pytest.approx(s[S_X], abs=1e-6) and o["y"] == pytest.approx(s[S_Y], abs=1e-6)
    assert o["psi"] == pytest.approx(_yaw(s), abs=1e-6) and o["r"] == pytest.approx(s[S_R], abs=1e-6)
    assert o["cmd_left_wheel"] == pytest.approx(0.3) and o["cmd_right_wheel"] == pytest.approx(-0.2)
    np.testing.assert_allclose(
        [o["e_f"], o["e_l"]], env.sim.formation_errors[0, 1, :2], atol=1e-6
    )  # no sensor noise, a fresh message
    w = env.config.reward_weights
    e = env.sim.formation_errors[0, 1]
    eff = np.mean(np.square(a.astype(float)))  # wheel commands as fractions of the limit (the first step from rest)
    cost = w.formation * np.hypot(e[0], e[1]) / w.formation_scale + w.effort * eff + w.effort_rate * eff
    assert rew["ugv_1"] == pytest.approx(w.alive * math.exp(-cost), rel=1e-6)
    with pytest.raises(ActionError, match=r"action of 'ugv_1' has shape \(4,\); expected \(2,\): wheel speed"):
        env.step({"uav_0": np.zeros(4), "ugv_1": np.zeros(4)})


def test_vec_env_slot_of_a_ground_robot_reads_two_action_entries_like_the_parallel_env():
    venv = swarm_env.vec_env("paper_single_fault", num_envs=2)
    assert venv.ground_slots.tolist() == [False, True, False, True]
    env = swarm_env.parallel_env("paper_single_fault")
    venv.seed(5)
    vobs = venv.reset()
    pobs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1, 1, (4, 4)).astype(np.float32)
        vobs, *_ = venv.step(act)
        pobs, *_ = env.step({"uav_0": act[0], "ugv_1": act[1, :2]})
    np.testing.assert_array_equal(vobs[0], pobs["uav_0"])
    np.testing.assert_array_equal(vobs[1][env._ground_obs], pobs["ugv_1"])


def test_pi_law_poles_are_placed_and_checked_against_the_wheels():
    g = GroundFormationGains(bandwidth=1.5, damping=0.9)
    p = np.sort_complex(poles(g))
    np.testing.assert_allclose(np.abs(p), 1.5, rtol=1e-12)
    np.testing.assert_allclose(-p.real / np.abs(p), 0.9, rtol=1e-12)
    with pytest.raises(agents.DesignError, match="too fast for the ground robot's wheels"):
        agents.make("smo_ftc", swarm_env.parallel_env("paper_single_fault"), ground_gains=GroundFormationGains(3.0))


def _ground_errors(policy: str, scenario: str = "paper_single_fault", **overrides) -> tuple[np.ndarray, np.ndarray]:
    env = swarm_env.parallel_env(scenario, **overrides)
    p = agents.make(policy, env)
    obs, infos = env.reset(seed=0)
    p.reset(seed=0)
    err, states = [], []
    while env.agents:
        obs, _, _, _, infos = env.step(p.act(obs, infos))
        err.append(infos["ugv_1"]["formation_error"])
        states.append(infos["ugv_1"]["state"])
    return np.array(err), np.array(states)


@pytest.mark.parametrize("policy", ["smo_ftc", "nominal", "oracle_ftc", "pid"])
def test_every_classical_policy_drives_the_ground_robot_into_its_slot(policy):
    err, _ = _ground_errors(policy, episode_seconds=50.0)
    dist = np.hypot(err[:, 0], err[:, 1])
    t = np.arange(1, len(dist) + 1) / 50.0
    assert dist[0] > 0.1  # it starts off its slot (the paper's start position)
    formed = t >= 15.0  # the form-up time the scenario gives (the leader starts at 15 s)
    assert dist[formed].max() < 0.03  # within a few centimetres through the route's legs and turns
    assert np.sqrt(np.mean(dist[formed] ** 2)) < 0.01


def test_the_quadrotors_fault_leaves_the_ground_robots_tracking_unchanged():
    _, with_fault = _ground_errors("smo_ftc")
    _, without = _ground_errors("smo_ftc", faults=None)
    np.testing.assert_array_equal(with_fault, without)  # bit for bit: nothing couples them but collisions
