"""Initial packing: seeded random insertion above the layer, then settling at rest.

The layer is held still (amplitude 0) while the spheres fall and settle; the bed
is settled when E_TK / N drops below ``initial.settle_ke``. Vibration then starts
at t = 0 with the layer at its mean height (phase 0). A settled packing can be
saved (``vigs pack``) and reused through ``initial.packing``.
"""
from __future__ import annotations

import warnings

import jax.numpy as jnp
import numpy as np

from .dem.geometry import random_insertion
from .runner import Observer


def insertion_floor(scene) -> float:
    """Lowest y [m] of the insertion column: just above the layer's highest reach."""
    if scene.wall_layer:
        return scene.wall_height + scene.radius + 0.1 * scene.diameter
    return 0.0


class _SettleProgress(Observer):
    """The settling bar: simulated time against settle_max_time, E_TK/N as the note."""

    def __init__(self, cfg, enabled: bool):
        from .progress import progress_bar

        self.bar = progress_bar(cfg.run.settle_max_time, label="settle", enabled=enabled)
        self.bar.update(0.0)
        self.target = cfg.run.settle_ke

    def on_chunk(self, chunk, t0):
        self.bar.update(chunk.t, note=f"E_TK/N {chunk.record:.2e} J (target {self.target:.1e})")

    def close(self, status):
        self.bar.close()


def settle(cfg, dem, params, state, progress: bool = True):
    """Let ``state`` settle with the layer at rest. Returns (state, info dict).

    The runner with a stopping criterion: chunks of 4 x 5 ms, stopped when
    E_TK / N < ``initial.settle_ke`` or after ``initial.settle_max_time``.
    info: ``time`` settled for [s], ``ke_per_particle`` at the end [J],
    ``settled`` (bool). Warns if settle_max_time passes first.
    """
    from . import runner

    p0 = params.replace(amplitude=jnp.zeros_like(params.amplitude))
    dt = float(cfg.params.dt)
    steps = max(1, int(round(0.005 / dt)))  # KE checked every 5 ms
    n_snap, n = 4, cfg.scene.n_particles
    inner = runner.snapshot_stepper(dem, p0, steps_per_series=steps, series_per_snap=1, snap_dt=steps * dt,
                                    n_snap=lambda t: n_snap, fit=False)

    def step(s, t):
        ch = inner(s, t)
        ke = float(np.asarray(ch.record[1]["ke"])[-1, -1]) / n
        return ch._replace(record=ke)

    last = {"ke": np.inf}

    def settled_now(ch):
        last["ke"] = ch.record
        return ch.record < cfg.run.settle_ke

    state, t, _ = runner.drive(step, state, 0.0, lambda t: t >= cfg.run.settle_max_time,
                               [_SettleProgress(cfg, progress)], stop_when=settled_now)
    ke = last["ke"]
    settled = ke < cfg.run.settle_ke
    if not settled:
        warnings.warn(f"bed not settled after initial.settle_max_time = {cfg.run.settle_max_time} s "
                      f"(E_TK/N = {ke:.3e} J > initial.settle_ke = {cfg.run.settle_ke:.1e} J); starting anyway",
                      stacklevel=2)
    zero = jnp.zeros_like(state.phase)
    state = state.set(phase=zero, step=jnp.zeros_like(state.step), counts=jnp.zeros_like(state.counts))
    return state, {"time": t, "ke_per_particle": ke, "settled": settled}


def initial_state(cfg, dem, params, progress: bool = True):
    """The state at t = 0: a loaded packing, or a new seeded insertion settled at rest.

    An immersed bed settles dry (the DEM alone) and is then immersed in liquid at
    rest: settling through the liquid would cost fluid steps for a state that
    ends at rest either way.
    """
    if dem.dry_model is not dem:
        return dem.from_dry(initial_state(cfg, dem.dry_model, params, progress), params)
    from . import io

    sc = cfg.scene
    if cfg.run.packing:
        pos = io.load_packing(cfg.run.packing)
        if pos.shape != (sc.n_particles, 3):
            from .config import ConfigError
            raise ConfigError(f"'initial.packing' = {cfg.run.packing!r} holds {pos.shape[0]} spheres, "
                              f"scene.particles.count is {sc.n_particles}")
        return dem.init_state(pos, params)
    from .config.checks import check_insertion

    check_insertion(cfg)  # before inserting (1e6 spheres used to sit in insertion for minutes)
    pos = random_insertion(sc.n_particles, sc.radius, sc.cyl_radius, insertion_floor(sc),
                           cfg.run.fill_fraction, cfg.run.seed)
    top = pos[:, 1].max() + sc.radius
    if top > sc.cyl_height:
        from .config import ConfigError
        raise ConfigError(f"'scene.container.height' = {sc.cyl_height} is too low for the insertion column "
                          f"(needs {top:.4g} m at initial.fill_fraction = {cfg.run.fill_fraction}); "
                          f"raise initial.fill_fraction or the height")
    state = dem.init_state(pos, params)
    state, _ = settle(cfg, dem, params, state, progress)
    return state
