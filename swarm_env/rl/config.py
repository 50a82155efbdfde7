"""Training configurations: one YAML file per algorithm, one section per env id.

The layout follows rl-baselines3-zoo's ``hyperparams/<algo>.yml``: a top-level mapping
from env id to a flat section that mixes *run* keys (how to build and drive the
training) with the algorithm's own constructor arguments::

    EnergeticSwarmPointMass-v0:
      n_timesteps: 200000        # run keys (RUN_KEYS) ...
      n_envs: 2
      normalize: {norm_obs: true, norm_reward: true}
      learning_rate: 3.0e-4      # ... and PPO(...) arguments (ALGO_KEYS["ppo"])
      policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
      action_mode_overrides:     # merged over the section for one action mode
        residual: {policy_kwargs: {log_std_init: -2.0}}

Every key and value is checked here, before anything is built or trained: an unknown
key or a value of the wrong type raises :class:`ConfigError` naming the key, the
value and what is allowed. The packaged files are ``agents/ppo.yml``
and ``agents/sac.yml``; ``--config FILE`` replaces the packaged file by one in the same
format. This module imports neither stable-baselines3 nor torch.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from swarm_env.errors import ConfigError, InvalidValueError
from swarm_env.validation import choice, integer, number

__all__ = [
    "ALGOS",
    "ALGO_KEYS",
    "ACTIVATIONS",
    "ConfigError",
    "ENV_IDS",
    "RUN_KEYS",
    "TrainConfig",
    "algo_class",
    "check_algo",
    "check_env_id",
    "config_path",
    "load_config",
    "parse_overrides",
]

#: Algorithms that ``train`` knows (lower-case names, as on the command line).
ALGOS = ("ppo", "sac")
#: Env ids with a section in the packaged configurations.
ENV_IDS = ("EnergeticSwarmPointMass-v0", "EnergeticSwarm-v0")
#: ``policy_kwargs.activation_fn`` names and the torch.nn classes they stand for.
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


# ----------------------------------------------------------------------------- value checks

Check = Callable[[str, Any], Any]


def _shared(check: Callable[..., Any], name: str, value: Any, *args: Any, hint: str = "") -> Any:
    """``check(name, value, *args)`` of :mod:`swarm_env.validation`, failing as a
    :class:`ConfigError` (with ``hint`` appended) so a file's errors have one class."""
    try:
        return check(name, value, *args)
    except InvalidValueError as exc:
        raise ConfigError(f"{exc}{hint}") from None


def _integer(minimum: int) -> Check:
    def check(name: str, value: Any) -> int:
        if isinstance(value, float) and value.is_integer():  # YAML reads 1.0e5 as a float
            value = int(value)
        hint = (
            " (PyYAML reads 1e5 as a string: write 100000 or 1.0e5)"
            if isinstance(value, str)
            else ""
        )
        return _shared(integer, name, value, minimum, hint=hint)

    check.__doc__ = f"integer >= {minimum}"
    return check


def _real(low: float, high: float = math.inf, *, low_open: bool = False) -> Check:
    def check(name: str, value: Any) -> float:
        if isinstance(value, str):  # a YAML string is no number, even one float() reads
            raise ConfigError(
                f"{name} must be a number, got {value!r} (PyYAML reads 3e-4 as a string: "
                "write 3.0e-4)"
            )
        return _shared(lambda n, v: number(n, v, low, high, lo_open=low_open), name, value)

    return check


def _optional(inner: Check) -> Check:
    def check(name: str, value: Any) -> Any:
        return None if value is None else inner(name, value)

    return check


