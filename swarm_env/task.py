"""The batched task layer: observations, rewards, terminations and truncations over a simulator's (E, N) arrays.

One implementation under every face (the PettingZoo ParallelEnv with ``E = 1``, the SB3 VecEnv and the
Gymnasium VectorEnv): :class:`TaskLayer` owns the task's arrays and runs two numba kernels over them,
:func:`_observe` (the observation layout :data:`OBS_LAYOUT`, derived with :data:`OBS_NAMES` from one table,
:data:`_OBS_BLOCKS`) and :func:`_rewards` (the reward of :class:`~swarm_env.scenarios.RewardWeights`, module
docstring of :mod:`swarm_env.env`). The kernels take their arrays as named bundles (:class:`SimReadouts`,
:class:`TaskArrays`, :class:`TaskConstants`, :class:`RewardTerms`; numba compiles namedtuples to plain structs).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from ._threads import numba_threads
from .attitude import euler_from_quaternion
from .core import MEASUREMENT_NAMES, MESSAGE_NAMES, SwarmSim
from .dynamics import STATUS_COLLISION
from .formation import forward_lateral_one
from .ground import WHEEL_NAMES
from .params import MOTOR_NAMES, STATE_INDEX
from .scenarios import RewardWeights, ScenarioConfig

# ----------------------------------------------------------------------------- observation layout
_OBS_BLOCKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("position", ("x", "y", "z")),  # measured, ground frame [m] (z down)
    ("velocity", ("vx", "vy", "vz")),  # measured, ground frame [m/s]
    ("attitude", ("phi", "theta", "psi")),  # measured Euler angles [rad]
    ("rates", ("p", "q", "r")),  # measured body rates [rad/s] (gyro, with bias)
    ("specific_force", ("ax", "ay", "az")),  # measured specific force, body axes [m/s^2] (accelerometer, with bias)
    ("formation_error", ("e_f", "e_l", "e_h")),  # Eq. 19 from the measured state and the last message [m]
    ("leader_position", ("leader_x", "leader_y", "leader_z")),  # in the last received message [m]
    ("leader_velocity", ("leader_vx", "leader_vy")),  # [m/s]
    ("leader_heading", ("leader_psi",)),  # [rad]
    ("leader_turn_rate", ("leader_omega",)),  # [rad/s]
    ("leader_speed", ("leader_speed",)),  # [m/s]
    ("leader_age", ("leader_age",)),  # age of that message [s]
    ("prev_command", tuple(f"cmd_{m}" for m in MOTOR_NAMES)),  # previous applied command, normalised like actions
    ("slot", ("slot_f", "slot_l")),  # this agent's desired offsets (f*, l*) [m]
)
"""The observation, block by block: (:data:`OBS_LAYOUT` key, entry names). Everything else derives from it."""
_ORACLE_BLOCKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("oracle_effectiveness", tuple(f"oracle_lambda_{m}" for m in MOTOR_NAMES)),  # true lambda of each motor [1]
    ("oracle_bias", tuple(f"oracle_bias_{m}" for m in MOTOR_NAMES)),  # true bias of each motor [N]
)
"""The blocks appended with ``oracle_observations=True``."""


def _layout(blocks) -> dict[str, slice]:
    out, start = {}, 0
    for key, names in blocks:
        out[key] = slice(start, start + len(names))
        start += len(names)
    return out


OBS_NAMES: tuple[str, ...] = tuple(n for _, names in _OBS_BLOCKS for n in names)
"""Names of the observation entries (without the oracle block), in order."""
_ORACLE_NAMES: tuple[str, ...] = tuple(n for _, names in _ORACLE_BLOCKS for n in names)

OBS_LAYOUT: dict[str, slice] = _layout(_OBS_BLOCKS + _ORACLE_BLOCKS)
"""Named slices of the observation vector (the ``oracle_*`` ones only with ``oracle_observations``)."""

OBS_DIM = len(OBS_NAMES)
"""Length of the observation without the oracle block."""
ORACLE_DIM = len(_ORACLE_NAMES)
"""Length of the oracle block (``oracle_observations=True``)."""


def obs_names(oracle: bool = False) -> tuple[str, ...]:
    """Names of the observation entries, with the oracle block if ``oracle``."""
    return OBS_NAMES + (_ORACLE_NAMES if oracle else ())


# a ground robot's observation: the entries of the row that mean something for a level vehicle on the ground,
# its wheels in the previous-command and oracle entries of the first two motors (the formation part, errors and
# the leader's message, is the quadrotors' own)
_GROUND_ROW: tuple[tuple[str, str], ...] = (
    *((n, n) for n in ("x", "y", "vx", "vy", "psi", "r", "e_f", "e_l")),
    *((n, n) for n in OBS_NAMES if n.startswith("leader_")),
    ("cmd_left_wheel", f"cmd_{MOTOR_NAMES[0]}"),
    ("cmd_right_wheel", f"cmd_{MOTOR_NAMES[1]}"),
    ("slot_f", "slot_f"),
    ("slot_l", "slot_l"),
)
"""(ground observation name, the row entry it reads)."""
_GROUND_ORACLE: tuple[tuple[str, str], ...] = (
    ("oracle_lambda_left_wheel", f"oracle_lambda_{MOTOR_NAMES[0]}"),
    ("oracle_lambda_right_wheel", f"oracle_lambda_{MOTOR_NAMES[1]}"),
    ("oracle_bias_left_wheel", f"oracle_bias_{MOTOR_NAMES[0]}"),
    ("oracle_bias_right_wheel", f"oracle_bias_{MOTOR_NAMES[1]}"),
)


def ground_obs_names(oracle: bool = False) -> tuple[str, ...]:
    """Names of a ground robot's observation entries (``parallel_env``'s ``ugv_*`` agents), with the oracle
    block if ``oracle``; units as the quadrotors' entries of the same name, the wheels' commands normalised like
    the ground robot's actions (``w_c / w_wheel_max``)."""
    return tuple(n for n, _ in _GROUND_ROW + (_GROUND_ORACLE if oracle else ()))


