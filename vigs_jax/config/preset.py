"""Accuracy presets (configs/presets/*.yaml): the time step as a fraction of the Hertz
collision time, plus any config keys (nested or dotted) under ``config:``."""
from __future__ import annotations

import math

from .checks import collision_time_limit
from .loader import CONFIG_DIR, read_yaml
from .schema import Sections
from .typed import ConfigError, deep_update, parse

PRESET_DIR = CONFIG_DIR / "presets"
_PRESET_KEYS = ("dt_per_collision", "config")

__all__ = ["PRESET_DIR", "apply_preset", "deep_update", "presets"]


def presets() -> list[str]:
    """Names of the bundled accuracy presets."""
    return sorted(q.stem for q in PRESET_DIR.glob("*.yaml"))


def apply_preset(user: dict, name: str) -> dict:
    """``user`` (a partial config dict) with the accuracy preset ``name`` applied.

    A preset sets the time step as a fraction of the Hertz collision time of the
    scene it is applied to (``dt_per_collision``: dt = t_c / n, rounded down so that
    the series interval is a whole number of steps), and any config keys under
    ``config`` (fluid grid, coupling interval, precision), nested
    (``fluid: {coupling_interval: 5}``) or dotted (``fluid.coupling_interval: 5``).
    The measured cost and error of each preset are in docs/speed_accuracy.md.
    """
    q = PRESET_DIR / f"{name}.yaml"
    if not q.exists():
        raise ConfigError(f"preset {name!r} not found (bundled: {', '.join(presets())})")
    pre = read_yaml(q, f"preset {name!r}")
    for k in pre:
        if k not in _PRESET_KEYS:
            raise ConfigError(f"preset {name!r}: unknown key '{k}' (allowed: {', '.join(_PRESET_KEYS)})")
    conf = pre.get("config") or {}
    if not isinstance(conf, dict):
        raise ConfigError(f"preset {name!r}: 'config' must be a mapping of config keys, got {conf!r}")
    out = deep_update(user, conf)
    n = pre.get("dt_per_collision")
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, (int, float)) or not n > 0:
            raise ConfigError(f"preset {name!r}: 'dt_per_collision' = {n!r} is out of range: must be a number > 0")
        s = parse(Sections, out)     # types only: the full checks run on the final config
        tc, _ = collision_time_limit(s)
        series = s.output.series_interval
        k = math.ceil(series / (tc / n) - 1e-9)
        out = deep_update(out, {"time": {"dt": series / k}})
    return out
