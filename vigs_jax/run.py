"""The driver: jit-compiled ``lax.scan`` chunks, overflow replay, guards, output.

One compiled chunk advances ``n_snap`` snapshot intervals; each interval is
``series_per_snap`` series intervals of ``steps_per_series`` DEM steps. After a
chunk the host checks the error bits: a neighbour-list overflow re-allocates a
bigger list from the chunk's starting state and replays the chunk (so no contact
is ever dropped); any other error stops the run with a message naming the time,
the cause and the setting to change. Complete chunks are appended to the HDF5
file and the checkpoint is replaced, so the file stays valid on any exit.
"""
from __future__ import annotations

import functools
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .dem.model import (DEM, ERR_ANY_OVERFLOW, ERR_CFL, ERR_ESCAPED, ERR_FLUID_NONFINITE, ERR_NONFINITE,
                        ERR_OVERLAP, State)

ERR_STOP = ERR_NONFINITE | ERR_OVERLAP | ERR_ESCAPED | ERR_CFL | ERR_FLUID_NONFINITE


class SimulationError(RuntimeError):
    """A run stopped by a guard; the output file holds everything before it."""


_ADVICE = {
    ERR_NONFINITE: "lower time.dt (velocities became non-finite; immersed: lower fluid.ib_iterations)",
    ERR_OVERLAP: "lower time.dt or raise material.youngs_modulus (or scene.max_overlap)",
    ERR_ESCAPED: "lower time.dt (a sphere passed through a wall)",
    ERR_CFL: "lower fluid.coupling_interval or time.dt, or coarsen fluid.cells_per_diameter",
    ERR_FLUID_NONFINITE: "lower fluid.coupling_interval or time.dt, or fluid.ib_iterations (explicit coupling)",
}


def error_message(code: int, t: float) -> str:
    from .dem.model import ERROR_TEXT

    causes = [f"{ERROR_TEXT[b]} -> {_ADVICE[b]}" for b in _ADVICE if code & b]
    return f"simulation stopped at t = {t:.6f} s: " + "; ".join(causes)


def _blocks(dem: DEM, steps_per_series: int, series_per_snap: int, batched: bool):
    """The scan bodies for one snapshot interval (single scene or a batch)."""
    if batched:
        kick = jax.vmap(dem.kick_drift)
        need = jax.vmap(dem.needs_rebuild)
        fkick = jax.vmap(dem.force_kick)

        def rebuild_members(s, p, flags):
            # A vmapped cond is a select: every member would rebuild whenever one
            # needs it. Loop over the members instead and rebuild only those.
            def body(b, sb):
                take = lambda x: jax.lax.dynamic_index_in_dim(x, b, keepdims=False)  # noqa: E731
                sm, pm = jax.tree_util.tree_map(take, sb), jax.tree_util.tree_map(take, p)
                sm = jax.lax.cond(flags[b], lambda x: dem.rebuild(x, pm), lambda x: x, sm)
                return jax.tree_util.tree_map(lambda x, y: x.at[b].set(y), sb, sm)
            return jax.lax.fori_loop(0, flags.shape[0], body, s)

        def step(s, p):
            s = kick(s, p)
            flags = need(s, p)
            s = jax.lax.cond(jnp.any(flags), lambda x: rebuild_members(x, p, flags), lambda x: x, s)
            return dem.couple_batched(fkick(s, p), p)

        ke = jax.vmap(dem.kinetic_energy)
        ke_rot = jax.vmap(dem.rotational_energy)
        wall = jax.vmap(lambda s, p: dem.wall_offset(s.phase, p)[0])
        series_extra, snap_extra = jax.vmap(dem.series_extras), jax.vmap(dem.snapshot_extras)
    else:
        ke, ke_rot = dem.kinetic_energy, dem.rotational_energy
        wall = lambda s, p: dem.wall_offset(s.phase, p)[0]  # noqa: E731
        series_extra, snap_extra = dem.series_extras, dem.snapshot_extras

    def series_block(s, p):
        if batched:
            s = jax.lax.fori_loop(0, steps_per_series, lambda _, x: step(x, p), s)
        else:
            s = dem.advance_steps(s, p, steps_per_series)
        rec = {"ke": ke(s, p), "ke_rot": ke_rot(s, p), "counts": s.counts, **series_extra(s, p)}
        return s.set(counts=jnp.zeros_like(s.counts)), rec

    def snap_block(s, p):
        s, series = jax.lax.scan(lambda x, _: series_block(x, p), s, None, length=series_per_snap)
        snap = {"pos": s.pos, "vel": s.vel, "omega": s.omega, "force": s.force, "wall_y": wall(s, p),
                **snap_extra(s, p)}
        return s, (snap, series)

    return snap_block