GROUND_OBS_NAMES: tuple[str, ...] = ground_obs_names()
"""Names of a ground robot's observation entries (without the oracle block), in order."""


def ground_obs_index(oracle: bool = False) -> np.ndarray:
    """The entries of the full observation row (:data:`OBS_NAMES`) a ground robot's observation holds, in
    :func:`ground_obs_names`' order."""
    row = {n: i for i, n in enumerate(obs_names(oracle=True))}
    return np.array([row[r] for _, r in _GROUND_ROW + (_GROUND_ORACLE if oracle else ())], dtype=np.int64)


# the kernels' indices, all from the tables above and the simulator's readout layouts
_OBS = {n: i for i, n in enumerate(obs_names(oracle=True))}
_MEAS = {n: i for i, n in enumerate(MEASUREMENT_NAMES)}
_MSG = {n: i for i, n in enumerate(MESSAGE_NAMES)}
_O_MEAS = _OBS[MEASUREMENT_NAMES[0]]  # the measured block is the simulator's measurement vector as is
assert OBS_NAMES[_O_MEAS : _O_MEAS + len(MEASUREMENT_NAMES)] == MEASUREMENT_NAMES
_LEADER_OBS = np.array([i for i, n in enumerate(OBS_NAMES) if n.startswith("leader_")], dtype=np.int64)
_LEADER_MSG = np.array([_MSG[OBS_NAMES[i].removeprefix("leader_")] for i in _LEADER_OBS], dtype=np.int64)
"""Observation index -> leader message index of each ``leader_*`` entry (``leader_<name>`` is message ``<name>``)."""
_O_EF, _O_EL, _O_EH = _OBS["e_f"], _OBS["e_l"], _OBS["e_h"]
_O_CMD = OBS_LAYOUT["prev_command"].start
_O_SLOT_F, _O_SLOT_L = _OBS["slot_f"], _OBS["slot_l"]
_O_LAMBDA = OBS_LAYOUT["oracle_effectiveness"].start
_O_BIAS = OBS_LAYOUT["oracle_bias"].start
_M_X, _M_Y, _M_Z, _M_PSI = _MEAS["x"], _MEAS["y"], _MEAS["z"], _MEAS["psi"]
_G_X, _G_Y, _G_Z, _G_PSI = _MSG["x"], _MSG["y"], _MSG["z"], _MSG["psi"]
_S_QW, _S_QX, _S_QY, _S_QZ = STATE_INDEX["qw"], STATE_INDEX["qx"], STATE_INDEX["qy"], STATE_INDEX["qz"]
_F, _L, _H = 0, 1, 2  # (e_f, e_l, e_h) in SwarmSim.formation_errors; (f*, l*) in SwarmSim.desired_offsets
_MOTORS = len(MOTOR_NAMES)
_WHEELS = len(WHEEL_NAMES)


