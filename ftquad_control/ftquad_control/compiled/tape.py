"""Sympy expressions as Taylor tapes: one compiled evaluator for every path and speed profile.

A tape lists the nodes of an expression DAG in evaluation order; node i holds an opcode, up to two
argument nodes and a number. :func:`eval_tape` runs the nodes on jets (one
:mod:`~ftquad_control.compiled.taylor` operation per node: add, Cauchy product, quotient, or an
elementary function by its Taylor recurrence), so one evaluation gives an expression and all its
time derivatives up to the jets' order. For σ(λ) this replaces the symbolic derivative table:
evaluated on the jet λ0 + h, the tape returns σ⁽ʲ⁾(λ0)/j! for every j at once.

Why a tape and not generated code: numba compiles a function once per distinct callee, and cannot
cache a kernel specialized on a function argument (the type is the function object), so generated
per-path code would recompile the whole law stack for every path in every process; first-class
function pointers avoid that but cost ~0.2 µs per call with array arguments. A tape is data, so the
kernels compile once (cached on disk) for all paths, user expressions included.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import sympy

from . import taylor
from ._numba import kernel
from .layout import T_J

__all__ = ["Tape", "TapeError", "PackedTapes", "build_tape", "pack_tapes", "eval_tape", "check_law_supported"]

# Opcodes. a, b: argument nodes; value: the number of CONST / ADDC / SCALE / POW / POWI, the
# variable index of VAR. SINCOS writes sin into its own row and cos into the next (a PAIR node);
# SINHCOSH likewise, so sin and cos (sinh and cosh) of one argument cost one evaluation.
CONST, VAR, ADD, ADDC, MUL, SCALE, POWI, POW, POWJ, DIV = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
SINCOS, SINHCOSH, PAIR, TAN, TANH, EXP, LOG, ATAN = 10, 11, 12, 13, 14, 15, 16, 17

_PAIRED = {sympy.sin: (SINCOS, 0), sympy.cos: (SINCOS, 1), sympy.sinh: (SINHCOSH, 0), sympy.cosh: (SINHCOSH, 1)}
_FUNCTIONS = {sympy.tan: TAN, sympy.tanh: TANH, sympy.exp: EXP, sympy.log: LOG, sympy.atan: ATAN}


class TapeError(ValueError):
    """An expression with a node the tape does not support."""


class Tape(NamedTuple):
    """Nodes of an expression DAG and the nodes that are its outputs (built in Python; the kernels
    see several tapes packed into one node array, :func:`pack_tapes`)."""

    op: np.ndarray  # (n,) int64
    a: np.ndarray  # (n,) int64
    b: np.ndarray  # (n,) int64
    value: np.ndarray  # (n,) float64
    outputs: np.ndarray  # (m,) int64


class _Builder:
    def __init__(self, variables: Sequence[str]):
        self.variables = {name: i for i, name in enumerate(variables)}
        self.nodes: list[tuple[int, int, int, float]] = []
        self.memo: dict = {}

    def node(self, op: int, a: int = -1, b: int = -1, value: float = 0.0) -> int:
        key = (op, a, b, value)
        if key not in self.memo:
            self.memo[key] = len(self.nodes)
            self.nodes.append(key)
        return self.memo[key]

    def const(self, value: float) -> int:
        return self.node(CONST, value=float(value))

    def product(self, factors) -> int:
        index = self.visit(factors[0])
        for factor in factors[1:]:
            index = self.node(MUL, index, self.visit(factor))
        return index

    def visit(self, expr: sympy.Expr) -> int:
        if expr.is_Symbol:
            if expr.name not in self.variables:
                raise TapeError(f"unknown variable {expr.name!r} (expected one of {sorted(self.variables)})")
            return self.node(VAR, value=float(self.variables[expr.name]))
        if expr.is_number:
            value = complex(expr)
            if value.imag != 0:
                raise TapeError(f"complex constant {expr}")
            return self.const(value.real)
        if expr.is_Add:
            constant, terms = expr.as_coeff_add()
            index = self.visit(terms[0])
            for term in terms[1:]:
                index = self.node(ADD, index, self.visit(term))
            return self.node(ADDC, index, value=float(constant)) if constant != 0 else index
        if expr.is_Mul:
            coeff, factors = expr.as_coeff_mul()
            numerator = [f for f in factors if not (f.is_Pow and f.exp == -1)]
            denominator = [f.base for f in factors if f.is_Pow and f.exp == -1]
            index = self.product(numerator) if numerator else self.const(1.0)
            if denominator:
                index = self.node(DIV, index, self.product(denominator))
            return self.node(SCALE, index, value=float(coeff)) if coeff != 1 else index
        if expr.is_Pow:
            base, exponent = expr.as_base_exp()
            if exponent.is_number:
                e = float(exponent)
                if e.is_integer() and 0 <= e <= 4:
                    return self.node(POWI, self.visit(base), value=e)
                return self.node(POW, self.visit(base), value=e)
            if base.is_number:  # c**x = exp(x log c), as jets.Jet.__rpow__
                return self.node(EXP, self.node(SCALE, self.visit(exponent), value=float(sympy.log(base))))
            return self.node(POWJ, self.visit(base), self.visit(exponent))
        if expr.func in _PAIRED and len(expr.args) == 1:
            op, second = _PAIRED[expr.func]
            a = self.visit(expr.args[0])
            key = (op, a, -1, 0.0)
            if key not in self.memo:
                self.node(op, a)
                self.nodes.append((PAIR, -1, -1, 0.0))
            return self.memo[key] + second
        if expr.func in _FUNCTIONS and len(expr.args) == 1:
            return self.node(_FUNCTIONS[expr.func], self.visit(expr.args[0]))
        raise TapeError(f"unsupported expression node {expr.func.__name__} in {expr}")


def build_tape(exprs: Sequence[sympy.Expr], variables: Sequence[str]) -> Tape:
    """The tape of several expressions over ``variables`` (shared subexpressions become one node)."""
    builder = _Builder(variables)
    outputs = [builder.visit(sympy.sympify(e)) for e in exprs]
    nodes = builder.nodes
    return Tape(
        op=np.array([n[0] for n in nodes], dtype=np.int64),
        a=np.array([n[1] for n in nodes], dtype=np.int64),
        b=np.array([n[2] for n in nodes], dtype=np.int64),
        value=np.array([n[3] for n in nodes], dtype=np.float64),
        outputs=np.array(outputs, dtype=np.int64),
    )


def check_law_supported(path, speed) -> None:
    """Raise TapeError if the path's σ or s, or the speed profile, has a node the tapes lack."""
    build_tape(path.sigma_expr, ["lam"])
    if path.s_expr is not None:
        build_tape(path.s_expr, ["y1", "y2", "y3"])
    build_tape([sympy.sympify(speed.expr)], ["arc"])


