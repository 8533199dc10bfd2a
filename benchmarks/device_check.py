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
import os
import queue
import subprocess
import sys
import threading
import time


sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from device_common import CHILD, LIGGGHTS, ORDER, PAPER_RUN, REPO, SCHEMA, TAG, now  # noqa: E402
from device_common import PLANS, fluid_traffic_model  # noqa: E402,F401  (re-exported: tests, docs)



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
        from device_child import child_main

        child_main(a)
        return 0
    return Parent(a).main()


if __name__ == "__main__":
    sys.exit(main())