# ----------------------------------------------------------------------------- kernel argument bundles
class SimReadouts(NamedTuple):
    """What the task kernels read from the simulator (its read-only views), shapes (E, N, ...)."""

    formation_errors: np.ndarray  # (E, N, 3) true (e_f, e_l, e_h) [m]
    state: np.ndarray  # (E, N, 16) true state (STATE_NAMES)
    alive: np.ndarray  # (E, N) bool
    status: np.ndarray  # (E, N) STATUS_NAMES codes
    measurements: np.ndarray  # (E, N, 12) MEASUREMENT_NAMES
    leader_messages: np.ndarray  # (E, N, 10) MESSAGE_NAMES
    desired_offsets: np.ndarray  # (N, 2) slots (f*, l*) [m]
    effectiveness: np.ndarray  # (E, N, 4) true lambda (oracle observations), else a (1, 1, 4) placeholder
    bias: np.ndarray  # (E, N, 4) true bias [N] (oracle observations), else a (1, 1, 4) placeholder


class TaskArrays(NamedTuple):
    """The task layer's own arrays (see :class:`TaskLayer`), updated in place by the kernels."""

    cmd: np.ndarray
    prev_cmd: np.ndarray
    t: np.ndarray
    limit: np.ndarray
    live: np.ndarray
    rew: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    obs: np.ndarray


class RewardTerms(NamedTuple):
    """:class:`~swarm_env.scenarios.RewardWeights` as the reward kernel reads it (floats, the scales inverted)."""

    alive: float
    formation: float
    height: float
    tilt: float
    effort: float
    effort_rate: float
    crash: float
    collision: float
    shape: int  # RewardWeights.shape_code: 0 linear, 1 exponential, 2 inverse
    inv_formation_scale: float  # 1 / formation_scale [1/m]
    inv_height_scale: float  # 1 / height_scale [1/m]
    inv_tilt_scale_sq: float  # 1 / tilt_scale^2 [1/rad^2]

    @classmethod
    def of(cls, rw: RewardWeights) -> RewardTerms:
        return cls(
            *(float(getattr(rw, k)) for k in cls._fields[:8]),
            int(round(rw.shape_code)),
            1.0 / rw.formation_scale,
            1.0 / rw.height_scale,
            1.0 / rw.tilt_scale**2,
        )


class TaskConstants(NamedTuple):
    """The task's constants: thrust scale and hover [N], control-point offset ``d`` [m], oracle flag, the ground
    robots (N,) bool and their wheel-speed scale [rad/s] (the reward weights are a bundle of their own: numba's
    parallel kernels take no nested tuples)."""

    hover: float
    fmax: float
    control_offset: float
    oracle: bool
    ground: np.ndarray
    wheel_max: float


