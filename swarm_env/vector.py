"""Vectorised faces over the batched task layer: an SB3 ``VecEnv`` and a Gymnasium ``VectorEnv``.

Both are thin adapters over one :class:`~swarm_env.core.SwarmSim` with ``E`` envs and the batched
:class:`~swarm_env.task.TaskLayer` (the same observation, reward and termination kernels the PettingZoo
ParallelEnv runs with ``E = 1``), so slot ``k`` of ``vec_env(num_envs=1)`` equals agent ``uav_k`` of
``parallel_env()`` by construction. The step path has no per-agent or per-env Python loop except the
construction of SB3's per-slot info dicts.

* :func:`vec_env` -> :class:`SwarmVecEnv`: ``stable_baselines3.common.vec_env.VecEnv`` with ``E x N`` slots
  (slot ``e * N + n`` is follower ``n`` of env ``e``; parameter sharing: one policy drives every follower).
* :func:`vector_env` -> :class:`SwarmVectorEnv`: ``gymnasium.vector.VectorEnv`` of ``E`` single-follower envs
  (like :class:`~swarm_env.gym_env.SingleVehicleEnv`), the vector entry point of ``"swarm_env/SingleFollower-v0"``
  (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``), NEXT_STEP autoreset.

Both factories take ``(scenario, *, num_envs=..., ...)``.

``action_mode="residual"`` composes a batched base policy given from outside (``swarm_env`` never imports
``agents``): ``agents.residual_vec_env(scenario, num_envs=E, base="smo_ftc")``, or ``vec_env(...,
action_mode="residual", base_policy=...)`` with a policy that has ``act_array(obs)`` and ``reset(slots=...)``
(every ``agents`` policy) or a factory ``policy(venv)``. The action is the correction the ParallelEnv's
residual mode applies (``clip(base + a * residual_scale * F_max, 0, F_max)``), slot for slot identical.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from itertools import repeat, starmap
from typing import Any, NamedTuple

import gymnasium
import numba as nb
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import VecEnv

from . import _deprecation
from . import splits as _splits
from ._faces import (
    RenderedFace,
    action_array,
    action_box,
    build_base,
    check_finite,
    check_options,
    check_residual_base,
    check_seed,
    observation_box,
    single_follower,
)
from ._validate import check_bool
from .core import LEADER_NAMES, SwarmSim
from .errors import ArgumentError, ConfigError, NotResetError
from .params import MOTOR_NAMES, STATE_DIM
from .scenarios import ScenarioConfig, make_scenario
from .task import TaskLayer, obs_names

__all__ = ["SwarmVecEnv", "SwarmVectorEnv", "vec_env", "vector_env"]


@nb.njit(cache=True)
def _motor_commands(actions, active, start, ground, wheel_max, fmax, out):
    """Motors-mode actions (E * N, 4) -> commands ``out`` (E, N, 4), exactly as the ParallelEnv maps them: thrusts
    [N] (clip to [-1, 1], ``F = (a + 1) / 2 F_max``); a ground robot (``ground[n]``) its wheel speeds [rad/s]
    ``clip(a, -1, 1) w_wheel_max`` from entries 0-1; slots not ``active`` (crashed earlier) get the initial
    command ``start`` (N, 4) (hover; wheels at rest)."""
    E, N = active.shape
    half = 0.5 * fmax
    for e in range(E):
        for n in range(N):
            i = e * N + n
            if not active[e, n]:
                for k in range(4):
                    out[e, n, k] = start[n, k]
            elif ground[n]:
                for k in range(4):
                    a = min(max(np.float64(actions[i, k]), -1.0), 1.0)
                    out[e, n, k] = a * wheel_max if k < 2 else 0.0
            else:
                for k in range(4):
                    a = np.float64(actions[i, k])
                    a = min(max(a, -1.0), 1.0)
                    out[e, n, k] = (a + 1.0) * half


@nb.njit(cache=True)
def _residual_commands(actions, base, active, start, ground, wheel_max, fmax, scale, out):
    """Residual-mode actions (E * N, 4) over the base policy's actions ``base`` (E * N, 4) -> commands ``out``
    (E, N, 4), exactly as the ParallelEnv maps them: ``clip(F_base + clip(a, -1, 1) scale F_max, 0, F_max)`` with
    ``F_base = (clip(a_base, -1, 1) + 1) / 2 F_max``; a ground robot's wheels ``clip(w_base + clip(a, -1, 1) scale
    w_wheel_max, -w_wheel_max, w_wheel_max)`` with ``w_base = clip(a_base, -1, 1) w_wheel_max``; inactive slots get
    the initial command ``start``."""
    E, N = active.shape
    half = 0.5 * fmax
    step = scale * fmax
    for e in range(E):
        for n in range(N):
            i = e * N + n
            if not active[e, n]:
                for k in range(4):
                    out[e, n, k] = start[n, k]
            elif ground[n]:
                for k in range(4):
                    a = min(max(np.float64(actions[i, k]), -1.0), 1.0)
                    b = min(max(np.float64(base[i, k]), -1.0), 1.0) * wheel_max
                    w = min(max(b + a * scale * wheel_max, -wheel_max), wheel_max)
                    out[e, n, k] = w if k < 2 else 0.0
            else:
                for k in range(4):
                    a = min(max(np.float64(actions[i, k]), -1.0), 1.0)
                    b = (min(max(np.float64(base[i, k]), -1.0), 1.0) + 1.0) * half
                    out[e, n, k] = min(max(b + a * step, 0.0), fmax)


class SlotOutputs(NamedTuple):
    """What :func:`_slot_outputs` writes: the step's per-slot arrays (E * N leading) and the frozen slots' kept
    observations ``obs_buf`` (E, N, D)."""

    obs_buf: np.ndarray
    obs: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    frozen: np.ndarray


@nb.njit(cache=True)
def _slot_outputs(active, task, out):
    """One pass over the (E, N) slots after a task step (``task`` a :class:`~swarm_env.task.TaskArrays`, ``out``
    a :class:`SlotOutputs`): ``frozen`` (E * N,) = not ``active`` (crashed before this step); for the active
    slots ``rewards`` = the task's reward, ``obs_buf`` = the new observation and ``dones`` = terminated or
    truncated, after which the slot is no longer ``active``; frozen slots get reward 0, keep their observation
    and are not done. ``out.obs`` (E * N, D) gets ``obs_buf``. Returns the number of done slots."""
    E, N = active.shape
    obs, obs_buf, obs_out = task.obs, out.obs_buf, out.obs
    rewards, dones, frozen = out.rewards, out.dones, out.frozen
    D = obs.shape[2]
    count = 0
    for e in range(E):
        for n in range(N):
            i = e * N + n
            if active[e, n]:
                frozen[i] = False
                rewards[i] = task.rew[e, n]
                for j in range(D):
                    obs_buf[e, n, j] = obs[e, n, j]
                d = task.terminated[e, n] or task.truncated[e, n]
                dones[i] = d
                if d:
                    active[e, n] = False
                    count += 1
            else:
                frozen[i] = True
                rewards[i] = 0.0
                dones[i] = False
            for j in range(D):
                obs_out[i, j] = obs_buf[e, n, j]
    return count


_BATCHED_POLICY = "a batched policy with act_array(obs) and reset(slots=...)"


class _Batched(RenderedFace):
    """What both vector faces share: the simulator, the task layer, spaces, action checks and rendering."""

    def _setup(self, config: ScenarioConfig, num_envs: int, face: str, threads: int | None, base_policy) -> None:
        if not isinstance(config, ScenarioConfig):
            raise ConfigError(f"config must be a ScenarioConfig, got {type(config).__name__}")
        compose = "agents.residual_vec_env(scenario, num_envs, base='smo_ftc', **overrides)"
        check_residual_base(config, base_policy, face, compose, _BATCHED_POLICY, "policy(venv)")
        if not (isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, bool) and num_envs >= 1):
            raise ConfigError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = config
        self.sim = SwarmSim(config, num_envs=int(num_envs), threads=threads)
        self.task = TaskLayer(self.sim, config)
        self.params = self.sim.params
        self.num_followers = config.num_followers
        self.obs_dim = self.task.obs_dim
        self.obs_names = obs_names(config.oracle_observations)
        self._single_obs_space = observation_box(self.obs_dim)
        self._single_act_space = action_box()
        self._cmd_buf = np.zeros((self.sim.num_envs, self.num_followers, len(MOTOR_NAMES)))
        self._start_cmd = self.sim.initial_command
        self.follower_types = config.follower_types
        self._has_reset = False
        self._base = None
        self._residual_scale = float(config.residual_scale)

    @property
    def state_space(self) -> gymnasium.spaces.Box:
        """The space of one env's global state (:meth:`global_state`): ``(STATE_DIM N + 9,)`` float32."""
        return observation_box(STATE_DIM * self.num_followers + len(LEADER_NAMES))

    def global_state(self) -> np.ndarray:
        """The global true state of every env, (E, STATE_DIM N + 9) float32: each env's followers' true states
        (``STATE_NAMES``, follower by follower), then its leader's ``LEADER_NAMES``; for centralised critics (row
        ``e`` is what ``parallel_env().state()`` returns for the same episode). Privileged: ground truth, for the
        critic only. Slot ``e * N + n`` belongs to row ``e``."""
        if not self._has_reset:
            raise NotResetError("global_state() called before reset(); call reset() first")
        E = self.sim.num_envs
        return np.concatenate([self.sim.state.reshape(E, -1), self.sim.leader_state], axis=1).astype(np.float32)

    def _attach_base(self, base_policy) -> None:
        """The residual mode's base policy (built by a factory with this env once its spaces exist)."""
        base_policy = build_base(base_policy, self, "act_array", f"be {_BATCHED_POLICY} (any agents policy)")
        if base_policy is None:
            return
        if getattr(base_policy, "num_slots", self.num_slots) != self.num_slots:
            raise ConfigError(
                f"base_policy was built for {base_policy.num_slots} slots, this env has {self.num_slots}; build it "
                f"with this env (pass a factory: base_policy=lambda venv: agents.make('smo_ftc', venv))"
            )
        self._base = base_policy

    @property
    def base_policy(self):
        """The policy whose command the residual action corrects (``action_mode="residual"``), else None."""
        return self._base

    def _commands(self, a: np.ndarray, obs: np.ndarray, active: np.ndarray) -> None:
        """Thrust commands of this step into ``self._cmd_buf`` from the actions ``a`` (slots, 4), the slots'
        current observations ``obs`` (slots, D) (for the base policy) and the acting slots ``active`` (E, N)."""
        task = self.task
        start, ground, wmax = self._start_cmd, task.ground, task.wheel_max
        if self._base is None:
            _motor_commands(a, active, start, ground, wmax, task.fmax, self._cmd_buf)
            return
        truth = None
        if getattr(self._base, "privileged", False):
            f = self.sim.fault_state()
            truth = {k: f[k].reshape(-1, len(MOTOR_NAMES)) for k in ("effectiveness", "bias")}
        base = self._base.act_array(obs, truth=truth)
        _residual_commands(a, base, active, start, ground, wmax, task.fmax, self._residual_scale, self._cmd_buf)

    def _actions(self, actions, slots: int, used: np.ndarray) -> np.ndarray:
        """The step's actions as a real (slots, 4) array; a NaN or inf raises :class:`ActionError` naming the slot,
        except in the slots not ``used`` (slots,) (their actions are ignored)."""
        a = action_array(actions, (slots, len(MOTOR_NAMES)), "the actions array")
        if a.dtype.kind in "iu":
            a = a.astype(np.float64)
        check_finite(a, lambda i: f"action of slot {i}", used)
        return a


