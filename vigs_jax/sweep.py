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

Output: ``OUT.h5`` (datasets with a case axis, filled as chunks complete; each
chunk a unit with its space reserved and rolled back on a failure, so the file is
valid after any error, a full disk or Ctrl-C; one writer per file; readable while
it is written: outputs/live.py) and ``OUT.csv``, one row per case with
E_TK, the bed's centre-of-mass height and the meridional roll rate.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .config.sweep import SWEEP_KEYS, Sweep, load_sweep  # noqa: F401 - the spec part lives in config
from .runner import Observer

FORMAT = "vigs-sweep"
from .outputs.schema import SUMMARY_COLUMNS, SUMMARY_UNITS  # noqa: E402,F401  (re-exported)


# ---- sharding helpers ---------------------------------------------------------

def case_mesh():
    """A 1-D mesh over every device of every process, ordered by process (axis 'case')."""
    from jax.sharding import Mesh

    devs = sorted(jax.devices(), key=lambda d: (d.process_index, d.id))
    return Mesh(np.array(devs), ("case",))


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3, 4))
def _sharded_chunk(model, steps_per_series, series_per_snap, n_snap, mesh, state, params):
    from jax.sharding import PartitionSpec as P

    from .runner import chunk_body

    body = chunk_body(model, steps_per_series, series_per_snap, n_snap, batched=True)
    f = jax.shard_map(body, mesh=mesh, in_specs=(P("case"), P("case")),
                      out_specs=(P("case"), (P(None, "case"), P(None, None, "case"))), check_vma=False)
    return f(state, params)


def sharded_chunk_fn(dem, steps_per_series: int, series_per_snap: int, n_snap: int, mesh):
    """The driver's batched chunk, ``shard_map``-ped over the mesh's 'case' axis.

    In: (state, params) with a leading case axis. Out: (state, (snaps, series)),
    snaps (n_snap, B, ...), series (n_snap, series_per_snap, B, ...). Compiled and cached
    by ``jax.jit`` (model, sizes and mesh are static; models hash by their scene).
    """
    return functools.partial(_sharded_chunk, dem, steps_per_series, series_per_snap, n_snap, mesh)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _sharded_locate(model, mesh, state, params, want, n_max):
    from jax.sharding import PartitionSpec as P

    from .runner import locate_body

    f = jax.shard_map(locate_body(model, batched=True), mesh=mesh, in_specs=(P("case"), P("case"), P("case"), P()),
                      out_specs=P("case"), check_vma=False)
    return f(state, params, want, n_max)