# ----------------------------------------------------------------------------- kernels
@nb.njit(cache=True)
def _observe(sim, task, k, envs):
    """Fill ``task.obs[e]`` (E, N, D) float32 with each agent's observation (layout :data:`OBS_LAYOUT`) for the
    envs ``e`` with ``envs[e]``; ``task.cmd`` (E, N, 4) is the previous applied thrust command [N]."""
    meas, msg, offsets, out = sim.measurements, sim.leader_messages, sim.desired_offsets, task.obs
    scale = 2.0 / k.fmax
    for e in range(meas.shape[0]):
        if not envs[e]:
            continue
        for n in range(meas.shape[1]):
            o = out[e, n]
            m = meas[e, n]
            g = msg[e, n]
            for j in range(m.shape[0]):
                o[_O_MEAS + j] = m[j]
            # Eq. 19 from the measured state and the received leader message
            f, l = forward_lateral_one(m[_M_X], m[_M_Y], m[_M_PSI], g[_G_X], g[_G_Y], g[_G_PSI], k.control_offset)
            o[_O_EF] = f - offsets[n, _F]
            o[_O_EL] = l - offsets[n, _L]
            o[_O_EH] = 0.0 if k.ground[n] else g[_G_Z] - m[_M_Z]
            for j in range(_LEADER_OBS.shape[0]):
                o[_LEADER_OBS[j]] = g[_LEADER_MSG[j]]
            if k.ground[n]:  # wheel speeds (left, right) normalised like a ground robot's actions, then nothing
                for q in range(_MOTORS):
                    o[_O_CMD + q] = task.cmd[e, n, q] / k.wheel_max if q < _WHEELS else 0.0
            else:
                for q in range(_MOTORS):
                    o[_O_CMD + q] = task.cmd[e, n, q] * scale - 1.0
            o[_O_SLOT_F] = offsets[n, _F]
            o[_O_SLOT_L] = offsets[n, _L]
            if k.oracle:
                for q in range(_MOTORS):
                    o[_O_LAMBDA + q] = sim.effectiveness[e, n, q]
                    o[_O_BIAS + q] = sim.bias[e, n, q]


@nb.njit(cache=True)
def _rewards(sim, task, k, w):
    """One task step over (E, N): per-agent reward (see ``RewardWeights``; ``w`` a :class:`RewardTerms`) into
    ``task.rew``;
    ``task.terminated`` = crashed this step (``live`` and not ``alive``); ``task.truncated`` = the episode's
    length ``t[e] >= limit[e]`` reached by a live agent that did not crash; then ``live &= alive``."""
    hover, fmax = k.hover, k.fmax
    ferr, state, alive, status = sim.formation_errors, sim.state, sim.alive, sim.status
    cmd, prev_cmd, live = task.cmd, task.prev_cmd, task.live
    for e in range(ferr.shape[0]):
        timeout = task.t[e] >= task.limit[e]
        for n in range(ferr.shape[1]):
            fe = ferr[e, n]
            eff = 0.0
            rate = 0.0
            if k.ground[n]:  # the wheels' speed commands as fractions of their limit, their mean over 2 wheels
                for q in range(_WHEELS):
                    eff += 2.0 * (cmd[e, n, q] / k.wheel_max) ** 2
                    rate += 2.0 * ((cmd[e, n, q] - prev_cmd[e, n, q]) / k.wheel_max) ** 2
            else:
                for q in range(_MOTORS):
                    eff += ((cmd[e, n, q] - hover) / fmax) ** 2
                    rate += ((cmd[e, n, q] - prev_cmd[e, n, q]) / fmax) ** 2
            s = state[e, n]
            phi, theta, _ = euler_from_quaternion(s[_S_QW], s[_S_QX], s[_S_QY], s[_S_QZ])
            cost = (
                w.formation * w.inv_formation_scale * np.sqrt(fe[_F] ** 2 + fe[_L] ** 2)
                + w.height * w.inv_height_scale * abs(fe[_H])
                + w.tilt * w.inv_tilt_scale_sq * (phi**2 + theta**2)
                + w.effort * eff / 4.0
                + w.effort_rate * rate / 4.0
            )
            crashed_now = live[e, n] and not alive[e, n]
            penalty = w.collision if status[e, n] == STATUS_COLLISION else w.crash
            if w.shape == 1:  # in (0, alive] while flying: any flight beats a crash
                r = -penalty if crashed_now else w.alive * np.exp(-cost)
            elif w.shape == 2:  # also in (0, alive], heavy-tailed
                r = -penalty if crashed_now else w.alive / (1.0 + cost)
            else:  # the original linear form
                r = w.alive - cost
                if crashed_now:
                    r -= penalty
            task.rew[e, n] = r
            task.terminated[e, n] = crashed_now
            task.truncated[e, n] = timeout and live[e, n] and not crashed_now
            live[e, n] = live[e, n] and alive[e, n]


