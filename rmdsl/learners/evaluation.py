"""Evaluating trained runs (the ``rmc eval`` command)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.runs import checkpoint_manifest
from rmdsl.runs.checkpoint_manifest import CheckpointDamaged
from rmdsl.learners.factory import build_env, load_model
from rmdsl.learners.resolved_run import ResolvedRun
from rmdsl.runs.run_dir import FINAL_MODEL, RunDir
from rmdsl.learners.subnormals import flushing_subnormals
from rmdsl.learners.training import evaluate


OFFSCREEN_HINT = (
    "MuJoCo videos need an offscreen renderer: EGL (an EGL-capable GPU driver, or Mesa's libegl1 with "
    "libgl1-mesa-dri) or OSMesa (apt-get install libosmesa6); rmc eval picks whichever is installed, "
    "or set MUJOCO_GL=egl|osmesa yourself."
)


def _load_best_model(run: RunDir, resolved: ResolvedRun, env) -> tuple[object, Path]:
    """The final model, else the newest checkpoint's model that verifies and loads.

    A model that cannot be used is reported on stderr and the next one is
    tried (the final model has no manifest: it counts as damaged when it
    does not load).

    Raises:
        RmdslError: No model at all, or none usable (naming each problem).
    """
    final = run.path / FINAL_MODEL
    candidates = ([final] if final.exists() else []) + [c / "model.zip" for c in run.checkpoint_dirs()]
    if not candidates:
        raise RmdslError(f"{run.path} has no final model and no checkpoint")
    problems = []
    for path in candidates:
        try:
            if path != final:
                checkpoint_manifest.verify(path.parent, only=[path.name])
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
def evaluate_run(path: Path, episodes: int, seed: int = 0, video: str | None = None) -> dict:
    """Loads a run's model and evaluates it; optionally records the first episode.

    Runs with subnormals flushed, as training did (:mod:`rmdsl.learners.subnormals`).
    """
    run = RunDir(path)
    resolved = ResolvedRun.stored(path, progress=False)  # the task text stored with the run, not the task file
    env = build_env(resolved, shaped=False)
    model, model_path = _load_best_model(run, resolved, env)
    report = evaluate(model, env, episodes, seed=seed)
    report["model"] = str(model_path)
    env.close()
    if video:
        record_video(resolved, model, video, seed)
    return report


def record_video(run: ResolvedRun, model, out: str, seed: int) -> None:
    """Records one deterministic episode to an MP4 file."""
    import imageio.v2 as imageio

    env = run.make_env(render_mode="rgb_array")
    frames = []
    obs, _ = env.reset(seed=seed)
    done = False
    start = True  # a new episode for stateful controllers (HRM's option), as in evaluate()
    try:
        while not done:
            action, _ = model.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            obs, _, terminated, truncated, _ = env.step(action)
            frame = env.render()
            if frame is None:
                raise RmdslError("the environment returned no frame")
            frames.append(np.asarray(frame))
            done = terminated or truncated
    except RmdslError:
        raise
    except Exception as exc:  # GL errors differ by backend
        raise RmdslError(f"offscreen rendering failed ({type(exc).__name__}: {exc}). {OFFSCREEN_HINT}") from None
    finally:
        env.close()
    fps = env.metadata.get("render_fps", 30)
    try:
        imageio.mimsave(out, frames, fps=fps)
    except Exception as exc:  # imageio raises several types when ffmpeg is missing
        raise RmdslError(f"cannot write {out}: {exc} (pip install imageio-ffmpeg)") from None