@functools.lru_cache(maxsize=64)
def chunk_fn(dem: DEM, steps_per_series: int, series_per_snap: int, n_snap: int, batched: bool = False):
    """Compiled ``(state, params) -> (state, (snaps, series))`` over ``n_snap`` snapshots.

    Shapes: snaps[k] (n_snap, N, 3) [(n_snap, B, N, 3) when batched]; series[k]
    (n_snap, series_per_snap[, B]) ; counts gain a trailing axis of 5.
    Cached per (dem, sizes) so tests and drivers share compiled code.
    """
    return jax.jit(chunk_body(dem, steps_per_series, series_per_snap, n_snap, batched))


def chunk_body(dem: DEM, steps_per_series: int, series_per_snap: int, n_snap: int, batched: bool = False):
    """The un-jitted chunk of :func:`chunk_fn` (for wrapping in ``shard_map``, see sweep.py)."""
    snap_block = _blocks(dem, steps_per_series, series_per_snap, batched)

    def run(state, params):
        return jax.lax.scan(lambda s, _: snap_block(s, params), state, None, length=n_snap)

    return run


def advance(dem: DEM, state: State, params, steps_per_series: int, series_per_snap: int, n_snap: int,
            batched: bool = False, max_replays: int = 6):
    """Run one chunk with overflow replay. Returns (state, snaps, series, n_replays).

    If the list overflowed anywhere in the chunk (any batch member), the chunk is
    replayed from ``state`` with 1.5x the capacity, the history carried over.
    """
    fn = chunk_fn(dem, steps_per_series, series_per_snap, n_snap, batched)
    for replay in range(max_replays + 1):
        new, (snaps, series) = fn(state, params)
        which = int(np.bitwise_or.reduce(np.asarray(new.error).ravel() & ERR_ANY_OVERFLOW))
        if not which:
            return new, snaps, series, replay
        state = reallocate(dem, state, params, batched, which)
    raise SimulationError("neighbour list kept overflowing after re-allocation; raise "
                          "scene.neighbor.capacity_multiplier or check for a blow-up")


def fit_capacity(dem: DEM, state: State, params, slack: float = 1.6) -> State:
    """Shrink the buffers when one holds more than ``slack`` x what the bed needs now.

    A settled bed needs far more pairs than a fluidised one; keeping the settled
    capacity would make every step carry mostly empty slots. New sizes: 1.15 x the
    need (1.5 x for touching pairs, whose count swings over a cycle) times the
    capacity multiplier, quantised so that a run compiles few chunk shapes; the cell
    list is re-sized to what the positions need.
    """
    from .dem.model import Capacities

    if state.pos.ndim != 2:
        return state
    mult = dem.scene.capacity_multiplier
    have, need = dem.capacities(state), dem.occupancy(state, params)
    margin = Capacities(64, 64, 64, 2)
    if any(h is not None and h > slack * mult * n + m for h, n, m in zip(have, need, margin)):
        return dem.resize(state, params, Capacities(int(1.15 * need.pairs * mult),
                                                    int(1.5 * need.active * mult),
                                                    int(1.15 * need.walls * mult), None))
    return state


