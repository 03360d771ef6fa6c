"""Who implements a run's learner: stable-baselines3 on torch (``sb3``) or SBX on JAX (``sbx``).

:func:`backend` is the one place that picks by ``config.backend``; what it
returns answers every question that differs between the two (the learner
class of an algorithm, the activation function, the torch device, the
constructor settings every learner of the backend gets). The classes come
from the registry (:mod:`rmdsl.runs.algorithms`), which names both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch as th

from rmdsl.errors import RmdslError
from rmdsl.learners.baselines_ddpg import BaselinesDDPG, uses_baselines_ddpg
from rmdsl.runs.algorithms import ACTIVATIONS, ALGORITHMS
from rmdsl.runs.config import TrainConfig

__all__ = ["Backend", "backend", "check_device"]


@dataclass(frozen=True)
class Backend:
    """The learners of one backend.

    Attributes:
        name: ``sb3`` or ``sbx``.
        device: The torch device of the learner (SBX keeps torch on the CPU;
            its JAX device is chosen by :func:`backend`).
        extra_kwargs: Constructor settings every learner of the backend gets.
    """

    name: str
    device: str
    extra_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def learner_class(self, config: TrainConfig) -> type:
        """The class that learns ``config`` (off-policy and plain PPO; CRM's PPO and HRM have their own)."""
        if uses_baselines_ddpg(config):  # torch only (TrainConfig refuses it with sbx)
            return BaselinesDDPG
        return ALGORITHMS[config.algo].learner_class(self.name)

    def activation(self, name: str) -> Any:
        """What this backend's policies take as ``activation_fn`` for the config's ``activation``."""
        return ACTIVATIONS[name].function(self.name)


def backend(config: TrainConfig, strict: bool = True) -> Backend:
    """The learners of ``config.backend``.

    For ``sbx`` this imports JAX (a missing ``jax`` extra fails here with a
    ``ModuleNotFoundError``, before any environment or run file exists) and
    makes the device ``config.device`` names JAX's default.

    Args:
        config: The configuration.
        strict: Fail when the device does not exist here (training). Loading
            a model to evaluate it (``strict=False``) takes what there is, as
            SB3's loader does for a missing CUDA device: a run trained on a
            GPU can be evaluated on a laptop.

    Raises:
        RmdslError: ``strict`` and the device does not exist here.
    """
    if config.backend == "sbx":
        from rmdsl.learners import sbx_backend

        try:
            sbx_backend.select_device(config.device)
        except RmdslError:
            if strict:
                raise
            sbx_backend.select_device("auto")
        return Backend("sbx", "cpu", sbx_backend.MATCH_SB3)
    if strict:
        check_device(config.device)
    return Backend("sb3", config.device)


def check_device(device: str) -> None:
    """Fails when ``device`` names hardware this machine lacks.

    SB3 would quietly fall back to the CPU for ``cuda`` without a GPU, and
    fail deep inside torch for ``cuda:9``; an explicit device is taken at its
    word (``auto`` still picks a GPU when there is one, else the CPU).

    Raises:
        RmdslError: Naming the device and what is available.
    """
    if device in ("cpu", "auto"):
        return
    if device.startswith("cuda"):
        if not th.cuda.is_available():
            raise RmdslError(f"device {device!r}: no CUDA device is available here; use device=cpu or device=auto")
        count = th.cuda.device_count()
        index = int(device.partition(":")[2] or 0)
        if index >= count:
            raise RmdslError(
                f"device {device!r}: this machine has {count} CUDA device(s), "
                f"cuda:0{f' to cuda:{count - 1}' if count > 1 else ''}"
            )
        return
    if device == "mps":
        mps = getattr(th.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise RmdslError("device 'mps': Apple's Metal backend is not available here; use device=cpu or device=auto")
