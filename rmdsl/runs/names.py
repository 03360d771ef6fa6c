"""Names of runs: method labels (``sac-crm``, ``ddpg-crm-shaping``) and task labels.

These names are shared by study files (``rmc sweep``), sweep directories
(``OUT/<task>/<method>/seed<k>``), reports (``rmc report``) and the reference
CSVs of the original study, so they have one owner: this module. It is plain
text handling over :mod:`rmdsl.runs.config`'s choices and needs no torch.

A method label is ``ALGO-METHOD`` with ``-shaping`` appended when automated
reward shaping is on, e.g. ``sac-crm``, ``ddpg-hrm``, ``td3-cross-shaping``,
and with the backend in front when it is not the default SB3 one:
``sbx-sac-crm`` is SAC-CRM on JAX, so a study can compare the two and a
report tells them apart (``sb3-sac-crm`` is read as ``sac-crm``).
:func:`parse_method` also reads the original code's ``METHOD-ALGO`` order
(``hrm-ddpg``, as in the reference CSVs); :func:`method_label` always writes
``ALGO-METHOD``. A run seeded from a skill run (``init_from_skills``,
``rmc train --init-from-skills``) gets ``-seeded`` after its method label
(``sac-crm-seeded``): it is another method than the same learner from
scratch, so its default folder (``rmc train``), its folder in a sweep and
its curve in a report are its own. A study names it so, with
``init_from_skills`` (the skill run) in its settings.
A task label is what the reference data calls a task: ``half_cheetah_task1``
for ``tasks/half_cheetah/task1.rm`` and for ``rmdsl/HalfCheetah-Task1-v0``
(the same task on its own environment); an id that runs a task on another
environment keeps its own name (``Point1D-Task1-v0``), and a run whose
``env_id`` overrides the task's environment gets ``-on-<env>`` appended.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import PurePath

from rmdsl.compiler.shipped import SHIPPED_TASKS, is_task_id
from rmdsl.errors import RmdslError
from rmdsl.runs.config import ALGOS, BACKENDS, METHODS, TrainConfig

__all__ = ["MethodSpec", "method_label", "parse_method", "run_method_label", "task_label"]

SHAPING_SUFFIX = "shaping"
#: The suffix of geometry shaping (``shaping_potential: geometry``).
GEOMETRY_SUFFIX = "geoshaping"
#: The suffix of a run seeded from skills (``init_from_skills``).
SEEDED_SUFFIX = "seeded"
#: The backend a label without one means: the configuration's default.
DEFAULT_BACKEND = TrainConfig.backend
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class MethodSpec:
    """The settings a method label stands for."""

    algo: str
    method: str
    shaping: bool = False
    backend: str = DEFAULT_BACKEND
    potential: str = "machine"
    seeded: bool = False

    @property
    def label(self) -> str:
        """The label, e.g. ``ddpg-crm-shaping``, ``sbx-sac-crm`` or ``sac-crm-seeded``."""
        label = method_label(self.algo, self.method, self.shaping, self.backend, self.potential)
        return f"{label}-{SEEDED_SUFFIX}" if self.seeded else label

    def settings(self) -> dict:
        """The configuration keys this method sets (a seeded method's skill run is a setting of its own)."""
        return {"algo": self.algo, "method": self.method, "shaping": self.shaping, "backend": self.backend,
                "shaping_potential": self.potential}


def method_label(algo: str, method: str, shaping: bool = False, backend: str = DEFAULT_BACKEND,
                 potential: str = "machine") -> str:
    """``ALGO-METHOD``, plus ``-shaping`` (``-geoshaping`` for geometry shaping), after ``BACKEND-`` unless it is SB3."""
    prefix = "" if backend == DEFAULT_BACKEND else f"{backend}-"
    suffix = (GEOMETRY_SUFFIX if potential == "geometry" else SHAPING_SUFFIX) if shaping else None
    return f"{prefix}{algo}-{method}" + (f"-{suffix}" if suffix else "")


def run_method_label(config: TrainConfig) -> str:
    """The method label of what a configuration trains (its backend, algorithm, method, shaping and seeding)."""
    label = method_label(config.algo, config.method, config.shaping, config.backend, config.shaping_potential)
    return f"{label}-{SEEDED_SUFFIX}" if config.init_from_skills is not None else label


def parse_method(text: str) -> MethodSpec:
    """The backend, algorithm, method, shaping and seeding of a label such as ``ddpg-crm-shaping``.

    Raises:
        RmdslError: The label is not ``[BACKEND-]ALGO-METHOD[-shaping][-seeded]`` with
            a known backend, algorithm and method (the message lists the
            valid parts).
    """
    parts = str(text).strip().lower().split("-")
    seeded = len(parts) >= 3 and parts[-1] == SEEDED_SUFFIX
    if seeded:
        parts = parts[:-1]
    backend = DEFAULT_BACKEND
    if len(parts) >= 3 and parts[0] in BACKENDS:
        backend, parts = parts[0], parts[1:]
    if len(parts) >= 2 and parts[0] in METHODS and parts[1] in ALGOS:
        parts[0], parts[1] = parts[1], parts[0]  # the original code's order: hrm-ddpg
    shaping = len(parts) == 3 and parts[2] in (SHAPING_SUFFIX, GEOMETRY_SUFFIX)
    if len(parts) not in (2, 3) or (len(parts) == 3 and not shaping) or parts[0] not in ALGOS or parts[1] not in METHODS:
        raise RmdslError(
            f"unknown method {text!r}: write ALGO-METHOD, ALGO-METHOD-shaping or ALGO-METHOD-geoshaping (then "
            f"-{SEEDED_SUFFIX} for a run seeded from skills) with ALGO one of "
            f"{', '.join(ALGOS)} and METHOD one of {', '.join(METHODS)}, optionally after a backend "
            f"({'- or '.join(BACKENDS)}-; default {DEFAULT_BACKEND}) (e.g. sac-crm, ddpg-hrm, ddpg-crm-shaping, sbx-sac-crm)"
        )
    potential = "geometry" if shaping and parts[2] == GEOMETRY_SUFFIX else "machine"
    return MethodSpec(parts[0], parts[1], shaping, backend, potential, seeded)


def task_label(task: str, env_id: str | None = None) -> str:
    """The name of a task (a file path or a registered id), as the reference data names tasks.

    Args:
        task: A task file path or a registered ``rmdsl/...`` id.
        env_id: The run's ``env_id`` override, if any.
    """
    if is_task_id(task) and task in SHIPPED_TASKS:
        entry = SHIPPED_TASKS[task]
        base = _file_label(entry.task_file) if entry.env_id is None else task.split("/", 1)[1]
    else:
        base = _file_label(task)
    if env_id:
        base += "-on-" + env_id.split("/", 1)[-1]
    return _UNSAFE.sub("-", base)


def _file_label(path: str) -> str:
    p = PurePath(path)
    stem = p.name[: -len(p.suffix)] if p.suffix else p.name
    return f"{p.parent.name}_{stem}" if p.parent.name else stem