def reallocate(dem: DEM, state: State, params, batched: bool, which: int = ERR_ANY_OVERFLOW) -> State:
    """Grow what overflowed (``which`` bits) 1.5x; for a batch, every member to the same sizes."""
    if not batched:
        return dem.reallocate(state, params, which=which)
    members = [jax.tree_util.tree_map(lambda a: a[b], (state, params)) for b in range(state.pos.shape[0])]
    from .dem.model import Capacities, grown

    target = grown(dem.capacities(state), which)
    resized = [dem.resize(s, p, target) for s, p in members]
    # members may need different sizes: bring the others up to the largest (shapes must match)
    caps = [dem.capacities(g) for g in resized]
    target = Capacities(*(None if c[0] is None else max(c) for c in zip(*caps)))
    return stack_states([g if c == target else dem.resize(s, p, target)
                         for g, c, (s, p) in zip(resized, caps, members)])


def stack_states(states):
    """Stack single-scene states (same capacity) into a batch along axis 0."""
    import dataclasses as _dc

    caps = {s.nbr.idx.shape[1] for s in states}
    if len(caps) != 1:
        raise ValueError(f"states have different list capacities {sorted(caps)}")
    # Each allocation makes its own (equivalent) jax-md function objects; the batch
    # needs one set of static fields.
    first = states[0].nbr
    states = [s.set(nbr=_dc.replace(s.nbr, cell_list_fn=first.cell_list_fn, update_fn=first.update_fn))
              for s in states]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *states)


class Progress:
    """A one-line progress bar on stderr: simulated time, wall time and ETA."""

    def __init__(self, total: float, enabled: bool = True, label: str = "t"):
        self.total, self.enabled, self.label = total, enabled and total > 0, label
        self.t0 = time.perf_counter()
        self.start_sim: float | None = None

    def update(self, t_sim: float, note: str = "") -> None:
        if not self.enabled:
            return
        if self.start_sim is None:
            self.start_sim, self.t0 = t_sim, time.perf_counter()
            return
        el = time.perf_counter() - self.t0
        done = max(t_sim - self.start_sim, 1e-12)
        eta = el / done * max(self.total - t_sim, 0.0)
        frac = min(t_sim / self.total, 1.0)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {self.label}={t_sim:.4f}/{self.total:.4f} s  "
                         f"wall {el:6.1f} s  ETA {eta:6.1f} s {note}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


class RunResult(NamedTuple):
    state: Any
    t: float
    path: str | None
    wall_seconds: float
    replays: int


