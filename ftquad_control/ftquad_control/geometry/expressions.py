"""Safe parsing of the scalar expressions users write in params files.

An expression is plain arithmetic over named variables (``y1``, ``lam``, ``arc``...), number
literals, ``pi`` and the functions in :data:`ftquad_control.geometry.jets.JET_FUNCTIONS`. It is checked
against a whitelist with :mod:`ast` before sympy sees it, so a params file can never run code.
The parsed sympy expression is differentiated symbolically once, at start-up, and compiled into a
function that accepts floats, numpy arrays or :class:`~ftquad_control.geometry.jets.Jet` objects.

Every step has a bounded cost, whatever the text (each refusal is an ExpressionError naming the
field and the limit): at most :data:`MAX_EXPRESSION_CHARS` characters, :data:`MAX_EXPRESSION_NODES`
syntax nodes nested at most :data:`MAX_EXPRESSION_DEPTH` deep; constant parts are evaluated in
floating point first, so a constant exponent is at most :data:`MAX_EXPONENT` in magnitude and a
constant that overflows (``9**9**9``, ``exp(exp(10))``) is refused before sympy would compute it
exactly; and symbolic derivatives are only taken while their predicted size stays within
:data:`MAX_DERIVATIVE_NODES` (:func:`derivative_table`), since each order can multiply the size of
an expression (a product of n factors has n terms in its first derivative).
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Sequence

import sympy

from .jets import JET_FUNCTIONS

__all__ = [
    "ExpressionError",
    "parse_expression",
    "compile_expression",
    "compile_vector",
    "tree_size",
    "derivative_table",
    "MAX_EXPRESSION_CHARS",
    "MAX_EXPRESSION_NODES",
    "MAX_EXPRESSION_DEPTH",
    "MAX_EXPONENT",
    "MAX_DERIVATIVE_NODES",
]

#: Longest expression text, characters.
MAX_EXPRESSION_CHARS = 1000
#: Most syntax-tree nodes of one expression (numbers, names, operators, calls).
MAX_EXPRESSION_NODES = 400
#: Deepest nesting of one expression's syntax tree.
MAX_EXPRESSION_DEPTH = 40
#: Largest magnitude of a constant exponent (``lam**100``).
MAX_EXPONENT = 100.0
#: Largest total size (sympy tree nodes) of the symbolic derivatives taken for one field (all orders).
MAX_DERIVATIVE_NODES = 10_000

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


def _shape(tree: ast.AST) -> tuple[int, int]:
    """(node count, depth) of a syntax tree, iteratively (no recursion limit reached on any input)."""
    count, depth = 0, 0
    stack = [(tree, 1)]
    while stack:
        node, level = stack.pop()
        count += 1
        depth = max(depth, level)
        stack.extend((child, level + 1) for child in ast.iter_child_nodes(node))
    return count, depth


_FLOAT_FUNCTIONS: dict[str, Callable[[float], float]] = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp, "log": math.log, "sqrt": math.sqrt,
    "atan": math.atan, "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh,
}


def _constant(node: ast.AST, field: str, text: str) -> float | None:
    """The float value of a constant subtree (None if it depends on a variable), refusing the
    constants sympy would take unbounded time or memory to compute exactly."""
    if isinstance(node, ast.Expression):
        return _constant(node.body, field, text)
    if isinstance(node, ast.Constant):
        try:
            value = float(node.value)
        except OverflowError:
            raise ExpressionError(f"{field}: the number in {_clip(text)} is too large (limit ±1.8e308)") from None
        if not math.isfinite(value):
            raise ExpressionError(f"{field}: the number in {_clip(text)} is too large (limit ±1.8e308)")
        return value
    if isinstance(node, ast.Name):
        return math.pi if node.id == "pi" else None
    if isinstance(node, ast.UnaryOp):
        value = _constant(node.operand, field, text)
        return None if value is None else (-value if isinstance(node.op, ast.USub) else value)
    if isinstance(node, ast.Call):
        arg = _constant(node.args[0], field, text)
        if arg is None:
            return None
        name = node.func.id  # type: ignore[attr-defined]  (checked by _check_node)
        try:
            value = _FLOAT_FUNCTIONS[name](arg)
        except OverflowError:
            raise ExpressionError(f"{field}: {name}({arg:g}) in {_clip(text)} overflows (limit ±1.8e308)") from None
        except ValueError:
            raise ExpressionError(f"{field}: {name}({arg:g}) in {_clip(text)} is not a real number") from None
        return _finite(value, field, text)
    if isinstance(node, ast.BinOp):
        left = _constant(node.left, field, text)
        right = _constant(node.right, field, text)
        if isinstance(node.op, ast.Pow) and right is not None and abs(right) > MAX_EXPONENT:
            raise ExpressionError(f"{field}: exponent {right:g} in {_clip(text)} exceeds the limit of "
                                  f"±{MAX_EXPONENT:g}")
        if left is None or right is None:
            return None
        try:
            if isinstance(node.op, ast.Add):
                value = left + right
            elif isinstance(node.op, ast.Sub):
                value = left - right
            elif isinstance(node.op, ast.Mult):
                value = left * right
            elif isinstance(node.op, ast.Div):
                value = left / right
            else:
                value = left**right
                if isinstance(value, complex):
                    raise ExpressionError(f"{field}: {left:g}**{right:g} in {_clip(text)} is not a real number")
                if value == 0.0 and left != 0.0:
                    # An exact rational that small has a huge denominator: as costly as overflow.
                    raise ExpressionError(f"{field}: {left:g}**{right:g} in {_clip(text)} underflows "
                                          "(limit ±2.2e-308)")
        except ZeroDivisionError:
            raise ExpressionError(f"{field}: division by zero in {_clip(text)}") from None
        except OverflowError:
            raise ExpressionError(f"{field}: a constant in {_clip(text)} overflows (limit ±1.8e308)") from None
        return _finite(value, field, text)
    return None


def _finite(value: float, field: str, text: str) -> float:
    if not math.isfinite(value):
        raise ExpressionError(f"{field}: a constant in {_clip(text)} overflows (limit ±1.8e308)")
    return value


def _clip(text: str, limit: int = 60) -> str:
    return repr(text) if len(text) <= limit else repr(text[:limit]) + "..."


def parse_expression(text: str, variables: Sequence[str], field: str) -> sympy.Expr:
    """Parse ``text`` into a sympy expression over ``variables``.

    Raises :class:`ExpressionError` naming ``field`` if the text is not a whitelisted expression or
    exceeds a limit (see the module docstring).
    """
    if not isinstance(text, str) or not text.strip():
        raise ExpressionError(f"{field}: expected a non-empty expression string, got {_clip(repr(text))}")
    if len(text) > MAX_EXPRESSION_CHARS:
        raise ExpressionError(f"{field}: {len(text)} characters exceeds the limit of {MAX_EXPRESSION_CHARS} "
                              "for an expression")
    try:
        tree = ast.parse(text.strip().replace("^", "**"), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{field}: cannot parse {_clip(text)}: {exc.msg}") from None
    except (RecursionError, MemoryError):
        raise ExpressionError(f"{field}: {_clip(text)} is nested too deeply (limit {MAX_EXPRESSION_DEPTH} levels)") \
            from None
    count, depth = _shape(tree)
    if count > MAX_EXPRESSION_NODES:
        raise ExpressionError(f"{field}: {count} terms and operators exceeds the limit of {MAX_EXPRESSION_NODES} "
                              "for an expression")
    if depth > MAX_EXPRESSION_DEPTH:
        raise ExpressionError(f"{field}: nested {depth} levels deep, over the limit of {MAX_EXPRESSION_DEPTH}")
    _check_node(tree, variables, field, text)
    _constant(tree, field, text)
    symbols = {name: sympy.Symbol(name, real=True) for name in variables}
    namespace = {**symbols, "pi": sympy.pi}
    namespace.update({name: getattr(sympy, name) for name in JET_FUNCTIONS})
    try:
        expr = eval(compile(tree, "<expression>", "eval"), {"__builtins__": {}}, namespace)  # noqa: S307
    except (ZeroDivisionError, TypeError, ValueError) as exc:
        raise ExpressionError(f"{field}: cannot evaluate {_clip(text)}: {exc}") from None
    expr = sympy.sympify(expr)
    if expr.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo):
        raise ExpressionError(f"{field}: {_clip(text)} is not finite")
    if expr.has(sympy.I):
        raise ExpressionError(f"{field}: {_clip(text)} is not real")
    return expr


def tree_size(expr: sympy.Basic, _memo: dict | None = None) -> int:
    """Nodes of ``expr`` as a tree (shared subexpressions counted each time), in time linear in its DAG."""
    memo = {} if _memo is None else _memo
    size = memo.get(expr)
    if size is None:
        size = memo[expr] = 1 + sum(tree_size(arg, memo) for arg in expr.args)
    return size


def _derivative_bound(expr: sympy.Basic, x: sympy.Symbol, memo: dict, sizes: dict) -> int:
    """An upper bound of ``tree_size(diff(expr, x))`` from the rules of differentiation (no diff taken)."""
    if x not in expr.free_symbols:
        return 0
    bound = memo.get(expr)
    if bound is not None:
        return bound
    args = expr.args
    if not args:
        bound = 1
    elif isinstance(expr, sympy.Add):
        bound = 1 + sum(_derivative_bound(a, x, memo, sizes) for a in args)
    elif isinstance(expr, sympy.Mul):  # product rule: one term per factor holding x, with the others
        whole = tree_size(expr, sizes)
        bound = 1 + sum(_derivative_bound(a, x, memo, sizes) + whole - tree_size(a, sizes) + 1
                        for a in args if x in a.free_symbols)
    elif isinstance(expr, sympy.Pow):
        base, exp = args
        if x in exp.free_symbols:  # b**e (e' log b + e b'/b)
            bound = 2 * tree_size(expr, sizes) + _derivative_bound(base, x, memo, sizes) \
                + _derivative_bound(exp, x, memo, sizes) + 8
        else:  # e b**(e-1) b'
            bound = tree_size(expr, sizes) + _derivative_bound(base, x, memo, sizes) + 6
    else:  # f(g): f'(g) g', with f' at most twice the size of f(g) (tan' = 1 + tan², atan' = 1/(1 + g²))
        bound = 2 * tree_size(expr, sizes) + 6 + sum(_derivative_bound(a, x, memo, sizes) for a in args)
    memo[expr] = bound
    return bound


def derivative_table(exprs: Sequence[sympy.Expr], symbol: sympy.Symbol, order: int, field: str,
                     budget: int = MAX_DERIVATIVE_NODES) -> list[list[sympy.Expr]]:
    """``[exprs, d exprs/dx, ..., d^order exprs/dx^order]``, refusing derivatives too large to take.

    Before each derivative the size of the result is bounded from the differentiation rules; if
    the derivatives taken so far plus that bound exceed ``budget`` sympy tree nodes,
    ExpressionError names ``field``, the order and the limit. So the cost is bounded by the budget,
    not by the expression (sympy needs ~0.15 ms per node of result).
    """
    sizes: dict = {}
    used = 0
    table = [list(exprs)]
    for k in range(1, order + 1):
        row = []
        for i, e in enumerate(table[-1]):
            bound = _derivative_bound(e, symbol, {}, sizes)
            if used + bound > budget:
                label = f"{field}[{i}]" if len(exprs) > 1 else field
                raise ExpressionError(
                    f"{label}: its derivative of order {k} would have up to {bound} terms, over the limit of {budget} "
                    f"for all the derivatives needed (order {order}); simplify the expression")
            d = sympy.diff(e, symbol)
            used += tree_size(d, sizes)
            row.append(d)
        table.append(row)
    return table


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
