"""``rmc eval``: evaluate a trained run, optionally recording a video."""

from __future__ import annotations

import argparse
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
    p.add_argument("--step", metavar="N", help="evaluate the model of step N: a checkpoint's, or one kept by "
                                               "keep_models (default: the final model, else the newest checkpoint's)")
    p.add_argument(
        "--video", type=nonempty, metavar="OUT.mp4",
        help="record the first episode to an MP4 file: the camera follows the robot, the task's points and "
             "regions are drawn, a caption shows the machine state, the true propositions, reward and return",
    )
    p.add_argument(
        "--trace", type=nonempty, metavar="OUT",
        help="draw the machine with how often the episodes visited each state and edge "
             "(.dot, .svg, .png or .pdf; all but .dot need Graphviz)",
    )
    p.set_defaults(run=run)


def parse_step(text: str | None) -> int | None:
    """The ``--step`` of ``rmc eval`` and ``rmc solve``: which saved model, by its step (``None``: the default one).

    Raises:
        RmdslError: Not a whole number of steps.
    """
    if text is None:
        return None
    from rmdsl.runs.config import MAX_STEPS
    from rmdsl.runs.rules import Rule, check_value

    return check_value(text, Rule("int", low=0, high=MAX_STEPS), "--step")


def check_trace_path(text: str) -> Path:
    """The ``--trace`` target: a diagram file that can be written, checked before any episode runs.

    Raises:
        RmdslError: A suffix that names no diagram format, a directory, a
            missing folder, or a format that needs Graphviz's ``dot`` when it
            is not installed.
    """
    from rmdsl.cli.render_cmd import check_output
    from rmdsl.render.graphviz_render import DOT_NOT_FOUND, have_dot

    path = Path(text)
    if path.is_dir():
        raise RmdslError(f"--trace {text} is a directory; name a diagram file")
    check_output(path, "--trace")
    if not path.parent.is_dir():
        raise RmdslError(f"--trace {text}: no folder {path.parent}")
    if path.suffix.lower() not in (".dot", ".gv") and not have_dot():
        raise RmdslError(f"--trace {text}: {DOT_NOT_FOUND}")
    return path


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


def prepare_video(text: str) -> Path:
    """Checks the ``--video`` target and picks MuJoCo's offscreen renderer, before any episode runs.

    Both must happen before the first episode (MuJoCo reads ``MUJOCO_GL``
    once, when it is imported), so that a command that records a video
    fails in a second, not after its episodes.

    Raises:
        RmdslError: As :func:`check_video_path`, or no offscreen renderer works.
    """
    path = check_video_path(text)
    from rmdsl.envs.offscreen import choose_gl_backend

    choose_gl_backend()
    return path


def run(args: argparse.Namespace) -> int:
    from rmdsl.runs.config import MAX_SEED
    from rmdsl.runs.rules import Rule, check_value

    step = parse_step(args.step)
    args.episodes = check_value(args.episodes, Rule("int", low=1, high=10**6), "--episodes")
    args.seed = check_value(args.seed, Rule("int", low=0, high=MAX_SEED), "--seed")
    if args.trace:
        check_trace_path(args.trace)
    if args.video:
        prepare_video(args.video)
    from rmdsl.learners.evaluation import evaluate_run

    report = evaluate_run(Path(args.run_dir), args.episodes, seed=args.seed, video=args.video, trace=args.trace, step=step)
    print(f"run {args.run_dir}: {report['model']}")
    print(f"  episodes:    {args.episodes}")
    print(f"  return:      mean {report['mean_return']:.1f}, min {report['min_return']:.1f}, max {report['max_return']:.1f}")
    print(f"  completions: mean {report['mean_completions']:.2f} per episode")
    if args.video:
        print(f"  video:       {args.video} ({report['frames']} frames)", file=sys.stderr)
    if args.trace:
        print(f"  trace:       {args.trace}", file=sys.stderr)
    return 0
