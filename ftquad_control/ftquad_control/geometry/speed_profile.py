"""Desired speed along the path as a function of arc length π (the seed's goal G3)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import sympy

from .expressions import ExpressionError, compile_expression, derivative_table, parse_expression

__all__ = ["SpeedProfile", "SpeedProfileError"]

ARC = "arc"


class SpeedProfileError(ValueError):
    """Invalid speed-profile parameters."""


class SpeedProfile:
    """v_d(π), m/s, with exact derivatives d^k v_d/dπ^k for k ≤ 3.

    Args:
        expression: sympy expression of ``arc`` (arc length, m) or a constant.
    """

    def __init__(self, expression: sympy.Expr | float):
        arc = sympy.Symbol(ARC, real=True)
        expr = sympy.sympify(expression)
        self.expr = expr
        self.constant: float | None = float(expr) if not expr.free_symbols else None
        derivs = [row[0] for row in derivative_table([expr], arc, 3, "speed.expression")]
        self._fns = [compile_expression(e, [ARC]) for e in derivs]

    def derivatives(self, arc_length: np.ndarray) -> np.ndarray:
        """(v_d, v_d′, v_d″, v_d‴) at arc lengths (N,), shape (4, N)."""
        arc_length = np.asarray(arc_length, dtype=float)
        return np.stack(np.broadcast_arrays(arc_length, *(f(arc_length) for f in self._fns))[1:])

    @classmethod
    def from_params(cls, params: Mapping) -> SpeedProfile:
        """From ``speed.profile`` (``constant`` or ``expression``), ``speed.value`` (m/s), ``speed.expression``."""
        kind = params.get("speed.profile", "constant")
        if kind == "constant":
            value = params.get("speed.value", 0.3)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SpeedProfileError(f"speed.value: expected a finite number (m/s), got {value!r}")
            return cls(float(value))
        if kind == "expression":
            try:
                return cls(parse_expression(params.get("speed.expression"), [ARC], "speed.expression"))
            except ExpressionError as exc:
                raise SpeedProfileError(str(exc)) from None
        raise SpeedProfileError(f"speed.profile: unknown profile {kind!r}; accepted: constant, expression")
