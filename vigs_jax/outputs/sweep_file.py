"""The sweep file: every case of a sweep in one HDF5 file (plus a CSV summary).

Layout (names and units from :mod:`vigs_jax.outputs.schema`, as in a run file,
with a case axis C after the time axis; NaN until written)::

    /vigs_jax              attrs: format "vigs_jax-sweep", version, config (case 0 YAML), sweep (YAML)
    /cases/<key>           (C,)  swept values;  /cases/config (C,) YAML;
    /cases/status          (C,)  fixed-length strings (STATUS_BYTES): pending, running, done,
                           failed: <message naming the time and cause>, interrupted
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
from .live import LiveFile, guarded_write, remove_files
from .schema import OBSERVABLES, PARTICLES, SUMMARY_COLUMNS, SUMMARY_UNITS, SWEEP_FORMAT, VERSION, by_key

_SNAP_KEYS = {k: (q, f"particles/spheres/{q.name}") for k, q in by_key("particles").items()}
_OBS_KEYS = {k: (q, f"observables/{q.name}") for k, q in by_key("observables").items()}


#: bytes of a case's status (fixed length: the statuses are rewritten in place, no new space)
STATUS_BYTES = 512


class SweepWriter(LiveFile):
    """The sweep's HDF5 file (datasets with a case axis, NaN until written) and CSV.

    The write discipline of :mod:`.live`: one writer (the file's lock), each chunk a
    unit with its space reserved and a rollback to the last complete chunk; the
    statuses and summary columns are allocated at creation and rewritten in place, so
    marking cases interrupted after a failure needs no new space.
    """

    def __init__(self, path, sweep, dem, n_snap: int, spp: int):
        self.sweep, self.columns = sweep, SUMMARY_COLUMNS
        self.dtype = np.dtype(sweep.configs[0].scene.dtype)   # stored in the run's precision
        self.csv = str(Path(str(path)).with_suffix(".csv"))
        cfg0 = sweep.configs[0]
        sps, dt = cfg0.steps_per_series(), cfg0.time.dt
        self.spp, self.dt = spp, dt
        self.series_time = sps * dt * np.arange(1, n_snap * spp + 1)
        self.snap_time = sps * spp * dt * np.arange(1, n_snap + 1)
        self.store: dict = {}
        self.n_snap, self.N, self.n = n_snap, dem.scene.n_particles, sweep.n_cases
        self.chunks, self.batch, self.batch_t, self._csv_written = 0, None, 0.0, False
        self._touched, self._created = [], []
        self._open(path, "w", self._create, nbytes=2 * sum(len(c.to_yaml()) + STATUS_BYTES + 200 for c in sweep.configs))

    def _create(self):
        import h5py
        import yaml

        f, sweep, n = self.f, self.sweep, self.n
        h5.write_root(f, SWEEP_FORMAT, VERSION, sweep.configs[0].to_yaml(),
                      sweep=yaml.safe_dump(sweep.raw, sort_keys=False))
        del f["h5md"]  # the case axis makes these datasets non-H5MD; do not advertise H5MD
        c = f.create_group("cases")
        for j, key in enumerate(sweep.keys):
            c.create_dataset(key, data=sweep.values[:, j])
        c.create_dataset("config", data=[cfg.to_yaml() for cfg in sweep.configs], dtype=h5py.string_dtype())
        self.status = c.create_dataset("status", data=_status_bytes(["pending"] * n))  # fixed-length
        g = f.create_group("summary")
        for k in SUMMARY_COLUMNS:
            g.create_dataset(k, data=np.full(n, np.nan)).attrs["unit"] = SUMMARY_UNITS[k]

    def _dataset(self, path: str, q, times, tail: tuple):
        if path not in self.store:
            g = self.f.create_group(path)
            self._created.append(path)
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

    def _rows(self, done: int, snaps: dict, series: dict):
        """(path, quantity, times, row slice, values (rows, cases, ...)) of one chunk, by dataset."""
        for key, v in (snaps.items() if self.sweep.store_particles else ()):  # per-snapshot data is optional
            q, path = _OBS_KEYS[key] if key in _OBS_KEYS else _SNAP_KEYS.get(
                key, (PARTICLES.get(key), f"particles/spheres/{key}"))
            v = np.asarray(v)
            yield path, q, self.snap_time, slice(done, done + v.shape[0]), v
        for key, v in series.items():
            q, path = _OBS_KEYS.get(key, (OBSERVABLES.get(key), f"observables/{key}"))
            v = np.asarray(v)
            v = v.reshape((-1,) + v.shape[2:])
            yield path, q, self.series_time, slice(done * self.spp, done * self.spp + v.shape[0]), v

    def begin_batch(self, cases) -> None:
        """The cases of the batch that starts (for messages: what the file holds)."""
        self.batch, self.batch_t = (int(np.min(cases)), int(np.max(cases))), 0.0

    def write_chunk(self, done: int, cases, keep, snaps: dict, series: dict, t: float | None = None) -> None:
        """Write the rows of one chunk (ending at ``t`` [s]) for the kept (real, healthy)
        cases (sorted indices), as one unit (:func:`~.live.guarded_write`).

        snaps {key: (n, cases, ...)} per snapshot, series {key: (n, spp, cases, ...)},
        by internal key (pos, vel, omega, force, wall_y, ...; ke, ke_rot, counts, ...).
        """
        if len(cases) == 0:
            return
        order = np.argsort(cases)
        cases = np.asarray(cases)[order]
        rows = [(path, q, times, r, v[:, keep][:, order]) for path, q, times, r, v in self._rows(done, snaps, series)]
        self._touched, self._created = [], []
        guarded_write(self, lambda: self._write(rows, cases), self._new_bytes(rows, len(cases)))
        self.chunks += 1
        if t is not None:
            self.batch_t = float(t)

    def _write(self, rows, cases):
        for path, q, times, r, v in rows:
            ds = self._dataset(path, q, times, v.shape[2:])
            self._touched.append((path, r, cases, v.shape))
            _put(ds, r, cases, v)

    def _new_bytes(self, rows, n_cases: int) -> int:
        """Bytes of the HDF5 chunks this write allocates: rows are written in order, so a
        chunk of ``ct`` rows is new when its first row is in the write (plus ~256 bytes of
        chunk index per chunk, and the clocks of a dataset not created yet)."""
        total = 0
        for path, q, times, r, v in rows:
            ct = min(len(times), 64)
            new = -(-r.stop // ct) - -(-r.start // ct)           # multiples of ct in [start, stop)
            total += new * n_cases * (ct * int(np.prod(v.shape[2:], dtype=np.int64)) * self.dtype.itemsize + 256)
            if path not in self.store:
                total += 16 * len(times) + 4096
        return total

    def held(self) -> str | None:
        if not self.chunks:
            return None
        lo, hi = self.batch
        now = f"cases {lo}-{hi} up to t = {self.batch_t:.6f} s" if self.batch_t > 0 else f"cases {lo}-{hi} not started"
        return (f"every case before {lo} and " if lo > 0 else "") + now

    def rollback(self) -> str | None:
        """Drop what a failed chunk wrote: datasets it created are deleted, the rows it
        wrote into the others are set back to NaN."""
        try:
            for path in self._created:
                self.store.pop(path, None)
                if path in self.f:
                    del self.f[path]
            for path, r, cases, shape in self._touched:
                if path in self.store:
                    _put(self.store[path], r, cases, np.full(shape, np.nan, self.dtype))
            self.f.flush()
            return self.held()
        except Exception:
            return None

    def _in_place(self, write) -> None:
        """Writes that need no new space (the status and summary, allocated at creation):
        signals held, the generation counter odd; a failure is an OutputError."""
        from ..errors import OutputError
        from .signals import critical

        with critical(), self.window():
            try:
                write()
                self.f.flush()
            except Exception as e:
                raise OutputError(f"{self.path}: writing the case statuses failed ({type(e).__name__}: "
                                  f"{str(e).splitlines()[0][:160] if str(e) else ''})") from e

    def set_status(self, status) -> None:
        def write():
            self.status[:] = _status_bytes(status)
        self._in_place(write)

    def write_summary(self, summary: dict, status) -> None:
        """The summary columns and statuses (in place), then the CSV (written beside and renamed)."""
        from ..errors import OutputError

        def write():
            self.status[:] = _status_bytes(status)
            for k in self.columns:
                self.f["summary"][k][:] = summary[k]
        self._in_place(write)
        tmp = self.csv + ".tmp"
        try:
            with open(tmp, "w") as fh:
                fh.write(",".join(("case",) + self.sweep.keys + self.columns + ("status",)) + "\n")
                for c in range(self.n):
                    vals = [f"{v:.6g}" for v in self.sweep.values[c]] + [f"{summary[k][c]:.6g}" for k in self.columns]
                    fh.write(",".join([str(c)] + vals + ['"' + status[c].replace('"', "'") + '"']) + "\n")
            os.replace(tmp, self.csv)
            self._csv_written = True
        except OSError as e:
            remove_files(tmp)
            raise OutputError(f"{self.csv}: writing the summary CSV failed ({e.strerror or e}); the HDF5 file "
                              f"{self.path} holds the same summary") from None

    def abort(self, status, summary) -> None:
        """After an error: the statuses and summary written if possible (never raises); a
        file that holds no chunk yet is removed (no stub to block the next sweep)."""
        if not self.chunks:
            self.close(quiet=True)
            remove_files(self.path, *((self.csv,) if self._csv_written else ()))
            return
        try:
            self.write_summary(summary, status)
        except Exception:
            try:
                self.set_status(status)
            except Exception:
                pass


def _status_bytes(status) -> np.ndarray:
    """Statuses as fixed-length byte strings (UTF-8, cut at STATUS_BYTES)."""
    return np.array([str(s).encode()[:STATUS_BYTES] for s in status], dtype=f"S{STATUS_BYTES}")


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
