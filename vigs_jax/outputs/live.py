"""Files written while they are read: the one write discipline of every writer (run,
sweep and natural-convection files) and the one reader helper (docs/reliability.md).

* **One writer.** :meth:`LiveFile._open` takes the file's lock (:mod:`.lock`) before
  HDF5 truncates it and stores the writer's pid (``/vigs_jax`` attribute ``writer_pid``).
* **Write units.** :func:`guarded_write` makes one chunk's writes a unit: space reserved
  first (:meth:`LiveFile.reserve`, ``posix_fallocate`` from HDF5's end of allocation, so
  a full disk or a file-size limit is met before HDF5 touches the file), signals held,
  and any failure part-way undone by the writer's ``rollback()`` before one
  :class:`~vigs_jax.errors.OutputError` naming the file and what it still holds.
* **Readers welcome.** The file has a 512-byte HDF5 userblock (bytes HDF5 never
  touches) holding a generation counter, written by the writer with ``pwrite``: odd
  while a unit is being written, even between units, when the flushed file on disk is
  complete and consistent. :func:`read_live` reads the counter before and after a
  read and retries the read if the counter was odd or changed meanwhile (a seqlock);
  an error met while the counter stayed even is a real answer, raised at once.
"""
from __future__ import annotations

import contextlib
import errno
import os
import struct
from typing import Callable

from . import lock

USERBLOCK = 512                          # bytes before HDF5's superblock (the counter lives here)
_MAGIC = b"VIGS-GEN"
_NO_ROOM = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EIO}


def generation(path) -> int | None:
    """The write generation of a file (odd: a unit is being written), None without a counter."""
    try:
        with open(str(path), "rb") as fh:
            head = fh.read(16)
    except OSError:
        return None
    return struct.unpack("<Q", head[8:])[0] if len(head) == 16 and head[:8] == _MAGIC else None


class LiveFile:
    """Base of the writers: lock, write units bracketed by the generation counter, space
    reservation, close with the reservation trimmed. A subclass calls :meth:`_open` and
    implements ``held() -> str | None`` (what the file holds, for messages) and
    ``rollback() -> str | None`` (undo a unit that failed part-way; what is kept, None if
    the file cannot be repaired). ``unit``: the word for one unit in messages."""

    unit = "chunk"
    f = None
    _fd = None

    def _open(self, path, mode: str, create: Callable[[], None] | None = None, nbytes: int = 0) -> None:
        """Lock ``path``, then open it with HDF5 (mode "w": created with a userblock, its
        space reserved (``nbytes`` + 64 KiB), then ``create()``; mode "a": reopened).
        Nothing is left behind by a failure (a new file is removed); the lock is taken
        before HDF5 truncates, so a live file is never destroyed."""
        import h5py

        self.path, self._depth, self._gen = str(path), 0, None
        existed = os.path.exists(self.path)
        self._fd = lock.acquire(self.path, create=mode == "w")
        try:
            if mode == "w":
                self.f = h5py.File(self.path, "w", locking=False, userblock_size=USERBLOCK)
                self._gen = 0
                self._fallocate(0, int(nbytes) + 2**16, "create the file")
            else:
                self.f = h5py.File(self.path, "a", locking=False)
                g = _pread_gen(self._fd) if self.f.userblock_size >= 16 else None
                self._gen = None if g is None else g + (g & 1)     # odd: a writer died mid-unit
            with self.window():
                if create is not None:
                    create()
                self.f["vigs_jax"].attrs["writer_pid"] = os.getpid()   # named by a refused second writer
                self.f.flush()
        except BaseException as e:
            if self.f is not None and self.f.id.valid:
                try:
                    self.f.close()
                except Exception:
                    pass
            self._release()
            if mode == "w" and not existed:   # no stub left behind
                self._remove()
            from ..errors import OutputError

            if isinstance(e, OutputError):
                raise OutputError(f"{e}; nothing was written") from None
            if isinstance(e, (OSError, RuntimeError)):  # h5py raises either for a failed write
                raise OutputError(f"{self.path}: {'creating' if mode == 'w' else 'opening'} the file failed "
                                  f"({str(e).splitlines()[0][:160]}); nothing was written") from None
            raise

    # ---- the generation counter -------------------------------------------------------
    def _bump(self) -> None:
        if self._gen is not None:
            self._gen += 1
            os.pwrite(self._fd, _MAGIC + struct.pack("<Q", self._gen), 0)

    @contextlib.contextmanager
    def window(self):
        """Writes inside are one unit for readers (the counter is odd meanwhile); nests."""
        self._depth += 1
        if self._depth == 1:
            self._bump()
        try:
            yield
        finally:
            self._depth -= 1
            if self._depth == 0:
                self._bump()

    # ---- space ------------------------------------------------------------------------
    def reserve(self, nbytes: int) -> None:
        """Make sure the file can grow by ``nbytes`` before anything is written.

        The space is allocated at the end of the file (``posix_fallocate``), so the
        unit's raw data and metadata land in blocks that already exist: a full disk
        (ENOSPC) or a file-size limit (EFBIG, ``ulimit -f``) is met here, before the file
        is touched, instead of in the middle of HDF5's metadata writes (which leaves a
        file that no longer opens). A reservation left by the last unit counts; what is
        unused is trimmed at :meth:`close`. Raises :class:`~vigs_jax.errors.OutputError`."""
        from ..errors import OutputError

        try:
            self.f.flush()
        except Exception as e:
            raise OutputError(f"{self.path}: flushing the file failed ({str(e).splitlines()[0][:160]})") from None
        eoa = self.f.id.get_filesize()           # HDF5's end of allocation (<= the file's size)
        size = os.path.getsize(self.path)
        need = eoa + int(nbytes) - size
        if need > 0:
            self._fallocate(size, need, f"grow the file by {nbytes / 2**20:.2g} MiB for the next {self.unit}",
                            "; stopped before writing it")

    def _fallocate(self, offset: int, n: int, what: str, then: str = "") -> None:
        from ..errors import OutputError

        try:
            os.posix_fallocate(self._fd, offset, n)
        except OSError as e:
            if e.errno not in _NO_ROOM:  # a filesystem without fallocate: no reservation, no stop
                return
            raise OutputError(f"{self.path}: cannot {what} ({e.strerror or e}: a full disk or a file-size "
                              f"limit){then}") from None

    # ---- the end ----------------------------------------------------------------------
    def flush(self) -> None:
        self.f.flush()

    def _remove(self) -> None:
        remove_files(self.path)

    def _release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass

    def close(self, quiet: bool = False) -> None:
        """Flush, close, trim the unused reservation and release the lock; a failure is an
        :class:`~vigs_jax.errors.OutputError` (``quiet``: ignored, when another error is
        already on its way). A signal that arrives meanwhile is raised once the file is
        closed (outputs/signals.py)."""
        from .signals import critical

        with critical():
            self._close(quiet)

    def _close(self, quiet: bool) -> None:
        if self.f is None or not self.f.id.valid:
            self._release()
            return
        try:
            with self.window():
                self.f.flush()
                self.f.close()
                _trim(self.path)
        except Exception as e:
            try:
                self.f.close()
            except Exception:
                pass
            self._release()
            if not quiet:
                from ..errors import OutputError
                raise OutputError(f"{self.path}: closing the file failed ({str(e).splitlines()[0][:160]})") from None
            return
        self._release()


