"""agents.safety: the separation CBF filter against hand-computed projections, and in closed loop."""

from __future__ import annotations

import numpy as np
import pytest

import agents
import swarm_env
from agents.safety import SeparationGains, separation_filter
from baselines.batched_eval import run_batch
from swarm_env.dynamics import STATUS_NAMES

G = SeparationGains()
P_MAX = 6.0


def _filter(
    pos, vel, acc, leader=None, leader_acc=None, idx=None, N=None, gains=G, dist=None, impaired=None, achieved=None
):
    k = len(pos)
    pos, vel, acc = (np.array(a, dtype=float) for a in (pos, vel, acc))
    dist = np.zeros((k, 2)) if dist is None else np.array(dist, dtype=float)
    impaired = np.zeros(k, dtype=bool) if impaired is None else np.array(impaired, dtype=bool)
    achieved = np.zeros((k, 2)) if achieved is None else np.array(achieved, dtype=float)
    leader = np.full((k, 4), 100.0) if leader is None else np.array(leader, dtype=float)  # far away
    leader_acc = np.zeros((k, 2)) if leader_acc is None else np.array(leader_acc, dtype=float)
    idx = np.arange(k) if idx is None else np.array(idx)
    active = np.zeros(k, dtype=np.int64)
    separation_filter(
        idx, k if N is None else N, pos, vel, leader, leader_acc, dist, impaired, achieved, acc, gains.vector(), active
    )
    return acc, active


def test_a_disturbance_pushing_towards_the_leader_is_braked_against():
    """A follower hovering 0.6 m from the leader with a wind the velocity loop leaves at 0.8 m/s^2 towards it: its
    constraint is on the acceleration it will have, ``a + d``: the command is moved until ``dp . (a + d)`` meets the
    bound (with no disturbance the same command needs no change)."""
    pos, vel = [[0.6, 0.0]], [[0.0, 0.0]]
    leader = [[0.0, 0.0, 0.0, 0.0]]
    lam, ds = G.rate, G.distance
    dp = np.array([0.6, 0.0])
    b = -0.5 * lam**2 * (dp @ dp - ds**2)
    acc0, active0 = _filter(pos, vel, [[b / 0.6 + 0.01, 0.0]], leader=leader)
    assert active0.tolist() == [0]
    acc, active = _filter(pos, vel, [[b / 0.6 + 0.01, 0.0]], leader=leader, dist=[[-0.8, 0.0]])
    assert active.tolist() == [1]
    assert dp @ (acc[0] + np.array([-0.8, 0.0])) == pytest.approx(b)
    # followers in the same wind: the pair's requirement does not change
    pos2, vel2 = [[0.0, 0.0], [0.6, 0.0]], [[1.0, 0.0], [-1.0, 0.0]]
    a_still, _ = _filter(pos2, vel2, [[0.0, 0.5], [0.0, 0.0]])
    a_wind, _ = _filter(pos2, vel2, [[0.0, 0.5], [0.0, 0.0]], dist=[[0.3, -0.2], [0.3, -0.2]])
    np.testing.assert_allclose(a_wind, a_still, atol=1e-12)


def test_an_impaired_follower_is_given_room():
    """Head-on pair, the second cannot follow its command (a motor allocated around): the first takes the pair's
    whole requirement against the second's achieved acceleration, so it brakes twice as hard as in the reciprocal
    split; the impaired one's own command is left to its own constraint half."""
    pos, vel = [[0.0, 0.0], [0.6, 0.0]], [[1.0, 0.0], [-1.0, 0.0]]
    lam, ds = G.rate, G.distance
    dp, dv = np.array([-0.6, 0.0]), np.array([2.0, 0.0])
    rhs = -(dv @ dv) - 2 * lam * (dp @ dv) - 0.5 * lam**2 * (dp @ dp - ds**2)
    acc, active = _filter(
        pos, vel, [[0.0, 0.0], [0.0, 0.0]], impaired=[False, True], achieved=[[0.0, 0.0], [-0.5, 0.0]]
    )
    assert dp @ acc[0] == pytest.approx(dp @ np.array([-0.5, 0.0]) + rhs)  # all of it, against what the other does
    recip, _ = _filter(pos, vel, [[0.0, 0.0], [0.0, 0.0]])
    assert acc[0, 0] < recip[0, 0] < 0  # brakes harder than with a cooperative neighbour
    np.testing.assert_allclose(acc[1], recip[1])  # the impaired one still does what it can of its half


def test_neighbours_plan_against_an_impaired_followers_measured_acceleration(monkeypatch):
    """In the cascade, a follower with a motor that does not respond enters its neighbours' constraints with the
    acceleration it measurably has (low-passed over ``impaired_tau``), not its command plus the slow disturbance
    estimate of a follower that follows its commands."""
    import agents.safety as safety
    import swarm_env

    seen = []
    real = safety.separation_filter

    def spy(*args):
        seen.append((np.array(args[7]), np.array(args[8])))  # impaired, achieved
        return real(*args)

    monkeypatch.setattr(safety, "separation_filter", spy)
    env = swarm_env.parallel_env("random_faults")
    pol = agents.make("oracle_ftc", env)
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    o = np.stack([obs[a] for a in env.possible_agents]).astype(np.float64)
    lam, bias = np.ones((2, 4)), np.zeros((2, 4))
    lam[1, 0], bias[1, 0] = 0.0, P_MAX  # uav_1's rear motor hard-over
    truth = {"effectiveness": lam, "bias": bias}
    pol.act_array(o, truth=truth)
    cmd = pol.separation_layer.acc_prev.copy()
    o2 = o.copy()
    o2[:, 3] += 0.02  # both 0.02 m/s faster in x within one step: 1 m/s^2 measured
    pol.act_array(o2, truth=truth)
    impaired, achieved = seen[-1]
    assert impaired.tolist() == [False, True]
    beta = pol.dt / (G.impaired_tau + pol.dt)
    np.testing.assert_allclose(achieved[1], [beta * 1.0, 0.0], atol=1e-12)  # measured, low-passed
    # the follower that follows its commands: its last command plus its disturbance estimate (none yet)
    np.testing.assert_allclose(achieved[0], cmd[0], atol=1e-12)


