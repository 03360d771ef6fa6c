"""Videos of a trained run's episode that show the task (``rmc eval --video``).

Each frame is the environment's view of the task (:func:`rmdsl.envs.task_view.task_view`:
a camera on the robot, the task's points and regions in the scene) with a
caption below it (:func:`rmdsl.render.frame_caption.captioned`): the step,
the machine state, the propositions that hold (in the colours of their
regions) and the step's machine reward with the episode's return so far.
The first frame shows the start, before any step.

The episode is the deterministic one :func:`rmdsl.learners.training.evaluate`
runs first for the same seed (the same reset seed, the same policy), so the
video shows the first evaluated episode.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rmdsl.envs.task_view import proposition_colour, task_view
from rmdsl.errors import RmdslError
from rmdsl.render.frame_caption import INK, Segment, captioned

__all__ = ["caption_lines", "record_frames", "record_video"]

_MUTED = (120, 120, 120)


def caption_lines(machine, step: int, state: int, labels: Sequence[str], reward: float | None,
                  total: float) -> list[list[Segment]]:
    """The caption of one frame (``reward`` is ``None`` at the start, before any step).

    Args:
        machine: The reward machine (for state names and proposition order).
        step: Steps taken so far.
        state: The machine state after the step.
        labels: The propositions that hold in the new environment state.
        reward: The step's machine reward.
        total: The return so far.
    """
    props = machine.propositions
    name = machine.state_label(state)
    shown = f"u{state}" if name == f"u{state}" else f"u{state} ({name})"
    if state in machine.terminal:
        shown += ", terminal"
    held: list[Segment] = [("true: ", INK)]
    if labels:
        for k, p in enumerate(sorted(labels, key=props.index)):
            held += ([(", ", INK)] if k else []) + [(p, proposition_colour(props.index(p)))]
    else:
        held.append(("none", _MUTED))
    step_reward = "start" if reward is None else f"{reward:+.2f}"
    return [
        [(f"step {step}", INK), ("   state ", _MUTED), (shown, INK)],
        held,
        [("reward ", _MUTED), (step_reward, INK), ("   return ", _MUTED), (f"{total:.2f}", INK)],
    ]


def record_frames(env, policy, seed: int, *, width: int = 640, height: int = 352, max_frames: int | None = None):
    """The captioned frames of one episode (a list of ``(H, W, 3)`` uint8 arrays).

    Args:
        env: The task's :class:`~rmdsl.envs.wrapper.RewardMachineEnv`, made
            with ``render_mode="rgb_array"``.
        policy: ``(obs, episode_start) -> action``.
        seed: The reset seed.
        width: Frame width (see :func:`rmdsl.envs.task_view.task_view`).
        height: Frame height of MuJoCo scenes.
        max_frames: Stop after this many frames (tests); ``None``: the whole episode.

    Raises:
        RmdslError: The environment gave no frame, or offscreen rendering failed.
    """
    machine = env.machine
    obs, info = env.reset(seed=seed)
    view = task_view(env, width, height)
    frames = []
    total = 0.0
    try:
        frames.append(captioned(view.render(), caption_lines(machine, 0, info["rm_state"], info["rm_labels"], None, 0.0)))
        done, start, step = False, True, 0
        while not done and (max_frames is None or len(frames) < max_frames):
            obs, reward, terminated, truncated, info = env.step(policy(obs, start))
            start = False
            step += 1
            total += float(reward)
            lines = caption_lines(machine, step, info["rm_next_state"], info["rm_labels"], float(reward), total)
            frames.append(captioned(view.render(), lines))
            done = terminated or truncated
    except RmdslError:
        raise
    except Exception as exc:  # GL errors differ by backend
        from rmdsl.envs.offscreen import OFFSCREEN_HINT

        raise RmdslError(f"offscreen rendering failed ({type(exc).__name__}: {exc}). {OFFSCREEN_HINT}") from None
    finally:
        view.close()
    return frames


def record_video(run, model, out: str, seed: int) -> int:
    """Records one deterministic episode of ``model`` on ``run``'s task to an MP4 file; the number of frames."""
    import imageio.v2 as imageio

    def policy(obs, start: bool):
        action, _ = model.predict(obs, episode_start=np.array([start]), deterministic=True)
        return action

    env = run.make_env(render_mode="rgb_array")
    try:
        frames = record_frames(env, policy, seed)
        fps = env.metadata.get("render_fps", 30)
    finally:
        env.close()
    try:
        # Frames are padded to 16-pixel blocks already (frame_caption), so imageio needs no resizing.
        imageio.mimsave(out, frames, fps=fps, macro_block_size=16)
    except Exception as exc:  # imageio raises several types when ffmpeg is missing
        raise RmdslError(f"cannot write {out}: {exc} (pip install imageio-ffmpeg)") from None
    return len(frames)