def _locate(model, mesh, state, params, want, n_max) -> np.ndarray:
    """The runner's guard locator over a case-sharded batch: (B,) first stop steps, all processes."""
    lo, n_l = _local_slice(want.shape[0], mesh)
    w = _globalize(np.asarray(want, bool)[lo:lo + n_l], mesh)
    return _allgather(_local(_sharded_locate(model, mesh, state, params, w, jnp.int32(n_max)))).astype(np.int64)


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

    The runner with a batched, sharded state and the "mask" policy: a case that
    trips a guard is put back to the chunk's start, marked failed, and the others
    go on. Returns the summary (see module docstring). Process 0 writes the
    files; all processes must call this with the same sweep.
    """
    from . import runner
    from .models import build
    from .packing import initial_state
    from .progress import progress_bar
    from .run import ProgressObserver

    mesh = mesh or case_mesh()
    n_dev = mesh.devices.size
    local_devs = sum(d.process_index == jax.process_index() for d in mesh.devices.flat)
    B = n_dev * -(-sweep.batch_size // n_dev)
    B_l = B * local_devs // n_dev
    lo_l = jax.process_index() * B_l          # this process's rows of a batch (mesh is process-ordered)
    cfg0 = sweep.configs[0]
    model = build(cfg0.scene)
    params_all = [jax.tree_util.tree_map(np.asarray, c.params) for c in sweep.configs]
    state0 = initial_state(cfg0, model, jax.tree_util.tree_map(jnp.asarray, params_all[0]), progress=progress)
    sps, spp = cfg0.steps_per_series(), cfg0.series_per_snapshot()
    dt = cfg0.time.dt
    snap_dt = sps * spp * dt
    n_total = int(round(cfg0.run.duration / snap_dt))
    k = cfg0.run.chunk_snapshots
    writer = SweepWriter(out_path, sweep, model, n_total, spp) if jax.process_index() == 0 else None
    acc = _Accumulator(sweep, model)
    status = ["pending"] * sweep.n_cases
    ok = False
    try:
        for b0 in range(0, sweep.n_cases, B):
            idx = np.minimum(np.arange(b0, b0 + B), sweep.n_cases - 1)     # padded with the last case
            real = np.arange(b0, b0 + B) < sweep.n_cases
            mine = idx[lo_l:lo_l + B_l]
            p_local = jax.tree_util.tree_map(lambda *x: np.stack(x), *[params_all[i] for i in mine])
            s_local = model.stack([state0] * B_l)
            # forces of the shared packing with each case's own material
            s_local = _evaluate_batch(model)(s_local, jax.tree_util.tree_map(jnp.asarray, p_local))
            state, params = _globalize(s_local, mesh), _globalize(p_local, mesh)
            failed = np.zeros(B, bool)
            for c in idx[real]:
                status[c] = "running"
            if writer:
                writer.begin_batch(idx[real])
                writer.set_status(status)
            step = batch_stepper(model, params, sps, spp, snap_dt,
                                 lambda t: min(k, n_total - int(round(t / snap_dt))), mesh, failed)
            bar = progress_bar(cfg0.run.duration, label=f"batch {b0 // B + 1}/{-(-sweep.n_cases // B)}",
                               enabled=progress)
            obs = _BatchObserver(sweep, idx, real, failed, status, writer, acc, sps * dt)
            runner.drive(step, state, 0.0, lambda t: int(round(t / snap_dt)) >= n_total,
                         [obs, ProgressObserver(bar, 0.0)], policy="mask")
            for j, c in enumerate(idx):
                if real[j] and not failed[j]:
                    status[c] = "done"
            if writer:
                writer.write_summary(acc.summary(), status)
        ok = True
    except BaseException as e:
        from .errors import OutputError

        for c, s in enumerate(status):
            if s == "running":
                status[c] = "interrupted" + (" (output error)" if isinstance(e, OutputError) else "")
        if writer:  # statuses written if possible; a file without a chunk is removed (no stub)
            writer.abort(status, acc.summary())
        raise
    finally:
        if writer:
            writer.close(quiet=not ok)
    out = SweepResult(acc.summary())
    out["status"], out["path"] = status, str(out_path)
    return out


def batch_stepper(model, params, sps: int, spp: int, snap_dt: float, n_snap, mesh, failed: np.ndarray):
    """The runner's ``step`` over a case-sharded batch: the sharded chunk, error words
    all-gathered over processes, common re-allocation, failed members (``failed``,
    (B,), updated in place) put back to the chunk's start."""
    from . import runner

    return runner.snapshot_stepper(
        model, params, steps_per_series=sps, series_per_snap=spp, snap_dt=snap_dt, n_snap=n_snap, batched=True,
        fit=False, max_replays=7, fn=lambda n: sharded_chunk_fn(model, sps, spp, n, mesh),
        codes=lambda e: _allgather(_local(e)), reallocate=lambda s, p, w: _reallocate(model, s, p, w, mesh),
        failed=failed, restore=lambda new, old, m: _restore(model, new, old, m, mesh),
        gather_series=lambda v: _allgather_series(_local(v, 2), 2),
        locate=lambda s, p, want, n: _locate(model, mesh, s, p, want, n))