def test_head_on_pair_is_the_least_change_projection_onto_the_half_space():
    # two followers 0.6 m apart on the x axis closing at 1 m/s each, both commanded to keep going
    pos, vel = [[0.0, 0.0], [0.6, 0.0]], [[1.0, 0.0], [-1.0, 0.0]]
    acc, active = _filter(pos, vel, [[0.0, 0.5], [0.0, 0.0]])
    lam, ds = G.rate, G.distance
    dp, dv = np.array([-0.6, 0.0]), np.array([2.0, 0.0])
    h = dp @ dp - ds**2
    b = 0.5 * (-(dv @ dv) - 2 * lam * (dp @ dv) - 0.5 * lam**2 * h)  # half of the pair's requirement
    t = (b - dp @ np.array([0.0, 0.5])) / (dp @ dp)
    np.testing.assert_allclose(acc[0], np.array([0.0, 0.5]) + t * dp, rtol=1e-12)
    assert dp @ acc[0] == pytest.approx(b) and active.tolist() == [1, 1]
    assert acc[0, 0] < 0 < acc[1, 0]  # both brake; the lateral command of the first is kept
    assert acc[0, 1] == pytest.approx(0.5)


def test_far_apart_or_separating_pairs_and_other_envs_are_left_alone():
    acc0 = [[0.3, -0.2], [0.1, 0.4]]
    acc, active = _filter([[0.0, 0.0], [3.0, 0.0]], [[1.0, 0.0], [-1.0, 0.0]], acc0)  # beyond distance + horizon
    np.testing.assert_array_equal(acc, acc0)
    acc, active = _filter([[0.0, 0.0], [0.6, 0.0]], [[-1.0, 0.0], [1.0, 0.0]], acc0)  # moving apart
    np.testing.assert_array_equal(acc, acc0)
    assert active.sum() == 0
    # the same head-on rows in two different envs (slots 0 and 3 of a 2-follower batch) do not interact
    acc, active = _filter([[0.0, 0.0], [0.6, 0.0]], [[1.0, 0.0], [-1.0, 0.0]], acc0, idx=[0, 3], N=2)
    np.testing.assert_array_equal(acc, acc0)


def test_the_leader_takes_no_share():
    # a follower closing on a hovering leader takes the whole requirement: dp . a >= rhs
    acc, _ = _filter([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 0.0]], leader=[[0.6, 0.0, 0.0, 0.0]])
    lam, ds = G.rate, G.distance
    dp, dv = np.array([-0.6, 0.0]), np.array([1.0, 0.0])
    rhs = -(dv @ dv) - 2 * lam * (dp @ dv) - 0.5 * lam**2 * (dp @ dp - ds**2)
    assert dp @ acc[0] == pytest.approx(rhs)


def test_a_formation_turning_rigidly_is_left_alone():
    """The large swarm's grid turning in place about the leader at 0.5 rad/s, each follower asking its slot's
    centripetal acceleration: no pair's distance changes, and no command is touched, however far the pair is from
    the leader (the pairs share what their nominal commands leave to do, not their whole barrier; sharing the
    whole one brakes the outer followers of a rigid turn)."""
    w = 0.5
    off = swarm_env.make_scenario("large_swarm").formation.desired_offsets(16)
    r = np.stack([off[:, 0], -off[:, 1]], axis=1)  # leader at the origin heading +x: left is -y
    vel = w * np.stack([-r[:, 1], r[:, 0]], axis=1)
    acc = -(w**2) * r
    leader = np.zeros((16, 4))
    out, active = _filter(r, vel, acc.copy(), leader=leader, gains=SeparationGains(horizon=5.0))
    assert active.tolist() == [0] * 16
    np.testing.assert_array_equal(out, acc)


@pytest.mark.parametrize("faults", [None, "default"])
def test_large_swarm_flies_without_collisions_and_without_the_layer_it_does_not(faults):
    """Zero collisions with the layer on (the default, holonomic law); the paper's unicycle law, which turns each
    follower before it moves it, crosses paths in the leader's turns without the layer. (With the layer the paper's
    law still lets a pair collide now and then: docs/observer.md, "The reference's envelope".)"""
    col = STATUS_NAMES.index("collision")
    kw = {} if faults == "default" else {"faults": None}
    safe = run_batch("smo_ftc", "large_swarm", 4, seed=0, **kw)
    assert (safe.status == col).sum() == 0
    if faults is None:
        assert not safe.crashed.any()
        unsafe = run_batch(
            lambda v: agents.make("smo_ftc", v, formation_law="paper", separation_gains=SeparationGains(enabled=False)),
            "large_swarm",
            4,
            seed=0,
            **kw,
        )
        assert (unsafe.status == col).sum() > 0  # the test can fail: paths cross without the layer
