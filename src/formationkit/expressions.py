"""Scalar expressions from scenario files (``"3 + 3*exp(-0.18*(t-15))"``), compiled once.

Scenario files describe time-varying quantities (formation scale, leader
input, initial states) as expressions in a few named symbols.  The text is
first tokenized and checked against a whitelist (numbers, arithmetic
operators, parentheses, the allowed symbols and the functions below), because
SymPy's parser evaluates its input with Python's ``eval``; only then is it
parsed by SymPy and compiled with :func:`sympy.lambdify` into NumPy functions.  Time derivatives
are exact (symbolic), which (4.5) needs for ``dh/dt``; the derivative of a step, a sign or a kink
(``step``, ``sign``, ``Abs``, ``Min``, ``Max``) is taken almost everywhere (the Dirac impulse at the
switching instant is dropped, as at a formation phase switch).

Cost is bounded before SymPy sees the text (issue 13): at most :data:`MAX_LENGTH` characters,
:data:`MAX_NODES` syntax nodes nested at most :data:`MAX_DEPTH` deep, constant exponents of at most
:data:`MAX_EXPONENT` in magnitude, and every constant subexpression finite and real (``1/0``,
``log(-1)``, ``sqrt(-2)``, ``1e400``, ``10**(10**10)`` are refused with the key).  Symbolic work on
the parsed expressions (integrals, simplification) runs under :func:`time_limit`.  Whether an
expression is finite over its domain (the run's time grid, every follower) is checked by
:func:`require_finite`, which ``design`` calls for every expression of a scenario.
"""

from __future__ import annotations

import ast
import contextlib
import io
import math
import os
import signal
import threading
import tokenize
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy
from sympy.parsing.sympy_parser import parse_expr, standard_transformations

from .errors import ScenarioError

__all__ = [
    "parse",
    "ExpressionVector",
    "require_finite",
    "time_limit",
    "working_on",
    "MAX_LENGTH",
    "MAX_NODES",
    "MAX_DEPTH",
    "MAX_EXPONENT",
    "MAX_CONSTANT_EXPONENT",
]

#: Longest expression text [characters].
MAX_LENGTH = 2000
#: Most syntax nodes (numbers, symbols, operators, calls) in one expression.
MAX_NODES = 400
#: Deepest nesting of operators and calls.
MAX_DEPTH = 32
#: Largest magnitude of a constant exponent of a symbolic base (``t**100`` is fine, ``t**(10**10)`` is refused).
MAX_EXPONENT = 100
#: Largest magnitude of a constant exponent of a number (``10**300`` is fine, ``2**(-10**10)`` is refused).
MAX_CONSTANT_EXPONENT = 10_000

_FUNCTIONS = {
    name: getattr(sympy, name)
    for name in ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "atan", "atan2", "Abs", "sign", "Min", "Max")
}
_FUNCTIONS.update({"abs": sympy.Abs, "pi": sympy.pi, "min": sympy.Min, "max": sympy.Max})
_FUNCTIONS["Heaviside"] = lambda x: sympy.Heaviside(x, 1)
_FUNCTIONS["step"] = _FUNCTIONS["Heaviside"]


_OPERATORS = {"+", "-", "*", "/", "**", "(", ")", ","}
_LAYOUT = {tokenize.NEWLINE, tokenize.NL, tokenize.ENDMARKER, tokenize.INDENT, tokenize.DEDENT}


