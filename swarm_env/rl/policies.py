"""The policies ``compare`` and ``sbs-video`` run: expert, zero, random and saved models.

A policy is named on the command line as ``NAME[@MODE]``:

``expert``
    The scenario's sliding controller (:class:`swarm_env.ExpertPolicy`). By default it
    runs in ``action_mode="residual"`` with a zero residual, which *is* the scenario's
    closed loop, unclipped (in virtual mode its nu is clipped to the action box in the
    rare steps where it asks for more); ``expert@virtual`` runs it through the virtual
    action.
``zero``
    The zero action: in virtual mode nu = 0 (no control), in residual mode the expert.
``random``
    Uniform actions in [-1, 1]; episode k draws from its own generator
    ``numpy.random.default_rng([seed + k, RANDOM_STREAM])``, independent of the env's.
``PATH.zip``
    A model saved by ``train`` (its action mode, algorithm and training env are read
    from the ``swarm_env_meta`` stored in the zip; ``@MODE`` must agree). Its rows in
    the tables are labelled with the path as given.
``ppo-pointmass-virtual``, ``ppo-pointmass-residual``
    A trained model shipped with the package (:func:`shipped_models`): the zip of that
    name in ``agents/models/`` of a checkout, package data ``swarm_env.agents`` of an
    installed wheel (:func:`shipped_model_path`), run as its ``PATH.zip`` would be.

``zero`` and ``random`` use ``default_mode`` (``--action-mode``, default virtual).
"""

from __future__ import annotations

import json
import pickle
import re
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from swarm_env.envs.expert import ExpertPolicy
from swarm_env.envs.spec import ACTION_MODES
from swarm_env.errors import InvalidValueError, MissingFileError
from swarm_env.rl.envs import check_compatible
from swarm_env.validation import choice

__all__ = [
    "BUILTIN_POLICIES",
    "RANDOM_STREAM",
    "Agent",
    "PolicySpec",
    "make_agent",
    "parse_policies",
    "read_model_meta",
    "shipped_model_path",
    "shipped_models",
    "stats_path_for",
]

BUILTIN_POLICIES = ("expert", "zero", "random")
#: Second word of the random policy's seed: keeps its stream apart from the env's
#: (``reset(seed=s)`` seeds the env with ``default_rng(s)``).
RANDOM_STREAM = 0x5EED


@dataclass(frozen=True)
class PolicySpec:
    """One policy of a comparison.

    Attributes
    ----------
    label : str
        Row name in the tables (a model's path or shipped name, as given).
    kind : {"expert", "zero", "random", "model"}
    action_mode : {"virtual", "residual"}
        The env's action mode for this policy.
    path : pathlib.Path or None
        The model zip (kind "model").
    meta : dict or None
        The model's ``swarm_env_meta``.
    """

    label: str
    kind: str
    action_mode: str
    path: Path | None = None
    meta: dict[str, Any] | None = None


def _shipped_folder() -> Any:
    return resources.files("swarm_env.agents") / "models"


def shipped_models() -> list[str]:
    """Names of the trained models shipped with the package (package data
    ``swarm_env.agents``, i.e. ``agents/models/*.zip`` of a checkout), sorted."""
    folder = _shipped_folder()
    if not folder.is_dir():
        return []
    return sorted(e.name[: -len(".zip")] for e in folder.iterdir() if e.name.endswith(".zip"))


def shipped_model_path(name: str) -> Path:
    """Path of the shipped model ``name`` (e.g. ``"ppo-pointmass-virtual"``).

    Works from a checkout and from an installed wheel alike (:mod:`importlib.resources`).

    Raises
    ------
    InvalidValueError
        If no model of that name is shipped; the message lists the shipped ones.
    """
    choice("shipped model", name, shipped_models())
    return Path(str(_shipped_folder() / f"{name}.zip"))


