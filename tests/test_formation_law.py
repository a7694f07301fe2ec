"""The formation laws (agents.outer_loop): the slot's rigid motion with the leader, the holonomic slot tracker's
pole placement read back from its kernel, convergence with a wind, the law's selection, and the fault-free
formation it flies against the PID baseline and the paper's unicycle law."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
import swarm_env
from agents import FORMATION_LAWS, SlotTrackingGains
from agents.errors import DesignError
from agents.outer_loop import slot_tracking_one
from agents.references import extrapolate_one, offset_point_one
from baselines.batched_eval import run_batch
from swarm_env.dynamics import STATUS_NAMES


def _unicycle(x0, y0, psi0, v, w, t):
    """The leader's exact state at ``t`` (closed form of Eq. 18), independent of the code under test."""
    if w == 0.0:
        return x0 + v * t * math.cos(psi0), y0 + v * t * math.sin(psi0), psi0
    return (
        x0 + v / w * (math.sin(psi0 + w * t) - math.sin(psi0)),
        y0 - v / w * (math.cos(psi0 + w * t) - math.cos(psi0)),
        psi0 + w * t,
    )


@pytest.mark.parametrize("v, w", [(0.3, 0.0), (0.2, 0.8), (0.0, -0.5)])
def test_a_slot_moves_rigidly_with_the_leader(v, w):
    """Position of the point at (f, l) from the leader's closed-form motion, differentiated numerically: the
    kernel's velocity and acceleration are its first and second derivatives; the extrapolation by a message's age
    is the closed form."""
    f, l, h = -1.6, 0.4, 1e-4

    def point(t):
        x, y, psi = _unicycle(0.3, -0.2, 0.7, v, w, t)
        c, s = math.cos(psi), math.sin(psi)
        return np.array([x + f * c + l * s, y + f * s - l * c])  # left of the leader: (sin, -cos)

    t = 1.3
    x, y, psi = _unicycle(0.3, -0.2, 0.7, v, w, t)
    px, py, vx, vy, ax, ay = offset_point_one(x, y, psi, v, w, f, l)
    np.testing.assert_allclose([px, py], point(t), atol=1e-12)
    np.testing.assert_allclose([vx, vy], (point(t + h) - point(t - h)) / (2 * h), atol=1e-7)
    np.testing.assert_allclose([ax, ay], (point(t + h) - 2 * point(t) + point(t - h)) / h**2, atol=1e-5)
    np.testing.assert_allclose(extrapolate_one(0.3, -0.2, 0.7, v, w, t), (x, y, psi), atol=1e-12)


def _track(k_e, v, integral, gains, msg=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), d=0.0, psi=0.0):
    """One call of the kernel for a follower at ``-k_e`` from a slot at the leader's origin (f = l = 0)."""
    return slot_tracking_one(0, -k_e[0], -k_e[1], v[0], v[1], psi, np.array(msg), 0.0, 0.0, d, 0.02, integral, gains)


def test_slot_tracker_poles_are_the_designed_ones():
    """In its linear range the kernel is ``a = k_v (k_p e - v) + k_i int e`` per axis: read back from the kernel
    by unit probes, the closed loop of the double integrator ``(int e, e, de)`` has the poles the design places,
    ``-alpha w_n`` and ``w_n`` at damping ``zeta``."""
    g = SlotTrackingGains(bandwidth=2.0, damping=0.7, integral_ratio=0.3, integral_limit=50.0, max_speed=50.0)
    vec = tuple(g.vector())
    dt = 0.02
    probe = 1e-3

    def accel(e, de, integ):
        integral = np.array([[integ - e * dt, 0.0]])  # the kernel adds e dt first
        return _track((e, 0.0), (-de, 0.0), integral, vec)[0]  # de = -v for a fixed slot

    a_e, a_de, a_i = (accel(*(probe * np.eye(3)[i])) / probe for i in range(3))
    # e'' = -a (the follower accelerates towards the slot): state (int e, e, de)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a_i, -a_e, -a_de]])
    poles = np.sort_complex(np.linalg.eigvals(A))
    w, z, alpha = 2.0, 0.7, 0.3
    want = np.sort_complex(
        np.array([-alpha * w, -z * w + 1j * w * math.sqrt(1 - z * z), -z * w - 1j * w * math.sqrt(1 - z * z)])
    )
    np.testing.assert_allclose(poles, want, atol=1e-6)


