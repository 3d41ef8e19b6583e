"""The numba decorators of the compiled engine, and the guard that keeps its disk cache coherent.

``cache=True`` keeps the machine code on disk (next to the sources, or in numba's user cache dir when
that is read-only), so the compile cost is paid once per install. ``error_model="numpy"`` makes
division by zero give inf/NaN as in numpy instead of raising: the laws flag such states in their
status, as the numpy reference does. ``nogil`` lets Python threads run kernels in parallel.

``kernel`` (the default for everything that does not allocate) also turns off numba's reference
counting (``_nrt=False``): the kernels only read and write arrays their caller owns, and the atomic
increments numba otherwise does for every array argument and view cost ~60 ns per call, which was
most of the time of the small functions here (measured: a 6-coefficient copy took 90 ns with it,
28 ns without). Functions that allocate (the scratch arrays, the entry points) use ``jit``.

numba checks a cached function against its own source file only, but a cached caller contains its
callees' code: after editing path_kernel.py, the cached law kernels of law_kernel.py would still run
the old path code. :func:`_clear_stale_cache` therefore hashes every kernel source and clears this
package's cache when the hash changes.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

jit = functools.partial(numba.njit, cache=True, error_model="numpy", nogil=True)
kernel = functools.partial(numba.njit, cache=True, error_model="numpy", nogil=True, _nrt=False)

_HERE = Path(__file__).resolve().parent
#: The files whose code ends up in cached machine code (api.py & co. hold no kernels).
_KERNEL_FILES = ("_numba.py", "layout.py", "taylor.py", "tape.py", "path_kernel.py", "law_kernel.py",
                 "follower_kernel.py", "closed_loop.py", "metrics_kernel.py", "recovery_kernel.py",
                 "odometry_kernel.py")
_SOURCES = [_HERE / name for name in _KERNEL_FILES]
_SOURCES += [_HERE.parents[2] / "ftquad_sim" / "ftquad_sim" / name
             for name in ("compiled_plant.py", "compiled_diagnosis.py")]
_SOURCES += [_HERE.parent / "tools" / "metrics.py"]  # the accumulator columns of metrics_kernel.py


def _clear_stale_cache() -> None:
    digest = hashlib.sha256()
    for source in _SOURCES:
        if source.exists():
            digest.update(source.read_bytes())
    stamp_value = digest.hexdigest() + numba.__version__
    candidates = [_HERE / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        candidates += [p for p in Path(os.environ["NUMBA_CACHE_DIR"]).rglob("compiled") if p.is_dir()]
    for cache_dir in candidates:
        stamp = cache_dir / "ftquad_kernels.stamp"
        try:
            if stamp.exists() and stamp.read_text() == stamp_value:
                continue
            if cache_dir.is_dir():
                for entry in list(cache_dir.glob("*.nbi")) + list(cache_dir.glob("*.nbc")):
                    entry.unlink(missing_ok=True)
            elif cache_dir == _HERE / "__pycache__":
                # No cache yet (a fresh install, or PYTHONDONTWRITEBYTECODE): stamp it now, or the
                # next import would take numba's freshly written cache for a stale one and clear it.
                cache_dir.mkdir()
            else:
                continue
            stamp.write_text(stamp_value)
        except OSError:  # read-only install: sources cannot change there either
            pass


_clear_stale_cache()
