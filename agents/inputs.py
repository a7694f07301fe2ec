"""What a learned policy observes: its *inputs*, per slot, with the state some of them need.

A run's ``[features]`` table (``baselines/configs/train.toml``, recorded in its ``config.json``) is an
:class:`InputSpec`; :class:`PolicyInputs` computes it for the slots of an env, the same way in training
(``baselines.train``'s feature wrapper, the DAgger warm start, the held-out evaluation) and when the run is loaded
(``agents.load``). The inputs of a row are, in order:

1. the observation features of ``version`` (:mod:`agents.features`; ``""``: the raw observation), oracle entries
   included where the env has them;
2. with ``observer = true``, the reference observer's fault estimates (16 entries, :data:`OBSERVER_NAMES`): the
   reduced-order SMO and fault diagnosis of ``smo_ftc`` (:class:`agents.quad_observer.QuadReducedOrderSMO`, the
   policy's nominal model and default :class:`~agents.quad_observer.ObserverGains`) run on the row's measured state
   and the applied command, both in the observation, so the estimates are not privileged. Per motor (rear, front,
   left, right: ``swarm_env.MOTOR_NAMES``):

   ======================== ============================================================================
   ``effectiveness_hat_<m>`` the estimated effectiveness ``1 + f_hat / F``, clipped to ``[0, 2]``
   ``bias_hat_<m>``          the estimated additive fault over ``F_max``, clipped to ``[-1, 1]``
   ``detected_<m>``          1 while the motor is flagged faulty, else 0
   ``unresponsive_<m>``      1 while the diagnosis models the motor as not responding to its command
                             (stuck, floating, hard-over: what ``smo_ftc`` allocates around and flies relaxed
                             hover for), else 0
   ======================== ============================================================================

3. with ``history = H > 0``, the applied commands of the ``H`` control steps before the one in the observation's
   ``prev_command`` (newest first, normalised like it: ``4 H`` entries): a short action history, as the
   fault-tolerant RL literature gives a memoryless network. A slot's first step fills it with its first command.

Ground robots (``ugv_i``) are not driven by learned policies: their observer and history entries hold the
no-fault values (effectiveness 1, the rest 0).

The state (the observer's, the history) is per slot: :meth:`PolicyInputs.reset` clears all slots or some (an env
that restarts its episode), and each call of a :class:`PolicyInputs` advances the state of the slots it is given by
one control step, so it is called once per step and slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env import OBS_LAYOUT
from swarm_env.errors import ConfigError
from swarm_env.params import MOTOR_NAMES

from .compensation import LAM_DEAD
from .features import _check as check_version
from .features import feature_dim, features
from .observation import applied_thrust, split_observation
from .quad_model import Y_DIM
from .quad_observer import QuadReducedOrderSMO

OBSERVER_QUANTITIES = ("effectiveness_hat", "bias_hat", "detected", "unresponsive")
OBSERVER_NAMES = tuple(f"{q}_{m}" for q in OBSERVER_QUANTITIES for m in MOTOR_NAMES)
"""The names of the observer entries (``observer = true``), in their order."""
OBSERVER_DIM = len(OBSERVER_NAMES)
MAX_HISTORY = 16
"""The longest command history a run may ask for (``history``)."""
_NO_FAULT = np.repeat([1.0, 0.0, 0.0, 0.0], 4)


@dataclass(frozen=True)
class InputSpec:
    """A learned policy's inputs (the ``[features]`` table of a run): ``version`` of :mod:`agents.features` (``""``
    for the raw observation), the observer's estimates (``observer``) and ``history`` earlier applied commands."""

    version: str = ""
    observer: bool = False
    history: int = 0

    def __post_init__(self) -> None:
        if self.version:
            check_version(self.version)
        if not isinstance(self.observer, bool):
            raise ConfigError(f"agents.inputs: observer must be true or false, got {self.observer!r}")
        h = self.history
        if not (isinstance(h, int) and not isinstance(h, bool) and 0 <= h <= MAX_HISTORY):
            raise ConfigError(f"agents.inputs: history must be an integer in 0..{MAX_HISTORY}, got {h!r}")

    @classmethod
    def of(cls, table: dict | None) -> InputSpec:
        """The spec of a run's ``features`` table (keys ``version``, ``observer``, ``history``; the missing ones
        take their defaults, as in runs of earlier versions, which had ``version`` only)."""
        table = dict(table or {})
        unknown = sorted(set(table) - {"version", "observer", "history"})
        if unknown:
            raise ConfigError(f"agents.inputs: unknown [features] key(s) {unknown}; valid: version, observer, history")
        return cls(**table)

    @property
    def stateful(self) -> bool:
        """Whether the inputs carry state from step to step (the observer or a history)."""
        return self.observer or self.history > 0

    def dim(self, obs_dim: int) -> int:
        """The number of inputs for observations of length ``obs_dim``."""
        base = feature_dim(obs_dim, self.version) if self.version else obs_dim
        return base + OBSERVER_DIM * self.observer + 4 * self.history

    def as_dict(self) -> dict:
        return {"version": self.version, "observer": self.observer, "history": self.history}