def _pread_gen(fd) -> int | None:
    head = os.pread(fd, 16, 0)
    return struct.unpack("<Q", head[8:])[0] if len(head) == 16 and head[:8] == _MAGIC else None


def _trim(path) -> None:
    """Drop the unused reservation: HDF5 itself cuts a file it reopens for writing down to
    its end of allocation (a read-only open reports max(EOA, EOF), so cannot tell)."""
    import h5py

    try:
        h5py.File(path, "a", locking=False).close()
    except (OSError, ValueError):
        pass


def remove_files(*paths) -> None:
    """Delete output files that hold nothing yet (a stub would block the next run: "exists")."""
    for p in paths:
        try:
            os.remove(str(p))
        except FileNotFoundError:
            pass


def guarded_write(writer: LiveFile, write: Callable[[], None], nbytes: int) -> None:
    """One unit's writes: space reserved first (twice ``nbytes`` and 64 KiB for HDF5's
    chunks and metadata), signals held and the generation counter odd until it is done,
    and on any failure part-way the file rolled back (``writer.rollback()``), then one
    :class:`~vigs_jax.errors.OutputError` naming the file and what it holds."""
    from ..errors import OutputError
    from .signals import critical

    try:
        writer.reserve(2 * nbytes + 2**16)
    except OutputError as e:
        held = writer.held()
        raise OutputError(f"{e}; " + (f"the file holds {held}" if held else "nothing was written")) from None
    with critical():  # a signal waits until the unit is written (or rolled back)
        with writer.window():
            try:
                write()
                writer.f.flush()
            except (KeyboardInterrupt, OutputError):
                raise
            except Exception as e:
                kept = writer.rollback()
                raise OutputError(f"{writer.path}: writing a {writer.unit} failed ({type(e).__name__}: "
                                  f"{str(e).splitlines()[0][:160] if str(e) else 'no message'}); "
                                  + (f"it holds {kept}" if kept else "it may not open")) from e


def read_live(fn, path, timeout_s: float = 20.0, wait_s: float = 0.05):
    """``fn()`` (which opens, reads and closes ``path``) on a file a live writer may be
    writing: retried while the generation counter is odd (a unit being written) or
    changed during the read; an error met while it stayed even is raised at once (a real
    answer: too few snapshots, a foreign file, ...). After ``timeout_s`` of retries one
    ValueError names the file and its writer. Files without a counter (written by an older
    vigs_jax, or still being created): a failed read is retried while the file is held by a writer."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        g0 = generation(path)
        if g0 is not None and g0 & 1 and lock.is_live(path):
            why = "a write in progress"
        else:
            try:
                out = fn()
            except Exception as e:
                g1 = generation(path)
                if g0 is None and g1 is None:          # no counter: the old rule
                    if not (lock.is_live(path) and _transient(e)):
                        raise
                elif _stable(g0, g1, path):
                    raise
                why = f"{type(e).__name__}: {str(e).splitlines()[0][:100] if str(e) else ''}"
            else:
                g1 = generation(path)
                if (g0 is None and g1 is None) or _stable(g0, g1, path):
                    return out
                why = "the file changed while it was read"
        if time.monotonic() > deadline:
            pid = lock.holder_pid(path)
            raise ValueError(f"{path}: changed while it was read (retried for {timeout_s:g} s): it is being "
                             f"written by {'process ' + str(pid) if pid else 'another process'}; try again "
                             f"({why})") from None
        time.sleep(wait_s)


def _stable(g0, g1, path) -> bool:
    """No unit was written during the read: the counter unchanged, and even (or odd from a
    writer that died mid-unit: no one will finish it)."""
    return g0 is not None and g1 == g0 and (not g0 & 1 or not lock.is_live(path))


def _transient(e) -> bool:
    """An error of a read that met a write half-way (no counter to tell)."""
    return not isinstance(e, ValueError) or "not a readable HDF5 file" in str(e)


__all__ = ["LiveFile", "USERBLOCK", "generation", "guarded_write", "read_live", "remove_files"]
