"""Main job (``make run``): an episode of the paper's single-fault scenario through the PettingZoo env.

Flies ``swarm_env.parallel_env("paper_single_fault")`` with the PID baseline, prints a summary and writes
``results/paper_single_fault_pid.gif`` (rendered frames) and ``results/paper_single_fault_pid.png``
(the last frame).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", default="paper_single_fault")
    ap.add_argument("--frame-every", type=float, default=1.0, help="seconds between GIF frames")
    args = ap.parse_args(argv)

    from PIL import Image

    import agents
    import swarm_env

    env = swarm_env.parallel_env(args.scenario, render_mode="rgb_array")
    policy = agents.make("pid", env)
    obs, infos = env.reset(seed=args.seed)
    policy.reset(seed=args.seed)
    every = max(1, int(round(args.frame_every * env.config.control_hz)))
    frames, errors, heights, returns = (
        [],
        {a: [] for a in env.possible_agents},
        {a: [] for a in env.possible_agents},
        {},
    )
    step = 0
    while env.agents:
        actions = policy.act({a: obs[a] for a in env.agents})
        obs, rewards, terms, truncs, infos = env.step(actions)
        for a, info in infos.items():
            errors[a].append(np.linalg.norm(info["formation_error"][:2]))
            heights[a].append(info["formation_error"][2])
            returns[a] = returns.get(a, 0.0) + rewards[a]
        step += 1
        if step % every == 0:
            frames.append(env.render())
    cfg = env.config
    print(f"scenario {args.scenario!r}: {cfg.num_followers} followers, {step} steps ({step / cfg.control_hz:.0f} s), "
          f"PID baseline (no fault tolerance), seed {args.seed}")  # fmt: skip
    for spec in env.sim.fault_specs(0):
        print(f"  fault: uav_{spec.vehicle} {swarm_env.MOTOR_NAMES[spec.motor]} motor {spec.kind} "
              f"{spec.magnitude} from {spec.onset_s} s")  # fmt: skip
    for a in env.possible_agents:
        e, h = np.array(errors[a]), np.array(heights[a])
        print(f"  {a}: mean |formation error| {e.mean():.3f} m, max |height error| {np.abs(h).max() * 100:.1f} cm, "
              f"return {returns[a]:.0f}, final status {infos[a]['status']}")  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / f"{args.scenario}_pid"
    images = [Image.fromarray(f) for f in frames]
    images[0].save(stem.with_suffix(".gif"), save_all=True, append_images=images[1:], duration=100, loop=0)
    images[-1].save(stem.with_suffix(".png"))
    print(f"wrote {stem.with_suffix('.gif')} ({len(frames)} frames) and {stem.with_suffix('.png')}")


if __name__ == "__main__":
    main()
