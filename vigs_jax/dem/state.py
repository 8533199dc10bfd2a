"""The DEM state pytree and its static buffer sizes.

The DEM knows nothing of fluids: external loads (a fluid's force, buoyancy) are
passed to its step as arguments (dem/integrator.py), and a coupled model keeps
its fluid state next to this one (models/coupled.py).
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
from jax_md import dataclasses

# Columns of State.counts / the new-contact series (paper Fig. 8).
COUNT_COLUMNS = ("vibrating_wall", "particle_low", "particle_high", "side_wall", "lids")


@dataclasses.dataclass
class State:
    """DEM state (a pytree; capacities are static shapes).

    pos, vel, omega: (N, 3) free spheres [m, m/s, rad/s].
    force, torque: (N, 3) contact force [N] and torque [N m] from the last evaluation.
    phase: (3,) wall phase in cycles (f t mod 1), its Kahan compensation, and the
      time since vibration started [s] (for the optional amplitude ramp).
    step: () int32 step counter.
    nbr: jax-md NeighborList over free + layer spheres, capacity C.
    pair_shear: (C, 3) tangential history [m]; pair_roll: (C, 3) EPSD2 torque or None.
    pair_touch: (C,) bool contact flag of the previous step.
    pair_active: (K,) int32 list slots of the touching pairs (empty = C). The contact
      law runs on these K slots only: in a fluidised bed a few percent of the list's
      slots touch (41 of 1728 in the paper scene), so compacting them first is
      much cheaper than evaluating every slot.
    wall_rows: (Cw,) int32 candidate wall contacts (rows wall*N + i, see walls.py).
    wall_shear: (Cw, 3), wall_roll: (Cw, 3) or None, wall_touch: (Cw,) — the same
      for the side wall, bottom lid and top lid.
    counts: (5,) int32 new contacts since the last reset (COUNT_COLUMNS).
    error: () int32 OR of :class:`vigs_jax.errors.Error` bits.
    """

    pos: jnp.ndarray
    vel: jnp.ndarray
    omega: jnp.ndarray
    force: jnp.ndarray
    torque: jnp.ndarray
    phase: jnp.ndarray
    step: jnp.ndarray
    nbr: Any
    pair_shear: jnp.ndarray
    pair_roll: Any
    pair_touch: jnp.ndarray
    pair_active: jnp.ndarray
    wall_rows: jnp.ndarray
    wall_shear: jnp.ndarray
    wall_roll: Any
    wall_touch: jnp.ndarray
    counts: jnp.ndarray
    error: jnp.ndarray


class Capacities(NamedTuple):
    """Static buffer sizes of a state: pair-list slots, touching pairs, wall
    candidates, cell-list slots per cell (None without a cell list)."""

    pairs: int
    active: int
    walls: int
    cells: int | None


def sphere_mass(density, radius):
    """m = rho 4/3 pi r^3 [kg]."""
    return density * (4.0 / 3.0) * math.pi * radius**3
