"""Host-side geometry: the vibrating layer of spheres and seeded random insertion.

Both run once per scene in numpy (no per-step cost) and are deterministic.
"""
from __future__ import annotations

import numpy as np


def wall_layer_sites(cyl_radius: float, d: float) -> np.ndarray:
    """XZ centres of the vibrating layer, shape (Nw, 2) [m].

    A hexagonal lattice of spacing d clipped to r <= R - d/2 leaves gaps up to
    ~0.8 d at the rim where a free sphere can wedge into the layer (checked with
    LIGGGHTS while planning). A ring of spheres at r = R - d/2 closes the rim;
    ring sites closer than 0.3 d to a lattice site (near-coincident) are dropped.
    For Table I this gives 208 spheres whose largest in-plane distance from any
    point to the nearest site is 0.66 d (lattice hollows: 0.577 d; a free sphere
    passes only where it reaches d). Layer spheres may overlap each other: the
    layer is rigid and layer-layer pairs carry no contact.
    """
    r_max = cyl_radius - d / 2
    # the lattice's rhombus |i|, |j| <= n holds the disc r <= n d sqrt(3)/2 only
    n = int(np.ceil(r_max / d * 2.0 / np.sqrt(3.0))) + 2
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    x = (i + 0.5 * j) * d
    z = j * (np.sqrt(3.0) / 2.0) * d
    lat = np.stack([x.ravel(), z.ravel()], axis=1)
    lat = lat[np.hypot(lat[:, 0], lat[:, 1]) <= r_max - 1e-9 * d]
    n_ring = int(np.floor(2 * np.pi * r_max / d))
    ang = 2 * np.pi * np.arange(n_ring) / n_ring
    ring = r_max * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    dmin = np.min(np.linalg.norm(ring[:, None, :] - lat[None, :, :], axis=-1), axis=1)
    ring = ring[dmin >= 0.3 * d]
    sites = np.concatenate([lat, ring], axis=0)
    order = np.lexsort((sites[:, 1], sites[:, 0]))
    return sites[order]


def largest_layer_gap(sites: np.ndarray, cyl_radius: float, d: float, n_probe: int = 20000,
                      seed: int = 0) -> float:
    """Largest in-plane distance [m] from a point of r <= R - d/2 to its nearest site.

    A free sphere of diameter d can pass the layer only where this reaches d;
    the regular lattice hollow gives d/sqrt(3). Monte-Carlo over probe points.
    """
    rng = np.random.default_rng(seed)
    r = (cyl_radius - d / 2) * np.sqrt(rng.random(n_probe))
    th = 2 * np.pi * rng.random(n_probe)
    p = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    dist = np.min(np.linalg.norm(p[:, None, :] - sites[None, :, :], axis=-1), axis=1)
    return float(np.max(dist))


def random_insertion(n: int, radius: float, cyl_radius: float, y_min: float, fill_fraction: float,
                     seed: int, max_tries: int = 2000) -> np.ndarray:
    """Seeded random sequential insertion of n non-overlapping spheres, shape (n, 3) [m].

    Centres lie in r <= R - radius and y >= y_min + radius; the column height is
    chosen so that the spheres fill ``fill_fraction`` of it. Deterministic for a
    given seed. Raises ValueError if a sphere cannot be placed (column too full).
    """
    rng = np.random.default_rng(seed)
    r_in = cyl_radius - radius * 1.0001
    vol = n * (4.0 / 3.0) * np.pi * radius**3
    height = vol / (fill_fraction * np.pi * cyl_radius**2) + 2 * radius
    y0, y1 = y_min + radius, y_min + radius + height
    pos = np.empty((n, 3))
    placed = 0
    # a coarse cell grid keeps each overlap check local
    cell = 2 * radius
    grid: dict[tuple, list[int]] = {}
    tries = 0
    while placed < n:
        tries += 1
        if tries > max_tries * n:
            raise ValueError(f"random insertion placed only {placed} of {n} spheres; "
                             f"lower initial.fill_fraction or enlarge the container")
        rr = r_in * np.sqrt(rng.random())
        th = 2 * np.pi * rng.random()
        p = np.array([rr * np.cos(th), y0 + (y1 - y0) * rng.random(), rr * np.sin(th)])
        key = tuple(np.floor(p / cell).astype(int))
        ok = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for k in grid.get((key[0] + dx, key[1] + dy, key[2] + dz), ()):
                        if np.sum((pos[k] - p) ** 2) < (2 * radius) ** 2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
        if ok:
            pos[placed] = p
            grid.setdefault(key, []).append(placed)
            placed += 1
    return pos
