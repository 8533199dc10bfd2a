"""With e = 1 and mu = 0 the total energy is conserved (float64, velocity Verlet)."""
import numpy as np

from helpers import setup, tiny_config, trajectory


def _obs(dem, s, p):
    return {"e": dem.kinetic_energy(s, p) + dem.rotational_energy(s, p) + dem.potential_energy(s, p),
            "counts": s.counts}


def test_energy_conserved_over_100_collisions():
    n = 12
    c = tiny_config(scene={"particles": {"count": n}, "container": {"radius": 0.02, "height": 0.04}},
                    material={"restitution": 1.0, "friction": 0.0, "rolling_friction": 0.0},
                    time={"dt": 2e-6})
    rng = np.random.default_rng(3)
    # a 2 x 2 x 3 lattice inside the cylinder, random velocities of ~0.5 m/s
    g = np.array([[x, y, z] for x in (-0.006, 0.006) for z in (-0.006, 0.006) for y in (0.01, 0.022, 0.034)])
    vel = rng.normal(0, 0.5, (n, 3))
    cfg, dem, p, s = setup(c, g, vel=vel, capacity_factor=4.0)
    e0 = float(dem.kinetic_energy(s, p) + dem.rotational_energy(s, p) + dem.potential_energy(s, p))
    _, obs = trajectory(dem, s, p, 200, 250, observe=_obs)   # 0.1 s
    e = np.asarray(obs["e"])
    collisions = int(np.asarray(obs["counts"])[-1].sum())
    assert collisions >= 100
    assert np.max(np.abs(e - e0)) / e0 < 1e-4
