"""Which followers a policy loses, by the kind of their fault (docs/learning.md, "A warm start by imitation").

    python docs/scripts/losses_by_fault_kind.py smo_ftc ppo runs/ppo_random_faults_im_s1 --episodes 100
    python docs/scripts/losses_by_fault_kind.py smo_ftc --no-integrators

Flies each policy (an ``agents`` name or a run folder) on the first ``--episodes`` episodes of the validation split
(seed ``--seed``) of ``--scenario`` (default ``severe_faults``) and prints, per fault kind, the followers lost
(crashed before the end) out of the followers with that kind. ``--no-integrators`` zeroes the cascade's integral
states (the ISMC's and the formation loop's) after every step: the reference without its integral memory.
"""

from __future__ import annotations

import argparse

import numpy as np


def losses(policy: str, scenario: str, episodes: int, seed: int, no_integrators: bool = False) -> dict:
    import agents
    import swarm_env
    from swarm_env.faults import FAULT_KINDS

    venv = swarm_env.vec_env(scenario, num_envs=episodes)
    venv.autoreset = False
    venv.seed(swarm_env.episode_seeds("validation", seed, episodes))
    obs = venv.reset()
    pol = agents.make(policy, venv) if policy in agents.POLICIES else agents.load(policy, venv)
    pol.reset(seed=seed)
    kind = venv.sim.fault_state()["kind"].reshape(-1, 4).max(axis=1)
    crashed = np.zeros(venv.num_envs, dtype=bool)
    for _ in range(venv.config.episode_steps):
        actions = pol.act_array(obs)
        if no_integrators:
            pol.ismc.integral[:] = 0.0
            pol.outer.integral[:] = 0.0
        obs, _, done, infos = venv.step(actions)
        for j in np.flatnonzero(done):
            crashed[j] |= not infos[j].get("TimeLimit.truncated", False)
    return {FAULT_KINDS[c]: (int(crashed[kind == c].sum()), int((kind == c).sum())) for c in np.unique(kind)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="agents policy names or run folders")
    ap.add_argument("--scenario", default="severe_faults")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-integrators", action="store_true", help="zero the cascade's integrators every step")
    args = ap.parse_args()
    for p in args.policies:
        res = losses(p, args.scenario, args.episodes, args.seed, args.no_integrators)
        lost = sum(v[0] for v in res.values())
        total = sum(v[1] for v in res.values())
        cells = ", ".join(f"{k} {a}/{b}" for k, (a, b) in res.items())
        print(f"{p}{' (no integrators)' if args.no_integrators else ''}: {lost}/{total} lost; {cells}")


if __name__ == "__main__":
    main()
