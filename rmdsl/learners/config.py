"""Training configurations: the study's defaults, YAML files and ``--set`` overrides.

A configuration is a flat mapping of known keys. Values given on the command
line (``--set key=value``) are parsed as YAML scalars (``safe_load``), never
``eval``-ed; unknown keys are errors that suggest the closest valid key.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from rmdsl.errors import RmdslError

ALGOS = ("sac", "td3", "ddpg", "ppo", "dqn")
METHODS = ("crm", "hrm", "cross")
OFF_POLICY = ("sac", "td3", "ddpg", "dqn")


@dataclass
class TrainConfig:
    """Everything that defines a training run (defaults: the study's setup, TASKS.md).

    ``None`` means "derived": ``batch_size`` becomes 100·n for CRM (n =
    non-terminal machine states) and for HRM (n = options), 100 for the
    cross-product baselines and 64 for PPO; ``learning_starts`` and the
    remaining algorithm settings fall back to stable-baselines3's defaults.
    """

    task: str = ""
    env_id: str | None = None
    algo: str | None = None  # sac, or ddpg for HRM (the study's option learner)
    method: str = "crm"
    shaping: bool = False
    rs_gamma: float = 0.9
    rs_sign: int = -1  # potential = rs_sign * V; -1 is the original code's choice (see learners/shaping.py)
    total_steps: int = 3_000_000
    seed: int = 0
    gamma: float = 0.99
    learning_rate: float = 3e-4
    batch_size: int | None = None
    buffer_size: int = 1_000_000
    learning_starts: int | None = None
    train_freq: int = 1
    gradient_steps: int = 1
    tau: float = 0.005
    action_noise: float = 0.1
    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "relu"
    crm_prune: bool = False
    # PPO
    n_steps: int = 2048
    n_epochs: int = 10
    ent_coef: float = 0.0
    crm_max_counterfactuals: int | None = None
    # HRM
    hrm_self_loops: bool = False
    hrm_r_min: float = 0.0
    hrm_r_max: float = 1000.0  # the scale of the task rewards; much smaller values destabilise the shared critic
    hrm_controller_lr: float = 1e-4
    hrm_controller_batch_size: int = 32
    hrm_controller_exploration: float = 0.1
    # DQN
    exploration_fraction: float = 0.1
    target_update_interval: int = 1000
    # running
    n_envs: int = 1
    device: str = "cpu"
    torch_threads: int = 1
    checkpoint_every: int = 50_000
    eval_every: int = 50_000
    eval_episodes: int = 5
    log_every: int = 1000
    progress: bool = True
    max_episode_steps: int | None = None

    # -- validation --------------------------------------------------------
    def validate(self) -> "TrainConfig":
        """Checks values; returns ``self``.

        Raises:
            RmdslError: A value is out of range or of the wrong kind.
        """
        if self.algo is None:
            self.algo = "ddpg" if self.method == "hrm" else "sac"
        if self.algo not in ALGOS:
            raise RmdslError(f"algo must be one of {', '.join(ALGOS)}, not {self.algo!r}")
        if self.method not in METHODS:
            raise RmdslError(f"method must be one of {', '.join(METHODS)}, not {self.method!r}")
        if self.method == "hrm" and self.algo not in ("ddpg", "sac", "td3"):
            raise RmdslError("HRM's option policies are learned with ddpg, sac or td3 (--algo)")
        if not self.task:
            raise RmdslError("no task given: pass a task file or an rmdsl id")
        for name in ("total_steps", "buffer_size", "train_freq", "n_steps", "n_epochs", "n_envs", "eval_episodes", "log_every"):
            if int(getattr(self, name)) < 1:
                raise RmdslError(f"{name} must be at least 1")
        for name in ("checkpoint_every", "eval_every", "gradient_steps", "torch_threads"):
            if int(getattr(self, name)) < 0:
                raise RmdslError(f"{name} must not be negative")
        if not 0.0 < self.gamma <= 1.0 or not 0.0 < self.rs_gamma <= 1.0:
            raise RmdslError("gamma and rs_gamma must be in (0, 1]")
        if self.rs_sign not in (-1, 1):
            raise RmdslError("rs_sign must be -1 (the original code's potentials) or 1")
        if self.batch_size is not None and self.batch_size < 1:
            raise RmdslError("batch_size must be at least 1")
        if self.activation not in ("relu", "tanh"):
            raise RmdslError("activation must be relu or tanh")
        if not self.net_arch or any(int(w) < 1 for w in self.net_arch):
            raise RmdslError("net_arch must be a non-empty list of layer widths")
        return self

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a plain dict (YAML-ready)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_yaml(self) -> str:
        """The configuration as YAML text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


KEYS = tuple(f.name for f in fields(TrainConfig))
_TYPES = {f.name: f.type for f in fields(TrainConfig)}


def _coerce(key: str, value: Any) -> Any:
    kind = str(_TYPES[key])
    if value is None:
        if "None" in kind:
            return None
        raise RmdslError(f"{key} cannot be null")
    try:
        if kind.startswith("bool"):
            if isinstance(value, bool):
                return value
            raise TypeError
        if kind.startswith("int"):
            if isinstance(value, bool):
                raise TypeError
            if isinstance(value, float) and value.is_integer():
                return int(value)  # 3e6 is a fine step count
            if isinstance(value, int):
                return value
            raise TypeError
        if kind.startswith("float"):
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if kind.startswith("list"):
            if not isinstance(value, list):
                raise TypeError
            return [int(v) for v in value]
        if kind.startswith("str"):
            if not isinstance(value, str):
                raise TypeError
            return value
    except (TypeError, ValueError):
        raise RmdslError(f"bad value for {key}: {value!r} (expected {kind})") from None
    return value


def check_key(key: str) -> None:
    """Raises a helpful error for unknown keys."""
    if key not in KEYS:
        close = difflib.get_close_matches(key, KEYS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise RmdslError(f"unknown config key {key!r}{hint}")


def parse_scalar(text: str) -> Any:
    """Parses a ``--set`` value as a YAML scalar or flow list (never code)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RmdslError(f"cannot parse value {text!r}: {exc}") from None
    if isinstance(value, str):
        # YAML 1.1 reads 3e6 as a string; numbers like that are meant as numbers.
        try:
            value = float(value) if any(c in value for c in ".eE") else int(value)
        except ValueError:
            pass
    return value


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """Parses ``["key=value", ...]``."""
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise RmdslError(f"--set expects key=value, got {item!r}")
        key, text = item.split("=", 1)
        key = key.strip()
        check_key(key)
        out[key] = parse_scalar(text)
    return out


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Reads a YAML config file (a mapping of known keys)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise RmdslError(f"cannot read config {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise RmdslError(f"{path}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise RmdslError(f"{path}: a config file must be a mapping of keys to values")
    for key in data:
        check_key(str(key))
    return data


def make_config(*layers: Mapping[str, Any]) -> TrainConfig:
    """Builds a validated config from layers applied in order (later wins)."""
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            check_key(key)
            merged[key] = value
    values = {k: _coerce(k, v) for k, v in merged.items()}
    return TrainConfig(**values).validate()
