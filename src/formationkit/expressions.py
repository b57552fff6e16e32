"""Scalar expressions from scenario files (``"3 + 3*exp(-0.18*(t-15))"``), compiled once.

Scenario files describe time-varying quantities (formation scale, leader
input, initial states) as expressions in a few named symbols.  The text is
first tokenized and checked against a whitelist (numbers, arithmetic
operators, parentheses, the allowed symbols and the functions below), because
SymPy's parser evaluates its input with Python's ``eval``; only then is it
parsed by SymPy and compiled with :func:`sympy.lambdify` into NumPy functions.  Time derivatives
are exact (symbolic), which (4.5) needs for ``dh/dt``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import io
import tokenize

import numpy as np
import sympy
from sympy.parsing.sympy_parser import parse_expr, standard_transformations

from .errors import ScenarioError

__all__ = ["parse", "ExpressionVector"]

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
        return sympy.Float(text) if isinstance(text, float) else sympy.Integer(text)
    if not text.strip():
        raise ScenarioError(f"{where} is an empty string: expected an expression such as '0' or 'sin(t)'")
    _check_tokens(text, allowed, where)
    try:
        expr = parse_expr(text, local_dict={**_FUNCTIONS, **symbols}, transformations=standard_transformations,
                          evaluate=True)
    except Exception as exc:  # SymPy raises SyntaxError, TokenError, TypeError ...
        raise ScenarioError(f"{where} = {text!r} is not a valid expression ({type(exc).__name__}: {exc})") from None
    if not isinstance(expr, sympy.Expr) or isinstance(expr, sympy.Tuple):
        raise ScenarioError(f"{where} = {text!r} is not a scalar expression")
    if expr.has(sympy.zoo, sympy.oo, -sympy.oo, sympy.nan):
        raise ScenarioError(f"{where} = {text!r} is not finite (it evaluates to {expr})")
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
        # One function for all components, with common subexpressions shared
        # (h and dh/dt of a rotating shape share every sin and cos).
        func = sympy.lambdify(syms, list(self.exprs), modules="numpy", cse=True)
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
            return np.array(values, dtype=float)   # every component already full size: one copy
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
        return ExpressionVector(tuple(sympy.diff(e, s) for e in self.exprs), self.symbols)

    def subs(self, **values) -> ExpressionVector:
        """Substitute expressions (SymPy) for symbols, keeping the argument list."""
        mapping = {sympy.Symbol(k, real=True): v for k, v in values.items()}
        return ExpressionVector(tuple(e.subs(mapping) for e in self.exprs), self.symbols)
