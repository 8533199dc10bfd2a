"""Shared test utilities: tiny scenes and cached compiled trajectories."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from vigs_jax import config
from vigs_jax.models import build


def tiny_config(**over):
    """A config dict for a tiny scene in a small container, no layer, float64."""
    base = {
        "scene": {"particles": {"count": 1, "diameter": 0.01},
                  "container": {"radius": 0.05, "height": 0.1},
                  "wall": {"enabled": False}, "rolling_model": "cdt"},
        "material": {"restitution": 0.95, "friction": 0.5, "rolling_friction": 0.0},
        "vibration": {"amplitude": 0.0, "frequency": 0.0},
        "time": {"dt": 1.0e-6, "duration": 0.0},
        "precision": "float64",
    }
    return config.deep_update(base, over)


@functools.lru_cache(maxsize=None)
def dem_for(scene):
    return build(scene)


def setup(cfg_dict, pos, vel=None, omega=None, capacity_factor=None, **param_over):
    cfg = config.from_dict(cfg_dict)
    dem = dem_for(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    params = params.replace(**{k: jnp.asarray(v, params.dt.dtype) for k, v in param_over.items()})
    state = dem.init_state(np.asarray(pos, float), params, vel=vel, omega=omega)
    if capacity_factor:
        state = dem.reallocate(state, params, factor=capacity_factor)
    return cfg, dem, params, state


@functools.lru_cache(maxsize=None)
def _traj_fn(dem, n_rec, every, observe):
    def run(state, params):
        def body(s, _):
            s = jax.lax.fori_loop(0, every, lambda _, x: dem.step(x, params), s)
            return s, observe(dem, s, params)
        return jax.lax.scan(body, state, None, length=n_rec)
    return jax.jit(run)


def trajectory(dem, state, params, n_rec, every=1, observe=None):
    """Run n_rec * every steps; returns (final state, observations stacked over records)."""
    observe = observe or _basic
    final, obs = _traj_fn(dem, n_rec, every, observe)(state, params)
    err = int(np.max(np.asarray(final.error)))
    assert err == 0, f"trajectory raised error bits {err} (1 = list overflow: raise capacity_factor)"
    return final, obs


def _basic(dem, s, p):
    return {"pos": s.pos, "vel": s.vel, "omega": s.omega, "force": s.force, "torque": s.torque}
