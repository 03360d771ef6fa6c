"""Evaluating trained runs (the ``rmc eval`` command)."""

from __future__ import annotations

import sys
from pathlib import Path

from rmdsl.errors import RmdslError
from rmdsl.runs.checkpoint_manifest import CheckpointDamaged
from rmdsl.learners.factory import build_env, load_model
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.run_dir import RunDir
from rmdsl.learners.subnormals import flushing_subnormals
from rmdsl.learners.training import evaluate
from rmdsl.learners.video import record_video
from rmdsl.learners.visits import VisitCounter
from rmdsl.render import graphviz_render


def _load_best_model(run: RunDir, resolved: ResolvedRun, env, step: int | None = None) -> tuple[object, Path]:
    """The final model, else the newest checkpoint's model that verifies and loads (or the one at ``step``).

    A model that cannot be used is reported on stderr and the next one is
    tried (a final or kept model has no manifest: it counts as damaged when
    it does not load).

    Raises:
        RmdslError: No model at all (or at ``step``), or none usable (naming each problem).
    """
    problems = []
    for path in run.models_to_try(step):
        try:
            run.verify_model(path)
            try:
                return load_model(resolved, path, env), path
            except Exception as exc:  # bad bytes fail in zipfile, torch or SB3 with many types
                raise CheckpointDamaged(path.parent, [(path.name, f"cannot be loaded ({type(exc).__name__}: {exc})")]) from exc
        except CheckpointDamaged as exc:
            problems.append(str(exc))
            print(f"rmc eval: skipping a damaged model: {exc}", file=sys.stderr)
    details = "\n".join(f"  {p}" for p in problems)
    raise RmdslError(f"{run.path}: no usable model:\n{details}")


@flushing_subnormals()
def evaluate_run(path: Path, episodes: int, seed: int = 0, video: str | None = None, trace: str | None = None,
                 step: int | None = None) -> dict:
    """Loads a run's model and evaluates it; optionally records the first episode and draws a trace.

    Args:
        path: The run directory.
        episodes: How many deterministic episodes.
        seed: The first episode's reset seed (episode ``k`` gets ``seed + k``).
        video: An MP4 file for the first episode (:func:`rmdsl.learners.video.record_video`).
        trace: A diagram file (``.dot``, ``.svg``, ``.png``, ``.pdf``): the
            machine with how often every episode visited each state and arrow
            (:class:`rmdsl.render.dot.Visits`).
        step: Evaluate the model of this step (a checkpoint's, or one that
            ``keep_models`` kept) instead of the final one.

    Runs with subnormals flushed, as training did (:mod:`rmdsl.learners.subnormals`).
    """
    run = RunDir(path)
    resolved = ResolvedRun.stored(path, progress=False)  # the task text stored with the run, not the task file
    env = build_env(resolved, shaped=False)
    model, model_path = _load_best_model(run, resolved, env, step)
    counter = VisitCounter() if trace else None
    report = evaluate(model, env, episodes, seed=seed, visits=counter)
    report["model"] = str(model_path)
    env.close()
    if counter is not None:
        graphviz_render.render(resolved.task.machine, trace, visits=counter.visits())
    if video:
        report["frames"] = record_video(resolved, model, video, seed)
    return report

