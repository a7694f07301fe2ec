"""What every env face shares (the ParallelEnv, the single-vehicle env, the SB3 VecEnv, the Gymnasium VectorEnv).

Argument checks (seeds, reset options, actions), the residual mode's base-policy checks, the per-agent spaces,
the single-follower restriction of a scenario and rendering env 0 of the simulator: written once here, so
every face says the same thing in the same words.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium
import numpy as np

from .core import LEADER_NAMES
from .errors import ActionError, ArgumentError, ConfigError, NotResetError
from .ground import WHEEL_NAMES
from .params import MOTOR_NAMES, STATE_INDEX
from .scenarios import ScenarioConfig

_MOTORS = f"motor commands ({', '.join(MOTOR_NAMES)}) in [-1, 1]"
_WHEELS = f"wheel speed commands ({', '.join(WHEEL_NAMES)}) in [-1, 1]"
XY = slice(STATE_INDEX["x"], STATE_INDEX["y"] + 1)
"""Ground-plane position ``(x, y)`` in a state vector (``STATE_NAMES``) and in ``LEADER_NAMES``."""
assert LEADER_NAMES[XY] == ("x", "y")
_Z = STATE_INDEX["z"]
_LEADER_PSI = LEADER_NAMES.index("psi")


# ----------------------------------------------------------------------------- arguments
def check_seed(seed, where: str) -> int | None:
    """``seed`` as a Python int (numpy integers accepted) or None; anything else raises :class:`ArgumentError`."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ArgumentError(
            f"{where}: seed must be None or an integer >= 0, got {seed!r} ({type(seed).__name__}); pass e.g. "
            f"seed=0 (PettingZoo and Gymnasium envs take integer seeds)"
        )
    if seed < 0:
        raise ArgumentError(f"{where}: seed must be >= 0, got {seed}")
    return int(seed)


def check_options(options, where: str) -> None:
    """``reset(options=...)`` must be None or a dict."""
    if options is not None and not isinstance(options, dict):
        raise ArgumentError(f"{where}: options must be None or a dict, got {type(options).__name__}")


def action_array(action, shape: tuple[int, ...], label: str) -> np.ndarray:
    """``action`` as a real-number array of ``shape``; another dtype or shape raises :class:`ActionError` naming
    ``label`` (e.g. ``"action of 'uav_0'"``). Finiteness is checked by :func:`check_finite`."""
    a = np.asarray(action)
    what = _WHEELS if shape == (len(WHEEL_NAMES),) else _MOTORS
    if a.dtype.kind not in "fiu":
        raise ActionError(f"{label} has dtype {a.dtype}; expected a real number array of shape {shape} ({what})")
    if a.shape != shape:
        raise ActionError(f"{label} has shape {a.shape}; expected {shape}: {what}")
    return a


def check_finite(rows: np.ndarray, label: Callable[[int], str], used: np.ndarray | None = None) -> None:
    """Raise :class:`ActionError` for the first row of ``rows`` (n, 4) holding a NaN or inf, naming it by
    ``label(row)``; with ``used`` (n,) bool only those rows count (the others' actions are ignored)."""
    if np.isfinite(rows).all():
        return
    bad = ~np.isfinite(rows).all(axis=1)
    if used is not None:
        bad &= used
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        what = _WHEELS if rows.shape[1] == len(WHEEL_NAMES) else _MOTORS
        raise ActionError(f"{label(k)} contains a non-finite value {rows[k].tolist()}; pass finite {what}")


# ----------------------------------------------------------------------------- spaces
def observation_box(dim: int) -> gymnasium.spaces.Box:
    """One agent's observation space: unbounded float32 (like Gymnasium's MuJoCo envs)."""
    return gymnasium.spaces.Box(-np.inf, np.inf, (dim,), np.float32)


def action_box(dim: int = len(MOTOR_NAMES)) -> gymnasium.spaces.Box:
    """One agent's action space: four normalised motor commands in [-1, 1] (a ground robot: its two wheels')."""
    return gymnasium.spaces.Box(-1.0, 1.0, (dim,), np.float32)


