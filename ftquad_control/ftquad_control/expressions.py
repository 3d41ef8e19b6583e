"""Safe parsing of the scalar expressions users write in params files.

An expression is plain arithmetic over named variables (``y1``, ``lam``, ``arc``...), number
literals, ``pi`` and the functions in :data:`ftquad_control.jets.JET_FUNCTIONS`. It is checked
against a whitelist with :mod:`ast` before sympy sees it, so a params file can never run code.
The parsed sympy expression is differentiated symbolically once, at start-up, and compiled into a
function that accepts floats, numpy arrays or :class:`~ftquad_control.jets.Jet` objects.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Sequence

import sympy

from .jets import JET_FUNCTIONS

__all__ = ["ExpressionError", "parse_expression", "compile_expression", "compile_vector"]

_ALLOWED_BINOPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)
_ALLOWED_UNARY = (ast.UAdd, ast.USub)


class ExpressionError(ValueError):
    """An expression in a params file that does not parse or uses something not allowed."""


def _check_node(node: ast.AST, variables: Sequence[str], field: str, text: str) -> None:
    if isinstance(node, ast.Expression):
        _check_node(node.body, variables, field, text)
    elif isinstance(node, ast.BinOp):
        if not isinstance(node.op, _ALLOWED_BINOPS):
            raise ExpressionError(f"{field}: operator {type(node.op).__name__} not allowed in {text!r}")
        _check_node(node.left, variables, field, text)
        _check_node(node.right, variables, field, text)
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, _ALLOWED_UNARY):
            raise ExpressionError(f"{field}: operator {type(node.op).__name__} not allowed in {text!r}")
        _check_node(node.operand, variables, field, text)
    elif isinstance(node, ast.Constant):
        if not isinstance(node.value, (int, float)) or isinstance(node.value, bool):
            raise ExpressionError(f"{field}: literal {node.value!r} is not a number in {text!r}")
    elif isinstance(node, ast.Name):
        if node.id not in variables and node.id != "pi":
            allowed = ", ".join(list(variables) + ["pi"])
            raise ExpressionError(f"{field}: unknown name {node.id!r} in {text!r}; allowed: {allowed}")
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in JET_FUNCTIONS:
            allowed = ", ".join(sorted(JET_FUNCTIONS))
            raise ExpressionError(f"{field}: function not allowed in {text!r}; allowed: {allowed}")
        if len(node.args) != 1 or node.keywords:
            raise ExpressionError(f"{field}: {node.func.id}() takes exactly one argument in {text!r}")
        _check_node(node.args[0], variables, field, text)
    else:
        raise ExpressionError(f"{field}: syntax {type(node).__name__} not allowed in {text!r}")


def parse_expression(text: str, variables: Sequence[str], field: str) -> sympy.Expr:
    """Parse ``text`` into a sympy expression over ``variables``.

    Raises :class:`ExpressionError` naming ``field`` if the text is not a whitelisted expression.
    """
    if not isinstance(text, str) or not text.strip():
        raise ExpressionError(f"{field}: expected a non-empty expression string, got {text!r}")
    try:
        tree = ast.parse(text.strip().replace("^", "**"), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{field}: cannot parse {text!r}: {exc.msg}") from None
    _check_node(tree, variables, field, text)
    symbols = {name: sympy.Symbol(name, real=True) for name in variables}
    namespace = {**symbols, "pi": sympy.pi}
    namespace.update({name: getattr(sympy, name) for name in JET_FUNCTIONS})
    try:
        expr = eval(compile(tree, "<expression>", "eval"), {"__builtins__": {}}, namespace)  # noqa: S307
    except (ZeroDivisionError, TypeError, ValueError) as exc:
        raise ExpressionError(f"{field}: cannot evaluate {text!r}: {exc}") from None
    expr = sympy.sympify(expr)
    if expr.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo):
        raise ExpressionError(f"{field}: {text!r} is not finite")
    return expr


_MODULE = {**JET_FUNCTIONS, "pi": math.pi}


def compile_expression(expr: sympy.Expr, variables: Sequence[str]) -> Callable:
    """Compile ``expr`` into ``fn(*args)`` working on floats, arrays and jets.

    A constant expression compiles to a function returning a Python float; arithmetic broadcasts
    it, and callers that stack components use :func:`numpy.broadcast_arrays`.
    """
    return compile_vector([expr], variables, _single=True)


def compile_vector(exprs: Sequence[sympy.Expr], variables: Sequence[str], _single: bool = False) -> Callable:
    """Compile several expressions into one function returning a list (common subexpressions shared)."""
    symbols = [sympy.Symbol(name, real=True) for name in variables]
    exprs = [sympy.sympify(e) for e in exprs]
    if all(not e.free_symbols for e in exprs):
        values = [float(e) for e in exprs]
        if _single:
            return lambda *args: values[0]
        return lambda *args: list(values)
    if _single:
        return sympy.lambdify(symbols, exprs[0], modules=[_MODULE], cse=True)
    raw = sympy.lambdify(symbols, list(exprs), modules=[_MODULE], cse=True)
    constant = [not e.free_symbols for e in exprs]
    if not any(constant):
        return raw
    values = [float(e) if c else None for e, c in zip(exprs, constant, strict=True)]

    def evaluate(*args):
        out = raw(*args)
        return [values[i] if c else out[i] for i, c in enumerate(constant)]

    return evaluate
