"""``rmc eval``: evaluate a trained run, optionally recording a video."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from rmdsl.cli.argtypes import nonempty
from rmdsl.errors import RmdslError


def register(sub) -> None:
    """Adds the ``eval`` subcommand."""
    p = sub.add_parser(
        "eval",
        help="evaluate a trained run",
        description="Run deterministic episodes with a run's final (or latest checkpointed) model and report returns.",
    )
    p.add_argument("run_dir", type=nonempty, metavar="RUN", help="a run directory written by rmc train")
    p.add_argument("--episodes", default="10", help="number of episodes, 1 to 1e6 (default: 10)")
    p.add_argument("--seed", default="12345", help="seed of the first episode, 0 to 2147483647 (default: 12345)")
    p.add_argument("--video", type=nonempty, metavar="OUT.mp4", help="record the first episode to an MP4 file")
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


def check_video_path(text: str) -> Path:
    """The ``--video`` target: an ``.mp4`` file that can be created.

    Raises:
        RmdslError: Another suffix (imageio would pick another writer or
            none), a directory, an existing FIFO or device, or a missing
            folder.
    """
    path = Path(text)
    if path.suffix.lower() != ".mp4":
        shown = repr(path.suffix) if path.suffix else "no suffix"
        raise RmdslError(f"--video must name an .mp4 file, got {text!r} ({shown})")
    if path.is_dir():
        raise RmdslError(f"--video {text} is a directory; name an .mp4 file")
    if path.exists() and not path.is_file():
        # ffmpeg seeks back to finish an MP4, so a FIFO or device would hang it or lose the video
        raise RmdslError(f"--video {text} exists and is not a regular file (a FIFO or device); an MP4 needs a seekable file")
    if not path.parent.is_dir():
        raise RmdslError(f"--video {text}: no folder {path.parent}")
    return path


def run(args: argparse.Namespace) -> int:
    from rmdsl.runs.config import MAX_SEED
    from rmdsl.runs.rules import Rule, check_value

    args.episodes = check_value(args.episodes, Rule("int", low=1, high=10**6), "--episodes")
    args.seed = check_value(args.seed, Rule("int", low=0, high=MAX_SEED), "--seed")
    if args.video:
        check_video_path(args.video)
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
