"""The reference policy's envelope, measured (a benchmark script, not a test).

Reproduces: docs/observer.md, "The reference's envelope (measured)" (the defaults below).

    python docs/scripts/reference_envelope.py [--episodes 20] [--fault-free 20]

Episodes of the validation split (``swarm_env.episode_seed("validation", 0, k)``: seeds no test uses and no
benchmark flies), paired across policies, batched (``baselines.batched_eval.run_batch``). Prints four Markdown
tables:

1. Fault-free formation: each shipped scenario with its faults off (``--fault-free`` episodes, ``large_swarm`` a
   quarter of them): the formation RMSE after the form-up [cm] of ``smo_ftc`` (holonomic slot tracking, the
   default), ``smo_ftc`` with ``formation_law="paper"`` and ``pid``, mean over episodes with its 95 % bootstrap
   interval; followers lost to collisions, all policies.
2. Graceful degradation: the rear motor of uav_0 loses 0-90 % of its thrust at 10 s, at hover (the leader waits)
   and during the loops (the ``random_faults`` formation, its turbulence, noise, battery sag and parameter
   uncertainty; 20 s episodes): of ``--episodes``, how often the faulty vehicle is kept, and its height RMSE after
   the onset [cm], for ``smo_ftc``, ``nominal`` and ``oracle_ftc``.
3. A motor that does not respond (float: the rotor lets go and coasts down; hard-over: full thrust), the same
   flights: the faulty vehicle kept, and how it was lost.
4. Detection under model mismatch at the four corners of +-20 % mass and +-20 % inertia (the true vehicle; the
   policy keeps the nominal model) with the ``wind`` scenario's wind and turbulence: the healthy motor-time flagged
   over fault-free episodes, and how often a motor stuck at 8 s is recognised as stuck within 1 s.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import agents
import swarm_env
from baselines import stats
from baselines.batched_eval import run_batch
from swarm_env import FaultSpec, ParamUncertainty, Turbulence
from swarm_env.dynamics import STATUS_NAMES

COLLISION = STATUS_NAMES.index("collision")
BASE = swarm_env.make_scenario("random_faults")
HOVER = dataclasses.replace(BASE.leader, start_delay_s=100.0)
WIND = dict(wind=(1.0, 0.5, 0.0), turbulence=Turbulence(sigma=(0.3, 0.3, 0.15)))
SPLIT = dict(seed=0, split="validation")


def _ci(values) -> str:
    m, lo, hi = stats.mean_ci(values)
    return f"{m:.1f} [{lo:.1f}, {hi:.1f}]"


def fault_free(episodes: int) -> None:
    print("\n| scenario | smo_ftc [cm] | smo_ftc, paper law [cm] | pid [cm] | collisions: smo_ftc / paper law / pid |")
    print("|---|---|---|---|---|")
    laws = {
        "smo_ftc": "smo_ftc",
        "paper": lambda v: agents.make("smo_ftc", v, formation_law="paper"),
        "pid": "pid",
    }
    for scenario in swarm_env.scenarios():
        k = max(4, episodes // 4) if scenario == "large_swarm" else episodes
        cells, collisions = [], []
        for policy in laws.values():
            r = run_batch(policy, scenario, k, faults=(), **SPLIT)
            cells.append(_ci(np.nanmean(r.formation_rmse_m, axis=1) * 100))
            collisions.append(str(int((r.status == COLLISION).sum())))
        print(f"| `{scenario}` ({k}) | " + " | ".join(cells) + f" | {' / '.join(collisions)} |", flush=True)


def _single(kind: str, loss: float, hover: bool, policy: str, episodes: int):
    if kind == "loss_of_effectiveness" and loss == 0.0:
        faults = ()
    elif kind == "loss_of_effectiveness":
        faults = (FaultSpec(0, "rear", kind, 10.0, 1.0 - loss),)
    else:
        faults = (FaultSpec(0, "rear", kind, 10.0),)
    kw = dict(leader=HOVER) if hover else {}
    return run_batch(policy, "random_faults", episodes, faults=faults, episode_seconds=20.0, **SPLIT, **kw)


def degradation(episodes: int) -> None:
    policies = ("smo_ftc", "nominal", "oracle_ftc")
    head = "| flight | loss | kept: smo_ftc / nominal / oracle | height RMSE after the onset [cm]: the same three |"
    print("\n" + head)
    print("|---|---|---|---|")
    for hover in (True, False):
        for loss in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9):
            kept, h = [], []
            for p in policies:
                r = _single("loss_of_effectiveness", loss, hover, p, episodes)
                kept.append(f"{int((~r.crashed[:, 0]).sum())}")
                rmse = r.after_first_onset_height_rmse_m[:, 0] if loss > 0 else r.height_rmse_m[:, 0]
                h.append(f"{np.nanmean(rmse) * 100:.2f}")
            flight = "hover" if hover else "loops"
            print(f"| {flight} | {loss:.0%} | {' / '.join(kept)} of {episodes} | {' / '.join(h)} |", flush=True)


def not_responding(episodes: int) -> None:
    policies = ("smo_ftc", "nominal", "oracle_ftc")
    print("\n| fault | flight | kept: smo_ftc / nominal / oracle | how smo_ftc loses it |")
    print("|---|---|---|---|")
    for kind in ("float", "hard_over"):
        for hover in (True, False):
            kept, how = [], ""
            for p in policies:
                r = _single(kind, 0.0, hover, p, episodes)
                kept.append(f"{int((~r.crashed[:, 0]).sum())}")
                if p == "smo_ftc":
                    lost = r.crashed[:, 0]
                    names, counts = np.unique([STATUS_NAMES[s] for s in r.status[lost, 0]], return_counts=True)
                    after = r.crash_s[lost, 0] - 10.0
                    how = ", ".join(f"{n} {c}" for n, c in zip(names, counts, strict=True))
                    if lost.any():
                        how += f" ({after.min():.2f}-{after.max():.2f} s after the onset)"
            flight = "hover" if hover else "loops"
            print(f"| {kind} | {flight} | {' / '.join(kept)} of {episodes} | {how} |", flush=True)


def _vehicles(mass: float, inertia: float):
    nominal = swarm_env.params.QuadParams()
    true = dataclasses.replace(
        nominal, mass=nominal.mass * (1 + mass), inertia=tuple(j * (1 + inertia) for j in nominal.inertia)
    )
    env = dict(vehicle=true, param_uncertainty=ParamUncertainty(mass_rel=0.0, inertia_rel=0.0), **WIND)
    return nominal, true, env


def _nominal_policy(venv, nominal, true):
    """``smo_ftc`` designed from the nominal vehicle while the simulator flies the true one."""
    venv.params = nominal
    try:
        return agents.make("smo_ftc", venv)
    finally:
        venv.params = true


def _flagged(mass: float, inertia: float, episodes: int) -> float:
    nominal, true, env = _vehicles(mass, inertia)
    r = run_batch(
        lambda v: _nominal_policy(v, nominal, true),
        "random_faults",
        episodes,
        record=True,
        faults=(),
        episode_seconds=20.0,
        **SPLIT,
        **env,
    )
    s = r.series
    flying = s["flying"][..., None] & np.ones(4, bool)
    return 100 * (s["detected"] & flying).sum() / flying.sum()


def _stuck_recognised(mass: float, inertia: float, episodes: int) -> int:
    """Episodes in which the rear motor of uav_0, stuck at 8 s, is reported stuck within 1 s."""
    nominal, true, env = _vehicles(mass, inertia)
    stuck = swarm_env.FAULT_KINDS.index("stuck")
    venv = swarm_env.vec_env(
        "random_faults", num_envs=episodes, faults=(FaultSpec(0, "rear", "stuck", 8.0),), episode_seconds=10.0, **env
    )
    venv.autoreset = False
    policy = _nominal_policy(venv, nominal, true)
    venv.seed(swarm_env.episode_seeds("validation", 0, episodes))
    obs = venv.reset()
    policy.reset(seed=0)
    dt = 1.0 / venv.config.control_hz
    seen = np.zeros(episodes, dtype=bool)
    for step in range(int(9.0 / dt)):
        obs, *_ = venv.step(policy.act_array(obs))
        if (step + 1) * dt >= 8.0:
            seen |= policy.observer.kind[0 :: venv.num_followers, 0] == stuck
    return int(seen.sum())


def corners(episodes: int) -> None:
    print("\n| mass | inertia | healthy motor-time flagged [%] | stuck recognised within 1 s |")
    print("|---|---|---|---|")
    for mass in (0.2, -0.2):
        for inertia in (0.2, -0.2):
            flagged = _flagged(mass, inertia, episodes)
            hits = _stuck_recognised(mass, inertia, episodes)
            print(f"| {mass:+.0%} | {inertia:+.0%} | {flagged:.2f} | {hits} of {episodes} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--fault-free", type=int, default=20, help="episodes per shipped scenario with faults off")
    ap.add_argument("--tables", default="1234", help="which tables to print, e.g. 13")
    args = ap.parse_args()
    for n, table in (("1", lambda: fault_free(args.fault_free)), ("2", lambda: degradation(args.episodes)),
                     ("3", lambda: not_responding(args.episodes)), ("4", lambda: corners(args.episodes))):  # fmt: skip
        if n in args.tables:
            table()


if __name__ == "__main__":
    main()
