"""``rmc eval``: evaluate a trained run, optionally recording a video."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``eval`` subcommand."""
    p = sub.add_parser(
        "eval",
        help="evaluate a trained run",
        description="Run deterministic episodes with a run's final (or latest checkpointed) model and report returns.",
    )
    p.add_argument("run_dir", metavar="RUN", help="a run directory written by rmc train")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default: 10)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the first episode")
    p.add_argument("--video", metavar="OUT.mp4", help="record the first episode to an MP4 file")
    p.set_defaults(run=run)


def _prepare_offscreen() -> None:
    # MuJoCo picks its GL backend when first imported: EGL (GPU driver, or
    # Mesa's software EGL) or OSMesa. Choose one that exists before that.
    if "MUJOCO_GL" in os.environ:
        return
    import ctypes.util

    for backend, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise RmdslError("--episodes must be at least 1")
    if args.video:
        _prepare_offscreen()
    from rmdsl.learners.evaluation import evaluate_run

    report = evaluate_run(Path(args.run_dir), args.episodes, seed=args.seed, video=args.video)
    print(f"run {args.run_dir}: {report['model']}")
    print(f"  episodes:    {args.episodes}")
    print(f"  return:      mean {report['mean_return']:.1f}, min {report['min_return']:.1f}, max {report['max_return']:.1f}")
    print(f"  completions: mean {report['mean_completions']:.2f} per episode")
    if args.video:
        print(f"  video:       {args.video}", file=sys.stderr)
    return 0
