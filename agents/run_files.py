"""The files of a learned-policy run in data-only formats: reading them runs no code from the folder.

A run folder (``baselines.train``) or a shipped model (``agents/models/<name>/``) holds

* ``config.json``: the run's configuration (JSON), with ``"network"`` (:func:`network_spec`): what rebuilds the
  policy network (algorithm, SB3 policy class and its keyword arguments, observation shape, action bounds);
* ``policy.pt``: the network's weights, ``torch.save`` of a dict of tensors, numbers and strings (:func:`save_policy`),
  read with ``torch.load(weights_only=True)``: torch's restricted unpickler, which builds tensors, numbers, strings
  and containers only and refuses any other object, so no code from the file runs;
* ``vecnormalize.npz``: the normalisation statistics (observation and return running mean and variance, clip and
  epsilon), numpy arrays read with ``numpy.load(allow_pickle=False)``.

Checkpoints (``checkpoints/rl_model_<steps>_steps.pt`` with ``rl_model_vecnormalize_<steps>_steps.npz``) and the
best model (``eval/best_model.pt`` with ``eval/best_vecnormalize.npz``) have the same formats; a checkpoint's ``.pt``
also holds the optimiser state and counters that ``baselines.train --resume`` needs. Every pair is written
statistics first, weights last, each file atomically (a temporary name in the same folder, then ``os.replace``),
and both record the step count, so a reader sees whole files of one save or a clear error.

SB3's own ``model.zip`` and ``vecnormalize.pkl`` are pickles (the zip's ``data`` entry is cloudpickle): reading
them can run any code they contain. :func:`read_pickled` reads them only for a caller that trusts the folder
(``agents.load(..., trust_pickles=True)``, ``python -m baselines.ship --convert``); SECURITY.md.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_env.errors import ConfigError

FORMAT = "swarm-policy/1"
"""The ``format`` entry of every ``policy.pt`` (a different value is refused)."""

POLICY, STATISTICS, CONFIG = "policy.pt", "vecnormalize.npz", "config.json"
SB3_MODEL, SB3_STATISTICS = "model.zip", "vecnormalize.pkl"
"""SB3's pickled files (written beside the data-only ones for SB3 users; never read without trust)."""

ALGOS = ("ppo", "sac", "td3", "recurrent_ppo")
RECURRENT = ("recurrent_ppo",)
"""The algorithms whose policy has a state per slot (an LSTM: ``sb3_contrib.RecurrentPPO``)."""
POLICY_ALIAS = {"recurrent_ppo": "MlpLstmPolicy"}
"""The SB3 policy alias of each algorithm's networks (``"MlpPolicy"`` where not listed)."""
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Identity")
"""``torch.nn`` activations a network spec may name (``activation_fn``)."""

_STAT_KEYS = (
    "obs_mean",
    "obs_var",
    "obs_count",
    "ret_mean",
    "ret_var",
    "ret_count",
    "clip_obs",
    "clip_reward",
    "epsilon",
    "gamma",
    "norm_obs",
    "norm_reward",
    "num_timesteps",
)
_CHECKPOINT = re.compile(r"rl_model_(\d+)_steps")


class PickleRefused(ConfigError):
    """A model folder holds only pickled files and the caller did not opt in with ``trust_pickles=True``."""


@dataclass(frozen=True)
class RunFiles:
    """Where a model's files are: ``weights`` (``.pt``, or SB3's ``.zip`` when ``pickled``), its ``statistics``
    (``.npz``/``.pkl``, None if absent) and the run's ``config`` (None if absent)."""

    weights: Path
    statistics: Path | None
    config: Path | None
    pickled: bool


def _fail(path: Path, what: str) -> ConfigError:
    return ConfigError(f"agents.load: {str(path)!r}: {what}")


