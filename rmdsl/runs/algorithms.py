"""The registry of algorithms: every fact about a learner that rmdsl acts on, in one table.

Config validation (:mod:`rmdsl.runs.config`), the model factory
(:mod:`rmdsl.learners.factory`), the JAX backend
(:mod:`rmdsl.learners.sbx_backend`) and HRM's option learners all read
:data:`ALGORITHMS`; none keeps a list of its own. The learner classes are
named by import path (``"stable_baselines3:SAC"``) and imported only when a
model is built (:meth:`Algorithm.learner_class`), so this module, like the
whole run layer, imports no torch, JAX or Gymnasium.

Activations are in the same form (:data:`ACTIVATIONS`): the name a config
uses, and the function each backend's policies take.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

__all__ = [
    "ACTIVATIONS",
    "ALGORITHMS",
    "Activation",
    "Algorithm",
    "BACKENDS",
    "OFF_POLICY_SETTINGS",
    "SETTING_READERS",
    "import_path",
    "listing",
    "names",
]

#: Who implements the learners: stable-baselines3 (and sb3-contrib) on torch,
#: or SBX, the JAX port of SB3 (the ``jax`` extra).
BACKENDS = ("sb3", "sbx")


def import_path(path: str) -> object:
    """The object an import path ``"package.module:Name"`` names (imported now)."""
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class Algorithm:
    """One learner and what rmdsl needs to know about it.

    Attributes:
        name: The ``algo`` a config names.
        sb3: Import path of the torch learner (stable-baselines3 or sb3-contrib).
        sbx: Import path of SBX's learner, or ``""`` where ``backend: sbx``
            does not offer it (SBX's DQN and PPO are left out: CRM uses its
            own PPO, and DQN's discrete tasks are cheap anyway).
        off_policy: Learns from a replay buffer (CRM's buffer serves it);
            otherwise on-policy rollouts (PPO, CRM's on-policy form).
        action_spaces: The Gymnasium action spaces its policies act in
            (``"box"``, ``"discrete"``).
        soft_updates: Polyak-averages target networks, so it takes ``tau``
            (CrossQ has no target networks; DQN copies its target every
            ``target_update_interval`` steps).
        action_noise: Explores with Gaussian action noise (``action_noise``
            is its standard deviation); SAC-like learners explore with their
            own stochastic policy.
        hrm_option: Usable as HRM's option learner: off-policy, with target
            networks (soft-updated with ``tau``, or DQN's hard copies every
            ``target_update_interval`` steps), in the action spaces of
            :attr:`action_spaces` (SAC, TD3, DDPG and TQC for Box actions,
            DQN for Discrete ones; CrossQ has no target networks).
        own_settings: The config keys only this learner takes, passed to
            its constructor under the same names.
        default_batch: Its batch (or PPO's minibatch) of one experience per
            step, the study's: 100, and SB3's 64 for PPO. Methods scale it
            (:mod:`rmdsl.learners.methods`).
    """

    name: str
    sb3: str
    sbx: str
    off_policy: bool
    action_spaces: tuple[str, ...]
    soft_updates: bool
    action_noise: bool
    hrm_option: bool
    own_settings: tuple[str, ...] = ()
    default_batch: int = 100

    def learner_class(self, backend: str) -> type:
        """The class that implements it on ``backend`` (imports the library now).

        Raises:
            ValueError: The backend does not offer it (config validation
                refuses such a run first).
        """
        path = self.sb3 if backend == "sb3" else self.sbx
        if not path:
            raise ValueError(f"backend {backend} has no {self.name}")
        return import_path(path)  # type: ignore[return-value]


_BOX = ("box",)
ALGORITHMS: Mapping[str, Algorithm] = MappingProxyType({
    a.name: a
    for a in (
        Algorithm("sac", "stable_baselines3:SAC", "sbx:SAC", True, _BOX, True, False, True),
        Algorithm("td3", "stable_baselines3:TD3", "sbx:TD3", True, _BOX, True, True, True),
        Algorithm("ddpg", "stable_baselines3:DDPG", "sbx:DDPG", True, _BOX, True, True, True),
        Algorithm("ppo", "stable_baselines3:PPO", "", False, ("box", "discrete"), False, False, False,
                  own_settings=("n_steps", "n_epochs", "ent_coef"), default_batch=64),
        Algorithm("dqn", "stable_baselines3:DQN", "", True, ("discrete",), False, False, True,
                  own_settings=("exploration_fraction", "target_update_interval")),
        Algorithm("tqc", "sb3_contrib:TQC", "sbx:TQC", True, _BOX, True, False, True),
        Algorithm("crossq", "sb3_contrib:CrossQ", "sbx:CrossQ", True, _BOX, False, False, False),
    )
})


def names(**facts: object) -> tuple[str, ...]:
    """The algorithms with the given facts, in registry order: ``names(off_policy=True)``."""
    return tuple(a.name for a in ALGORITHMS.values() if all(getattr(a, k) == v for k, v in facts.items()))


def listing(**facts: object) -> str:
    """:func:`names` grouped by action space, for messages: ``"ddpg, sac (Box actions); dqn (Discrete actions)"``.

    Names are sorted within a group; groups follow the first of their
    algorithms in registry order.
    """
    groups: dict[tuple[str, ...], list[str]] = {}
    for name in names(**facts):
        groups.setdefault(ALGORITHMS[name].action_spaces, []).append(name)
    spaces = {"box": "Box", "discrete": "Discrete"}
    return "; ".join(
        f"{', '.join(sorted(group))} ({' or '.join(spaces[k] for k in kinds)} actions)" for kinds, group in groups.items()
    )


#: The replay settings every off-policy learner takes (and no on-policy one).
OFF_POLICY_SETTINGS = ("buffer_size", "learning_starts", "train_freq", "gradient_steps")


def _readers() -> Mapping[str, tuple[str, ...]]:
    readers: dict[str, list[str]] = {}
    for algorithm in ALGORITHMS.values():
        for key in algorithm.own_settings:
            readers.setdefault(key, []).append(algorithm.name)
    readers["tau"] = list(names(soft_updates=True))
    readers["action_noise"] = list(names(action_noise=True))
    for key in OFF_POLICY_SETTINGS:
        readers[key] = list(names(off_policy=True))
    return MappingProxyType({k: tuple(v) for k, v in readers.items()})


#: The config keys only some learners read, each with the algorithms that read it (derived from the table
#: above, as :func:`rmdsl.learners.methods.off_policy_kwargs` passes them), so that validation can refuse
#: one set for a learner that would ignore it.
SETTING_READERS: Mapping[str, tuple[str, ...]] = _readers()


@dataclass(frozen=True)
class Activation:
    """A hidden-layer activation by the name a config gives it.

    Attributes:
        name: ``activation`` in a config.
        torch: Import path of the torch module class (backend sb3, HRM's controller).
        flax: Import path of the flax function (backend sbx).
    """

    name: str
    torch: str
    flax: str

    def function(self, backend: str) -> object:
        """What the policies of ``backend`` take as ``activation_fn`` (imports the library now)."""
        return import_path(self.torch if backend == "sb3" else self.flax)


ACTIVATIONS: Mapping[str, Activation] = MappingProxyType({
    a.name: a
    for a in (
        Activation("relu", "torch.nn:ReLU", "flax.linen:relu"),
        Activation("tanh", "torch.nn:Tanh", "flax.linen:tanh"),
    )
})
