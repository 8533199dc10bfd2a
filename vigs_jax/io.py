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

An immersed run adds::

    /static/buoyancy       (3,)    N     -rho_f V_p g, the same on every sphere
    /static/grid           attrs: shape, dx [m], origin [m] (cell (i,j,k) centred at
                           origin + (i+1/2, j+1/2, k+1/2) dx)
    /particles/fluid_force (T, N, 3) N   stress part of the hydrodynamic force,
                                         sum of rho_f (nu lap U - grad p) dV (Eq. 9-11);
                                         total fluid force = fluid_force + buoyancy
    /particles/fluid_torque (T, N, 3) N m
    /series/fluid_kinetic_energy (S,) J
    /series/cfl            (S,)    1     max |u| dt_f / dx of the last fluid step
    /fields/time           (F,)    s     fluid-field snapshots (fluid.field_rate)
    /fields/velocity       (F, nz, ny, nx, 3) m/s  at cell centres; components (u_x, u_y, u_z)
    /fields/pressure       (F, nz, ny, nx) Pa   without the hydrostatic part
    /fields/alpha          (F, nz, ny, nx) 1    fluid fraction
                           (axes stored z, y, x — x fastest — as XDMF/ParaView read
                           a 3DCoRectMesh; ``read_fields`` returns them as (x, y, z))
    RUN.xdmf               next to the file: the fields for ParaView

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
FLUID_PARTICLE_FIELDS = {"fluid_force": ("fluid_force", "N"), "fluid_torque": ("fluid_torque", "N m")}
SERIES_FIELDS = {
    "ke": ("kinetic_energy", "J"),
    "ke_rot": ("rotational_energy", "J"),
    "counts": ("new_contacts", "1"),
}
FLUID_SERIES_FIELDS = {"fluid_ke": ("fluid_kinetic_energy", "J"), "cfl": ("cfl", "1")}
FIELD_UNITS = {"velocity": "m/s", "pressure": "Pa", "alpha": "1"}

# State fields saved in the checkpoint (None-valued ones are skipped).
_CKPT_ARRAYS = ("pos", "vel", "omega", "force", "torque", "phase", "step", "pair_shear", "wall_rows",
                "pair_roll", "pair_touch", "pair_active", "wall_shear", "wall_roll", "wall_touch", "counts", "error")


_HYDRO_ARRAYS = ("p", "alpha", "s_wall", "force", "torque", "impulse", "cfl")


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
        else:
            g, s = self.f["particles"], self.f["series"]
            self.particle_fields = {k: v for k, v in {**PARTICLE_FIELDS, **FLUID_PARTICLE_FIELDS}.items() if v[0] in g}
            self.series_fields = {k: v for k, v in {**SERIES_FIELDS, **FLUID_SERIES_FIELDS}.items() if v[0] in s}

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
        grid = getattr(dem, "grid", None)
        self.particle_fields = dict(PARTICLE_FIELDS, **(FLUID_PARTICLE_FIELDS if grid else {}))
        self.series_fields = dict(SERIES_FIELDS, **(FLUID_SERIES_FIELDS if grid else {}))
        for _, (name, units) in self.particle_fields.items():
            _appendable(g, name, (n, 3), fdt, units, chunk_t=4)
        s = f.create_group("series")
        _appendable(s, "time", (), "f8", "s", chunk_t=1024)
        for key, (name, units) in self.series_fields.items():
            if key == "counts":
                _appendable(s, name, (len(COUNT_COLUMNS),), "i4", units, chunk_t=1024)
            else:
                _appendable(s, name, (), "f8", units, chunk_t=1024)
        s["new_contacts"].attrs["columns"] = ",".join(COUNT_COLUMNS)
        if grid is not None:
            from .fluid.ib_step import buoyancy
            b = st.create_dataset("buoyancy", data=np.asarray(buoyancy(
                dem.scene.radius, np.float64(cfg.params.fluid_density), np.asarray(cfg.params.gravity, np.float64), np.float64)))
            b.attrs["units"] = "N"
            gg = st.create_group("grid")
            gg.attrs["shape"], gg.attrs["dx"], gg.attrs["origin"] = grid.shape, grid.dx, grid.origin
            fg = f.create_group("fields")
            _appendable(fg, "time", (), "f8", "s", chunk_t=64)
            for name, units in FIELD_UNITS.items():
                tail = tuple(grid.shape[::-1]) + ((3,) if name == "velocity" else ())
                _appendable(fg, name, tail, fdt, units, chunk_t=1)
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
        for key, (name, _) in self.particle_fields.items():
            _append(g[name], snaps[key])

    def append_series(self, times, series: dict):
        g = self.f["series"]
        _append(g["time"], times)
        for key, (name, _) in self.series_fields.items():
            _append(g[name], series[key])

    def append_fields(self, t, fields: dict):
        """Append one fluid-field snapshot at time t [s] and rewrite the XDMF index."""
        g = self.f["fields"]
        _append(g["time"], [t])
        for name in FIELD_UNITS:
            a = np.asarray(fields[name])
            _append(g[name], np.swapaxes(a, 0, 2)[None])  # (x, y, z) -> (z, y, x)
        self.f.flush()
        write_xdmf(self.path, self.f)

    def write_checkpoint(self, state, t):
        """Replace /checkpoint with ``state`` (time t [s]); flushes the file."""
        if "checkpoint" in self.f:
            del self.f["checkpoint"]
        g = self.f.create_group("checkpoint")
        hydro = getattr(state, "fluid", None)
        state = getattr(state, "dem", state)
        for k in _CKPT_ARRAYS:
            v = getattr(state, k)
            if v is not None:
                g.create_dataset(k, data=np.asarray(v))
        g.create_dataset("nbr_idx", data=np.asarray(state.nbr.idx))
        g.create_dataset("nbr_reference_position", data=np.asarray(state.nbr.reference_position))
        g.attrs["max_occupancy"] = int(state.nbr.max_occupancy)
        g.attrs["cell_list_capacity"] = -1 if state.nbr.cell_list_capacity is None else int(state.nbr.cell_list_capacity)
        g.attrs["time"] = float(t)
        if hydro is not None:
            h = g.create_group("hydro")
            for k in _HYDRO_ARRAYS:
                h.create_dataset(k, data=np.asarray(getattr(hydro, k)))
            for c in range(3):
                h.create_dataset(f"u{c}", data=np.asarray(hydro.u[c]))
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
        hydro = None
        if "hydro" in g:
            hydro = {k: g["hydro"][k][()] for k in _HYDRO_ARRAYS}
            hydro["u"] = tuple(jnp.asarray(g["hydro"][f"u{c}"][()]) for c in range(3))
    full = dem.init_state(arrays["pos"], params)
    state = dem.particles(full)
    nbr = dem.nbr_fns.allocate(jnp.asarray(ref))
    nbr = _dc.replace(nbr, idx=jnp.asarray(idx), reference_position=jnp.asarray(ref), max_occupancy=max_occ,
                      cell_list_capacity=None if cl_cap < 0 else cl_cap)
    if arrays["phase"].shape == (2,):  # files from before the amplitude ramp: add the elapsed time
        arrays["phase"] = np.append(arrays["phase"], np.asarray(t, arrays["phase"].dtype))
    kw = {k: jnp.asarray(v) for k, v in arrays.items()}
    for k in ("pair_roll", "wall_roll"):
        kw.setdefault(k, None)
    state = dem.canonical(dem.with_particles(full, state.set(nbr=nbr, **kw)))
    if hydro is not None:
        state = state.set(fluid=state.fluid.set(**{k: jnp.asarray(v) if k != "u" else v for k, v in hydro.items()}))
    return state, t


