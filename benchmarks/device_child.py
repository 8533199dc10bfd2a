"""The device check's measuring child (one per precision; benchmarks/device_check.py runs it):
every part's timed functions. jax is imported here only."""
from __future__ import annotations

import json
import math
import os
import sys
import time

from device_common import LIGGGHTS, PLANS, TAG, finite, fluid_traffic_model, merged, now, one_line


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

