"""One prepared device check: every throughput figure of the GPU aims in one JSON (issue 18, item 1).

Run through ``benchmarks/device_check.sh`` (it installs the wheels of ``.whl/`` where
jax-md is missing and tees the log); directly::

    python benchmarks/device_check.py --out DIR [--deadline 480] [--bandwidth 3.0e12]
                                      [--sizes auto|gpu|cpu] [--parts dry_float32 fluid ...]

Parts (each one ``{"status": "ok" | "skipped: budget" | "failed: <one line>", ...}``):

* ``packing``: the paper dry bed (800 free + 208 layer spheres) made here: a seeded
  insertion (fill fraction 0.35), ``settle_s`` of settling with the layer at rest and
  ``vibrate_s`` of vibration; with both 0 (CPU sizes) the timed state is the insertion
  itself (spheres at rest, not touching). Its positions and velocities feed every later part.
* ``dry_float32``, ``dry_float64``: the driver's compiled chunk (bench_dem.py: series of
  250 steps) on that bed, single scene and vmapped batches (amplitudes spread +-10 %):
  particle-steps/s (all scenes and per scene), wall s per simulated s. float64 runs in a
  child process of its own (x64 is chosen once per process).
* ``fluid``: the paper immersed scene (paper_vigs) on the bed at ``cells_per_diameter``:
  the fluid step alone and the coupled step (15 DEM steps + the fluid step, the driver's
  ``CoupledModel.advance``), cell-updates/s, the bytes a step moves (model and XLA's
  count, see :func:`fluid_traffic_model`) and the time against the bandwidth bound.
* ``sweep``: the sweep's own compiled path (``sweep.sharded_chunk_fn``) on a batch of
  immersed cases (amplitudes spread +-10 %), a chunk of the config's own series.
* ``analysis``: Voronoi volumes (the ray estimator, as ``vigs analyze`` runs it: vmapped
  batches of 8 on an accelerator, single snapshots on CPU) and VWGI (the lattice slots
  and the sums as two programs, as ``vigs analyze``) per snapshot of the bed.

Every timed function: ``compile_s`` = first call minus the steady call, the steady time
= best of ``repeats`` calls. Sizes follow ``jax.default_backend()``: 'gpu' (and any
accelerator) the full sizes, 'cpu' tiny ones (a dry run that checks the script). The
JSON is written (atomically) after every part and row; its keys do not depend on the
backend (:data:`SCHEMA`, checked by tests/test_device_check.py).

Sizes can be changed with DEVICE_CHECK_PLAN, a JSON merged into the plan (e.g.
'{"dry": {"batches": [0, 64]}, "fluid": {"repeats": 3}}'; keys: :data:`PLANS`).

Budget: a total deadline (``--deadline`` / DEVICE_CHECK_DEADLINE_S, 480 s by default,
counted from DEVICE_CHECK_T0 when the shell script sets it): a part or row starts only
if its predicted time and the minimum reserved for the parts after it fit; a child
still running at the deadline is killed and its part marked failed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import queue
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
TAG = "@@DC "  # prefix of the child -> parent messages on stdout

#: parts in the order they run; the child process (precision) of each
ORDER = ["packing", "dry_float32", "fluid", "sweep", "analysis", "dry_float64"]
CHILD = {"packing": "float32", "dry_float32": "float32", "fluid": "float32", "sweep": "float32",
         "analysis": "float32", "dry_float64": "float64"}

#: one LIGGGHTS core on our CPU, paper dry scene (BENCHMARKS.md; it counts 800 + 223 layer
#: spheres in its particle-steps, we count the 800 free ones)
LIGGGHTS = {"particle_steps_per_s": 1.16e7, "wall_s_per_sim_s": 8.8}
#: the whole paper VIGS run the projection is for (Table I: DEM dt 1e-5 s, a fluid step
#: every 15 DEM steps; 18 s of vibration at d/8); dt and the interval are read from paper_vigs
PAPER_RUN = {"vibration_s": 18.0, "aim_s": 15 * 60.0}

#: sizes per backend class; cpu: a dry run of every part in well under 5 minutes on 2 cores
PLANS = {
    "gpu": {
        "dry": {"scene": "paper_vdgs", "batches": [0, 1, 16, 64, 256], "steps_per_series": 250, "n_snap": 4,
                "repeats": 3, "aim_batch": 64},
        # settling stops early when its chunks have taken budget_s (recompiles after overflows)
        "packing": {"fill_fraction": 0.35, "settle_s": 0.15, "vibrate_s": 0.02, "chunk_steps": 500,
                    "budget_s": 60},
        "fluid": {"scene": "paper_vigs", "cells_per_diameter": 8, "warm_steps": 10, "repeats": 5},
        "sweep": {"scene": "demo_vigs", "cells_per_diameter": None, "cases": 64, "n_snap": 2, "repeats": 2},
        "analysis": {"voronoi_directions": 512, "voronoi_batch": 8, "mesh_spacing_d": 0.8, "repeats": 5},
        # minimum seconds a part needs to start (reserved for it by the parts before it)
        "reserve_s": {"packing": 40, "dry_float32": 60, "fluid": 50, "sweep": 50, "analysis": 30,
                      "dry_float64": 40},
    },
    "cpu": {
        "dry": {"scene": "paper_vdgs", "batches": [0, 2], "steps_per_series": 250, "n_snap": 1,
                "repeats": 2, "aim_batch": 2},
        "packing": {"fill_fraction": 0.35, "settle_s": 0.0, "vibrate_s": 0.0, "chunk_steps": 250, "budget_s": 0},
        "fluid": {"scene": "paper_vigs", "cells_per_diameter": 2, "warm_steps": 1, "repeats": 2},
        # the fluid part's scene and grid: its model and state are shared (no second init)
        "sweep": {"scene": "paper_vigs", "cells_per_diameter": 2, "cases": 2, "n_snap": 1, "repeats": 1},
        "analysis": {"voronoi_directions": 64, "voronoi_batch": 1, "mesh_spacing_d": 0.8, "repeats": 2},
        "reserve_s": {"packing": 10, "dry_float32": 10, "fluid": 10, "sweep": 10, "analysis": 10,
                      "dry_float64": 10},
    },
}

#: the JSON's keys, the same on every backend (tests/test_device_check.py compares the dry run's)
SCHEMA = {
    "top": ["aims", "backend", "bandwidth_bytes_per_s", "deadline_s", "device_count", "device_kind", "finished",
            "git_commit", "git_dirty", "host", "liggghts", "paper_run", "parts", "schema", "sizes", "sizes_class",
            "started", "status", "versions", "vigs_jax_from", "wall_s", "wheel_source"],
    "part": ["status", "wall_s"],
    "packing": ["chunks_s", "first_chunk_s", "init_s", "n_free", "n_layer", "replays", "scene", "settle_s", "state",
                "vibrate_s"],
    "dry": ["aim_batch", "precision", "rows", "scene", "state"],
    "dry_row": ["active", "batch", "capacity", "compile_s", "first_call_s", "overflow", "particle_steps_per_s",
                "per_scene_particle_steps_per_s", "precision", "replays", "scenes", "status", "steps",
                "vs_liggghts_particle_steps", "vs_liggghts_wall", "wall_s", "wall_s_per_sim_s",
                "wall_s_per_sim_s_per_scene"],
    "fluid": ["bandwidth_limit_s", "bandwidth_limit_s_xla", "bytes_per_step_model", "bytes_per_step_xla",
              "cell_updates_per_s", "cells", "cells_per_diameter", "coupled_step_compile_s", "coupled_step_s",
              "coupling_interval", "dt_fluid", "fluid_step_compile_s", "fluid_step_s", "grid",
              "ib_iterations", "n_spheres", "scene", "state", "times_bandwidth_limit", "times_bandwidth_limit_xla",
              "traffic_model"],
    "sweep": ["case_steps_per_s", "cases", "cells_per_diameter", "compile_s", "grid", "ms_per_case_step", "scene",
              "state", "steps", "wall_s_per_sim_s_per_case", "wall_s_steady"],
    "analysis": ["mesh_points", "n_cells", "voronoi_batch", "voronoi_compile_s", "voronoi_directions",
                 "voronoi_retries", "voronoi_s_per_snapshot", "vwgi_compile_s", "vwgi_fields", "vwgi_h_candidates",
                 "vwgi_s_per_snapshot"],
    "aims": ["dem_batch_vs_liggghts", "fluid_bandwidth", "paper_run_projection"],
    "aim_dem": ["batch", "precision", "per_scene_particle_steps_per_s", "ratio_particle_steps", "ratio_wall",
                "wall_s_per_sim_s_per_scene"],
    "aim_fluid": ["bandwidth_bytes_per_s", "bytes_per_step_model", "bytes_per_step_xla", "cells_per_diameter",
                  "fluid_step_s", "limit_s", "limit_s_xla", "times_limit", "times_limit_xla"],
    "aim_run": ["aim_s", "cells_per_diameter", "coupled_step_s", "coupling_interval", "dem_dt", "fluid_steps",
                "meets_aim", "paper_size", "projected_min", "projected_s", "vibration_s"],
}


# ============================================================ shared helpers

def now() -> float:
    return time.time()


def one_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0] if msg else ''}"[:300]


def finite(x):
    """A float for the JSON: None where not finite."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def merged(plan: dict, over: dict) -> dict:
    """``plan`` with ``over`` merged in (nested dicts recursively; DEVICE_CHECK_PLAN, e.g.
    '{"dry": {"batches": [0, 64]}}'); an unknown key is refused."""
    out = dict(plan)
    for k, v in over.items():
        if k not in plan:
            raise KeyError(f"DEVICE_CHECK_PLAN: no size {k!r} (known: {sorted(plan)})")
        out[k] = merged(plan[k], v) if isinstance(v, dict) and isinstance(plan[k], dict) else v
    return out