def read_fields(f, start: int = 0, stop: int | None = None) -> dict:
    """Field snapshots [start, stop) of an open run file, axes (T, x, y, z[, 3])."""
    g = f["fields"]
    return {name: np.swapaxes(g[name][start:stop], 1, 3) for name in FIELD_UNITS}


def write_xdmf(path, f) -> str:
    """Write PATH.xdmf (next to the HDF5 file) indexing /fields for ParaView."""
    import os

    g = f["fields"]
    grid = f["static/grid"]
    nx, ny, nz = (int(v) for v in grid.attrs["shape"])
    dx = float(grid.attrs["dx"])
    ox, oy, oz = (float(v) + 0.5 * dx for v in grid.attrs["origin"])
    # XDMF lists dimensions, origin and spacing slowest axis first: (z, y, x).
    nx, nz, ox, oz = nz, nx, oz, ox
    h5 = os.path.basename(path)
    times = g["time"][()]
    prec = 8 if g["pressure"].dtype == np.float64 else 4
    steps = []
    for k, t in enumerate(times):
        def item(name, dims, kind):
            start = f"{k} 0 0 0" + (" 0" if kind == "Vector" else "")
            count = f"1 {nx} {ny} {nz}" + (" 3" if kind == "Vector" else "")
            full = f"{len(times)} {nx} {ny} {nz}" + (" 3" if kind == "Vector" else "")
            return (f'<Attribute Name="{name}" AttributeType="{kind}" Center="Node"><DataItem ItemType="HyperSlab" '
                    f'Dimensions="{dims}" Type="HyperSlab"><DataItem Dimensions="3 {len(full.split())}" Format="XML">'
                    f'{start} {" ".join("1" for _ in full.split())} {count}</DataItem><DataItem Dimensions="{full}" '
                    f'NumberType="Float" Precision="{prec}" Format="HDF">{h5}:/fields/{name}</DataItem></DataItem>'
                    f'</Attribute>')
        steps.append(
            f'<Grid Name="t{k}" GridType="Uniform"><Time Value="{t:.9g}"/>'
            f'<Topology TopologyType="3DCoRectMesh" Dimensions="{nx} {ny} {nz}"/>'
            f'<Geometry GeometryType="ORIGIN_DXDYDZ"><DataItem Dimensions="3" Format="XML">{ox} {oy} {oz}</DataItem>'
            f'<DataItem Dimensions="3" Format="XML">{dx} {dx} {dx}</DataItem></Geometry>'
            + item("velocity", f"{nx} {ny} {nz} 3", "Vector") + item("pressure", f"{nx} {ny} {nz}", "Scalar")
            + item("alpha", f"{nx} {ny} {nz}", "Scalar") + "</Grid>")
    text = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain><Grid Name="fluid" GridType="Collection" '
            'CollectionType="Temporal">' + "".join(steps) + "</Grid></Domain></Xdmf>\n")
    out = os.path.splitext(path)[0] + ".xdmf"
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, out)  # atomic: a Ctrl-C never leaves a half-written index
    return out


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

