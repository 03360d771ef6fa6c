"""Training configurations: the study's defaults, YAML files and ``--set`` overrides.

A configuration is a flat mapping of known keys. Values given on the command
line (``--set key=value``) are parsed as YAML scalars (``safe_load``), never
``eval``-ed; unknown keys are errors that suggest the closest valid key.

Every key has a :class:`Rule` in :data:`RULES`: its type, its range (with
finiteness for real numbers) or its choices. All layers (the defaults, YAML
files, the CLI flags, ``--set``, a run directory's stored ``config.yaml``) go
through the same coercion, so a value means the same wherever it is written:

* integer keys take integers, reals with an integral value (``3e6``, ``2.0``)
  and numeric text (YAML 1.1 reads ``3e6`` as a string); a non-integral value
  (``2.7``) is refused, never rounded;
* real keys take integers and reals, and must be finite (``.nan``, ``1e309``
  are refused) and within their range;
* Boolean keys take only Booleans (``true``/``false``), not ``1`` or ``"yes"``
  strings;
* text keys take text (on the command line the text as typed, so
  ``--set env_id=123`` is the string ``"123"``).

A value outside its range is an :class:`~rmdsl.errors.RmdslError` naming the
key, the valid range and the value given. Rules that need the task or the
environment (the batch size against the replay buffer, the memory a run
needs, whether a CUDA device exists) are checked in
:mod:`rmdsl.learners.factory` when the run is built.

Size: about 640 lines, one module on purpose: the dataclass of keys, the
rule of every key and the coercion that applies the rules are one table
read together (a test ties each rule to its field's type).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from rmdsl.compiler.task import MAX_STEPS as MAX_TASK_STEPS
from rmdsl.errors import RmdslError, did_you_mean
from rmdsl.fileio import read_text_file
from rmdsl.runs import bounded_yaml
from rmdsl.runs.algorithms import ACTIVATIONS, ALGORITHMS, BACKENDS, names

#: The ``algo`` names, from the registry (:mod:`rmdsl.runs.algorithms`), which
#: holds every other fact about them: off-policy or not, SBX or not, HRM option learner or not.
ALGOS = tuple(ALGORITHMS)
METHODS = ("crm", "hrm", "cross")
#: How CRM's derived batch size is chosen (see ``TrainConfig.crm_batch``).
CRM_BATCHES = ("per_state", "fixed")
#: The batch of ``crm_batch: fixed`` (the cross-product baselines' batch).
FIXED_CRM_BATCH = 100

#: The largest step count any key takes (total steps, time limits, intervals).
#: Far beyond any real run; it keeps a 400-digit number from reaching the learners.
MAX_STEPS = 10**12
#: Time limits: the same bound as a task file's ``max_steps``.
MAX_TIME_LIMIT = MAX_TASK_STEPS
#: Seeds: numpy's legacy seeding (which SB3 uses) takes ``[0, 2**32 - 1]``; the
#: learners add offsets (per sub-env, per evaluation episode), hence the headroom.
MAX_SEED = 2**31 - 1
#: The widest hidden layer and the deepest network ``net_arch`` may ask for.
MAX_LAYER_WIDTH = 65_536
MAX_LAYERS = 64
#: Largest config file read (a config is a few dozen lines).
MAX_CONFIG_BYTES = 1 << 20

_DEVICE = re.compile(r"(cpu|cuda|cuda:\d{1,4}|gpu|gpu:\d{1,4}|mps|auto)")


@dataclass
class TrainConfig:
    """Everything that defines a training run (defaults: the study's setup, TASKS.md).

    ``None`` means "derived": ``batch_size`` becomes 100·n for CRM (n =
    non-terminal machine states; 100 with ``crm_batch: fixed``) and for HRM
    (n = options), 100 for the cross-product baselines and 64 for PPO;
    ``learning_starts`` and the remaining algorithm settings fall back to
    stable-baselines3's defaults. The valid values of each key are in
    :data:`RULES`.
    """

    task: str = ""
    env_id: str | None = None
    algo: str | None = None  # sac, or ddpg for HRM (the study's option learner)
    method: str = "crm"
    # sb3: stable-baselines3 / sb3-contrib on torch; sbx: the same algorithms
    # from SBX on JAX (rmdsl.learners.sbx_backend), same buffer and run files.
    backend: str = "sb3"
    # CRM's derived batch (batch_size null), a trade-off between cost and data:
    # * per_state (the study): 100 samples per non-terminal machine state, so
    #   each state's values get as much data per update as a one-state task;
    #   an update costs ~n times a plain update (Ant task 3, n = 7: a 700-sample
    #   batch, ~3x slower than plain SAC per step).
    # * fixed: 100 samples whatever n, drawn uniformly from the same
    #   counterfactual expansion; an update costs what plain SAC's does, but
    #   each machine state gets ~100/n samples per update (noisier gradients,
    #   possibly more steps to learn). An explicit batch_size wins in both.
    crm_batch: str = "per_state"
    shaping: bool = False
    # With shaping on, the potential: machine (value iteration over the
    # machine, the original code's) or geometry (also the distance to the next
    # goal's region, rmdsl.learners.geometry_shaping), geometry_weight per unit.
    shaping_potential: str = "machine"
    geometry_weight: float = 100.0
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
    # DDPG as OpenAI baselines ran it (rmdsl.learners.baselines_ddpg); used when any is set
    actor_lr: float | None = None  # None: learning_rate
    critic_lr: float | None = None  # None: learning_rate
    critic_l2: float = 0.0
    param_noise: float = 0.0  # adaptive parameter noise: initial and desired action stddev; 0 = off
    param_noise_interval: int = 50
    # observation normalisation inside the networks (rmdsl.learners.obs_normalization)
    normalize_obs: bool = False
    normalize_obs_clip: float = 5.0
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
    hrm_controller_net_arch: list[int] | None = None  # None: net_arch
    hrm_controller_buffer_size: int = 50_000
    hrm_controller_learning_starts: int = 1000
    hrm_controller_target_update_interval: int = 500
    # DQN
    exploration_fraction: float = 0.1
    target_update_interval: int = 1000
    # running
    device: str = "cpu"  # torch device; with backend sbx: cpu, gpu[:N] or auto (JAX's default device)
    torch_threads: int = 1
    checkpoint_every: int = 50_000
    eval_every: int = 50_000
    eval_episodes: int = 5
    log_every: int = 1000
    progress: bool = True
    max_episode_steps: int | None = None

    # -- validation --------------------------------------------------------
    def validate(self) -> "TrainConfig":
        """Checks every value against its rule and the rules between keys; returns ``self``.

        Fills in ``algo`` when it is derived (``ddpg`` for HRM, else ``sac``).

        Raises:
            RmdslError: A value is out of range or of the wrong kind (naming
                the key, the valid range and the value), or two values do not
                go together.
        """
        for f in fields(self):
            setattr(self, f.name, coerce(f.name, getattr(self, f.name)))
        if self.algo is None:
            self.algo = "ddpg" if self.method == "hrm" else "sac"
        algorithm = ALGORITHMS[self.algo]
        if self.method == "hrm" and not algorithm.hrm_option:
            raise RmdslError(f"HRM's option policies are learned with {', '.join(sorted(names(hrm_option=True)))} (--algo), "
                             f"not {self.algo}")
        if not self.task:
            raise RmdslError("no task given: pass a task file or an rmdsl id")
        if self.normalize_obs and self.method != "hrm" and not algorithm.off_policy:
            raise RmdslError(f"normalize_obs applies to the off-policy learners and HRM, not {self.algo}")
        if self.crm_batch == "fixed" and (self.method == "hrm" or not algorithm.off_policy):
            what = "HRM (its batch is 100 per option)" if self.method == "hrm" else f"{self.algo} (its minibatches divide the rollout)"
            raise RmdslError(f"crm_batch=fixed applies to the off-policy learners with crm or cross, not {what}")
        baselines = [k for k in BASELINES_DDPG_KEYS if getattr(self, k) not in (None, 0.0)]
        if baselines and self.algo != "ddpg":
            verb = "applies" if len(baselines) == 1 else "apply"
            raise RmdslError(f"{', '.join(baselines)} {verb} only to --algo ddpg (DDPG as baselines ran it), not {self.algo}")
        # Settings of another method than the run's are never silently ignored (the sweep refused them, rmc train did not).
        for prefix, methods in (("crm_", ("crm",)), ("hrm_", ("hrm",))):
            if self.method in methods:
                continue
            stray = [k for k in METHOD_KEYS.get(prefix, ()) if getattr(self, k) != getattr(TrainConfig, k)]
            if stray:
                verb = "applies" if len(stray) == 1 else "apply"
                raise RmdslError(f"{', '.join(stray)} {verb} to --method {methods[0]}, not {self.method}; remove "
                                 f"{'it' if len(stray) == 1 else 'them'} (a preset of the other method?)")
        if self.shaping_potential == "geometry":
            if not self.shaping:
                raise RmdslError("shaping_potential geometry needs shaping on (--shaping geometry)")
            if self.method == "hrm" or (self.method == "crm" and self.algo == "ppo"):
                what = "HRM" if self.method == "hrm" else "PPO-CRM"
                raise RmdslError(f"geometry shaping applies to crm with the off-policy learners and to cross, not {what} "
                                 "(use --shaping machine)")
        if self.algo == "ppo":
            # SB3's PPO normalises advantages over each minibatch and the rollout.
            if self.n_steps < 2:
                raise RmdslError(f"n_steps must be at least 2 for ppo (advantages are normalised over the rollout), got {self.n_steps}")
            if self.batch_size is not None and self.batch_size < 2:
                raise RmdslError(f"batch_size must be at least 2 for ppo (advantages are normalised per minibatch), got {self.batch_size}")
        if self.algo == "crossq" and self.batch_size == 1:
            # Batch renormalisation over one sample divides by a zero variance.
            raise RmdslError("batch_size must be at least 2 for crossq (its critics normalise over the batch), got 1")
        if self.backend == "sbx":
            self._check_sbx()
        elif self.device.startswith("gpu"):
            raise RmdslError(f"device {self.device!r} names a JAX device (backend sbx); torch (backend sb3) takes cuda or cuda:N")
        return self

    def _check_sbx(self) -> None:
        """The rules of ``backend: sbx``: what SBX implements, and the keys it cannot honour."""
        if self.method == "hrm":
            raise RmdslError("backend sbx runs crm and cross; HRM's option learners are torch-only (backend sb3)")
        if not ALGORITHMS[self.algo].sbx:
            offered = ", ".join(a.name for a in ALGORITHMS.values() if a.sbx)
            raise RmdslError(f"backend sbx runs {offered}, not {self.algo} (use backend sb3)")
        # Never silently ignored: each of these would change what is learned.
        refused = [k for k in BASELINES_DDPG_KEYS if getattr(self, k) not in (None, 0.0)]
        if refused:
            raise RmdslError(
                f"{', '.join(refused)}: DDPG as baselines ran it is torch-only; backend sbx cannot honour "
                f"{'it' if len(refused) == 1 else 'them'} (use backend sb3)"
            )
        if self.normalize_obs:
            raise RmdslError(
                "normalize_obs: the observation normaliser lives in torch networks; backend sbx cannot honour it "
                "(use backend sb3, or normalize_obs=false)"
            )
        if self.device.startswith("cuda") or self.device == "mps":
            raise RmdslError(f"device {self.device!r} is a torch device; backend sbx takes cpu, gpu, gpu:N or auto (JAX's default)")

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a plain dict (YAML-ready)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_yaml(self) -> str:
        """The configuration as YAML text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# -- rules -------------------------------------------------------------------
@dataclass(frozen=True)
class Rule:
    """What one config key accepts.

    Attributes:
        kind: ``"int"``, ``"float"``, ``"bool"``, ``"str"`` or ``"int_list"``
            (a non-empty list of integers, each checked against the range).
        optional: ``None`` (YAML ``null``) is accepted and means "derived".
        low: The smallest valid value (``None``: unbounded).
        high: The largest valid value (``None``: unbounded).
        low_open: ``low`` itself is not valid (e.g. a learning rate > 0).
        choices: The valid values, for text and small integer sets.
        pattern: A regular expression the whole text must match.
        shown: How to name the valid values when ``pattern`` is used.
        max_len: For lists: the most items.
        why: A short reason shown with an out-of-range error.
    """

    kind: str
    optional: bool = False
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple | None = None
    pattern: re.Pattern | None = None
    shown: str = ""
    max_len: int | None = None
    why: str = ""

    def describe(self) -> str:
        """The valid values in words, e.g. ``an integer in [1, 1e12]``."""
        if self.choices is not None:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.pattern is not None:
            text = self.shown
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind == "str":
            text = "a string"
        else:
            noun = {"int": "an integer", "float": "a finite number", "int_list": "a list of integers"}[self.kind]
            text = noun + _range_words(self)
            if self.kind == "int_list" and self.max_len is not None:
                text = f"a non-empty list of at most {self.max_len} integers, each{_range_words(self)}"
        return text + (" or null" if self.optional else "")


def _fmt_bound(x: float) -> str:
    if isinstance(x, float) and x.is_integer():
        x = int(x)
    if isinstance(x, int) and x >= 10**6 and str(x).rstrip("0") == "1":
        return f"1e{len(str(x)) - 1}"  # 1e12 reads better than thirteen digits
    return str(x)


def _range_words(rule: Rule) -> str:
    lo, hi = rule.low, rule.high
    if lo is not None and hi is not None:
        return f" in {'(' if rule.low_open else '['}{_fmt_bound(lo)}, {_fmt_bound(hi)}]"
    if lo is not None:
        return f" {'>' if rule.low_open else '>='} {_fmt_bound(lo)}"
    if hi is not None:
        return f" <= {_fmt_bound(hi)}"
    return ""


def _count(low: int = 1, high: int = MAX_STEPS, **kw) -> Rule:
    return Rule("int", low=low, high=high, **kw)


_UNIT = dict(low=0.0, high=1.0)

#: The rule of every config key (a test checks that each key has one).
RULES: dict[str, Rule] = {
    "task": Rule("str"),
    "env_id": Rule("str", optional=True, pattern=re.compile(r"\S+"), shown="a Gymnasium id such as rmdsl/PointMass1D-v0"),
    "algo": Rule("str", optional=True, choices=ALGOS),
    "method": Rule("str", choices=METHODS),
    "backend": Rule("str", choices=BACKENDS, why="sbx needs the jax extra"),
    "crm_batch": Rule("str", choices=CRM_BATCHES, why="per_state: 100 per machine state; fixed: 100"),
    "shaping": Rule("bool"),
    "shaping_potential": Rule("str", choices=("machine", "geometry"),
                              why="machine: value iteration over the machine; geometry: also the distance to the next goal"),
    "geometry_weight": Rule("float", low=0.0, high=1e9, low_open=True),
    "rs_gamma": Rule("float", low=0.0, high=1.0, low_open=True),
    "rs_sign": Rule("int", choices=(-1, 1), why="-1: potential -V as in the original code; 1: potential V"),
    "total_steps": _count(),
    "seed": _count(0, MAX_SEED),
    "gamma": Rule("float", low=0.0, high=1.0, low_open=True),
    "learning_rate": Rule("float", low=0.0, high=1.0, low_open=True),
    "batch_size": _count(optional=True),
    "buffer_size": _count(),
    "learning_starts": _count(0, optional=True),
    "train_freq": _count(),
    "gradient_steps": _count(0, why="0 collects experience without training"),
    "tau": Rule("float", low=0.0, high=1.0, low_open=True),
    "action_noise": Rule("float", low=0.0, high=None, why="the standard deviation of the exploration noise"),
    "net_arch": Rule("int_list", low=1, high=MAX_LAYER_WIDTH, max_len=MAX_LAYERS),
    "activation": Rule("str", choices=tuple(ACTIVATIONS)),
    "crm_prune": Rule("bool"),
    "actor_lr": Rule("float", optional=True, low=0.0, high=1.0, low_open=True, why="null: learning_rate"),
    "critic_lr": Rule("float", optional=True, low=0.0, high=1.0, low_open=True, why="null: learning_rate"),
    "critic_l2": Rule("float", low=0.0, high=None, why="weight of the L2 penalty on the critic's hidden weights"),
    "param_noise": Rule("float", low=0.0, high=10.0, why="0 turns parameter noise off"),
    "param_noise_interval": _count(1, 10**9),
    "normalize_obs": Rule("bool"),
    "normalize_obs_clip": Rule("float", low=0.0, high=1e6, low_open=True, why="normalised values are clipped to ±this"),
    "n_steps": _count(),
    "n_epochs": _count(),
    "ent_coef": Rule("float", low=0.0, high=1.0),
    "crm_max_counterfactuals": _count(0, optional=True),
    "hrm_self_loops": Rule("bool"),
    "hrm_r_min": Rule("float"),
    "hrm_r_max": Rule("float"),
    "hrm_controller_lr": Rule("float", low=0.0, high=1.0, low_open=True),
    "hrm_controller_batch_size": _count(),
    "hrm_controller_exploration": Rule("float", **_UNIT),
    "hrm_controller_net_arch": Rule("int_list", optional=True, low=1, high=MAX_LAYER_WIDTH, max_len=MAX_LAYERS),
    "hrm_controller_buffer_size": _count(),
    "hrm_controller_learning_starts": _count(0, why="SMDP transitions before the controller's first update"),
    "hrm_controller_target_update_interval": _count(),
    "exploration_fraction": Rule("float", low=0.0, high=1.0, low_open=True, why="SB3 divides by it"),
    "target_update_interval": _count(),
    # gpu and gpu:N (JAX's names) are valid for backend sbx only; validate() says so.
    "device": Rule("str", pattern=_DEVICE, shown="cpu or auto, cuda, cuda:N or mps (torch, backend sb3), gpu or gpu:N (JAX, backend sbx)"),
    "torch_threads": _count(0, 1024, why="0 keeps torch's own choice"),
    "checkpoint_every": _count(0, why="0 never checkpoints before the end"),
    "eval_every": _count(0, why="0 never evaluates"),
    "eval_episodes": _count(1, 10**6),
    "log_every": _count(),
    "progress": Rule("bool"),
    "max_episode_steps": _count(1, MAX_TIME_LIMIT, optional=True, why="null keeps the task's max_steps"),
}

KEYS = tuple(f.name for f in fields(TrainConfig))

#: Settings that only one method reads, by prefix (crm_batch is CRM's and the baseline's batch policy alike).
METHOD_KEYS = {
    "crm_": ("crm_prune", "crm_max_counterfactuals"),
    "hrm_": tuple(k for k in RULES if k.startswith("hrm_")),
}

#: Settings that select DDPG as OpenAI baselines ran it (:mod:`rmdsl.learners.baselines_ddpg`)
#: when any is set to something other than null or 0.
BASELINES_DDPG_KEYS = ("actor_lr", "critic_lr", "critic_l2", "param_noise")

#: Keys that are no longer settings: name -> (the one value still accepted, why).
#: Run directories written before the key went away store that value.
REMOVED_KEYS: dict[str, tuple[Any, str]] = {
    "n_envs": (
        1,
        "training steps one environment per run; start several runs, one per seed, to use "
        "more cores, and rmdsl.envs.make_vec_env for batched environments in Python",
    ),
}


def shown(value: Any) -> str:
    """``repr(value)``, shortened so that a 400-digit number does not flood the terminal."""
    text = repr(value)
    return text if len(text) <= 40 else text[:30] + f"... ({len(text)} characters)"


def _bad(label: str, rule: Rule, value: Any, detail: str = "") -> RmdslError:
    """A value of the right kind outside its range: ``seed must be an integer in [0, ...], got -1``."""
    why = f" ({rule.why})" if rule.why and not detail else ""
    return RmdslError(f"{label} must be {rule.describe()}{why}, got {shown(value)}{detail}")


def _wrong_kind(label: str, rule: Rule, value: Any, detail: str = "") -> RmdslError:
    """A value of the wrong kind: ``bad value for batch_size: 'big' (expected an integer >= 1 or null)``."""
    return RmdslError(f"bad value for {label}: {shown(value)} (expected {rule.describe()}){detail}")


def _number_from_text(text: str) -> int | float | None:
    """A number written as text (``"3e6"``, ``"12"``), or ``None``: parsing, never evaluation."""
    s = text.strip()
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return None


def _as_int(label: str, rule: Rule, value: Any) -> int:
    original = value
    if isinstance(value, str):
        value = _number_from_text(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _wrong_kind(label, rule, original)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _bad(label, rule, original)
        if not value.is_integer():
            raise _bad(label, rule, original, " (a whole number is needed; it is never rounded)")
        value = int(value)
    return value


def _in_range(label: str, rule: Rule, value: int | float, shown: Any) -> None:
    lo, hi = rule.low, rule.high
    if rule.choices is not None:
        if value not in rule.choices:
            raise _bad(label, rule, shown)
        return
    if lo is not None and (value < lo or (rule.low_open and value == lo)):
        raise _bad(label, rule, shown)
    if hi is not None and value > hi:
        raise _bad(label, rule, shown)


def coerce(key: str, value: Any, label: str | None = None) -> Any:
    """Converts and checks one value of config key ``key`` (see the module docstring).

    Args:
        key: A config key (see :data:`RULES`).
        value: The value as YAML, the command line or Python gave it.
        label: How to name the value in errors (default: the key; e.g.
            ``"--steps"`` for a flag).

    Returns:
        The value in the key's type.

    Raises:
        RmdslError: The value is of the wrong kind or out of range; the
            message names the key, the valid values and the value given.
    """
    return check_value(value, RULES[key], label or key)


def check_value(value: Any, rule: Rule, label: str) -> Any:
    """Converts and checks ``value`` against ``rule`` (for CLI flags that are not config keys).

    Raises:
        RmdslError: The value is of the wrong kind or out of range (naming
            ``label``, the valid values and the value given).
    """
    if value is None:
        if rule.optional:
            return None
        raise RmdslError(f"{label} cannot be null: it must be {rule.describe()}")
    kind = rule.kind
    if kind == "bool":
        if isinstance(value, bool):
            return value
        raise _wrong_kind(label, rule, value)
    if kind == "str":
        if not isinstance(value, str):
            raise _wrong_kind(label, rule, value, "; quote it to pass text")
        if rule.choices is not None and value not in rule.choices:
            raise _bad(label, rule, value)
        if rule.pattern is not None and not rule.pattern.fullmatch(value):
            raise _bad(label, rule, value)
        return value
    if kind == "int":
        number = _as_int(label, rule, value)
        _in_range(label, rule, number, value)
        return number
    if kind == "float":
        original = value
        if isinstance(value, str):
            value = _number_from_text(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _wrong_kind(label, rule, original)
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            raise _bad(label, rule, original) from None
        if not math.isfinite(number):
            raise _bad(label, rule, original)
        _in_range(label, rule, number, original)
        return number
    if kind == "int_list":
        if not isinstance(value, (list, tuple)):
            raise _wrong_kind(label, rule, value)
        if not value:
            raise _bad(label, rule, value)
        if rule.max_len is not None and len(value) > rule.max_len:
            raise _bad(label, rule, value, f" ({len(value)} items)")
        item_rule = Rule("int", low=rule.low, high=rule.high)
        out = []
        for i, item in enumerate(value):
            number = _as_int(f"{label}[{i}]", item_rule, item)
            _in_range(f"{label}[{i}]", item_rule, number, item)
            out.append(number)
        return out
    raise AssertionError(f"unknown rule kind {kind!r}")  # pragma: no cover


def check_key(key: Any) -> None:
    """Raises a helpful error for unknown keys (naming the closest valid key)."""
    if not isinstance(key, str):
        raise RmdslError(f"config keys are names, got {shown(key)}")
    if key not in KEYS and key not in REMOVED_KEYS:
        raise RmdslError(f"unknown config key {shown(key)}{did_you_mean(key, KEYS, '; ')}")


def _check_removed(key: str, value: Any) -> None:
    kept, why = REMOVED_KEYS[key]
    try:
        same = _as_int(key, RULES.get(key, Rule("int")), value) == kept
    except RmdslError:
        same = False
    if not same:
        raise RmdslError(f"{key} is not a setting any more: {why}; remove {key}={shown(value)}")


def parse_scalar(text: str) -> Any:
    """Parses a ``--set`` value as a YAML scalar or flow list (never code)."""
    try:
        value = bounded_yaml.safe_load(text)
    except RecursionError:
        raise RmdslError(f"cannot parse value {shown(text)}: nested too deeply") from None
    except (yaml.YAMLError, ValueError) as exc:
        # ValueError: an integer of thousands of digits.
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RmdslError(f"cannot parse value {shown(text)}: {detail}") from None
    if isinstance(value, str):
        # YAML 1.1 reads 3e6 as a string; numbers like that are meant as numbers.
        number = _number_from_text(value) if any(c.isdigit() for c in value) else None
        if number is not None:
            value = number
    return value


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """Parses ``["key=value", ...]``.

    Values of text keys are the text as typed when YAML would read something
    else (``env_id=123`` is ``"123"``, ``device=yes`` is ``"yes"``); ``null``
    still means "derived" for optional keys.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise RmdslError(f"--set expects key=value, got {shown(item)}")
        key, text = item.split("=", 1)
        key = key.strip()
        check_key(key)
        value = parse_scalar(text)
        rule = RULES.get(key)
        if rule is not None and rule.kind == "str" and value is not None and not isinstance(value, str):
            value = text.strip()
        out[key] = value
    return out


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Reads a YAML config file (a mapping of known keys).

    Raises:
        RmdslError: The file cannot be read, is not a regular file (a FIFO
            or device is refused before reading: it could block or never
            end), is larger than
            :data:`MAX_CONFIG_BYTES`, is not UTF-8 YAML, is not a mapping or
            names an unknown key.
    """
    text = read_text_file(path, MAX_CONFIG_BYTES, "config file")
    try:
        loaded = bounded_yaml.safe_load(text)
    except RecursionError:
        raise RmdslError(f"{path}: not valid YAML: nested too deeply") from None
    except (yaml.YAMLError, ValueError) as exc:
        # ValueError: an integer of thousands of digits.
        raise RmdslError(f"{path}: not valid YAML: {exc}") from None
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise RmdslError(f"{path}: a config file must be a mapping of keys to values")
    out: dict[str, Any] = {}
    # Every value is checked here, so a broken file is reported (naming it)
    # even when a flag or --set overrides the broken value.
    for key, value in loaded.items():
        try:
            check_key(key)
            if key in REMOVED_KEYS:
                _check_removed(key, value)
                continue
            out[key] = coerce(key, value)
        except RmdslError as exc:
            raise RmdslError(f"{path}: {exc}") from None
    return out


def make_config(*layers: Mapping[str, Any]) -> TrainConfig:
    """Builds a validated config from layers applied in order (later wins).

    Raises:
        RmdslError: An unknown key, or a value outside its rule (see :data:`RULES`).
    """
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            check_key(key)
            merged[key] = value
    for key in [k for k in merged if k in REMOVED_KEYS]:
        _check_removed(key, merged.pop(key))
    values = {k: coerce(k, v) for k, v in merged.items()}
    return TrainConfig(**values).validate()