class _BatchObserver(Observer):
    """Per chunk of a batch: statuses of newly failed cases, the accumulator, the writer."""

    def __init__(self, sweep, idx, real, failed, status, writer, acc, series_dt: float):
        self.sweep, self.idx, self.real, self.failed, self.status = sweep, idx, real, failed, status
        self.writer, self.acc, self.series_dt, self.done = writer, acc, series_dt, 0

    def on_chunk(self, chunk, t0):
        from .errors import message

        snaps, series, n = chunk.record
        for j in np.flatnonzero(chunk.stop):
            if self.real[j]:
                self.status[int(self.idx[j])] = "failed: " + message(int(chunk.stop[j]), float(chunk.stop_t[j]))
        snaps_g = {key: _allgather_series(_local(v, 1), 1) for key, v in snaps.items()
                   if self.sweep.store_particles or key in ("pos", "vel", "wall_y")}
        series_g = {key: _allgather_series(_local(v, 2), 2) for key, v in series.items()}
        keep = self.real & ~self.failed
        times = t0 + (chunk.t - t0) / n * np.arange(1, n + 1)
        spp = next(iter(series_g.values())).shape[1]
        self.acc.add(self.idx[keep], times, {key: v[:, keep] for key, v in snaps_g.items()},
                     t0 + self.series_dt * np.arange(1, n * spp + 1),
                     {key: v.reshape((-1,) + v.shape[2:])[:, keep] for key, v in series_g.items()})
        if self.writer:
            self.writer.write_chunk(self.done, self.idx[keep], keep, snaps_g, series_g, chunk.t)
        self.done += n


def _evaluate_batch(model):
    """Each case's forces at the shared packing under its own parameters (jitted, vmapped).

    Contact histories and counts restart from zero, as in ``init_state`` (evaluating
    on top of the settled histories would add the layer's first tangential
    increment twice).
    """
    return functools.partial(_evaluate_batch_fn, model)


@functools.partial(jax.jit, static_argnums=0)
def _evaluate_batch_fn(model, state, params):
    def one(s, p):
        d = model.particles(s)
        zero = lambda a: None if a is None else jnp.zeros_like(a)  # noqa: E731
        d = d.set(pair_shear=zero(d.pair_shear), pair_roll=zero(d.pair_roll), wall_shear=zero(d.wall_shear),
                  wall_roll=zero(d.wall_roll), pair_touch=jnp.zeros_like(d.pair_touch),
                  wall_touch=jnp.zeros_like(d.wall_touch))
        d = model.dry_model.evaluate(d, p)
        return model.with_particles(s, d.set(counts=jnp.zeros_like(d.counts)))

    return jax.vmap(one)(state, params)


def _restore(model, new, old, mask, mesh):
    """Cases in ``mask`` (global (B,)) take their state from ``old``, error bits cleared."""
    lo, n_l = _local_slice(mask.shape[0], mesh)
    m = mask[lo:lo + n_l]
    pick = lambda a, b: np.where(m.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)  # noqa: E731
    local = jax.tree_util.tree_map(lambda a, b: pick(_local(a), _local(b)), new, old)
    d = model.particles(local)
    local = model.with_particles(local, d.set(error=np.where(m, 0, d.error).astype(np.int32)))
    return _globalize(local, mesh)


def _local_slice(B: int, mesh):
    local_devs = sum(d.process_index == jax.process_index() for d in mesh.devices.flat)
    n_l = B * local_devs // mesh.devices.size
    return jax.process_index() * n_l, n_l


def _reallocate(model, state, params, which: int, mesh):
    """Grow the overflowed buffers of every case to one common capacity (all processes agree)."""
    from .dem.state import Capacities
    from .dem.sizing import members

    local_s = jax.tree_util.tree_map(lambda a: jnp.asarray(_local(a)), state)
    local_p = jax.tree_util.tree_map(lambda a: jnp.asarray(_local(a)), params)
    grown = model.reallocate_batch(local_s, local_p, which)
    caps = np.array([[-1 if c is None else c for c in model.capacities(grown)]])
    target = _allgather(caps).max(axis=0)
    target = Capacities(*(None if c < 0 else int(c) for c in target))
    if model.capacities(grown) != target:
        pairs = zip(members(local_s), members(local_p, model.particles(local_s).pos.shape[0]))
        grown = model.stack([model.resize(s, p, target) for s, p in pairs])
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