def test_slot_tracker_holds_a_turning_slot_against_a_wind():
    """A double integrator with a steady disturbance acceleration (0.3, -0.2) m/s^2 following the point 0.8 m behind
    and 0.4 m left of a leader driving a circle (0.2 m/s, 0.5 rad/s): it converges to the slot (the integrator takes
    the wind), with the control point 0.2 m ahead tracked on the heading the leader turns at."""
    gains = tuple(SlotTrackingGains().vector())
    dt, d = 0.002, 0.2
    v_l, w_l, f, l = 0.2, 0.5, -0.8, 0.4
    p, v = np.array([0.5, 1.0]), np.zeros(2)
    integral = np.zeros((1, 2))
    wind = np.array([0.3, -0.2])
    errs = []
    for k in range(int(40 / dt)):
        t = k * dt
        x, y, psi = _unicycle(0.0, 0.0, 0.0, v_l, w_l, t)
        msg = np.array([x, y, psi, v_l, w_l, 0.0])
        ax, ay, heading = slot_tracking_one(0, p[0], p[1], v[0], v[1], psi, msg, f, l, d, dt, integral, gains)
        assert heading == pytest.approx(psi)
        v = v + (np.array([ax, ay]) + wind) * dt
        p = p + v * dt
        cp = p + d * np.array([math.cos(psi), math.sin(psi)])
        slot = np.array([x + f * math.cos(psi) + l * math.sin(psi), y + f * math.sin(psi) - l * math.cos(psi)])
        errs.append(np.linalg.norm(cp - slot))
    assert errs[0] > 0.5 and max(errs[-int(5 / dt) :]) < 2e-3


def test_the_law_is_chosen_by_name_and_checked():
    env = swarm_env.parallel_env("nominal")
    assert FORMATION_LAWS == ("holonomic", "paper")
    assert agents.make("smo_ftc", env).formation_law == "holonomic"
    assert agents.make("nominal", env, formation_law="paper").formation_law == "paper"
    with pytest.raises(
        swarm_env.ConfigError,
        match=r"smo_ftc.formation_law 'unicycle' is unknown; valid formation laws are holonomic, paper",
    ):
        agents.make("smo_ftc", env, formation_law="unicycle")
    with pytest.raises(DesignError, match=r"bandwidth = 4.0 rad/s is above half the attitude loop's tilt pole"):
        agents.make("smo_ftc", env, slot_tracking_gains=SlotTrackingGains(bandwidth=4.0))
    with pytest.raises(swarm_env.ConfigError, match="SlotTrackingGains.damping"):
        SlotTrackingGains(damping=0.0)


def _formation_cm(policy, scenario, episodes, **kw):
    r = run_batch(policy, scenario, episodes, seed=0, split="validation", faults=(), **kw)
    return np.nanmean(r.formation_rmse_m) * 100, r


def test_without_faults_the_reference_flies_the_formation_better_than_pid():
    """The fault-free formation RMSE after the form-up (``nominal``: the 30 s loop of turns in place): the holonomic
    law within 7 cm and better than the PID cascade; the paper's unicycle law, selectable, flies the same episodes
    at three times the error (it must turn before it moves)."""
    holo, r = _formation_cm("smo_ftc", "nominal", 4)
    pid, _ = _formation_cm("pid", "nominal", 4)
    paper, _ = _formation_cm(lambda v: agents.make("smo_ftc", v, formation_law="paper"), "nominal", 4)
    assert not r.crashed.any()
    assert holo < 7.0 and holo < pid and paper > 2 * holo, (holo, pid, paper)


def test_large_swarm_formation_is_flown_with_the_separation_filter_on_and_no_collision():
    col = STATUS_NAMES.index("collision")
    holo, r = _formation_cm("smo_ftc", "large_swarm", 2)
    pid, _ = _formation_cm("pid", "large_swarm", 2)
    assert (r.status == col).sum() == 0 and not r.crashed.any()
    assert holo < pid, (holo, pid)
