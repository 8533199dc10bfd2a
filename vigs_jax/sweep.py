"""Parameter sweeps: a grid of cases run as one vmapped computation, sharded over devices.

A sweep file (YAML)::

    base: demo                       # bundled config name or path (dry or immersed)
    preset: fast                     # optional accuracy preset (configs/presets), before overrides
    overrides: {time: {duration: 1}} # optional, applied to every case
    grid:                            # Cartesian product; the first key varies slowest
      vibration.amplitude: [0.005, 0.01]
      vibration.frequency: {from: 30, to: 60, num: 4}
    # or, instead of grid, explicit cases with the same keys:
    # cases: [{vibration.frequency: 25, vibration.amplitude: 0.004}, ...]
    batch_size: 16                   # cases per compiled batch (memory); default min(cases, 16)
    window_from: 0.5                 # start of the summary's averaging window [s] (default: half)
    store_particles: true            # snapshot arrays with a case axis in the HDF5

Any config key whose change leaves the :class:`~vigs_jax.config.Scene` and the
output layout alone can be swept (vibration, material, gravity, fluid density
and viscosity); every case is validated as a full config, so each one meets the
same limits as a single run (t_c/10, wall height, fluid CFL). A key that would
change shapes or the code path is refused, naming it.

Execution: a batch of B cases is one ``vmap`` of the driver's chunk, wrapped in
``shard_map`` over a 1-D mesh of every device of every process (axis ``case``),
so B must be a multiple of the device count (the last batch is padded with
copies that are not written). With ``jax.distributed.initialize`` each process
holds the cases of its own devices; host work (error bits, re-allocation,
output) uses only process-local shards plus small all-gathers, so one process
or many run the same code. All cases start from one packing, settled once with
the first case's material (or ``initial.packing``).

Guards: a neighbour-list overflow in any case re-allocates every case of the
batch to the same larger capacity and replays the chunk (no case is lost). A
case that trips a stop guard (non-finite, overlap, escape, fluid CFL) is marked
failed with the time and cause; the others go on, and its rows stay NaN.

Output: ``OUT.h5`` (datasets with a case axis, filled as chunks complete; the
file is valid after any error or Ctrl-C) and ``OUT.csv``, one row per case with
E_TK, the bed's centre-of-mass height and the meridional roll rate.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
import math
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from . import config as _config
from .config import ConfigError

FORMAT = "vigs-sweep"
SWEEP_KEYS = ("base", "preset", "overrides", "grid", "cases", "batch_size", "window_from", "store_particles")
SUMMARY_COLUMNS = ("etk_mean_J", "etk_norm", "com_height_d", "omega_m", "omega_m_norm")
SUMMARY_UNITS = {"etk_mean_J": "J", "etk_norm": "1 (E_TK / (m_p a^2 f^2))", "com_height_d": "d above the layer",
                 "omega_m": "rad/s", "omega_m_norm": "1 (Omega_m / (2 pi f))"}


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
    return list(spec)   # ints stay ints (integer config keys reject floats)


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
    """Parse and validate a sweep (path or mapping); every case is a validated config.

    Touches no jax backend (so precision and ``jax.distributed`` can be set after).
    """
    if isinstance(source, (str, Path)):
        if not Path(source).exists():
            raise ConfigError(f"sweep file not found: {source}")
        try:
            with open(source) as fh:
                raw = yaml.safe_load(fh) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f"sweep file {source} is not valid YAML: {e}") from None
        base_dir = Path(source).resolve().parent
    else:
        raw, base_dir = copy.deepcopy(source), Path.cwd()
    if not isinstance(raw, dict):
        raise ConfigError("a sweep file must be a mapping at the top level")
    for k in raw:
        if k not in SWEEP_KEYS:
            raise ConfigError(f"unknown sweep key '{k}' (allowed: {', '.join(SWEEP_KEYS)})")
    if "base" not in raw or ("grid" in raw) == ("cases" in raw):
        raise ConfigError("a sweep needs 'base' (a config) and one of 'grid' (a product of axes) or "
                          "'cases' (a list of mappings with the same keys)")
    base = raw["base"]
    if isinstance(base, str):
        p = Path(base)
        if not p.is_absolute() and (base_dir / p).exists():
            p = base_dir / p
        base_path = str(p) if p.exists() else base
        with open(_resolve_config(base_path)) as fh:
            user = yaml.safe_load(fh) or {}
    elif isinstance(base, dict):
        user = copy.deepcopy(base)
    else:
        raise ConfigError(f"sweep 'base' = {base!r} must be a config name, a path or a mapping")
    if raw.get("preset"):
        user = _config.apply_preset(user, raw["preset"])
    if raw.get("overrides"):
        if not isinstance(raw["overrides"], dict):
            raise ConfigError("sweep 'overrides' must be a mapping of config sections")
        user = _config.deep_update(user, raw["overrides"])
    if "grid" in raw:
        grid = raw["grid"]
        if not isinstance(grid, dict) or not grid:
            raise ConfigError("sweep 'grid' must be a non-empty mapping of dotted config keys to values")
        keys = tuple(grid)
        axes = [_axis_values(k, grid[k]) for k in keys]
        combos = list(itertools.product(*axes))
    else:
        keys, combos = _case_list(raw["cases"])
    configs = []
    for c, vals in enumerate(combos):
        case = copy.deepcopy(user)
        for k, v in zip(keys, vals):
            case = _config.deep_update(case, _nested(k, v))
        label = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, vals))
        try:
            configs.append(_config.from_dict(case))
        except ConfigError as e:
            raise ConfigError(f"sweep case {c} ({label}): {e}") from None
    first = configs[0]
    for c, cfg in enumerate(configs[1:], 1):
        _same_layout(first, cfg, keys, c)
    bs = raw.get("batch_size", min(len(configs), 16))
    if isinstance(bs, bool) or not isinstance(bs, int) or bs < 1:
        raise ConfigError(f"sweep 'batch_size' = {bs!r} is out of range: must be an integer >= 1")
    dur = first.run.duration
    wf = raw.get("window_from", 0.5 * dur)
    if isinstance(wf, bool) or not isinstance(wf, (int, float)) or not 0 <= wf < dur:
        raise ConfigError(f"sweep 'window_from' = {wf!r} is out of range: must be in [0, time.duration = {dur:g})")
    sp = raw.get("store_particles", True)
    if not isinstance(sp, bool):
        raise ConfigError(f"sweep 'store_particles' = {sp!r} must be true or false")
    return Sweep(keys, np.asarray(combos, float), tuple(configs), bs, float(wf), sp, raw)


def _resolve_config(path: str) -> Path:
    p = Path(path)
    if not p.exists() and not p.suffix:
        p = _config.CONFIG_DIR / f"{path}.yaml"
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
                        x.raw["time"]["dt"])
    if layout(a) != layout(b):
        raise ConfigError(f"sweep key(s) {', '.join(keys)} change the time step or output layout in case {c}; "
                          f"sweep time.dt and output settings as separate runs")


# ---- sharding helpers ---------------------------------------------------------

def case_mesh():
    """A 1-D mesh over every device of every process, ordered by process (axis 'case')."""
    from jax.sharding import Mesh

    devs = sorted(jax.devices(), key=lambda d: (d.process_index, d.id))
    return Mesh(np.array(devs), ("case",))


@functools.lru_cache(maxsize=32)
def sharded_chunk_fn(dem, steps_per_series: int, series_per_snap: int, n_snap: int, mesh):
    """The driver's batched chunk, ``shard_map``-ped over the mesh's 'case' axis.

    In: (state, params) with a leading case axis. Out: (state, (snaps, series)),
    snaps (n_snap, B, ...), series (n_snap, series_per_snap, B, ...).
    """
    from jax.sharding import PartitionSpec as P

    from .run import chunk_body

    body = chunk_body(dem, steps_per_series, series_per_snap, n_snap, batched=True)
    f = jax.shard_map(body, mesh=mesh, in_specs=(P("case"), P("case")),
                      out_specs=(P("case"), (P(None, "case"), P(None, None, "case"))), check_vma=False)
    return jax.jit(f)


def _local(arr, axis: int = 0) -> np.ndarray:
    """This process's part of a case-sharded array, in case order (numpy)."""
    if getattr(arr, "is_fully_addressable", True):
        return np.asarray(arr)
    shards = sorted(arr.addressable_shards, key=lambda s: s.index[axis].start or 0)
    seen, parts = set(), []
    for s in shards:
        key = s.index[axis].start
        if key not in seen:  # replicated copies of the same rows appear once
            seen.add(key)
            parts.append(np.asarray(s.data))
    return np.concatenate(parts, axis=axis)