def fluid_traffic_model(shape, n_spheres: int, n_force: int, block: int, itemsize: int, iterations: int = 1) -> dict:
    """Bytes one fluid step (fluid/ib_step.py, the "cfdem" blend, no sub-steps) must move
    through memory, counted as arrays read + written by each pass, each pass taken as one
    fused kernel that reads its inputs and writes its outputs once.

    A = one grid array (nx ny nz cells of ``itemsize`` bytes; the face arrays are taken
    at the grid's size, the ghost layers neglected). Per stage (reads + writes, in A):

    * geometry: scatter target (7 fields zeroed, read and written where touched: 7 W),
      correction coefficients (per face component S, S_wall, A_c, B_c1, B_c2 read and
      T_c, R_c written: 15 R + 6 W), fluid fraction (2 R + 1 W): 31 A;
    * padded velocity (3 R + 3 W) and the predictor (3 R + 3 W): 12 A;
    * each projection (``iterations`` + 1): divergence (3 R + 1 W), the Poisson solve's
      six dense axis products (1 R + 1 W each) and the eigenvalue scaling (2 R), the
      gradient update (4 R + 3 W): 25 A;
    * each correction pass: velocity blend (9 R + 3 W) and its impulse sum (6 R): 18 A;
    * pressure update (2 R + 1 W), CFL and finiteness maxima (4 R): 7 A;

    plus the per-sphere entries: the covered cells (P K^3 entries of flat index,
    offset (3) and fraction, written once and read by the scatter, 5 + 5 values),
    the scattered values (7 per entry) and the force's (K+3)^3 blocks of u and p (4
    fields copied: read + written, then read by the stencils) for the ``n_force``
    free spheres. Matrices of the Poisson solve (n x n per axis) are neglected.
    Returns each stage's bytes and their total (``total``).
    """
    cells = int(shape[0]) * int(shape[1]) * int(shape[2])
    a = cells * itemsize
    k3 = block ** 3
    entries = n_spheres * k3
    stages = {
        "geometry_fields": 31 * a,
        "predictor": 12 * a,
        "projections": 25 * a * (iterations + 1),
        "corrections": 18 * a * iterations,
        "pressure_and_checks": 7 * a,
        "sphere_entries": (10 + 7) * entries * itemsize,
        "force_blocks": 3 * 4 * n_force * (block + 3) ** 3 * itemsize,
    }
    stages["total"] = sum(stages.values())
    return stages


