"""Training configurations: the study's defaults, YAML files and ``--set`` overrides.

A configuration is a flat mapping of known keys. Values given on the command
line (``--set key=value``) are parsed as YAML scalars (``safe_load``), never
``eval``-ed; unknown keys are errors that suggest the closest valid key.

Each key is declared once, as a field of :class:`TrainConfig`: its type is
the field's annotation, its default the field's, and its constraints (range,
choices, pattern) the field's metadata (:func:`setting`); :data:`RULES`, the
:class:`~rmdsl.runs.rules.Rule` of every key, is derived from them. All
layers (the defaults, YAML files, the CLI flags, ``--set``, a run
directory's stored ``config.yaml``) go through the same coercion
(:func:`rmdsl.runs.rules.check_value`), so a value means the same wherever
it is written; ``--set env_id=123`` is the string ``"123"``.

Why field metadata rather than a validation library (pydantic v2 would give
constraints, ``extra="forbid"`` and frozen models): the coercion rules are
deliberately stricter and different from pydantic's (``3e6`` as text is an
integer, ``2.7`` is never rounded, ``1`` is not a Boolean), and the error
messages are rmdsl's own (naming the key, the valid range, the value, the
file); pydantic would need a custom validator per kind and a translation of
its errors, for one more dependency of the torch-free run layer.

A configuration is made, coerced and validated once, by :func:`make_config`,
and is frozen from then on. A value outside its range is an
:class:`~rmdsl.errors.RmdslError` naming the key, the valid range and the
value given. Rules that need the task or the environment (the batch size
against the replay buffer, the memory a run needs, whether a CUDA device
exists) are checked in :mod:`rmdsl.learners.factory` when the run is built.
"""

from __future__ import annotations

import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from rmdsl.compiler.task import MAX_STEPS as MAX_TASK_STEPS
from rmdsl.errors import RmdslError, did_you_mean
from rmdsl.fileio import read_text_file
from rmdsl.runs import bounded_yaml
from rmdsl.runs.algorithms import ACTIVATIONS, ALGORITHMS, BACKENDS, SETTING_READERS, listing
from rmdsl.runs.rules import Rule, check_value, parse_scalar, shown

__all__ = [
    "ALGOS", "BACKENDS", "INIT_FROM_SKILLS_ALGOS", "INIT_KEYS", "KEYS", "METHODS", "RULES", "Checked", "TrainConfig",
    "FORMER_DEFAULTS", "check_key", "coerce", "derived_algo",
    "load_yaml", "make_config", "parse_set", "rule_of", "setting",
]

#: The ``algo`` names, from the registry (:mod:`rmdsl.runs.algorithms`), which
#: holds every other fact about them: off-policy or not, SBX or not, HRM option learner or not.
ALGOS = tuple(ALGORITHMS)
METHODS = ("crm", "hrm", "cross")
#: How CRM's derived batch size is chosen (see ``TrainConfig.crm_batch``).
CRM_BATCHES = ("per_state", "fixed")
#: The batch of ``crm_batch: fixed`` (the cross-product baselines' batch).
FIXED_CRM_BATCH = 100
#: The learners whose torch actor ``init_from_skills`` behaviour-clones (backend sb3, method crm):
#: SAC and TQC (a squashed Gaussian, cloned by its mean) and TD3 and DDPG (a deterministic actor).
#: Not CrossQ (its actor normalises over batches) nor backend sbx (JAX actors).
INIT_FROM_SKILLS_ALGOS = ("sac", "td3", "ddpg", "tqc")
#: The settings of the seeding that ``init_from_skills`` asks for (refused without it).
INIT_KEYS = ("init_episodes", "init_bc_steps", "init_critic_steps", "init_bc_keep_steps")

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


def setting(default: Any = None, *, factory: Any = None, **rule: Any) -> Any:
    """A config key's field: its default and its constraints (keyword arguments of :class:`Rule`).

    The rule's kind and whether ``null`` is accepted come from the field's
    annotation (``int | None`` is an optional integer), so they are never
    written twice.
    """
    metadata = {"rule": rule}
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def _count(default: Any, low: int = 1, high: int = MAX_STEPS, **kw: Any) -> Any:
    return setting(default, low=low, high=high, **kw)


def _unit(default: float, **kw: Any) -> Any:
    """A real in (0, 1]."""
    return setting(default, low=0.0, high=1.0, low_open=True, **kw)