@nb.njit(cache=True)
def _sim_rows(s, lo, hi):
    """The envs ``lo:hi`` of a :class:`SimReadouts` (the oracle placeholders slice to nothing and are not read)."""
    return SimReadouts(
        s.formation_errors[lo:hi],
        s.state[lo:hi],
        s.alive[lo:hi],
        s.status[lo:hi],
        s.measurements[lo:hi],
        s.leader_messages[lo:hi],
        s.desired_offsets,
        s.effectiveness[lo:hi],
        s.bias[lo:hi],
    )


@nb.njit(cache=True)
def _task_rows(a, lo, hi):
    """The envs ``lo:hi`` of a :class:`TaskArrays`."""
    return TaskArrays(
        a.cmd[lo:hi],
        a.prev_cmd[lo:hi],
        a.t[lo:hi],
        a.limit[lo:hi],
        a.live[lo:hi],
        a.rew[lo:hi],
        a.terminated[lo:hi],
        a.truncated[lo:hi],
        a.obs[lo:hi],
    )


@nb.njit(cache=True)
def _task_update(with_rewards, sim, task, k, w, envs):
    """:func:`_rewards` (if ``with_rewards``, after a step) and :func:`_observe` in one call."""
    if with_rewards:
        _rewards(sim, task, k, w)
    _observe(sim, task, k, envs)


@nb.njit(cache=True, parallel=True)
def _task_chunks(chunks, with_rewards, sim, task, k, w, envs):
    """:func:`_task_update` over ``chunks`` contiguous chunks of the envs in one launch: the envs are independent,
    so the result is the serial kernel's."""
    E = sim.formation_errors.shape[0]
    for c in nb.prange(chunks):
        lo = c * E // chunks
        hi = (c + 1) * E // chunks
        _task_update(with_rewards, _sim_rows(sim, lo, hi), _task_rows(task, lo, hi), k, w, envs[lo:hi])