def read_model_meta(path: str | Path) -> dict[str, Any]:
    """The ``swarm_env_meta`` of a model zip saved by ``train`` (no SB3 import).

    Raises
    ------
    MissingFileError
        No such file (a ``FileNotFoundError``).
    InvalidValueError
        Not an SB3 zip, or saved without the metadata (not by ``train``).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise InvalidValueError(f"{path} is not a stable-baselines3 model zip ({exc})") from None
    meta = data.get("swarm_env_meta")
    if not isinstance(meta, dict) or "action_mode" not in meta:
        # fall back on the train.json of the run folder (checkpoints are one level down)
        for folder in (path.parent, path.parent.parent):
            info = folder / "train.json"
            if info.is_file():
                summary = json.loads(info.read_text())
                return {
                    "algo": summary["algo"],
                    "env_id": summary["env_id"],
                    "action_mode": summary["action_mode"],
                    "env_kwargs": summary["config"]["run"]["env_kwargs"],
                    "normalize": summary["normalize"] is not None,
                    "signature": summary["env_signature"],
                }
        raise InvalidValueError(
            f"{path} has no swarm_env metadata and no train.json beside it: "
            "save models with `energetic-swarm train`"
        )
    return meta


_CHECKPOINT = re.compile(r"^(?P<prefix>.*)_(?P<steps>\d+)_steps$")


def stats_path_for(model_path: str | Path) -> Path:
    """The VecNormalize statistics saved with a model zip of ``train``.

    ``model.zip`` -> ``vecnormalize.pkl``, ``best_model.zip`` -> ``best_vecnormalize.pkl``,
    ``checkpoints/model_<N>_steps.zip`` -> ``checkpoints/model_vecnormalize_<N>_steps.pkl``,
    any other ``X.zip`` -> ``X_vecnormalize.pkl``.
    """
    path = Path(model_path)
    stem = path.stem
    if stem == "model":
        return path.with_name("vecnormalize.pkl")
    if stem == "best_model":
        return path.with_name("best_vecnormalize.pkl")
    match = _CHECKPOINT.match(stem)
    if match:
        return path.with_name(f"{match['prefix']}_vecnormalize_{match['steps']}_steps.pkl")
    return path.with_name(f"{stem}_vecnormalize.pkl")


def parse_policies(policies: str | list[str], default_mode: str | None = None) -> list[PolicySpec]:
    """Check and resolve the policy names of a comparison (no model is loaded yet).

    Parameters
    ----------
    policies : str or list of str
        Comma-separated or listed ``NAME[@MODE]`` (see the module doc).
    default_mode : {"virtual", "residual"}, optional
        ``--action-mode``: the mode of ``zero``/``random`` (default virtual) and of the
        expert (default residual); a model whose stored mode differs is an error.

    Raises
    ------
    InvalidValueError
        Empty list, unknown name, unknown mode, duplicate policy, a model whose
        stored action mode differs from the one asked for (a ``ValueError``).
    MissingFileError
        A model path that does not exist (a ``FileNotFoundError``).
    """
    items = policies.split(",") if isinstance(policies, str) else list(policies)
    items = [p.strip() for p in items if p.strip()]
    if not items:
        raise InvalidValueError(
            "no policies given; use e.g. expert,zero,random,runs/x/best_model.zip"
        )
    if default_mode is not None and default_mode not in ACTION_MODES:
        raise InvalidValueError(
            f"action mode must be one of {list(ACTION_MODES)}, got {default_mode!r}"
        )
    specs: list[PolicySpec] = []
    for item in items:
        name, mode = item, None
        if "@" in item:
            name, _, mode = item.rpartition("@")
            if mode not in ACTION_MODES:
                raise InvalidValueError(
                    f"policy {item!r}: unknown action mode {mode!r}; allowed: {list(ACTION_MODES)}"
                )
        if name in BUILTIN_POLICIES:
            if mode is None:
                mode = default_mode or ("residual" if name == "expert" else "virtual")
            label = name if mode == _builtin_default(name, default_mode) else f"{name}@{mode}"
            specs.append(PolicySpec(label, name, mode))
            continue
        shipped = shipped_models()
        if not name.endswith(".zip") and name not in shipped:
            raise InvalidValueError(
                f"unknown policy {name!r}; allowed: {list(BUILTIN_POLICIES)}, a shipped model "
                f"{shipped} or a model PATH.zip saved by `energetic-swarm train`"
            )
        path = shipped_model_path(name) if name in shipped else Path(name)
        meta = read_model_meta(path)  # FileNotFoundError for a missing path
        stored = meta["action_mode"]
        asked = mode or default_mode
        if asked is not None and asked != stored:
            raise InvalidValueError(
                f"model {path} was trained with action_mode={stored!r} but action_mode="
                f"{asked!r} was asked for; its env must use action_mode={stored!r}"
            )
        specs.append(PolicySpec(name, "model", stored, path, meta))  # labelled as given
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        raise InvalidValueError(f"policies {dup} are given more than once")
    return specs


def _builtin_default(name: str, default_mode: str | None) -> str:
    return default_mode or ("residual" if name == "expert" else "virtual")


# ----------------------------------------------------------------------------- agents


class Agent(Protocol):
    """What a rollout needs from a policy."""

    def start(self, env: gym.Env, episode_seed: int) -> None:
        """Prepare for an episode of ``env`` reset with ``episode_seed`` (after the reset)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for the latest observation."""


class _Expert:
    def __init__(self) -> None:
        self._policy: ExpertPolicy | None = None

    def start(self, env: gym.Env, episode_seed: int) -> None:
        if self._policy is None or self._policy.env is not env:
            self._policy = ExpertPolicy(env)

    def act(self, obs: np.ndarray) -> np.ndarray:
        assert self._policy is not None
        return self._policy.predict(obs)[0]


class _Zero:
    def start(self, env: gym.Env, episode_seed: int) -> None:
        self._zero = np.zeros(env.action_space.shape, dtype=np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._zero


class _Random:
    def start(self, env: gym.Env, episode_seed: int) -> None:
        self._rng = np.random.default_rng([int(episode_seed), RANDOM_STREAM])
        self._shape = env.action_space.shape

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, self._shape).astype(np.float32)


class _Model:
    def __init__(self, spec: PolicySpec) -> None:
        from swarm_env.rl.config import algo_class

        assert spec.path is not None and spec.meta is not None
        self.spec = spec
        self.model = algo_class(spec.meta["algo"]).load(str(spec.path), device="cpu")
        self.stats = None
        if spec.meta.get("normalize"):
            stats = stats_path_for(spec.path)
            if not stats.is_file():
                raise MissingFileError(
                    f"model {spec.path} was trained with VecNormalize but its statistics "
                    f"{stats} are missing"
                )
            with stats.open("rb") as fh:
                self.stats = pickle.load(fh)  # VecNormalize without its venv
            self.stats.training = False
        self._checked: set[int] = set()

    def start(self, env: gym.Env, episode_seed: int) -> None:
        if id(env) not in self._checked:
            check_compatible(self.spec.meta["signature"], env, what=f"model {self.spec.path}")
            self._checked.add(id(env))

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.stats is not None:
            obs = self.stats.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def make_agent(spec: PolicySpec) -> Agent:
    """The runnable policy of ``spec`` (loads a model with SB3)."""
    if spec.kind == "expert":
        return _Expert()
    if spec.kind == "zero":
        return _Zero()
    if spec.kind == "random":
        return _Random()
    return _Model(spec)
