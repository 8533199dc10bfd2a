"""Where the time of one fluid step goes: a jax.profiler trace of the compiled
step on the paper VIGS scene, its XLA operations summed and listed.

    python benchmarks/profile_fluid.py [--grid 8] [--packing RUN.h5] [--top 40] [--config paper_vigs_porous]

Prints the wall time per step and, per XLA operation (fusion), its time, output
shape and the jax operation it came from. The matrix products run asynchronously
and show only their launch; their time is the wall time not covered by the rest.
"""
from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grid", type=int, default=8, help="cells per diameter")
    ap.add_argument("--packing", default=None, help="settled packing (run file or .npz)")
    ap.add_argument("--calls", type=int, default=3)
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--path", type=int, default=1, help="segments of each operation's jax name path shown")
    ap.add_argument("--config", default="paper_vigs", help="bundled scene or YAML file")
    ap.add_argument("--over", default="{}", metavar="JSON", help="config overrides, e.g. "
                    "'{\"fluid\": {\"ib_solver_iterations\": 2}}'")
    args = ap.parse_args()

    import vigs_jax  # noqa: F401  (XLA flags)
    import jax
    import jax.numpy as jnp

    from vigs_jax import build, config, io
    from vigs_jax.packing import initial_state

    over = config.deep_update({"fluid": {"cells_per_diameter": args.grid}}, json.loads(args.over))
    if args.config == "paper_vigs":
        over = config.deep_update({"fluid": {"ib_iterations": 1}}, over)
    cfg = config.load(args.config, over)
    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    state = (dem.init_state(io.load_packing(args.packing), params) if args.packing
             else initial_state(cfg, dem, params, progress=False))
    state = jax.jit(lambda s: dem.advance(s, params, 10 * cfg.scene.fluid.coupling_interval))(state)
    fn = jax.jit(lambda s: dem.fluid_step(s, params))
    hlo = fn.lower(state).compile().as_text()
    jax.block_until_ready(fn(state))
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(args.calls):
                jax.block_until_ready(fn(state))
        events = json.load(gzip.open(glob.glob(d + "/**/*.trace.json.gz", recursive=True)[0]))["traceEvents"]
    total = collections.defaultdict(float)
    for e in events:
        if e.get("ph") == "X":
            total[e["name"]] += e["dur"] / 1e3 / args.calls
    meta = {}
    for line in hlo[hlo.index("ENTRY"):].splitlines():
        m = re.match(r"\s*(?:ROOT )?%(\S+) = (\S+) ", line)
        if m:
            op = re.search(r'op_name="([^"]*)"', line)
            src = re.search(r'source_file="[^"]*?([^/"]+)" source_line=(\d+)', line)
            where = f" {src.group(1)}:{src.group(2)}" if src else ""
            meta[m.group(1)] = (m.group(2), ("/".join(op.group(1).split("/")[-args.path:]) if op else "") + where)
    rows = sorted(((v, k) + meta[k] for k, v in total.items() if k in meta), reverse=True)
    wall = max((v for k, v in total.items() if k.startswith("ThunkExecutor::Execute (wait")), default=float("nan"))
    print(f"fluid step at d/{args.grid}: {wall:.1f} ms wall; {sum(r[0] for r in rows):.1f} ms summed over "
          f"{len(rows)} operations")
    for ms, name, shape, op in rows[: args.top]:
        print(f"{ms:8.2f} ms  {name[:44]:44s} {shape[:30]:30s} {op}")


if __name__ == "__main__":
    main()
