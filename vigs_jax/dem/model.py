"""The DEM of a vibrated bed: state pytree, force evaluation and the time step.

``build(scene)`` returns a :class:`DEM` whose functions are pure and jittable:
``step(state, params)`` advances one DEM step; ``kick_drift``, ``maybe_rebuild``
and ``force_kick`` are its three parts, exposed so that a vmapped batch can hoist
the neighbour-list decision out of the vmap (one rebuild for the whole batch
instead of a select that rebuilds every step).

Integration is LIGGGHTS ``fix nve/sphere`` (velocity Verlet, I = 0.4 m r^2) with
the layer moved as ``fix move wiggle``: y = y0 + a sin(2 pi f t_{n+1}) and
v = a 2 pi f cos(...) set before the forces of step n+1 are computed.
"""
from __future__ import annotations

import dataclasses as _dc
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import dataclasses
from jax_md.partition import PartitionErrorCode as PEC

from . import neighbors as nb
from . import walls
from .contact import contact_forces, elastic_energy, material
from .geometry import wall_layer_sites

# Error bits carried in State.error (checked on the host after each chunk).
ERR_NEIGHBOR_OVERFLOW = 1
ERR_NONFINITE = 2
ERR_OVERLAP = 4
ERR_ESCAPED = 8
ERR_WALL_OVERFLOW = 16
ERR_CELL_OVERFLOW = 32
ERR_ACTIVE_OVERFLOW = 64
ERR_CFL = 128
ERR_FLUID_NONFINITE = 256
ERR_ANY_OVERFLOW = ERR_NEIGHBOR_OVERFLOW | ERR_WALL_OVERFLOW | ERR_CELL_OVERFLOW | ERR_ACTIVE_OVERFLOW
ERROR_TEXT = {
    ERR_NEIGHBOR_OVERFLOW: "neighbour-list overflow",
    ERR_WALL_OVERFLOW: "wall-candidate overflow",
    ERR_CELL_OVERFLOW: "cell-list overflow",
    ERR_ACTIVE_OVERFLOW: "touching-pair buffer overflow",
    ERR_NONFINITE: "non-finite particle position or velocity",
    ERR_OVERLAP: "overlap above scene.max_overlap",
    ERR_ESCAPED: "a particle left the container",
    ERR_CFL: "fluid CFL above fluid.max_cfl",
    ERR_FLUID_NONFINITE: "non-finite fluid velocity or pressure",
}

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
    error: () int32 OR of ERR_* bits.
    hydro: None for a dry scene; for an immersed one the fluid and coupling state
      (:class:`vigs_jax.coupling.Hydro`), whose ``force``/``torque`` act on the
      spheres as external loads held between fluid steps.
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
    hydro: Any = None


def sphere_mass(density, radius):
    return density * (4.0 / 3.0) * math.pi * radius**3


class Capacities(NamedTuple):
    """Static buffer sizes of a state: pair-list slots, touching pairs, wall
    candidates, cell-list slots per cell (None without a cell list)."""

    pairs: int
    active: int
    walls: int
    cells: int | None


