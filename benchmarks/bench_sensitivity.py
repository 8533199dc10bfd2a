"""Time and memory of one gradient over 10,000 DEM steps (issue 5, item 2).

Scene: the demo bed (300 spheres + layer) after 0.2 s of vibration. Observable:
<E_TK> over the horizon; parameters: amplitude, frequency, restitution, friction.
For each precision: the value alone, reverse mode with chunks of k = 100 steps
(jax.checkpoint; the default ~sqrt(n)), reverse mode with k = 1000, and forward
mode (one jvp per parameter). Memory is XLA's compiled temporary allocation
(``compiled.memory_analysis().temp_size_in_bytes``) plus the arguments; the
unchunked reverse pass (k = n) is compiled only, for its memory.

    python benchmarks/bench_sensitivity.py [--steps 10000] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def child(precision: str, n: int) -> list[dict]:
    import vigs_jax  # noqa: F401
    from vigs_jax._platform import set_precision

    set_precision(precision)
    import jax
    import jax.numpy as jnp

    from vigs_jax import config
    from vigs_jax import build
    from vigs_jax.run import simulate
    from vigs_jax.sensitivity import _compiled

    cfg = config.load("demo", {"precision": precision})
    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    s = dem.reallocate(simulate(cfg, None, progress=False, duration=0.2).state, p, factor=1.3)
    wrt = ("amplitude", "frequency", "restitution", "friction")
    th = {k: jnp.asarray(getattr(p, k)) for k in wrt}
    rows = []
    for mode, k, run in (("value", 100, True), ("reverse", 100, True), ("reverse", 1000, True),
                         ("forward", 100, True), ("reverse", n, False)):
        fn = _compiled(dem, "etk", n, k, wrt, mode)
        t = time.perf_counter()
        comp = fn.lower(th, s, p).compile()
        t_compile = time.perf_counter() - t
        mem = comp.memory_analysis()
        temp = getattr(mem, "temp_size_in_bytes", None)
        args = getattr(mem, "argument_size_in_bytes", None)
        row = {"precision": precision, "mode": mode, "chunk": k, "steps": n, "compile_s": t_compile,
               "temp_MB": None if temp is None else temp / 2**20, "args_MB": None if args is None else args / 2**20}
        if run:
            out = comp(th, s, p)
            jax.block_until_ready(out)
            t = time.perf_counter()
            out = comp(th, s, p)
            jax.block_until_ready(out)
            row["wall_s"] = time.perf_counter() - t
            err = out[1] if mode == "value" else out[0][1]
            row["error_bits"] = int(err)
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--json")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        child(a.child[0], int(a.child[1]))
        return 0
    rows = []
    for prec in ("float32", "float64"):
        r = subprocess.run([sys.executable, __file__, "--child", prec, str(a.steps)], capture_output=True, text=True)
        if r.returncode:
            print(r.stderr[-3000:], file=sys.stderr)
            return r.returncode
        for line in r.stdout.splitlines():
            if line.startswith("{"):
                rows.append(json.loads(line))
                print(line, flush=True)
    print("\n| precision | mode | chunk k | wall s | XLA temp MB | compile s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        w = f"{r['wall_s']:.1f}" if "wall_s" in r else "(not run)"
        print(f"| {r['precision']} | {r['mode']} | {r['chunk']} | {w} | {r['temp_MB']:.1f} | {r['compile_s']:.1f} |")
    if a.json:
        sys.path.insert(0, os.path.dirname(__file__))
        from _timing import machine_meta

        with open(a.json, "w") as fh:
            json.dump({"meta": machine_meta(), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
