"""A training run resolved once: its settings, its task, its environment and its shaping.

A run is defined by a configuration, but three more things follow from it and
used to be worked out again by each user (training, resume, evaluation,
videos, sweeps): the compiled task (a registered id becomes a :class:`Task`
and loses the environment it runs on), the environment override, and the
shaping potentials. :class:`ResolvedRun` is the one place that works them
out; everything downstream takes the value.

Two ways in:

* :meth:`ResolvedRun.resolve` for a new run: compiles ``config.task`` (or
  takes a given task, compiled or as its text: a sweep job's planned text)
  and looks up a registered id's environment, the name resolved once
  (:func:`rmdsl.compiler.shipped.resolve`);
* :meth:`ResolvedRun.stored` for an existing run directory (resume, eval):
  its stored configuration and the task text it stored, never the task file
  again (which may have moved or changed), each read once. Only
  :data:`RESUMABLE_KEYS` may differ from what the run was started with. Such
  a run knows where it was read from (:meth:`ResolvedRun.is_stored_in`), so
  resuming it there does not compare it with itself.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rmdsl.compiler.task_data import Task
from rmdsl.compiler.shipped import resolve as resolve_name
from rmdsl.envs.factory import make_env
from rmdsl.errors import RmdslError
from rmdsl.runs.config import TrainConfig, coerce, make_config
from rmdsl.runs.run_dir import RunDir
from rmdsl.runs.skill_config import SKILL_KEY, is_skill_config
from rmdsl.runs.stored import RESUMABLE_KEYS, another_run, resumable_values
from rmdsl.learners.geometry_shaping import GeometryPotential
from rmdsl.learners.shaping import potentials

__all__ = ["ResolvedRun"]



@dataclass(frozen=True, eq=False)
class ResolvedRun:
    """Everything that defines a run, worked out once.

    Attributes:
        config: The validated configuration.
        task: The compiled task.
        env_id: The environment the run uses instead of the task file's own
            binding (``config.env_id``, or the one a registered id names), or
            ``None``.
        potentials: The shaping potentials ``Φ[u]`` when ``config.shaping``
            is on with the machine potential (see :mod:`rmdsl.learners.shaping`),
            else ``None``.
        geometry: The potential ``Φ(u, s)`` when ``config.shaping`` is on with
            ``shaping_potential: geometry`` (:mod:`rmdsl.learners.geometry_shaping`),
            else ``None``.
        stored_in: The run directory the run was read from
            (:meth:`stored`), else ``None``.
        stored_resumable: The values of :data:`RESUMABLE_KEYS` stored there
            when it was read (a resume may change them), else ``None``.
    """

    config: TrainConfig
    task: Task
    env_id: str | None
    potentials: np.ndarray | None
    geometry: GeometryPotential | None = None
    stored_in: Path | None = None
    stored_resumable: dict[str, Any] | None = None

    @property
    def stored_steps(self) -> int | None:
        """The ``total_steps`` stored where the run was read from (``None``: not read from a run directory)."""
        return None if self.stored_resumable is None else self.stored_resumable["total_steps"]

    @classmethod
    def resolve(cls, config: TrainConfig, task: Task | str | None = None) -> ResolvedRun:
        """A new run of ``config``.

        Args:
            config: The configuration.
            task: The task to use instead of reading ``config.task``: compiled,
                or its text (compiled here: the text a sweep planned with).
                ``config.task`` then only names it and a registered id's
                environment.

        Raises:
            RmdslError: The task cannot be found or compiled.
            SourceError: Problems in the task's text.
        """
        task, override = resolve_name(config.task, task)
        env_id = config.env_id or override
        if config.shaping and config.shaping_potential == "geometry":
            geometry = GeometryPotential.for_task(task, env_id, config.geometry_weight, config.rs_gamma)
            return cls(config, task, env_id, None, geometry)
        phi = potentials(task.machine.tables, config.rs_gamma, config.rs_sign) if config.shaping else None
        return cls(config, task, env_id, phi)

    @classmethod
    def stored(cls, path: str | Path, **changes: Any) -> ResolvedRun:
        """The run stored in the directory ``path``, with the allowed ``changes``.

        ``config.yaml`` and ``task.rm`` are each read once.

        Args:
            path: A run directory.
            **changes: New values of :data:`RESUMABLE_KEYS` (``None`` keeps the stored one).

        Raises:
            RmdslError: Not a run directory, a damaged ``config.yaml`` or
                ``task.rm``, a change of a key that a run cannot change, or
                fewer ``total_steps`` than the run trains to (a run may
                train longer, not shorter).
        """
        bad = sorted(set(changes) - set(RESUMABLE_KEYS))
        if bad:
            raise RmdslError(f"a stored run keeps its settings; {', '.join(bad)} cannot change (only {', '.join(RESUMABLE_KEYS)})")
        run = RunDir(path)
        stored = run.read_config()
        if is_skill_config(stored):
            # A skill has no task to evaluate or resume as one; say what to do instead of naming its unknown keys.
            raise RmdslError(f"{run.path} is a skill run (rmc skills {stored.get(SKILL_KEY)}), not a task's: it has no "
                             f"task of its own; run a task with it: rmc solve TASK --skills {run.path}")
        changes = {k: v for k, v in changes.items() if v is not None}
        if changes.get("stop_when_solved") and not coerce("eval_every", stored.get("eval_every", TrainConfig.eval_every)):
            # make_config would say "give eval_every", which a resumed run cannot change.
            raise RmdslError(f"{run.path} never evaluates (eval_every 0), so stop_when_solved cannot end it; "
                             "train a new run with eval_every and stop_when_solved")
        config = make_config(stored, changes)
        kept = resumable_values(stored)
        was = kept["total_steps"]
        if config.total_steps < was:
            raise another_run(run.path, [("total_steps", was, config.total_steps)])
        return replace(cls.resolve(config, task=run.read_task()), stored_in=run.path,
                       stored_resumable=kept)

    def is_stored_in(self, path: str | Path) -> bool:
        """Whether this run was read from the run directory ``path`` (:meth:`stored`): it is the run stored there."""
        return self.stored_in is not None and self.stored_in.resolve() == Path(path).resolve()

    def make_env(self, *, render_mode: str | None = None) -> gym.Env:
        """The run's environment: the task on its (resolved) environment, unshaped, unmonitored."""
        return make_env(
            self.task, env_id=self.env_id, max_episode_steps=self.config.max_episode_steps, render_mode=render_mode
        )
