"""Learned policies (Stable-Baselines3 models trained by ``baselines/train.py``) behind the common interface.

``agents.load(path, env)`` loads a run folder (``model.zip``, ``vecnormalize.pkl``, ``config.json``) or a model
``.zip`` (with a ``vecnormalize.pkl`` beside it, or in its run folder for a checkpoint) and returns a
:class:`LearnedPolicy` that acts on an env's observations like ``smo_ftc``: observations normalised with the
training statistics, deterministic actions in [-1, 1].

Shipped models (``agents/models/<name>/``, each with the command that reproduces it in its ``config.json``):

* ``agents.make("ppo", env)``: PPO on the motors, for a motors-mode env (:class:`ShippedPPO`);
* ``agents.make("ppo_residual", env)``: residual PPO over ``smo_ftc``, as one policy on a motors-mode env (the
  base policy's thrust plus the learned correction, :class:`ResidualLearnedPolicy`), or the bare correction
  on a residual-mode env built by ``agents.residual_env`` / ``agents.residual_vec_env``.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np

from swarm_env.errors import ConfigError

from .base import Policy
from .features import VERSIONS as FEATURES_VERSIONS
from .features import feature_dim, features

MODELS = Path(__file__).parent / "models"
"""Where the shipped learned models live (one run folder each)."""

SHIPPED = {"ppo": "ppo_motors", "ppo_residual": "ppo_residual"}
"""Shipped model name -> folder under :data:`MODELS`."""


def algo_classes() -> dict:
    """SB3 algorithm classes by ``baselines.train`` name."""
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}


def shipped_model(name: str) -> Path:
    """The run folder of the shipped model ``name``; a :class:`ConfigError` with the command that trains it when
    it is missing."""
    path = MODELS / SHIPPED[name]
    if not (path / "model.zip").is_file():
        raise ConfigError(
            f"the shipped model {name!r} is missing ({path / 'model.zip'}); train it with the command in "
            f"docs/learning.md, or load your own run with agents.load(path, env)"
        )
    return path


def _find(path: Path) -> tuple[Path, Path | None, dict]:
    """(model zip, VecNormalize pickle or None, run config) for a run folder or a model zip."""
    if path.is_dir():
        model, run = path / "model.zip", path
    elif path.suffix == ".zip" and path.is_file():
        model, run = path, path.parent.parent if path.parent.name in ("checkpoints", "eval") else path.parent
    else:
        raise ConfigError(f"agents.load: {str(path)!r} is neither a run folder (with model.zip) nor a model .zip")
    if not model.is_file():
        raise ConfigError(f"agents.load: no model at {str(model)!r}; train one with python -m baselines.train")
    stats = None
    if model.parent.name == "checkpoints":
        steps = model.stem.split("_")[-2]
        cand = model.with_name(f"rl_model_vecnormalize_{steps}_steps.pkl")
        stats = cand if cand.is_file() else None
    if model.parent.name == "eval" and (model.parent / "best_vecnormalize.pkl").is_file():
        stats = model.parent / "best_vecnormalize.pkl"
    if stats is None and (run / "vecnormalize.pkl").is_file():
        stats = run / "vecnormalize.pkl"
    cfg_path = run / "config.json"
    cfg = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
    return model, stats, cfg


class LearnedPolicy(Policy):
    """A trained SB3 policy (PPO, SAC or TD3) acting through the env's observations.

    Args:
        env: the env it acts on, any face (``swarm_env.parallel_env()``, ``swarm_env.vec_env()``); its
            observation size and action mode must match the training env's.
        path: a run folder of ``baselines/train.py`` or a model ``.zip``.
        deterministic: use the policy's mean action (default) rather than sampling.
    """

    name = "learned"

    def __init__(self, env, path, deterministic: bool = True, check_mode: bool = True) -> None:
        super().__init__(env)

        self.path = Path(path)
        model_path, stats_path, cfg = _find(self.path)
        algo = cfg.get("args", {}).get("algo")
        classes = algo_classes()
        candidates = [classes[algo]] if algo in classes else list(classes.values())
        last = None
        for cls in candidates:
            try:
                self.model = cls.load(model_path, device="cpu")
                break
            except Exception as e:  # noqa: BLE001 - the zip names its own class; try the others before failing
                last = e
        else:
            raise ConfigError(f"agents.load: cannot load {str(model_path)!r} as PPO, SAC or TD3: {last}")
        space = self.model.observation_space
        self.feature_version = cfg.get("features", {}).get("version", "")
        if self.feature_version not in ("", *FEATURES_VERSIONS):
            raise ConfigError(f"agents.load: the model uses observation features {self.feature_version!r}, this "
                              f"version of agents has {sorted(FEATURES_VERSIONS)}; retrain it")  # fmt: skip
        expected = feature_dim(self.env.obs_dim, self.feature_version) if self.feature_version else self.env.obs_dim
        if space.shape != (expected,):
            raise ConfigError(
                f"agents.load: the model observes {space.shape[0]} entries, the env gives {expected} (oracle "
                f"observations on one side only?); load it on an env configured like its training env"
            )
        trained_mode = cfg.get("args", {}).get("action_mode", "motors")
        self.trained_mode = trained_mode
        if check_mode and trained_mode != self.config.action_mode:
            raise ConfigError(
                f"agents.load: the model was trained with action_mode={trained_mode!r}, the env has "
                f"{self.config.action_mode!r}"
            )
        self.deterministic = deterministic
        self._mean = self._var = None
        self._clip, self._eps = np.inf, 1e-8
        if stats_path is not None:
            with open(stats_path, "rb") as f:
                vn = pickle.load(f)
            if getattr(vn, "norm_obs", False):
                self._mean, self._var = vn.obs_rms.mean.copy(), vn.obs_rms.var.copy()
                self._clip, self._eps = vn.clip_obs, vn.epsilon
        self.config_json = cfg

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Observations (n, D) as the model saw them in training: mapped to its features (``agents.features``)
        if it used them, normalised with the run's VecNormalize statistics."""
        if self.feature_version:
            obs = features(obs, self.feature_version)
        if self._mean is None:
            return obs.astype(np.float32)
        z = (obs - self._mean) / np.sqrt(self._var + self._eps)
        return np.clip(z, -self._clip, self._clip).astype(np.float32)

    def _actions(self, idx, obs, truth):
        actions, _ = self.model.predict(self.normalize(obs), deterministic=self.deterministic)
        return np.clip(np.asarray(actions, dtype=np.float32).reshape(len(idx), 4), -1.0, 1.0)