def statistics_of(weights: Path) -> Path:
    """The statistics file saved with the weights file ``weights`` (the suffix follows the weights': ``.npz`` for
    ``.pt``, ``.pkl`` for SB3's ``.zip``)."""
    suffix = ".npz" if weights.suffix == ".pt" else ".pkl"
    if weights.parent.name == "checkpoints":
        m = _CHECKPOINT.fullmatch(weights.stem)
        if m is None:
            raise _fail(
                weights,
                f"a checkpoint must be named rl_model_<steps>_steps{weights.suffix} (as "
                f"baselines.train writes it), so that its statistics file can be found",
            )
        return weights.with_name(f"rl_model_vecnormalize_{m.group(1)}_steps{suffix}")
    if weights.parent.name == "eval" and weights.stem == "best_model":
        return weights.with_name("best_vecnormalize" + suffix)
    return weights.with_name(Path(STATISTICS).stem + suffix)


def locate(path: Path) -> RunFiles:
    """The files of a run folder, a weights file (``policy.pt``, a checkpoint, ``eval/best_model.pt``) or SB3's
    ``model.zip`` of one; the data-only files when a folder has both kinds."""
    path = Path(path)
    if path.is_dir():
        if (path / POLICY).is_file():
            weights = path / POLICY
        elif (path / SB3_MODEL).is_file():
            weights = path / SB3_MODEL
        else:
            raise _fail(
                path, f"a run folder needs {POLICY} (or SB3's {SB3_MODEL}); train one with python -m baselines.train"
            )
        run = path
    elif path.is_file() and path.suffix in (".pt", ".zip"):
        weights, run = path, path.parent.parent if path.parent.name in ("checkpoints", "eval") else path.parent
    elif path.suffix in (".pt", ".zip"):
        raise _fail(path, "no such file")
    else:
        raise _fail(path, "neither a run folder nor a weights file (.pt, or SB3's .zip)")
    stats = statistics_of(weights)
    cfg = run / CONFIG
    return RunFiles(
        weights, stats if stats.is_file() else None, cfg if cfg.is_file() else None, weights.suffix == ".zip"
    )


def refuse_pickles(files: RunFiles) -> None:
    """:class:`PickleRefused` for pickled files: what, why, and the two ways on."""
    names = ", ".join(str(p) for p in (files.weights, files.statistics) if p is not None)
    raise PickleRefused(
        f"agents.load: {names} are pickles (SB3's model.zip stores its 'data' entry with cloudpickle, "
        f"vecnormalize.pkl is a pickle): loading them runs any code they contain, and this folder has no data-only "
        f"{POLICY}. If you trust where it came from, convert it once with `python -m baselines.ship --convert "
        f"{files.weights.parent}` (writes {POLICY} and {STATISTICS} beside), or load it with "
        f"agents.load(path, env, trust_pickles=True); see SECURITY.md"
    )


# ----------------------------------------------------------------------------------------------- reading
def read_config(path: Path | None) -> dict:
    """A run's ``config.json`` as a dict ({} when ``path`` is None); a :class:`ConfigError` naming the file when it
    is not JSON or not an object."""
    if path is None:
        return {}
    try:
        cfg = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise _fail(path, f"not a JSON file ({e}); restore the run's config.json") from None
    if not isinstance(cfg, dict):
        raise _fail(path, f"must hold a JSON object, got a {type(cfg).__name__}; restore the run's config.json")
    for key in ("args", "features", "network"):
        if not isinstance(cfg.get(key, {}), dict):
            raise _fail(path, f"{key!r} must be a JSON object, got {cfg[key]!r}")
    return cfg


