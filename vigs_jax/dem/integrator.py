"""Velocity Verlet as LIGGGHTS ``fix nve/sphere`` (I = 0.4 m r^2), with external loads.

One DEM step: ``kick_drift`` (first half-kick, drift, the layer's phase to
t_{n+1}), the neighbour-list check, then ``force_kick`` (contact forces at
t_{n+1} and the second half-kick). ``loads`` is None or a tuple of
(force, torque) pairs, force (N, 3) or (3,) [N], torque (N, 3) [N m] or None:
loads held over the step (a fluid's stress force, buoyancy), added to the
contact force in the order given; the DEM does not know where they come from.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..errors import Error
from . import forces
from .state import State, sphere_mass


def half_kick(dem, state: State, params, loads=None):
    """(vel, omega) after half a step of the current contact forces plus ``loads``."""
    dt = params.dt
    m = sphere_mass(params.density, dem.scene.radius)
    inertia = 0.4 * m * dem.scene.radius**2
    force, torque = state.force, state.torque
    for lf, lt in loads or ():
        force = force + lf
        torque = torque if lt is None else torque + lt
    # the order of operations of the pre-redesign code, so that results stay identical;
    # on flat views: XLA's CPU fusion emitter runs an elementwise op on (N, 3) arrays
    # element by element, flat ones vectorised (kick + drift 14 -> 2.7 us on 800 spheres)
    n = force.shape[0]
    flat = lambda a: a.reshape(-1)  # noqa: E731
    g = jnp.broadcast_to(params.gravity, force.shape)
    vel = flat(state.vel) + 0.5 * dt * (flat(force) / m + flat(g))
    omega = flat(state.omega) + 0.5 * dt * flat(torque) / inertia
    return vel.reshape(n, 3), omega.reshape(n, 3)


def kick_drift(dem, state: State, params, loads=None) -> State:
    """First half-kick and drift; the layer phase advances to t_{n+1}."""
    dt = params.dt
    vel, omega = half_kick(dem, state, params, loads)
    pos = (state.pos.reshape(-1) + dt * vel.reshape(-1)).reshape(vel.shape)
    # Kahan-compensated phase keeps sin(2 pi f t) accurate in float32 over 1e6+ steps.
    y = params.frequency * dt - state.phase[1]
    t = state.phase[0] + y
    comp = (t - state.phase[0]) - y
    t_wrapped = t - jnp.floor(t)
    phase = jnp.stack([t_wrapped, comp, state.phase[2] + dt])
    return state.set(pos=pos, vel=vel, omega=omega, phase=phase, step=state.step + 1)


def force_kick(dem, state: State, params, loads=None, bounded: bool = False) -> State:
    """Forces at t_{n+1} and the second half-kick; flags non-finite motion (``bounded``:
    forces.evaluate)."""
    state = forces.evaluate(dem, state, params, bounded)
    vel, omega = half_kick(dem, state, params, loads)
    bad = ~(jnp.all(jnp.isfinite(state.pos)) & jnp.all(jnp.isfinite(vel)))
    return state.set(vel=vel, omega=omega, error=state.error | jnp.where(bad, int(Error.NONFINITE), 0))
