"""Argument types shared by the subcommands, validated at the argparse boundary."""

from __future__ import annotations

import argparse


def nonempty(value: str) -> str:
    """An argparse ``type`` refusing the empty string (``-o ""``, ``--config ""``).

    argparse turns the ``ArgumentTypeError`` into ``rmc CMD: error: argument
    -o/--output: must not be empty`` and exit code 2, so every path or name
    flag fails loudly instead of silently falling back to its default.
    """
    if value == "":
        raise argparse.ArgumentTypeError("must not be empty")
    return value
