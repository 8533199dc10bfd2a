"""Per-case throughput of `vigs sweep` batches (issue 5, item 1).

Times the sweep's own compiled path (`sweep.sharded_chunk_fn`: the driver's
batched chunk, vmapped and shard_map-ped over the case axis) on a fluidised
state, for dry batches of 1, 4, 16 and 64 cases of the demo bed (300 spheres,
float32) and immersed batches of 1 and 4 of the immersed demo (d/4 grid,
32 x 80 x 32). Cases spread the amplitude +-10 %. Each device count runs in its
own process (XLA_FLAGS must be set before jax starts); on this CPU the extra
"devices" share the same cores, so they measure the sharding overhead, not a
speed-up.

    python benchmarks/bench_sweep.py [--json out.json] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys


def child(devices: int, dry_batches, imm_batches, dry_steps: int, imm_steps: int, dry_scene: str = "demo") -> list[dict]:
    import vigs_jax  # noqa: F401  (XLA flags)
    from vigs_jax._platform import set_precision

    set_precision("float32")
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax import config
    from vigs_jax import build
    from vigs_jax.run import simulate
    from vigs_jax.sweep import _globalize, case_mesh, sharded_chunk_fn

    sys.path.insert(0, os.path.dirname(__file__))
    from _timing import best_time

    mesh = case_mesh()
    rows = []
    for name, batches, steps, warm in ((dry_scene, dry_batches, dry_steps, 0.2), ("demo_vigs", imm_batches, imm_steps, 0.05)):
        if not batches:
            continue
        cfg = config.load(name, {"vibration": {"ramp_cycles": 0.0}} if name == "demo_vigs" else None)
        dem = build(cfg.scene)
        state = simulate(cfg, None, progress=False, duration=warm).state          # a vibrating bed
        p0 = jax.tree_util.tree_map(jnp.asarray, cfg.params)
        sps = 75 if name == "demo_vigs" else 50
        fn_steps = (steps // sps) * sps
        for b in batches:
            if b % devices:
                continue
            amps = np.linspace(0.9, 1.1, b) * float(p0.amplitude) if b > 1 else [float(p0.amplitude)]
            pb = jax.tree_util.tree_map(lambda *x: np.stack(x), *[jax.tree_util.tree_map(np.asarray, p0).replace(
                amplitude=np.asarray(a, np.float32)) for a in amps])
            sb = dem.stack([state] * b)
            sg, pg = _globalize(sb, mesh), _globalize(pb, mesh)
            fn = sharded_chunk_fn(dem, sps, fn_steps // sps, 1, mesh)
            wall = best_time(fn, sg, pg, repeats=1 if b >= 16 else 2)
            case_steps = b * fn_steps
            row = {"scene": name, "devices": devices, "batch": b, "steps": fn_steps, "wall_s": wall,
                   "case_steps_per_s": case_steps / wall, "ms_per_case_step": 1e3 * wall / case_steps,
                   "wall_s_per_sim_s_per_case": wall / (fn_steps * float(p0.dt)) / b}
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--quick", action="store_true", help="batches 1, 4 only (smoke test)")
    ap.add_argument("--dry-scene", default="demo", help="bundled dry config of the dry rows (e.g. paper_vdgs)")
    ap.add_argument("--plans", nargs="+", metavar="DEV:DRY:IMM",
                    help="device count and comma-separated batches, e.g. 1:1: 2:2: (two cases on two devices)")
    ap.add_argument("--child", nargs=6, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        dev, dry, imm, ds, is_, scene = a.child
        parse = lambda s: [int(x) for x in s.split(",") if x]  # noqa: E731
        child(int(dev), parse(dry), parse(imm), int(ds), int(is_), scene)
        return 0
    plans = [(1, "1,4,16,64", "1,4"), (2, "16,64", ""), (4, "16", "4")]
    if a.quick:
        plans = [(1, "1,4", "1")]
    if a.plans:
        plans = [tuple(int(x) if i == 0 else x for i, x in enumerate(pl.split(":"))) for pl in a.plans]
    rows = []
    for dev, dry, imm in plans:
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={dev}")
        r = subprocess.run([sys.executable, __file__, "--child", str(dev), dry, imm, "1000", "300", a.dry_scene], env=env,
                           capture_output=True, text=True)
        if r.returncode:
            print(r.stderr[-3000:], file=sys.stderr)
            return r.returncode
        for line in r.stdout.splitlines():
            if line.startswith("{"):
                rows.append(json.loads(line))
                print(line, flush=True)
    sys.path.insert(0, os.path.dirname(__file__))
    from _timing import machine_meta

    print("\n| scene | devices | batch | ms per case-step | case-steps/s | wall s / sim s per case |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scene']} | {r['devices']} | {r['batch']} | {r['ms_per_case_step']:.3f} | "
              f"{r['case_steps_per_s']:.0f} | {r['wall_s_per_sim_s_per_case']:.1f} |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"meta": machine_meta(), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
