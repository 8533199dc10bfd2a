"""The run file writer (layout: :mod:`vigs_jax.outputs`), its checkpoint and truncation.

Every time-dependent element is appended chunk by chunk, each chunk one unit of
:mod:`.live` (space reserved, signals held, rollback; flushed once, at the unit's
end: a flush part-way could let HDF5 cut the reservation), so after an exception, a
full disk or Ctrl-C the file holds every complete chunk.
"""
from __future__ import annotations

import numpy as np

from . import h5
from .live import LiveFile, remove_files
from .checkpoint import load_state, save_state
from .schema import FIELDS, FORMAT, OBSERVABLES, PARTICLES, VERSION, by_key
from .xdmf import append_xdmf, write_xdmf

P, O, M = "particles/spheres", "observables", "vigs_jax"
# The datasets holding each clock (H5MD step/time, hard-linked into every element).
SNAP_CLOCK, SERIES_CLOCK, FIELD_CLOCK = f"{P}/position", f"{O}/kinetic_energy", "fields/velocity"


class RunWriter(LiveFile):
    """Append-only writer of one run file (the write discipline of :mod:`.live`).

    Args:
      path: file to create (mode "w") or to append to (mode "a", a restart).
      cfg: the run's :class:`~vigs_jax.config.Config` (stored as YAML; dt for H5MD steps).
      dem: the model: its scene (sizes, the fluid grid's geometry), wall sites and
        declared outputs (``model.outputs()``: which quantities of the schema it writes).
    Attributes: ``path``, ``f`` (the open h5py.File), ``n_snapshots``.
    """

    def __init__(self, path, cfg, dem, mode="w"):
        self.dt = cfg.time.dt  # nominal step: H5MD ``step`` = round(t / dt)
        if mode == "w":
            self._open(path, "w", lambda: self._create(cfg, dem), nbytes=2 * (len(cfg.to_yaml()) + _nbytes_static(dem)))
        else:
            h5.open_checked(path, FORMAT, VERSION, "vigs_jax run file").close()
            self._open(path, "a")
            self.particles = [q for q in PARTICLES if f"{P}/{q}" in self.f]
            self.series = [q for q in OBSERVABLES if q != "wall_displacement" and f"{O}/{q}" in self.f]
        self._xdmf_checked = False

    def _create(self, cfg, dem):
        from ..dem.state import COUNT_COLUMNS, sphere_mass

        f = self.f
        h5.write_root(f, FORMAT, VERSION, cfg.to_yaml())
        st = f.create_group(f"{M}/static")
        st.create_dataset("wall_sites", data=dem.wall_sites).attrs["unit"] = "m"
        r = st.create_dataset("radius", data=dem.scene.radius)
        r.attrs["unit"], r.attrs["mass"] = "m", float(sphere_mass(float(cfg.params.density), dem.scene.radius))
        n, fdt = dem.scene.n_particles, np.dtype(dem.scene.dtype)
        out = dem.outputs()
        grid = dem.scene.fluid if out["fields"] else None  # static geometry: shape, dx, origin
        sp = f.create_group(P)
        box = sp.create_group("box")  # the container's bounding box, open (no periodic images)
        box.attrs["dimension"] = 3
        box.attrs["boundary"] = np.array([b"none"] * 3)
        R, H = float(dem.scene.cyl_radius), float(dem.scene.cyl_height)
        box.create_dataset("edges", data=np.array([2 * R, H, 2 * R])).attrs["unit"] = "m"
        box.create_dataset("offset", data=np.array([-R, 0.0, -R])).attrs["unit"] = "m"
        self.particles = list(out["particles"])
        self.series = list(out["series"])
        clock = None
        for name in self.particles:
            q = PARTICLES[name]
            g = h5.element(sp, name, (n, 3), fdt, q.unit, q.description, chunk_t=4, clock=clock)
            clock = clock or g
        o = f.create_group(O)
        q = OBSERVABLES["wall_displacement"]
        h5.element(o, q.name, (), "f8", q.unit, q.description, clock=clock)
        sclock = None
        for name in self.series:
            q = OBSERVABLES[name]
            tail, dt = ((len(COUNT_COLUMNS),), "i4") if name == "new_contacts" else ((), "f8")
            g = h5.element(o, name, tail, dt, q.unit, q.description, chunk_t=1024, clock=sclock)
            sclock = sclock or g
        o["new_contacts/value"].attrs["columns"] = ",".join(COUNT_COLUMNS)
        if grid is not None:
            from ..fluid.ib_step import buoyancy

            b = st.create_dataset("buoyancy", data=np.asarray(buoyancy(
                dem.scene.radius, np.float64(cfg.params.fluid_density), np.asarray(cfg.params.gravity, np.float64),
                np.float64)))
            b.attrs["unit"] = "N"
            gg = st.create_group("grid")  # cell (i,j,k) centred at origin + (i+1/2, j+1/2, k+1/2) dx
            gg.attrs["shape"], gg.attrs["dx"], gg.attrs["origin"] = grid.shape, grid.dx, grid.origin
            fg, fclock = f.create_group("fields"), None
            for name in out["fields"]:
                q = FIELDS[name]
                tail = tuple(grid.shape[::-1]) + ((3,) if name == "velocity" else ())
                g = h5.element(fg, name, tail, fdt, q.unit, q.description, chunk_t=1, clock=fclock)
                fclock = fclock or g
        f.flush()

    @property
    def checkpoint_time(self) -> float | None:
        """Time [s] of the stored checkpoint (None before the first one)."""
        g = self.f[M].get("checkpoint")
        return None if g is None else float(g.attrs["time"])

    @property
    def n_snapshots(self) -> int:
        return self.f[f"{SNAP_CLOCK}/time"].shape[0]

    def _clock(self, base, times):
        times = np.asarray(times, np.float64)
        h5.append(self.f[f"{base}/time"], times)
        h5.append(self.f[f"{base}/step"], np.rint(times / self.dt).astype(np.int64))

    def write_initial(self, pos):
        """The settled packing (N, 3) [m] at t = 0."""
        g = self.f.require_group(f"{M}/initial")
        if "position" in g:
            del g["position"]
        g.create_dataset("position", data=np.asarray(pos)).attrs["unit"] = "m"

    def append_snapshots(self, times, wall_y, snaps: dict):
        """times (T,) [s], wall_y (T,) [m], snaps {key: (T, N, 3)} by internal key (pos, vel, ...)."""
        keys = {q.name: k for k, q in by_key("particles").items()}
        self._clock(SNAP_CLOCK, times)
        for name in self.particles:
            h5.append(self.f[f"{P}/{name}/value"], snaps[keys[name]])
        h5.append(self.f[f"{O}/wall_displacement/value"], wall_y)

    def append_series(self, times, series: dict):
        """times (S,) [s], series {key: (S, ...)} by internal key (ke, ke_rot, counts, ...)."""
        keys = {q.name: k for k, q in by_key("observables").items()}
        self._clock(SERIES_CLOCK, times)
        for name in self.series:
            h5.append(self.f[f"{O}/{name}/value"], series[keys[name]])

    def append_fields(self, t, fields: dict):
        """One fluid-field snapshot at t [s]: fields {name: (nx, ny, nz[, 3])}; appends to the XDMF."""
        self._clock(FIELD_CLOCK, [t])
        for name in FIELDS:
            a = np.asarray(fields[name])
            h5.append(self.f[f"fields/{name}/value"], np.swapaxes(a, 0, 2)[None])  # (x, y, z) -> (z, y, x)
        append_xdmf(self.path, self.f, check=not self._xdmf_checked)
        self._xdmf_checked = True

    def write_checkpoint(self, state, t):
        """Replace /vigs_jax/checkpoint with the pytree ``state`` at t [s].

        Written beside the old one and moved in its place (a failure part-way leaves the
        old checkpoint or the new one, never none: see :meth:`rollback`)."""
        m = self.f[M]
        if "checkpoint_new" in m:
            del m["checkpoint_new"]
        save_state(m.create_group("checkpoint_new"), state, t)
        if "checkpoint" in m:
            del m["checkpoint"]
        m.move("checkpoint_new", "checkpoint")

    def rollback(self) -> str | None:
        """After a failure inside a chunk's writes: keep (or finish moving in) a complete
        checkpoint and drop every row after its time. Returns what the file holds (None
        if it cannot be repaired from here)."""
        try:
            m = self.f[M]
            if "checkpoint_new" in m:
                if "checkpoint" in m:
                    del m["checkpoint_new"]        # the old one is whole: the new chunk is dropped
                else:
                    m.move("checkpoint_new", "checkpoint")
            if "checkpoint" not in m:
                return None
            t = float(m["checkpoint"].attrs["time"])
            truncate_after(self, t)
            self.f.flush()
            return self.held()
        except Exception:
            return None

    def held(self) -> str | None:
        t = self.checkpoint_time
        return None if t is None else f"every chunk up to t = {t:.6f} s"

    def _remove(self) -> None:
        remove_run_file(self.path)


