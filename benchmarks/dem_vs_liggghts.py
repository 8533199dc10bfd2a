"""Whole-process wall time of the dry paper scene: serial LIGGGHTS-PUBLIC vs ``vigs run``.

As a user meets them: each code is one process started from the shell, timed from
start to exit (start-up, imports, compilation, output included), pinned to one core.
Interleaved per duration and repeat: LIGGGHTS, vigs cold, vigs warm, LIGGGHTS, ...

  * LIGGGHTS: ``lmp_serial -in in.vdgs`` on the deck of benchmarks/liggghts/deck.py
    (same scene, packing and duration); its own "Loop time" is recorded too;
  * vigs cold: ``vigs run CONFIG --packing P --duration D -o TMP.h5 --force`` with
    ``VIGS_COMPILE_CACHE`` set to a fresh empty folder (compiles everything);
  * vigs warm: the same command with ``VIGS_COMPILE_CACHE`` set to that folder again
    (the persistent compilation cache of the cold run); its "done ... in X s wall"
    (the vibrating part) is recorded too.

CPU seconds are the children's user + system time (resource.getrusage). Both codes'
E_TK = sum 1/2 m |v|^2 of the free spheres, normalised by m_p a^2 f^2, is averaged over
[--etk-from, D] and over the whole run (LIGGGHTS every 1e-3 s, vigs every
output.series_interval), as a check that the two decks are the same scene.

    python benchmarks/dem_vs_liggghts.py --lmp /work/liggghts/src/lmp_serial \\
        --packing P.npz --durations 0.5 2 --repeats 2 --core 0 --json out.json

Another checkout (e.g. an older commit's worktree): ``--repo PATH`` runs
``PYTHON -m vigs_jax run ...`` with PYTHONPATH=PATH (PYTHON = ``--vigs-python``,
default this interpreter); ``--vigs-python`` alone uses that interpreter's installed
vigs_jax. Without either, the ``vigs`` on PATH is run (what a user types).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from liggghts import deck as lig_deck  # noqa: E402

LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
VIGS_DONE_RE = re.compile(r"vigs: done, t = ([0-9.]+) s in ([0-9.]+) s wall")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _core_busy(core) -> float | None:
    """Busy seconds of one core since boot (/proc/stat: all but idle and iowait)."""
    if core is None:
        return None
    try:
        for ln in Path("/proc/stat").read_text().splitlines():
            p = ln.split()
            if p[0] == f"cpu{core}":
                v = [int(x) for x in p[1:]]
                return (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        pass
    return None


def timed(cmd: list[str], cwd, env, log: Path, timeout: float, core=None) -> dict:
    """Run ``cmd`` to completion; wall [s], children CPU [s], rc; stdout+stderr to ``log``.

    ``core_other_s``: the core's busy time not spent by this process (other processes on
    the same core: the wall time is inflated by about that much)."""
    b0 = _core_busy(core)
    c0 = _children_cpu()
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        try:
            rc = subprocess.run(cmd, cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - c0
    b1 = _core_busy(core)
    other = None if b0 is None or b1 is None else max(0.0, b1 - b0 - cpu)
    return {"wall_s": wall, "cpu_s": cpu, "core_other_s": other, "rc": rc, "log": str(log)}


def pin(cmd: list[str], core) -> list[str]:
    if core is None:
        return cmd
    if shutil.which("taskset") is None:
        raise SystemExit("taskset not found (needed for --core)")
    return ["taskset", "-c", str(core), *cmd]


def etk_norm_means(t, e, t_from: float, duration: float, norm: float) -> dict:
    """Mean E_TK/norm over [t_from, duration] and over (0, duration]."""
    import numpy as np

    t, e = np.asarray(t, float), np.asarray(e, float)
    eps = 1e-9
    win = (t >= t_from - eps) & (t <= duration + eps)
    whole = (t > eps) & (t <= duration + eps)
    mean = lambda m: float(np.mean(e[m]) / norm) if np.any(m) else None  # noqa: E731
    return {"etk_norm_window": mean(win), "etk_norm_all": mean(whole), "etk_samples": int(np.sum(whole))}


LIG_SERIES: dict = {}  # (duration, repeat) -> LIGGGHTS (t, E_TK), for the early-agreement check


def early_agreement(t, e, t_ref, e_ref, t_end: float):
    """Max |E_TK - E_TK_ref| / E_TK_ref over the reference's samples in (0, t_end]: before the
    chaotic trajectories part (~25 ms here) the same scene agrees sample by sample."""
    import numpy as np

    t, e, t_ref, e_ref = (np.asarray(a, float) for a in (t, e, t_ref, e_ref))
    sel = (t_ref > 1e-9) & (t_ref <= t_end + 1e-9) & (e_ref > 0)
    if not np.any(sel) or len(t) == 0:
        return None
    idx = np.clip(np.searchsorted(t, t_ref[sel] - 1e-9), 0, len(t) - 1)
    if np.max(np.abs(t[idx] - t_ref[sel])) > 1e-7:
        return None
    return float(np.max(np.abs(e[idx] - e_ref[sel]) / e_ref[sel]))


def vigs_source(args, cwd) -> dict:
    """Where the timed vigs comes from: vigs_jax's folder, its git commit and whether the
    tree had uncommitted changes (``vigs`` on PATH may be an editable install of a tree
    that is being edited). Run from ``cwd``, the folder the timed runs start in (``python -m``
    puts its working folder first on sys.path)."""
    cmd, env = vigs_command(args, "x", "x", 0.0, Path("x"))
    if cmd[1:3] == ["-m", "vigs_jax"]:
        py = cmd[0]
    else:  # the vigs script: its interpreter is on the shebang line
        try:
            first = Path(cmd[0]).read_text(errors="replace").splitlines()[0]
            py = first[2:].strip().split()[0] if first.startswith("#!") else sys.executable
        except (OSError, IndexError):
            py = sys.executable
    try:
        where = subprocess.run([py, "-c", "import os, vigs_jax; print(os.path.dirname(vigs_jax.__file__))"],
                               env=env, cwd=cwd, capture_output=True, text=True, timeout=120).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        where = ""
    info = {"vigs_jax": where or None, "python": py}
    if where:
        root = Path(where).parent
        info["commit"] = git_rev(root)
        try:
            st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "vigs_jax"],
                                capture_output=True, text=True, check=True).stdout
            info["uncommitted_changes"] = bool(st.strip())
        except (OSError, subprocess.CalledProcessError):
            pass
    return info


def vigs_etk(h5: Path):
    """(t, E_TK [J]) of a run file, read with this interpreter's vigs_jax."""
    from vigs_jax.outputs import open_run

    import numpy as np

    with open_run(str(h5)) as f:
        t, e = f.series("kinetic_energy")
        return np.asarray(t, float), np.asarray(e, float)


