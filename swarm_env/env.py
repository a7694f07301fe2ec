"""PettingZoo ParallelEnv over the batched simulator: ``swarm_env.parallel_env()``.

## Description

A leader-follower formation of quadrotors (paper Section 2). The leader is scripted; the agents
``uav_<i>`` are the follower quadrotors, ``ugv_<i>`` the Qbot 2 ground robots of a mixed formation
(``followers=("qball", "qbot")``, :mod:`swarm_env.ground`; the paper scenarios fly one, ``ugv_1``: see "Ground
robots" below). Each agent commands its four motors and must hold
its formation slot ``(f*, l*)`` in the leader's frame (Eq. 19) at the leader's height while its motors
may fail mid-flight (scenario-dependent: the paper's experiments, stochastic faults, wind, lossy
links, large swarms). A thin adapter over :class:`~swarm_env.core.SwarmSim` with one env and the batched
task layer :class:`~swarm_env.task.TaskLayer` (observations, rewards, terminations; shared with the vector faces in
:mod:`swarm_env.vector`); no physics is written here.

## Action space

``action_mode="motors"`` (default): ``Box(-1, 1, (4,), float32)`` per agent, motors in the paper's
order (rear, front, left, right). ``a`` maps affinely to the thrust command ``F_cmd = (a + 1) / 2 * F_max``
(``a = -1``: motor off, ``a = 1``: ``F_max``; hover is ``a = 2 m g / (4 F_max) - 1 = 0.144`` for the
default vehicle). Out-of-range values are clipped to [-1, 1].

``action_mode="residual"``: the same box, the action is a correction ``a * residual_scale * F_max``
added to a base policy's thrust command, then clipped to ``[0, F_max]``; an all-zero action flies the
base policy. The base policy comes from outside (``swarm_env`` never imports ``agents``):
``agents.residual_env(scenario, base="smo_ftc")``, or ``parallel_env(..., action_mode="residual",
base_policy=...)``.

## Observation space

``Box(-inf, inf, (30,), float32)`` (38 with ``oracle_observations=True``). The layout is available
programmatically as :data:`~swarm_env.task.OBS_LAYOUT` (name -> slice) and :data:`~swarm_env.task.OBS_NAMES`;
``docs/env.md`` has the full table. Typical ranges are those of a flying vehicle near its slot.

===== ================================= ====== =====================================================
index name                              unit   meaning
===== ================================= ====== =====================================================
0-2   x, y, z                           m      measured position, ground frame (z down; height -z)
3-5   vx, vy, vz                        m/s    measured velocity, ground frame
6-8   phi, theta, psi                   rad    measured Euler angles
9-11  p, q, r                           rad/s  measured body rates (gyro, with bias)
12-14 e_f, e_l, e_h                     m      formation errors from the measured state and the
                                               last received leader message (Eq. 19), height error
15-17 leader_x, leader_y, leader_z      m      leader position in the last received message
18-19 leader_vx, leader_vy              m/s    leader velocity in that message
20    leader_psi                        rad    leader heading in that message
21    leader_omega                      rad/s  leader turn rate in that message
22    leader_speed                      m/s    leader forward speed in that message
23    leader_age                        s      age of that message (link delay and drops)
24-27 cmd_rear .. cmd_right             1      previous applied thrust command, normalised like
                                               the motors action (-1 off, +1 F_max)
28-29 slot_f, slot_l                    m      this agent's desired offsets (f*, l*)
30-33 oracle_lambda_rear .. _right      1      (oracle only) true effectiveness of each motor
34-37 oracle_bias_rear .. _right        N      (oracle only) true bias of each motor
===== ================================= ====== =====================================================

## Ground robots

A ``ugv_<i>`` agent acts on its two wheels, ``Box(-1, 1, (2,), float32)`` (left, right): the wheel-speed command
``w_c = a V_max / R`` [rad/s], clipped; its observation is ``Box(-inf, inf, (21,), float32)``, the entries of the
row above that apply to a level vehicle on the ground (:data:`~swarm_env.task.GROUND_OBS_NAMES`: position and
velocity in the plane, heading and turn rate, ``e_f, e_l``, the leader's message, its previous wheel commands, its
slot); its reward has no height or tilt term and its effort terms are over its wheels, as fractions of the wheel
limit. Its infos have the same keys (the wheels in the first two motor entries; ``thrust_command`` holds its wheel
commands [rad/s]).

## Rewards

Per agent, from the true state (weights in ``reward_weights``, :class:`~swarm_env.scenarios.RewardWeights`)::

    c = formation ||(e_f, e_l)|| / 0.25 m + height |e_h| / 0.1 m + tilt (phi^2 + theta^2) / (0.35 rad)^2
        + effort mean(((F_cmd - F_hover)/F_max)^2) + effort_rate mean(((F_cmd - F_cmd,prev)/F_max)^2)
    r = alive exp(-c)       while flying, in (0, alive]
    r = -crash              on the step an agent crashes (-collision for a collision)

so every step in the air earns something and staying alive always beats crashing; flying in formation earns
the most. ``RewardWeights.linear()`` restores the original ``r = alive - c`` (metres and rad^2 unscaled).

## Starting state

Hovering at the leader's height, facing the leader's heading, at the scenario's start positions (or
the formation slots with optional jitter); rotors at the nominal hover speed. Faults, parameter
uncertainty and start jitter are drawn per episode from the reset seed: an int, or a SeedSequence such as
``swarm_env.episode_seed("test", s, k)``, the benchmark's episode ``k`` (``swarm_env.splits``).

## Episode end

``terminations[agent]``: the agent crashed (ground impact, tilt limit / loss of control, arena exit,
collision); ``infos[agent]["status"]`` says which. ``truncations[agent]``: ``episode_seconds`` (or
``max_cycles`` steps) reached. Finished agents leave ``env.agents``; an action still passed for one of them
on a later step is ignored (as PettingZoo's ``aec_to_parallel`` does); a name that was never an agent raises
:class:`~swarm_env.errors.ActionError`.

``crashed="freeze"`` keeps the agent set constant (for libraries that need one): a crashed follower stays in
``env.agents``, frozen: its crash penalty comes on its crash step, then reward 0, a zero observation and
``infos[agent]["frozen"] = True``; its actions are ignored (and may be left out). The episode is the team's: it
ends on one step for every agent, when the time limit is reached or every follower has crashed, and that step
reports ``terminations`` and ``truncations`` True for every agent (SuperSuit 3.11's ``black_death_v3`` ends an
episode only then); ``infos[agent]["frozen"]`` (crashed) and ``infos[agent]["time_limit"]`` say why.

## Infos

Flat keys with numeric values only (tensor libraries such as TorchRL stack them): ``state`` (16,) true state,
``formation_error`` (3,) true ``(e_f, e_l, e_h)`` [m], ``thrust_command`` (4,) applied command [N],
``fault_effectiveness`` / ``fault_bias`` [N] / ``fault_kind`` (integer codes into ``swarm_env.FAULT_KINDS``) /
``fault_onset_s`` (4,) the ground truth of each motor's fault, ``status`` (int, index into
``swarm_env.STATUS_NAMES``), ``time_s``, ``mocap_age_s``, ``battery_voltage`` (with a battery), and in freeze mode
``frozen`` and ``time_limit``. ``swarm_env.readable_info(info)`` gives the names.

## Arguments

``swarm_env.parallel_env(scenario="random_faults", *, render_mode=None, base_policy=None, crashed="remove",
**overrides)``: ``overrides`` are fields of :class:`~swarm_env.scenarios.ScenarioConfig`;
``swarm_env.scenarios()`` lists the scenarios. An unknown keyword raises
:class:`~swarm_env.errors.UnknownConfigKeyError`, a ``ConfigError`` and a ``TypeError`` ("unexpected keyword
argument ...") listing the valid keys.

## Version history

* v0: initial release; flat numeric infos, ``crashed="freeze"``, finished agents' actions ignored.
"""

