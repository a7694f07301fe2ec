"""Main job (``make run``): the paper's dual-fault experiment on the simulator core, PID baseline.

Prints a summary and writes ``results/main_core_demo.png`` (top view and height).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.pid import PIDCascade
    from agents.references import slot_reference
    from swarm_env import FaultSpec, Formation, LeaderRoute, SimConfig, SwarmSim

    faults = (
        FaultSpec(vehicle=0, motor="rear", kind="loss_of_effectiveness", onset_s=35.0, magnitude=0.9),
        FaultSpec(vehicle=0, motor="right", kind="over_effectiveness", onset_s=49.0, magnitude=1.05),
    )
    cfg = SimConfig(
        num_followers=2,
        faults=faults,
        leader=LeaderRoute(start_delay_s=15.0),
        formation=Formation(offsets=((-0.3, 0.25), (-0.3, -0.25)), start_positions=((-0.4, 0.0), (-0.5, 0.7))),
        sensor_noise=True,
    )
    sim = SwarmSim(cfg, num_envs=1)
    sim.reset(seed=args.seed)
    pid = PIDCascade(sim.params, sim.control_dt)
    steps = 90 * 50
    pos, leader, err = [], [], []
    for _ in range(steps):
        m = sim.measurements
        p_ref, v_ref, yaw_ref, rate_ref = slot_reference(sim.leader_messages, sim.desired_offsets, 0.2)
        sim.step(pid(m[..., 0:3], m[..., 3:6], m[..., 6:9], m[..., 9:12], p_ref, v_ref, yaw_ref, rate_ref))
        pos.append(sim.state[0, :, :3].copy())
        leader.append(sim.leader_state[0, :3].copy())
        err.append(sim.formation_errors[0].copy())
    pos, leader, err = np.array(pos), np.array(leader), np.array(err)
    t = np.arange(1, steps + 1) / 50

    print("paper dual-fault experiment on the simulator core, PID cascade baseline (no fault tolerance)")
    print("  faults: uav_0 rear motor 90 % from 35 s, right motor 105 % from 49 s; sensor noise on")
    for i in range(2):
        formed = (t > 20) & (t < 35)
        after = t > 35
        rms = lambda sel, i=i: float(np.sqrt(np.mean(err[sel, i, 0] ** 2 + err[sel, i, 1] ** 2)))  # noqa: E731
        print(f"  uav_{i}: formation RMSE 20-35 s {rms(formed):.3f} m, after 35 s {rms(after):.3f} m; "
              f"max |height error| after 35 s {np.abs(err[after, i, 2]).max() * 100:.1f} cm; "
              f"status {sim.status_names()[0, i]}")  # fmt: skip

    args.out.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.plot(leader[:, 0], leader[:, 1], "k-", label="leader")
    for i in range(2):
        ax1.plot(pos[:, i, 0], pos[:, i, 1], label=f"uav_{i}")
    for onset in (35.0, 49.0):
        k = int(onset * 50) - 1
        ax1.plot(*pos[k, 0, :2], "rx", ms=10)
    ax1.set(xlabel="x [m]", ylabel="y [m] (z down frame)", title="top view", aspect="equal")
    ax1.invert_yaxis()
    ax1.legend()
    for i in range(2):
        ax2.plot(t, -pos[:, i, 2], label=f"uav_{i}")
    for onset in (35.0, 49.0):
        ax2.axvline(onset, color="r", ls="--", lw=0.8)
    ax2.set(xlabel="time [s]", ylabel="height [m]", title="height")
    ax2.legend()
    fig.tight_layout()
    path = args.out / "main_core_demo.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