def simulate(cfg, out_path=None, state: State | None = None, t0: float = 0.0, dem: DEM | None = None,
             writer=None, progress: bool = True, duration: float | None = None,
             on_chunk: Callable[[float], None] | None = None) -> RunResult:
    """Vibrate a settled bed for ``duration`` (default cfg.run.duration) and record it.

    Args:
      cfg: a validated :class:`~vigs_jax.config.Config`.
      out_path: HDF5 file to create (ignored when ``writer`` is given); None = no file.
      state, t0: starting state and its time [s] (restart); default settles a new bed.
      writer: an open :class:`~vigs_jax.io.RunWriter` to append to.
      duration: end time [s] of the run (absolute, from the start of vibration).
      on_chunk: called with the simulated time after each written chunk.
    Returns:
      :class:`RunResult` with the final state and time.
    """
    from . import io
    from .dem.model import build
    from .packing import initial_state

    dem = dem or build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    own_writer = writer is None and out_path is not None
    if own_writer:  # created first: an interrupted settling still leaves a valid (empty) file
        writer = io.RunWriter(out_path, cfg, dem)
    try:
        if state is None:
            state = initial_state(cfg, dem, params, progress=progress)
    except BaseException:
        if own_writer:
            writer.close()
        raise
    end = cfg.run.duration if duration is None else duration
    sps, spp = cfg.steps_per_series(), cfg.series_per_snapshot()
    dt = float(cfg.raw["time"]["dt"])  # nominal (float64) step for time stamps
    snap_dt = sps * spp * dt
    n_total = int(round((end - t0) / snap_dt))
    k = cfg.run.chunk_snapshots
    spf = cfg.snapshots_per_field()
    bar = Progress(end, progress)
    bar.update(t0)
    t, replays, wall0 = t0, 0, time.perf_counter()
    try:
        if writer is not None and t0 == 0.0 and writer.f["particles/time"].shape[0] == 0:
            writer.write_initial(state.pos)
            first = {"pos": state.pos, "vel": state.vel, "omega": state.omega, "force": state.force,
                     **dem.snapshot_extras(state, params)}
            _write(writer, [0.0], {**{k: np.asarray(v)[None] for k, v in first.items()}, "wall_y": np.zeros(1)},
                   None, None)
            writer.write_checkpoint(state, 0.0)
            if spf:
                writer.append_fields(0.0, _host(dem.fields(state, params)))
        done = int(round(t0 / snap_dt))
        n_total += done
        while done < n_total:
            n = min(k, n_total - done)
            if spf:  # end chunks on field times so that fields come from the carried state
                n = min(n, (done // spf + 1) * spf - done)
            new, snaps, series, r = advance(dem, state, params, sps, spp, n)
            replays += r
            code = int(np.asarray(new.error))
            t_new = t + n * snap_dt
            if code & ERR_STOP:
                raise SimulationError(error_message(code, t_new) + f" (last complete output at t = {t:.6f} s)")
            state = fit_capacity(dem, new, params)
            if writer is not None:
                times = t + snap_dt * np.arange(1, n + 1)
                s_times = t + sps * dt * np.arange(1, n * spp + 1)
                _write(writer, times, snaps, s_times, series)
                if spf and (done + n) % spf == 0:
                    writer.append_fields(t_new, _host(dem.fields(state, params)))
                writer.write_checkpoint(state, t_new)
            t = t_new
            done += n
            bar.update(t, f"replays {replays}" if replays else "")
            if on_chunk is not None:
                on_chunk(t)
    finally:
        bar.close()
        if own_writer:
            writer.close()
    return RunResult(state, t, None if writer is None else writer.path, time.perf_counter() - wall0, replays)


def _host(tree) -> dict:
    return {k: np.asarray(v) for k, v in tree.items()}


def _write(writer, times, snaps, s_times, series):
    snaps = {k: np.asarray(v) for k, v in snaps.items()}
    writer.append_snapshots(np.asarray(times), snaps.pop("wall_y"), snaps)
    if series is not None:
        flat = {k: np.asarray(v).reshape((-1,) + np.asarray(v).shape[2:]) for k, v in series.items()}
        writer.append_series(s_times, flat)
    writer.flush()


def restart(path, duration: float | None = None, progress: bool = True) -> RunResult:
    """Continue the run in ``path`` from its checkpoint up to ``duration`` [s]."""
    from . import config, io
    from .dem.model import build
    import yaml

    cfg = config.from_dict(yaml.safe_load(io.read_config_yaml(path)))
    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    state, t0 = io.load_checkpoint(path, dem, params)
    writer = io.RunWriter(path, cfg, dem, mode="a")
    n_snap = writer.f["particles/time"].shape[0]
    # Drop any rows written after the checkpoint (a crash between append and checkpoint).
    _truncate(writer, t0, n_snap)
    try:
        return simulate(cfg, state=state, t0=t0, dem=dem, writer=writer, progress=progress, duration=duration)
    finally:
        writer.close()


def _truncate(writer, t0: float, n_snap: int) -> None:
    f = writer.f
    keep = int(np.searchsorted(f["particles/time"][()], t0 + 1e-12))
    if keep < n_snap:
        for name in list(f["particles"]):
            f["particles"][name].resize(keep, axis=0)
    for group in ("series", "fields"):
        if group not in f:
            continue
        st = f[f"{group}/time"][()]
        keep_s = int(np.searchsorted(st, t0 + 1e-12))
        if keep_s < st.shape[0]:
            for name in list(f[group]):
                f[group][name].resize(keep_s, axis=0)
