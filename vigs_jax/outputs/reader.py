"""The one reader of run files: ``open_run(path) -> RunFile``.

Every reader (analysis, CLI, validation and benchmark scripts, tests) goes through
it, so the layout is known in one place. ``open_run`` validates first (format,
version, required groups, optionally a minimum number of snapshots or a
checkpoint) and raises one ValueError line naming the file and what is missing.

    with open_run("run.h5") as run:
        t = run.times                         # (T,) s
        x = run.snapshots("position", slice(-8, None))   # (8, N, 3) m
        ts, ke = run.series("kinetic_energy")            # (S,) s, (S,) J
"""
from __future__ import annotations

import numpy as np

from . import h5
from .run_file import FIELD_CLOCK, M, O, P, SERIES_CLOCK, SNAP_CLOCK
from .schema import FIELDS, FORMAT, VERSION

_REQUIRED = (f"{M}/static/radius", f"{M}/static/wall_sites", f"{SNAP_CLOCK}/time", f"{SNAP_CLOCK}/value",
             f"{SERIES_CLOCK}/time")


class RunFile:
    """An open, validated run file (read-only). Close it or use it as a context manager."""

    def __init__(self, f):
        self.f = f
        self.path = f.filename

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self.f.id.valid:
            self.f.close()

    # ---- metadata -------------------------------------------------------------------
    @property
    def config_yaml(self) -> str:
        return self.f[M].attrs["config"]

    @property
    def config(self):
        """The run's typed, validated :class:`~vigs_jax.config.Config`, read back from the file."""
        from ..config import from_yaml_text

        return from_yaml_text(self.config_yaml, f"{self.path}: stored config")

    @property
    def meta(self) -> dict:
        """/vigs_jax attributes except the config: format, version, package_version, created."""
        return {k: v for k, v in self.f[M].attrs.items() if k != "config"}

    @property
    def static(self) -> dict:
        """wall_sites (Nw, 3) [m], radius [m], mass [kg], and for immersed runs buoyancy
        (3,) [N] and grid {shape, dx [m], origin [m]}; initial_position (N, 3) [m] if written."""
        st = self.f[f"{M}/static"]
        out = {"wall_sites": st["wall_sites"][()], "radius": float(st["radius"][()]),
               "mass": float(st["radius"].attrs["mass"])}
        if "buoyancy" in st:
            out["buoyancy"] = st["buoyancy"][()]
        if "grid" in st:
            g = st["grid"].attrs
            out["grid"] = {"shape": tuple(int(v) for v in g["shape"]), "dx": float(g["dx"]),
                           "origin": np.asarray(g["origin"], float)}
        if f"{M}/initial/position" in self.f:
            out["initial_position"] = self.f[f"{M}/initial/position"][()]
        return out

    @property
    def immersed(self) -> bool:
        return "fields" in self.f

    # ---- particles -------------------------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        """(T,) snapshot times [s] (t = 0 at vibration start)."""
        return self.f[f"{SNAP_CLOCK}/time"][()]

    @property
    def n_snapshots(self) -> int:
        return self.f[f"{SNAP_CLOCK}/time"].shape[0]

    def has(self, name: str) -> bool:
        return f"{P}/{name}" in self.f or f"{O}/{name}" in self.f

    def snapshots(self, name: str, sl=slice(None)) -> np.ndarray:
        """value[sl] of a per-snapshot quantity: a particle one (T, N, 3) (position,
        velocity, angular_velocity, contact_force, fluid_force, fluid_torque) or
        wall_displacement (T,) [m]. ``sl``: any h5py index along time (int, slice,
        increasing index list), optionally a tuple with further axes."""
        path = f"{O}/{name}/value" if name == "wall_displacement" else f"{P}/{name}/value"
        if path not in self.f:
            raise ValueError(f"{self.path}: run file has no per-snapshot quantity {name!r} (/{path})")
        return self.f[path][sl]

    def dataset(self, name: str):
        """The h5py dataset of a per-snapshot quantity (for lazy / chunked reads)."""
        path = f"{O}/{name}/value" if name == "wall_displacement" else f"{P}/{name}/value"
        return self.f[path]

    # ---- observables -----------------------------------------------------------------
    @property
    def series_times(self) -> np.ndarray:
        """(S,) end of each series interval [s]."""
        return self.f[f"{SERIES_CLOCK}/time"][()]

    def series(self, name: str, sl=slice(None)):
        """(time (S,) [s], value (S, ...)) of an observable (kinetic_energy, rotational_energy,
        new_contacts (S, 5), fluid_kinetic_energy, cfl, wall_displacement)."""
        g = f"{O}/{name}"
        if g not in self.f:
            raise ValueError(f"{self.path}: run file has no observable {name!r} (/{g})")
        return self.f[f"{g}/time"][sl], self.f[f"{g}/value"][sl]

    def series_attrs(self, name: str) -> dict:
        return dict(self.f[f"{O}/{name}/value"].attrs)

    # ---- fields ----------------------------------------------------------------------
    @property
    def field_times(self) -> np.ndarray:
        """(F,) fluid-field snapshot times [s]; empty for a dry run."""
        return self.f[f"{FIELD_CLOCK}/time"][()] if self.immersed else np.zeros(0)

    def fields(self, start: int = 0, stop: int | None = None) -> dict:
        """Field snapshots [start, stop), axes (F, x, y, z[, 3]): velocity [m/s], pressure [Pa], alpha [1]."""
        if not self.immersed:
            raise ValueError(f"{self.path}: a dry run file has no /fields")
        return {name: np.swapaxes(self.f[f"fields/{name}/value"][start:stop], 1, 3) for name in FIELDS}

    # ---- checkpoint ------------------------------------------------------------------
    @property
    def checkpoint_time(self) -> float | None:
        g = f"{M}/checkpoint"
        return float(self.f[g].attrs["time"]) if g in self.f else None


def open_run(path, min_snapshots: int = 0, checkpoint: bool = False, mode: str = "r") -> RunFile:
    """Open and validate a run file.

    Args:
      min_snapshots: ValueError unless at least this many snapshots are stored.
      checkpoint: ValueError unless a checkpoint (for restart) is stored.
    """
    f = h5.open_checked(path, FORMAT, VERSION, "vigs_jax run file", mode)
    try:
        h5.require(f, _REQUIRED, "run file (truncated or unfinished)")
        n = f[f"{SNAP_CLOCK}/time"].shape[0]
        if n < min_snapshots:
            raise ValueError(f"{f.filename}: run file holds {n} snapshot(s), this needs at least {min_snapshots}")
        if checkpoint:
            h5.require(f, [f"{M}/checkpoint"], "run file (no checkpoint to restart from)")
    except BaseException:
        f.close()
        raise
    return RunFile(f)


def read_fields(f, start: int = 0, stop: int | None = None) -> dict:
    """Field snapshots [start, stop) of an open run file (h5py.File or RunFile), axes (F, x, y, z[, 3])."""
    f = getattr(f, "f", f)
    return {name: np.swapaxes(f[f"fields/{name}/value"][start:stop], 1, 3) for name in FIELDS}