def vigs_command(args, config: str, packing: str, duration: float, out: Path) -> tuple[list[str], dict]:
    # not the cache that importing vigs_jax in this process pointed jax at (JAX_COMPILATION_CACHE_DIR
    # is inherited): an older checkout, which ignores VIGS_COMPILE_CACHE, would otherwise run warm
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_ENABLE_COMPILATION_CACHE",
                                                           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")}
    tail = ["run", config, "--packing", packing, "--duration", repr(duration), "-o", str(out), "--force"]
    if args.quiet:
        tail.append("-q")
    if args.repo:
        py = args.vigs_python or sys.executable
        env["PYTHONPATH"] = os.pathsep.join([str(Path(args.repo).resolve())] +
                                            ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        return [py, "-m", "vigs_jax", *tail], env
    if args.vigs_python:
        return [args.vigs_python, "-m", "vigs_jax", *tail], env
    exe = shutil.which("vigs") or str(Path(sys.executable).with_name("vigs"))
    return [exe, *tail], env


def git_rev(path) -> str | None:
    try:
        return subprocess.run(["git", "-C", str(path), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def cpu_model() -> str:
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_liggghts(args, deck_dir: Path, duration: float, rep: int, norm: float) -> dict:
    log = deck_dir / f"lmp_rep{rep}.out"
    for stale in (deck_dir / lig_deck.ETK_NAME,):
        stale.unlink(missing_ok=True)
    cmd = pin([str(Path(args.lmp).resolve()), "-in", lig_deck.DECK_NAME, "-log", "none"], args.core)
    row = {"code": "liggghts", "duration": duration, "repeat": rep, "cmd": " ".join(cmd), "cwd": str(deck_dir),
           **timed(cmd, deck_dir, dict(os.environ), log, args.timeout, args.core)}
    text = log.read_text(errors="replace")
    m = LOOP_RE.search(text)
    row["loop_s"] = float(m.group(1)) if m else None
    row["steps"] = int(m.group(3)) if m else None
    row["atoms"] = int(m.group(4)) if m else None
    try:
        t, e = lig_deck.read_etk(deck_dir, dt=args.dt)
        row.update(etk_norm_means(t, e, args.etk_from, duration, norm))
        LIG_SERIES[(duration, rep)] = (t, e)
    except (OSError, ValueError) as exc:
        row["etk_error"] = str(exc)
    return row


def run_vigs(args, kind: str, cache: Path, work: Path, duration: float, rep: int, norm: float) -> dict:
    out = work / f"vigs_{kind}_D{duration:g}_rep{rep}.h5"
    cmd, env = vigs_command(args, args.config, str(Path(args.packing).resolve()), duration, out)
    env["VIGS_COMPILE_CACHE"] = str(cache)
    cmd = pin(cmd, args.core)
    n_cache_before = sum(1 for _ in cache.rglob("*") if _.is_file()) if cache.exists() else 0
    row = {"code": f"vigs_{kind}", "duration": duration, "repeat": rep, "cmd": " ".join(cmd),
           "env": {"VIGS_COMPILE_CACHE": str(cache), **({"PYTHONPATH": env["PYTHONPATH"]} if args.repo else {})},
           "cache_files_before": n_cache_before,
           **timed(cmd, work, env, work / f"vigs_{kind}_D{duration:g}_rep{rep}.out", args.timeout, args.core)}
    row["cache_files_after"] = sum(1 for _ in cache.rglob("*") if _.is_file()) if cache.exists() else 0
    text = Path(row["log"]).read_text(errors="replace")
    m = VIGS_DONE_RE.search(text)
    row["vibrating_wall_s"] = float(m.group(2)) if m else None
    if row["rc"] == 0:
        try:
            t, e = vigs_etk(out)
            row.update(etk_norm_means(t, e, args.etk_from, duration, norm))
            if (duration, rep) in LIG_SERIES:
                row["etk_early_max_rel_diff"] = early_agreement(t, e, *LIG_SERIES[(duration, rep)], args.early)
        except Exception as exc:  # an older checkout's file layout: timing still counts
            row["etk_error"] = f"{type(exc).__name__}: {exc}"
    if not args.keep:
        out.unlink(missing_ok=True)
    return row


def _med(rows, key):
    v = [r[key] for r in rows if r.get(key) is not None and r.get("rc") == 0]
    return statistics.median(v) if v else None


def _f(x, fmt="{:.1f}"):
    return "—" if x is None else fmt.format(x)


def markdown(rows: list[dict], durations) -> str:
    """Timing rows (one per process) with ratios to the same repeat's LIGGGHTS, the E_TK
    check, and medians over repeats."""
    by: dict = {}
    for r in rows:
        by.setdefault((r["duration"], r["repeat"]), {})[r["code"]] = r
    out = ["| D [s] | rep | code | wall | CPU | CPU/wall | others on the core | own timer | wall / LIGGGHTS | "
           "CPU / LIGGGHTS |", "|---|---|---|---|---|---|---|---|---|---|"]
    for (d, rep), g in sorted(by.items()):
        lg = g.get("liggghts", {})
        for code in ("liggghts", "vigs_cold", "vigs_warm"):
            r = g.get(code)
            if r is None:
                continue
            own = r.get("loop_s") if code == "liggghts" else r.get("vibrating_wall_s")
            own_s = "—" if own is None else (f"loop {own:.1f} s" if code == "liggghts" else f"vibrating {own:.1f} s")
            share = r["cpu_s"] / r["wall_s"] if r.get("wall_s") else None
            rw = r["wall_s"] / lg["wall_s"] if lg.get("wall_s") else None
            rc = r["cpu_s"] / lg["cpu_s"] if lg.get("cpu_s") else None
            out.append(f"| {d:g} | {rep} | {code}{'' if r['rc'] == 0 else ' (rc ' + str(r['rc']) + ')'} | "
                       f"{_f(r.get('wall_s'))} s | {_f(r.get('cpu_s'))} s | {_f(share, '{:.2f}')} | "
                       f"{_f(r.get('core_other_s'))} s | {own_s} | "
                       f"{_f(rw, '{:.1f}')} | {_f(rc, '{:.1f}')} |")
    out += ["", "E_TK / (m_p a^2 f^2): mean over [etk_from, D] / over the whole run; early: the largest "
            "relative difference from LIGGGHTS sample by sample over the first --early seconds:", "",
            "| D [s] | rep | LIGGGHTS | vigs cold | vigs warm | early, cold |", "|---|---|---|---|---|---|"]
    for (d, rep), g in sorted(by.items()):
        cells = [f"{_f(g.get(k, {}).get('etk_norm_window'), '{:.0f}')} / {_f(g.get(k, {}).get('etk_norm_all'), '{:.0f}')}"
                 for k in ("liggghts", "vigs_cold", "vigs_warm")]
        cells.append(_f(g.get("vigs_cold", {}).get("etk_early_max_rel_diff"), "{:.1e}"))
        out.append(f"| {d:g} | {rep} | " + " | ".join(cells) + " |")
    if any(r["repeat"] > 0 for r in rows):
        out += ["", "Medians over repeats (wall / CPU):", "",
                "| D [s] | LIGGGHTS | vigs cold | vigs warm | cold / LIGGGHTS | warm / LIGGGHTS |",
                "|---|---|---|---|---|---|"]
        for d in durations:
            med = {c: (_med([r for r in rows if r["duration"] == d and r["code"] == c], "wall_s"),
                       _med([r for r in rows if r["duration"] == d and r["code"] == c], "cpu_s"))
                   for c in ("liggghts", "vigs_cold", "vigs_warm")}
            lw, lc = med["liggghts"]
            cell = lambda c: f"{_f(med[c][0])} / {_f(med[c][1])} s"  # noqa: E731
            ratio = lambda c: (f"{_f(None if not (lw and med[c][0]) else med[c][0] / lw, '{:.1f}')} / "  # noqa: E731
                               f"{_f(None if not (lc and med[c][1]) else med[c][1] / lc, '{:.1f}')}")
            out.append(f"| {d:g} | {cell('liggghts')} | {cell('vigs_cold')} | {cell('vigs_warm')} | "
                       f"{ratio('vigs_cold')} | {ratio('vigs_warm')} |")
    shared = [r for r in rows if r.get("wall_s") and r["cpu_s"] / r["wall_s"] < 0.9]
    if shared:
        out += ["", f"Note: {len(shared)} run(s) got under 90 % of a core (CPU/wall; 'others on the core' is the "
                "core's busy time spent by other processes meanwhile): their wall times are inflated; "
                "compare CPU seconds, or rerun on a quiet core."]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--lmp", required=True, help="serial LIGGGHTS binary (lmp_serial)")
    ap.add_argument("--packing", required=True, help="settled packing (.npz from `vigs pack`)")
    ap.add_argument("--config", default="configs/paper_vdgs.yaml",
                    help="vigs config (path or bundled name; relative paths from the repo root)")
    ap.add_argument("--durations", type=float, nargs="+", default=[0.5])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--core", type=int, default=None, help="pin every timed process to this core (taskset)")
    ap.add_argument("--json", default=None, help="write the rows and metadata here")
    ap.add_argument("--work", default=None, help="folder for decks, logs and run files (default: a temp folder)")
    ap.add_argument("--keep", action="store_true", help="keep the vigs run files and the work folder")
    ap.add_argument("--vigs-python", default=None, help="python of another vigs install (runs `-m vigs_jax`)")
    ap.add_argument("--repo", default=None, help="checkout to time instead (PYTHONPATH=REPO, `-m vigs_jax`)")
    ap.add_argument("--quiet", action="store_true", help="pass -q to vigs run (default: as a user, no -q)")
    ap.add_argument("--etk-from", type=float, default=0.2, help="start of the E_TK window [s]")
    ap.add_argument("--early", type=float, default=0.02,
                    help="span [s] of the sample-by-sample E_TK agreement check (before the trajectories part)")
    ap.add_argument("--timeout", type=float, default=7200.0, help="per process [s]")
    ap.add_argument("--no-warm", action="store_true", help="skip the warm vigs run")
    args = ap.parse_args(argv)

    cfg_path = Path(args.config)
    if not cfg_path.is_absolute() and (REPO / cfg_path).exists():
        args.config = str(REPO / cfg_path)
    cfg = lig_deck._load_config(args.config)
    facts = lig_deck.scene_facts(cfg)
    args.dt = facts["dt"]
    m_p = facts["density"] * math.pi / 6 * facts["diameter"] ** 3
    norm = m_p * facts["amplitude"] ** 2 * facts["frequency"] ** 2

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="dem_vs_liggghts_"))
    work.mkdir(parents=True, exist_ok=True)
    meta = {"machine": cpu_model(), "cpus": os.cpu_count(), "core": args.core, "lmp": str(Path(args.lmp).resolve()),
            "config": args.config, "packing": str(Path(args.packing).resolve()), "scene": facts,
            "vigs_repo": str(Path(args.repo).resolve()) if args.repo else None,
            "vigs_source": vigs_source(args, work), "vigs_python": args.vigs_python,
            "etk_norm_J": norm, "etk_from": args.etk_from, "work": str(work),
            "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    rows: list[dict] = []

    def save():
        if args.json:
            Path(args.json).write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))

    decks = {}
    for d in args.durations:
        ddir = work / f"liggghts_D{d:g}"
        lig_deck.write_deck(args.config, args.packing, d, ddir)
        decks[d] = ddir
    for d in args.durations:
        for rep in range(args.repeats):
            rows.append(run_liggghts(args, decks[d], d, rep, norm))
            save()
            print(f"# D={d:g} rep={rep} liggghts: {rows[-1]['wall_s']:.1f} s wall (rc {rows[-1]['rc']})",
                  file=sys.stderr, flush=True)
            cache = Path(tempfile.mkdtemp(prefix="vigs_cache_", dir=work))
            kinds = ("cold",) if args.no_warm else ("cold", "warm")
            for kind in kinds:
                rows.append(run_vigs(args, kind, cache, work, d, rep, norm))
                save()
                print(f"# D={d:g} rep={rep} vigs {kind}: {rows[-1]['wall_s']:.1f} s wall (rc {rows[-1]['rc']})",
                      file=sys.stderr, flush=True)
            shutil.rmtree(cache, ignore_errors=True)
    meta["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    save()
    print(markdown(rows, args.durations))
    if not args.keep and not args.work:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if all(r["rc"] == 0 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
