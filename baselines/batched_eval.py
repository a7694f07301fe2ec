"""Batched, paired evaluation: K episodes of one scenario flown together on the batched core.

``run_batch(policy, scenario, K, seed)`` flies the first episode of every env of an SB3 vec env
(``swarm_env.vec_env(scenario, num_envs=K)``; env ``k`` is seeded ``seed + k``, or with ``split`` flies episode
``k`` of that split, ``swarm_env.episode_seed(split, seed, k)``: ``swarm_env.splits``) with a policy acting on the
(K x N) slot arrays (``policy.act_array``: every ``agents`` policy, learned ones included) and returns one
record per follower and episode. For a given seed every policy sees the identical episode: fault schedule,
parameter draw, start jitter, wind, turbulence, sensor noise and packet losses are drawn from the env's own
generators, independently of the actions (``swarm_env.rng``).

Per follower (arrays (K, N)):

* ``crashed`` (bool), ``status`` (the crash kind code, ``swarm_env.dynamics.STATUS_NAMES``), ``crash_s``
  (inf if it flew to the end);
* ``faulty`` (a fault starts during the episode), ``onset_s`` (its first onset, inf if healthy);
* ``formation_rmse_m`` / ``height_rmse_m``: RMSE of ``||(e_f, e_l)||`` / ``|e_h|`` (true state) over
  ``t >= settle_s`` while flying (NaN if it crashed before ``settle_s``);
* ``after_first_onset_formation_rmse_m`` / ``after_first_onset_height_rmse_m``: the same from the follower's
  first fault onset to the end of the episode, faulty followers only (NaN for healthy ones, and for a follower
  that crashed at the onset). A quick screen recorded without the time series (training, ``baselines.compare``),
  not the benchmark's post-fault RMSE: that one is taken per onset, to the follower's next onset or the end
  (``baselines.metrics.episode_metrics``, ``docs/metrics.md``); the two agree for a follower with one onset;
* ``return``: the follower's summed reward.

:meth:`BatchResult.summary` gives each per-episode value's mean with its 95 % interval over episodes
(``baselines.stats``: the percentile bootstrap, as in the benchmark).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from swarm_env._deprecation import moved

from . import stats
from .metrics import episode_metrics

SETTLE_S = 5.0
"""Start of the swarm-level RMSE window [s]: after the form-up from the jittered start."""


@dataclass
class BatchResult:
    """Per-follower records of K episodes (arrays (K, N)) and the run's wall time."""

    crashed: np.ndarray
    status: np.ndarray
    crash_s: np.ndarray
    faulty: np.ndarray
    onset_s: np.ndarray
    formation_rmse_m: np.ndarray
    height_rmse_m: np.ndarray
    after_first_onset_formation_rmse_m: np.ndarray
    after_first_onset_height_rmse_m: np.ndarray
    returns: np.ndarray
    wall_s: float
    agent_steps: int
    act_s: float = math.nan
    act_agent_steps: int = 0
    seed: int = 0
    dt: float = math.nan
    settle_s: float = SETTLE_S
    specs: tuple = ()
    series: dict | None = None
    top_view: np.ndarray | None = None
    split: str | None = None
    first: int = 0
    ground: np.ndarray | None = None  # (N,) bool: the ground robots of a mixed formation (no height, no motors)

    @property
    def post_fault_formation_rmse_m(self) -> np.ndarray:
        """Deprecated: :attr:`after_first_onset_formation_rmse_m` (a different quantity from the benchmark's
        per-onset post-fault RMSE)."""
        return _renamed(self, "post_fault_formation_rmse_m", "after_first_onset_formation_rmse_m")

    @property
    def post_fault_height_rmse_m(self) -> np.ndarray:
        """Deprecated: :attr:`after_first_onset_height_rmse_m`."""
        return _renamed(self, "post_fault_height_rmse_m", "after_first_onset_height_rmse_m")

    def episode_series(self, e: int) -> dict:
        """The recorded series of episode ``e`` in the layout of :func:`baselines.metrics.episode_metrics`
        (``run_batch(..., record=True)``)."""
        if self.series is None:
            raise ValueError("episode_series needs run_batch(..., record=True)")
        s = {k: v[:, e] for k, v in self.series.items() if v.ndim >= 2 and k not in ("effort", "saturation")}
        s.update(
            status=self.status[e],
            crash_s=self.crash_s[e],
            effort=self.series["effort"][e],
            saturation=self.series["saturation"][e],
        )
        s["return"] = self.returns[e]
        if self.ground is not None:
            s["ground"] = self.ground
        return s

    def episode_metrics(self, e: int) -> tuple[dict, list[dict]]:
        """Swarm-level values and per-onset records of episode ``e`` (:func:`baselines.metrics.episode_metrics`)."""
        return episode_metrics(self.episode_series(e), self.specs[e], self.dt, self.settle_s)

    @property
    def episodes(self) -> int:
        return self.crashed.shape[0]

    def summary(self) -> dict[str, tuple[float, float, float]]:
        """Mean and 95 % interval over episodes of the per-episode values: crash rate (fraction of followers),
        swarm formation/height RMSE (mean over followers that flew past the settling time), the RMSEs after the
        first onset (mean over the episode's faulty followers; episodes without a faulty follower are left out),
        and the mean follower return."""
        return {k: stats.mean_ci(v) for k, v in self.per_episode().items()}

    def per_episode(self) -> dict[str, np.ndarray]:
        """One value per episode (K,) for each summary metric (NaN where the episode has none)."""
        # an episode without faulty followers gives NaN by design: no "Mean of empty slice" warning for it
        with np.errstate(invalid="ignore"), warnings.catch_warnings(action="ignore", category=RuntimeWarning):
            pf = np.where(self.faulty, 1.0, np.nan)
            return {
                "crash_rate": self.crashed.mean(axis=1),
                "faulty_crash_rate": np.nanmean(np.where(self.faulty, self.crashed, np.nan), axis=1),
                "formation_rmse_m": np.nanmean(self.formation_rmse_m, axis=1),
                "height_rmse_m": np.nanmean(self.height_rmse_m, axis=1),
                "after_first_onset_formation_rmse_m": np.nanmean(self.after_first_onset_formation_rmse_m * pf, axis=1),
                "after_first_onset_height_rmse_m": np.nanmean(self.after_first_onset_height_rmse_m * pf, axis=1),
                "return": self.returns.mean(axis=1),
            }


