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


# The small bed of the run, CLI and immersed tests: 30 spheres on a layer, float64, two
# vibration periods (0.04 s); settles in a few chunks.
TINY_BED = {
    "scene": {"particles": {"count": 30}, "container": {"radius": 0.025, "height": 0.1},
              "wall": {"enabled": True, "height": 0.02}},
    "vibration": {"amplitude": 0.004, "frequency": 50.0},
    "time": {"dt": 1e-5, "duration": 0.04},                    # two vibration periods
    "output": {"snapshot_rate": 400.0, "series_interval": 2.5e-4, "chunk_snapshots": 4},
    "initial": {"fill_fraction": 0.3, "settle_max_time": 0.05, "settle_ke": 1.0},
    "precision": "float64",
}
