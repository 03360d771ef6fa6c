"""The learner layer: CRM, HRM, cross-product baselines and reward shaping over SB3.

Imports torch and stable-baselines3; nothing below this layer does. The names
below are imported on first use, so importing the package costs nothing;
``TrainConfig`` and ``make_config`` come from the run layer
(:mod:`rmdsl.runs.config`), which imports without the ``rl`` extra.
"""

from __future__ import annotations

import importlib
import sys
import types

#: Public name -> module that defines it.
_EXPORTS = {
    "TrainConfig": "rmdsl.runs.config",
    "make_config": "rmdsl.runs.config",
    "CounterfactualMachine": "rmdsl.learners.crm_buffer",
    "CRMReplayBuffer": "rmdsl.learners.crm_buffer",
    "CRMPPO": "rmdsl.learners.crm_ppo",
    "HRM": "rmdsl.learners.hrm",
    "ResolvedRun": "rmdsl.learners.resolved_run",
    "TrainResult": "rmdsl.learners.train",
    "evaluate": "rmdsl.learners.train",
    "train": "rmdsl.learners.train",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'rmdsl.learners' has no attribute {name!r}")


class _LearnersPackage(types.ModuleType):
    """The package module, whose public ``train`` stays the function.

    Importing the submodule ``rmdsl.learners.train`` makes the import system
    bind the *module* to the package's ``train`` attribute; the eager package
    rebound the function over it, and users write ``from rmdsl.learners
    import train``. This data descriptor keeps that meaning with lazy imports
    (the submodule itself: ``importlib.import_module("rmdsl.learners.train")``).
    """

    @property
    def train(self):
        return getattr(importlib.import_module("rmdsl.learners.train"), "train")

    @train.setter
    def train(self, value) -> None:  # the import system's binding of the submodule
        pass


sys.modules[__name__].__class__ = _LearnersPackage
