"""Which engine computes the closed loop: the numba kernels or the numpy reference code.

Both the plant (``ftquad_sim.compiled_plant``, ``compiled_diagnosis``) and the controller
(``ftquad_control.compiled``) have a compiled twin of their numpy code; ``sim.engine`` picks one for
every node and runner. Engines:
    ``"compiled"``  the numba kernels (default when numba imports).
    ``"numpy"``     the reference implementation.
"""

from __future__ import annotations

import functools

__all__ = ["ENGINES", "EngineError", "numba_available", "resolve_engine"]

ENGINES = ("compiled", "numpy")


class EngineError(ValueError):
    """An engine that is unknown or cannot run here; the message says why."""


@functools.lru_cache(maxsize=1)
def numba_available() -> bool:
    """True when numba imports (the compiled engine can run)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_engine(engine: str | None, field: str = "sim.engine") -> str:
    """``"compiled"`` or ``"numpy"`` for a requested engine; None (or ``"auto"``) picks compiled when available.

    Raises EngineError naming ``field`` for an unknown engine, or for ``"compiled"`` without numba.
    """
    if engine is None or engine == "auto":
        return "compiled" if numba_available() else "numpy"
    if engine not in ENGINES:
        raise EngineError(f"{field}: unknown engine {engine!r}; accepted: {', '.join(ENGINES)}")
    if engine == "compiled" and not numba_available():
        raise EngineError(f"{field}: 'compiled' needs numba (pip install numba==0.68.1); use 'numpy'")
    return engine
