"""The compiled engine: numba kernels for the laws, the path follower and the headless loop.

The numpy modules of ``ftquad_control`` stay the readable reference; these kernels compute the same
quantities with the same formulas for one state at a time in compiled loops, which removes numpy's
per-call overhead on tiny arrays. Everything here is optional: without numba the project runs on
the numpy engine (``sim.engine: numpy``).

Engines:
    ``"compiled"``  the numba kernels (default when numba imports).
    ``"numpy"``     the reference implementation.
"""

from __future__ import annotations

from ftquad_sim.engine import ENGINES, EngineError, numba_available, resolve_engine

__all__ = ["ENGINES", "EngineError", "numba_available", "resolve_engine"]
