"""MuJoCo's warnings as Python warnings: nothing written into the user's folder, nothing printed for Gymnasium's own models.

MuJoCo's default warning handler prints to standard output and appends to
``MUJOCO_LOG.TXT`` in the current folder. Since MuJoCo 4, every Half-Cheetah
and Ant env made from Gymnasium's model files warns that their
``settotalmass`` compiler attribute is deprecated: a property of
Gymnasium's files that a user cannot change, reported on every run, and a
log file left in whatever folder ``rmc`` ran in. :func:`route_mujoco_warnings`
installs a handler (unless the program installed its own) that drops that
one deprecation and turns every other MuJoCo warning into a
:class:`MujocoWarning` (shown once per place by Python's warning filters).
"""

from __future__ import annotations

import warnings

__all__ = ["KNOWN_HARMLESS", "MujocoWarning", "route_mujoco_warnings"]

#: Warnings about Gymnasium's shipped models, not about anything a task or user does.
KNOWN_HARMLESS = ("compiler attribute 'settotalmass' is deprecated",)


class MujocoWarning(UserWarning):
    """A warning from the MuJoCo simulator."""


def _handler(message: str) -> None:
    if any(known in message for known in KNOWN_HARMLESS):
        return
    warnings.warn(f"MuJoCo: {message}", MujocoWarning, stacklevel=2)


def route_mujoco_warnings() -> None:
    """Installs the handler of the module docstring, once, unless another one is installed (or MuJoCo is not)."""
    try:
        import mujoco
    except ImportError:
        return
    current = mujoco.get_mju_user_warning()
    if current is None:
        mujoco.set_mju_user_warning(_handler)
