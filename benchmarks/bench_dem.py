"""DEM throughput on the paper's dry scene (800 free + 208 layer spheres, Table I).

Measures particle-steps per second and wall seconds per simulated second for a
fluidised bed (a state after >= 0.2 s of vibration), float32 and float64, a single
scene and vmapped batches (amplitudes spread +-10 %) of 1, 4 and 16. Each
configuration runs the driver's compiled chunk (2000 steps) after a warm-up call.

    python benchmarks/bench_dem.py [--state RUN.h5] [--batches 1 4 16] [--json out.json]

RUN.h5: a run file whose checkpoint is a fluidised state (e.g. from
`vigs run paper_vdgs`); without it the script settles and vibrates a bed first.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time


def run_precision(precision: str, state_file: str | None, batches, steps: int, skin=None,
                  repeats: int = 5) -> list[dict]:
    """Child process body: one precision per process (x64 is chosen once per process)."""
    import vigs_jax  # noqa: F401  (XLA flags)
    from vigs_jax._platform import set_precision

    set_precision(precision)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax import config
    from vigs_jax import build
    from vigs_jax.dem import sizing
    from vigs_jax.run import advance, chunk_fn, simulate

    cfg = config.load("paper_vdgs", {"precision": precision, **({"scene": {"neighbor": {"skin": skin}}} if skin else {})})
    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    if state_file:  # the last snapshot of a fluidised run
        from vigs_jax.outputs import open_run
        with open_run(state_file, min_snapshots=1) as run:
            state = dem.init_state(run.snapshots("position", -1), params, vel=run.snapshots("velocity", -1),
                                   omega=run.snapshots("angular_velocity", -1))
    else:
        state = simulate(cfg, None, progress=False, duration=0.2).state
    # one chunk, then the buffer sizes the driver would use for this bed
    state = advance(dem, state, params, 250, 1, steps // 250)[0]
    state = dem.canonical(sizing.fit(dem, state, params, slack=1.0))
    dt = cfg.time.dt
    n_free = cfg.scene.n_particles
    out = []
    for b in batches:
        if b == 0:
            fn = chunk_fn(dem, 250, 1, steps // 250)
            st, pr = state, params
        else:
            amps = np.linspace(0.9, 1.1, b) * float(cfg.params.amplitude)
            pr = jax.tree_util.tree_map(lambda x: jnp.stack([x] * b), params)
            pr = pr.replace(amplitude=jnp.asarray(amps, params.amplitude.dtype))
            st = dem.stack([state] * b)
            fn = chunk_fn(dem, 250, 1, steps // 250, True)
        # warm-up (compile) and make sure the capacity holds for the timed chunk
        st, _, _, replays = advance(dem, st, pr, 250, 1, steps // 250, batched=b > 0)
        wall = float("inf")
        for _ in range(repeats):  # best of a few: the machine is shared
            t0 = time.perf_counter()
            new, outs = fn(st, pr)
            jax.block_until_ready(new.pos)
            wall = min(wall, time.perf_counter() - t0)
        overflow = bool(np.any(np.asarray(new.error) & 1))
        scenes = max(b, 1)
        out.append({
            "precision": precision, "batch": b, "steps": steps, "wall_s": wall,
            "particle_steps_per_s": n_free * steps * scenes / wall,
            "per_scene_particle_steps_per_s": n_free * steps / wall,
            "wall_s_per_sim_s": wall / (steps * dt),
            "wall_s_per_sim_s_per_scene": wall / (steps * dt) / scenes,
            "capacity": int(new.nbr.idx.shape[-1]), "active": int(new.pair_active.shape[-1]),
            "overflow": overflow, "skin": cfg.scene.skin,
        })
        print(json.dumps(out[-1]), flush=True)
    return out


LIGGGHTS = {"particle_steps_per_s_1core": 1.16e7, "wall_s_per_sim_s_1core": 8.8, "wall_s_per_sim_s_2ranks": 6.5}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--state", help="run file with a fluidised checkpoint")
    ap.add_argument("--batches", type=int, nargs="+", default=[0, 1, 4, 16],
                    help="0 = single scene (no batch axis); B = vmapped batch of B")
    ap.add_argument("--precisions", nargs="+", default=["float32", "float64"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--json", help="write all results here")
    ap.add_argument("--skin", type=float, help="override scene.neighbor.skin [m]")
    ap.add_argument("--_child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._child:
        run_precision(a._child, a.state, a.batches, a.steps, a.skin)
        return
    rows = []
    for prec in a.precisions:
        cmd = [sys.executable, __file__, "--_child", prec, "--steps", str(a.steps), "--batches",
               *map(str, a.batches)] + (["--state", a.state] if a.state else []) + \
              (["--skin", str(a.skin)] if a.skin else [])
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows += [json.loads(l) for l in res.stdout.splitlines() if l.startswith("{")]
    import jax
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}"
    print(f"\nmachine: {machine}\n")
    # Ratio on wall seconds per simulated second of the same scene (LIGGGHTS counts
    # 800 + 223 layer spheres in its particle-steps, we count the 800 free ones).
    print("| precision | batch | particle-steps/s (all scenes) | per scene | wall s / sim s (per scene) | vs LIGGGHTS 1 core |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        ratio = LIGGGHTS["wall_s_per_sim_s_1core"] / r["wall_s_per_sim_s_per_scene"]
        print(f"| {r['precision']} | {r['batch'] or 'single'} | {r['particle_steps_per_s']:.3g} | "
              f"{r['per_scene_particle_steps_per_s']:.3g} | {r['wall_s_per_sim_s_per_scene']:.1f} | {ratio:.2f}x |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"machine": machine, "rows": rows, "liggghts": LIGGGHTS}, fh, indent=1)


if __name__ == "__main__":
    main()
