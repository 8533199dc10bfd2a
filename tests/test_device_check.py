"""The device check's CPU dry run (benchmarks/device_check.sh, issue 18 item 1), so the script cannot rot.

The same script runs on the GPU machine at full sizes; here every part runs at tiny sizes,
and the JSON must hold every part "ok", with finite, positive figures and the keys the GPU
JSON has (benchmarks/device_check.py: SCHEMA; only the sizes depend on the backend).
"""
import importlib.util
import json
import math
import os
import subprocess

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# figures that may be zero (batch 0 = the single scene, counts, the CPU bed's settling) or null (no chunk on CPU)
MAY_BE_ZERO = {"batch", "replays", "chunks_s", "settle_s", "vibrate_s", "voronoi_retries", "overflow", "meets_aim",
               "paper_size", "git_dirty"}
MAY_BE_NULL = {"first_chunk_s"}


def _script():
    spec = importlib.util.spec_from_file_location("device_check", os.path.join(REPO, "benchmarks", "device_check.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _figures(tree, where=""):
    """(path, key, value) of every number in ``tree`` (bools and strings left out)."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            if isinstance(v, (dict, list)):
                yield from _figures(v, f"{where}.{k}")
            elif v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)):
                yield where, k, v
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            if isinstance(v, (dict, list)):
                yield from _figures(v, f"{where}[{i}]")


def test_plans_have_the_same_keys():
    dc = _script()

    def keys(d, pre=""):
        return {pre + k for k in d} | {x for k, v in d.items() if isinstance(v, dict) for x in keys(v, pre + k + ".")}

    assert keys(dc.PLANS["gpu"]) == keys(dc.PLANS["cpu"])
    assert set(dc.PLANS["gpu"]["reserve_s"]) == set(dc.ORDER) == set(dc.CHILD)


@pytest.mark.slow  # ~170 s; run before any GPU session (benchmarks/device_check.sh)
def test_cpu_dry_run(tmp_path):
    dc = _script()
    out = tmp_path / "out"
    env = dict(os.environ, JAX_PLATFORMS="cpu", OUT=str(out))
    env.pop("DEVICE_CHECK_PLAN", None)
    env.pop("DEVICE_CHECK_SIZES", None)
    r = subprocess.run(["bash", os.path.join(REPO, "benchmarks", "device_check.sh")], env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert (out / "device_check.log").stat().st_size > 0
    res = json.loads((out / "device_check.json").read_text())

    assert set(res) == set(dc.SCHEMA["top"])
    assert res["backend"] == "cpu" and res["sizes_class"] == "cpu" and res["status"] == "complete"
    assert list(res["parts"]) == dc.ORDER
    for name, part in res["parts"].items():
        assert part["status"] == "ok", (name, part["status"])
        kind = name.split("_")[0]
        assert set(part) == set(dc.SCHEMA["part"]) | set(dc.SCHEMA[kind]), name
        for row in part.get("rows", []):
            assert row["status"] == "ok", (name, row)
            assert set(row) == set(dc.SCHEMA["dry_row"])
    assert [r["batch"] for r in res["parts"]["dry_float32"]["rows"]] == dc.PLANS["cpu"]["dry"]["batches"]
    assert set(res["aims"]) == set(dc.SCHEMA["aims"])
    for aim, key in (("dem_batch_vs_liggghts", "aim_dem"), ("fluid_bandwidth", "aim_fluid"),
                     ("paper_run_projection", "aim_run")):
        assert set(res["aims"][aim]) == set(dc.SCHEMA[key])
    figures = list(_figures({"parts": res["parts"], "aims": res["aims"]}))
    assert len(figures) > 60
    for where, k, v in figures:
        if v is None:
            assert k in MAY_BE_NULL, (where, k)
        else:
            assert math.isfinite(v) and (v > 0 or (k in MAY_BE_ZERO and v == 0)), (where, k, v)
