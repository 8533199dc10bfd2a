"""Every error a run can raise from inside jit: one flag enumeration, one table.

A state carries ``error``, an int32 OR of :class:`Error` bits set inside the
compiled step (jit cannot raise). The host reads it after each chunk: an
overflow bit makes the runner re-allocate the buffers and replay the chunk
(nothing is dropped); a guard bit stops the run with :class:`SimulationError`,
whose message names the cause and the setting to change (the diffrax ``RESULTS``
pattern: a code inside, a message and ``throw`` outside).
"""
from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np


class Error(enum.IntFlag):
    """Error bits of ``State.error`` (a run's state is clean when it is 0)."""

    NEIGHBOR_OVERFLOW = 1
    NONFINITE = 2
    OVERLAP = 4
    ESCAPED = 8
    WALL_OVERFLOW = 16
    CELL_OVERFLOW = 32
    ACTIVE_OVERFLOW = 64
    CFL = 128
    FLUID_NONFINITE = 256


class _Entry(NamedTuple):
    text: str
    advice: str


#: what each bit means and what to change; overflows have no advice (the runner re-allocates)
TABLE: dict[Error, _Entry] = {
    Error.NEIGHBOR_OVERFLOW: _Entry("neighbour-list overflow", "raise scene.neighbor.capacity_multiplier"),
    Error.WALL_OVERFLOW: _Entry("wall-candidate overflow", "raise scene.neighbor.capacity_multiplier"),
    Error.CELL_OVERFLOW: _Entry("cell-list overflow", "raise scene.neighbor.capacity_multiplier"),
    Error.ACTIVE_OVERFLOW: _Entry("touching-pair buffer overflow", "raise scene.neighbor.capacity_multiplier"),
    Error.NONFINITE: _Entry("non-finite particle position or velocity",
                            "lower time.dt (velocities became non-finite; immersed: lower fluid.ib_iterations)"),
    Error.OVERLAP: _Entry("overlap above scene.max_overlap",
                          "lower time.dt or raise material.youngs_modulus (or scene.max_overlap)"),
    Error.ESCAPED: _Entry("a particle left the container", "lower time.dt (a sphere passed through a wall)"),
    Error.CFL: _Entry("fluid CFL above fluid.max_cfl x fluid.advection_substeps",
                      "lower fluid.coupling_interval or time.dt, raise fluid.advection_substeps, "
                      "or coarsen fluid.cells_per_diameter"),
    Error.FLUID_NONFINITE: _Entry("non-finite fluid velocity or pressure",
                                  "lower fluid.coupling_interval or time.dt, or fluid.ib_iterations "
                                  "(explicit coupling)"),
}

#: buffers that the runner grows and replays
OVERFLOW = Error.NEIGHBOR_OVERFLOW | Error.WALL_OVERFLOW | Error.CELL_OVERFLOW | Error.ACTIVE_OVERFLOW
#: guards that stop a run
STOP = Error.NONFINITE | Error.OVERLAP | Error.ESCAPED | Error.CFL | Error.FLUID_NONFINITE


class SimulationError(RuntimeError):
    """A run stopped by a guard; the output file holds everything before it.

    Attributes: ``code`` (the :class:`Error` bits), ``time`` [s] (None if unknown).
    """

    def __init__(self, message: str, code: int = 0, time: float | None = None):
        super().__init__(message)
        self.code = Error(int(code) & int(OVERFLOW | STOP))
        self.time = time


class OutputError(RuntimeError):
    """Writing the output failed (a full disk, a file-size limit, an I/O error); the
    file holds every chunk completed before it (its message says up to when)."""


def host_code(error) -> int:
    """The OR of the error bits of a state's ``error`` leaf, any batch shape (host call)."""
    return int(np.bitwise_or.reduce(np.asarray(error, dtype=np.int64).ravel(), initial=0))


def causes(code: int) -> list[str]:
    """One 'cause -> advice' line per guard bit set in ``code``."""
    return [f"{e.text} -> {e.advice}" for bit, e in TABLE.items() if code & bit and bit in STOP]


def message(code: int, t: float) -> str:
    """The stop message of a guard ``code`` at simulated time ``t`` [s]."""
    return f"simulation stopped at t = {t:.6f} s: " + "; ".join(causes(code))


def throw_if_stopped(error, t: float, suffix: str = "") -> None:
    """Raise :class:`SimulationError` if any guard bit is set in ``error`` (a state's leaf)."""
    code = host_code(error)
    if code & STOP:
        raise SimulationError(message(code, t) + suffix, code, t)


__all__ = ["Error", "OVERFLOW", "OutputError", "STOP", "SimulationError", "TABLE", "causes", "host_code", "message",
           "throw_if_stopped"]
