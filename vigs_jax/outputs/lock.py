"""One writer per file: an advisory lock (``fcntl``, open-file-description lock) held by the writer.

A writer takes an exclusive OFD lock (``F_OFD_SETLK``) on the output file itself
(opened without truncation) *before* HDF5 opens it for writing, so a second run —
``--force`` onto a live file included — is refused, naming the holder's pid (stored
by the writer as the ``writer_pid`` attribute of /vigs_jax), before anything is
changed. The kernel drops the lock when the holder exits, kill -9 included: no stale
lock file. A classic POSIX lock (``lockf``) does not work here: it is released when
*any* descriptor of the file in the process is closed, and HDF5 opens and closes the
file by itself (measured: the lock was gone once h5py had opened the file).

HDF5's own file locking (``flock``) is switched off for the writer (``locking=False``)
so that readers (``vigs info``, ``summary``, ``analyze``, plain h5py) can open a
running file; how they get a consistent view is :mod:`.live` (a generation counter
in the file's userblock, ``read_live``; docs/reliability.md). The lock belongs to
the writer's own descriptor, not to HDF5's, so it holds whatever HDF5 does with the file.
"""
from __future__ import annotations

import errno
import fcntl
import os
import struct


class FileBusy(RuntimeError):
    """The file is held by another live writer."""


_LOCK = struct.Struct("hhqqi4x")   # struct flock on Linux (l_type, l_whence, l_start, l_len, l_pid)


def _locked(fd) -> bool:
    """Whether another open file description holds a lock on ``fd``'s file."""
    try:
        res = fcntl.fcntl(fd, fcntl.F_OFD_GETLK, _LOCK.pack(fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0))
        return _LOCK.unpack(res)[0] != fcntl.F_UNLCK
    except OSError:
        return False


def holder_pid(path) -> int | None:
    """The pid a live writer stored in ``path`` (/vigs_jax attribute ``writer_pid``), if readable."""
    try:
        import h5py

        with h5py.File(str(path), "r", locking=False) as f:
            pid = f["vigs_jax"].attrs.get("writer_pid") if "vigs_jax" in f else None
        return None if pid is None else int(pid)
    except Exception:
        return None


def _busy(path) -> FileBusy:
    pid = holder_pid(path)
    who = f"process {pid}" if pid else "another process"
    return FileBusy(f"{path}: being written by {who} (it holds the file's lock); wait for it to end, "
                    f"or choose another output (--force never overwrites a live file)")


def acquire(path, create: bool = True) -> int:
    """An O_RDWR descriptor of ``path`` holding its exclusive lock (the file is never truncated
    here). Raises :class:`FileBusy` naming the holder's pid."""
    flags = os.O_RDWR | (os.O_CREAT if create else 0)
    fd = os.open(str(path), flags, 0o644)
    try:
        fcntl.fcntl(fd, fcntl.F_OFD_SETLK, _LOCK.pack(fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0))
    except OSError as e:
        os.close(fd)
        if e.errno in (errno.EACCES, errno.EAGAIN):
            raise _busy(path) from None
        raise
    return fd


def check_free(path) -> None:
    """Raise :class:`FileBusy` if a live writer holds ``path`` (a probe: takes nothing)."""
    p = str(path)
    if not os.path.isfile(p):
        return
    try:
        fd = os.open(p, os.O_RDONLY)
    except OSError:
        return
    try:
        busy = _locked(fd)
    finally:
        os.close(fd)
    if busy:
        raise _busy(p)


def is_live(path) -> bool:
    """Whether a live writer holds ``path``."""
    try:
        check_free(path)
    except FileBusy:
        return True
    return False


__all__ = ["FileBusy", "acquire", "check_free", "holder_pid", "is_live"]
