"""A shared worker pool for host-side work split across cores (numba ``nogil`` kernels, numpy RNG fills)."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

WORKERS = max(1, min(4, os.cpu_count() or 1))
_POOL: ThreadPoolExecutor | None = None


def run_chunks(fn: Callable[[int, int], None], n: int) -> None:
    """Call ``fn(lo, hi)`` on ``WORKERS`` contiguous chunks of ``range(n)`` concurrently."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="swarm-env")
    bounds = np.linspace(0, n, WORKERS + 1).astype(int)
    futures = [_POOL.submit(fn, int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo]
    for f in futures:
        f.result()