_STAGGER_STREAM = 0x57A66E
"""Second word of the seed of the staggered first-episode lengths (a stream of its own)."""


def _space_seed(seed) -> int:
    """An int for the spaces' own generators from an int seed or a SeedSequence (its first state word)."""
    if isinstance(seed, np.random.SeedSequence):
        return int(_splits.fresh(seed).generate_state(1)[0])
    return int(seed)


def _stagger_rng(seed) -> np.random.Generator:
    """The generator of the staggered first-episode lengths of a reset seeded ``seed`` (None, an int ``s``: the
    words ``[s, _STAGGER_STREAM]``; one seed per env: from the first env's, an int as before or a SeedSequence's
    own words with ``_STAGGER_STREAM`` appended to its spawn key, a stream no env draws from)."""
    if isinstance(seed, list):
        seed = seed[0]
    if seed is None:
        return np.random.default_rng()
    if isinstance(seed, np.random.SeedSequence):
        return np.random.default_rng(
            np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, _STAGGER_STREAM), pool_size=seed.pool_size)
        )
    return np.random.default_rng([int(seed), _STAGGER_STREAM])


class SwarmVecEnv(_Batched, VecEnv):
    """Stable-Baselines3 ``VecEnv`` over ``E`` formation envs: ``E x N`` slots, slot ``e * N + n`` is follower
    ``n`` of env ``e`` (parameter sharing). Observation and action spaces per slot are the ParallelEnv's
    (``Box(-inf, inf, (D,), float32)``, ``Box(-1, 1, (4,), float32)`` motors mode, ``F = (a + 1) / 2 F_max``,
    clipped); rewards are float64, exactly the ParallelEnv's.

    Episodes and auto-reset: every slot of an env starts its episode when the env resets. A slot is ``done``
    on the step its follower crashes (``infos[i]["TimeLimit.truncated"] = False``) or reaches the episode
    length (``True``); ``infos[i]["terminal_observation"]`` holds its last observation and
    ``infos[i]["episode_steps"]`` the episode's length in control steps. An env auto-resets on the step its
    last follower is done; those slots then return the new episode's first observation.

    Crashed-slot semantics: a follower that crashes while its swarm-mates fly on is ``done`` once (its crash
    reward, its terminal observation, also returned as its observation), then its slot is *frozen* until its
    env resets: reward 0, actions ignored (the vehicle is down), observation its last observation,
    ``done`` False and ``infos[i]["frozen"] = True``. The env's reset step is still frozen for it (reward 0,
    action ignored) but returns the new episode's first observation; no ``done`` is reported again.
    ``venv.autoreset = False`` (for evaluation) keeps an ended env ended, every slot frozen, until ``reset()``.
    ``stagger_resets=True`` (for training; ``venv.stagger_resets``) cuts each env's first episode after
    ``reset()`` at a uniform random length in ``[1, episode_steps]`` (a time-out: ``TimeLimit.truncated``), drawn
    from the reset's seed, so that the envs' later episodes are spread over the route instead of all starting on
    the same step: without it every rollout of a batched learner holds one moment of the route in all its slots. Frozen
    steps belong to no episode: ``VecMonitor`` counts one episode per ``done`` and its returns are exact
    (frozen rewards are 0), but its lengths ``l`` of a slot's next episode include the frozen steps before
    it; ``infos[i]["episode_steps"]`` is exact.

    ``seed(s)`` returns the per-env seeds ``[s, s + 1, ..., s + E - 1]``; the next ``reset()`` seeds env ``k``
    with ``s + k`` (as ``SwarmSim.reset`` and, for ``E = 1``, ``parallel_env().reset(seed=s)``); auto-resets
    continue each env's generators. With ``split`` (``"train"``, ``"validation"`` or ``"test"``,
    :mod:`swarm_env.splits`) an int seed means that split's episodes instead: env ``k`` is seeded
    ``episode_seed(split, s, k)`` (``seed`` returns those SeedSequences), also when SB3 seeds the env
    (``PPO(..., seed=s)`` calls ``env.seed(s)``); ``baselines.train`` trains on ``split="train"``. ``seed`` also
    takes one seed per env (E ints or SeedSequences, e.g. ``swarm_env.episode_seeds(split, s, E, start)``).
    ``get_attr``/``set_attr``/``env_method`` reach this object itself (the one simulator shared by all slots):
    ``get_attr(name, indices)`` returns ``[getattr(self, name)] * len(indices)``, ``set_attr`` sets the attribute
    once, ``env_method`` calls the method once and repeats its result per index. ``env_is_wrapped`` is False for
    every slot. ``render()`` returns an rgb_array of env 0.

    Mixed formations (``followers`` with ``"qbot"`` ground robots, :mod:`swarm_env.ground`): every slot keeps the
    one layout (SB3 takes one space for all slots), the full observation row and four action entries. A ground
    robot's slot commands its wheels with action entries 0-1 (``w_c = clip(a, -1, 1) w_wheel_max``) and ignores
    entries 2-3; its observation row holds its own readings under the same names (level, ``z = 0``, ``e_h = 0``,
    its wheels' previous commands, normalised, in ``cmd_rear`` and ``cmd_front``, 0 in the other two).
    ``venv.ground_slots`` (E * N,) bool says which slots are ground robots, ``venv.follower_types`` the type of
    each follower. The ParallelEnv gives a ground robot its own spaces (``parallel_env``).
    """

    @_deprecation.legacy_positional("num_envs", "render_mode", "threads", "base_policy", "stagger_resets")
    def __init__(
        self,
        config: ScenarioConfig,
        *,
        num_envs: int = 1,
        render_mode: str | None = None,
        threads: int | None = None,
        base_policy=None,
        stagger_resets: bool = False,
        split: str | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode {render_mode!r} is not supported by the vec env; use 'rgb_array' or None")
        self.stagger_resets = check_bool("SwarmVecEnv", "stagger_resets", stagger_resets)
        try:
            self.split = None if split is None else _splits.split_value(split)
        except ValueError as e:
            raise ConfigError(f"SwarmVecEnv: {e} (or None for plain seeds)") from None
        self.render_mode = render_mode
        self._setup(config, num_envs, "SB3 vec env", threads, base_policy)
        E, N = self.sim.num_envs, self.num_followers
        self.num_sim_envs = E
        self.num_slots = E * N
        self.ground_slots = np.tile(config.ground_followers, E)
        self._active = np.zeros((E, N), dtype=bool)
        self._frozen = np.zeros(E * N, dtype=bool)
        self._obs_buf = np.zeros((E, N, self.obs_dim), dtype=np.float32)
        self._pending_seed = None  # the next reset's seed: None, an int, or one seed per env (a list)
        self._actions_in: np.ndarray | None = None
        self.autoreset = True
        super().__init__(E * N, self._single_obs_space, self._single_act_space)
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(config.control_hz))}
        self._attach_base(base_policy)

    @property
    def in_episode(self) -> np.ndarray:
        """(E * N,) bool: the slots in an episode now (False: frozen after a crash, until their env resets)."""
        return self._active.reshape(self.num_envs).copy()

    @property
    def episode_starts(self) -> np.ndarray:
        """(E * N,) bool: the slots whose env started a new episode with the last ``reset()`` or ``step()`` (their
        observation is the episode's first; a policy with state per slot clears theirs)."""
        return np.repeat(self.task.t == 0, self.num_followers)

    # ------------------------------------------------------------------ SB3 API
    def reset(self):
        seed, self._pending_seed = self._pending_seed, None
        self.sim.reset(seed=seed)
        self.task.reset()
        if self.stagger_resets:
            T = self.task.episode_steps
            self.task.limit[:] = _stagger_rng(seed).integers(1, T + 1, self.sim.num_envs)
        self._active[:] = True
        self._obs_buf[:] = self.task.obs
        self._has_reset = True
        if self._base is not None:
            self._base.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return self._obs_buf.reshape(self.num_envs, self.obs_dim).copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions_in = actions

    def step_wait(self):
        if not self._has_reset:
            raise NotResetError("step() called before reset(); call venv.reset() first")
        if self._actions_in is None:
            raise ArgumentError("step_wait() called without step_async(actions)")
        N, B, D = self.num_followers, self.num_envs, self.obs_dim
        active = self._active
        a = self._actions(self._actions_in, B, active.reshape(B))  # frozen slots' actions are ignored
        self._actions_in = None
        task, sim = self.task, self.sim
        self._commands(a, self._obs_buf.reshape(B, D), active)
        task.step(self._cmd_buf)
        obs, rewards, dones, frozen = np.empty((B, D), np.float32), np.empty(B), np.empty(B, bool), self._frozen
        # frozen slots (crashed before this step) keep their last observation; the slots done now leave `active`
        n_done = _slot_outputs(active, task.arrays(), SlotOutputs(self._obs_buf, obs, rewards, dones, frozen))
        infos: list[dict[str, Any]] = list(starmap(dict, repeat((), B)))  # B fresh dicts
        for i in np.flatnonzero(frozen).tolist():
            infos[i]["frozen"] = True
        if n_done:
            idx = np.flatnonzero(dones)
            terminal = obs[idx]
            trunc = task.truncated.reshape(B)[idx].tolist()
            steps = np.repeat(task.t, N)[idx].tolist()
            for j, i in enumerate(idx.tolist()):
                info = infos[i]
                info["terminal_observation"] = terminal[j]
                info["TimeLimit.truncated"] = trunc[j]
                info["episode_steps"] = steps[j]
            ended = np.flatnonzero(~active.any(axis=1))
            if ended.size and self.autoreset:
                sim.reset(env_ids=ended)
                task.reset(ended)
                self._obs_buf[ended] = task.obs[ended]
                obs.reshape(self.sim.num_envs, N, D)[ended] = task.obs[ended]
                active[ended] = True
                if self._base is not None:
                    self._base.reset(slots=(ended[:, None] * N + np.arange(N)).ravel())
        return obs, rewards, dones, infos

    def seed(self, seed=None) -> Sequence:
        E = self.sim.num_envs
        if isinstance(seed, Sequence) and not isinstance(seed, str):
            if len(seed) != E:
                raise ArgumentError(f"seed: {len(seed)} seeds for {E} envs")
            seeds = [s if isinstance(s, np.random.SeedSequence) else check_seed(s, "seed") for s in seed]
            if any(s is None for s in seeds):
                raise ArgumentError("seed: a list gives one seed (an int or a SeedSequence) per env, not None")
            space_seed = _space_seed(seeds[0])
        else:
            if seed is None:
                seed = int(np.random.default_rng().integers(0, np.iinfo(np.uint32).max))
            seed = check_seed(seed, "seed")
            if self.split is None:
                seeds = [seed + k for k in range(E)]
            else:
                try:
                    seeds = _splits.episode_seeds(self.split, seed, E)
                except ValueError as e:  # a split's seed is at most 2**64 - 1
                    raise ArgumentError(f"seed: {e}") from None
            space_seed = seed
        # the next reset's seed: an int as before, else one per env (SeedSequences copied: resetting spawns from
        # them, and the caller's objects stay as they are)
        if isinstance(seed, int) and self.split is None:
            self._pending_seed = seed
        else:
            self._pending_seed = [_splits.fresh(s) if isinstance(s, np.random.SeedSequence) else s for s in seeds]
        self.action_space.seed(space_seed)
        self.observation_space.seed(space_seed)
        return seeds

    def _indices(self, indices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self._frame()] + [None] * (self.num_envs - 1)

    def render(self, mode: str | None = None) -> np.ndarray | None:
        if mode not in (None, "rgb_array"):
            raise ArgumentError(f"render mode {mode!r} is not supported by the vec env; use 'rgb_array'")
        return self._frame()

    def close(self) -> None:
        self._close_renderer()


