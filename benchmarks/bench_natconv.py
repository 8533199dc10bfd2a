"""Cost of one natural-convection step (issue 6): the Table II cylinder at three grids.

    python benchmarks/bench_natconv.py [--steps 200]

Times ``steps`` steps of the production step (heat, Stokes pseudo-time momentum,
projection and 2 IB passes) in one jitted fori_loop, best of 3, float64 and
float32, and prints ms per step and the steps to a steady state of the validation
runs (docs/natural_convection.json) turned into minutes. Record the output in
BENCHMARKS.md.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))

import vigs_jax  # noqa: E402,F401


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    a = ap.parse_args()
    from vigs_jax._platform import set_precision

    set_precision("float64")
    import jax
    import jax.numpy as jnp

    from _timing import best_time, machine_meta
    from vigs_jax import natconv
    from vigs_jax.fluid import boussinesq as bq
    from vigs_jax.fluid.pressure import poisson_solver

    val = Path(__file__).resolve().parents[1] / "docs" / "natural_convection.json"
    steps_needed = {}
    if val.exists():
        for name, rows in json.loads(val.read_text())["cylinder"].items():
            for r in rows:
                steps_needed[(name, round(r["dx"], 6))] = r["steps"]
    print(json.dumps(machine_meta()))
    print("| grid | dx | precision | ms per step | steps to steady (Ra 2.9e4 / 4.8e3) | minutes to steady |")
    print("|---|---|---|---|---|---|")
    for dx in (0.01, 0.005, 0.0025):
        for prec in ("float64", "float32"):
            cfg = natconv.load("natconv_ra2.9e4", {"grid": {"dx": dx}, "precision": prec, "steady": {"tolerance": 0.1}})
            grid, th, solid, flow, co = natconv.build(cfg)
            step = bq.make_step(grid, th, poisson_solver(grid, prec), solid=jnp.asarray(solid),
                                solid_faces=bq.face_fractions(grid, solid))
            dt = jnp.asarray(bq.stable_dt(grid, cfg["fluid"]["diffusivity"], cfg["fluid"]["diffusivity"]), prec)
            run = jax.jit(lambda f: jax.lax.fori_loop(0, a.steps, lambda i, f: step(f, co, dt), f))
            ms = 1e3 * best_time(run, flow) / a.steps
            n = [steps_needed.get((nm, round(dx, 6))) for nm in ("natconv_ra2.9e4", "natconv_ra4.8e3")]
            mins = " / ".join("—" if k is None else f"{k * ms / 6e4:.1f}" for k in n)
            print(f"| {'×'.join(map(str, grid.shape))} | {dx * 1000:g} mm | {prec} | {ms:.2f} | "
                  f"{' / '.join('—' if k is None else str(k) for k in n)} | {mins} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
