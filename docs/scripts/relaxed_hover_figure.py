"""Figure: a hard-over motor with and without relaxed hover (``docs/figures/relaxed_hover.png``).

Reproduces: docs/figures/relaxed_hover.png (docs/observer.md, "Formation safety").

    python docs/scripts/relaxed_hover_figure.py [--seed 0] [--out docs/figures/relaxed_hover.png]

``uav_0``'s rear motor goes hard-over (full thrust) at 10 s during the ``random_faults`` loops (noise, turbulence,
parameter uncertainty); ``smo_ftc`` flies it with relaxed hover on and off, and ``oracle_ftc`` (the true fault from
the onset: relaxed hover with no detection latency) with it on. Panels: yaw rate, tilt, height error and formation
error of ``uav_0`` against time, the onset and ``smo_ftc``'s latch marked; a vehicle lost is marked where its line
ends.
"""

from __future__ import annotations

import argparse
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import agents  # noqa: E402
import swarm_env  # noqa: E402
from agents.relaxed_hover import RelaxedHoverGains  # noqa: E402
from swarm_env import FaultSpec  # noqa: E402

ONSET = 10.0


def fly(policy: str, enabled: bool, seed: int):
    env = swarm_env.parallel_env(
        "random_faults", faults=(FaultSpec(0, "rear", "hard_over", ONSET),), episode_seconds=20.0
    )
    pol = agents.make(policy, env, relaxed_hover_gains=RelaxedHoverGains(enabled=enabled))
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    rows = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs, infos))
        if "uav_0" not in obs:
            break
        o, info = obs["uav_0"], infos["uav_0"]
        tilt = math.degrees(math.acos(min(1.0, math.cos(o[6]) * math.cos(o[7]))))
        e = info["formation_error"]
        rows.append(
            (
                info["time_s"],
                o[11],
                tilt,
                100 * e[2],
                math.hypot(e[0], e[1]),
                pol.diagnostics()["uav_0"]["relaxed_hover_motor"],
            )
        )
    return np.array(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/figures/relaxed_hover.png")
    args = ap.parse_args()
    runs = {
        "smo_ftc, relaxed hover": fly("smo_ftc", True, args.seed),
        "smo_ftc, relaxed hover off": fly("smo_ftc", False, args.seed),
        "oracle_ftc, relaxed hover": fly("oracle_ftc", True, args.seed),
    }
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 8.5), sharex=True)
    labels = ("yaw rate r [rad/s]", "tilt [deg]", "height error [cm]", "formation error [m]")
    for (name, r), color in zip(runs.items(), ("tab:blue", "tab:orange", "tab:green"), strict=True):
        t = r[:, 0]
        for ax, col in zip(axes, range(1, 5), strict=True):
            ax.plot(t, r[:, col], label=name, lw=1.2, color=color)
        if r[-1, 0] < 19.9:
            for ax in axes:
                ax.axvline(r[-1, 0], color=color, ls=":", lw=1)
            axes[0].annotate("lost", (r[-1, 0], 0.0), textcoords="offset points", xytext=(3, 5), color=color)
        latched = r[r[:, 5] >= 0, 0]
        if latched.size and name == "smo_ftc, relaxed hover":
            for ax in axes:
                ax.axvline(latched[0], color="tab:blue", ls=":", lw=1)
    for ax, label in zip(axes, labels, strict=True):
        ax.axvline(ONSET, color="k", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time [s] (dashed: hard-over onset; dotted blue: smo_ftc latched it)")
    axes[-1].set_xlim(ONSET - 2.0, 20.0)
    fig.suptitle(f"uav_0, rear motor hard-over at {ONSET:g} s (random_faults, seed {args.seed})")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
