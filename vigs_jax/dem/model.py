"""The dry DEM of a vibrated bed behind the model protocol (models/protocol.py).

``build(scene)`` returns a :class:`DEMModel`: static geometry (the layer's
lattice, the list spec, jax-md's list functions) plus thin methods over the pure
functions that do the work, each in its own module:

  state.py       the State pytree, Capacities
  layer.py       the layer's prescribed motion (fix move wiggle)
  forces.py      pair and wall contacts, new-contact counters, guards
  lists.py       the skin test and the list rebuilds (traced)
  integrator.py  velocity Verlet with external loads (fix nve/sphere)
  sizing.py      host-side buffer sizing (allocate, re-allocate, shrink)

Models compare and hash by their scene, so ``jax.jit`` with the model as a static
argument owns compilation caching: two builds of one scene share compiled code.
"""
from __future__ import annotations

import dataclasses as _dc
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import OVERFLOW
from . import forces, integrator, lists, sizing
from . import neighbors as nb
from .geometry import wall_layer_sites
from .layer import all_motion, all_positions, wall_offset
from .state import COUNT_COLUMNS, Capacities, State, sphere_mass  # noqa: F401  (re-exported)


@_dc.dataclass(frozen=True, eq=False)
class DEMModel:
    """Pure functions of one dry scene; equal (and hashed) by ``scene``."""

    scene: Any
    wall_sites: np.ndarray  # (Nw, 3) layer centres at zero displacement [m]
    spec: nb.ListSpec
    nbr_fns: Any
    _canonical: dict = _dc.field(default_factory=dict, repr=False)  # one jax-md cell-list fn per model

    def __eq__(self, other):
        return type(other) is type(self) and other.scene == self.scene

    def __hash__(self):
        return hash((type(self).__name__, self.scene))

    @property
    def bounded(self) -> bool:
        """Whether a single scene's step tests only the used prefix of its pair list
        (the backend's choice, ``_platform.choices().bounded_pairs``; forces.py)."""
        from .._platform import choices

        return choices().bounded_pairs

    @property
    def n_wall(self) -> int:
        return self.wall_sites.shape[0]

    @property
    def dtype(self):
        return jnp.dtype(self.scene.dtype)

    # ---- protocol: state ------------------------------------------------------------
    def init_state(self, pos, params, vel=None, omega=None) -> State:
        """A state at ``pos`` (N, 3) [m] with freshly sized buffers (host call)."""
        return self.canonical(sizing.allocate(self, pos, params, vel, omega))

    @property
    def dry_model(self) -> "DEMModel":
        """The model a bed settles with before it starts (itself)."""
        return self

    def from_dry(self, state: State, params) -> State:
        """The starting state of this model from a settled dry one (itself)."""
        return state

    def particles(self, state) -> State:
        """The DEM part of a state (the state itself for a dry model)."""
        return state

    def with_particles(self, state, dem_state: State):
        return dem_state

    # ---- protocol: stepping ----------------------------------------------------------
    def step(self, state: State, params, loads=None) -> State:
        """One DEM step (pure; jit, vmap and grad apply); ``loads``: see integrator.py."""
        state = integrator.kick_drift(self, state, params, loads)
        state = lists.maybe_rebuild(self, state, params, self.bounded)
        return integrator.force_kick(self, state, params, loads, bounded=self.bounded)

    def advance(self, state: State, params, k: int, loads=None) -> State:
        """``k`` (static or traced) steps."""
        return jax.lax.fori_loop(0, k, lambda _, s: self.step(s, params, loads), state)

    def step_batched(self, state: State, params, loads=None) -> State:
        """One step of a vmapped batch (leading axis B on state, params and loads).

        A vmapped ``cond`` is a select: every member would rebuild its list whenever
        one needs it. The skin test is hoisted out of the vmap, and then (the backend's
        choice, ``_platform.choices().batched_rebuild``) on CPU only the members that
        need it rebuild, one after another; on a GPU every member rebuilds at once,
        vmapped, when any needs it (a rebuild of a list that is still exact changes
        no contact: history is carried by partner identity)."""
        from .._platform import choices

        axes = None if loads is None else 0
        s = jax.vmap(integrator.kick_drift, in_axes=(None, 0, 0, axes))(self, state, params, loads)
        flags = jax.vmap(lists.needs_rebuild, in_axes=(None, 0, 0))(self, s, params)
        if choices().batched_rebuild == "all":
            every = lambda sb: jax.vmap(lists.rebuild, in_axes=(None, 0, 0))(self, sb, params)  # noqa: E731
            s = jax.lax.cond(jnp.any(flags), every, lambda x: x, s)
            return jax.vmap(integrator.force_kick, in_axes=(None, 0, 0, axes))(self, s, params, loads)

        def rebuild_members(sb):
            def body(b, sb):
                take = lambda x: jax.lax.dynamic_index_in_dim(x, b, keepdims=False)  # noqa: E731
                sm, pm = jax.tree_util.tree_map(take, sb), jax.tree_util.tree_map(take, params)
                sm = jax.lax.cond(flags[b], lambda x: lists.rebuild(self, x, pm, self.bounded), lambda x: x, sm)
                return jax.tree_util.tree_map(lambda x, y: x.at[b].set(y), sb, sm)
            return jax.lax.fori_loop(0, flags.shape[0], body, sb)

        s = jax.lax.cond(jnp.any(flags), rebuild_members, lambda x: x, s)
        return jax.vmap(integrator.force_kick, in_axes=(None, 0, 0, axes))(self, s, params, loads)

    def advance_batched(self, state: State, params, k: int, loads=None) -> State:
        return jax.lax.fori_loop(0, k, lambda _, s: self.step_batched(s, params, loads), state)

    def evaluate(self, state: State, params) -> State:
        """Contact forces at the state's positions (forces.evaluate)."""
        return forces.evaluate(self, state, params)

    # ---- protocol: observables and outputs ---------------------------------------------
    def kinetic_energy(self, state, params):
        """E_TK = sum 0.5 m |v|^2 over free spheres [J] (the paper's Eq. 17-18)."""
        s = self.particles(state)
        return 0.5 * sphere_mass(params.density, self.scene.radius) * jnp.sum(s.vel**2)

    def rotational_energy(self, state, params):
        """sum 0.5 I |omega|^2 [J]."""
        s = self.particles(state)
        m = sphere_mass(params.density, self.scene.radius)
        return 0.5 * 0.4 * m * self.scene.radius**2 * jnp.sum(s.omega**2)

    def potential_energy(self, state, params):
        """Gravitational (zero at y = 0) plus Hertz elastic energy [J]."""
        return forces.potential_energy(self, self.particles(state), params)

    def snapshot(self, state, params) -> dict:
        """Per-snapshot arrays: pos, vel, omega, force (N, 3) and the layer's wall_y ()."""
        s = self.particles(state)
        return {"pos": s.pos, "vel": s.vel, "omega": s.omega, "force": s.force,
                "wall_y": wall_offset(s.phase, params)[0]}

    def series(self, state, params) -> dict:
        """Per-series-point scalars: ke, ke_rot [J] and the (5,) new-contact counts."""
        s = self.particles(state)
        return {"ke": self.kinetic_energy(state, params), "ke_rot": self.rotational_energy(state, params),
                "counts": s.counts}

    def outputs(self) -> dict:
        """The quantities this model writes, by their names in the output schema
        (outputs/schema.py holds each one's unit, shape and description)."""
        from ..outputs.schema import DRY_PARTICLES, DRY_SERIES

        return {"particles": DRY_PARTICLES, "series": DRY_SERIES, "fields": ()}

    def reset_counts(self, state):
        s = self.particles(state)
        return self.with_particles(state, s.set(counts=jnp.zeros_like(s.counts)))

    def fields(self, state, params) -> dict:
        """Grid fields for output (none for a dry model)."""
        return {}

    def error(self, state):
        return self.particles(state).error

    # ---- layer geometry ---------------------------------------------------------------
    def wall_offset(self, phase, params):
        return wall_offset(phase, params)

    def all_positions(self, pos, phase, params):
        return all_positions(self.wall_sites, pos, phase, params)

    def all_motion(self, state: State, params):
        return all_motion(self.wall_sites, state, params)

    # ---- host-side sizing (sizing.py) ------------------------------------------------------
    def canonical(self, state):
        """``state`` with its list's jax-md functions replaced by this model's own.

        Each jax-md allocation makes new (equivalent) cell-list function objects,
        which are static pytree fields: without this, every re-allocation would
        change the state's tree structure and retrace and recompile the chunk."""
        def fix(s):
            nbr = s.nbr
            fns = self._canonical.setdefault("fns", (nbr.cell_list_fn, nbr.update_fn))
            return s.set(nbr=_dc.replace(nbr, cell_list_fn=fns[0], update_fn=fns[1]))
        return self.with_particles(state, fix(self.particles(state)))

    def capacities(self, state) -> Capacities:
        return sizing.capacities(self.particles(state))

    def occupancy(self, state, params) -> Capacities:
        return sizing.occupancy(self, self.particles(state), params)

    def resize(self, state, params, caps: Capacities):
        s = sizing.resize(self, self.particles(state), params, caps)
        return self.canonical(self.with_particles(state, s))

    def reallocate(self, state, params, which: int = int(OVERFLOW), factor: float = 2.0):
        """Grow the overflowed buffers (``which`` bits) ``factor`` x, history carried over."""
        return self.resize(state, params, sizing.grown(self.capacities(state), which, factor))

    def fit(self, state, params, remaining_steps=None):
        """Shrink buffers far larger than the bed needs now, if the steps left pay for it (sizing.fit)."""
        return self.canonical(self.with_particles(
            state, sizing.fit(self, self.particles(state), params, remaining_steps=remaining_steps)))

    def stack(self, states):
        """A batch (leading axis) of single-scene states of equal capacities."""
        return sizing.stack([self.canonical(s) for s in states])

    def reallocate_batch(self, state, params, which: int):
        members = [self.canonical(s) for s in sizing.members(state)]
        pm = sizing.members(params, len(members))
        target = sizing.grown(self.capacities(state), which)
        resized = [self.resize(s, p, target) for s, p in zip(members, pm)]
        caps = [self.capacities(g) for g in resized]
        target = Capacities(*(None if c[0] is None else max(c) for c in zip(*caps)))
        return self.stack([g if c == target else self.resize(s, p, target)
                           for g, c, s, p in zip(resized, caps, members, pm)])


@functools.lru_cache(maxsize=32)
def _statics(scene):
    """Layer lattice, list spec and jax-md list functions of a scene: pure functions of
    it, made once so that every build of a scene shares them (and its compiled code)."""
    if scene.wall_layer:
        xz = wall_layer_sites(scene.cyl_radius, scene.diameter)
        sites = np.stack([xz[:, 0], np.full(len(xz), scene.wall_height), xz[:, 1]], axis=1)
    else:
        sites = np.zeros((0, 3))
    spec = nb.list_spec(scene, len(sites))
    return sites, spec, nb.make_neighbor_fns(spec, scene.capacity_multiplier), {}


def build(scene) -> DEMModel:
    """The dry DEM model of ``scene`` (its fluid section, if any, is ignored here;
    ``vigs_jax.build`` composes the fluid)."""
    sites, spec, fns, canon = _statics(scene)
    return DEMModel(scene=scene, wall_sites=sites, spec=spec, nbr_fns=fns, _canonical=canon)