def _globalize(tree, mesh):
    """Process-local trees (leading case axis) -> global arrays sharded over 'case'."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    sh = NamedSharding(mesh, P("case"))
    return jax.tree_util.tree_map(lambda x: jax.make_array_from_process_local_data(sh, np.asarray(x)), tree)


def _allgather(x) -> np.ndarray:
    """Concatenate a process-local array over processes along axis 0 (identity for one)."""
    if jax.process_count() == 1:
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(np.asarray(x), tiled=True))


def _allgather_series(x, axis: int) -> np.ndarray:
    """All-gather along the case ``axis`` (moved to the front and back)."""
    return np.moveaxis(_allgather(np.moveaxis(np.asarray(x), axis, 0)), 0, axis)


# ---- the run --------------------------------------------------------------------

class SweepResult(dict):
    """Summary columns (n_cases,) plus 'status' (list of str) and 'path'."""


def run_sweep(sweep: Sweep, out_path, progress: bool = True, mesh=None) -> SweepResult:
    """Run every case of ``sweep`` in batches and write ``out_path`` (.h5) and its .csv.

    Returns the summary (see module docstring). Process 0 writes the files; all
    processes must call this with the same sweep.
    """
    from .dem.model import build
    from .packing import initial_state
    from .run import Progress, error_message, stack_states

    mesh = mesh or case_mesh()
    n_dev = mesh.devices.size
    local_devs = sum(d.process_index == jax.process_index() for d in mesh.devices.flat)
    B = n_dev * -(-sweep.batch_size // n_dev)
    B_l = B * local_devs // n_dev
    lo_l = jax.process_index() * B_l          # this process's rows of a batch (mesh is process-ordered)
    cfg0 = sweep.configs[0]
    dem = build(cfg0.scene)
    params_all = [jax.tree_util.tree_map(np.asarray, c.params) for c in sweep.configs]
    state0 = initial_state(cfg0, dem, jax.tree_util.tree_map(jnp.asarray, params_all[0]), progress=progress)
    sps, spp = cfg0.steps_per_series(), cfg0.series_per_snapshot()
    dt = float(cfg0.raw["time"]["dt"])
    snap_dt = sps * spp * dt
    n_total = int(round(cfg0.run.duration / snap_dt))
    k = cfg0.run.chunk_snapshots
    writer = SweepWriter(out_path, sweep, dem, n_total, spp) if jax.process_index() == 0 else None
    acc = _Accumulator(sweep, dem)
    status = ["pending"] * sweep.n_cases
    try:
        for b0 in range(0, sweep.n_cases, B):
            idx = np.minimum(np.arange(b0, b0 + B), sweep.n_cases - 1)     # padded with the last case
            real = np.arange(b0, b0 + B) < sweep.n_cases
            mine = idx[lo_l:lo_l + B_l]
            p_local = jax.tree_util.tree_map(lambda *x: np.stack(x), *[params_all[i] for i in mine])
            s_local = stack_states([state0] * B_l)
            # forces of the shared packing with each case's own material
            s_local = _evaluate_batch(dem)(s_local, jax.tree_util.tree_map(jnp.asarray, p_local))
            s_local = s_local.set(counts=jnp.zeros_like(s_local.counts))
            state, params = _globalize(s_local, mesh), _globalize(p_local, mesh)
            failed = np.zeros(B, bool)
            for c in idx[real]:
                status[c] = "running"
            if writer:
                writer.set_status(status)
            bar = Progress(cfg0.run.duration, progress, label=f"batch {b0 // B + 1}/{-(-sweep.n_cases // B)} t")
            done, t = 0, 0.0
            while done < n_total:
                n = min(k, n_total - done)
                state, snaps, series, newly = _advance(dem, state, params, sps, spp, n, mesh, failed)
                t_new = t + n * snap_dt
                for j in np.flatnonzero(newly):
                    c = int(idx[j])
                    if real[j]:
                        status[c] = "failed: " + error_message(int(newly[j]), t_new)
                failed |= newly.astype(bool)
                snaps_g = {key: _allgather_series(_local(v, 1), 1) for key, v in snaps.items()
                           if sweep.store_particles or key in ("pos", "vel", "wall_y")}
                series_g = {key: _allgather_series(_local(v, 2), 2) for key, v in series.items()}
                keep = real & ~failed
                times = t + snap_dt * np.arange(1, n + 1)
                acc.add(idx[keep], times, {key: v[:, keep] for key, v in snaps_g.items()},
                        t + sps * dt * np.arange(1, n * spp + 1),
                        {key: v.reshape((-1,) + v.shape[2:])[:, keep] for key, v in series_g.items()})
                if writer:
                    writer.write_chunk(done, idx[keep], keep, snaps_g, series_g)
                t, done = t_new, done + n
                bar.update(t)
            bar.close()
            for j, c in enumerate(idx):
                if real[j] and not failed[j]:
                    status[c] = "done"
            if writer:
                writer.set_status(status)
                writer.write_summary(acc.summary(), status)
    except BaseException:
        for c, s in enumerate(status):
            if s == "running":
                status[c] = "interrupted"
        if writer:
            writer.set_status(status)
            writer.write_summary(acc.summary(), status)
        raise
    finally:
        if writer:
            writer.close()
    out = SweepResult(acc.summary())
    out["status"], out["path"] = status, str(out_path)
    return out


@functools.lru_cache(maxsize=8)
def _evaluate_batch(dem):
    """Each case's forces at the shared packing under its own parameters.

    Contact histories restart from zero, as in ``init_state`` (evaluating on top of
    the settled histories would add the layer's first tangential increment twice).
    """
    def one(s, p):
        zero = lambda a: None if a is None else jnp.zeros_like(a)  # noqa: E731
        s = s.set(pair_shear=zero(s.pair_shear), pair_roll=zero(s.pair_roll), wall_shear=zero(s.wall_shear),
                  wall_roll=zero(s.wall_roll), pair_touch=jnp.zeros_like(s.pair_touch),
                  wall_touch=jnp.zeros_like(s.wall_touch))
        return dem.evaluate(s, p)

    return jax.jit(jax.vmap(one))


def _advance(dem, state, params, sps, spp, n, mesh, failed):
    """One chunk of the batch with overflow replay; returns (state, snaps, series, new_failures).

    new_failures: (B,) error codes of cases that tripped a stop guard in this
    chunk (0 elsewhere); those cases are put back to the chunk's start state.
    """
    from .dem.model import ERR_ANY_OVERFLOW
    from .run import ERR_STOP, SimulationError

    fn = sharded_chunk_fn(dem, sps, spp, n, mesh)
    for attempt in range(8):
        new, (snaps, series) = fn(state, params)
        codes = _allgather(_local(new.error))
        stop = codes & ERR_STOP
        stop[failed] = 0
        # An overflow drops contacts, which can look like an overlap: a stop bit
        # counts only once the chunk has been replayed with larger buffers.
        healthy = ~failed & ((stop == 0) | (attempt == 0))
        over = int(np.bitwise_or.reduce(codes[healthy] & ERR_ANY_OVERFLOW)) if healthy.any() else 0
        healthy &= stop == 0
        if not over:
            if (stop != 0).any() or failed.any():
                new = _restore(new, state, ~healthy, mesh)
            return new, snaps, series, stop
        state = _reallocate(dem, state, params, over, mesh)
    raise SimulationError("neighbour list kept overflowing after re-allocation in a sweep batch; raise "
                          "scene.neighbor.capacity_multiplier")


def _restore(new, old, mask, mesh):
    """Cases in ``mask`` (global (B,)) take their state from ``old``, error bits cleared."""
    lo, n_l = _local_slice(mask.shape[0], mesh)
    m = mask[lo:lo + n_l]
    pick = lambda a, b: np.where(m.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)  # noqa: E731
    local = jax.tree_util.tree_map(lambda a, b: pick(_local(a), _local(b)), new, old)
    local = local.set(error=np.where(m, 0, local.error).astype(np.int32))
    return _globalize(local, mesh)


def _local_slice(B: int, mesh):
    local_devs = sum(d.process_index == jax.process_index() for d in mesh.devices.flat)
    n_l = B * local_devs // mesh.devices.size
    return jax.process_index() * n_l, n_l


def _reallocate(dem, state, params, which: int, mesh):
    """Grow the overflowed buffers of every case to one common capacity (all processes agree)."""
    from .dem.model import Capacities
    from .run import reallocate, stack_states

    local_s = jax.tree_util.tree_map(lambda a: jnp.asarray(_local(a)), state)
    local_p = jax.tree_util.tree_map(lambda a: jnp.asarray(_local(a)), params)
    grown = reallocate(dem, local_s, local_p, batched=True, which=which)
    caps = np.array([[-1 if c is None else c for c in dem.capacities(grown)]])
    target = _allgather(caps).max(axis=0)
    target = Capacities(*(None if c < 0 else int(c) for c in target))
    if dem.capacities(grown) != target:
        members = [jax.tree_util.tree_map(lambda a: a[b], (local_s, local_p)) for b in range(local_s.pos.shape[0])]
        grown = stack_states([dem.resize(s, p, target) for s, p in members])
    return _globalize(grown, mesh)


# ---- summary ----------------------------------------------------------------------

class _Accumulator:
    """Running window means of the summary observables, per case."""

    def __init__(self, sweep: Sweep, dem):
        from .dem.model import sphere_mass

        n = sweep.n_cases
        self.sweep, self.t0 = sweep, sweep.window_from
        self.y0 = dem.scene.wall_height if dem.scene.wall_layer else 0.0
        self.d = dem.scene.diameter
        self.sums = {k: np.zeros(n) for k in ("ke", "y", "om")}
        self.cnt = {k: np.zeros(n) for k in ("ke", "snap")}
        self.amp = np.array([float(c.params.amplitude) for c in sweep.configs])
        self.freq = np.array([float(c.params.frequency) for c in sweep.configs])
        self.mass = np.array([float(sphere_mass(c.params.density, dem.scene.radius)) for c in sweep.configs])

    def add(self, cases, times, snaps, s_times, series):
        from .analysis.kinematics import meridional_rotation

        if len(cases) == 0:
            return
        w = times > self.t0
        if w.any():
            pos, vel = snaps["pos"][w], snaps["vel"][w]            # (T, b, N, 3)
            om = np.asarray(meridional_rotation(pos, vel))         # (T, b)
            np.add.at(self.sums["om"], cases, om.sum(0))
            np.add.at(self.sums["y"], cases, pos[..., 1].mean(-1).sum(0))
            np.add.at(self.cnt["snap"], cases, w.sum())
        ws = s_times > self.t0
        if ws.any():
            np.add.at(self.sums["ke"], cases, series["ke"][ws].sum(0))
            np.add.at(self.cnt["ke"], cases, ws.sum())

    def summary(self) -> dict:
        with np.errstate(invalid="ignore", divide="ignore"):
            ke = self.sums["ke"] / self.cnt["ke"]
            om = self.sums["om"] / self.cnt["snap"]
            norm = self.mass * self.amp**2 * self.freq**2
            return {"etk_mean_J": ke, "etk_norm": ke / np.where(norm > 0, norm, np.nan),
                    "com_height_d": (self.sums["y"] / self.cnt["snap"] - self.y0) / self.d,
                    "omega_m": om, "omega_m_norm": om / np.where(self.freq > 0, 2 * np.pi * self.freq, np.nan)}


# ---- output -------------------------------------------------------------------------
# The sweep file's writer and reader live in the output package (one schema for all files).
from .outputs.sweep_file import SweepWriter, _put, read_summary  # noqa: E402,F401