def read_policy(path: Path) -> dict:
    """A ``policy.pt`` (or checkpoint) as a dict: ``format``, ``algo``, ``num_timesteps``, ``parameters`` (name ->
    state dict, ``"policy"`` always), ``variables`` (name -> tensor) and ``counters``. Read with
    ``torch.load(weights_only=True)``: an object other than tensors, numbers, strings and containers is refused."""
    import torch

    if tuple(int(x) for x in re.findall(r"\d+", torch.__version__)[:2]) < (2, 6):
        raise _fail(
            path, f"torch {torch.__version__}'s weights_only loader is not safe (CVE-2025-32434); install torch >= 2.6"
        )
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types (UnpicklingError, RuntimeError, EOFError, ...)
        raise _fail(
            path,
            f"not a weights file that loads without running code ({type(e).__name__}: "
            f"{str(e).splitlines()[0] if str(e) else ''}); it may be truncated or not "
            f"written by baselines.train",
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise _fail(
            path,
            f"not a {FORMAT!r} weights file (format {got!r}); write it with baselines.train or "
            f"python -m baselines.ship --convert",
        )
    params = blob.get("parameters")
    if not (isinstance(params, dict) and isinstance(params.get("policy"), dict)):
        raise _fail(path, "has no 'parameters' -> 'policy' state dict")
    for name, t in params["policy"].items():
        if not isinstance(t, torch.Tensor) or not bool(torch.isfinite(t).all()):
            raise _fail(path, f"weight {name!r} is not a finite tensor")
    if not isinstance(blob.get("num_timesteps"), int) or blob["num_timesteps"] < 0:
        raise _fail(path, f"'num_timesteps' must be an integer >= 0, got {blob.get('num_timesteps')!r}")
    return blob


def read_statistics(path: Path) -> dict:
    """A ``vecnormalize.npz`` as a dict of numpy arrays (``numpy.load(allow_pickle=False)``), checked: every key
    present, the observation mean and variance finite (variance >= 0) of one shape."""
    try:
        with np.load(path, allow_pickle=False) as z:
            stats = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - zipfile, numpy and OS errors of a truncated or foreign file
        raise _fail(
            path,
            f"not a statistics file that loads without running code ({type(e).__name__}: {e}); "
            f"it may be truncated; take the statistics saved with the same model",
        ) from None
    missing = [k for k in _STAT_KEYS if k not in stats]
    if missing:
        raise _fail(path, f"misses {missing}; not written by baselines.train")
    mean, var = stats["obs_mean"], stats["obs_var"]
    if mean.shape != var.shape or mean.ndim != 1 or not (np.isfinite(mean).all() and np.isfinite(var).all()):
        raise _fail(path, "obs_mean and obs_var must be finite vectors of one length")
    if (var < 0).any() or not (float(stats["clip_obs"]) > 0 and 0 < float(stats["epsilon"]) < 1):
        raise _fail(path, "obs_var must be >= 0, clip_obs > 0 and epsilon in (0, 1)")
    return stats


def read_pickled(files: RunFiles, algo: str | None):
    """TRUSTED FOLDERS ONLY: SB3's ``model.zip`` (unpickles its ``data`` entry) and ``vecnormalize.pkl``
    (unpickles it) as ``(network, statistics dict or None, num_timesteps, network spec)``."""
    import pickle

    classes = algo_classes()
    last = None
    for cls in [classes[algo]] if algo in classes else list(classes.values()):
        try:
            model = cls.load(files.weights, device="cpu")
            break
        except Exception as e:  # noqa: BLE001 - the zip names its own class; try the others before failing
            last = e
    else:
        raise _fail(files.weights, f"cannot load as PPO, SAC, TD3 or RecurrentPPO: {last}")
    stats = None
    if files.statistics is not None:
        with open(files.statistics, "rb") as f:
            stats = statistics_dict(pickle.load(f), model.num_timesteps)
    return model.policy, stats, int(model.num_timesteps), network_spec(model)


def algo_classes() -> dict:
    """SB3 (and sb3-contrib) algorithm classes by ``baselines.train`` name."""
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3, "recurrent_ppo": RecurrentPPO}


