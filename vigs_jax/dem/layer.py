"""The vibrating layer's prescribed motion (LIGGGHTS ``fix move wiggle``).

y = y0 + a R(t) sin(2 pi f t); the layer translates along Y and does not spin.
"""
from __future__ import annotations

import jax.numpy as jnp


def wall_offset(phase, params):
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


def all_positions(wall_sites, pos, phase, params):
    """(N + Nw, 3) positions of free then layer spheres; ``wall_sites`` (Nw, 3) [m] at rest."""
    if wall_sites.shape[0] == 0:
        return pos
    y, _ = wall_offset(phase, params)
    w = jnp.asarray(wall_sites, pos.dtype) + jnp.array([0.0, 1.0, 0.0], pos.dtype) * y
    return jnp.concatenate([pos, w], axis=0)


def all_motion(wall_sites, state, params):
    """(N + Nw, 3) positions, velocities and angular velocities of free then layer spheres."""
    allpos = all_positions(wall_sites, state.pos, state.phase, params)
    nw = wall_sites.shape[0]
    if nw == 0:
        return allpos, state.vel, state.omega
    dt = state.pos.dtype
    _, wall_v = wall_offset(state.phase, params)
    vel = jnp.concatenate([state.vel, jnp.zeros((nw, 3), dt).at[:, 1].set(wall_v)])
    omega = jnp.concatenate([state.omega, jnp.zeros((nw, 3), dt)])
    return allpos, vel, omega
