"""A whitelisting evaluator for the surface expressions of design files: data, never code.

An expression like ``"4*sin(2*pi*x/40)"`` is parsed with :mod:`ast` and accepted only if every node is
a number, one of the allowed names, an arithmetic operator (``+ - * / ** %`` and unary ``+ -``) or a
call of an allowed math function with positional arguments.  Attribute access, subscripts, keywords,
comprehensions, lambdas, strings, comparisons and any other name are refused with
:class:`~evocad.errors.DesignError`.  The accepted tree is evaluated with numpy on whole arrays; every
constant is a float, so ``**`` can overflow to ``inf`` (reported) but never build huge integers.

Variables: ``x``, ``y`` (mm, grid centred on the origin), ``u = x / W``, ``v = y / H`` (normalised to
-0.5..0.5), ``W``, ``H`` (grid size, mm); constants ``pi``, ``e``, ``tau``.
"""

from __future__ import annotations

import ast
import math
from typing import Callable, Mapping

import numpy as np

from .errors import DesignError

__all__ = ["compile_expression", "Expression", "FUNCTIONS", "CONSTANTS", "VARIABLES"]

MAX_LENGTH = 2000
MAX_NODES = 500

FUNCTIONS: Mapping[str, Callable[..., np.ndarray]] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan,
    "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan, "atan2": np.arctan2,
    "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh,
    "exp": np.exp, "log": np.log, "log10": np.log10, "sqrt": np.sqrt,
    "abs": np.abs, "hypot": np.hypot, "min": np.minimum, "max": np.maximum,
    "floor": np.floor, "ceil": np.ceil,
}
_ARITY = {"atan2": 2, "hypot": 2, "min": 2, "max": 2}
CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau}
VARIABLES = ("x", "y", "u", "v", "W", "H")

_BINOPS = {
    ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
    ast.Pow: np.power, ast.Mod: np.mod,
}
_UNOPS = {ast.USub: np.negative, ast.UAdd: np.positive}


class Expression:
    """A validated expression in x, y (and u, v, W, H); call it with numpy arrays (mm)."""

    def __init__(self, source: str, tree: ast.Expression):
        self.source = source
        self._tree = tree
        self.names = sorted({n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} & set(VARIABLES))

    def __call__(self, x: "np.ndarray | float", y: "np.ndarray | float", W: float = 1.0, H: float = 1.0) -> np.ndarray:
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
        env = {"x": xa, "y": ya, "u": xa / W, "v": ya / H, "W": float(W), "H": float(H)}
        with np.errstate(all="ignore"):
            out = _eval(self._tree.body, env)
        return np.broadcast_to(np.asarray(out, dtype=float), np.broadcast(xa, ya).shape).copy()

    def __repr__(self) -> str:
        return f"Expression({self.source!r})"


def _eval(node: ast.AST, env: Mapping[str, object]):
    if isinstance(node, ast.Constant):
        return float(node.value)  # validated: int or float
    if isinstance(node, ast.Name):
        return env[node.id] if node.id in env else CONSTANTS[node.id]
    if isinstance(node, ast.BinOp):
        return _BINOPS[type(node.op)](_eval(node.left, env), _eval(node.right, env))
    if isinstance(node, ast.UnaryOp):
        return _UNOPS[type(node.op)](_eval(node.operand, env))
    if isinstance(node, ast.Call):
        return FUNCTIONS[node.func.id](*(_eval(a, env) for a in node.args))  # type: ignore[attr-defined]
    raise AssertionError(f"unvalidated node {type(node).__name__}")  # pragma: no cover


def _check_number(value: "int | float", key: str) -> None:
    """A literal must be a finite double: a 1000-digit integer or ``1e999`` is refused here, not later."""
    try:
        f = float(value)
    except OverflowError:
        big = abs(int(value))
        digits = len(str(big)) if big.bit_length() < 13000 else math.floor(math.log10(big)) + 1  # str(): <= 4300 digits
        raise DesignError(f"holds a number of about {digits} digits, beyond the largest double (1.8e308)",
                          key=key) from None
    if not math.isfinite(f):
        raise DesignError("holds a number beyond the largest double (1.8e308)", key=key)


def compile_expression(source: object, key: str = "target.surface") -> Expression:
    """Parse and validate ``source``; raise :class:`DesignError` naming ``key`` if it is not allowed."""
    if not isinstance(source, str):
        raise DesignError(f"must be a string expression in x and y, got {type(source).__name__}", key=key)
    text = source.strip()
    if not text:
        raise DesignError("is empty; give an expression in x and y such as '4*sin(2*pi*x/40)'", key=key)
    if len(text) > MAX_LENGTH:
        raise DesignError(f"is longer than {MAX_LENGTH} characters", key=key)
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise DesignError(f"is not a valid expression ({exc.msg} at column {exc.offset})", key=key) from None
    count = 0
    allowed_names = set(VARIABLES) | set(CONSTANTS)
    for node in ast.walk(tree):
        count += 1
        if count > MAX_NODES:
            raise DesignError(f"has more than {MAX_NODES} terms", key=key)
        if isinstance(node, (ast.Expression, ast.Load)) or type(node) in _BINOPS or type(node) in _UNOPS:
            continue
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise DesignError(f"may contain only numbers, not {node.value!r}", key=key)
            _check_number(node.value, key)
            continue
        if isinstance(node, ast.Name):
            if node.id not in allowed_names and node.id not in FUNCTIONS:
                raise DesignError(
                    f"uses unknown name {node.id!r}; allowed: variables {', '.join(VARIABLES)}, constants "
                    f"{', '.join(CONSTANTS)}, functions {', '.join(FUNCTIONS)}", key=key)
            continue
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINOPS:
                raise DesignError(f"uses operator {type(node.op).__name__}; allowed: + - * / ** %", key=key)
            continue
        if isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNOPS:
                raise DesignError(f"uses operator {type(node.op).__name__}; allowed: unary + and -", key=key)
            continue
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise DesignError(f"calls {what!r}, which is not an allowed function ({', '.join(FUNCTIONS)})", key=key)
            if node.keywords:
                raise DesignError(f"passes keyword arguments to {node.func.id}(); only positional arguments are allowed", key=key)
            want = _ARITY.get(node.func.id, 1)
            if len(node.args) != want or any(isinstance(a, ast.Starred) for a in node.args):
                raise DesignError(f"{node.func.id}() takes {want} argument(s), got {len(node.args)}", key=key)
            continue
        raise DesignError(
            f"contains {type(node).__name__!r}, which is not allowed: only numbers, x, y, u, v, W, H, pi, e, tau, "
            "+ - * / ** % and math functions", key=key)
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in FUNCTIONS:
            # a function name used as a value, e.g. 'sin + 1'
            parent_ok = any(isinstance(c, ast.Call) and c.func is node for c in ast.walk(tree))
            if not parent_ok:
                raise DesignError(f"uses function {node.id!r} without calling it", key=key)
    return Expression(text, tree)
