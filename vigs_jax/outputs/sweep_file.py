"""The sweep file: every case of a sweep in one HDF5 file (plus a CSV summary).

Layout (names and units from :mod:`vigs_jax.outputs.schema`, as in a run file,
with a case axis C after the time axis; NaN until written)::

    /vigs_jax              attrs: format "vigs_jax-sweep", version, config (case 0 YAML), sweep (YAML)
    /cases/<key>           (C,)  swept values;  /cases/config (C,) YAML;  /cases/status (C,)
    /particles/spheres/<q>/{value (T, C, N, 3), step (T,), time (T,) [s]}   if store_particles
    /observables/wall_displacement/{value (T, C), ...}
    /observables/<q>/{value (S, C[, 5]), step (S,), time (S,) [s]}
    /summary/<column>      (C,)  per-case summary (SUMMARY_COLUMNS of the schema)
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import h5
from .schema import OBSERVABLES, PARTICLES, SUMMARY_COLUMNS, SUMMARY_UNITS, SWEEP_FORMAT, VERSION, by_key

_SNAP_KEYS = {k: (q, f"particles/spheres/{q.name}") for k, q in by_key("particles").items()}
_OBS_KEYS = {k: (q, f"observables/{q.name}") for k, q in by_key("observables").items()}


class SweepWriter:
    """The sweep's HDF5 file (datasets with a case axis, NaN until written) and CSV."""

    def __init__(self, path, sweep, dem, n_snap: int, spp: int):
        import h5py
        import yaml


        self.path, self.sweep = str(path), sweep
        self.columns = SUMMARY_COLUMNS
        self.dtype = np.dtype(sweep.configs[0].scene.dtype)   # stored in the run's precision
        self.csv = str(Path(self.path).with_suffix(".csv"))
        f = self.f = h5py.File(self.path, "w")
        h5.write_root(f, SWEEP_FORMAT, VERSION, sweep.configs[0].to_yaml(),
                      sweep=yaml.safe_dump(sweep.raw, sort_keys=False))
        del f["h5md"]  # the case axis makes these datasets non-H5MD; do not advertise H5MD
        n = sweep.n_cases
        c = f.create_group("cases")
        for j, key in enumerate(sweep.keys):
            c.create_dataset(key, data=sweep.values[:, j])
        c.create_dataset("config", data=[cfg.to_yaml() for cfg in sweep.configs], dtype=h5py.string_dtype())
        self.status = c.create_dataset("status", shape=(n,), dtype=h5py.string_dtype())
        cfg0 = sweep.configs[0]
        sps, dt = cfg0.steps_per_series(), cfg0.time.dt
        self.spp, self.dt = spp, dt
        self.series_time = sps * dt * np.arange(1, n_snap * spp + 1)
        self.snap_time = sps * spp * dt * np.arange(1, n_snap + 1)
        self.store: dict = {}
        self.n_snap, self.N, self.n = n_snap, dem.scene.n_particles, n
        g = f.create_group("summary")
        for k in SUMMARY_COLUMNS:
            g.create_dataset(k, shape=(n,), dtype="f8", fillvalue=np.nan).attrs["unit"] = SUMMARY_UNITS[k]
        f.flush()

    def _dataset(self, path: str, q, times, tail: tuple):
        if path not in self.store:
            g = self.f.create_group(path)
            chunks = (min(len(times), 64), 1) + tuple(tail)
            ds = g.create_dataset("value", shape=(len(times), self.n) + tuple(tail), dtype=self.dtype,
                                  chunks=chunks, fillvalue=np.nan)
            ds.attrs["unit"] = q.unit if q else "unknown"  # an undeclared key: add it to schema.py
            ds.attrs["description"] = q.description if q else ""
            ds.attrs["axes"] = "time, case" + (", particle, xyz" if path.startswith("particles/") else "")
            g.create_dataset("time", data=times).attrs["unit"] = "s"
            g.create_dataset("step", data=np.rint(times / self.dt).astype(np.int64))
            self.store[path] = ds
        return self.store[path]

    def write_chunk(self, done: int, cases, keep, snaps: dict, series: dict) -> None:
        """Write the rows of one chunk for the kept (real, healthy) cases (sorted indices).

        snaps {key: (n, cases, ...)} per snapshot, series {key: (n, spp, cases, ...)},
        by internal key (pos, vel, omega, force, wall_y, ...; ke, ke_rot, counts, ...).
        """
        if len(cases) == 0:
            return
        order = np.argsort(cases)
        cases = np.asarray(cases)[order]
        n = next(iter(snaps.values())).shape[0]
        for key, v in (snaps.items() if self.sweep.store_particles else ()):  # per-snapshot data is optional
            q, path = _OBS_KEYS[key] if key in _OBS_KEYS else _SNAP_KEYS.get(
                key, (PARTICLES.get(key), f"particles/spheres/{key}"))
            v = np.asarray(v)[:, keep][:, order]
            ds = self._dataset(path, q, self.snap_time, v.shape[2:])
            _put(ds, slice(done, done + n), cases, v)
        for key, v in series.items():
            q, path = _OBS_KEYS.get(key, (OBSERVABLES.get(key), f"observables/{key}"))
            v = np.asarray(v)
            v = v.reshape((-1,) + v.shape[2:])[:, keep][:, order]
            ds = self._dataset(path, q, self.series_time, v.shape[2:])
            _put(ds, slice(done * self.spp, done * self.spp + v.shape[0]), cases, v)
        self.f.flush()

    def set_status(self, status) -> None:
        self.status[:] = status
        self.f.flush()

    def write_summary(self, summary: dict, status) -> None:
        for k in self.columns:
            self.f["summary"][k][:] = summary[k]
        self.f.flush()
        tmp = self.csv + ".tmp"
        with open(tmp, "w") as fh:
            fh.write(",".join(("case",) + self.sweep.keys + self.columns + ("status",)) + "\n")
            for c in range(self.n):
                vals = [f"{v:.6g}" for v in self.sweep.values[c]] + [f"{summary[k][c]:.6g}" for k in self.columns]
                fh.write(",".join([str(c)] + vals + ['"' + status[c].replace('"', "'") + '"']) + "\n")
        os.replace(tmp, self.csv)

    def close(self) -> None:
        if self.f:
            self.f.close()
            self.f = None


def _put(ds, rows: slice, cases, values) -> None:
    """ds[rows, cases] = values, in contiguous runs of cases (h5py needs increasing indices)."""
    start = 0
    for j in range(1, len(cases) + 1):
        if j == len(cases) or cases[j] != cases[j - 1] + 1:
            ds[rows, int(cases[start]):int(cases[j - 1]) + 1] = values[:, start:j]
            start = j


def open_sweep(path):
    """The validated, open h5py.File of a sweep file (format and version checked)."""
    f = h5.open_checked(path, SWEEP_FORMAT, VERSION, "vigs_jax sweep file")
    try:
        h5.require(f, ["cases/status", "summary"], "sweep file (truncated or unfinished)")
    except BaseException:
        f.close()
        raise
    return f


def read_summary(path) -> dict:
    """The summary columns, swept values and status of a sweep file (numpy)."""

    with open_sweep(path) as f:
        out = {k: f["summary"][k][()] for k in SUMMARY_COLUMNS}
        out.update({k: f["cases"][k][()] for k in f["cases"] if k not in ("config", "status")})
        out["status"] = [s.decode() if isinstance(s, bytes) else s for s in f["cases/status"][()]]
    return out