# ----------------------------------------------------------------------------------------------- the network
def network_spec(model) -> dict:
    """What rebuilds ``model.policy`` without SB3's pickles: JSON (the ``"network"`` entry of ``config.json``)."""
    kwargs = {}
    for k, v in model.policy_kwargs.items():
        if k == "activation_fn":
            v = v.__name__
            if v not in ACTIVATIONS:
                raise ConfigError(f"network_spec: activation_fn {v!r} is not one of {ACTIVATIONS}")
        kwargs[k] = v
    algo = next(k for k, cls in algo_classes().items() if isinstance(model, cls))
    if algo in ("ppo", "recurrent_ppo"):  # on-policy algorithms pass use_sde to the policy beside policy_kwargs
        kwargs["use_sde"] = bool(model.use_sde)
    json.dumps(kwargs)  # a TypeError for anything that is not data
    return {
        "algo": algo,
        "policy_class": type(model.policy).__name__,
        "kwargs": kwargs,
        "observation_shape": list(model.observation_space.shape),
        "action_low": model.action_space.low.tolist(),
        "action_high": model.action_space.high.tolist(),
    }


def build_network(spec: dict, state_dict: dict, config: Path, weights: Path):
    """The SB3 policy module of ``spec`` (:func:`network_spec`, from the file ``config``) with the weights
    ``state_dict`` (from ``weights``), in eval mode. Errors name the file and what does not fit."""
    import gymnasium
    import torch

    where = config
    if not isinstance(spec, dict) or spec.get("algo") not in ALGOS:
        raise _fail(where, f"'network' must name an algorithm in {ALGOS}, got {spec!r}")
    cls = algo_classes()[spec["algo"]].policy_aliases[POLICY_ALIAS.get(spec["algo"], "MlpPolicy")]
    if spec.get("policy_class") != cls.__name__:
        raise _fail(
            where, f"network.policy_class must be {cls.__name__!r} for {spec['algo']}, got {spec.get('policy_class')!r}"
        )
    kwargs = dict(spec.get("kwargs", {}))
    if "activation_fn" in kwargs:
        if kwargs["activation_fn"] not in ACTIVATIONS:
            raise _fail(where, f"network.kwargs.activation_fn must be one of {ACTIVATIONS}")
        kwargs["activation_fn"] = getattr(torch.nn, kwargs["activation_fn"])
    try:
        shape = tuple(int(n) for n in spec["observation_shape"])
        low = np.asarray(spec["action_low"], dtype=np.float32)
        high = np.asarray(spec["action_high"], dtype=np.float32)
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, shape, np.float32)
        net = cls(obs_space, gymnasium.spaces.Box(low, high, dtype=np.float32), lambda _: 0.0, **kwargs)
    except (KeyError, TypeError, ValueError, RuntimeError, AssertionError) as e:
        raise _fail(where, f"'network' does not describe a network ({type(e).__name__}: {e})") from None
    try:
        net.load_state_dict(state_dict, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise _fail(weights, f"the weights do not fit the network of {config.name}'s 'network' ({e})") from None
    net.set_training_mode(False)
    return net


# ----------------------------------------------------------------------------------------------- writing
def atomic_write(path: Path, write) -> None:
    """``write(tmp)`` to a temporary name beside ``path``, flushed to disk, then ``os.replace`` onto ``path``: a
    reader (or a crash) sees the old file or the new one, never part of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> None:
    """:func:`atomic_write` of a text file."""
    atomic_write(path, lambda tmp: tmp.write_text(text))


def statistics_dict(vn, num_timesteps: int) -> dict:
    """A ``VecNormalize``'s statistics as the arrays of ``vecnormalize.npz``."""
    return {
        "obs_mean": np.asarray(vn.obs_rms.mean, np.float64),
        "obs_var": np.asarray(vn.obs_rms.var, np.float64),
        "obs_count": np.float64(vn.obs_rms.count),
        "ret_mean": np.asarray(vn.ret_rms.mean, np.float64),
        "ret_var": np.asarray(vn.ret_rms.var, np.float64),
        "ret_count": np.float64(vn.ret_rms.count),
        "clip_obs": np.float64(vn.clip_obs),
        "clip_reward": np.float64(vn.clip_reward),
        "epsilon": np.float64(vn.epsilon),
        "gamma": np.float64(vn.gamma),
        "norm_obs": np.bool_(vn.norm_obs),
        "norm_reward": np.bool_(vn.norm_reward),
        "num_timesteps": np.int64(num_timesteps),
    }


def save_statistics(stats: dict, path: Path) -> None:
    """Write :func:`statistics_dict` arrays as ``.npz`` (atomically)."""

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **stats)

    atomic_write(path, write)