def _check_tokens(text: str, allowed: Sequence[str], where: str) -> None:
    """Refuse anything but numbers, arithmetic, parentheses, allowed symbols and known functions."""
    names = set(allowed) | set(_FUNCTIONS)
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, SyntaxError, IndentationError) as exc:
        raise ScenarioError(f"{where} = {text!r} is not a valid expression ({exc})") from None
    for tok in tokens:
        if tok.type in _LAYOUT or tok.type == tokenize.NUMBER:
            continue
        if tok.type == tokenize.OP and tok.string in _OPERATORS:
            continue
        if tok.type == tokenize.NAME and tok.string in names:
            continue
        functions = sorted(k for k in _FUNCTIONS if k != "pi")
        if tok.type == tokenize.NAME and tok.string.isidentifier() and not tok.string.startswith("_"):
            raise ScenarioError(
                f"{where} = {text!r} uses unknown symbol(s) [{tok.string!r}]: allowed are {list(allowed)} and "
                f"functions {functions} (and the constant pi)"
            )
        raise ScenarioError(
            f"{where} = {text!r} is not a valid expression: {tok.string!r} is not allowed (use numbers, "
            f"+ - * / ** ( ), the symbols {list(allowed)} and the functions {functions})"
        )


def _sign(x: float) -> float:
    return math.copysign(1.0, x) if x else 0.0


#: Real (float) counterparts of the functions, to fold constant subexpressions before SymPy does.
_REAL = {
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "exp": math.exp,
    "log": math.log,
    "sqrt": math.sqrt,
    "tanh": math.tanh,
    "atan": math.atan,
    "atan2": math.atan2,
    "Abs": abs,
    "abs": abs,
    "sign": _sign,
    "Min": min,
    "min": min,
    "Max": max,
    "max": max,
    "Heaviside": lambda x: 1.0 if x >= 0 else 0.0,
    "step": lambda x: 1.0 if x >= 0 else 0.0,
}
_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: math.pow,
}
#: Operators of one associative chain (``a + b - c``, ``a * b / c``); a power nests.
_FAMILY = {ast.Add: "sum", ast.Sub: "sum", ast.Mult: "product", ast.Div: "product"}


class _Bounds(ast.NodeVisitor):
    """Size, depth and constant checks on the syntax tree (no evaluation of anything but floats)."""

    def __init__(self, text: str, where: str) -> None:
        self.text, self.where, self.nodes, self.depth = text, where, 0, 0

    def fail(self, node: ast.AST, problem: str) -> ScenarioError:
        part = ast.get_source_segment(self.text, node) or self.text
        if part == self.text:
            return ScenarioError(f"{self.where} = {self.text!r} {problem}")
        return ScenarioError(f"{self.where} = {self.text!r}: {part!r} {problem}")

    def value(self, node: ast.AST, depth: int = 1) -> float | None:
        """The float value of a constant subtree (None where it depends on a symbol)."""
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise ScenarioError(
                f"{self.where} = {self.text[:60]!r}...: more than {MAX_NODES} terms: expected a "
                "shorter expression (split it, or precompute constants)"
            )
        if depth > MAX_DEPTH:
            raise ScenarioError(
                f"{self.where} = {self.text[:60]!r}...: nested more than {MAX_DEPTH} levels deep: "
                "expected a flatter expression"
            )
        if isinstance(node, ast.Expression):
            return self.value(node.body, depth)
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, complex):
                raise self.fail(node, "is imaginary: expected real numbers")
            try:
                x = float(v)
            except (OverflowError, ValueError, TypeError):
                raise self.fail(node, "is too large for a double (|x| < 1.8e308)") from None
            if not math.isfinite(x):
                raise self.fail(node, "is too large for a double (|x| < 1.8e308)")
            return x
        if isinstance(node, ast.Name):
            return math.pi if node.id == "pi" else None
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            x = self.value(node.operand, depth + 1)
            return None if x is None else (-x if isinstance(node.op, ast.USub) else x)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            # a flat chain such as a + b - c + ... is long, not deep: its left operands keep the depth
            chain = isinstance(node.left, ast.BinOp) and _FAMILY.get(type(node.left.op), 0) == _FAMILY.get(
                type(node.op), 1
            )
            a, b = self.value(node.left, depth if chain else depth + 1), self.value(node.right, depth + 1)
            # SymPy expands powers exactly: a symbolic base allows small exponents, a number a larger one
            limit = MAX_EXPONENT if a is None else MAX_CONSTANT_EXPONENT
            if isinstance(node.op, ast.Pow) and b is not None and abs(b) > limit:
                raise self.fail(
                    node,
                    f"has the exponent {b:.6g}: expected |exponent| <= {limit}"
                    + (" for a power of a symbol" if a is None else "")
                    + " (write fast growth with exp(...))",
                )
            if isinstance(node.op, ast.Div) and b == 0:
                raise self.fail(node, "divides by zero")
            return None if a is None or b is None else self.fold(node, _BINARY[type(node.op)], a, b)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            self.nodes += 1
            args = [self.value(a, depth + 1) for a in node.args]
            f = _REAL.get(node.func.id)
            if f is None or any(a is None for a in args):
                return None
            return self.fold(node, f, *args)
        if isinstance(node, ast.Tuple):
            raise ScenarioError(f"{self.where} = {self.text!r} is not a scalar expression")
        raise ScenarioError(f"{self.where} = {self.text!r} is not a valid expression")

    def fold(self, node: ast.AST, f, *args: float) -> float | None:
        try:
            x = f(*args)
        except ZeroDivisionError:
            raise self.fail(node, "divides by zero") from None
        except OverflowError:
            raise self.fail(node, "overflows a double (|x| < 1.8e308)") from None
        except ValueError:
            raise self.fail(node, "is not a real number (a logarithm, root or power of a negative number?)") from None
        except TypeError:  # wrong number of arguments: SymPy says so
            return None
        if isinstance(x, complex):
            raise self.fail(node, "is not a real number (a root or power of a negative number?)")
        if not math.isfinite(x):
            raise self.fail(node, "overflows a double (|x| < 1.8e308)")
        return float(x)


