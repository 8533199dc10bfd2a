"""Cost of the analysis kernels on a paper-bed snapshot (800 free + 208 layer spheres, float32).

  * container-bounded Voronoi volumes per snapshot: the ray-cast estimator (the
    default; single, and on two threads as `vigs analyze` runs it on CPU) and the
    lattice estimator (jump flooding) at spacings d/4, d/6, d/8, single and vmapped
    in batches of 8;
  * VWGI of one snapshot: 6 925 mesh points (0.8 d), 11 candidate h, 5 fields,
    with the dense pair list, with the lattice slots (MeshLattice) in one program,
    and as the slots and the sums in two programs (as `vigs analyze` calls it), and
    the parts (slots; W_t of every h by shells).

    python benchmarks/bench_analysis.py RUN.h5 [--snapshot K] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import time
from functools import partial

from _timing import best_time, machine_meta  # benchmarks/ is on sys.path when run as a script


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run")
    ap.add_argument("--snapshot", type=int, default=-1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    timed = partial(best_time, repeats=5)

    import vigs_jax  # noqa: F401  (XLA flags)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax.outputs import open_run

    from vigs_jax.analysis import voronoi, vwgi

    with open_run(args.run, min_snapshots=8) as run:
        raw = run.config.to_dict()
        k = args.snapshot
        pos, vel = run.snapshots("position", k), run.snapshots("velocity", k)
        gen = np.concatenate([pos, run.static["wall_sites"] + np.array([0, run.snapshots("wall_displacement", k), 0])])
        batch_pos = run.snapshots("position", slice(-8, None))
    sc = raw["scene"]
    d, R, H = sc["particles"]["diameter"], sc["container"]["radius"], sc["container"]["height"]
    rows = {}
    g32 = jnp.asarray(gen, jnp.float32)
    from concurrent.futures import ThreadPoolExecutor

    from vigs_jax.analysis import voronoi_rays

    for m in (256, 1024):
        rows[f"voronoi_rays{m}_ms"] = 1e3 * timed(jax.jit(partial(
            voronoi_rays.ray_voronoi_volumes, n_cells=800, radius=R, y0=0.0, y1=H, directions=m)), g32)
    rays = jax.jit(partial(voronoi_rays.ray_voronoi_volumes, n_cells=800, radius=R, y0=0.0, y1=H))
    rows["voronoi_rays_ms"] = 1e3 * timed(rays, g32)
    snaps = [jnp.asarray(np.concatenate([p, gen[800:]]), jnp.float32) for p in batch_pos]
    jax.block_until_ready(rays(snaps[0]))
    with ThreadPoolExecutor(2) as pool:
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            list(pool.map(lambda g: jax.block_until_ready(rays(g)), snaps))
            best = min(best, (time.perf_counter() - t0) / len(snaps))
    rows["voronoi_rays_2threads_ms_per_snapshot"] = 1e3 * best
    print(f"voronoi rays 256 / 512 (default) / 1024: {rows['voronoi_rays256_ms']:.1f} / "
          f"{rows['voronoi_rays_ms']:.1f} / {rows['voronoi_rays1024_ms']:.1f} ms; default on 2 threads "
          f"{rows['voronoi_rays_2threads_ms_per_snapshot']:.1f} ms/snapshot", flush=True)
    for n in (4, 6, 8):
        lat = voronoi.make_lattice(R, 0.0, H, d / n, d)
        one = jax.jit(partial(voronoi.voronoi_volumes, lat))
        many = jax.jit(jax.vmap(partial(voronoi.voronoi_volumes, lat)))
        gb = jnp.asarray(np.concatenate([batch_pos, np.repeat(gen[None, 800:], 8, 0)], 1), jnp.float32)
        rows[f"voronoi_d{n}_ms"] = 1e3 * timed(one, g32)
        rows[f"voronoi_d{n}_batch8_ms_per_snapshot"] = 1e3 * timed(many, gb) / 8
        print(f"voronoi d/{n} lattice {lat.shape}: {rows[f'voronoi_d{n}_ms']:.1f} ms, "
              f"batched {rows[f'voronoi_d{n}_batch8_ms_per_snapshot']:.1f} ms/snapshot", flush=True)
    lat = voronoi.make_lattice(R, 0.0, H, d / 6, d)
    vol = jax.jit(partial(voronoi.voronoi_volumes, lat))(g32)[:800]
    mesh = jnp.asarray(vwgi.cylinder_mesh(R, 0.0, H, 0.8 * d), jnp.float32)
    hs = vwgi.h_candidates(d)
    x = jnp.asarray(pos, jnp.float32)
    vals = jnp.asarray(np.concatenate([vel, np.ones((800, 2))], 1), jnp.float32)
    cap = int(1.2 * int(vwgi.pair_list(mesh, x, float(hs.max()), 1).count))
    rows["mesh_points"], rows["pairs"] = int(mesh.shape[0]), cap
    rows["vwgi_ms"] = 1e3 * timed(jax.jit(lambda x, v, y: vwgi.interpolate(mesh, x, v, y, hs, cap)), x, vol, vals)
    rows["vwgi_pair_list_ms"] = 1e3 * timed(jax.jit(lambda x: vwgi.pair_list(mesh, x, float(hs.max()), cap)), x)
    lattice = vwgi.MeshLattice(np.asarray(mesh, np.float64), 0.8 * d, float(hs.max()))
    rows["vwgi_lattice_ms"] = 1e3 * timed(jax.jit(lambda x, v, y: vwgi.interpolate_on_lattice(lattice, x, v, y, hs)),
                                          x, vol, vals)
    slots = jax.jit(lattice.slots)
    sums = jax.jit(lambda p, r, x, v, y: vwgi.interpolate_on_slots(lattice, p, r, x, v, y, hs))
    rows["vwgi_two_programs_ms"] = 1e3 * timed(lambda x, v, y: sums(*slots(x), x, v, y), x, vol, vals)
    rows["vwgi_lattice_slots_ms"] = 1e3 * timed(jax.jit(lattice.slots), x)
    rows["lattice_pair_slots"] = int(len(lattice.offsets) * x.shape[0])
    pt, r2 = jax.jit(lattice.slots)(x)
    rows["vwgi_wt_by_shells_ms"] = 1e3 * timed(jax.jit(lambda p, r, v: vwgi._wt_by_shells(lattice, p, r, v, hs)),
                                               pt, r2, vol)
    print(json.dumps(rows, indent=1), flush=True)
    if args.json:
        meta = machine_meta(run=args.run, snapshot=args.snapshot)
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
