"""The training configuration of ``baselines.train``: ``configs/train.toml`` with a ``--config`` file merged over
it, every section, key, type and range checked before any compute.

A bad value is a :class:`TrainConfigError` whose message names the offending key as ``[section] key``, the value
and what is expected; ``baselines.train`` reports it as a usage error (exit status 2).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

DEFAULT_CONFIG = Path(__file__).with_name("configs") / "train.toml"
ALGOS = ("ppo", "sac", "td3", "recurrent_ppo")
TRAIN_SPLIT, EVAL_SPLIT = "train", "validation"
"""The splits (``swarm_env.splits``) of a run's training envs and of its held-out evaluations; the benchmark's
episodes are the third, ``"test"`` (``baselines.plan.DEFAULT_SPLIT``)."""
POLICY_OVERRIDES = ("residual_scale",)
"""``[env]`` keys the held-out evaluations keep: part of the policy, which ``agents.load`` applies on the benchmark
too (the rest, the reward's shape among them, shape training only)."""
SPLITS_SCHEME = "swarm_env.splits/1"
"""The scheme a run's ``"splits"`` record refers to: ``SeedSequence(seed, spawn_key=(SPLIT_KEYS[split], k))``."""


def split_record(seed: int, num_envs: int, eval_episodes: int) -> dict:
    """The ``"splits"`` entry of a run's ``config.json``: which episodes it trained on and evaluated during
    training (and so which a benchmark can score it on without overlap: the ``"test"`` split's)."""
    return {
        "scheme": SPLITS_SCHEME,
        "train": {
            "split": TRAIN_SPLIT,
            "seed": seed,
            "envs": num_envs,
            "episodes": f"env k starts with episode_seed('{TRAIN_SPLIT}', {seed}, k), k < {num_envs}; its later "
            "episodes continue that episode's generators",
        },
        "validation": {"split": EVAL_SPLIT, "seed": seed, "episodes": eval_episodes},
        "disjoint_from": "test",
    }


def trained_split(run_config: dict) -> str | None:
    """The split a run (its ``config.json``) trained on: ``"train"``, or None for a run of a version before splits
    (trained on the plain seeds ``seed + k``, outside every split, as are the shipped models of that version)."""
    rec = run_config.get("splits") or next(
        (r["splits"] for r in run_config.get("resumed", []) if isinstance(r, dict) and "splits" in r), None
    )
    return rec["train"]["split"] if isinstance(rec, dict) else None


def validation_overrides(overrides: dict) -> dict:
    """The ``[env]`` overrides the held-out evaluations fly with: the benchmark's scenario as named, so only
    :data:`POLICY_OVERRIDES` (the rest, the training reward's shape among them, shape training only)."""
    return {k: v for k, v in overrides.items() if k in POLICY_OVERRIDES}


class TrainConfigError(ValueError):
    """A training config file or value is invalid (the message names the key)."""


# kinds of hyperparameter values: an integer >= the bound, a number in a range, a flag, or SAC's "auto" forms
POS_INT, NONNEG_INT, STEPS = ("int", 1), ("int", 0), ("int", -1)
POSITIVE, NONNEG, UNIT, REAL = ("real", "> 0"), ("real", ">= 0"), ("real", "(0, 1]"), ("real", "any")
FLAG, AUTO_OR_NONNEG, AUTO_OR_REAL = ("bool",), ("auto", ">= 0"), ("auto", "any")

_COMMON = {
    "learning_rate": POSITIVE,
    "gamma": UNIT,
    "batch_size": POS_INT,
    "stats_window_size": POS_INT,
    "policy_kwargs": ("table",),
}
_OFF_POLICY = {
    **_COMMON,
    "buffer_size": POS_INT,
    "learning_starts": NONNEG_INT,
    "tau": UNIT,
    "train_freq": POS_INT,
    "gradient_steps": STEPS,
    "optimize_memory_usage": FLAG,
    "n_steps": POS_INT,
}
HYPERPARAMETERS = {
    "ppo": {
        **_COMMON,
        "n_steps": POS_INT,
        "n_epochs": POS_INT,
        "gae_lambda": UNIT,
        "clip_range": POSITIVE,
        "clip_range_vf": POSITIVE,
        "normalize_advantage": FLAG,
        "ent_coef": NONNEG,
        "vf_coef": NONNEG,
        "max_grad_norm": POSITIVE,
        "use_sde": FLAG,
        "sde_sample_freq": STEPS,
        "target_kl": POSITIVE,
    },
    "sac": {
        **_OFF_POLICY,
        "ent_coef": AUTO_OR_NONNEG,
        "target_update_interval": POS_INT,
        "target_entropy": AUTO_OR_REAL,
        "use_sde": FLAG,
        "sde_sample_freq": STEPS,
        "use_sde_at_warmup": FLAG,
    },
    "td3": {**_OFF_POLICY, "policy_delay": POS_INT, "target_policy_noise": NONNEG, "target_noise_clip": NONNEG},
}
HYPERPARAMETERS["recurrent_ppo"] = HYPERPARAMETERS["ppo"]  # sb3_contrib.RecurrentPPO takes PPO's arguments
"""SB3 keyword arguments a config's ``[ppo]``/``[sac]``/``[td3]`` table may set, with the kind of each value."""

POLICY_KWARGS = {
    "net_arch": ("net_arch",),
    "log_std_init": REAL,
    "ortho_init": FLAG,
    "n_critics": POS_INT,
    "share_features_extractor": FLAG,
    # recurrent_ppo (sb3_contrib.RecurrentPPO's MlpLstmPolicy)
    "lstm_hidden_size": POS_INT,
    "n_lstm_layers": POS_INT,
    "shared_lstm": FLAG,
    "enable_critic_lstm": FLAG,
}
SECTIONS = {
    "normalize": {"norm_obs": FLAG, "norm_reward": FLAG, "clip_obs": POSITIVE, "gamma": UNIT},
    "init": {"motors_at_hover": FLAG, "residual_at_zero": FLAG},
    "vec": {"stagger_resets": FLAG},
    "features": {"version": ("features",), "observer": FLAG, "history": NONNEG_INT},
    "imitation": {
        "expert": ("expert",),
        "expert_integrators": FLAG,
        "iterations": POS_INT,
        "steps": POS_INT,
        "num_envs": POS_INT,
        "epochs": POS_INT,
        "batch_size": POS_INT,
        "learning_rate": POSITIVE,
        "beta": UNIT,
        "critic_rollouts": NONNEG_INT,
        "anchor_steps": NONNEG_INT,
        "scenarios": ("scenarios",),
    },
}
"""The other tables and their keys (``[env]`` is checked by ``swarm_env.make_scenario``)."""


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: Path | None) -> dict:
    """The default configuration with ``path`` (TOML) merged over it, checked (:func:`check_config`)."""
    cfg = tomllib.loads(DEFAULT_CONFIG.read_text())
    cfg.setdefault("env", {})
    if path is not None:
        try:
            extra = tomllib.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise TrainConfigError(f"cannot read --config {path}: {e}") from None
        for name, table in extra.items():  # a non-table must not be merged away silently
            if not isinstance(table, dict):
                raise TrainConfigError(f"{path}: {name} = {table!r} must be a table ([{name}] with keys)")
        cfg = _merge(cfg, extra)
    check_config(cfg)
    return cfg


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(where: str, value, kind: tuple) -> None:
    """A :class:`TrainConfigError` naming ``where`` when ``value`` is not of ``kind``."""
    tag = kind[0]
    if tag == "int":
        ok, want = _is_int(value) and value >= kind[1], f"an integer >= {kind[1]}"
    elif tag == "real":
        bound = kind[1]
        ok = _is_real(value) and {
            "> 0": lambda x: x > 0,
            ">= 0": lambda x: x >= 0,
            "(0, 1]": lambda x: 0 < x <= 1,
            "any": lambda x: True,
        }[bound](value)
        want = "a finite number" + ("" if bound == "any" else f" {bound}" if bound[0] in "<>" else f" in {bound}")
    elif tag == "bool":
        ok, want = isinstance(value, bool), "true or false"
    elif tag == "auto":
        text_ok = isinstance(value, str) and (value == "auto" or value.startswith("auto_"))
        ok = text_ok or (_is_real(value) and (kind[1] == "any" or value >= 0))
        want = f'"auto" or a finite number{" >= 0" if kind[1] != "any" else ""}'
    elif tag == "table":
        ok, want = isinstance(value, dict), "a table"
    elif tag == "net_arch":
        layers = list(value.values()) if isinstance(value, dict) else [value]
        ok = all(isinstance(x, list) and x and all(_is_int(n) and n >= 1 for n in x) for x in layers)
        want = "a list of layer sizes (integers >= 1), or a table of such lists (pi, vf / qf)"
    elif tag == "expert":
        from agents.classical import CLASSICAL_POLICIES

        ok, want = value in ("", *CLASSICAL_POLICIES), f'"" (no imitation) or one of {sorted(CLASSICAL_POLICIES)}'
    elif tag == "scenarios":
        from swarm_env.scenarios import scenarios

        names = scenarios()
        ok = isinstance(value, list) and all(isinstance(x, str) and x in names for x in value)
        ok = ok and len(set(value)) == len(value)
        want = f"a list of distinct scenario names (of {list(names)})"
    else:  # features
        from agents.features import VERSIONS

        ok, want = value in ("", *VERSIONS), f'one of {["", *sorted(VERSIONS)]} ("" for the raw observation)'
    if not ok:
        kind_of = f" ({type(value).__name__})" if not isinstance(value, (int, float)) else ""
        raise TrainConfigError(f"{where} must be {want}, got {value!r}{kind_of}")