# ----------------------------------------------------------------------------- residual mode
def check_residual_base(config: ScenarioConfig, base_policy, face: str, compose: str, policy: str, factory: str):
    """``action_mode="residual"`` needs a base policy and only that mode takes one. ``face`` names the env,
    ``compose`` the ``agents`` call that builds it with one, ``policy`` the interface, ``factory`` the factory form."""
    if config.action_mode == "residual" and base_policy is None:
        raise ConfigError(
            f"action_mode='residual' corrects a base policy's command, and the {face} was given none: use "
            f"{compose}, or pass base_policy= ({policy}, or a factory {factory})"
        )
    if config.action_mode != "residual" and base_policy is not None:
        raise ConfigError(
            f"base_policy is only used with action_mode='residual' (got action_mode={config.action_mode!r})"
        )


def build_base(base_policy, env, method: str, requirement: str):
    """The residual base policy: ``base_policy`` itself if it has ``method`` (``act`` or ``act_array``), else the
    factory's ``base_policy(env)``; it must have ``method`` and ``reset`` (else :class:`ConfigError` saying
    ``requirement``). None stays None."""
    if base_policy is None:
        return None
    if not hasattr(base_policy, method):
        base_policy = base_policy(env)
    if not (callable(getattr(base_policy, method, None)) and callable(getattr(base_policy, "reset", None))):
        raise ConfigError(f"base_policy must {requirement}, got {type(base_policy).__name__}")
    return base_policy


# ----------------------------------------------------------------------------- single follower
def single_follower(config: ScenarioConfig) -> ScenarioConfig:
    """The scenario restricted to its first follower (its slot, start position and faults), which must be a
    quadrotor (the single-vehicle faces act on four motors)."""
    if config.follower_types[0] != "qball":
        raise ConfigError(
            f"the single-vehicle faces (SingleVehicleEnv, the Gymnasium vector env) fly the scenario's first follower "
            f"as a quadrotor, and it is a ground robot (followers[0] = {config.follower_types[0]!r}); put a "
            f"quadrotor first (followers=('qball', ...)), or use parallel_env / vec_env, which take both types"
        )
    if config.num_followers == 1:
        return config
    f = config.formation
    formation = f.__class__(
        shape=f.shape,
        spacing=f.spacing,
        offsets=f.offsets[:1] if f.offsets is not None else None,
        control_offset=f.control_offset,
        start_positions=f.start_positions[:1] if f.start_positions is not None else None,
        start_jitter=f.start_jitter,
    )
    faults = config.faults
    if isinstance(faults, tuple):
        faults = tuple(spec for spec in faults if spec.vehicle == 0) or None
    followers = None if config.followers is None else config.followers[:1]
    return config.replace(num_followers=1, formation=formation, faults=faults, followers=followers)


# ----------------------------------------------------------------------------- rendering
class RenderedFace:
    """Rendering of env 0 of ``self.sim`` (top view and height strip), shared by the faces: a
    :class:`~swarm_env.render.FormationRenderer` made on first use, dropped on pickling (matplotlib figures are
    recreated on demand). The face provides ``sim``, ``config`` and ``_has_reset``."""

    _renderer = None

    def _get_renderer(self):
        if not self._has_reset:
            raise NotResetError("render() called before reset(); call reset(seed=...) first")
        if self._renderer is None:
            from .render import FormationRenderer

            self._renderer = FormationRenderer(self.config.limits.arena_half_size, self.config.leader.height)
        return self._renderer

    def _frame(self, trails: list[np.ndarray] | None = None, leader_trail: np.ndarray | None = None) -> np.ndarray:
        """rgb_array frame of env 0; ``trails`` (one (k, 2) array per follower) and ``leader_trail`` (k, 2) are
        drawn if given."""
        renderer = self._get_renderer()
        sim = self.sim
        s = sim.state[0]
        empty = np.zeros((0, 2))
        return renderer.frame(
            float(sim.time[0]),
            sim.leader_state[0, XY],
            empty if leader_trail is None else leader_trail,
            s[:, XY],
            [empty] * s.shape[0] if trails is None else trails,
            -s[:, _Z],
            sim.fault_state()["active"][0].any(axis=1),
            ~sim.alive[0],
            float(sim.leader_state[0, _LEADER_PSI]),
        )

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
