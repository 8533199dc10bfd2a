"""HDF5 building blocks: appendable datasets, H5MD time-dependent elements, and
the input checks every reader runs first (one ValueError line naming the file)."""
from __future__ import annotations

import os

import numpy as np


def appendable(group, name, shape_tail, dtype, unit, chunk_t=16):
    """An empty dataset (0, *shape_tail), resizable along axis 0, with a ``unit`` attr."""
    tail = tuple(shape_tail)
    ds = group.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail, dtype=dtype,
                              chunks=(chunk_t,) + tail)
    ds.attrs["unit"] = unit
    return ds


def append(ds, values) -> None:
    """Append rows along axis 0 (the caller flushes once per chunk)."""
    values = np.asarray(values)
    n0 = ds.shape[0]
    ds.resize(n0 + values.shape[0], axis=0)
    ds[n0:] = values


def element(group, name, shape_tail, dtype, unit, description="", chunk_t=16, clock=None):
    """An H5MD time-dependent element ``group/name/{value, step, time}``.

    ``clock``: another element whose ``step``/``time`` this one shares (H5MD allows
    hard links), so the snapshot clock is written once and every element linked
    to it grows with it. Without it, the element gets its own step (int64) and
    time [s] datasets.
    """
    g = group.create_group(name)
    v = appendable(g, "value", shape_tail, dtype, unit, chunk_t)
    if description:
        v.attrs["description"] = description
    if clock is None:
        appendable(g, "step", (), "i8", "1", max(chunk_t, 64)).attrs.pop("unit")
        appendable(g, "time", (), "f8", "s", max(chunk_t, 64))
    else:
        g["step"], g["time"] = clock["step"], clock["time"]  # hard links
    return g


def resize_all(group, n: int) -> None:
    """Resize every appendable dataset under group (value, step, time) to n rows."""
    seen = set()

    def visit(_, obj):
        import h5py
        if isinstance(obj, h5py.Dataset) and obj.maxshape and obj.maxshape[0] is None and obj.id not in seen:
            seen.add(obj.id)
            if obj.shape[0] > n:
                obj.resize(n, axis=0)
    group.visititems(visit)


def open_checked(path, fmt, version: int, what: str, mode="r"):
    """Open ``path`` and check it is a ``fmt`` file (a format name, or a tuple of
    accepted ones) of ``version``; else one ValueError line.

    Catches: missing, empty, truncated or non-HDF5 files, foreign HDF5 files, and
    files of another format version (including version 1, written before the
    H5MD layout, whose root carried the format attributes).
    """
    import h5py

    p = str(path)
    fmts = (fmt,) if isinstance(fmt, str) else tuple(fmt)
    if not os.path.exists(p):
        raise ValueError(f"{p}: no such file (expected a {what})")
    if os.path.getsize(p) == 0:
        raise ValueError(f"{p}: empty file, not a {what}")
    if os.path.isdir(p):
        raise ValueError(f"{p}: a folder, not a {what}")
    try:  # readers take no HDF5 lock: a running file can be read (the writer's lock: outputs/lock.py)
        f = h5py.File(p, mode, locking=False) if mode == "r" else h5py.File(p, mode)
    except OSError as e:
        raise ValueError(f"{p}: not a readable HDF5 file ({str(e).splitlines()[0][:120]}); "
                         f"a truncated or foreign file, not a {what}") from None
    try:
        meta = f["vigs_jax"].attrs if "vigs_jax" in f else f.attrs
        found = meta.get("format")
        if found is None:
            raise ValueError(f"{p}: a foreign HDF5 file (no vigs_jax format attribute), not a {what}")
        found = found.decode() if isinstance(found, bytes) else str(found)
        if "vigs_jax" not in f and LEGACY_FORMATS.get(found) in fmts:
            raise ValueError(f"{p}: {what} of format version 1 (written by vigs_jax {meta.get('version', '?')} "
                             f"before the H5MD layout); this reader needs format version {version}: "
                             "rewrite it with the current vigs_jax")
        if found not in fmts:
            raise ValueError(f"{p}: format {found!r}, not a {what} (format {' or '.join(map(repr, fmts))})")
        v = int(meta.get("version", -1))
        if v != version:
            raise ValueError(f"{p}: {what} of format version {v}; this reader needs format version {version}")
    except BaseException:
        f.close()
        raise
    return f


# format attribute of version-1 files (on the root) -> the format that replaced it
LEGACY_FORMATS = {"vigs_jax-run": "vigs_jax-run", "vigs-sweep": "vigs_jax-sweep", "vigs_jax-natconv": "vigs_jax-natconv"}


def require(f, names, what: str) -> None:
    """ValueError naming the file and the first missing group/dataset of ``names``."""
    for n in names:
        if n not in f:
            raise ValueError(f"{f.filename}: {what} has no /{n}")


def write_root(f, fmt: str, version: int, config_yaml: str | None = None, **attrs):
    """The H5MD root group /h5md and our metadata group /vigs_jax; returns /vigs_jax."""
    import datetime
    import getpass

    from .. import __version__
    from .schema import H5MD_VERSION

    h = f.create_group("h5md")
    h.attrs["version"] = np.asarray(H5MD_VERSION, np.int32)
    try:
        user = getpass.getuser()
    except Exception:  # no login name in a container
        user = "unknown"
    h.create_group("author").attrs["name"] = user
    c = h.create_group("creator")
    c.attrs["name"], c.attrs["version"] = "vigs_jax", __version__
    m = f.create_group("vigs_jax")
    m.attrs.update(format=fmt, version=version, package_version=__version__,
                   created=datetime.datetime.now(datetime.timezone.utc).isoformat(), **attrs)
    if config_yaml is not None:
        m.attrs["config"] = config_yaml
    return m