from __future__ import annotations

from collections import deque

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from . import _deprecation, splits, task
from ._faces import (
    XY,
    RenderedFace,
    action_array,
    action_box,
    build_base,
    check_finite,
    check_options,
    check_residual_base,
    check_seed,
    observation_box,
)
from .core import LEADER_NAMES, SwarmSim
from .dynamics import STATUS_NAMES
from .errors import ActionError, ConfigError, EpisodeEndedError, NotResetError
from .faults import FAULT_KINDS
from .ground import WHEEL_NAMES, agent_names
from .params import MOTOR_NAMES, STATE_DIM
from .scenarios import ScenarioConfig, make_scenario

__all__ = ["CRASHED_MODES", "SwarmParallelEnv", "env", "parallel_env", "raw_env", "readable_info"]

_TRAIL = 1500  # rendered trail length [control steps]
CRASHED_MODES = ("remove", "freeze")
"""``parallel_env(..., crashed=...)``: what a crashed follower does while its swarm-mates fly on."""

__getattr__ = _deprecation.moved(
    __name__, {k: "swarm_env.task" for k in ("OBS_DIM", "OBS_LAYOUT", "OBS_NAMES", "TaskLayer", "obs_names")}
)


def readable_info(info: dict) -> dict:
    """A human-readable copy of one agent's info dict: the integer codes as names (``status`` from
    ``STATUS_NAMES``, ``fault_kind`` from ``FAULT_KINDS``) and the fault fields grouped as ``info["fault"]``."""
    out = {k: v for k, v in info.items() if not k.startswith("fault_")}
    out["status"] = STATUS_NAMES[int(info["status"])]
    out["fault"] = {
        "effectiveness": info["fault_effectiveness"],
        "bias": info["fault_bias"],
        "kind": [FAULT_KINDS[int(c)] for c in info["fault_kind"]],
        "onset_s": info["fault_onset_s"],
    }
    return out


