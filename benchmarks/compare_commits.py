"""Side by side in one run: the dry paper scene and the d/8 coupled step of two checkouts.

Issue 15 item 10 (no change of physics or speed): for each checkout (e.g. the
pre-redesign commit in a git worktree, and this one), alternating, in one process
tree on one machine:

  * ``vigs run paper_vdgs --duration 4`` from seed 0 and seed 1 (the seed-1 run of
    the same code is the noise floor): whole-command wall time, and the cycle mean of
    E_TK/(m a^2 f^2) over 1-4 s (the checkout's own ``summarize_run``);
  * ``benchmarks/bench_fluid.py --grids 8 --iterations 1`` on one shared settled
    packing (.npz): the d/8 fluid step and coupled step, twice per checkout.

    git worktree add /tmp/base <commit>
    python benchmarks/compare_commits.py --base /tmp/base --new . --out DIR [--json DIR/compare.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import yaml

SUMMARY = ("import json, sys; from vigs_jax.analysis.series import summarize_run; "
           "r = summarize_run(sys.argv[1], t_from=1.0); "
           "print(json.dumps({k: r[k] for k in ('etk_norm_cycle_mean', 'etk_norm_cycle_std')}))")
PACK = ("import sys, numpy as np; sys.path.insert(0, sys.argv[3]); from vigs_jax import io; "
        "np.savez(sys.argv[2], position=io.load_packing(sys.argv[1]))")


def _run(tree: str, args: list[str], env_extra: dict | None = None) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": os.path.abspath(tree), **(env_extra or {})}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, out.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="checkout of the reference commit")
    ap.add_argument("--new", default=".", help="checkout under test")
    ap.add_argument("--out", required=True, help="directory for the run files")
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--skip-dry", action="store_true")
    ap.add_argument("--skip-fluid", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    trees = {"base": a.base, "new": a.new}
    rec = {"dry": [], "fluid": [], "trees": {k: os.path.abspath(v) for k, v in trees.items()}}
    for k, tree in trees.items():
        rec["trees"][k + "_commit"] = subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"],
                                                     capture_output=True, text=True).stdout.strip()
    if not a.skip_dry:
        for seed in (0, 1):
            for name, tree in trees.items():
                h5 = os.path.abspath(os.path.join(a.out, f"{name}_seed{seed}.h5"))
                if os.path.exists(h5):
                    os.remove(h5)
                cfg = os.path.abspath(os.path.join(a.out, f"paper_vdgs_seed{seed}.yaml"))
                with open(os.path.join(a.base, "configs", "paper_vdgs.yaml")) as fh:
                    d = yaml.safe_load(fh)
                d.setdefault("initial", {})["seed"] = seed
                with open(cfg, "w") as fh:
                    yaml.safe_dump(d, fh, sort_keys=False)
                wall, _ = _run(tree, ["-m", "vigs_jax.cli", "run", cfg, "--duration", str(a.duration),
                                      "-o", h5, "--quiet"])
                _, out = _run(tree, ["-c", SUMMARY, h5])
                row = {"tree": name, "seed": seed, "wall_s": wall, **json.loads(out.strip().splitlines()[-1])}
                print(json.dumps(row), flush=True)
                rec["dry"].append(row)
    if not a.skip_fluid:
        src = os.path.abspath(os.path.join(a.out, "base_seed0.h5"))
        npz = os.path.abspath(os.path.join(a.out, "packing.npz"))
        _run(a.base, ["-c", PACK, src, npz, os.path.abspath(a.base)])
        for rep in range(2):
            for name, tree in trees.items():
                js = os.path.abspath(os.path.join(a.out, f"fluid_{name}_{rep}.json"))
                _run(tree, ["benchmarks/bench_fluid.py", "--packing", npz, "--grids", "8", "--iterations", "1",
                            "--json", js])
                row = json.load(open(js))["rows"][0]
                row = {"tree": name, "rep": rep, **{k: row[k] for k in ("fluid_step_ms", "coupled_step_ms",
                                                                          "wall_s_per_sim_s")}}
                print(json.dumps(row), flush=True)
                rec["fluid"].append(row)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rec, fh, indent=1)


if __name__ == "__main__":
    main()
