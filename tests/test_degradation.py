"""Graceful degradation of the reference: a single-motor loss swept to the edge of the envelope, the nominal rotors'
ground effect in the observer, and the weight-on-ground hold of its diagnosis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import agents
import swarm_env
from baselines.batched_eval import run_batch
from swarm_env import FaultSpec

BASE = swarm_env.make_scenario("random_faults")
HOVER = dataclasses.replace(BASE.leader, start_delay_s=100.0)  # the leader waits: the formation hovers


def _loss(policy, loss, episodes=20, **kw):
    fault = FaultSpec(vehicle=0, motor="rear", kind="loss_of_effectiveness", onset_s=10.0, magnitude=1.0 - loss)
    return run_batch(
        policy, "random_faults", episodes, seed=0, split="validation", faults=(fault,), episode_seconds=20.0, **kw
    )


@pytest.mark.parametrize("loss", [0.5, 0.8, 0.9])
def test_compensation_keeps_a_vehicle_at_least_as_often_as_none_up_to_a_90_percent_loss(loss):
    """The rear motor of uav_0 loses 50-90 % of its thrust at hover (20 episodes): ``smo_ftc`` keeps it at least as
    often as the uncompensated cascade (one episode of slack: from 80 % every vehicle lands, and whether a landing
    tips over can turn on the last bits of the arithmetic, which differ between CPUs), and at 90 % (which the
    uncompensated cascade never survives) in more than a quarter of the episodes (12 of 20 on the development
    machine); at 50 % its post-fault height error is under a fifth of the uncompensated one."""
    smo, nom = _loss("smo_ftc", loss, leader=HOVER), _loss("nominal", loss, leader=HOVER)
    kept, kept_nom = (~smo.crashed[:, 0]).sum(), (~nom.crashed[:, 0]).sum()
    assert kept >= kept_nom - 1, (kept, kept_nom)
    if loss == 0.9:
        assert kept_nom == 0 and kept >= 6, (kept, kept_nom)
    if loss == 0.5:
        h, h_nom = (np.nanmean(r.after_first_onset_height_rmse_m[:, 0]) for r in (smo, nom))
        assert h < 0.2 * h_nom, (h, h_nom)


def test_healthy_motors_of_a_vehicle_sinking_into_ground_effect_are_not_flagged():
    """An 80 % loss at hover leaves too little thrust to hold the height: the vehicle sinks to the ground, where its
    rotors lift up to a third more than in free air (Cheeseman-Bennett), on every motor alike. With the rear motor
    flagged the common mode is held at its value before the alarm, so only the nominal rotors' ground effect in
    the observer's model keeps the three healthy motors from reading as over-effective."""
    flagged = []
    for gains in (agents.ObserverGains(), agents.ObserverGains(ground_effect=False)):
        r = _loss(lambda v, g=gains: agents.make("smo_ftc", v, observer_gains=g), 0.8, leader=HOVER, record=True)
        s = r.series  # (steps, episodes, followers, motors)
        healthy = s["flying"][..., None] & np.array([False, True, True, True])
        healthy[:, :, 1:] = False  # uav_0 only, the faulty vehicle
        healthy[: int(11.0 / r.dt)] = False  # from 1 s after the onset
        flagged.append((s["detected"] & healthy).sum() / healthy.sum())
    assert flagged[0] < 0.02 and flagged[1] > 0.06, flagged  # 0.4 % and 14 % on the development machine


def test_the_ground_settings_are_checked():
    with pytest.raises(swarm_env.ConfigError, match="ObserverGains.ground_height"):
        agents.ObserverGains(ground_height=-0.1)
    with pytest.raises(swarm_env.ConfigError, match="ObserverGains.ground_effect"):
        agents.ObserverGains(ground_effect="yes")
    assert agents.ObserverGains(ground_height=0).ground_height == 0.0