def _check_bounds(text: str, where: str) -> None:
    """Refuse expressions whose size, nesting, exponents or constants would make SymPy slow or wrong."""
    if len(text) > MAX_LENGTH:
        raise ScenarioError(f"{where} is an expression of {len(text)} characters: expected at most {MAX_LENGTH}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        raise ScenarioError(
            f"{where} = {text[:200]!r} is not a valid expression ({type(exc).__name__}: {getattr(exc, 'msg', exc)})"
        ) from None
    _Bounds(text.strip(), where).value(tree)


def parse(text: str | float | int, *, allowed: Sequence[str], where: str) -> sympy.Expr:
    """Parse one expression, allowing only the symbols in ``allowed``.

    Parameters
    ----------
    text : str or number
        E.g. ``"2*sin(t + (i-1)*pi/4)"``.
    allowed : sequence of str
        Free symbols the expression may use (e.g. ``("t",)``).
    where : str
        The scenario key, for error messages (``"formation.phases[1].scale"``).

    Raises
    ------
    ScenarioError
        If the text is not an expression or uses another symbol.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ScenarioError(f"{where} = {text!r}: expected a number or an expression string")
    symbols = {name: sympy.Symbol(name, real=True) for name in allowed}
    if isinstance(text, (int, float)):
        if not math.isfinite(text):
            raise ScenarioError(f"{where} = {text!r}: expected a finite number")
        return sympy.Float(text) if isinstance(text, float) else sympy.Integer(text)
    if not text.strip():
        raise ScenarioError(f"{where} is an empty string: expected an expression such as '0' or 'sin(t)'")
    if len(text) > MAX_LENGTH:
        raise ScenarioError(f"{where} is an expression of {len(text)} characters: expected at most {MAX_LENGTH}")
    _check_tokens(text, allowed, where)
    _check_bounds(text, where)
    try:
        expr = parse_expr(
            text, local_dict={**_FUNCTIONS, **symbols}, transformations=standard_transformations, evaluate=True
        )
    except Exception as exc:  # SymPy raises SyntaxError, TokenError, TypeError ...
        raise ScenarioError(f"{where} = {text!r} is not a valid expression ({type(exc).__name__}: {exc})") from None
    if not isinstance(expr, sympy.Expr) or isinstance(expr, sympy.Tuple):
        raise ScenarioError(f"{where} = {text!r} is not a scalar expression")
    if expr.has(sympy.zoo, sympy.oo, -sympy.oo, sympy.nan):
        raise ScenarioError(f"{where} = {text!r} is not finite (it evaluates to {expr})")
    if expr.has(sympy.I):
        raise ScenarioError(f"{where} = {text!r} is not real (it evaluates to {expr}): expected a real expression")
    unknown = sorted(str(s) for s in expr.free_symbols if str(s) not in allowed)
    if unknown:
        raise ScenarioError(
            f"{where} = {text!r} uses unknown symbol(s) {unknown}: allowed are {list(allowed)} and functions "
            f"{sorted(k for k in _FUNCTIONS if k != 'pi')}"
        )
    # Re-map onto our symbols (parse_expr may create plain Symbols for names given in local_dict)
    return expr


@dataclass(frozen=True, eq=False)
class ExpressionVector:
    """A vector of expressions in named symbols, evaluated on NumPy arrays.

    Parameters
    ----------
    exprs : tuple of sympy.Expr
    symbols : tuple of str
        Argument order of :meth:`__call__`.

    Calling with broadcastable arrays returns an array of shape
    ``broadcast_shape + (len(exprs),)``.
    """

    exprs: tuple
    symbols: tuple[str, ...]

    def __post_init__(self) -> None:
        syms = [sympy.Symbol(s, real=True) for s in self.symbols]
        for e in self.exprs:
            if isinstance(e, sympy.Basic) and e.has(sympy.Integral):
                raise ScenarioError(
                    f"{e} has no closed form NumPy can evaluate (an integral SymPy cannot do, such as "
                    "phi(t) of formation.omega): give a simpler expression"
                )
        # One function for all components, with common subexpressions shared
        # (h and dh/dt of a rotating shape share every sin and cos).
        try:
            func = sympy.lambdify(syms, list(self.exprs), modules="numpy", cse=True)
        except Exception as exc:  # a SymPy function the NumPy printer does not know
            raise ScenarioError(
                f"{list(self.exprs)} cannot be compiled for NumPy ({type(exc).__name__}: "
                f"{str(exc).splitlines()[0]}): give a simpler expression"
            ) from None
        object.__setattr__(self, "_func", func)
        object.__setattr__(self, "_const", all(not e.free_symbols for e in self.exprs))
        if self._const:
            object.__setattr__(self, "_value", np.array([float(e) for e in self.exprs]))

    def __reduce__(self):
        # the compiled function is rebuilt from the expressions: a plan pickles and ships to workers
        return (type(self), (self.exprs, self.symbols))

    @classmethod
    def from_strings(cls, texts: Sequence, *, symbols: Sequence[str], where: str) -> ExpressionVector:
        exprs = tuple(parse(t, allowed=symbols, where=f"{where}[{k}]") for k, t in enumerate(texts))
        return cls(exprs, tuple(symbols))

    @property
    def is_constant(self) -> bool:
        return self._const

    def __len__(self) -> int:
        return len(self.exprs)

    def __call__(self, *args) -> np.ndarray:
        if self._const:
            shape = np.broadcast_shapes(*(np.shape(a) for a in args)) if args else ()
            return np.broadcast_to(self._value, shape + (len(self.exprs),))
        values = self._func(*args)
        if all(isinstance(a, (float, int)) for a in args):
            return np.array(values, dtype=float)
        shape = np.broadcast_shapes(*(np.shape(a) for a in args))
        out = np.empty(shape + (len(self.exprs),))
        for k, value in enumerate(values):
            out[..., k] = value
        return out

    def stacked(self, *args) -> np.ndarray:
        """Like calling, but components first: shape ``(len(exprs),) + broadcast_shape``."""
        if self._const:
            shape = np.broadcast_shapes(*(np.shape(a) for a in args)) if args else ()
            return np.broadcast_to(self._value.reshape((-1,) + (1,) * len(shape)), (len(self.exprs),) + shape)
        values = self._func(*args)
        shape = np.shape(args[0]) if len(args) == 1 else np.broadcast_shapes(*(np.shape(a) for a in args))
        if all(np.shape(v) == shape for v in values):
            return np.array(values, dtype=float)  # every component already full size: one copy
        out = np.empty((len(self.exprs),) + shape)
        for k, value in enumerate(values):
            out[k] = value
        return out

    def __add__(self, other: ExpressionVector) -> ExpressionVector:
        """Concatenation (one compiled function evaluates both)."""
        if self.symbols != other.symbols:
            raise ValueError("cannot concatenate expression vectors over different symbols")
        return ExpressionVector(self.exprs + other.exprs, self.symbols)

    def diff(self, symbol: str) -> ExpressionVector:
        """Exact derivative of every component with respect to ``symbol``."""
        s = sympy.Symbol(symbol, real=True)
        # almost everywhere: the impulses of d/dt step(t - a) are dropped (NumPy has no DiracDelta)
        exprs = tuple(_drop_impulses(sympy.diff(e, s)) for e in self.exprs)
        return ExpressionVector(exprs, self.symbols)

    def subs(self, **values) -> ExpressionVector:
        """Substitute expressions (SymPy) for symbols, keeping the argument list."""
        mapping = {sympy.Symbol(k, real=True): v for k, v in values.items()}
        return ExpressionVector(tuple(e.subs(mapping) for e in self.exprs), self.symbols)


def _drop_impulses(expr: sympy.Expr) -> sympy.Expr:
    return expr.replace(sympy.DiracDelta, lambda *args: sympy.S.Zero) if expr.has(sympy.DiracDelta) else expr


def _show(value: float) -> str:
    return f"{value:.6g}"


def require_finite(
    vector: ExpressionVector,
    domain: Mapping[str, np.ndarray],
    *,
    keys: Sequence[str],
    what: str = "",
    chunk: int = 1 << 18,
) -> None:
    """Evaluate ``vector`` on the Cartesian product of ``domain`` and refuse any value that is not finite.

    Parameters
    ----------
    vector : ExpressionVector
    domain : mapping of str to 1-D array
        The values of every symbol of ``vector`` (e.g. ``{"t": time grid, "i": follower ids}``);
        the expressions are evaluated on every combination, in chunks of at most ``chunk`` points.
    keys : sequence of str
        The scenario key of each component (``formation.phases[0].h[1]``), for the message.
    what : str
        How the domain is described in the message (``"on the run's time grid [0, 40] s"``).

    Raises
    ------
    ScenarioError
        Naming the key, the expression, the first point where it is NaN or infinite (a pole, a
        logarithm or root of a negative number, an overflow), and the value; also when NumPy
        cannot evaluate it at all.
    """
    if len(keys) != len(vector):
        raise ValueError(f"{len(keys)} keys for {len(vector)} expressions")
    axes = [np.asarray(domain[s], dtype=float).ravel() for s in vector.symbols]
    if vector.is_constant or any(a.size == 0 for a in axes):
        values = np.asarray(vector(*[a[:1] for a in axes]) if axes else vector(), dtype=float)
        _refuse_nonfinite(vector, values.reshape(-1, len(vector)), keys, vector.symbols, [], what)
        return
    inner = int(np.prod([a.size for a in axes[1:]], dtype=np.int64)) if len(axes) > 1 else 1
    step = max(1, chunk // max(inner, 1))
    for start in range(0, axes[0].size, step):
        head = axes[0][start : start + step]
        grids = np.meshgrid(head, *axes[1:], indexing="ij", copy=False) if len(axes) > 1 else [head]
        points = [g.ravel() for g in grids]
        try:
            with np.errstate(all="ignore"):
                raw = vector._func(*points)
                values = np.stack([np.broadcast_to(np.asarray(v), points[0].shape) for v in raw], axis=-1)
        except Exception as exc:  # NumPy or the compiled function could not evaluate it
            raise ScenarioError(
                f"{keys[0]} = {vector.exprs[0]} (or another of {list(keys)}) cannot be evaluated "
                f"({type(exc).__name__}: {exc}): give a simpler expression"
            ) from None
        _refuse_nonfinite(vector, values.reshape(-1, len(vector)), keys, vector.symbols, points, what)


def _refuse_nonfinite(vector, values, keys, symbols, points, what) -> None:
    if np.iscomplexobj(values):
        imaginary = np.abs(values.imag) > 0
        if imaginary.any():
            j, k = np.argwhere(imaginary)[0]
            raise ScenarioError(
                f"{keys[k]} = {vector.exprs[k]} is not real"
                + _at(symbols, points, j)
                + f" (it gives {values[j, k]}); it must be real {what}: check for a logarithm or root "
                "of a negative number"
            )
        values = values.real
    bad = ~np.isfinite(values)
    if not bad.any():
        return
    j, k = np.argwhere(bad)[0]
    raise ScenarioError(
        f"{keys[k]} = {vector.exprs[k]} is not finite"
        + _at(symbols, points, j)
        + f" (it gives {values[j, k]})"
        + (f"; it must be finite {what}" if what else "")
        + ": check for a pole (division by zero), a logarithm or root of a negative number, or an overflow"
    )


def _at(symbols, points, j) -> str:
    if not points:
        return ""
    parts = [f"{s} = {_show(float(p[j]))}" + (" s" if s in ("t", "tau") else "") for s, p in zip(symbols, points)]
    return " at " + ", ".join(parts)


_DEFAULT_TIME_LIMIT = 60.0


def _limit_seconds() -> float:
    text = os.environ.get("FORMATIONKIT_EXPRESSION_TIME_LIMIT", "")
    try:
        value = float(text) if text else _DEFAULT_TIME_LIMIT
    except ValueError:
        return _DEFAULT_TIME_LIMIT
    return value if value > 0 and math.isfinite(value) else _DEFAULT_TIME_LIMIT


_STAGES: list[str] = []


@contextlib.contextmanager
def working_on(keys: str) -> Iterator[None]:
    """Name the scenario keys whose symbolic work runs in this block, for :func:`time_limit`'s message."""
    _STAGES.append(keys)
    try:
        yield
    finally:
        _STAGES.pop()


