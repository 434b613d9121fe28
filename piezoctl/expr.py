"""Transfer-function expressions: a small grammar, never ``eval``.

Grammar (usual precedence, ``^`` and ``**`` bind tighter than unary minus, right associative)::

    expr   := term (('+' | '-') term)*
    term   := unary (('*' | '/' | <implicit>) unary)*
    unary  := ('+' | '-') unary | power
    power  := atom (('^' | '**') unary)?
    atom   := NUMBER | 's' | NAME | 'exp' '(' expr ')' | 'pi' | '(' expr ')'

Implicit multiplication joins a number, a name or a closing parenthesis to a following number,
name or opening parenthesis: ``2s``, ``2(s+1)``, ``(s+1)(s+2)``, ``k(s+39850)``.
``exp(-T*s)`` is an input delay of T seconds (``exp(c - T*s)`` also carries the gain e^c).
Exponents must be integer constants. Every other name is a parameter of a family.

An expression evaluates to a batch of rational functions with delay,
``num(s)/den(s) * exp(-delay*s)``, one per parameter vector, with coefficient arrays of shape
(batch, n_coef) so that a whole parameter batch is handled without a Python loop.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from piezoctl.errors import ExpressionError

_FUNCTIONS = {"exp"}
_CONSTANTS = {"pi": np.pi}
_TOKEN = re.compile(
    r"(?P<ws>\s+)"
    r"|(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
    r"|(?P<op>\*\*|[-+*/^()])"
)


@dataclass(frozen=True)
class Token:
    kind: str  # 'num', 'name', 'op', 'end'
    text: str
    pos: int


def tokenize(text: str) -> list[Token]:
    tokens: list[Token] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise ExpressionError(f"unexpected character {text[pos]!r}", text, pos)
        kind = m.lastgroup
        if kind != "ws":
            tokens.append(Token(kind, m.group(), pos))
        pos = m.end()
    tokens.append(Token("end", "", len(text)))
    return tokens


# --- AST -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Node:
    op: str  # 'num', 's', 'param', 'add', 'sub', 'mul', 'div', 'neg', 'pow', 'exp'
    pos: int
    args: tuple = ()
    value: float | str | int | None = None


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = tokenize(text)
        self.i = 0

    @property
    def tok(self) -> Token:
        return self.tokens[self.i]

    def error(self, msg: str, tok: Token | None = None):
        tok = tok or self.tok
        raise ExpressionError(msg, self.text, tok.pos)

    def accept(self, *ops: str) -> Token | None:
        t = self.tok
        if t.kind == "op" and t.text in ops:
            self.i += 1
            return t
        return None

    def parse(self) -> Node:
        if self.tok.kind == "end":
            self.error("empty expression")
        node = self.expr()
        if self.tok.kind != "end":
            self.error(f"unexpected {self.tok.text!r}")
        return node

    def expr(self) -> Node:
        node = self.term()
        while (t := self.accept("+", "-")) is not None:
            node = Node("add" if t.text == "+" else "sub", t.pos, (node, self.term()))
        return node

    def _starts_atom(self) -> bool:
        t = self.tok
        return t.kind in ("num", "name") or (t.kind == "op" and t.text == "(")

    def term(self) -> Node:
        node = self.unary()
        while True:
            t = self.accept("*", "/")
            if t is not None:
                node = Node("mul" if t.text == "*" else "div", t.pos, (node, self.unary()))
            elif self._starts_atom():
                pos = self.tok.pos
                if self.tok.kind == "num" and self.tokens[self.i - 1].kind == "num":
                    self.error("two numbers in a row")
                node = Node("mul", pos, (node, self.power()))
            else:
                return node

    def unary(self) -> Node:
        t = self.accept("-", "+")
        if t is not None:
            operand = self.unary()
            return Node("neg", t.pos, (operand,)) if t.text == "-" else operand
        return self.power()

    def power(self) -> Node:
        base = self.atom()
        t = self.accept("^", "**")
        if t is not None:
            return Node("pow", t.pos, (base, self.unary()))
        return base

    def atom(self) -> Node:
        t = self.tok
        if t.kind == "num":
            self.i += 1
            return Node("num", t.pos, value=float(t.text))
        if t.kind == "name":
            self.i += 1
            if t.text in _FUNCTIONS:
                if self.accept("(") is None:
                    self.error(f"expected '(' after {t.text}")
                arg = self.expr()
                if self.accept(")") is None:
                    self.error("expected ')'")
                return Node(t.text, t.pos, (arg,))
            if t.text == "s":
                return Node("s", t.pos)
            if t.text in _CONSTANTS:
                return Node("num", t.pos, value=_CONSTANTS[t.text])
            return Node("param", t.pos, value=t.text)
        if self.accept("(") is not None:
            node = self.expr()
            if self.accept(")") is None:
                self.error("expected ')' to close the parenthesis")
            return node
        if t.kind == "end":
            self.error("expression ends too early")
        self.error(f"unexpected {t.text!r}")


def parse(text: str) -> Node:
    """Parse ``text`` into an AST; raises :class:`ExpressionError` pointing at the bad character."""
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression string, got {type(text).__name__}")
    return _Parser(text).parse()


def parameter_names(node: Node) -> list[str]:
    """Names of the parameters in order of first appearance."""
    out: list[str] = []

    def walk(n: Node):
        if n.op == "param" and n.value not in out:
            out.append(n.value)
        for a in n.args:
            walk(a)

    walk(node)
    return out


# --- batched polynomial arithmetic (coefficients highest power first, shape (B, n)) -------
def poly_add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.shape[1], b.shape[1])
    out = np.zeros((max(a.shape[0], b.shape[0]), n), dtype=np.result_type(a, b))
    out[:, n - a.shape[1]:] += a
    out[:, n - b.shape[1]:] += b
    return out


def poly_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    na, nb = a.shape[1], b.shape[1]
    out = np.zeros((max(a.shape[0], b.shape[0]), na + nb - 1), dtype=np.result_type(a, b))
    for i in range(na):  # loop over the (few) coefficients, never over the batch
        out[:, i:i + nb] += a[:, i:i + 1] * b
    return out


def poly_eval(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Horner evaluation of a batch of polynomials ``c`` (B, n) at points ``x`` -> (B, len(x))."""
    x = np.asarray(x)
    out = np.broadcast_to(c[:, :1], (c.shape[0], x.shape[-1])).astype(complex)
    for k in range(1, c.shape[1]):
        out = out * x + c[:, k:k + 1]
    return out


