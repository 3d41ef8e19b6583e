"""The one numba decorator of the compiled engine.

``cache=True`` keeps the machine code on disk (next to the sources, or in numba's user cache dir when
that is read-only), so the compile cost is paid once per install. ``error_model="numpy"`` makes
division by zero give inf/NaN as in numpy instead of raising: the laws flag such states in their
status, as the numpy reference does. ``nogil`` lets Python threads run kernels in parallel.
"""

from __future__ import annotations

import functools

import numba

jit = functools.partial(numba.njit, cache=True, error_model="numpy", nogil=True)
