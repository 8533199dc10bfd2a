"""The package's structure: no import cycles, small modules, a public API with docstrings."""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "vigs_jax"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set:
    """Modules of vigs_jax that ``path`` imports, at any depth (function-local imports too)."""
    name = _module_name(path)
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("vigs_jax")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("vigs_jax"):
                continue
            out.add(mod)
            for a in node.names:  # `from . import x` may name a submodule
                out.add(f"{mod}.{a.name}")
    return out


def _graph():
    mods = {_module_name(p): p for p in PKG.rglob("*.py")}
    return {m: {d for d in _imports(p) if d in mods and d != m} for m, p in mods.items()}


def _cycles(graph):
    """Every elementary cycle's members found by Tarjan's strongly connected components."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v, counter=[0]):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def _parent_packages(m):
    parts = m.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts))}


def test_no_import_cycles():
    """A module importing its own package's __init__ (which re-exports it) is not a
    cycle of code; every other strongly connected component is."""
    graph = _graph()
    graph = {m: {d for d in ds if d not in _parent_packages(m)} for m, ds in graph.items()}
    assert _cycles(graph) == []


def test_cycle_detector_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_modules_stay_small(path):
    assert len(path.read_text().splitlines()) <= 420, f"{path.name} is over ~400 lines: split it"


def test_public_api_is_flat_and_documented():
    import vigs_jax

    for name in ("load", "build", "simulate", "restart", "run_sweep", "load_sweep", "sensitivity", "time_average",
                 "set_precision", "SimulationError", "Params", "Scene", "Config", "ConfigError", "Error"):
        obj = getattr(vigs_jax, name)
        assert name in vigs_jax.__all__ and (obj.__doc__ or "").strip(), name


def _py(code: str):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    return subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True, text=True, env=env,
                          timeout=120)


def test_cpu_flag_applied_after_a_plain_jax_import_and_warned_after_backend_start():
    r = _py("import jax, os; import vigs_jax; print('ynn' in os.environ['XLA_FLAGS'])")
    assert r.returncode == 0 and r.stdout.strip() == "True", r.stderr
    r = _py("import jax.numpy as jnp; jnp.zeros(1); import vigs_jax")
    assert r.returncode == 0 and "RuntimeWarning" in r.stderr and "xla_cpu_experimental_ynn_fusion_type" in r.stderr


def test_float64_scene_with_x64_off_raises():
    r = _py("import vigs_jax as v; cfg = v.load('demo', {'precision': 'float64'}); v.build(cfg.scene)")
    assert r.returncode != 0 and "set_precision('float64')" in r.stderr
    r = _py("import vigs_jax as v; cfg = v.load('demo', {'precision': 'float64'}); v.set_precision('float64'); "
            "print(type(v.build(cfg)).__name__)")
    assert r.returncode == 0 and r.stdout.strip() == "DEMModel", r.stderr