# ----------------------------------------------------------------------------- the task layer
class TaskLayer:
    """The task (observations, rewards, terminations, truncations) over a :class:`SwarmSim`'s (E, N) arrays.

    One batched implementation under every face: the PettingZoo ParallelEnv (E = 1, dicts), the SB3 VecEnv
    and the Gymnasium VectorEnv (:mod:`swarm_env.vector`). Arrays (updated in place):

    * ``obs`` (E, N, D) float32: the observations after the last reset/step (layout :data:`OBS_NAMES`);
    * ``rew`` (E, N) float64: the rewards of the last step (crashed-before agents included: faces mask them);
    * ``terminated`` / ``truncated`` (E, N) bool: crashed in the last step / reached the episode length alive;
    * ``live`` (E, N) bool: not crashed in this episode; ``t`` (E,) int64 control steps since reset;
    * ``cmd`` / ``prev_cmd`` (E, N, 4): the applied thrust command of the last step and the one before [N].
    """

    def __init__(self, sim: SwarmSim, config: ScenarioConfig) -> None:
        E, N = sim.num_envs, sim.num_followers
        self.sim = sim
        self.config = config
        self.oracle = bool(config.oracle_observations)
        self.obs_dim = OBS_DIM + (ORACLE_DIM if self.oracle else 0)
        self.fmax = float(sim.params.max_thrust)
        self.hover = float(sim.params.hover_thrust)
        self.episode_steps = int(config.episode_steps)
        self.d = float(config.formation.control_offset)
        self.ground = config.ground_followers
        self.wheel_max = float(config.qbot.max_wheel_speed)
        self.constants = TaskConstants(self.hover, self.fmax, self.d, self.oracle, self.ground, self.wheel_max)
        self.reward_terms = RewardTerms.of(config.reward_weights)
        self.obs = np.zeros((E, N, self.obs_dim), dtype=np.float32)
        self.rew = np.zeros((E, N))
        self.terminated = np.zeros((E, N), dtype=bool)
        self.truncated = np.zeros((E, N), dtype=bool)
        self.live = np.zeros((E, N), dtype=bool)
        self.t = np.zeros(E, dtype=np.int64)
        # each env's episode length in steps: `episode_steps`, but the first episode after a staggered reset
        # (SwarmVecEnv(stagger_resets=True)) is shorter
        self.limit = np.full(E, self.episode_steps, dtype=np.int64)
        self.cmd = np.zeros((E, N, _MOTORS))
        self.prev_cmd = np.zeros((E, N, _MOTORS))
        self._all = np.ones(E, dtype=np.bool_)
        self._mask = np.zeros(E, dtype=np.bool_)
        self._no_fault = np.zeros((1, 1, _MOTORS))
        self._arrays: TaskArrays | None = None

    def reset(self, env_ids=None, fault: dict | None = None) -> None:
        """Start the task's episode in ``env_ids`` (all by default) after ``sim.reset(env_ids=...)``."""
        if env_ids is None:
            mask = self._all
            ids = slice(None)
        else:
            mask = self._mask
            mask[:] = False
            mask[env_ids] = True
            ids = env_ids
        self.live[ids] = True
        self.t[ids] = 0
        self.limit[ids] = self.episode_steps
        self.prev_cmd[ids] = self.sim.initial_command
        self.cmd[ids] = self.sim.initial_command
        self.terminated[ids] = False
        self.truncated[ids] = False
        self.rew[ids] = 0.0
        self._update(mask, fault, whole=env_ids is None)  # the auto-reset of a few envs: one serial call

    def step(self, cmd: np.ndarray, fault: dict | None = None) -> None:
        """Apply thrust commands (E, N, 4) [N] to the simulator, then compute rewards, terminations,
        truncations and observations of every env."""
        self.prev_cmd[:] = self.cmd
        self.cmd[:] = cmd
        self.sim.step(self.cmd)
        self.t += 1
        self._update(self._all, fault, with_rewards=True)

    def observe(self, mask: np.ndarray, fault: dict | None = None) -> None:
        """Fill :attr:`obs` of the envs in ``mask`` from the simulator's readouts."""
        self._update(mask, fault)

    def readouts(self, fault: dict | None = None) -> SimReadouts:
        """The simulator's arrays the kernels read now (``fault``: a ``sim.fault_state()`` already at hand)."""
        sim = self.sim
        if self.oracle:
            if fault is None:
                fault = sim.fault_state()
            lam, bias = fault["effectiveness"], fault["bias"]
        else:
            lam = bias = self._no_fault
        return SimReadouts(
            sim.formation_errors,
            sim.state,
            sim.alive,
            sim.status,
            sim.measurements,
            sim.leader_messages,
            sim.desired_offsets,
            lam,
            bias,
        )

    def arrays(self) -> TaskArrays:
        """This layer's arrays as the kernels take them (the arrays are only ever updated in place)."""
        if self._arrays is None:
            self._arrays = TaskArrays(*(getattr(self, k) for k in TaskArrays._fields))
        return self._arrays

    def _update(self, mask: np.ndarray, fault: dict | None, with_rewards: bool = False, whole: bool = True) -> None:
        """The rewards, terminations and truncations of every env (``with_rewards``, after a step) and the
        observations of the envs in ``mask``; ``whole``: a big batch runs both in one parallel launch."""
        sim = self.sim
        readouts, arrays = self.readouts(fault), self.arrays()
        if sim.parallel_kernels and whole:  # a big batch: both kernels in one parallel launch
            with numba_threads(sim.threads):
                chunks = min(sim.num_envs, 4 * nb.get_num_threads())
                _task_chunks(chunks, with_rewards, readouts, arrays, self.constants, self.reward_terms, mask)
            return
        _task_update(with_rewards, readouts, arrays, self.constants, self.reward_terms, mask)
