"""Which optional dependency ("extra") brings which third-party module.

The core install (``pip install rmdsl``) runs the compiler, checks and
diagrams; training needs the ``rl`` extra. When an import of an optional
module fails, :func:`missing_extra` turns the ``ModuleNotFoundError`` into
the pip command that fixes it, so users never see a traceback for a missing
extra.
"""

from __future__ import annotations

#: Top-level module -> the extra of ``pyproject.toml`` that installs it.
EXTRA_OF_MODULE: dict[str, str] = {
    "torch": "rl",
    "stable_baselines3": "rl",
    "gymnasium": "rl",
    "mujoco": "rl",
    "tensorboard": "rl",
    "tqdm": "rl",
    "imageio_ffmpeg": "rl",
    "sb3_contrib": "rl",
    "minigrid": "rl",
    "gymnasium_robotics": "rl",
    "jax": "jax",
    "jaxlib": "jax",
    "sbx": "jax",
    "flax": "jax",
    "optax": "jax",
    "ray": "ray",
    "matplotlib": "report",
    "optuna": "tune",
}


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """What to install for a failed import, or ``None`` if no extra provides it.

    Args:
        exc: The error of the failed import.

    Returns:
        A one-line message naming the missing module and the pip command.
    """
    root = (exc.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(root)
    if extra is None:
        return None
    return f"this needs {root!r}, which comes with the {extra!r} extra: pip install \"rmdsl[{extra}]\""