@_deprecation.legacy_positional("num_envs", "action_mode", "render_mode", "threads")
def vec_env(
    scenario: str | ScenarioConfig = "random_faults",
    *,
    num_envs: int = 1,
    action_mode: str = "motors",
    render_mode: str | None = None,
    threads: int | None = None,
    base_policy=None,
    stagger_resets: bool = False,
    split: str | None = None,
    **overrides,
) -> SwarmVecEnv:
    """The task as a Stable-Baselines3 VecEnv with ``num_envs x num_followers`` slots (see :class:`SwarmVecEnv`).

    Args:
        scenario: a scenario name (``swarm_env.scenarios()``) or a :class:`ScenarioConfig`.
        num_envs: number of formations ``E`` simulated in one batch.
        action_mode: ``"motors"`` or ``"residual"`` (with ``base_policy``; ``agents.residual_vec_env`` composes it).
        render_mode: None or ``"rgb_array"`` (``render()`` returns env 0's frame either way).
        threads: numba threads of the simulator (see :class:`SwarmSim`).
        base_policy: residual mode's base: a batched policy (``act_array``, ``reset(slots=...)``) or a factory
            ``policy(venv)``.
        stagger_resets: cut each env's first episode at a random length (training; see :class:`SwarmVecEnv`).
        split: ``None`` (plain seeds: env ``k`` of ``seed(s)`` is seeded ``s + k``) or ``"train"``,
            ``"validation"``, ``"test"``: env ``k`` of ``seed(s)`` flies ``episode_seed(split, s, k)``
            (:mod:`swarm_env.splits`).
        **overrides: fields of :class:`ScenarioConfig`.
    """
    config = make_scenario(scenario, action_mode=action_mode, **overrides)
    return SwarmVecEnv(
        config,
        num_envs=num_envs,
        render_mode=render_mode,
        threads=threads,
        base_policy=base_policy,
        stagger_resets=stagger_resets,
        split=split,
    )