def _boolean(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    return value


def _one_of(*allowed: str) -> Check:
    def check(name: str, value: Any) -> str:
        return _shared(choice, name, value, allowed)

    return check


def _schedule(low: float) -> Check:
    """A number or ``"lin_<number>"`` (linear decay to 0 over training, zoo style)."""
    real = _real(low, low_open=True)

    def check(name: str, value: Any) -> float | str:
        if isinstance(value, str) and value.startswith("lin_"):
            try:
                real(name, float(value[4:]))
            except ValueError:
                raise ConfigError(
                    f"{name} must be a number > {low} or 'lin_<number>', got {value!r}"
                ) from None
            return value
        return real(name, value)

    return check


def _ent_coef(name: str, value: Any) -> float | str:
    """SAC's ``ent_coef``: a number >= 0, ``"auto"`` or ``"auto_<initial value>"``."""
    if value == "auto":
        return value
    if isinstance(value, str) and value.startswith("auto_"):
        try:
            if float(value[5:]) > 0:
                return value
        except ValueError:
            pass
        raise ConfigError(f"{name} must be >= 0, 'auto' or 'auto_<value > 0>', got {value!r}")
    return _real(0.0)(name, value)


def _target_entropy(name: str, value: Any) -> float | str:
    if value == "auto":
        return value
    try:
        return _real(-math.inf)(name, value)
    except ConfigError:
        raise ConfigError(f"{name} must be a finite number or 'auto', got {value!r}") from None


def _layers(name: str, value: Any) -> list[int]:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{name} must be a non-empty list of layer sizes, got {value!r}")
    return [_integer(1)(f"{name}[{i}]", v) for i, v in enumerate(value)]


def _net_arch(name: str, value: Any) -> list[int] | dict[str, list[int]]:
    if isinstance(value, dict):
        return _mapping(name, value, {"pi": _layers, "vf": _layers, "qf": _layers})
    return _layers(name, value)


def _mapping(name: str, value: Any, schema: Mapping[str, Check]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{name} must be a mapping, got {value!r}")
    unknown = sorted(set(value) - set(schema))
    if unknown:
        raise ConfigError(f"{name} has unknown key(s) {unknown}; allowed keys are {sorted(schema)}")
    return {k: schema[k](f"{name}.{k}", v) for k, v in value.items()}


_POLICY_KWARGS: dict[str, Check] = {
    "net_arch": _net_arch,
    "activation_fn": _one_of(*ACTIVATIONS),
    "log_std_init": _real(-20.0, 5.0),
    "ortho_init": _boolean,
    "full_std": _boolean,
    "squash_output": _boolean,
    "share_features_extractor": _boolean,
    "n_critics": _integer(1),
}

_NORMALIZE: dict[str, Check] = {
    "norm_obs": _boolean,
    "norm_reward": _boolean,
    "clip_obs": _real(0.0, low_open=True),
    "clip_reward": _real(0.0, low_open=True),
    "gamma": _real(0.0, 1.0, low_open=True),
}

_WRAPPER: dict[str, Check] = {
    "alive_bonus": _real(0.0),
    "reward_scale": _real(0.0, low_open=True),
    "limit_penalty": _real(0.0),
    "max_center_error": _real(0.0, low_open=True),
    "max_temperature_error": _real(0.0, low_open=True),
    "max_potential_error": _real(0.0, low_open=True),
}


def _floats(name: str, value: Any) -> list[float]:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{name} must be a non-empty list of numbers, got {value!r}")
    return [_real(0.0)(f"{name}[{i}]", v) for i, v in enumerate(value)]


def _entries(name: str, value: Any) -> list[int]:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{name} must be a non-empty list of action entries, got {value!r}")
    return [_integer(0)(f"{name}[{i}]", v) for i, v in enumerate(value)]


_PRETRAIN: dict[str, Check] = {
    "rounds": _integer(1),
    "n_envs": _integer(1),
    "steps": _integer(1),
    "epochs": _integer(1),
    "batch_size": _integer(1),
    "learning_rate": _real(0.0, low_open=True),
    "expert_fraction": _real(0.0, 1.0),
    "action_weights": _floats,
    "polish_epochs": _integer(0),
    "polish_learning_rate": _real(0.0, low_open=True),
    "refit_head": _boolean,
    "layer_fit": _boolean,
    "layer_entries": _entries,
    "critic_steps": _integer(0),
}

_LIMITS: dict[str, Check] = {
    key: _real(0.0, low_open=True)
    for key in ("center_rmse", "temperature_error", "potential_error", "effort")
}


def _normalize(name: str, value: Any) -> dict[str, Any] | bool:
    if isinstance(value, bool):
        return value
    return _mapping(name, value, _NORMALIZE)


def _env_kwargs(name: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{name} must be a mapping of gymnasium.make keywords, got {value!r}")
    if "action_mode" in value or "render_mode" in value:
        raise ConfigError(
            f"{name} must not set action_mode or render_mode (use --action-mode); "
            f"got keys {sorted(value)}"
        )
    return dict(value)


def _init_from(name: str, value: Any) -> str:
    """A shipped model's name or the path of a model zip (checked when training starts)."""
    if not isinstance(value, str) or not value:
        raise ConfigError(
            f"{name} must be a shipped model's name or a model file's path, got {value!r}"
        )
    return value


#: Run keys of a section (not passed to the algorithm) and their checks.
RUN_KEYS: dict[str, Check] = {
    "n_timesteps": _integer(1),
    "n_envs": _integer(1),
    "policy": _one_of("MlpPolicy", "SkipMlpPolicy", "CenterResidualPolicy"),
    "vec_env": _one_of("subproc", "dummy", "batched"),
    "normalize": _normalize,
    "env_kwargs": _env_kwargs,
    "max_episode_steps": _integer(1),
    "training_wrapper": lambda n, v: _mapping(n, v, _WRAPPER),
    "eval_freq": _integer(1),
    "n_eval_episodes": _integer(1),
    "eval_max_episode_steps": _integer(1),
    "checkpoint_freq": _integer(1),
    "torch_threads": _integer(1),
    "pretrain": _optional(lambda n, v: _mapping(n, v, _PRETRAIN)),
    "init_from": _optional(_init_from),
    "eval_select": _one_of("return", "targets"),
    "eval_limits": lambda n, v: _mapping(n, v, _LIMITS),
}

_COMMON: dict[str, Check] = {
    "learning_rate": _schedule(0.0),
    "batch_size": _integer(1),
    "gamma": _real(0.0, 1.0, low_open=True),
    "use_sde": _boolean,
    "sde_sample_freq": _integer(-1),
    "policy_kwargs": lambda n, v: _mapping(n, v, _POLICY_KWARGS),
}

#: Algorithm constructor arguments a section may set, per algorithm, and their checks.
ALGO_KEYS: dict[str, dict[str, Check]] = {
    "ppo": {
        **_COMMON,
        "n_steps": _integer(2),
        "n_epochs": _integer(1),
        "gae_lambda": _real(0.0, 1.0),
        "clip_range": _schedule(0.0),
        "clip_range_vf": _optional(_real(0.0, low_open=True)),
        "normalize_advantage": _boolean,
        "ent_coef": _real(0.0),
        "vf_coef": _real(0.0),
        "max_grad_norm": _real(0.0, low_open=True),
        "target_kl": _optional(_real(0.0, low_open=True)),
    },
    "sac": {
        **_COMMON,
        "buffer_size": _integer(1),
        "learning_starts": _integer(0),
        "tau": _real(0.0, 1.0, low_open=True),
        "train_freq": _integer(1),
        "gradient_steps": _integer(-1),
        "ent_coef": _ent_coef,
        "target_update_interval": _integer(1),
        "target_entropy": _target_entropy,
        "use_sde_at_warmup": _boolean,
    },
}

#: Defaults of the run keys (a section overrides any of them).
RUN_DEFAULTS: dict[str, Any] = {
    "n_timesteps": 100_000,
    "n_envs": 1,
    "policy": "MlpPolicy",
    "vec_env": "subproc",
    "normalize": False,
    "env_kwargs": {},
    "max_episode_steps": None,  # None: the registered TimeLimit (1800 steps)
    "training_wrapper": {},
    "eval_freq": 10_000,
    "n_eval_episodes": 3,
    "eval_max_episode_steps": None,  # None: max_episode_steps
    "checkpoint_freq": 50_000,
    "torch_threads": None,  # None: torch's default
    "pretrain": None,  # None: no behaviour cloning
    "init_from": None,  # None: new networks; else a model whose parameters start training
    "eval_select": "return",
    "eval_limits": {},
}


# ----------------------------------------------------------------------------- public


def check_algo(algo: Any) -> str:
    """``algo`` lower-cased if it is one of :data:`ALGOS`, else :class:`ConfigError`."""
    name = algo.lower() if isinstance(algo, str) else algo
    if name not in ALGOS:
        raise ConfigError(f"unknown algorithm {algo!r}; allowed: {list(ALGOS)}")
    return name


def check_env_id(env_id: Any) -> str:
    """``env_id`` if it is one of :data:`ENV_IDS`, else :class:`ConfigError`."""
    if env_id not in ENV_IDS:
        raise ConfigError(f"unknown env id {env_id!r}; allowed: {list(ENV_IDS)}")
    return env_id


def config_path(algo: str) -> Path:
    """Path of the packaged configuration file of ``algo``."""
    return Path(str(resources.files("swarm_env.agents") / f"{check_algo(algo)}.yml"))


@dataclass
class TrainConfig:
    """A checked configuration section for one (algorithm, env id, action mode).

    Attributes
    ----------
    algo, env_id, action_mode : str
    run : dict
        The run keys (:data:`RUN_KEYS`), defaults filled in.
    hyperparams : dict
        The algorithm's constructor arguments (:data:`ALGO_KEYS`), as written.
    source : str
        The file the section came from.
    """

    algo: str
    env_id: str
    action_mode: str
    run: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (written to ``train.json``)."""
        return {
            "algo": self.algo,
            "env_id": self.env_id,
            "action_mode": self.action_mode,
            "run": copy.deepcopy(self.run),
            "hyperparams": copy.deepcopy(self.hyperparams),
            "source": self.source,
        }

    @property
    def normalize(self) -> dict[str, Any] | None:
        """VecNormalize keywords, or None without normalisation."""
        norm = self.run["normalize"]
        if norm is False:
            return None
        out = {"norm_obs": True, "norm_reward": True}
        if isinstance(norm, dict):
            out.update(norm)
        out.setdefault("gamma", self.hyperparams.get("gamma", 0.99))
        return out


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base``; nested mappings are merged key by key."""
    out = copy.deepcopy(base)
    for key, val in over.items():
        if isinstance(val, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], val)
        else:
            out[key] = copy.deepcopy(val)
    return out


def _check_section(algo: str, section: Mapping[str, Any], where: str) -> tuple[dict, dict]:
    algo_keys = ALGO_KEYS[algo]
    allowed = set(RUN_KEYS) | set(algo_keys)
    unknown = sorted(set(section) - allowed)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {unknown} for {algo}; allowed run keys are "
            f"{sorted(RUN_KEYS)} and {algo} hyperparameters {sorted(algo_keys)}"
        )
    run = {k: RUN_KEYS[k](f"{where}: {k}", v) for k, v in section.items() if k in RUN_KEYS}
    hyper = {k: algo_keys[k](f"{where}: {k}", v) for k, v in section.items() if k in algo_keys}
    return run, hyper


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["key=value", ...]`` (values read as YAML) into a mapping.

    Raises
    ------
    ConfigError
        For an item without ``=`` or a value that is not valid YAML.
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r} must look like key=value")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: value is not valid YAML ({exc})") from None
    return out


