"""ten Cate et al.'s settling sphere at a given fluid step and IB blend (issue 16, item 2).

One JSON line per case: the largest settling speed against the measured maximum
u_max (fluid/cases.py TEN_CATE). The sphere is integrated over dt_f / 1e-5 s sub-steps
per fluid step, as a DEM at the paper's 1e-5 s would. float64.

    python validation/settle_at_dt.py --forcing consistent --dt 1.5e-4 --cases E4 E3 E2 E1 [--passes 1]
"""
from __future__ import annotations

import argparse
import json
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--forcing", default="consistent")
    ap.add_argument("--passes", type=int, default=1)
    ap.add_argument("--dt", type=float, default=1.5e-4, help="fluid step [s] (Table I: 1.5e-4)")
    ap.add_argument("--cases", nargs="+", default=["E4", "E3", "E2", "E1"])
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from vigs_jax.fluid.cases import settling_sphere

    for case in args.cases:
        t = time.perf_counter()
        r = settling_sphere(case, iterations=args.passes, dt=args.dt, forcing=args.forcing,
                            substeps=max(1, round(args.dt / 1e-5)))
        keep = ("case", "d_over_dx", "dt", "steps", "u_terminal", "error", "re")
        print(json.dumps({k: r[k] for k in keep} | {"forcing": args.forcing, "passes": args.passes,
                                                    "wall_s": time.perf_counter() - t}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