def restore_statistics(vn, stats: dict) -> None:
    """Set a ``VecNormalize``'s statistics from :func:`read_statistics` (``baselines.train --resume``)."""
    vn.obs_rms.mean, vn.obs_rms.var = stats["obs_mean"].copy(), stats["obs_var"].copy()
    vn.obs_rms.count = float(stats["obs_count"])
    vn.ret_rms.mean, vn.ret_rms.var = stats["ret_mean"].copy(), stats["ret_var"].copy()
    vn.ret_rms.count = float(stats["ret_count"])
    vn.clip_obs, vn.clip_reward = float(stats["clip_obs"]), float(stats["clip_reward"])
    vn.epsilon, vn.gamma = float(stats["epsilon"]), float(stats["gamma"])
    vn.norm_obs, vn.norm_reward = bool(stats["norm_obs"]), bool(stats["norm_reward"])


def save_policy(path: Path, algo: str, num_timesteps: int, policy_state: dict, training=None) -> None:
    """Write the weights ``policy_state`` (a state dict) as ``policy.pt`` (atomically); ``training`` (a checkpoint)
    adds the model's other state dicts (optimisers), tensors and counters: :func:`training_state`."""
    import torch

    blob = {
        "format": FORMAT,
        "algo": algo,
        "num_timesteps": int(num_timesteps),
        "parameters": {"policy": policy_state},
        "variables": {},
        "counters": {},
    }
    if training is not None:
        blob.update(training)
        blob["parameters"] = {**training["parameters"], "policy": policy_state}
    atomic_write(path, lambda tmp: torch.save(blob, tmp))


def training_state(model) -> dict:
    """What ``--resume`` restores besides the weights: every state dict (optimisers), SB3's saved tensors (SAC's
    entropy coefficient) and counters."""
    _, variables = model._get_torch_save_params()
    names = {"_n_updates", "_episode_num"}
    return {
        "parameters": model.get_parameters(),
        "variables": {v: _attr(model, v).detach().clone() for v in variables},
        "counters": {k: int(getattr(model, k)) for k in names if hasattr(model, k)},
    }


def restore_training(model, blob: dict, where: Path) -> None:
    """Load a checkpoint's :func:`training_state` into a freshly built ``model`` (``--resume``)."""
    try:
        model.set_parameters(blob["parameters"], exact_match=True, device="cpu")
        for name, t in blob.get("variables", {}).items():
            _attr(model, name).data.copy_(t)
    except (ValueError, KeyError, RuntimeError, AttributeError) as e:
        raise _fail(where, f"does not fit the run's model: {e}") from None
    model.num_timesteps = blob["num_timesteps"]
    for k, v in blob.get("counters", {}).items():
        setattr(model, k, int(v))


def _attr(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's name ``rl_model_<steps>_steps.pt``."""
    m = _CHECKPOINT.fullmatch(Path(path).stem)
    if m is None:
        raise ConfigError(f"{str(path)!r} is not named rl_model_<steps>_steps.pt")
    return int(m.group(1))


def finite_fraction(value, where: Path, key: str) -> float:
    """A config value in (0, 1] (``residual_scale``), else a :class:`ConfigError` naming the file and key."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and 0 < value <= 1
    if not ok:
        raise _fail(where, f"{key} must be a number in (0, 1] (a fraction of F_max), got {value!r}")
    return float(value)
