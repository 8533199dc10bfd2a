"""HDF5 output: layout, appendable datasets, checkpoints.

Layout of a run file (every dataset has a ``units`` attribute)::

    /                      attrs: format ("vigs_jax-run"), version, created, config (YAML)
    /static/wall_sites     (Nw, 3) m     layer centres at zero displacement
    /static/radius         ()      m     sphere radius; attrs: mass [kg]
    /initial/position      (N, 3)  m     packing at t = 0 (settled)
    /particles/time        (T,)    s     snapshot times (t = 0 at vibration start)
    /particles/wall_y      (T,)    m     layer displacement a sin(2 pi f t)
    /particles/position    (T, N, 3) m
    /particles/velocity    (T, N, 3) m/s
    /particles/angular_velocity (T, N, 3) rad/s
    /particles/contact_force    (T, N, 3) N   sum of contact forces on each sphere
    /series/time           (S,)    s     end of each series interval
    /series/kinetic_energy (S,)    J     E_TK, translational, free spheres
    /series/rotational_energy (S,) J
    /series/new_contacts   (S, 5)  1     new contacts per interval; attrs: columns
    /checkpoint/...        the full State after the last complete chunk (restart)

Datasets are chunked and resizable along the time axis; each chunk of the run
is appended and flushed whole, so a file is valid (holding every complete chunk)
after an exception or Ctrl-C.
"""
from __future__ import annotations

import datetime

import h5py
import numpy as np

FORMAT = "vigs_jax-run"

PARTICLE_FIELDS = {  # name in outputs -> (dataset, units)
    "pos": ("position", "m"),
    "vel": ("velocity", "m/s"),
    "omega": ("angular_velocity", "rad/s"),
    "force": ("contact_force", "N"),
}
SERIES_FIELDS = {
    "ke": ("kinetic_energy", "J"),
    "ke_rot": ("rotational_energy", "J"),
    "counts": ("new_contacts", "1"),
}

# State fields saved in the checkpoint (None-valued ones are skipped).
_CKPT_ARRAYS = ("pos", "vel", "omega", "force", "torque", "phase", "step", "pair_shear", "wall_rows",
                "pair_roll", "pair_touch", "pair_active", "wall_shear", "wall_roll", "wall_touch", "counts", "error")


def _appendable(group, name, shape_tail, dtype, units, chunk_t=16):
    ds = group.create_dataset(
        name, shape=(0,) + tuple(shape_tail), maxshape=(None,) + tuple(shape_tail), dtype=dtype,
        chunks=(chunk_t,) + tuple(shape_tail))
    ds.attrs["units"] = units
    return ds


def _append(ds, values):
    values = np.asarray(values)
    n0 = ds.shape[0]
    ds.resize(n0 + values.shape[0], axis=0)
    ds[n0:] = values