class SwarmParallelEnv(RenderedFace, ParallelEnv):
    __doc__ = __doc__

    metadata = {
        "name": "swarm_ftc_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 50,
        "is_parallelizable": True,
    }

    @_deprecation.legacy_positional("render_mode", "base_policy", "crashed")
    def __init__(
        self, config: ScenarioConfig, *, render_mode: str | None = None, base_policy=None, crashed: str = "remove"
    ) -> None:
        if not isinstance(config, ScenarioConfig):
            raise ConfigError(f"config must be a ScenarioConfig, got {type(config).__name__}")
        if crashed not in CRASHED_MODES:
            raise ConfigError(
                f"crashed={crashed!r} is not a mode; use 'remove' (a crashed follower leaves env.agents, the default) "
                f"or 'freeze' (it stays, frozen, until the episode ends: a constant agent set)"
            )
        self.crashed = crashed
        check_residual_base(
            config,
            base_policy,
            "env",
            "agents.residual_env(scenario, base='smo_ftc', **overrides)",
            "a policy with reset(seed) and act(obs)",
            "policy(env)",
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode {render_mode!r} is not supported; use one of {self.metadata['render_modes']} or None"
            )
        self.config = config
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(config.control_hz)))
        self.sim = SwarmSim(config, num_envs=1)
        self.params = self.sim.params
        n = config.num_followers
        self.possible_agents = agent_names(config.follower_types)
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._frozen = np.zeros(n, dtype=bool)
        # the batched task layer with E = 1: the vector faces (swarm_env.vector) run the same code
        self.task = task.TaskLayer(self.sim, config)
        self.obs_dim = self.task.obs_dim
        self.obs_names = task.obs_names(config.oracle_observations)
        # a ground robot (ugv_*) sees the entries of the row that apply to it and commands its two wheels
        self._ground = config.ground_followers
        self._ground_obs = task.ground_obs_index(config.oracle_observations)
        self._wheel_max = float(config.qbot.max_wheel_speed)
        # one space object per agent, returned as is (PettingZoo checks identity; seeding is per agent)
        self._obs_spaces = {
            a: observation_box(self._ground_obs.size if self._ground[i] else self.obs_dim)
            for i, a in enumerate(self.possible_agents)
        }
        self._act_spaces = {
            a: action_box(len(WHEEL_NAMES) if self._ground[i] else len(MOTOR_NAMES))
            for i, a in enumerate(self.possible_agents)
        }
        self.state_space = observation_box(STATE_DIM * n + len(LEADER_NAMES))
        self._fmax = self.params.max_thrust
        self._hover = self.params.hover_thrust
        self._t = 0
        self._has_reset = False
        # residual mode composes a base policy given from outside (agents.residual_env); swarm_env never imports
        # agents. A factory is called with the env, whose spaces and model the policy designs itself from.
        self._residual = build_base(
            base_policy, self, "act", "have reset(seed=...) and act(obs) -> {agent: action} (an agents policy)"
        )
        self._trails: list[deque] = []
        self._leader_trail: deque = deque(maxlen=_TRAIL)

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; the agents are {self.possible_agents}") from None

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        try:
            return self._act_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; the agents are {self.possible_agents}") from None

    @property
    def num_followers(self) -> int:
        return self.config.num_followers

    @property
    def num_slots(self) -> int:
        """Rows of the batched policy interface (``agents`` policies' ``act_array``): one per follower."""
        return self.config.num_followers

    # ----------------------------------------------------------------- reset / step
    def reset(self, seed: int | np.random.SeedSequence | None = None, options: dict | None = None):
        if isinstance(seed, np.random.SeedSequence):  # e.g. a split's episode, swarm_env.episode_seed(split, s, k)
            sim_seed = splits.fresh(seed)  # a copy: the same object passed again gives the same episode again
            seed = int(splits.fresh(seed).generate_state(1)[0])  # the spaces' seeds
        else:
            seed = sim_seed = check_seed(seed, "reset")  # before anything changes: a bad seed leaves the env as it was
        check_options(options, "reset")
        self.sim.reset(seed=sim_seed)
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_space(agent).seed(seed + i)
                self.observation_space(agent).seed(seed + i)
        self.agents = list(self.possible_agents)
        self._frozen = np.zeros(self.num_followers, dtype=bool)
        self._has_reset = True
        self._t = 0
        fault = self.sim.fault_state()
        self.task.reset(fault=fault)
        self._kinds = fault["kind"][0].astype(np.int64)
        self._onsets = fault["onset_s"][0]
        if self.config.action_mode == "residual":
            self._reset_residual(seed)
        if self.render_mode is not None:
            self._trails = [deque(maxlen=_TRAIL) for _ in self.possible_agents]
            self._leader_trail.clear()
            self._record_trails()
        return self._observations(fault), self._infos(fault)

    def step(self, actions: dict):
        if not self.agents:
            if not self._has_reset:
                raise NotResetError("step() called before reset(); call env.reset(seed=...) first")
            raise EpisodeEndedError(
                "step() called after the episode ended (every agent is terminated or truncated); call "
                "env.reset() to start a new episode"
            )
        cmd = self._commands(actions)
        layer = self.task
        layer.step(cmd[None])
        self._t += 1
        rew, term, trunc = layer.rew[0], layer.terminated[0], layer.truncated[0]
        rewards, terms, truncs = {}, {}, {}
        if self.crashed == "freeze":
            was_frozen = self._frozen.copy()
            self._frozen |= term
            over = bool(self._t >= layer.episode_steps or self._frozen.all())
            for agent in self.agents:
                i = self.agent_name_mapping[agent]
                rewards[agent] = 0.0 if was_frozen[i] else float(rew[i])  # the crash penalty once, then 0
                # the team's episode ends on one step for every agent; SuperSuit 3.11 ends an episode only when
                # terminations AND truncations are set for every agent (docs/integrations.md)
                terms[agent] = truncs[agent] = over
        else:
            for agent in self.agents:
                i = self.agent_name_mapping[agent]
                rewards[agent] = float(rew[i])
                terms[agent] = bool(term[i])
                truncs[agent] = bool(trunc[i])
        fault = self.sim.fault_state()
        obs = self._observations(fault)
        infos = self._infos(fault)
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        if self.render_mode is not None:
            self._record_trails()
            if self.render_mode == "human":
                self.render()
        return obs, rewards, terms, truncs, infos

    def _commands(self, actions: dict) -> np.ndarray:
        """Validate the actions of the live agents and turn them into thrust commands (N, 4) [N]."""
        if not isinstance(actions, dict):
            raise ActionError(
                f"actions must be a dict {{agent: action}} for the live agents {self.agents}, got "
                f"{type(actions).__name__}"
            )
        # actions for agents that finished on an earlier step (or are frozen) are ignored, as PettingZoo's own
        # aec_to_parallel does; names that were never agents are an error
        unknown = [a for a in actions if a not in self.agent_name_mapping]
        live = [a for a in self.agents if not self._frozen[self.agent_name_mapping[a]]]
        missing = [a for a in live if a not in actions]
        if unknown or missing:
            parts = [f"missing actions for live agent(s) {missing}"] if missing else []
            parts += [f"unknown agent {a!r} (the agents are {self.possible_agents})" for a in unknown]
            raise ActionError("; ".join(parts) + f"; pass exactly one action per agent in env.agents = {live}")
        m = len(MOTOR_NAMES)
        cmd = self.sim.initial_command  # hover; a ground robot's wheels at rest
        residual = self.config.action_mode == "residual"
        base = self._residual_base() if residual and live else None  # once a step: the base policy has state
        for kind, width in ((False, m), (True, len(WHEEL_NAMES))):
            agents = [a for a in live if self._ground[self.agent_name_mapping[a]] == kind]
            if not agents:
                continue
            raw = np.empty((len(agents), width))
            for k, agent in enumerate(agents):
                raw[k] = action_array(actions[agent], (width,), f"action of {agent!r}")
            check_finite(raw, lambda k, agents=agents: f"action of {agents[k]!r}")
            np.clip(raw, -1.0, 1.0, out=raw)
            idx = [self.agent_name_mapping[a] for a in agents]
            if kind:  # wheel speeds [rad/s]
                wmax = self._wheel_max
                if residual:
                    cmd[idx, :width] = np.clip(
                        base[idx, :width] + raw * (self.config.residual_scale * wmax), -wmax, wmax
                    )
                else:
                    cmd[idx, :width] = raw * wmax
            elif residual:
                cmd[idx] = np.clip(base[idx] + raw * (self.config.residual_scale * self._fmax), 0.0, self._fmax)
            else:
                cmd[idx] = (raw + 1.0) * (0.5 * self._fmax)
        return cmd

    def _observations(self, fault: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        o = self.task.obs[0]
        out = {}
        for a in self.agents:
            i = self.agent_name_mapping[a]
            row = o[i, self._ground_obs] if self._ground[i] else o[i].copy()
            out[a] = np.zeros_like(row) if self._frozen[i] else row
        return out

    def _infos(self, fault: dict[str, np.ndarray]) -> dict[str, dict]:
        t = float(self.sim.time[0])
        lam, bias = fault["effectiveness"][0], fault["bias"][0]
        state, ferr, status = self.sim.state[0], self.sim.formation_errors[0], self.sim.status[0]
        infos = {}
        mocap_age = self.sim.mocap_age[0]
        voltage = self.sim.battery_voltage[0] if self.config.battery is not None else None
        freeze = self.crashed == "freeze"
        for agent in self.agents:
            i = self.agent_name_mapping[agent]
            info = {
                "state": state[i].copy(),
                "formation_error": ferr[i].copy(),
                "thrust_command": self.task.cmd[0, i].copy(),
                "fault_effectiveness": lam[i].copy(),
                "fault_bias": bias[i].copy(),
                "fault_kind": self._kinds[i].copy(),
                "fault_onset_s": self._onsets[i].copy(),
                "status": int(status[i]),
                "time_s": t,
                "mocap_age_s": float(mocap_age[i]),
            }
            if voltage is not None:
                info["battery_voltage"] = float(voltage[i])
            if freeze:
                info["frozen"] = bool(self._frozen[i])
                info["time_limit"] = bool(self._t >= self.task.episode_steps)
            infos[agent] = info
        return infos

    def state(self) -> np.ndarray:
        """Global true state (16 N + 9,) float32: every follower's state, then the leader's
        ``LEADER_NAMES`` (for centralised training)."""
        if not self._has_reset:
            raise NotResetError("state() called before reset(); call env.reset(seed=...) first")
        return np.concatenate([self.sim.state[0].ravel(), self.sim.leader_state[0]]).astype(np.float32)

    # ----------------------------------------------------------------- residual mode
    @property
    def base_policy(self):
        """The policy whose command the residual action corrects (``action_mode="residual"``), else None."""
        return self._residual

    def _reset_residual(self, seed) -> None:
        self._residual.reset(seed=seed)

    def _residual_base(self) -> np.ndarray:
        """The base policy's commands (N, 4) for the live agents (the initial command for the others), in float64
        as the vector faces compute them: thrusts [N], a ground robot's wheel speeds [rad/s] in entries 0-1; a
        batched policy (``act_array``) acts on the full observation rows of the live agents (a ground robot's
        action in its first two entries), a dict policy on the agents' observations."""
        base = self.sim.initial_command
        policy = self._residual
        if hasattr(policy, "act_array"):
            live = (self.agent_name_mapping[a] for a in self.agents)
            idx = np.array([i for i in live if not self._frozen[i]], dtype=np.int64)
            truth = None
            if getattr(policy, "privileged", False):
                f = self.sim.fault_state()
                truth = {k: f[k][0, idx] for k in ("effectiveness", "bias")}
            act = np.asarray(policy.act_array(self.task.obs[0, idx], slots=idx, truth=truth), dtype=np.float64)
            for k, i in enumerate(idx):
                base[i] = self._command_of(i, act[k])
            return base
        obs = self._observations(None)
        obs = {a: o for a, o in obs.items() if not self._frozen[self.agent_name_mapping[a]]}
        for a, v in policy.act(obs).items():
            i = self.agent_name_mapping[a]
            base[i] = self._command_of(i, np.asarray(v, dtype=np.float64))
        return base

    def _command_of(self, i: int, action: np.ndarray) -> np.ndarray:
        """Follower ``i``'s command (4,) from a normalised action: thrusts [N]; a ground robot's wheel speeds
        [rad/s] from the action's first two entries, then zeros."""
        a = np.clip(action, -1.0, 1.0)
        if self._ground[i]:
            out = np.zeros(len(MOTOR_NAMES))
            out[: len(WHEEL_NAMES)] = a[: len(WHEEL_NAMES)] * self._wheel_max
            return out
        return (a + 1.0) * (0.5 * self._fmax)

    # ----------------------------------------------------------------- rendering
    def _record_trails(self) -> None:
        s = self.sim.state[0]
        for i, trail in enumerate(self._trails):
            trail.append(s[i, XY].copy())
        self._leader_trail.append(self.sim.leader_state[0, XY].copy())

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.render_mode == "human" and not self._get_renderer().can_show():
            return None
        image = self._frame(
            [np.array(t) if len(t) else np.zeros((0, 2)) for t in self._trails] or None,
            np.array(self._leader_trail) if self._leader_trail else None,
        )
        if self.render_mode == "rgb_array":
            return image
        self._renderer.show(image, self.metadata["render_fps"])
        return None

    def close(self) -> None:
        self._close_renderer()


@_deprecation.legacy_positional("render_mode")
def parallel_env(
    scenario: str | ScenarioConfig = "random_faults",
    *,
    render_mode: str | None = None,
    base_policy=None,
    crashed: str = "remove",
    **overrides,
) -> SwarmParallelEnv:
    """The environment as a PettingZoo ParallelEnv.

    Args:
        scenario: a scenario name (``swarm_env.scenarios()``) or a :class:`ScenarioConfig`.
        render_mode: None, ``"rgb_array"`` or ``"human"``.
        base_policy: with ``action_mode="residual"``, the policy whose command the action corrects: an object
            with ``reset(seed=...)`` and ``act(obs) -> {agent: action}``, or a factory ``policy(env)``.
            ``agents.residual_env(scenario, base="smo_ftc")`` composes one in a line.
        crashed: ``"remove"`` (default): a crashed follower leaves ``env.agents``; ``"freeze"``: it stays until the
            episode ends (a constant agent set, for SuperSuit and other libraries that need one; see the
            module docstring).
        **overrides: fields of :class:`ScenarioConfig` to replace (unknown keys raise
            :class:`~swarm_env.errors.UnknownConfigKeyError` listing the valid keys).
    """
    config = make_scenario(scenario, **overrides)
    return SwarmParallelEnv(config, render_mode=render_mode, base_policy=base_policy, crashed=crashed)


@_deprecation.legacy_positional("render_mode")
def raw_env(scenario: str | ScenarioConfig = "random_faults", *, render_mode: str | None = None, **kwargs):
    """The environment as an AEC env (PettingZoo's parallel-to-AEC conversion, no wrappers); the arguments are
    :func:`parallel_env`'s."""
    return parallel_to_aec_wrapper(parallel_env(scenario, render_mode=render_mode, **kwargs))


@_deprecation.legacy_positional("render_mode")
def env(scenario: str | ScenarioConfig = "random_faults", *, render_mode: str | None = None, **kwargs):
    """The environment as an AEC env with PettingZoo's order-enforcing wrapper; the arguments are
    :func:`parallel_env`'s."""
    return OrderEnforcingWrapper(raw_env(scenario, render_mode=render_mode, **kwargs))