class PackedTapes(NamedTuple):
    """Several tapes in one node array, node indices made absolute; ranges[t] = (start, stop)."""

    code: np.ndarray  # (n, 4) int64: op, a, b, 0
    value: np.ndarray  # (n,) float64
    ranges: list[tuple[int, int]]
    outputs: list[list[int]]


def pack_tapes(tapes: Sequence[Tape]) -> PackedTapes:
    codes, values, ranges, outputs = [], [], [], []
    offset = 0
    for tape in tapes:
        n = len(tape.op)
        shift = np.where(tape.a >= 0, tape.a + offset, -1), np.where(tape.b >= 0, tape.b + offset, -1)
        codes.append(np.stack([tape.op, shift[0], shift[1], np.zeros(n, dtype=np.int64)], axis=1))
        values.append(tape.value)
        ranges.append((offset, offset + n))
        outputs.append([int(o) + offset for o in tape.outputs])
        offset += n
    code = np.concatenate(codes).astype(np.int64) if codes else np.zeros((0, 4), dtype=np.int64)
    value = np.concatenate(values).astype(np.float64) if values else np.zeros(0)
    return PackedTapes(np.ascontiguousarray(code), np.ascontiguousarray(value), ranges, outputs)


@kernel
def eval_tape(code, value, start, stop, inputs, n, work, W):
    """Evaluate nodes start ≤ i < stop on jets of n coefficients; variable j is the jet ``inputs[j]``.

    Node i's jet is left in ``work[i]``; the composite functions use rows T_J.. of the scratch W.
    """
    t0, t1 = W[T_J], W[T_J + 1]
    for i in range(start, stop):
        op = code[i, 0]
        out = work[i]
        v = value[i]
        if op == PAIR:  # written by the SINCOS / SINHCOSH node before it
            continue
        if op == CONST:
            for k in range(n):
                out[k] = 0.0
            out[0] = v
            continue
        if op == VAR:
            src = inputs[int(v)]
            for k in range(n):
                out[k] = src[k]
            continue
        x = work[code[i, 1]]
        if op == ADD:
            y = work[code[i, 2]]
            for k in range(n):
                out[k] = x[k] + y[k]
        elif op == ADDC:
            for k in range(n):
                out[k] = x[k]
            out[0] += v
        elif op == MUL:
            taylor.mul(x, work[code[i, 2]], out, n)
        elif op == DIV:
            taylor.div(x, work[code[i, 2]], out, n)
        elif op == SCALE:
            for k in range(n):
                out[k] = v * x[k]
        elif op == SINCOS:
            taylor.sincos(x, out, work[i + 1], n)
        elif op == SINHCOSH:
            taylor.sinhcosh(x, out, work[i + 1], n)
        elif op == POWI:
            taylor.power_int(x, int(v), out, n, t0)
        elif op == POW:
            taylor.power(x, v, out, n)
        elif op == EXP:
            taylor.exp(x, out, n)
        elif op == LOG:
            taylor.log(x, out, n)
        elif op == TAN:
            taylor.sincos(x, t0, t1, n)
            taylor.div(t0, t1, out, n)
        elif op == TANH:
            taylor.sinhcosh(x, t0, t1, n)
            taylor.div(t0, t1, out, n)
        elif op == ATAN:
            taylor.atan(x, out, n, t0, t1)
        else:  # POWJ: x**y = exp(y log x), as jets.py
            taylor.log(x, t0, n)
            taylor.mul(work[code[i, 2]], t0, t1, n)
            taylor.exp(t1, out, n)
