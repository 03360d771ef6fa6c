"""Shipped training presets: documented settings that reproduce a published recipe.

A preset is a YAML file in ``rmdsl/presets/`` with

* ``name`` — what ``rmc train --preset NAME`` takes (the file's stem);
* ``reproduces`` — one line: which source and result it reproduces;
* ``departures`` — where it departs from that source, and why;
* ``settings`` — training settings, the same keys as a ``--config`` file.

A preset is one more layer of settings: the study's defaults, then the
preset, then ``--config``, then the flags, then ``--set`` (so anything in a
preset can be overridden). The study's defaults stay the default; a preset
is only used when named. The comment at the top of each file records what
was read in the source to settle each setting.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


from rmdsl.errors import RmdslError, did_you_mean
from rmdsl.resources import data_path
from rmdsl.runs import bounded_yaml

__all__ = ["Preset", "list_presets", "load_preset", "preset_names"]

_KEYS = ("name", "reproduces", "departures", "settings")


@dataclass(frozen=True)
class Preset:
    """A parsed preset file (see the module docstring)."""

    name: str
    reproduces: str
    departures: tuple[str, ...]
    settings: dict[str, Any]
    path: Path


def _folder() -> Path:
    return data_path("presets")


def preset_names() -> list[str]:
    """The names of the shipped presets, sorted."""
    return sorted(p.stem for p in _folder().glob("*.yaml"))


def _parse(path: Path) -> Preset:
    data = bounded_yaml.safe_load(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or set(data) != set(_KEYS):
        raise RmdslError(f"{path}: a preset has exactly the keys {', '.join(_KEYS)}")
    if data["name"] != path.stem:
        raise RmdslError(f"{path}: name {data['name']!r} differs from the file name {path.stem!r}")
    if not isinstance(data["settings"], dict) or not all(isinstance(k, str) for k in data["settings"]):
        raise RmdslError(f"{path}: settings must be a mapping of setting names to values")
    departures = data["departures"] or []
    if not isinstance(departures, list) or not all(isinstance(d, str) for d in departures):
        raise RmdslError(f"{path}: departures must be a list of sentences")
    return Preset(data["name"], str(data["reproduces"]), tuple(departures), dict(data["settings"]), path)


def load_preset(name: str) -> Preset:
    """The shipped preset called ``name``.

    Raises:
        RmdslError: No such preset (the message names the closest and lists them all).
    """
    names = preset_names()
    if name not in names:
        hint = did_you_mean(name, names, "; ")
        raise RmdslError(f"unknown preset {name!r}{hint} (presets: {', '.join(names) or 'none'})")
    return _parse(_folder() / f"{name}.yaml")


def list_presets() -> list[Preset]:
    """Every shipped preset, by name."""
    return [load_preset(n) for n in preset_names()]