def _check_table(name: str, table, spec: dict) -> None:
    if not isinstance(table, dict):
        raise TrainConfigError(f"[{name}] must be a table, got {name} = {table!r}")
    for key, value in table.items():
        if key not in spec:
            raise TrainConfigError(f"[{name}] {key}: unknown key; valid keys are {', '.join(sorted(spec))}")
        _check(f"[{name}] {key}", value, spec[key])


def check_config(cfg: dict) -> None:
    """Every table and key of a merged config: known, of the right type and range (:data:`HYPERPARAMETERS`,
    :data:`POLICY_KWARGS`, :data:`SECTIONS`); ``[env]`` a table (its keys are scenario fields)."""
    valid = {*HYPERPARAMETERS, *SECTIONS, "env"}
    for name in cfg:
        if name not in valid:
            raise TrainConfigError(f"[{name}]: unknown table; valid tables are {', '.join(sorted(valid))}")
    for algo, spec in HYPERPARAMETERS.items():
        _check_table(algo, cfg.get(algo, {}), spec)
        _check_table(f"{algo}.policy_kwargs", cfg.get(algo, {}).get("policy_kwargs", {}), POLICY_KWARGS)
    for name, spec in SECTIONS.items():
        _check_table(name, cfg.get(name, {}), spec)
        missing = sorted(set(spec) - set(cfg.get(name, {})))
        if missing:
            raise TrainConfigError(f"[{name}] misses {missing}")
    if not isinstance(cfg.get("env", {}), dict):
        raise TrainConfigError(f"[env] must be a table, got env = {cfg['env']!r}")
    from swarm_env.errors import ConfigError

    try:
        input_spec(cfg)
    except ConfigError as e:
        raise TrainConfigError(f"[features] {str(e).removeprefix('agents.inputs: ')}") from None


def input_spec(cfg: dict):
    """The policy inputs (:class:`agents.inputs.InputSpec`) of a merged config's ``[features]`` table."""
    from agents.inputs import InputSpec

    return InputSpec.of(cfg["features"])