# ============================================================ child (one precision)

class Child:
    """The parts of one precision, run in this process; messages to the parent on stdout."""

    def __init__(self, precision: str, parts, deadline: float, later: dict, work: str, sizes: str,
                 bandwidth: float):
        self.precision, self.parts, self.deadline = precision, parts, deadline
        self.later, self.work, self.sizes_arg, self.bandwidth = later, work, sizes, bandwidth
        self.cache = {}

    # ---- messages
    def send(self, kind: str, **kw):
        sys.stdout.write(TAG + json.dumps({"type": kind, **kw}) + "\n")
        sys.stdout.flush()

    def log(self, msg: str):
        print(f"[{self.precision} {time.strftime('%H:%M:%S')}] {msg}", flush=True)

    def left(self) -> float:
        return self.deadline - now()

    def fits(self, part: str, need: float) -> bool:
        """Whether ``need`` seconds and the minimum of every part still to run after ``part``
        (``later[part]``, this child's or another's) fit before the deadline."""
        reserve = sum(self.plan["reserve_s"][q] for q in self.later.get(part, []))
        return self.left() >= need + reserve

    # ---- setup
    def start(self):
        import vigs_jax  # noqa: F401  (XLA flags, before jax)
        from vigs_jax._platform import set_precision

        set_precision(self.precision)
        import jax

        backend = jax.default_backend()
        self.cls = self.sizes_arg if self.sizes_arg in PLANS else ("cpu" if backend == "cpu" else "gpu")
        self.plan = merged(PLANS[self.cls], json.loads(os.environ.get("DEVICE_CHECK_PLAN") or "{}"))
        dev = jax.devices()[0]
        try:
            import jaxlib
            jaxlib_v = getattr(jaxlib, "__version__", None) or jaxlib.version.__version__
        except Exception:  # noqa: BLE001
            jaxlib_v = None
        self.send("meta", backend=backend, device_kind=str(dev.device_kind), device_count=jax.device_count(),
                  sizes_class=self.cls, jax=jax.__version__, jaxlib=jaxlib_v,
                  vigs_jax_path=os.path.dirname(vigs_jax.__file__), plan=self.plan)

    def run(self):
        self.start()
        for part in self.parts:
            need = self.plan["reserve_s"][part]
            if not self.fits(part, need):
                self.send("part", part=part, data={"status": "skipped: budget", "wall_s": 0.0})
                self.log(f"{part}: skipped (budget: {self.left():.0f} s left)")
                continue
            self.send("start", part=part)
            self.log(f"{part}: start ({self.left():.0f} s left)")
            t0 = now()
            try:
                data = getattr(self, "part_" + part.split("_")[0])(part)
                data = {"status": "ok", **data}
            except Exception as e:  # noqa: BLE001  (one failing part never loses the others)
                import traceback

                traceback.print_exc()
                data = {"status": "failed: " + one_line(e)}
            data["wall_s"] = now() - t0
            self.send("part", part=part, data=data)
            self.log(f"{part}: {data['status']} in {data['wall_s']:.1f} s")

    # ---- the bed
    def packing_arrays(self):
        """(pos, vel, omega) of the bed: this process's packing, else the file the float32
        child wrote, else a fresh insertion (the CPU recipe)."""
        import numpy as np

        if "packing" in self.cache:
            return self.cache["packing"][1]
        path = os.path.join(self.work, "packing.npz")
        if os.path.exists(path):
            z = np.load(path)
            self.cache["packing_state"] = str(z["state"])
            return z["pos"], z["vel"], z["omega"]
        cfg, dem, params = self.dry_model()
        state, info = self.make_bed(cfg, dem, params, 0.0, 0.0, 250)
        self.cache["packing_state"] = info["state"]
        self.cache["packing"] = (state, (np.asarray(state.pos), np.asarray(state.vel), np.asarray(state.omega)))
        return self.cache["packing"][1]

    def dry_model(self, name=None):
        import jax
        import jax.numpy as jnp

        from vigs_jax import build, config

        name = name or self.plan["dry"]["scene"]
        key = ("dry", name)
        if key not in self.cache:
            cfg = config.load(name, {"precision": self.precision,
                                     "initial": {"fill_fraction": self.plan["packing"]["fill_fraction"]}})
            dem = build(cfg.scene)
            self.cache[key] = (cfg, dem, jax.tree_util.tree_map(jnp.asarray, cfg.params))
        return self.cache[key]

    def make_bed(self, cfg, dem, params, settle_s: float, vibrate_s: float, chunk_steps: int, budget_s: float = 0.0):
        """A seeded insertion, settled with the layer at rest for ``settle_s`` and vibrated
        for ``vibrate_s`` (whole chunks of ``chunk_steps``), buffers fitted after each chunk
        as the driver does; settling stops early once the chunks have taken ``budget_s``."""
        import jax
        import jax.numpy as jnp

        from vigs_jax.dem.geometry import random_insertion
        from vigs_jax.packing import insertion_floor
        from vigs_jax.run import advance

        sc = cfg.scene
        pos = random_insertion(sc.n_particles, sc.radius, sc.cyl_radius, insertion_floor(sc),
                               cfg.run.fill_fraction, cfg.run.seed)
        t = now()
        state = dem.init_state(pos, params)
        jax.block_until_ready(state.pos)
        t_init = now() - t
        dt = float(cfg.time.dt)
        n_snap = max(1, chunk_steps // 250)
        replays, t_first, t_chunks = 0, None, 0.0
        p0 = params.replace(amplitude=jnp.zeros_like(params.amplitude))
        done = []
        for dur, p in ((settle_s, p0), (vibrate_s, params)):
            k = 0
            for k in range(1, int(round(dur / (250 * n_snap * dt))) + 1):
                if p is p0 and t_chunks > budget_s:
                    k -= 1
                    break
                t = now()
                state, _, _, r = advance(dem, state, p, 250, 1, n_snap)
                jax.block_until_ready(state.pos)
                t_first = now() - t if t_first is None else t_first
                replays += r
                state = dem.fit(state, p)
                t_chunks += now() - t
            done.append(k * 250 * n_snap * dt)
        settled, vibrated = done
        if settled or vibrated:
            desc = (f"seeded insertion (fill fraction {cfg.run.fill_fraction}), {settled:.3g} s settled with the "
                    f"layer at rest, {vibrated:.3g} s vibrated")
        else:
            desc = f"seeded insertion (fill fraction {cfg.run.fill_fraction}), at rest, not settled"
        return state, {"state": desc, "replays": replays, "first_chunk_s": t_first, "chunks_s": t_chunks,
                       "init_s": t_init, "settled_s": settled, "vibrated_s": vibrated}

    # ---- parts
    def part_packing(self, part):
        import numpy as np

        pk = self.plan["packing"]
        cfg, dem, params = self.dry_model()
        state, info = self.make_bed(cfg, dem, params, pk["settle_s"], pk["vibrate_s"], pk["chunk_steps"],
                                    pk["budget_s"])
        arrays = (np.asarray(state.pos), np.asarray(state.vel), np.asarray(state.omega))
        self.cache["packing"] = (state, arrays)
        self.cache["packing_state"] = info["state"]
        np.savez(os.path.join(self.work, "packing.npz.tmp.npz"), pos=arrays[0], vel=arrays[1], omega=arrays[2],
                 state=info["state"])
        os.replace(os.path.join(self.work, "packing.npz.tmp.npz"), os.path.join(self.work, "packing.npz"))
        return {"scene": self.plan["dry"]["scene"], "state": info["state"], "settle_s": info["settled_s"],
                "vibrate_s": info["vibrated_s"], "replays": info["replays"], "n_free": int(cfg.scene.n_particles),
                "n_layer": int(dem.wall_sites.shape[0]),
                # init_state (its eager ops compile), all chunks, and the first chunk (its compile and run;
                # None without a chunk: insertion only)
                "init_s": info["init_s"], "chunks_s": info["chunks_s"], "first_chunk_s": finite(info["first_chunk_s"])}

    def part_dry(self, part):
        import jax
        import jax.numpy as jnp
        import numpy as np

        from vigs_jax.run import advance, chunk_fn

        pl = self.plan["dry"]
        cfg, dem, params = self.dry_model()
        if "packing" not in self.cache:
            pos, vel, omega = self.packing_arrays()  # the float32 child's bed (a file), or one made here
        if "packing" in self.cache:
            state = self.cache["packing"][0]
        else:
            state = dem.fit(dem.init_state(pos, params, vel=vel, omega=omega), params)
            self.cache["packing_state"] = (self.cache.get("packing_state") or "") + \
                f"; made again in {self.precision} from its positions and velocities, layer at phase 0"
        state = dem.canonical(state)
        sps, n_snap = pl["steps_per_series"], pl["n_snap"]
        steps = sps * n_snap
        dt = float(cfg.time.dt)
        n_free = int(cfg.scene.n_particles)
        self.send("part", part=part, data={"status": "running", "scene": pl["scene"], "precision": self.precision,
                                           "state": self.cache.get("packing_state"), "aim_batch": pl["aim_batch"],
                                           "rows": []})
        prev = None
        for b in pl["batches"]:
            scenes = max(b, 1)
            if prev is None:
                need = self.plan["reserve_s"][part]
            else:  # the last row's compile plus warm-up and repeats at this batch's size
                need = prev["compile_s"] + (pl["repeats"] + 1) * prev["wall_s"] * scenes / prev["scenes"]
            if not self.fits(part, need):
                row = {"batch": b, "scenes": scenes, "precision": self.precision, "status": "skipped: budget"}
                self.send("row", part=part, row=row)
                self.log(f"{part} batch {b}: skipped (needs ~{need:.0f} s, {self.left():.0f} s left)")
                continue
            try:
                if b == 0:
                    st, pr = state, params
                else:
                    amps = np.linspace(0.9, 1.1, b) * float(cfg.params.amplitude) if b > 1 else \
                        [float(cfg.params.amplitude)]
                    pr = jax.tree_util.tree_map(lambda x: jnp.stack([x] * b), params)
                    pr = pr.replace(amplitude=jnp.asarray(amps, params.amplitude.dtype))
                    st = dem.stack([state] * b)
                fn = chunk_fn(dem, sps, 1, n_snap, b > 0)
                t = now()  # first call: compile, run, and replays if a buffer overflowed
                st, _, _, replays = advance(dem, st, pr, sps, 1, n_snap, batched=b > 0)
                jax.block_until_ready(st.pos)
                first = now() - t
                wall = math.inf
                for _ in range(pl["repeats"]):
                    t = now()
                    new, _ = fn(st, pr)
                    jax.block_until_ready(new.pos)
                    wall = min(wall, now() - t)
                row = {"batch": b, "scenes": scenes, "precision": self.precision, "status": "ok", "steps": steps,
                       "first_call_s": first, "compile_s": first - wall, "replays": int(replays), "wall_s": wall,
                       "particle_steps_per_s": n_free * steps * scenes / wall,
                       "per_scene_particle_steps_per_s": n_free * steps / wall,
                       "wall_s_per_sim_s": wall / (steps * dt),
                       "wall_s_per_sim_s_per_scene": wall / (steps * dt) / scenes,
                       "capacity": int(new.nbr.idx.shape[-1]), "active": int(new.pair_active.shape[-1]),
                       "overflow": bool(np.any(np.asarray(new.error) & 1))}
                row["vs_liggghts_particle_steps"] = row["per_scene_particle_steps_per_s"] / LIGGGHTS["particle_steps_per_s"]
                row["vs_liggghts_wall"] = LIGGGHTS["wall_s_per_sim_s"] / row["wall_s_per_sim_s_per_scene"]
                prev = row
                del st, new
            except Exception as e:  # noqa: BLE001
                import traceback

                traceback.print_exc()
                row = {"batch": b, "scenes": scenes, "precision": self.precision, "status": "failed: " + one_line(e)}
            self.send("row", part=part, row=row)
            self.log(f"{part} batch {b}: {row['status']}" + (
                f", {row['wall_s']:.3f} s / {steps} steps, compile {row['compile_s']:.1f} s, "
                f"{row['per_scene_particle_steps_per_s']:.3g} particle-steps/s per scene" if row["status"] == "ok" else ""))
        return {"scene": pl["scene"], "precision": self.precision, "state": self.cache.get("packing_state"),
                "aim_batch": pl["aim_batch"]}  # rows: sent one by one (the parent keeps them)

    def immersed(self, name, cpd):
        """(cfg, model, params, state, description) of an immersed scene: the packing's bed
        where the scene is the paper's, else a seeded insertion of its own (not settled: a
        settling would cost this scene's DEM compile and its replays)."""
        import jax
        import jax.numpy as jnp

        from vigs_jax import build, config

        key = ("immersed", name, cpd)
        if key in self.cache:
            return self.cache[key]
        over = {"precision": self.precision, "initial": {"fill_fraction": self.plan["packing"]["fill_fraction"]}}
        if cpd:
            over["fluid"] = {"cells_per_diameter": cpd}
        if name == "demo_vigs":
            over["vibration"] = {"ramp_cycles": 0.0}
        cfg = config.load(name, over)
        model = build(cfg.scene)
        params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
        if name == "paper_vigs" and "packing" in self.cache:  # the dry state itself: no second init
            state = model.fit(model.from_dry(self.cache["packing"][0], params), params)
            desc = "the packing part's bed, immersed in liquid at rest"
        elif name == "paper_vigs":
            pos, vel, omega = self.packing_arrays()
            state = model.fit(model.init_state(pos, params, vel=vel, omega=omega), params)
            desc = "the packing part's bed (made again from its positions and velocities), immersed in liquid at rest"
        else:
            dstate, info = self.make_bed(cfg, model.dry_model, params, 0.0, 0.0, 250)
            state = model.fit(model.from_dry(dstate, params), params)
            desc = info["state"] + ", immersed in liquid at rest"
        self.cache[key] = (cfg, model, params, state, desc)
        return self.cache[key]

    def part_fluid(self, part):
        import jax

        from vigs_jax.fluid.ib import block_size

        pl = self.plan["fluid"]
        cfg, model, params, state, desc = self.immersed(pl["scene"], pl["cells_per_diameter"])
        n_c = model.n_couple
        coupled = jax.jit(lambda s, p: model.advance(s, p, n_c))
        t = now()
        s = jax.block_until_ready(coupled(state, params))
        t_first_c = now() - t
        for _ in range(pl["warm_steps"] - 1):  # a moving field
            s = coupled(s, params)
        s = jax.block_until_ready(s)
        fl = jax.jit(lambda x, p: model.fluid_step(x, p))
        t = now()
        compiled = fl.lower(s, params).compile()  # AOT: XLA's byte count of the same program
        out = jax.block_until_ready(compiled(s, params))
        t_first_f = now() - t
        del out
        t_fluid = t_coupled = math.inf
        for _ in range(pl["repeats"]):
            t = now()
            jax.block_until_ready(compiled(s, params))
            t_fluid = min(t_fluid, now() - t)
        for _ in range(pl["repeats"]):
            t = now()
            jax.block_until_ready(coupled(s, params))
            t_coupled = min(t_coupled, now() - t)
        xla_bytes = None
        try:
            ca = compiled.cost_analysis()
            ca = ca[0] if isinstance(ca, (list, tuple)) else ca
            xla_bytes = finite(ca.get("bytes accessed"))
        except Exception as e:  # noqa: BLE001
            self.log(f"fluid: no XLA cost analysis ({one_line(e)})")
        g = model.grid
        sc = cfg.scene
        itemsize = 8 if self.precision == "float64" else 4
        n_sph = int(sc.n_particles + model.wall_sites.shape[0])
        traffic = fluid_traffic_model(g.shape, n_sph, int(sc.n_particles), block_size(sc.radius, g.dx), itemsize,
                                      sc.fluid.ib_iterations)
        dt_f = float(cfg.time.dt) * n_c
        limit = traffic["total"] / self.bandwidth
        limit_x = None if xla_bytes is None else xla_bytes / self.bandwidth
        return {"scene": pl["scene"], "cells_per_diameter": cfg.fluid.cells_per_diameter, "grid": list(g.shape),
                "cells": int(g.size), "n_spheres": n_sph, "ib_iterations": int(sc.fluid.ib_iterations),
                "coupling_interval": int(n_c), "dt_fluid": dt_f,
                "state": f"{desc}, then {pl['warm_steps']} coupled steps",
                "fluid_step_s": t_fluid, "fluid_step_compile_s": t_first_f - t_fluid,
                "coupled_step_s": t_coupled, "coupled_step_compile_s": t_first_c - t_coupled,
                "cell_updates_per_s": g.size / t_fluid,
                "bytes_per_step_model": traffic["total"], "bytes_per_step_xla": xla_bytes, "traffic_model": traffic,
                "bandwidth_limit_s": limit, "bandwidth_limit_s_xla": limit_x,
                "times_bandwidth_limit": t_fluid / limit,
                "times_bandwidth_limit_xla": None if limit_x is None else t_fluid / limit_x}

    def part_sweep(self, part):
        import jax
        import numpy as np

        from vigs_jax.sweep import _globalize, case_mesh, sharded_chunk_fn

        pl = self.plan["sweep"]
        cfg, model, params, state, desc = self.immersed(pl["scene"], pl["cells_per_diameter"])
        mesh = case_mesh()
        b = pl["cases"]
        b -= b % mesh.devices.size
        p0 = jax.tree_util.tree_map(np.asarray, params)
        amps = np.linspace(0.9, 1.1, b) * float(p0.amplitude)
        pb = jax.tree_util.tree_map(lambda *x: np.stack(x), *[p0.replace(amplitude=np.asarray(a, p0.amplitude.dtype))
                                                              for a in amps])
        sg, pg = _globalize(model.stack([state] * b), mesh), _globalize(pb, mesh)
        sps, spp = cfg.steps_per_series(), cfg.series_per_snapshot()
        fn = sharded_chunk_fn(model, sps, spp, pl["n_snap"], mesh)
        steps = sps * spp * pl["n_snap"]
        t = now()
        jax.block_until_ready(fn(sg, pg))
        first = now() - t
        wall = math.inf
        for _ in range(pl["repeats"]):
            t = now()
            jax.block_until_ready(fn(sg, pg))
            wall = min(wall, now() - t)
        dt = float(cfg.time.dt)
        return {"scene": pl["scene"], "cells_per_diameter": cfg.fluid.cells_per_diameter,
                "grid": list(model.grid.shape), "cases": b, "steps": steps, "state": desc,
                "compile_s": first - wall, "wall_s_steady": wall, "case_steps_per_s": b * steps / wall,
                "ms_per_case_step": 1e3 * wall / (b * steps), "wall_s_per_sim_s_per_case": wall / (steps * dt) / b}

    def part_analysis(self, part):
        import jax
        import jax.numpy as jnp
        import numpy as np

        from vigs_jax.analysis import voronoi_rays, vwgi

        pl = self.plan["analysis"]
        cfg, dem, params = self.dry_model()
        pos, vel, omega = self.packing_arrays()
        sc = cfg.scene
        d, R, H = sc.diameter, sc.cyl_radius, sc.cyl_height
        n = int(sc.n_particles)
        phase = jnp.zeros((3,), jnp.dtype(sc.dtype))
        gen = np.asarray(dem.all_positions(jnp.asarray(pos, phase.dtype), phase, params), np.float32)
        per = pl["voronoi_batch"]
        one = voronoi_rays.make_ray_voronoi(n, R, 0.0, H, directions=pl["voronoi_directions"], batched=per > 1)
        g = jnp.asarray(np.repeat(gen[None], per, 0) if per > 1 else gen)

        def timed(fn, *args):
            t = now()
            out = jax.block_until_ready(fn(*args))
            first = now() - t
            best = math.inf
            for _ in range(pl["repeats"]):
                t = now()
                jax.block_until_ready(fn(*args))
                best = min(best, now() - t)
            return out, first, best

        vols, v_first, v_best = timed(one, g)
        vol = jnp.asarray(np.asarray(vols)[0] if per > 1 else np.asarray(vols))[:n]
        y_wall = sc.wall_height if sc.wall_layer else 0.0
        mesh = vwgi.cylinder_mesh(R, y_wall, H, pl["mesh_spacing_d"] * d)
        hs = vwgi.h_candidates(d)
        lattice = vwgi.MeshLattice(mesh, pl["mesh_spacing_d"] * d, float(hs.max()))
        slots = jax.jit(lattice.slots)
        sums = jax.jit(lambda pt, r2, x, v, y: vwgi.interpolate_on_slots(lattice, pt, r2, x, v, y, hs))
        x = jnp.asarray(pos, jnp.float32)
        ek = 0.5 * np.sum(vel ** 2, axis=-1, keepdims=True)
        yv = jnp.asarray(np.concatenate([vel, ek, np.full((n, 1), 0.6)], 1), jnp.float32)  # u, E_K, C
        _, w_first, w_best = timed(lambda x, v, y: sums(*slots(x), x, v, y), x, vol.astype(jnp.float32), yv)
        return {"n_cells": n, "voronoi_directions": pl["voronoi_directions"], "voronoi_batch": per,
                "voronoi_s_per_snapshot": v_best / per, "voronoi_compile_s": v_first - v_best,
                "voronoi_retries": int(one.retries), "mesh_points": int(mesh.shape[0]),
                "vwgi_h_candidates": int(len(hs)), "vwgi_fields": int(yv.shape[1]),
                "vwgi_s_per_snapshot": w_best, "vwgi_compile_s": w_first - w_best}


def child_main(a):
    deadline = float(os.environ["DEVICE_CHECK_DEADLINE"])
    later = json.loads(os.environ.get("DEVICE_CHECK_LATER", "{}"))
    Child(a.child, a.parts, deadline, later, a.work, a.sizes, a.bandwidth).run()


# ============================================================ parent (no jax here)

def dist_version(name: str):
    from importlib import metadata

    try:
        return metadata.version(name)
    except Exception:  # noqa: BLE001
        return None


def git_info():
    try:
        c = subprocess.run(["git", "-C", REPO, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=20)
        if c.returncode:
            return None, None
        d = subprocess.run(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, timeout=20)
        return c.stdout.strip(), bool(d.stdout.strip())
    except Exception:  # noqa: BLE001
        return None, None


class Parent:
    def __init__(self, a):
        self.a = a
        self.t0 = float(os.environ.get("DEVICE_CHECK_T0") or now())
        self.deadline = self.t0 + a.deadline
        os.makedirs(a.out, exist_ok=True)
        self.path = os.path.join(a.out, "device_check.json")
        import tempfile

        self.work = tempfile.mkdtemp(prefix="device_check_")  # the packing shared by the children
        commit, dirty = git_info()
        wheel = None
        src = os.path.join(REPO, ".whl", "SOURCE")
        if os.path.exists(src):
            with open(src) as fh:
                wheel = fh.read().strip()
        import platform

        self.res = {
            "schema": 1, "status": "running", "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(self.t0)),
            "finished": None, "wall_s": None, "deadline_s": a.deadline, "git_commit": commit, "git_dirty": dirty,
            "wheel_source": wheel, "vigs_jax_from": None,
            "host": {"machine": platform.machine(), "processor": platform.processor(), "cpus": os.cpu_count(),
                     "python": platform.python_version()},
            "versions": {k: dist_version(k) for k in ("jax", "jaxlib", "jax-md", "jax-cfd", "vigs-jax", "numpy",
                                                      "jax-cuda13-plugin", "jax-cuda12-plugin")},
            "backend": None, "device_kind": None, "device_count": None, "sizes_class": None, "sizes": None,
            "bandwidth_bytes_per_s": a.bandwidth, "liggghts": LIGGGHTS, "paper_run": PAPER_RUN,
            "parts": {p: {"status": "pending", "wall_s": 0.0} for p in a.parts}, "aims": {},
        }
        self.current = {}  # child -> part running
        self.started = {}  # part -> when it started
        self.lock = threading.Lock()
        self.write()

    def write(self):
        with self.lock:
            self.res["wall_s"] = now() - self.t0
            self.res["aims"] = aims(self.res)
            tmp = self.path + ".tmp"
            with open(tmp, "w") as fh:
                json.dump(self.res, fh, indent=1, default=str)
            os.replace(tmp, self.path)

    def spawn(self, prec, parts, q, later):
        env = dict(os.environ, DEVICE_CHECK_DEADLINE=str(self.deadline - 15.0), DEVICE_CHECK_LATER=json.dumps(later),
                   PYTHONUNBUFFERED="1")
        cmd = [sys.executable, os.path.abspath(__file__), "--child", prec, "--work", self.work, "--sizes",
               self.a.sizes, "--bandwidth", str(self.a.bandwidth), "--parts", *parts]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, bufsize=1)

        def reader():
            for line in p.stdout:
                q.put((prec, line))
            q.put((prec, None))

        threading.Thread(target=reader, daemon=True).start()
        return p

    def handle(self, prec, msg, state):
        kind = msg["type"]
        with self.lock:
            if kind == "meta":
                for k in ("backend", "device_kind", "device_count", "sizes_class"):
                    self.res[k] = msg[k]
                self.res["versions"]["jax"], self.res["versions"]["jaxlib"] = msg["jax"], msg["jaxlib"]
                self.res["sizes"] = msg["plan"]
                self.res["vigs_jax_from"] = msg["vigs_jax_path"]
                state["meta"] = state[prec] = msg
            elif kind == "start":
                self.current[prec] = msg["part"]
                self.started[msg["part"]] = now()
                self.res["parts"][msg["part"]] = {"status": "running", "wall_s": 0.0}
            elif kind == "part":
                old = self.res["parts"].get(msg["part"], {})
                new = dict(msg["data"])
                if "rows" in old and "rows" not in new:
                    new["rows"] = old["rows"]
                if new["status"] != "running":
                    self.current.pop(prec, None)
                    rows = old.get("rows", [])
                    bad = [r for r in rows if r.get("status", "").startswith("failed")]
                    if new["status"] == "ok" and bad:  # a row that failed fails its part (skipped ones do not)
                        new["status"] = f"failed: batch {bad[0]['batch']}: {bad[0]['status'][len('failed: '):]}"
                self.res["parts"][msg["part"]] = new
            elif kind == "row":
                self.res["parts"][msg["part"]].setdefault("rows", []).append(msg["row"])
        self.write()

    def run_children(self, groups, parallel: bool):
        """Run the children of ``groups`` [(precision, parts)]: all at once if ``parallel``
        (CPU dry run), else one after another; a child that dies is restarted for its
        remaining parts while the budget lasts."""
        q = queue.Queue()
        pending = list(groups)
        running = {}
        state = {}

        def start(prec, parts):
            # the parts still to run after each of this child's: its own later ones, and the
            # other children's unless they run at the same time (parallel)
            together = parallel and state.get("meta", {}).get("backend") == "cpu"
            todo = [p for p in self.a.parts if self.res["parts"][p]["status"] == "pending"]
            later = {p: [x for x in todo[todo.index(p) + 1:] if not together or CHILD[x] == prec] for p in parts}
            running[prec] = (self.spawn(prec, parts, q, later), list(parts))
            print(f"[device_check] child {prec}: {' '.join(parts)}", flush=True)

        prec, parts = pending.pop(0)
        start(prec, parts)
        while running:
            try:
                who, line = q.get(timeout=1.0)
            except queue.Empty:
                who, line = None, None
            if now() > self.deadline:  # past the deadline: stop every child
                for w, (p, parts) in list(running.items()):
                    p.kill()
                    cur = self.current.pop(w, None)
                    if cur:
                        with self.lock:
                            self.res["parts"][cur].update(status="failed: killed at the deadline",
                                                          wall_s=now() - self.started[cur])
                    for part in parts:
                        if self.res["parts"][part]["status"] in ("pending", "running"):
                            self.res["parts"][part] = {"status": "skipped: budget", "wall_s": 0.0}
                    running.pop(w)
                self.write()
                break
            if who is None:
                continue
            if line is None:  # that child's output ended
                p, parts = running.pop(who)
                rc = p.wait()
                cur = self.current.pop(who, None)
                left = [x for x in parts if self.res["parts"][x]["status"] in ("pending", "running")]
                if cur is not None:
                    with self.lock:
                        self.res["parts"][cur].update(status=f"failed: child exited with {rc} during the part",
                                                      wall_s=now() - self.started[cur])
                    left = [x for x in left if x != cur]
                    self.write()
                if rc and not state.get(who):  # died before it could start jax: no retry
                    for x in left:
                        self.res["parts"][x] = {"status": f"failed: child exited with {rc} at start", "wall_s": 0.0}
                    left = []
                if left and now() < self.deadline - 30:
                    start(who, left)
                elif left:
                    for x in left:
                        self.res["parts"][x] = {"status": "skipped: budget", "wall_s": 0.0}
                self.write()
                if pending and not running:
                    start(*pending.pop(0))
                continue
            if line.startswith(TAG):
                try:
                    msg = json.loads(line[len(TAG):])
                except json.JSONDecodeError:
                    print(line, end="", flush=True)
                    continue
                self.handle(who, msg, state)
                if msg["type"] == "meta":
                    if parallel and msg["backend"] == "cpu":
                        while pending:
                            start(*pending.pop(0))
            else:
                print(line, end="", flush=True)

    def main(self):
        groups = []
        for prec in ("float32", "float64"):
            parts = [p for p in self.a.parts if CHILD[p] == prec]
            if parts:
                groups.append((prec, parts))
        try:
            self.run_children(groups, parallel=not self.a.sequential)
        finally:
            self.res["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
            sts = [v["status"] for v in self.res["parts"].values()]
            sts += [r.get("status") for v in self.res["parts"].values() for r in v.get("rows", [])]
            self.res["status"] = "complete" if all(s == "ok" for s in sts) else "incomplete"
            self.write()
            import shutil

            shutil.rmtree(self.work, ignore_errors=True)
        print(summary(self.res), flush=True)
        print(f"[device_check] wrote {self.path} ({self.res['wall_s']:.0f} s)", flush=True)
        return 0


def aims(res) -> dict:
    """The three aims from the parts (None where a part did not run)."""
    parts = res["parts"]
    dem = dict.fromkeys(SCHEMA["aim_dem"])
    d32 = parts.get("dry_float32", {})
    want = d32.get("aim_batch")
    for r in d32.get("rows", []):
        if r.get("status") == "ok" and r.get("batch") == want:
            dem.update(batch=want, precision=r["precision"],
                       per_scene_particle_steps_per_s=r["per_scene_particle_steps_per_s"],
                       wall_s_per_sim_s_per_scene=r["wall_s_per_sim_s_per_scene"],
                       ratio_particle_steps=r["vs_liggghts_particle_steps"], ratio_wall=r["vs_liggghts_wall"])
    fl = parts.get("fluid", {})
    ok = fl.get("status") == "ok"
    flu = dict.fromkeys(SCHEMA["aim_fluid"])
    flu["bandwidth_bytes_per_s"] = res["bandwidth_bytes_per_s"]
    run = dict.fromkeys(SCHEMA["aim_run"])
    run.update(vibration_s=PAPER_RUN["vibration_s"], aim_s=PAPER_RUN["aim_s"])
    if ok:
        flu.update(cells_per_diameter=fl["cells_per_diameter"], fluid_step_s=fl["fluid_step_s"],
                   bytes_per_step_model=fl["bytes_per_step_model"], bytes_per_step_xla=fl["bytes_per_step_xla"],
                   limit_s=fl["bandwidth_limit_s"], limit_s_xla=fl["bandwidth_limit_s_xla"],
                   times_limit=fl["times_bandwidth_limit"], times_limit_xla=fl["times_bandwidth_limit_xla"])
        dem_dt = fl["dt_fluid"] / fl["coupling_interval"]
        n_f = int(round(PAPER_RUN["vibration_s"] / fl["dt_fluid"]))
        proj = n_f * fl["coupled_step_s"]
        run.update(cells_per_diameter=fl["cells_per_diameter"], coupled_step_s=fl["coupled_step_s"],
                   coupling_interval=fl["coupling_interval"], dem_dt=dem_dt, fluid_steps=n_f, projected_s=proj,
                   projected_min=proj / 60.0, meets_aim=bool(proj < PAPER_RUN["aim_s"]),
                   paper_size=bool(fl["cells_per_diameter"] == 8 and fl["scene"] == "paper_vigs"))
    return {"dem_batch_vs_liggghts": dem, "fluid_bandwidth": flu, "paper_run_projection": run}


def summary(res) -> str:
    out = [f"device_check: backend {res['backend']} ({res['device_kind']}), sizes {res['sizes_class']}, "
           f"{res['wall_s']:.0f} s, {res['status']}"]
    for name, p in res["parts"].items():
        out.append(f"  {name:12s} {p['status']:20s} {p.get('wall_s', 0.0):7.1f} s")
        for r in p.get("rows", []):
            if r.get("status") == "ok":
                out.append(f"    batch {r['batch']:>4}: {r['per_scene_particle_steps_per_s']:.3g} particle-steps/s "
                           f"per scene, {r['wall_s_per_sim_s_per_scene']:.3g} wall s/sim s per scene, "
                           f"compile {r['compile_s']:.1f} s")
            else:
                out.append(f"    batch {r['batch']:>4}: {r['status']}")
    a = res["aims"]
    if a.get("fluid_bandwidth", {}).get("fluid_step_s"):
        f = a["fluid_bandwidth"]
        out.append(f"  fluid step {1e3 * f['fluid_step_s']:.2f} ms at d/{f['cells_per_diameter']}: "
                   f"{f['times_limit']:.1f}x the bandwidth bound ({f['bytes_per_step_model'] / 1e9:.2f} GB/step model)")
    r = a.get("paper_run_projection", {})
    if r.get("projected_s"):
        out.append(f"  paper VIGS run (18 s) projected {r['projected_min']:.1f} min from the coupled step at "
                   f"d/{r['cells_per_diameter']} (aim {r['aim_s'] / 60:.0f} min: {'met' if r['meets_aim'] else 'not met'}"
                   f"{'' if r['paper_size'] else '; not the paper grid'})")
    dm = a.get("dem_batch_vs_liggghts", {})
    if dm.get("ratio_wall"):
        out.append(f"  dry batch {dm['batch']}: {dm['ratio_wall']:.2f}x one LIGGGHTS core per scene (wall s/sim s)")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.environ.get("OUT") or "device_check_out", help="JSON and log folder ($OUT)")
    ap.add_argument("--deadline", type=float, default=float(os.environ.get("DEVICE_CHECK_DEADLINE_S", 480)),
                    help="total seconds (default 480 or DEVICE_CHECK_DEADLINE_S)")
    ap.add_argument("--bandwidth", type=float, default=float(os.environ.get("DEVICE_CHECK_BANDWIDTH", 3.0e12)),
                    help="memory bandwidth [bytes/s] of the bound (default 3.0e12: H100 device-to-device copy)")
    ap.add_argument("--sizes", default=os.environ.get("DEVICE_CHECK_SIZES", "auto"), choices=["auto", "gpu", "cpu"])
    ap.add_argument("--parts", nargs="+", default=ORDER, choices=ORDER)
    ap.add_argument("--sequential", action="store_true", help="never run the two precisions at once (CPU)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    a.parts = [p for p in ORDER if p in a.parts]
    if a.child:
        child_main(a)
        return 0
    return Parent(a).main()


if __name__ == "__main__":
    sys.exit(main())
