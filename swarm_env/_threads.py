"""Host-side parallelism: the shared worker pool and numba's threading layer (see docs/parallelism.md).

* :func:`run_chunks` splits host-side work (numpy RNG fills, which release the GIL) over a small
  :class:`~concurrent.futures.ThreadPoolExecutor`, created on first use and re-created in a child
  process after ``os.fork`` (a forked child inherits the pool object but not its threads).
* :func:`parallel_kernel_allowed` says whether the simulator may run its ``parallel=True`` numba
  kernel: only where numba's threading layer is both fork-safe and thread-safe (``tbb``), or where
  the user chose a layer explicitly. numba's default layer without TBB is GNU OpenMP on Linux, which
  kills any child forked after a parallel launch (gymnasium's ``AsyncVectorEnv`` and SB3's
  ``SubprocVecEnv`` fork by default); ``workqueue`` aborts when two Python threads launch at once.
* :func:`numba_threads` runs a block with a per-thread numba thread count and restores the previous
  one (``numba.set_num_threads`` is thread-local), so ``SwarmSim(threads=k)`` affects only that
  simulator.

Importing this module makes a pip-installed TBB (``pip install tbb`` puts ``libtbb.so.12`` in
``<prefix>/lib``, outside the dynamic loader's search path) loadable by numba: it dlopens that
library, nothing else (no numba setting is changed, no thread is started), and only if numba's
threading layer is not initialized yet and the user has not chosen ``omp`` or ``workqueue``.
"""

from __future__ import annotations

import ctypes
import os
import site
import sys
import sysconfig
import threading
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numba

WORKERS = max(1, min(4, os.cpu_count() or 1))
_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()

SAFE_LAYERS = frozenset({"tbb"})
"""numba threading layers that are both fork-safe and thread-safe."""

_DEFAULT_PRIORITY = ["tbb", "omp", "workqueue"]
_TBB_MIN_INTERFACE = 12060  # numba's requirement: TBB 2021 update 6
_TBB_NAMES = {"linux": "libtbb.so.12", "darwin": "libtbb.12.dylib", "win32": "tbb12.dll"}
_decision: bool | None = None
_decision_lock = threading.Lock()


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="swarm-env")
        return _POOL


def _after_fork_in_child() -> None:
    # The child has only the forking thread: drop the parent's pool (its workers do not exist here; never
    # call shutdown on it, that would wait for them) and the lock, which another thread may have held.
    global _POOL, _POOL_LOCK, _decision_lock
    _POOL = None
    _POOL_LOCK = threading.Lock()
    _decision_lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def run_chunks(fn: Callable[[int, int], None], n: int) -> None:
    """Call ``fn(lo, hi)`` on ``WORKERS`` contiguous chunks of ``range(n)`` concurrently: the first chunks on the
    pool, the last on the calling thread (one thread wake-up fewer per call; ``fn`` must release the GIL)."""
    k = min(WORKERS, n)
    if k <= 1:
        fn(0, n)
        return
    bounds = [(i * n) // k for i in range(k + 1)]
    pool = _pool()
    futures = [pool.submit(fn, bounds[i], bounds[i + 1]) for i in range(k - 1)]
    try:
        fn(bounds[k - 1], n)
    finally:
        for f in futures:
            f.result()


@contextmanager
def numba_threads(n: int | None):
    """Run the block with ``numba.set_num_threads(n)`` in this thread, then restore the previous count.

    ``None`` leaves the count alone. numba's thread count is thread-local, so this never affects other
    Python threads."""
    if n is None:
        yield
        return
    prev = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(prev)


def user_chose_layer() -> bool:
    """Whether the threading layer was chosen by the user (``NUMBA_THREADING_LAYER``,
    ``numba.config.THREADING_LAYER``, a ``.numba_config.yaml``, or a changed layer priority)."""
    cfg = numba.config
    return (
        "NUMBA_THREADING_LAYER" in os.environ
        or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ
        or str(cfg.THREADING_LAYER).lower() != "default"
        or list(cfg.THREADING_LAYER_PRIORITY) != _DEFAULT_PRIORITY
    )


def active_layer() -> str | None:
    """numba's threading layer if it is initialized (by a parallel launch, ``numba.get_num_threads`` or
    ``numba.set_num_threads``), else None."""
    try:
        return numba.threading_layer()
    except ValueError:
        return None


def _tbb_candidates() -> list[str]:
    name = _TBB_NAMES.get(sys.platform)
    if name is None:
        return []
    dirs = [Path(sysconfig.get_path("data")) / "lib", Path(sys.prefix) / "lib", Path(site.getuserbase()) / "lib"]
    if sys.platform == "win32":
        dirs = [Path(sys.prefix) / "Library" / "bin", *dirs]
    # the Python prefix first (where pip puts the tbb package's library), then the loader's search path
    return [str(d / name) for d in dict.fromkeys(dirs) if (d / name).is_file()] + [name]


def _load_tbb() -> bool:
    """dlopen TBB; True if a version numba accepts is now loaded. A library loaded by path also
    satisfies numba's later loads by its soname (``libtbb.so.12``)."""
    for cand in _tbb_candidates():
        try:
            fn = ctypes.CDLL(cand).TBB_runtime_interface_version
        except (OSError, AttributeError):
            continue
        fn.argtypes = []
        fn.restype = ctypes.c_int
        if fn() >= _TBB_MIN_INTERFACE:
            return True
    return False


def tbb_available() -> bool:
    """Whether numba's TBB threading layer can be loaded."""
    if not _load_tbb():
        return False
    try:
        from numba.np.ufunc import tbbpool  # noqa: F401
    except ImportError:
        return False
    return True


def parallel_kernel_allowed() -> bool:
    """Whether ``SwarmSim`` may use its ``parallel=True`` kernel (decided once per process).

    True if the user chose a threading layer (their choice, with its trade-offs, is respected), or if
    numba's layer is (or, not yet initialized, will by numba's default search be) ``tbb``. Otherwise
    (no usable TBB) it warns once and the simulator runs its serial kernel: numba's remaining layers
    break either ``fork`` (``omp``) or concurrent Python threads (``workqueue``)."""
    global _decision
    if _decision is not None:
        return _decision
    with _decision_lock:
        if _decision is None:
            layer = active_layer()
            if user_chose_layer():
                ok = True
            elif layer is not None:
                ok = layer in SAFE_LAYERS
            else:
                ok = tbb_available()
            if not ok:
                why = (
                    f"numba's threading layer was initialized to {layer!r} (numba threads were used before "
                    "swarm_env was imported)"
                    if layer is not None
                    else "numba's TBB threading layer is not available (pip install tbb)"
                )
                warnings.warn(
                    f"swarm_env: {why}; the other layers are not both fork- and thread-safe, so SwarmSim runs "
                    "its serial kernel. Choosing a layer yourself (e.g. NUMBA_THREADING_LAYER=omp, not "
                    "fork-safe) enables the parallel kernel; see docs/parallelism.md.",
                    RuntimeWarning,
                    stacklevel=3,
                )
            _decision = ok
    return _decision


def _preload_tbb() -> None:
    if active_layer() is None and str(numba.config.THREADING_LAYER).lower() not in ("omp", "workqueue"):
        _load_tbb()


_preload_tbb()