class _TimeUp(BaseException):  # not Exception: SymPy's own `except Exception` must not swallow it
    pass


@contextlib.contextmanager
def time_limit(what: str, seconds: float | None = None) -> Iterator[None]:
    """Refuse work (SymPy integrals, simplification, derivatives) that takes longer than ``seconds``.

    The default, 60 s, is a backstop (the size limits of :func:`parse` refuse the known hangs at
    once); ``FORMATIONKIT_EXPRESSION_TIME_LIMIT`` [s] overrides it.  The limit is a ``SIGALRM``
    timer, so it applies in the main thread of a POSIX process where no other timer is running
    (nested limits: the outermost one holds); elsewhere the block runs unbounded, still under the
    size limits of :func:`parse`.  :func:`working_on` names the keys the message reports.

    Raises
    ------
    ScenarioError
        ``what`` (the scenario keys concerned) and the limit, when the block runs out of time.
    """
    seconds = _limit_seconds() if seconds is None else float(seconds)
    usable = (
        hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
        and signal.getitimer(signal.ITIMER_REAL)[0] == 0.0
        and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)
    )
    if not usable:
        yield
        return

    def expire(signum, frame):
        raise _TimeUp(_STAGES[-1] if _STAGES else what)

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    except _TimeUp as up:
        raise ScenarioError(
            f"{up.args[0]}: the symbolic work on these expressions did not finish within {seconds:g} s "
            "(an integral or simplification SymPy cannot do quickly): give simpler expressions "
            "(FORMATIONKIT_EXPRESSION_TIME_LIMIT sets the limit)"
        ) from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