def load_config(
    algo: str,
    env_id: str,
    action_mode: str = "virtual",
    *,
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> TrainConfig:
    """Read, merge and check the configuration of ``(algo, env_id, action_mode)``.

    Parameters
    ----------
    algo : {"ppo", "sac"}
    env_id : str
        One of :data:`ENV_IDS`; the file must have a section for it.
    action_mode : {"virtual", "residual"}
        Selects the section's ``action_mode_overrides`` entry, if any.
    path : path, optional
        A YAML file in the packaged format (default :func:`config_path` ``(algo)``).
    overrides : mapping, optional
        Keys merged over the section last (e.g. from ``--hyperparams`` or ``--n-envs``).

    Returns
    -------
    TrainConfig

    Raises
    ------
    ConfigError
        Unknown algorithm, env id or action mode; a missing file, a file that is not
        a mapping of env ids, no section for ``env_id``; an unknown key or a value of
        the wrong type (the message names the key and what is allowed).
    """
    algo = check_algo(algo)
    check_env_id(env_id)
    if action_mode not in ("virtual", "residual"):
        raise ConfigError(f"unknown action mode {action_mode!r}; allowed: ['virtual', 'residual']")
    file = Path(path) if path is not None else config_path(algo)
    if not file.is_file():
        raise ConfigError(f"config file not found: {file}")
    try:
        data = yaml.safe_load(file.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{file}: must be a mapping from env id to a section, got {data!r}")
    if env_id not in data:
        raise ConfigError(f"{file}: no section for env id {env_id!r}; sections: {sorted(data)}")
    section = data[env_id]
    if section is None:
        section = {}
    if not isinstance(section, dict):
        raise ConfigError(f"{file}: section {env_id!r} must be a mapping, got {section!r}")
    section = dict(section)
    by_mode = section.pop("action_mode_overrides", None) or {}
    if not isinstance(by_mode, dict) or set(by_mode) - {"virtual", "residual"}:
        raise ConfigError(
            f"{file}: {env_id}.action_mode_overrides must map 'virtual'/'residual' to "
            f"sections, got {by_mode!r}"
        )
    where = f"{file} [{env_id}]"
    _check_section(algo, section, where)  # report errors against the file as written
    for mode, extra in by_mode.items():
        if not isinstance(extra, dict):
            raise ConfigError(f"{where}: action_mode_overrides.{mode} must be a mapping")
        _check_section(algo, extra, f"{where} action_mode_overrides.{mode}")
    merged = _merge(section, by_mode.get(action_mode, {}))
    if overrides:
        _check_section(algo, dict(overrides), "override")
        merged = _merge(merged, overrides)
    run, hyper = _check_section(algo, merged, where)
    full_run = _merge(RUN_DEFAULTS, {})
    full_run.update(run)
    if algo == "ppo" and "batch_size" in hyper and "n_steps" in hyper:
        rollout = hyper["n_steps"] * full_run["n_envs"]
        if hyper["batch_size"] > rollout:
            raise ConfigError(
                f"{where}: batch_size={hyper['batch_size']} exceeds the rollout size "
                f"n_steps * n_envs = {rollout}"
            )
    if full_run["vec_env"] == "batched" and env_id != "EnergeticSwarmPointMass-v0":
        raise ConfigError(f"{where}: vec_env 'batched' exists for EnergeticSwarmPointMass-v0 only")
    if full_run["pretrain"] is not None:
        norm = full_run["normalize"]
        norm_obs = norm is True or (isinstance(norm, dict) and norm.get("norm_obs", True))
        if algo != "ppo" or action_mode != "virtual" or norm_obs:
            raise ConfigError(
                f"{where}: pretrain (behaviour cloning of the expert) needs algo ppo, "
                f"action_mode virtual and no observation normalisation (normalize: "
                f"{{norm_obs: false}}); got {algo}, {action_mode}, normalize={norm!r}"
            )
    if full_run["eval_select"] == "targets" and env_id != "EnergeticSwarmPointMass-v0":
        raise ConfigError(f"{where}: eval_select 'targets' needs EnergeticSwarmPointMass-v0")
    return TrainConfig(algo, env_id, action_mode, full_run, hyper, str(file))


def algo_class(algo: str) -> Any:
    """The stable-baselines3 class of ``algo`` (imports SB3)."""
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]
