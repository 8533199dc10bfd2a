"""Sweep files (the spec part): a base config, an optional preset and overrides, and a
grid (or list) of cases over dotted config keys; every case is a validated Config.

See :mod:`vigs_jax.sweep` for the file format and the batched driver that runs it.
Touches no jax backend (so precision and ``jax.distributed`` can be set after).
"""
from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from .core import from_dict
from .loader import CONFIG_DIR, read_yaml
from .preset import apply_preset
from .typed import ConfigError, deep_update

SWEEP_KEYS = ("base", "preset", "overrides", "grid", "cases", "batch_size", "window_from", "store_particles")


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep: one :class:`~vigs_jax.config.Config` per case.

    Attributes:
      keys: swept config keys (dotted); values: (n_cases, len(keys)) floats.
      configs: the full validated config of each case (same Scene for all).
      batch_size: cases per compiled batch (rounded up to a multiple of the
        device count when run); window_from: averaging start [s].
      store_particles: write (T, n_cases, N, 3) snapshot arrays.
      raw: the sweep file's mapping (embedded in the output).
    """

    keys: tuple
    values: np.ndarray
    configs: tuple
    batch_size: int
    window_from: float
    store_particles: bool
    raw: dict

    @property
    def n_cases(self) -> int:
        return len(self.configs)


def _axis_values(key: str, spec) -> list:
    if isinstance(spec, dict):
        if set(spec) != {"from", "to", "num"}:
            raise ConfigError(f"sweep 'grid.{key}' as a range needs exactly from, to, num; got {sorted(spec)}")
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ConfigError(f"sweep 'grid.{key}.num' = {num!r} is out of range: must be an integer >= 1")
        spec = np.linspace(float(spec["from"]), float(spec["to"]), num).tolist()
    if not isinstance(spec, list) or not spec:
        raise ConfigError(f"sweep 'grid.{key}' = {spec!r} must be a non-empty list or {{from, to, num}}")
    for v in spec:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"sweep 'grid.{key}' holds {v!r}: every value must be a finite number")
    return list(spec)   # ints stay ints (an integer key takes only integral values)


def _case_list(cases):
    """Explicit cases: [{key: value, ...}, ...], every case with the same keys."""
    if not isinstance(cases, list) or not cases or not all(isinstance(c, dict) and c for c in cases):
        raise ConfigError("sweep 'cases' must be a non-empty list of non-empty mappings {dotted key: value}")
    keys = tuple(cases[0])
    for j, c in enumerate(cases):
        if tuple(c) != keys:
            raise ConfigError(f"sweep 'cases[{j}]' has keys {sorted(c)}; every case needs {list(keys)}")
    return keys, [tuple(_axis_values(f"cases[{j}].{k}", [c[k]])[0] for k in keys) for j, c in enumerate(cases)]


def _nested(key: str, value) -> dict:
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def load_sweep(source) -> Sweep:
    """Parse and validate a sweep (path, bundled name such as 'sweep_demo', or mapping);
    every case is a validated config.

    Touches no jax backend (so precision and ``jax.distributed`` can be set after).
    """
    if isinstance(source, (str, Path)):
        p = Path(source)
        if not p.exists() and not p.suffix and (CONFIG_DIR / f"{source}.yaml").exists():
            p = CONFIG_DIR / f"{source}.yaml"   # a bundled sweep by name, e.g. 'sweep_demo'
        spec = read_yaml(p, "sweep file", bundled=False)   # names file, line, column on bad YAML
        if p.parent == CONFIG_DIR and p != Path(source) and not (isinstance(spec, dict) and "base" in spec):
            raise ConfigError(f"sweep file not found: {source} (the bundled '{source}' is a scene config, "
                              "not a sweep; bundled sweeps: sweep_demo)")
        base_dir = p.resolve().parent
    else:
        spec, base_dir = copy.deepcopy(source), Path.cwd()
    if not isinstance(spec, dict):
        raise ConfigError("a sweep file must be a mapping at the top level")
    for k in spec:
        if k not in SWEEP_KEYS:
            raise ConfigError(f"unknown sweep key '{k}' (allowed: {', '.join(SWEEP_KEYS)})")
    if "base" not in spec or ("grid" in spec) == ("cases" in spec):
        raise ConfigError("a sweep needs 'base' (a config) and one of 'grid' (a product of axes) or "
                          "'cases' (a list of mappings with the same keys)")
    base = spec["base"]
    if isinstance(base, str):
        p = Path(base)
        if not p.is_absolute() and (base_dir / p).exists():
            p = base_dir / p
        base_path = str(p) if p.exists() else base
        user = read_yaml(_resolve_config(base_path))
    elif isinstance(base, dict):
        user = copy.deepcopy(base)
    else:
        raise ConfigError(f"sweep 'base' = {base!r} must be a config name, a path or a mapping")
    if spec.get("preset"):
        user = apply_preset(user, spec["preset"])
    if spec.get("overrides"):
        if not isinstance(spec["overrides"], dict):
            raise ConfigError("sweep 'overrides' must be a mapping of config sections")
        user = deep_update(user, spec["overrides"])
    if "grid" in spec:
        grid = spec["grid"]
        if not isinstance(grid, dict) or not grid:
            raise ConfigError("sweep 'grid' must be a non-empty mapping of dotted config keys to values")
        keys = tuple(grid)
        axes = [_axis_values(k, grid[k]) for k in keys]
        combos = list(itertools.product(*axes))
    else:
        keys, combos = _case_list(spec["cases"])
    configs = []
    for c, vals in enumerate(combos):
        case = copy.deepcopy(user)
        for k, v in zip(keys, vals):
            case = deep_update(case, _nested(k, v))
        label = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, vals))
        try:
            configs.append(from_dict(case))
        except ConfigError as e:
            raise ConfigError(f"sweep case {c} ({label}): {e}") from None
    first = configs[0]
    for c, cfg in enumerate(configs[1:], 1):
        _same_layout(first, cfg, keys, c)
    bs = spec.get("batch_size", min(len(configs), 16))
    if isinstance(bs, bool) or not isinstance(bs, int) or bs < 1:
        raise ConfigError(f"sweep 'batch_size' = {bs!r} is out of range: must be an integer >= 1")
    dur = first.run.duration
    wf = spec.get("window_from", 0.5 * dur)
    if isinstance(wf, bool) or not isinstance(wf, (int, float)) or not 0 <= wf < dur:
        raise ConfigError(f"sweep 'window_from' = {wf!r} is out of range: must be in [0, time.duration = {dur:g})")
    sp = spec.get("store_particles", True)
    if not isinstance(sp, bool):
        raise ConfigError(f"sweep 'store_particles' = {sp!r} must be true or false")
    return Sweep(keys, np.asarray(combos, float), tuple(configs), bs, float(wf), sp, spec)


def _resolve_config(path: str) -> Path:
    p = Path(path)
    if not p.exists() and not p.suffix:
        p = CONFIG_DIR / f"{path}.yaml"
    if not p.exists():
        raise ConfigError(f"sweep 'base': config file not found: {path}")
    return p


def _same_layout(a, b, keys, c: int) -> None:
    """Cases must share shapes, code path and output layout (else they cannot be one batch)."""
    if a.scene != b.scene:
        diff = [f.name for f in dataclasses.fields(a.scene) if getattr(a.scene, f.name) != getattr(b.scene, f.name)]
        raise ConfigError(f"sweep key(s) {', '.join(keys)} change the scene ({', '.join(diff)}) in case {c}: "
                          f"such keys fix array shapes or the code path and cannot share a batch; "
                          f"run them as separate sweeps")
    layout = lambda x: (x.run, x.steps_per_series(), x.series_per_snapshot(), x.snapshots_per_field(),  # noqa: E731
                        x.time.dt)
    if layout(a) != layout(b):
        raise ConfigError(f"sweep key(s) {', '.join(keys)} change the time step or output layout in case {c}; "
                          f"sweep time.dt and output settings as separate runs")