class PolicyInputs:
    """The inputs :class:`InputSpec` ``spec`` of the slots of ``env`` (any ``swarm_env`` face: its slots, followers,
    nominal model and control rate); ``inputs(obs, slots=None)`` -> float32 (k, ``spec.dim(D)``) for observation
    rows ``obs`` (k, D) of ``slots`` (default all, in order), advancing their state by one step."""

    def __init__(self, spec: InputSpec, env) -> None:
        env = getattr(env, "unwrapped", env)
        self.spec = spec
        self.num_slots = int(getattr(env, "num_slots", env.config.num_followers))
        self.followers = int(env.config.num_followers)
        self.fmax = float(env.params.max_thrust)
        ground = np.asarray(env.config.ground_followers, dtype=bool)
        self.ground = ground[np.arange(self.num_slots) % ground.size]
        self.observer = QuadReducedOrderSMO(env.params, 1.0 / env.config.control_hz) if spec.observer else None
        self._cmd = OBS_LAYOUT["prev_command"]
        self.reset()

    def reset(self, slots=None) -> None:
        """Clear the state of every slot (``slots`` None) or of ``slots`` (indices)."""
        if slots is None:
            n = self.num_slots
            self.history = np.zeros((n, self.spec.history, 4), dtype=np.float32)
            self.fresh = np.ones(n, dtype=bool)
            self._initial = []
            if self.observer is not None:
                self.observer.reset(n)
                if n:  # each array's row of a cleared slot
                    arrays = (getattr(self.observer, k) for k in self.observer.slot_state)
                    self._initial = [(a, a[0].copy()) for a in arrays]
            return
        ids = np.atleast_1d(np.asarray(slots, dtype=np.int64))
        self.fresh[ids] = True
        for arr, row in self._initial:
            arr[ids] = row

    def __call__(self, obs: np.ndarray, slots=None) -> np.ndarray:
        obs = np.asarray(obs)
        idx = np.arange(self.num_slots) if slots is None else np.atleast_1d(np.asarray(slots, dtype=np.int64))
        if obs.ndim != 2 or obs.shape[0] != idx.size:
            raise ConfigError(f"agents.inputs: observations must be (k, D) for k = {idx.size} slots, got {obs.shape}")
        spec = self.spec
        if spec.version:
            base = features(obs, spec.version, idx // self.followers)
        else:
            base = obs.astype(np.float32)
        if not spec.stateful:
            return base
        parts = [base]
        if self.observer is not None:
            parts.append(self._estimates(obs, idx))
        if spec.history:
            parts.append(self._history(obs, idx))
        return np.concatenate(parts, axis=1)

    def _estimates(self, obs, idx) -> np.ndarray:
        out = np.tile(_NO_FAULT.astype(np.float32), (idx.size, 1))
        air = ~self.ground[idx]
        if air.any():
            o = np.asarray(obs[air], dtype=np.float64)
            applied = applied_thrust(split_observation(o), self.fmax)
            lam, bias, det = self.observer.update(idx[air], o[:, :Y_DIM], applied)
            comp_lam, _, compensate = self.observer.model
            out[air, 0:4] = np.clip(lam, 0.0, 2.0)
            out[air, 4:8] = np.clip(bias / self.fmax, -1.0, 1.0)
            out[air, 8:12] = det
            out[air, 12:16] = compensate & (comp_lam < LAM_DEAD)
        return out

    def _history(self, obs, idx) -> np.ndarray:
        cmd = np.asarray(obs[:, self._cmd], dtype=np.float32)
        cmd = np.where(self.ground[idx][:, None], 0.0, cmd)
        fresh = self.fresh[idx]
        if fresh.any():
            self.history[idx[fresh]] = cmd[fresh][:, None, :]
            self.fresh[idx] = False
        hist = self.history[idx]  # (a copy: fancy indexing)
        out = hist.reshape(idx.size, -1).copy()
        hist[:, 1:] = hist[:, :-1]
        hist[:, 0] = cmd
        self.history[idx] = hist
        return out