_LAYERS = dict(low=1, high=MAX_LAYER_WIDTH, max_len=MAX_LAYERS)


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (defaults: the study's setup, TASKS.md).

    ``None`` means "derived": ``batch_size`` becomes 100·n for CRM (n =
    non-terminal machine states; 100 with ``crm_batch: fixed``) and for HRM
    (n = options), 100 for the cross-product baselines and 64 for PPO;
    ``learning_starts`` and the remaining algorithm settings fall back to
    stable-baselines3's defaults. Each field declares its key's valid values
    (:func:`setting`; the derived table is :data:`RULES`).
    """

    task: str = setting("")
    env_id: str | None = setting(None, pattern=re.compile(r"\S+"), shown="a Gymnasium id such as rmdsl/PointMass1D-v0")
    algo: str | None = setting(None, choices=ALGOS)  # sac, or ddpg for HRM (the study's option learner)
    method: str = setting("crm", choices=METHODS)
    # sb3: stable-baselines3 / sb3-contrib on torch; sbx: the same algorithms
    # from SBX on JAX (rmdsl.learners.sbx_backend), same buffer and run files.
    backend: str = setting("sb3", choices=BACKENDS, why="sbx needs the jax extra")
    # CRM's derived batch (batch_size null), a trade-off between cost and data:
    # * per_state (the study): 100 samples per non-terminal machine state, so
    #   each state's values get as much data per update as a one-state task;
    #   an update costs ~n times a plain update (Ant task 3, n = 7: a 700-sample
    #   batch, ~3x slower than plain SAC per step).
    # * fixed: 100 samples whatever n, drawn uniformly from the same
    #   counterfactual expansion; an update costs what plain SAC's does, but
    #   each machine state gets ~100/n samples per update (noisier gradients,
    #   possibly more steps to learn). An explicit batch_size wins in both.
    crm_batch: str = setting("per_state", choices=CRM_BATCHES, why="per_state: 100 per machine state; fixed: 100")
    shaping: bool = setting(False)
    # With shaping on, the potential: machine (value iteration over the
    # machine, the original code's) or geometry (also the distance to the next
    # goal's region, rmdsl.learners.geometry_shaping), geometry_weight per unit.
    shaping_potential: str = setting("machine", choices=("machine", "geometry"),
                                     why="machine: value iteration over the machine; geometry: also the distance to the next goal")
    geometry_weight: float = setting(100.0, low=0.0, high=1e9, low_open=True)
    rs_gamma: float = _unit(0.9)
    # potential = rs_sign * V; -1 is the original code's choice (see learners/shaping.py)
    rs_sign: int = setting(-1, choices=(-1, 1), why="-1: potential -V as in the original code; 1: potential V")
    total_steps: int = _count(3_000_000)
    seed: int = _count(0, 0, MAX_SEED)
    gamma: float = _unit(0.99)
    learning_rate: float = _unit(3e-4)
    batch_size: int | None = _count(None)
    buffer_size: int = _count(1_000_000)
    learning_starts: int | None = _count(None, 0)
    train_freq: int = _count(1)
    gradient_steps: int = _count(1, 0, why="0 collects experience without training")
    tau: float = _unit(0.005)
    action_noise: float = setting(0.1, low=0.0, why="the standard deviation of the exploration noise")
    net_arch: list[int] = setting(factory=lambda: [256, 256], **_LAYERS)
    activation: str = setting("relu", choices=tuple(ACTIVATIONS))
    crm_prune: bool = setting(False)
    # DDPG as OpenAI baselines ran it (rmdsl.learners.baselines_ddpg); used when any is set
    actor_lr: float | None = _unit(None, why="null: learning_rate")
    critic_lr: float | None = _unit(None, why="null: learning_rate")
    critic_l2: float = setting(0.0, low=0.0, why="weight of the L2 penalty on the critic's hidden weights")
    # adaptive parameter noise: initial and desired action stddev; 0 = off
    param_noise: float = setting(0.0, low=0.0, high=10.0, why="0 turns parameter noise off")
    param_noise_interval: int = _count(50, 1, 10**9)
    # observation normalisation inside the networks (rmdsl.learners.obs_normalization)
    normalize_obs: bool = setting(False)
    normalize_obs_clip: float = setting(5.0, low=0.0, high=1e6, low_open=True, why="normalised values are clipped to ±this")
    # PPO
    n_steps: int = _count(2048)
    n_epochs: int = _count(10)
    ent_coef: float = setting(0.0, low=0.0, high=1.0)
    crm_max_counterfactuals: int | None = _count(None, 0)
    # HRM
    hrm_self_loops: bool = setting(False)
    hrm_r_min: float = setting(0.0)
    # the option reward on reaching its target: the scale of the task's rewards (much smaller values
    # destabilised the shared critic on the MuJoCo tasks, much larger ones left MiniGrid's DQN options unlearned)
    hrm_r_max: float | None = setting(None, why="null: the task's largest reward, 1000 for the study's tasks")
    hrm_controller_lr: float = _unit(1e-4)
    hrm_controller_batch_size: int = _count(32)
    hrm_controller_exploration: float = setting(0.1, low=0.0, high=1.0)
    hrm_controller_net_arch: list[int] | None = setting(None, **_LAYERS)  # None: net_arch
    hrm_controller_buffer_size: int = _count(50_000)
    hrm_controller_learning_starts: int = _count(1000, 0, why="SMDP transitions before the controller's first update")
    hrm_controller_target_update_interval: int = _count(500)
    # DQN
    exploration_fraction: float = _unit(0.1, why="SB3 divides by it")
    target_update_interval: int = _count(1000)
    # running
    # torch device; with backend sbx: cpu, gpu[:N] or auto (JAX's default device).
    # gpu and gpu:N (JAX's names) are valid for backend sbx only; validate() says so.
    device: str = setting("cpu", pattern=_DEVICE,
                          shown="cpu or auto, cuda, cuda:N or mps (torch, backend sb3), gpu or gpu:N (JAX, backend sbx)")
    torch_threads: int = _count(1, 0, 1024, why="0 keeps torch's own choice")
    checkpoint_every: int = _count(50_000, 0, why="0 never checkpoints before the end")
    # Keep every checkpoint's model under models/ (a few MB each), not only the newest checkpoints'.
    keep_models: bool = setting(False)
    eval_every: int = _count(50_000, 0, why="0 never evaluates")
    eval_episodes: int = _count(5, 1, 10**6)
    # End training at the first evaluation that meets the solved criterion (rmdsl.runs.solved), its
    # final model then the solved one; needs eval_every. A run may turn it on or off when it resumes.
    stop_when_solved: bool = setting(False)
    log_every: int = _count(1000)
    progress: bool = setting(True)
    max_episode_steps: int | None = _count(None, 1, MAX_TIME_LIMIT, why="null keeps the task's max_steps")
    # Seeding from a skill run (rmc train --init-from-skills, rmdsl.learners.skill_init), done once when
    # the run is created: init_episodes episodes of the skill composed by the task's machine go into the
    # replay buffer (they are the run's first steps), the actor is behaviour-cloned on them for
    # init_bc_steps gradient steps, then the critics alone are trained on them for init_critic_steps.
    init_from_skills: str | None = setting(None, why="a skill run directory made by rmc skills")
    init_episodes: int = _count(10, 1, 10**4)
    init_bc_steps: int = _count(2000, 0, 10**7, why="0 leaves the actor as built")
    init_critic_steps: int = _count(2000, 0, 10**7, why="0 trains the critics only with the actor, in training")
    # Cloning kept up while the seeded run fine-tunes (rmdsl.learners.demo_cloning): one cloning step after
    # each gradient step, its step size fading to 0 over this many environment steps after the seeding.
    init_bc_keep_steps: int = _count(0, 0, why="0 clones only at seeding")

    # -- validation --------------------------------------------------------
    def validate(self) -> "TrainConfig":
        """Checks the rules between keys (each value met its own rule when it was coerced); returns ``self``.

        Raises:
            RmdslError: A value is out of range or of the wrong kind (naming
                the key, the valid range and the value), or two values do not
                go together.
        """
        if self.algo is None:
            raise RmdslError("no algorithm: make_config derives it (ddpg for HRM, else sac)")
        algorithm = ALGORITHMS[self.algo]
        if self.method == "hrm" and not algorithm.hrm_option:
            raise RmdslError(f"HRM's option policies are learned with {listing(hrm_option=True)}, not --algo {self.algo}")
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
        for owner, keys in other_methods_keys(self.method).items():
            stray = [k for k in keys if self._changed(k)]
            if stray:
                verb = "applies" if len(stray) == 1 else "apply"
                raise RmdslError(f"{', '.join(stray)} {verb} to --method {owner}, not {self.method}; remove "
                                 f"{'it' if len(stray) == 1 else 'them'} (a preset of the other method?)")
        self._check_learner_settings()
        if self.stop_when_solved and not self.eval_every:
            raise RmdslError("stop_when_solved stops at an evaluation: give eval_every (it is 0, never evaluating)")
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
        if self.init_from_skills is not None:
            self._check_init_from_skills()
        else:
            stray = [k for k in INIT_KEYS if getattr(self, k) != _DEFAULTS[k]]
            if stray:
                raise RmdslError(f"{', '.join(stray)} {'applies' if len(stray) == 1 else 'apply'} only with "
                                 "init_from_skills (--init-from-skills RUN)")
        if self.backend == "sbx":
            self._check_sbx()
        elif self.device.startswith("gpu"):
            raise RmdslError(f"device {self.device!r} names a JAX device (backend sbx); torch (backend sb3) takes cuda or cuda:N")
        return self

    def _changed(self, key: str) -> bool:
        """Whether ``key`` holds neither its default nor the default it had before (stored runs kept it)."""
        value = getattr(self, key)
        return value != _DEFAULTS[key] and (key not in FORMER_DEFAULTS or value != FORMER_DEFAULTS[key])

    def _check_learner_settings(self) -> None:
        """Settings only other learners read are refused (:data:`~rmdsl.runs.algorithms.SETTING_READERS`).

        A value the run's learner would never see changes nothing it learns,
        so a user who set it (``--set tau=0.02`` with CrossQ, which has no
        target networks) learns that here instead of from a result.
        """
        if self._changed("param_noise_interval") and not self.param_noise:
            raise RmdslError("param_noise_interval applies with param_noise > 0 (DDPG as baselines ran it); "
                             "without it nothing reads it (it would be ignored)")
        for key, readers in SETTING_READERS.items():
            if self.algo not in readers and self._changed(key):
                who = ", ".join(readers[:-1]) + f" and {readers[-1]}" if len(readers) > 1 else readers[0]
                raise RmdslError(f"{key} is read by {who}, not by --algo {self.algo} (it would be ignored); "
                                 "remove it (a setting meant for another learner?)")

    def _check_init_from_skills(self) -> None:
        """The rules of ``init_from_skills``: the learners whose actor it can clone (:data:`INIT_FROM_SKILLS_ALGOS`)."""
        if not self.init_from_skills.strip():
            raise RmdslError("init_from_skills names no skill run; give the folder rmc skills wrote")
        supported = f"method crm with {', '.join(INIT_FROM_SKILLS_ALGOS)} on backend sb3"
        why = ""
        if self.method != "crm":
            why = f"--method {self.method}"
        elif self.algo not in INIT_FROM_SKILLS_ALGOS:
            why = f"--algo {self.algo}"
        elif self.backend != "sb3":
            why = f"backend {self.backend} (its actors are JAX's)"
        elif any(getattr(self, k) not in (None, 0.0) for k in BASELINES_DDPG_KEYS):
            why = "DDPG as baselines ran it (actor_lr, critic_lr, critic_l2, param_noise)"
        elif self.normalize_obs:
            why = "normalize_obs (the normaliser's statistics would move under the cloned actor)"
        if why:
            raise RmdslError(f"init_from_skills seeds {supported}, not {why}")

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


_KINDS = {int: "int", float: "float", bool: "bool", str: "str"}


def rule_of(annotation: Any, constraints: Mapping[str, Any]) -> Rule:
    """A key's rule: the kind and optionality its annotation says, with its declared constraints."""
    args = typing.get_args(annotation)
    optional = type(None) in args
    if optional:
        (annotation,) = [a for a in args if a is not type(None)]
    if typing.get_origin(annotation) is list:
        kind = "int_list"
    else:
        kind = _KINDS[annotation]
    return Rule(kind, optional=optional, **constraints)


_HINTS = typing.get_type_hints(TrainConfig)
#: The rule of every config key, derived from :class:`TrainConfig`'s fields.
RULES: Mapping[str, Rule] = {f.name: rule_of(_HINTS[f.name], f.metadata["rule"]) for f in fields(TrainConfig)}
_DEFAULTS = {k: v for k, v in TrainConfig(task="").to_dict().items()}

KEYS = tuple(f.name for f in fields(TrainConfig))

#: Settings that only one method reads, by prefix (crm_batch is CRM's and the baseline's batch policy alike).
METHOD_KEYS = {
    "crm_": ("crm_prune", "crm_max_counterfactuals"),
    "hrm_": tuple(k for k in RULES if k.startswith("hrm_")),
}

#: Settings that select DDPG as OpenAI baselines ran it (:mod:`rmdsl.learners.baselines_ddpg`)
#: when any is set to something other than null or 0.
BASELINES_DDPG_KEYS = ("actor_lr", "critic_lr", "critic_l2", "param_noise")


def other_methods_keys(method: str) -> dict[str, tuple[str, ...]]:
    """:data:`METHOD_KEYS` of the methods other than ``method``, by the method that reads them."""
    return {prefix.rstrip("_"): keys for prefix, keys in METHOD_KEYS.items() if prefix.rstrip("_") != method}


def unread_settings(algo: str, method: str) -> frozenset[str]:
    """The config keys that a run of ``algo`` with ``method`` never reads.

    The settings of another method (:data:`METHOD_KEYS`), those only other
    learners read (:data:`~rmdsl.runs.algorithms.SETTING_READERS`) and DDPG
    as baselines ran it (:data:`BASELINES_DDPG_KEYS`) for any other
    algorithm. Validation refuses such keys set to anything but their
    default; a stored run may still hold a former default (:data:`FORMER_DEFAULTS`),
    which is why a report comparing runs asks this instead of comparing every key.
    """
    keys = {k for ks in other_methods_keys(method).values() for k in ks}
    keys |= {k for k, readers in SETTING_READERS.items() if algo not in readers}
    if algo != "ddpg":
        keys |= set(BASELINES_DDPG_KEYS)
    return frozenset(keys)


#: Keys whose default changed: name -> the former default. Every run directory written before
#: stores it, so a run of another method than the key's is not refused for holding it (it applied
#: to nothing there), and a run of the key's method keeps the value it was trained with.
FORMER_DEFAULTS: dict[str, Any] = {
    "hrm_r_max": 1000.0,  # now null: the task's largest reward (1000 on the study's tasks)
}

#: Keys that are no longer settings: name -> (the one value still accepted, why).
#: Run directories written before the key went away store that value.
REMOVED_KEYS: dict[str, tuple[Any, str]] = {
    "n_envs": (
        1,
        "training steps one environment per run; start several runs, one per seed, to use "
        "more cores, and rmdsl.envs.make_vec_env for batched environments in Python",
    ),
}


def coerce(key: str, value: Any, label: str | None = None) -> Any:
    """Converts and checks one value of config key ``key`` (see :mod:`rmdsl.runs.rules`).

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


class Checked(dict):
    """A layer of config values each already coerced by its key's rule (:func:`make_config` takes it as it is).

    :func:`load_yaml` returns one: a file's values are checked when it is
    read, so that an error names the file, and are not coerced again.
    """


def check_key(key: Any) -> None:
    """Raises a helpful error for unknown keys (naming the closest valid key)."""
    if not isinstance(key, str):
        raise RmdslError(f"config keys are names, got {shown(key)}")
    if key not in KEYS and key not in REMOVED_KEYS:
        raise RmdslError(f"unknown config key {shown(key)}{did_you_mean(key, KEYS, '; ')}")


def _check_removed(key: str, value: Any) -> None:
    kept, why = REMOVED_KEYS[key]
    try:
        same = check_value(value, Rule("int"), key) == kept
    except RmdslError:
        same = False
    if not same:
        raise RmdslError(f"{key} is not a setting any more: {why}; remove {key}={shown(value)}")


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


def load_yaml(path: str | Path) -> Checked:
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
        return Checked()
    if not isinstance(loaded, dict):
        raise RmdslError(f"{path}: a config file must be a mapping of keys to values")
    out = Checked()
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


def make_config(*layers: Mapping[str, Any], validate: bool = True) -> TrainConfig:
    """Builds a validated config from layers applied in order (later wins): each value coerced once.

    ``algo`` is derived when no layer names one: ``ddpg`` for HRM (the
    study's option learner), else ``sac``. With ``validate`` false the rules
    between keys are left for the caller's :meth:`TrainConfig.validate`
    (``rmc train`` picks the algorithm from the environment first).

    Raises:
        RmdslError: An unknown key, or a value outside its rule (see :data:`RULES`).
    """
    values: dict[str, Any] = {}
    for layer in layers:
        checked = isinstance(layer, Checked)
        for key, value in layer.items():
            check_key(key)
            if key in REMOVED_KEYS:
                _check_removed(key, value)
                values.pop(key, None)
            else:
                values[key] = value if checked else coerce(key, value)
    if values.get("algo") is None:
        values["algo"] = derived_algo(values.get("method"))
    config = TrainConfig(**values)
    return config.validate() if validate else config


def derived_algo(method: str | None) -> str:
    """The algorithm a config gets when no layer names one: ``ddpg`` for HRM (the study's option learner), else ``sac``."""
    return "ddpg" if method == "hrm" else "sac"