def poly_trim(c: np.ndarray, rtol: float = 0.0) -> np.ndarray:
    """Drop leading coefficients that are zero (relative to the largest) in every batch row."""
    scale = np.max(np.abs(c), axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    small = np.all(np.abs(c) <= rtol * scale, axis=0)
    k = 0
    while k < c.shape[1] - 1 and small[k]:
        k += 1
    return c[:, k:]


@dataclass
class RationalBatch:
    """A batch of ``num/den * exp(-delay*s)``: num (B, n), den (B, m), delay (B,)."""

    num: np.ndarray
    den: np.ndarray
    delay: np.ndarray

    @property
    def size(self) -> int:
        return max(self.num.shape[0], self.den.shape[0], self.delay.shape[0])


def _const(value, batch: int) -> RationalBatch:
    v = np.broadcast_to(np.asarray(value, dtype=float), (batch,)).reshape(batch, 1)
    return RationalBatch(v.copy(), np.ones((batch, 1)), np.zeros(batch))


class Expression:
    """A parsed transfer-function expression, possibly with named parameters.

    Examples
    --------
    >>> e = Expression("k*(s+39850)/(s^2+a1*s+a0)*exp(-0.0002*s)")
    >>> e.params
    ['k', 'a1', 'a0']
    """

    def __init__(self, text: str):
        self.text = text
        self.tree = parse(text)
        self.params = parameter_names(self.tree)

    def __repr__(self) -> str:
        return f"Expression({self.text!r})"

    def evaluate(self, values: dict[str, np.ndarray] | None = None) -> RationalBatch:
        """Evaluate for a batch of parameter values (each an array of shape (B,) or a scalar)."""
        values = dict(values or {})
        missing = [p for p in self.params if p not in values]
        if missing:
            raise ExpressionError(f"no value given for parameter(s) {', '.join(missing)}",
                                  self.text)
        arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in values.items()}
        batch = max([a.shape[0] for a in arrays.values()] + [1])
        for k, a in arrays.items():
            if a.ndim != 1 or a.shape[0] not in (1, batch):
                raise ExpressionError(f"parameter {k}: expected a scalar or an array of {batch}")
        out = self._eval(self.tree, arrays, batch)
        num = poly_trim(out.num)
        den = poly_trim(out.den)
        if np.any(np.all(den == 0, axis=1)):
            raise ExpressionError("division by zero (the denominator is identically 0)",
                                  self.text)
        return RationalBatch(np.broadcast_to(num, (batch, num.shape[1])).copy(),
                             np.broadcast_to(den, (batch, den.shape[1])).copy(),
                             np.broadcast_to(out.delay, (batch,)).copy())

    def _err(self, msg: str, node: Node):
        raise ExpressionError(msg, self.text, node.pos)

    def _eval(self, n: Node, vals: dict, B: int) -> RationalBatch:
        op = n.op
        if op == "num":
            return _const(n.value, B)
        if op == "param":
            return _const(vals[n.value], B)
        if op == "s":
            return RationalBatch(np.tile([1.0, 0.0], (B, 1)), np.ones((B, 1)), np.zeros(B))
        if op == "neg":
            a = self._eval(n.args[0], vals, B)
            return RationalBatch(-a.num, a.den, a.delay)
        if op in ("add", "sub"):
            a = self._eval(n.args[0], vals, B)
            b = self._eval(n.args[1], vals, B)
            if not np.allclose(a.delay, b.delay, rtol=1e-12, atol=1e-15):
                self._err("terms with different delays cannot be added "
                          "(a sum of delays is not a rational function times one delay)", n)
            bn = -b.num if op == "sub" else b.num
            if a.den.shape == b.den.shape and np.array_equal(a.den, b.den):
                return RationalBatch(poly_add(a.num, bn), a.den, a.delay)
            return RationalBatch(poly_add(poly_mul(a.num, b.den), poly_mul(bn, a.den)),
                                 poly_mul(a.den, b.den), a.delay)
        if op == "mul":
            a = self._eval(n.args[0], vals, B)
            b = self._eval(n.args[1], vals, B)
            return RationalBatch(poly_mul(a.num, b.num), poly_mul(a.den, b.den),
                                 a.delay + b.delay)
        if op == "div":
            a = self._eval(n.args[0], vals, B)
            b = self._eval(n.args[1], vals, B)
            if np.any(b.delay != 0):
                self._err("dividing by a delay gives a prediction exp(+T*s), which is not causal",
                          n)
            if np.any(np.all(b.num == 0, axis=1)):
                self._err("division by zero", n)
            return RationalBatch(poly_mul(a.num, b.den), poly_mul(a.den, b.num), a.delay)
        if op == "pow":
            base = self._eval(n.args[0], vals, B)
            ex = self._eval(n.args[1], vals, B)
            ex_num = poly_trim(ex.num)
            if (ex_num.shape[1] != 1 or poly_trim(ex.den).shape[1] != 1
                    or np.any(ex.delay != 0)):
                self._err("an exponent must be a constant integer", n)
            e = ex_num[:, 0] / poly_trim(ex.den)[:, 0]
            if not np.all(e == e[0]) or e[0] != round(e[0]) or abs(e[0]) > 64:
                self._err("an exponent must be a constant integer (|n| <= 64)", n)
            k = int(round(e[0]))
            if k < 0:
                if np.any(base.delay != 0):
                    self._err("a delay cannot be raised to a negative power (not causal)", n)
                base = RationalBatch(base.den, base.num, base.delay)
                k = -k
            out = _const(1.0, B)
            for _ in range(k):
                out = RationalBatch(poly_mul(out.num, base.num), poly_mul(out.den, base.den),
                                    out.delay + base.delay)
            return out
        if op == "exp":
            a = self._eval(n.args[0], vals, B)
            num = poly_trim(a.num)
            den = poly_trim(a.den)
            if den.shape[1] != 1 or num.shape[1] > 2 or np.any(a.delay != 0):
                self._err("exp() must hold a delay of the form exp(-T*s) with T >= 0", n)
            num = num / den
            if num.shape[1] == 1:  # exp(constant)
                return _const(np.exp(num[:, 0]), B)
            slope, const = num[:, 0], num[:, 1]
            if np.any(slope > 0):
                self._err("exp(+T*s) is a prediction, not a delay: use exp(-T*s) with T >= 0", n)
            return RationalBatch(np.exp(const).reshape(B, 1), np.ones((B, 1)), -slope)
        raise AssertionError(f"unknown node {op}")  # pragma: no cover
