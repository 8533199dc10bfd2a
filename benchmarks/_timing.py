"""Shared by the benchmark scripts: best-of-N wall time of a jax call, and machine facts."""
from __future__ import annotations

import os
import platform
import time


def best_time(fn, *args, repeats: int = 3) -> float:
    """Best wall time [s] of ``fn(*args)`` over ``repeats`` calls, after one warm-up
    call (compilation), each waited for with ``jax.block_until_ready``."""
    import jax

    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def machine_meta(**extra) -> dict:
    """Processor, core counts (all and usable) and jax version, plus ``extra``."""
    import jax

    return {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "affinity": len(os.sched_getaffinity(0)), "jax": jax.__version__, **extra}