class SwarmVectorEnv(_Batched, gymnasium.vector.VectorEnv):
    """Gymnasium ``VectorEnv`` of ``num_envs`` single-follower envs (the first follower of the scenario, as in
    :class:`~swarm_env.gym_env.SingleVehicleEnv`), over the batched task layer.

    Autoreset: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default, ``metadata["autoreset_mode"]``): on the step an
    env terminates (crash) or truncates (episode length) it returns its last observation with
    ``terminated``/``truncated`` True; on the next ``step`` its action is ignored, it is reset and returns the
    new episode's first observation with reward 0 and both flags False. ``reset(seed=s)`` seeds env ``k`` with
    ``s + k`` (a list gives one seed per env). ``infos`` is ``{}``. ``render()``: rgb_array of env 0.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 50}

    @_deprecation.legacy_positional("num_envs", "render_mode", "threads", "base_policy")
    def __init__(
        self,
        config: ScenarioConfig,
        *,
        num_envs: int = 1,
        render_mode: str | None = None,
        threads: int | None = None,
        base_policy=None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode {render_mode!r} is not supported by the vector env; use 'rgb_array'")
        self._setup(single_follower(config), num_envs, "Gymnasium vector env", threads, base_policy)
        self.num_envs = self.sim.num_envs
        self.num_slots = self.num_envs
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(config.control_hz)))
        self.single_observation_space = self._single_obs_space
        self.single_action_space = self._single_act_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._attach_base(base_policy)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        if isinstance(seed, Iterable):
            seed = [check_seed(s, "reset") for s in seed]
            if len(seed) != self.num_envs:
                raise ArgumentError(f"reset: {len(seed)} seeds for {self.num_envs} envs")
            first = seed[0]
        else:
            seed = first = check_seed(seed, "reset")
        check_options(options, "reset")
        super().reset(seed=first)
        if first is not None:
            self.action_space.seed(first)
            self.observation_space.seed(first)
        self.sim.reset(seed=seed)
        self.task.reset()
        self._autoreset[:] = False
        self._has_reset = True
        if self._base is not None:
            self._base.reset(seed=first)
        return self.task.obs[:, 0].copy(), {}

    def step(self, actions):
        if not self._has_reset:
            raise NotResetError("step() called before reset(); call envs.reset(seed=...) first")
        a = self._actions(actions, self.num_envs, ~self._autoreset)  # the resetting envs' actions are ignored
        if self._autoreset.any() and not np.isfinite(a).all():  # one of theirs is NaN or inf: replaced (the
            a = np.where(np.isfinite(a), a, 0.0)  # env's step is discarded by its reset)
        task = self.task
        self._commands(a, task.obs[:, 0], task.live)
        task.step(self._cmd_buf)
        rew = task.rew[:, 0].copy()
        term = task.terminated[:, 0].copy()
        trunc = task.truncated[:, 0].copy()
        if self._autoreset.any():  # NEXT_STEP: the envs done last step start their new episode now
            ids = np.flatnonzero(self._autoreset)
            self.sim.reset(env_ids=ids)
            task.reset(ids)
            if self._base is not None:
                self._base.reset(slots=ids)
            rew[ids] = 0.0
            term[ids] = False
            trunc[ids] = False
        np.logical_or(term, trunc, out=self._autoreset)
        return task.obs[:, 0].copy(), rew, term, trunc, {}

    def render(self) -> np.ndarray | None:
        return self._frame()

    def close_extras(self, **kwargs) -> None:
        self._close_renderer()


def vector_env(
    scenario: str | ScenarioConfig = "random_faults",
    *,
    num_envs: int = 1,
    render_mode: str | None = None,
    threads: int | None = None,
    base_policy=None,
    **overrides,
) -> SwarmVectorEnv:
    """``num_envs`` single-follower envs as one Gymnasium ``VectorEnv`` (see :class:`SwarmVectorEnv`); the vector
    entry point of ``"swarm_env/SingleFollower-v0"``: ``gymnasium.make_vec(id, num_envs=E,
    vectorization_mode="vector_entry_point", scenario=..., **overrides)``. Arguments as :func:`vec_env`'s."""
    config = make_scenario(scenario, **overrides)
    return SwarmVectorEnv(config, num_envs=num_envs, render_mode=render_mode, threads=threads, base_policy=base_policy)


def make_vector_env(
    num_envs: int = 1,
    scenario: str | ScenarioConfig = "random_faults",
    render_mode: str | None = None,
    threads: int | None = None,
    base_policy=None,
    **overrides,
) -> SwarmVectorEnv:
    """Deprecated (also served as ``swarm_env.gym_env.vector_env``): :func:`vector_env` with ``num_envs`` first;
    use ``vector_env(scenario, num_envs=...)``."""
    _deprecation.warn("make_vector_env(num_envs, scenario, ...) is now swarm_env.vector_env(scenario, *, num_envs=...)")
    kwargs = dict(render_mode=render_mode, threads=threads, base_policy=base_policy)
    return vector_env(scenario, num_envs=num_envs, **kwargs, **overrides)