class RunWriter:
    """Append-only writer of one run file (see module docstring for the layout)."""

    def __init__(self, path, cfg, dem, mode="w"):
        self.path = str(path)
        self.f = h5py.File(self.path, mode)
        if mode == "w":
            self._create(cfg, dem)

    def _create(self, cfg, dem):
        from . import __version__
        from .dem.model import COUNT_COLUMNS, sphere_mass

        f = self.f
        f.attrs["format"] = FORMAT
        f.attrs["version"] = __version__
        f.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        f.attrs["config"] = cfg.to_yaml()
        st = f.create_group("static")
        st.create_dataset("wall_sites", data=dem.wall_sites).attrs["units"] = "m"
        r = st.create_dataset("radius", data=dem.scene.radius)
        r.attrs["units"] = "m"
        r.attrs["mass"] = float(sphere_mass(float(cfg.params.density), dem.scene.radius))
        n = dem.scene.n_particles
        fdt = np.dtype(dem.scene.dtype)
        g = f.create_group("particles")
        _appendable(g, "time", (), "f8", "s")
        _appendable(g, "wall_y", (), "f8", "m")
        for _, (name, units) in PARTICLE_FIELDS.items():
            _appendable(g, name, (n, 3), fdt, units, chunk_t=4)
        s = f.create_group("series")
        _appendable(s, "time", (), "f8", "s", chunk_t=1024)
        _appendable(s, "kinetic_energy", (), "f8", "J", chunk_t=1024)
        _appendable(s, "rotational_energy", (), "f8", "J", chunk_t=1024)
        _appendable(s, "new_contacts", (len(COUNT_COLUMNS),), "i4", "1", chunk_t=1024)
        s["new_contacts"].attrs["columns"] = ",".join(COUNT_COLUMNS)
        f.flush()

    def write_initial(self, pos):
        g = self.f.require_group("initial")
        if "position" in g:
            del g["position"]
        g.create_dataset("position", data=np.asarray(pos)).attrs["units"] = "m"
        self.f.flush()

    def append_snapshots(self, times, wall_y, snaps: dict):
        g = self.f["particles"]
        _append(g["time"], times)
        _append(g["wall_y"], wall_y)
        for key, (name, _) in PARTICLE_FIELDS.items():
            _append(g[name], snaps[key])

    def append_series(self, times, series: dict):
        g = self.f["series"]
        _append(g["time"], times)
        for key, (name, _) in SERIES_FIELDS.items():
            _append(g[name], series[key])

    def write_checkpoint(self, state, t):
        """Replace /checkpoint with ``state`` (time t [s]); flushes the file."""
        if "checkpoint" in self.f:
            del self.f["checkpoint"]
        g = self.f.create_group("checkpoint")
        for k in _CKPT_ARRAYS:
            v = getattr(state, k)
            if v is not None:
                g.create_dataset(k, data=np.asarray(v))
        g.create_dataset("nbr_idx", data=np.asarray(state.nbr.idx))
        g.create_dataset("nbr_reference_position", data=np.asarray(state.nbr.reference_position))
        g.attrs["max_occupancy"] = int(state.nbr.max_occupancy)
        g.attrs["cell_list_capacity"] = -1 if state.nbr.cell_list_capacity is None else int(state.nbr.cell_list_capacity)
        g.attrs["time"] = float(t)
        self.f.flush()

    def flush(self):
        self.f.flush()

    def close(self):
        if self.f.id.valid:
            self.f.flush()
            self.f.close()


def read_config_yaml(path) -> str:
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path} is not a vigs_jax run file")
        return f.attrs["config"]


def load_checkpoint(path, dem, params):
    """(state, t) restored exactly from ``path``'s /checkpoint for ``dem``."""
    import dataclasses as _dc

    import jax.numpy as jnp

    with h5py.File(path, "r") as f:
        if "checkpoint" not in f:
            raise ValueError(f"{path} has no checkpoint to restart from")
        g = f["checkpoint"]
        arrays = {k: g[k][()] for k in _CKPT_ARRAYS if k in g}
        idx, ref = g["nbr_idx"][()], g["nbr_reference_position"][()]
        max_occ, cl_cap, t = int(g.attrs["max_occupancy"]), int(g.attrs["cell_list_capacity"]), float(g.attrs["time"])
    state = dem.init_state(arrays["pos"], params)
    nbr = dem.nbr_fns.allocate(jnp.asarray(ref))
    nbr = _dc.replace(nbr, idx=jnp.asarray(idx), reference_position=jnp.asarray(ref), max_occupancy=max_occ,
                      cell_list_capacity=None if cl_cap < 0 else cl_cap)
    kw = {k: jnp.asarray(v) for k, v in arrays.items()}
    for k in ("pair_roll", "wall_roll"):
        kw.setdefault(k, None)
    return state.set(nbr=nbr, **kw), t


def load_packing(path) -> np.ndarray:
    """Settled positions (N, 3) from a packing file (.npz from `vigs pack`) or a run file."""
    p = str(path)
    if p.endswith(".npz"):
        with np.load(p) as z:
            return z["position"]
    with h5py.File(p, "r") as f:
        return f["initial/position"][()]


def save_packing(path, pos, cfg_yaml: str, settle_info: dict) -> None:
    np.savez(path, position=np.asarray(pos), config=cfg_yaml,
             **{k: np.asarray(v) for k, v in settle_info.items()})

