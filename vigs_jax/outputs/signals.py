"""Clean exits on Ctrl-C and SIGTERM: the signal becomes an exception between writes.

The command line installs :func:`install` (run, sweep, pack, natconv). SIGINT and
SIGTERM then raise :class:`Interrupted` (a ``KeyboardInterrupt``) in the main
thread — but never inside a :func:`critical` section: a chunk's appends and its
checkpoint are one critical section, so a signal that arrives while they are
written is raised when the section ends, after the file was flushed. The writers
close the file in their ``finally`` blocks; ``cli.main`` then prints one line and
ends the process with ``os._exit(128 + signal)`` (130 for SIGINT, 143 for
SIGTERM): skipping interpreter teardown avoids a crash in the XLA runtime's
threads at exit (seen as a SIGSEGV in libjax_common.so after a Ctrl-C).

A signal that lands while Python runs a finalizer (a ``__del__``, a weakref callback)
raises there, where Python cannot propagate it: it prints "Exception ignored" and goes
on, and the run would not stop (seen once on CI: a SIGTERM, then 120 s of running). So
the handler also records the signal, the unraisable hook drops that one quietly, and the
next :func:`critical` section raises it before it writes anything.
"""
from __future__ import annotations

import contextlib
import signal
import sys
import threading

#: depth of critical sections; a signal held until they end; a signal raised outside one
#: and not yet handled (cli.main clears it)
_state = {"depth": 0, "pending": None, "raised": None}


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM received; ``signum`` is the signal, ``exit_code`` = 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)
        self.exit_code = 128 + int(signum)


def _handler(signum, frame):
    if _state["depth"] > 0:
        if _state["pending"] is None:
            _state["pending"] = signum
        return
    _state["raised"] = signum
    raise Interrupted(signum)


def _unraisable(hook):
    def quiet(info):  # an Interrupted swallowed by a finalizer: raised again by critical()
        if not isinstance(info.exc_value, Interrupted):
            hook(info)
    quiet.wrapped = hook
    return quiet


def install() -> None:
    """SIGINT and SIGTERM raise :class:`Interrupted` outside critical sections (main thread only)."""
    if threading.current_thread() is threading.main_thread():
        clear()
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, _handler)
        if not hasattr(sys.unraisablehook, "wrapped"):
            sys.unraisablehook = _unraisable(sys.unraisablehook)


def clear() -> None:
    """The signal was handled (cli.main): nothing is held or owed any more."""
    _state["pending"] = _state["raised"] = None


def _quiet_exit(signum, frame):
    import os

    os._exit(128 + int(signum))


def finished() -> None:
    """The command's work is done and its files are closed: a SIGINT / SIGTERM from now on
    (during interpreter teardown, which can take a second after a jax run) ends the
    process at once with 128 + signal, without the traceback an :class:`Interrupted`
    raised inside an atexit callback would print."""
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, _quiet_exit)


@contextlib.contextmanager
def critical():
    """A section that a signal does not cut: it is raised when the outermost section ends.
    A signal raised earlier and swallowed (module docstring) is raised here, before the
    section runs."""
    if _state["depth"] == 0 and _state["raised"] is not None:
        raise Interrupted(_state["raised"])
    _state["depth"] += 1
    try:
        yield
    except BaseException:  # the section's own error wins; a pending signal is dropped with it
        _state["depth"] -= 1
        if _state["depth"] == 0:
            _state["pending"] = None
        raise
    _state["depth"] -= 1
    if _state["depth"] == 0 and _state["pending"] is not None:
        s, _state["pending"] = _state["pending"], None
        raise Interrupted(s)


__all__ = ["Interrupted", "clear", "critical", "finished", "install"]
