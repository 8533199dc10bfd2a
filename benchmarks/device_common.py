"""Shared pieces of the device check (benchmarks/device_check.py): the plans by backend,
the JSON schema, the LIGGGHTS and paper-run references, small helpers and the fluid
step's memory-traffic model."""
from __future__ import annotations

import math
import os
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