@_dc.dataclass(frozen=True, eq=False)
class DEM:
    """Pure functions of one scene (see module docstring); hashed by identity."""

    scene: Any
    wall_sites: np.ndarray  # (Nw, 3) layer centres at zero displacement [m]
    spec: nb.ListSpec
    nbr_fns: Any

    @property
    def n_wall(self) -> int:
        return self.wall_sites.shape[0]

    @property
    def dtype(self):
        return jnp.dtype(self.scene.dtype)

    # ---- geometry of the moving layer -------------------------------------
    def wall_offset(self, phase, params):
        """Layer displacement [m] and velocity [m/s] at a phase (cycles).

        y = a R(t) sin(2 pi f t) with R = 1, or during ``params.ramp_time`` > 0 the
        smooth step R = tau^2 (3 - 2 tau), tau = t / ramp_time (immersed scenes:
        an impulsive start of a nearly closed layer in a sealed, liquid-filled
        container is a pressure shock, see docs/vigs.md); v = dy/dt.
        """
        arg = 2.0 * jnp.pi * phase[0]
        omega = 2.0 * jnp.pi * params.frequency
        tr = params.ramp_time
        tau = jnp.clip(phase[2] / jnp.where(tr > 0, tr, 1.0), 0.0, 1.0)
        ramping = (tr > 0) & (tau < 1.0)
        r = jnp.where(ramping, tau * tau * (3.0 - 2.0 * tau), 1.0)
        dr = jnp.where(ramping, 6.0 * tau * (1.0 - tau) / jnp.where(tr > 0, tr, 1.0), 0.0)
        a = params.amplitude
        return a * r * jnp.sin(arg), a * (r * omega * jnp.cos(arg) + dr * jnp.sin(arg))

    def all_positions(self, pos, phase, params):
        """(N + Nw, 3) positions of free then layer spheres."""
        if self.n_wall == 0:
            return pos
        y, _ = self.wall_offset(phase, params)
        w = jnp.asarray(self.wall_sites, pos.dtype) + jnp.array([0.0, 1.0, 0.0], pos.dtype) * y
        return jnp.concatenate([pos, w], axis=0)

    def all_motion(self, state: State, params):
        """(N + Nw, 3) positions, velocities and angular velocities of free then
        layer spheres (the layer translates along Y without spinning)."""
        allpos = self.all_positions(state.pos, state.phase, params)
        if self.n_wall == 0:
            return allpos, state.vel, state.omega
        dt = state.pos.dtype
        _, wall_v = self.wall_offset(state.phase, params)
        vel = jnp.concatenate([state.vel, jnp.zeros((self.n_wall, 3), dt).at[:, 1].set(wall_v)])
        omega = jnp.concatenate([state.omega, jnp.zeros((self.n_wall, 3), dt)])
        return allpos, vel, omega

    # ---- construction -------------------------------------------------------
    def init_state(self, pos, params, vel=None, omega=None) -> State:
        """A state at rest (unless vel/omega given) with freshly allocated lists (host call)."""
        dt = self.dtype
        sc = self.scene
        n = sc.n_particles
        pos = jnp.asarray(pos, dt)
        cw = walls.initial_capacity(pos, sc.radius, sc.cyl_radius, sc.cyl_height, sc.skin, sc.capacity_multiplier)
        rows, _ = walls.candidates(pos, sc.radius, sc.cyl_radius, sc.cyl_height, sc.skin, cw)
        zeros = jnp.zeros((n, 3), dt)
        phase = jnp.zeros((3,), dt)
        nbr = self.nbr_fns.allocate(nb.to_box(self.spec, self.all_positions(pos, phase, params)))
        nbr = _with_capacity(nbr, nbr.idx.shape[1], nbr.cell_list_capacity, self.spec.n_total)
        cap = nbr.idx.shape[1]
        # touching pairs: twice what touches now, and at least half the list (a bed
        # that settles or is compressed by the layer touches in ~half its slots)
        k = quantize(max(int(self._touching_now(pos, nbr, params) * 2 * sc.capacity_multiplier), cap // 2))
        roll = self.scene.rolling_model == "epsd2"
        state = State(
            pos=pos, vel=zeros if vel is None else jnp.asarray(vel, dt),
            omega=zeros if omega is None else jnp.asarray(omega, dt),
            force=zeros, torque=zeros, phase=phase, step=jnp.zeros((), jnp.int32), nbr=nbr,
            pair_shear=jnp.zeros((cap, 3), dt), pair_roll=jnp.zeros((cap, 3), dt) if roll else None,
            pair_touch=jnp.zeros((cap,), bool), pair_active=jnp.full((k,), cap, jnp.int32),
            wall_rows=rows, wall_shear=jnp.zeros((cw, 3), dt),
            wall_roll=jnp.zeros((cw, 3), dt) if roll else None,
            wall_touch=jnp.zeros((cw,), bool), counts=jnp.zeros((5,), jnp.int32),
            error=jnp.zeros((), jnp.int32))
        # Forces of the initial configuration, without counting them as new contacts.
        state = self.evaluate(state, params)
        return state.set(counts=jnp.zeros((5,), jnp.int32))

    def capacities(self, state: State) -> Capacities:
        return Capacities(state.nbr.idx.shape[-1], state.pair_active.shape[-1], state.wall_rows.shape[-1],
                          state.nbr.cell_list_capacity)

    def reallocate(self, state: State, params, factor: float = 1.5, which: int = ERR_ANY_OVERFLOW) -> State:
        """A copy of ``state`` whose overflowed buffers are ``factor`` x larger (host call).

        ``which``: ERR_*_OVERFLOW bits naming what overflowed (pair list, touching
        pairs, wall candidates, cell list); the others keep their size. Used by the
        driver after an overflow; the history is carried over by partner identity.
        """
        return self.resize(state, params, grown(self.capacities(state), which, factor))

    def cell_occupancy(self, state: State, params) -> int:
        """Most spheres in one cell of the cell list now (host call)."""
        if state.nbr.cell_size is None:
            return 0
        pos = np.asarray(nb.to_box(self.spec, self.all_positions(state.pos, state.phase, params)))
        _, counts = np.unique(np.floor(pos / state.nbr.cell_size).astype(np.int64), axis=0, return_counts=True)
        return int(counts.max())

    def occupancy(self, state: State, params) -> Capacities:
        """What the buffers hold now (host call): pairs in the list at the last
        rebuild, touching pairs, wall candidates, most spheres in one cell."""
        return Capacities(int(np.sum(np.asarray(state.nbr.idx[0]) < self.spec.n_total)),
                          int(np.sum(np.asarray(state.pair_touch))),
                          int(np.sum(np.asarray(state.wall_rows) < 3 * self.scene.n_particles)),
                          self.cell_occupancy(state, params))

    def _touching_now(self, pos, nbr, params) -> int:
        allpos = np.asarray(self.all_positions(jnp.asarray(pos), jnp.zeros((3,), pos.dtype), params))
        i, j = np.asarray(nbr.idx)
        ok = i < self.spec.n_total
        d = np.linalg.norm(allpos[i[ok]] - allpos[j[ok]], axis=-1)
        return int(np.sum(d < 2 * self.scene.radius))

    def resize(self, state: State, params, caps: Capacities) -> State:
        """Rebuild the lists now with capacities ``caps`` (each at least what the
        current positions need x capacity_multiplier; cells None = what they need),
        rounded up by :func:`quantize` so that a run reuses few compiled shapes.
        History carried over by partner identity."""
        sc = self.scene
        allpos = nb.to_box(self.spec, self.all_positions(state.pos, state.phase, params))
        new = self.nbr_fns.allocate(allpos)
        cells = new.cell_list_capacity
        if cells is not None:
            cells = max(cells, caps.cells or 0)
        new = _with_capacity(new, max(caps.pairs, new.idx.shape[1]), cells, self.spec.n_total)
        cap = new.idx.shape[1]
        hist = nb.remap_history(state.nbr.idx, new.idx, self.spec.n_total, self._pair_history(state))
        state = self._with_pair_history(state.set(nbr=new), hist)
        k = quantize(max(caps.active, int(np.sum(np.asarray(hist[2])) * sc.capacity_multiplier)))
        state = state.set(pair_active=jnp.full((k,), cap, jnp.int32))
        cw = max(caps.walls, walls.initial_capacity(state.pos, sc.radius, sc.cyl_radius, sc.cyl_height,
                                                    sc.skin, sc.capacity_multiplier))
        state = self._rebuild_walls(state, quantize(cw))
        return state.set(error=state.error & ~ERR_ANY_OVERFLOW)

    def _rebuild_walls(self, state: State, capacity: int) -> State:
        """New wall candidates (``capacity`` rows), history carried over by row identity."""
        sc = self.scene
        rows, over = walls.candidates(state.pos, sc.radius, sc.cyl_radius, sc.cyl_height, sc.skin, capacity)
        n3 = 3 * sc.n_particles
        as_pairs = lambda r: jnp.stack([jnp.where(r < n3, 0, n3), r])  # noqa: E731  (keys = rows)
        hist = nb.remap_history(as_pairs(state.wall_rows), as_pairs(rows), n3,
                                (state.wall_shear, state.wall_roll, state.wall_touch))
        err = state.error | jnp.where(over, ERR_WALL_OVERFLOW, 0)
        return state.set(wall_rows=rows, wall_shear=hist[0], wall_roll=hist[1], wall_touch=hist[2],
                         error=err.astype(jnp.int32))

    # ---- the step -------------------------------------------------------------
    def kick_drift(self, state: State, params) -> State:
        """First half-kick and drift; the layer phase advances to t_{n+1}."""
        dt = params.dt
        m = sphere_mass(params.density, self.scene.radius)
        inertia = 0.4 * m * self.scene.radius**2
        force, torque = self.loads(state, params)
        vel = state.vel + 0.5 * dt * (force / m + params.gravity)
        omega = state.omega + 0.5 * dt * torque / inertia
        pos = state.pos + dt * vel
        # Kahan-compensated phase keeps sin(2 pi f t) accurate in float32 over 1e6+ steps.
        y = params.frequency * dt - state.phase[1]
        t = state.phase[0] + y
        comp = (t - state.phase[0]) - y
        t_wrapped = t - jnp.floor(t)
        phase = jnp.stack([t_wrapped, comp, state.phase[2] + dt])
        return state.set(pos=pos, vel=vel, omega=omega, phase=phase, step=state.step + 1)

    def needs_rebuild(self, state: State, params) -> jnp.ndarray:
        return nb.needs_rebuild(self.spec, state.nbr, self.all_positions(state.pos, state.phase, params))

    def rebuild(self, state: State, params) -> State:
        """Rebuild the pair list (jax-md's own skin/2 test always agrees when
        :meth:`needs_rebuild` is true) and the wall candidates, carrying the history."""
        allpos = self.all_positions(state.pos, state.phase, params)
        new = self.nbr_fns.update(nb.to_box(self.spec, allpos), state.nbr)
        hist = nb.remap_history(state.nbr.idx, new.idx, self.spec.n_total, self._pair_history(state))
        state = self._with_pair_history(state.set(nbr=new), hist)
        return self._rebuild_walls(state, state.wall_rows.shape[0])

    def maybe_rebuild(self, state: State, params) -> State:
        return jax.lax.cond(self.needs_rebuild(state, params), lambda s: self.rebuild(s, params),
                            lambda s: s, state)

    def force_kick(self, state: State, params) -> State:
        """Forces at t_{n+1} and the second half-kick."""
        state = self.evaluate(state, params)
        dt = params.dt
        m = sphere_mass(params.density, self.scene.radius)
        inertia = 0.4 * m * self.scene.radius**2
        force, torque = self.loads(state, params)
        vel = state.vel + 0.5 * dt * (force / m + params.gravity)
        omega = state.omega + 0.5 * dt * torque / inertia
        bad = ~(jnp.all(jnp.isfinite(state.pos)) & jnp.all(jnp.isfinite(vel)))
        return state.set(vel=vel, omega=omega, error=state.error | jnp.where(bad, ERR_NONFINITE, 0))

    def loads(self, state: State, params):
        """Total force [N] and torque [N m] on the free spheres: contacts (plus the
        held fluid force and buoyancy in an immersed scene, see coupling.py)."""
        return state.force, state.torque

    def couple(self, state: State, params) -> State:
        """After-step hook: the fluid step of an immersed scene (dry: nothing)."""
        return state

    def couple_batched(self, state: State, params) -> State:
        """:meth:`couple` for a vmapped batch (members share the step count)."""
        return state

    def snapshot_extras(self, state: State, params) -> dict:
        """Per-particle arrays recorded with each snapshot beyond the DEM's (dry: none)."""
        return {}

    def series_extras(self, state: State, params) -> dict:
        """Scalars recorded with each series point beyond the DEM's (dry: none)."""
        return {}

    def step(self, state: State, params) -> State:
        """One DEM step (pure; jit, vmap and grad apply)."""
        return self.couple(self.dem_step(state, params), params)

    def dem_step(self, state: State, params) -> State:
        """:meth:`step` without the after-step coupling hook."""
        state = self.kick_drift(state, params)
        state = self.maybe_rebuild(state, params)
        return self.force_kick(state, params)

    def advance_steps(self, state: State, params, k: int) -> State:
        """``k`` (static) calls of :meth:`step` (the driver's inner loop; an immersed
        scene overrides it to test the coupling once per block, not per step)."""
        return jax.lax.fori_loop(0, k, lambda _, s: self.step(s, params), state)

    # ---- forces ---------------------------------------------------------------
    def evaluate(self, state: State, params) -> State:
        """Contact forces/torques at the state's positions; updates histories and counts."""
        sc = self.scene
        n, ntot = sc.n_particles, self.spec.n_total
        dtp = state.pos.dtype
        rad = jnp.asarray(sc.radius, dtp)
        m = sphere_mass(params.density, sc.radius)
        mat = material(params.youngs_modulus, params.poisson_ratio, params.restitution,
                       params.friction, params.rolling_friction)
        kw = dict(rolling_model=sc.rolling_model, limit_force=sc.limit_force,
                  tangential_damping=sc.tangential_damping)

        # Sphere-sphere and sphere-layer pairs from the list.
        allpos, allvel, allomega = self.all_motion(state, params)
        idx, shear, roll = state.nbr.idx, state.pair_shear, state.pair_roll
        cap0 = idx.shape[1]
        if cap0 == 0:  # a lone sphere has an empty list: use one empty slot (static)
            idx = jnp.full((2, 1), ntot, idx.dtype)
            shear = jnp.zeros((1, 3), dtp)
            roll = None if roll is None else jnp.zeros((1, 3), dtp)
        i, j = idx[0], idx[1]
        cap = i.shape[0]
        valid = i < ntot
        ii, jj = jnp.where(valid, i, 0), jnp.where(valid, j, 0)
        dr = allpos[ii] - allpos[jj]
        r2 = jnp.sum(dr * dr, axis=-1)
        ok = valid & (r2 > 0)
        delta = jnp.where(ok, 2.0 * rad - jnp.sqrt(jnp.where(ok, r2, 1.0)), -1.0)
        touch = delta > 0
        # Compact the touching slots (K of C) and run the contact law on those only.
        k = state.pair_active.shape[0]
        (act,) = jnp.nonzero(touch, size=k, fill_value=cap)
        act = act.astype(jnp.int32)
        on = act < cap
        sl = jnp.where(on, act, 0)
        ai, aj = ii[sl], jj[sl]
        a_dr = dr[sl]
        a_r = jnp.sqrt(jnp.where(on, r2[sl], 1.0))
        a_delta = jnp.where(on, delta[sl], -1.0)
        ones = jnp.ones_like(a_delta)
        out = contact_forces(a_delta, a_dr / a_r[:, None], allvel[ai], allvel[aj], allomega[ai], allomega[aj],
                             rad * ones, rad * ones, 0.5 * rad * ones, 0.5 * m * ones, False,
                             shear[sl], None if roll is None else roll[sl], mat, params.dt, **kw)
        seg = jnp.where(on, ai, ntot)
        segj = jnp.where(on, aj, ntot)
        f_all = jnp.zeros((ntot + 1, 3), dtp).at[seg].add(out.force_i).at[segj].add(-out.force_i)
        t_all = jnp.zeros((ntot + 1, 3), dtp).at[seg].add(out.torque_i).at[segj].add(out.torque_j)
        force, torque = f_all[:n], t_all[:n]
        scatter = lambda a: jnp.zeros((cap0,) + a.shape[1:], a.dtype).at[act].set(a, mode="drop")  # noqa: E731
        pair_shear = scatter(out.shear)
        pair_roll = None if out.roll is None else scatter(out.roll)
        active_over = jnp.sum(touch) > k

        # Side wall, bottom lid, top lid: the candidate rows only.
        w_delta, w_en, w_i, w_id = walls.geometry(state.pos, state.wall_rows, rad, sc.cyl_radius, sc.cyl_height)
        cw = w_delta.shape[0]
        w1 = jnp.ones_like(w_delta)
        vel_pad = jnp.concatenate([state.vel, jnp.zeros((1, 3), dtp)])
        om_pad = jnp.concatenate([state.omega, jnp.zeros((1, 3), dtp)])
        wout = contact_forces(w_delta, w_en, vel_pad[w_i], jnp.zeros((cw, 3), dtp), om_pad[w_i],
                              jnp.zeros((cw, 3), dtp), rad * w1, rad * w1, rad * w1, m * w1, True,
                              state.wall_shear, state.wall_roll, mat, params.dt, **kw)
        force = force + jnp.zeros((n + 1, 3), dtp).at[w_i].add(wout.force_i)[:n]
        torque = torque + jnp.zeros((n + 1, 3), dtp).at[w_i].add(wout.torque_i)[:n]
        x, y, z = state.pos[:, 0], state.pos[:, 1], state.pos[:, 2]
        rxz2 = x * x + z * z

        # New contacts (paper Fig. 8) and guards.
        new_pair = touch & ~state.pair_touch
        to_layer = j >= n
        y_mid = 0.5 * (allpos[ii, 1] + allpos[jj, 1])
        low = y_mid <= sc.count_split_height
        new_wall = wout.touching & ~state.wall_touch
        counts = state.counts + jnp.stack([
            jnp.sum(new_pair & to_layer), jnp.sum(new_pair & ~to_layer & low),
            jnp.sum(new_pair & ~to_layer & ~low), jnp.sum(new_wall & (w_id == walls.SIDE)),
            jnp.sum(new_wall & (w_id != walls.SIDE))]).astype(jnp.int32)
        max_delta = jnp.maximum(jnp.max(delta, initial=0.0), jnp.max(w_delta, initial=0.0))
        escaped = jnp.any((rxz2 > sc.cyl_radius**2) | (y < 0) | (y > sc.cyl_height))
        err = state.error
        code = state.nbr.error.code
        err = err | jnp.where(code & PEC.NEIGHBOR_LIST_OVERFLOW, ERR_NEIGHBOR_OVERFLOW, 0)
        err = err | jnp.where(code & PEC.CELL_LIST_OVERFLOW, ERR_CELL_OVERFLOW, 0)
        err = err | jnp.where(max_delta > sc.max_overlap * 2 * sc.radius, ERR_OVERLAP, 0)
        err = err | jnp.where(escaped, ERR_ESCAPED, 0)
        err = err | jnp.where(active_over, ERR_ACTIVE_OVERFLOW, 0)
        return state.set(force=force, torque=torque, pair_shear=pair_shear, pair_roll=pair_roll,
                         pair_touch=touch[:cap0], pair_active=act, wall_shear=wout.shear, wall_roll=wout.roll,
                         wall_touch=wout.touching, counts=counts, error=err.astype(jnp.int32))

    # ---- observables ----------------------------------------------------------
    def kinetic_energy(self, state: State, params):
        """E_TK = sum 0.5 m |v|^2 over free spheres [J] (the paper's Eq. 17-18)."""
        return 0.5 * sphere_mass(params.density, self.scene.radius) * jnp.sum(state.vel**2)

    def rotational_energy(self, state: State, params):
        m = sphere_mass(params.density, self.scene.radius)
        return 0.5 * 0.4 * m * self.scene.radius**2 * jnp.sum(state.omega**2)

    def potential_energy(self, state: State, params):
        """Gravitational (zero at y = 0) plus Hertz elastic energy of all contacts [J]."""
        sc = self.scene
        m = sphere_mass(params.density, sc.radius)
        mat = material(params.youngs_modulus, params.poisson_ratio, params.restitution,
                       params.friction, params.rolling_friction)
        grav = -m * jnp.sum(state.pos @ params.gravity)
        allpos = self.all_positions(state.pos, state.phase, params)
        i, j = state.nbr.idx
        valid = i < self.spec.n_total
        dr = allpos[jnp.where(valid, i, 0)] - allpos[jnp.where(valid, j, 0)]
        delta = jnp.where(valid, 2 * sc.radius - jnp.sqrt(jnp.sum(dr * dr, -1) + 1e-300), -1.0)
        e_pair = jnp.sum(elastic_energy(delta, 0.5 * sc.radius, mat.y_eff))
        w_delta = walls.gaps(state.pos, sc.radius, sc.cyl_radius, sc.cyl_height)
        return grav + e_pair + jnp.sum(elastic_energy(w_delta, sc.radius, mat.y_eff))

    # ---- helpers --------------------------------------------------------------
    def _pair_history(self, state: State):
        return (state.pair_shear, state.pair_roll, state.pair_touch)

    def _with_pair_history(self, state: State, hist) -> State:
        return state.set(pair_shear=hist[0], pair_roll=hist[1], pair_touch=hist[2])


def _round_up(n: int, k: int) -> int:
    return int(-(-n // k) * k)


def quantize(n: int) -> int:
    """Smallest buffer size >= n among 64 * 2^(k/2) (rounded to 64): few distinct
    shapes, hence few recompiles, at most ~41 % slack."""
    size = 64
    k = 0
    while size < n:
        k += 1
        size = _round_up(int(64 * 2 ** (k / 2)), 64)
    return size


def _with_capacity(nbr, pairs: int, cells, n_total: int):
    """``nbr`` padded with empty slots to ``quantize(pairs)``, but not past
    jax-md's limit of N (N - 1) / 2 pairs; cell list ``cells``."""
    cap = min(quantize(max(pairs, 1)), n_total * (n_total - 1) // 2)
    pad = jnp.full((2, cap - nbr.idx.shape[1]), n_total, nbr.idx.dtype)
    return _dc.replace(nbr, idx=jnp.concatenate([nbr.idx, pad], axis=1), max_occupancy=cap,
                       cell_list_capacity=cells)


def grown(caps: Capacities, which: int, factor: float = 1.5) -> Capacities:
    """``caps`` with the buffers named by the ERR_*_OVERFLOW bits in ``which`` grown."""
    g = lambda n, bit: n if n is None or not which & bit else int(math.ceil(n * factor))  # noqa: E731
    return Capacities(g(caps.pairs, ERR_NEIGHBOR_OVERFLOW), g(caps.active, ERR_ACTIVE_OVERFLOW),
                      g(caps.walls, ERR_WALL_OVERFLOW), g(caps.cells, ERR_CELL_OVERFLOW))


def build(scene) -> DEM:
    """Static setup of a scene: layer lattice, list geometry and jax-md list functions.

    An immersed scene (``scene.fluid`` set) gets the coupled model of coupling.py."""
    if scene.wall_layer:
        xz = wall_layer_sites(scene.cyl_radius, scene.diameter)
        sites = np.stack([xz[:, 0], np.full(len(xz), scene.wall_height), xz[:, 1]], axis=1)
    else:
        sites = np.zeros((0, 3))
    spec = nb.list_spec(scene, len(sites))
    kw = dict(scene=scene, wall_sites=sites, spec=spec, nbr_fns=nb.make_neighbor_fns(spec, scene.capacity_multiplier))
    if scene.fluid is not None:
        from ..coupling import Immersed

        return Immersed.create(**kw)
    return DEM(**kw)
