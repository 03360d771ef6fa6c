"""The learner layer: CRM, HRM, cross-product baselines and reward shaping over SB3.

Imports torch and stable-baselines3; nothing below this layer does. The names
below are imported on first use, so importing the package costs nothing;
``TrainConfig`` and ``make_config`` come from the run layer
(:mod:`rmdsl.runs.config`), which imports without the ``rl`` extra.
"""

from __future__ import annotations

import importlib

#: Public name -> module that defines it.
_EXPORTS = {
    "TrainConfig": "rmdsl.runs.config",
    "make_config": "rmdsl.runs.config",
    "CounterfactualMachine": "rmdsl.learners.crm_buffer",
    "CRMReplayBuffer": "rmdsl.learners.crm_buffer",
    "CRMPPO": "rmdsl.learners.crm_ppo",
    "HRM": "rmdsl.learners.hrm",
    "ResolvedRun": "rmdsl.learners.resolved_run",
    "TrainResult": "rmdsl.learners.training",
    "evaluate": "rmdsl.learners.training",
    "train": "rmdsl.learners.training",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'rmdsl.learners' has no attribute {name!r}")
