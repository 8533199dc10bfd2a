"""Config entry points: a YAML file or text to a validated Config (loader + preset + core)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from .core import from_dict
from .loader import parse_yaml, read_yaml
from .preset import apply_preset
from .typed import deep_update


def load(path: str | Path, overrides: dict | None = None, preset: str | None = None):
    """Load a YAML scene; a bare name (e.g. 'demo') is looked up in the bundled configs.

    ``preset`` (a name in configs/presets/) applies an accuracy preset on top of the
    file; ``overrides`` apply last.
    """
    user: dict[str, Any] = read_yaml(path)
    if preset:
        user = apply_preset(user, preset)
    if overrides:
        user = deep_update(user, overrides)
    return from_dict(user)


def from_yaml_text(text: str, source: str = "stored config"):
    """The validated Config of YAML text, e.g. a run file's ``attrs['config']``."""
    return from_dict(parse_yaml(text, source))