def _renamed(res: BatchResult, old: str, new: str) -> np.ndarray:
    warnings.warn(f"BatchResult.{old} is deprecated; use BatchResult.{new}", DeprecationWarning, stacklevel=3)
    return getattr(res, new)


# mean_ci and paired_difference moved to baselines.stats
__getattr__ = moved(__name__, {"mean_ci": "baselines.stats", "paired_difference": "baselines.stats"})


def run_batch(
    policy,
    scenario,
    episodes: int,
    seed: int = 0,
    settle_s: float = SETTLE_S,
    *,
    record: bool = False,
    warmup_steps: int = 20,
    threads: int | None = None,
    probe=None,
    progress=None,
    split: str | None = None,
    first: int = 0,
    **overrides,
) -> BatchResult:
    """Fly ``episodes`` episodes of ``scenario`` (one per env of ``swarm_env.vec_env(scenario, num_envs=episodes,
    **overrides)``) with ``policy``: a policy name (``agents.make``), or a factory ``policy(venv)`` returning an
    object with ``act_array(obs, truth=None)`` and ``reset(seed=...)`` (a privileged one gets the true faults).
    See the module docstring for the records.

    Env ``k`` flies episode ``first + k`` of ``seed``: plain seeds (``split`` None) seed it ``seed + first + k``;
    ``split`` (``"train"``, ``"validation"``, ``"test"``) flies ``swarm_env.episode_seed(split, seed, first + k)``,
    that split's episode (the benchmark's are the ``"test"`` split's, ``baselines.plan``).

    ``record``: also keep the time series the benchmark's metrics need (``BatchResult.series``, float32 errors,
    the observer's flags and estimates for policies with ``fault_estimates()``) and env 0's top view;
    ``warmup_steps``: the policy's compute is timed after these steps (numba compilation, caches);
    ``threads``: the simulator's numba threads; ``probe(sim, k)`` is called before step ``k`` (tests);
    ``progress(steps_done)`` every 50 steps."""
    import time

    import agents
    import swarm_env

    venv = swarm_env.vec_env(scenario, num_envs=episodes, threads=threads, **overrides)
    venv.autoreset = False  # each env flies exactly one episode; its records stay readable after it ends
    policy = agents.make(policy, venv) if isinstance(policy, str) else policy(venv)
    sim, task = venv.sim, venv.task
    E, N = sim.num_envs, venv.num_followers
    ground = venv.config.ground_followers  # a ground robot has no height error and no motors: NaN in those records
    dt = 1.0 / venv.config.control_hz
    T = venv.config.episode_steps
    if split is None:
        venv.seed(seed + first)
    else:
        venv.seed(swarm_env.episode_seeds(split, seed, episodes, start=first))
    obs = venv.reset()
    policy.reset(seed=seed)
    onset = sim.fault_state()["onset_s"].min(axis=2)
    faulty = onset < T * dt
    crashed = np.zeros((E, N), dtype=bool)
    status = np.zeros((E, N), dtype=np.int64)
    crash_s = np.full((E, N), np.inf)
    sums = np.zeros((6, E, N))  # formation^2, height^2, samples; the same after the onset
    returns = np.zeros((E, N))
    agent_steps = 0
    privileged = getattr(policy, "privileged", False)
    estimates = getattr(policy, "fault_estimates", lambda: None)() if record else None
    series = top = None
    if record:
        series = {
            "flying": np.zeros((T, E, N), bool),
            "formation": np.full((T, E, N), np.nan, np.float32),
            "height": np.full((T, E, N), np.nan, np.float32),
            "effort": np.zeros((E, N)),
            "saturation": np.zeros((E, N)),
        }
        if estimates is not None:
            series.update(
                detected=np.zeros((T, E, N, 4), bool),
                active=np.zeros((T, E, N, 4), bool),
                effectiveness_hat=np.ones((T, E, N, 4), np.float32),
                effectiveness=np.ones((T, E, N, 4), np.float32),
            )
        top = np.full((T, N + 1, 2), np.nan)  # env 0: followers, then the leader (x, y) [m]
        motor_samples = np.zeros((E, N))
        fmax, hover = sim.params.max_thrust, sim.params.hover_thrust
    act_s, act_steps = 0.0, 0
    t0 = time.perf_counter()
    for k in range(1, T + 1):
        if probe is not None:
            probe(sim, k)
        truth = None
        if privileged:
            f = sim.fault_state()
            truth = {name: f[name].reshape(-1, 4) for name in ("effectiveness", "bias")}
        flying = venv.in_episode.reshape(E, N)
        n_flying = int(flying.sum())
        agent_steps += n_flying
        ta = time.perf_counter()
        actions = policy.act_array(obs, truth=truth)
        if k > warmup_steps:
            act_s += time.perf_counter() - ta
            act_steps += n_flying
        obs, rew, _, _ = venv.step(actions)
        now = k * dt
        returns += rew.reshape(E, N)  # 0 for frozen slots
        crash_now = flying & task.terminated
        status[crash_now] = sim.status[crash_now]
        crash_s[crash_now] = now
        crashed |= crash_now
        up = flying & ~crash_now
        ferr = sim.formation_errors
        e2_form = ferr[..., 0] ** 2 + ferr[..., 1] ** 2
        e2_h = ferr[..., 2] ** 2
        for base, w in ((0, up & (now >= settle_s)), (3, up & faulty & (now >= onset))):
            sums[base] += np.where(w, e2_form, 0.0)
            sums[base + 1] += np.where(w, e2_h, 0.0)
            sums[base + 2] += w
        if record:
            i = k - 1
            series["flying"][i] = up
            series["formation"][i] = np.where(up, np.sqrt(e2_form), np.nan)
            series["height"][i] = np.where(up & ~ground, np.abs(ferr[..., 2]), np.nan)
            cmd = sim.thrust_command  # the command applied during this step (vehicles flying at its start)
            motors = flying & ~ground
            series["effort"] += np.where(motors, np.mean(((cmd - hover) / fmax) ** 2, axis=-1), 0.0)
            series["saturation"] += np.where(motors, np.mean((cmd <= 1e-6) | (cmd >= fmax - 1e-6), axis=-1), 0.0)
            motor_samples += motors
            if estimates is not None:
                lam_hat, det = (a.reshape(E, N, 4) for a in policy.fault_estimates())
                fs = sim.fault_state()
                series["detected"][i] = det
                series["effectiveness_hat"][i] = lam_hat
                series["effectiveness"][i] = fs["effectiveness"]
                series["active"][i] = fs["active"]
            top[i, :N] = np.where(up[0][:, None], sim.state[0, :, 0:2], np.nan)
            top[i, N] = sim.leader_state[0, 0:2]
        if progress is not None and k % 50 == 0:
            progress(k)
        if not venv.in_episode.any():
            break
    wall = time.perf_counter() - t0
    if progress is not None:
        progress(T)

    def rms(i):  # sums[i] over its window's sample count sums[3 (i // 3) + 2]
        n = sums[3 * (i // 3) + 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, np.sqrt(sums[i] / n), np.nan)

    if record:
        with np.errstate(invalid="ignore", divide="ignore"):
            for key in ("effort", "saturation"):
                series[key] = np.where(motor_samples > 0, series[key] / motor_samples, np.nan)
    return BatchResult(
        crashed=crashed,
        status=status,
        crash_s=crash_s,
        faulty=faulty,
        onset_s=onset,
        formation_rmse_m=rms(0),
        height_rmse_m=np.where(ground, np.nan, rms(1)),
        after_first_onset_formation_rmse_m=rms(3),
        after_first_onset_height_rmse_m=np.where(ground, np.nan, rms(4)),
        returns=returns,
        wall_s=wall,
        agent_steps=agent_steps,
        act_s=act_s,
        act_agent_steps=act_steps,
        seed=seed,
        split=None if split is None else str(swarm_env.splits.split_value(split)),
        first=first,
        dt=dt,
        settle_s=settle_s,
        specs=tuple(sim.fault_specs(e) for e in range(E)) if record else (),
        series=series,
        top_view=top,
        ground=ground if ground.any() else None,
    )