class ShippedPPO(LearnedPolicy):
    """``agents.make("ppo", env)``: the shipped PPO model for the env's action mode (``ppo_motors`` for
    ``"motors"``, ``ppo_residual`` for ``"residual"``; ``path=`` loads another run)."""

    name = "ppo"

    def __init__(self, env, path=None, deterministic: bool = True) -> None:
        if path is None:
            mode = getattr(getattr(env, "unwrapped", env), "config", None)
            mode = getattr(mode, "action_mode", "motors")
            path = shipped_model("ppo" if mode == "motors" else "ppo_residual")
        super().__init__(env, path, deterministic=deterministic)


class ResidualLearnedPolicy(Policy):
    """``agents.make("ppo_residual", env)``: a residual model over its base policy as *one* policy.

    On a motors-mode env it flies ``clip(F_base + a_res residual_scale F_max, 0, F_max)`` (exactly what the
    residual-mode env applies), where ``F_base`` comes from its own base policy (named in the model's
    ``config.json``, e.g. ``smo_ftc``, designed for this env) and ``a_res`` from the model; on a residual-mode env
    it returns the model's correction alone (the env adds the base). ``path=`` loads another residual run.
    """

    name = "ppo_residual"

    def __init__(self, env, path=None, deterministic: bool = True) -> None:
        super().__init__(env)
        self.learned = LearnedPolicy(env, shipped_model("ppo_residual") if path is None else path,
                                     deterministic=deterministic, check_mode=False)  # fmt: skip
        if self.learned.trained_mode != "residual":
            raise ConfigError(f"{self.name}: {self.learned.path} was trained with action_mode="
                              f"{self.learned.trained_mode!r}, not 'residual'")  # fmt: skip
        self.composed = self.config.action_mode == "motors"
        self.base = None
        if self.composed:
            from . import make

            base = self.learned.config_json.get("args", {}).get("base", "smo_ftc")
            self.base = make(base, env)
        self.scale = float(self.learned.config_json.get("residual_scale", self.config.residual_scale))

    def reset(self, seed: int | None = None, slots=None) -> None:
        super().reset(seed=seed, slots=slots)
        if getattr(self, "base", None) is not None:
            self.base.reset(seed=seed, slots=slots)

    def _actions(self, idx, obs, truth):
        correction = self.learned._actions(idx, obs, None)
        if not self.composed:
            return correction
        base = (self.base._actions(idx, obs, None).astype(np.float64) + 1.0) * (0.5 * self.fmax)
        thrust = np.clip(base + correction.astype(np.float64) * (self.scale * self.fmax), 0.0, self.fmax)
        return np.clip(thrust * (2.0 / self.fmax) - 1.0, -1.0, 1.0).astype(np.float32)

    def diagnostics(self):
        return self.base.diagnostics() if self.base is not None else {}

    def fault_estimates(self):
        return self.base.fault_estimates() if self.base is not None else None


def load(path, env, deterministic: bool = True) -> Policy:
    """A policy from a ``baselines/train.py`` run folder or model ``.zip`` for ``env`` (any face): a
    :class:`LearnedPolicy`, or, for a residual run on a motors-mode env, the run composed with its base policy
    (:class:`ResidualLearnedPolicy`), so every run can be flown and compared on the same env."""
    _, _, cfg = _find(Path(path))
    mode = getattr(getattr(env, "unwrapped", env), "config", None)
    if cfg.get("args", {}).get("action_mode") == "residual" and getattr(mode, "action_mode", None) == "motors":
        return ResidualLearnedPolicy(env, path=path, deterministic=deterministic)
    return LearnedPolicy(env, path, deterministic=deterministic)