def _nbytes_static(dem) -> int:
    return int(np.asarray(dem.wall_sites).nbytes) if dem is not None else 0


def remove_run_file(path) -> None:
    """Delete a run file that holds nothing yet (and its XDMF), e.g. after a failure before
    its first snapshot: a stub left behind would block the next run ("exists")."""
    from .xdmf import xdmf_path

    remove_files(path, xdmf_path(path))


def truncate_after(writer_or_file, t0: float) -> None:
    """Drop every row written after t0 [s] (a crash between an append and the checkpoint).

    ``writer_or_file``: a RunWriter or an h5py.File open for writing. Call it on
    restart after :func:`load_checkpoint`: ``truncate_after(writer, t0)``.
    """
    f = getattr(writer_or_file, "f", writer_or_file)
    for clock, group in ((SNAP_CLOCK, P), (SNAP_CLOCK, f"{O}/wall_displacement"),
                         (SERIES_CLOCK, O), (FIELD_CLOCK, "fields")):
        if clock not in f:
            continue
        t = f[f"{clock}/time"][()]
        keep = int(np.searchsorted(t, t0 + 1e-12))
        if group == O:  # the series clock's elements only, not wall_displacement (snapshot clock)
            for name in f[O]:
                if name != "wall_displacement":
                    h5.resize_all(f[f"{O}/{name}"], keep)
        else:
            h5.resize_all(f[group], keep)
    if "fields" in f:
        write_xdmf(f.filename, f)
    f.flush()


def read_config_yaml(path) -> str:
    """The config YAML stored in a run file."""
    with h5.open_checked(path, FORMAT, VERSION, "vigs_jax run file") as f:
        return f[M].attrs["config"]


def load_checkpoint(path, model, params):
    """(state, t) restored exactly from the checkpoint of run file ``path``.

    The template is ``model.init_state(initial position, params)`` (the same
    scene, so the same pytree structure and static functions); every leaf, None
    leaf and scalar capacity comes from the file.
    """
    import jax.numpy as jnp

    with h5.open_checked(path, FORMAT, VERSION, "vigs_jax run file") as f:
        h5.require(f, [f"{M}/checkpoint", f"{M}/initial/position"], "run file (no checkpoint to restart from)")
        template = model.init_state(jnp.asarray(f[f"{M}/initial/position"][()]), params)
        return load_state(f[f"{M}/checkpoint"], template)
