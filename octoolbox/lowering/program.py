"""The code generator of :mod:`octoolbox.lowering` (the package's docstring describes it).

CasADi SX instruction lists -> batched numpy / torch source, and the folded
program the C backend (:mod:`octoolbox.lowering.native`) emits.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi
import numpy as np

__all__ = ["BACKENDS", "BatchedFunction", "clear_cache", "lower", "supported_ops"]

BACKENDS: tuple[str, ...] = ("numpy", "torch", "c", "auto")
"""``"c"``: compiled SIMD C (:mod:`octoolbox.lowering.native`); ``"auto"``: ``"c"`` where a C
compiler is found, else ``"numpy"`` (with a one-line notice)."""

# ----------------------------------------------------------------------------
# Operation table
# ----------------------------------------------------------------------------
# Each entry: op code -> (arity, template, kind).  ``template`` is a str.format
# pattern over the operand expressions ({0}, {1}).  Names used in templates are
# resolved in the backend namespace (see _numpy_namespace / _torch_namespace).
#   kind "op":   python operators / functions accepting python-float operands
#   kind "call": backend function that needs array operands; literal operands
#                are materialised as typed constants (0-d tensors for torch).
_OP_SPECS: dict[str, tuple[int, str, str]] = {
    "OP_ASSIGN": (1, "{0}", "op"),
    "OP_ADD": (2, "{0} + {1}", "op"),
    "OP_SUB": (2, "{0} - {1}", "op"),
    "OP_MUL": (2, "{0} * {1}", "op"),
    "OP_DIV": (2, "{0} / {1}", "op"),
    "OP_NEG": (1, "-{0}", "op"),
    "OP_TWICE": (1, "{0} + {0}", "op"),
    "OP_SQ": (1, "{0} * {0}", "op"),
    "OP_INV": (1, "1.0 / {0}", "op"),
    "OP_POW": (2, "pow({0}, {1})", "op"),
    "OP_CONSTPOW": (2, "pow({0}, {1})", "op"),
    "OP_SQRT": (1, "sqrt({0})", "call"),
    "OP_EXP": (1, "exp({0})", "call"),
    "OP_LOG": (1, "log({0})", "call"),
    "OP_SIN": (1, "sin({0})", "call"),
    "OP_COS": (1, "cos({0})", "call"),
    "OP_TAN": (1, "tan({0})", "call"),
    "OP_ASIN": (1, "asin({0})", "call"),
    "OP_ACOS": (1, "acos({0})", "call"),
    "OP_ATAN": (1, "atan({0})", "call"),
    "OP_SINH": (1, "sinh({0})", "call"),
    "OP_COSH": (1, "cosh({0})", "call"),
    "OP_TANH": (1, "tanh({0})", "call"),
    "OP_ASINH": (1, "asinh({0})", "call"),
    "OP_ACOSH": (1, "acosh({0})", "call"),
    "OP_ATANH": (1, "atanh({0})", "call"),
    "OP_ATAN2": (2, "atan2({0}, {1})", "call"),
    "OP_HYPOT": (2, "hypot({0}, {1})", "call"),
    "OP_LOG1P": (1, "log1p({0})", "call"),
    "OP_EXPM1": (1, "expm1({0})", "call"),
    "OP_ERF": (1, "erf({0})", "call"),
    "OP_ERFINV": (1, "erfinv({0})", "call"),
    "OP_FABS": (1, "fabs({0})", "call"),
    "OP_SIGN": (1, "sign({0})", "call"),
    "OP_COPYSIGN": (2, "copysign({0}, {1})", "call"),
    "OP_FLOOR": (1, "floor({0})", "call"),
    "OP_CEIL": (1, "ceil({0})", "call"),
    "OP_FMOD": (2, "fmod({0}, {1})", "call"),
    "OP_REMAINDER": (2, "remainder({0}, {1})", "call"),
    "OP_FMIN": (2, "fmin({0}, {1})", "call"),
    "OP_FMAX": (2, "fmax({0}, {1})", "call"),
    # comparisons / logic produce 0.0 / 1.0 in the compute dtype
    "OP_LT": (2, "tofloat({0} < {1}, _dt)", "op"),
    "OP_LE": (2, "tofloat({0} <= {1}, _dt)", "op"),
    "OP_EQ": (2, "tofloat({0} == {1}, _dt)", "op"),
    "OP_NE": (2, "tofloat({0} != {1}, _dt)", "op"),
    "OP_NOT": (1, "tofloat({0} == 0.0, _dt)", "op"),
    "OP_AND": (2, "tofloat(logical_and({0} != 0.0, {1} != 0.0), _dt)", "call"),
    "OP_OR": (2, "tofloat(logical_or({0} != 0.0, {1} != 0.0), _dt)", "call"),
    # c ? x : 0  (C truthiness: NaN counts as true, like CasADi)
    "OP_IF_ELSE_ZERO": (2, "where({0} != 0.0, {1}, 0.0)", "call"),
    # printme(x, y) returns x (printing is a debugging side effect, dropped);
    # lift(x, x0) returns x.
    "OP_PRINTME": (2, "{0}", "op"),
    "OP_LIFT": (2, "{0}", "op"),
}

_OP_NAMES: dict[int, str] = {getattr(casadi, n): n for n in dir(casadi) if n.startswith("OP_")}
_OPS: dict[int, tuple[int, str, str]] = {
    getattr(casadi, n): spec for n, spec in _OP_SPECS.items() if hasattr(casadi, n)
}
_OP_INPUT = casadi.OP_INPUT
_OP_OUTPUT = casadi.OP_OUTPUT
_OP_CONST = casadi.OP_CONST


def supported_ops() -> list[str]:
    """Names of the CasADi ``OP_*`` codes that :func:`lower` can translate.

    Returns
    -------
    list of str
        Sorted op names, including ``OP_INPUT``, ``OP_OUTPUT`` and ``OP_CONST``.
    """
    return sorted([_OP_NAMES[k] for k in _OPS] + ["OP_INPUT", "OP_OUTPUT", "OP_CONST"])


# ----------------------------------------------------------------------------
# Backend namespaces
# ----------------------------------------------------------------------------
def _np_erf() -> Callable[[np.ndarray], np.ndarray]:
    try:
        from scipy.special import erf  # type: ignore[import-untyped]

        return erf
    except ImportError:  # pragma: no cover - scipy is optional
        vec = np.vectorize(math.erf, otypes=[np.float64])

        def erf_fallback(x: np.ndarray) -> np.ndarray:
            x = np.asarray(x)
            return vec(x).astype(x.dtype if x.dtype.kind == "f" else np.float64)

        return erf_fallback


def _casadi_erfinv(x: Any, where: Any, sqrt: Any, log: Any, exp: Any, erf: Any) -> Any:
    """CasADi's own ``erfinv`` (casadi/core/calculus.hpp), vectorized.

    CasADi does not call a libm erfinv but a rational approximation polished
    by two Newton steps (no polishing for x < -0.7); its results differ from
    an exact erfinv by up to ~1e-6, so the same algorithm is reproduced here
    to agree with CasADi.  ``where``/``sqrt``/... are the backend functions.
    """
    lo = x < -0.7
    mid = (x >= -0.7) & (x < 0.7)
    z = x * x
    y_mid = (
        x
        * (((-0.140543331 * z + 0.914624893) * z - 1.645349621) * z + 0.886226899)
        / ((((-0.329097515 * z + 0.012229801) * z + 1.442710462) * z - 2.118377725) * z + 1.0)
    )
    # tails: lo uses (1+x)/2, hi uses (1-x)/2; guard the argument away from the
    # mid branch so that no spurious warnings / NaN gradients arise there
    t = where(lo, (1.0 + x) / 2.0, where(mid, 0.5, (1.0 - x) / 2.0))
    zt = sqrt(-log(t))
    r = (((1.641345311 * zt + 3.429567803) * zt - 1.624906493) * zt - 1.970840454) / (
        (1.637067800 * zt + 3.543889200) * zt + 1.0
    )
    y = where(mid, y_mid, r)
    c = 2.0 / math.sqrt(math.pi)
    for _ in range(2):
        y = y - (erf(y) - x) / (c * exp(-y * y))
    y = where(lo, -r, y)
    y = where(x >= 1.0, where(x == 1.0, math.inf, math.nan), y)
    y = where(x <= -1.0, where(x == -1.0, -math.inf, math.nan), y)
    return y


def _np_erfinv() -> Callable[[np.ndarray], np.ndarray]:
    erf = _np_erf()

    def erfinv(x: Any) -> Any:
        x = np.asarray(x)
        with np.errstate(all="ignore"):
            y = _casadi_erfinv(x, np.where, np.sqrt, np.log, np.exp, erf)
        return y.astype(x.dtype) if x.dtype.kind == "f" else y

    return erfinv


def _c99_remainder(x: Any, y: Any, xp: Any) -> Any:
    """C99 ``remainder``: ``x - n y`` with ``n = x / y`` rounded to nearest, ties to even.

    ``xp`` is ``numpy`` or ``torch`` (both have fmod, abs, where, round, sign).
    ``fmod`` is exact, so the result is shifted from it by ``|y|`` where needed.
    """
    r = xp.fmod(x, y)
    ay = xp.abs(y)
    half = 0.5 * ay
    r = xp.where(r > half, r - ay, r)
    r = xp.where(r < -half, r + ay, r)
    tie = xp.abs(r) == half
    q = xp.where(tie, xp.round((x - r) / y), 0.0 * r)
    return xp.where(tie & (xp.fmod(q, 2.0) != 0.0), r - xp.sign(r) * ay, r)


def _np_remainder(x: Any, y: Any) -> Any:
    return _c99_remainder(x, y, np)


_NUMPY_NS: dict[str, Any] | None = None


def _numpy_namespace() -> dict[str, Any]:
    global _NUMPY_NS
    if _NUMPY_NS is None:
        _NUMPY_NS = {
            "pow": np.power,
            "sqrt": np.sqrt,
            "exp": np.exp,
            "log": np.log,
            "sin": np.sin,
            "cos": np.cos,
            "tan": np.tan,
            "asin": np.arcsin,
            "acos": np.arccos,
            "atan": np.arctan,
            "sinh": np.sinh,
            "cosh": np.cosh,
            "tanh": np.tanh,
            "asinh": np.arcsinh,
            "acosh": np.arccosh,
            "atanh": np.arctanh,
            "atan2": np.arctan2,
            "hypot": np.hypot,
            "log1p": np.log1p,
            "expm1": np.expm1,
            "erf": _np_erf(),
            "erfinv": _np_erfinv(),
            "fabs": np.abs,
            "sign": np.sign,
            "copysign": np.copysign,
            "floor": np.floor,
            "ceil": np.ceil,
            "fmod": np.fmod,
            "remainder": _np_remainder,
            "fmin": np.fmin,
            "fmax": np.fmax,
            "logical_and": np.logical_and,
            "logical_or": np.logical_or,
            "where": np.where,
            "tofloat": lambda m, dt: np.asarray(m).astype(dt),
            "_inf": math.inf,
            "_nan": math.nan,
        }
    return _NUMPY_NS


_TORCH_NS: dict[str, Any] | None = None


def _import_torch() -> Any:
    try:
        import torch
    except ImportError as exc:
        from octoolbox.checks import missing_torch

        raise missing_torch("backend='torch' of octoolbox.lowering") from exc
    return torch


def _torch_namespace() -> dict[str, Any]:
    global _TORCH_NS
    if _TORCH_NS is None:
        torch = _import_torch()

        def sign(x: Any) -> Any:
            # torch.sign(nan) == 0, CasADi/C gives nan
            return torch.where(torch.isnan(x), x, torch.sign(x))

        def remainder(x: Any, y: Any) -> Any:
            return _c99_remainder(x, y, torch)

        class _ErfInv(torch.autograd.Function):
            # value: CasADi's algorithm; derivative: CasADi's sqrt(pi)/2*exp(y^2)
            @staticmethod
            def forward(ctx: Any, x: Any) -> Any:  # type: ignore[override]
                y = _casadi_erfinv(x, torch.where, torch.sqrt, torch.log, torch.exp, torch.erf)
                ctx.save_for_backward(y)
                return y

            @staticmethod
            def backward(ctx: Any, g: Any) -> Any:  # type: ignore[override]
                (y,) = ctx.saved_tensors
                return g * (math.sqrt(math.pi) / 2.0) * torch.exp(y * y)

        _TORCH_NS = {
            "pow": torch.pow,
            "sqrt": torch.sqrt,
            "exp": torch.exp,
            "log": torch.log,
            "sin": torch.sin,
            "cos": torch.cos,
            "tan": torch.tan,
            "asin": torch.asin,
            "acos": torch.acos,
            "atan": torch.atan,
            "sinh": torch.sinh,
            "cosh": torch.cosh,
            "tanh": torch.tanh,
            "asinh": torch.asinh,
            "acosh": torch.acosh,
            "atanh": torch.atanh,
            "atan2": torch.atan2,
            "hypot": torch.hypot,
            "log1p": torch.log1p,
            "expm1": torch.expm1,
            "erf": torch.erf,
            "erfinv": _ErfInv.apply,
            "fabs": torch.abs,
            "sign": sign,
            "copysign": torch.copysign,
            "floor": torch.floor,
            "ceil": torch.ceil,
            "fmod": torch.fmod,
            "remainder": remainder,
            "fmin": torch.fmin,
            "fmax": torch.fmax,
            "logical_and": torch.logical_and,
            "logical_or": torch.logical_or,
            "where": torch.where,
            "tofloat": lambda m, dt: m.to(dt),
            "_inf": math.inf,
            "_nan": math.nan,
        }
    return _TORCH_NS


# ----------------------------------------------------------------------------
# Code generation
# ----------------------------------------------------------------------------
def _literal(v: float) -> str:
    """Python source for a float constant, safe to use as an operand."""
    v = float(v)
    if math.isnan(v):
        return "_nan"
    if math.isinf(v):
        return "_inf" if v > 0 else "(-_inf)"
    r = repr(v)
    return f"({r})" if r.startswith("-") else r


@dataclass(frozen=True)
class _IOSpec:
    """Shape information of one CasADi input or output."""

    name: str
    nrow: int
    ncol: int
    # dense row-major flat index (r * ncol + c) of each nonzero, in CasADi order
    flat: tuple[int, ...]

    @property
    def numel(self) -> int:
        return self.nrow * self.ncol

    @property
    def is_column(self) -> bool:
        return self.ncol == 1

    @property
    def dense_shape(self) -> tuple[int, ...]:
        """Per-sample array shape: ``(n,)`` for column vectors, else ``(n, m)``."""
        return (self.nrow,) if self.is_column else (self.nrow, self.ncol)


def _io_spec(name: str, sp: casadi.Sparsity) -> _IOSpec:
    rows, cols = sp.get_triplet()
    m = sp.size2()
    return _IOSpec(
        name, sp.size1(), m, tuple(int(r) * m + int(c) for r, c in zip(rows, cols, strict=True))
    )


@dataclass
class _Generated:
    source: str
    n_instructions: int
    uses_zero: bool
    uses_full: bool
    n_typed_consts: int


def _sanitize(name: str) -> str:
    s = re.sub(r"\W", "_", name)
    return s if s and not s[0].isdigit() else "_" + s


@dataclass(frozen=True)
class _Program:
    """The instruction list of an SX function after constant folding.

    ``steps`` holds, in execution order, ``("in", slot, i, nz)`` (load nonzero
    ``nz`` of input ``i``), ``("op", slot, op_code, operands)`` (an operand is a
    work slot ``int`` or a folded constant ``float``) and ``("out", i, nz, slot)``
    (read nonzero ``nz`` of output ``i`` from ``slot``); ``out_const`` maps the
    ``(i, nz)`` of outputs that folded to a constant to their value.  Every
    code generator (Python here, C in :mod:`octoolbox.lowering.native`) emits from it.
    """

    steps: tuple[tuple[Any, ...], ...]
    out_const: dict[tuple[int, int], float]
    n_instructions: int


def _program(fn: casadi.Function) -> _Program:
    """Walk the instruction list of ``fn`` once, folding constant operations."""
    fold_ns = dict(_numpy_namespace())
    fold_ns["_dt"] = np.dtype(np.float64)
    n_instr = fn.n_instructions()
    steps: list[tuple[Any, ...]] = []
    const: dict[int, float] = {}  # work slot -> constant value
    out_const: dict[tuple[int, int], float] = {}
    for k in range(n_instr):
        op = fn.instruction_id(k)
        if op == _OP_INPUT:
            i, nz = fn.instruction_input(k)
            (o,) = fn.instruction_output(k)[:1]
            const.pop(o, None)
            steps.append(("in", o, i, nz))
        elif op == _OP_OUTPUT:
            (s,) = fn.instruction_input(k)[:1]
            i, nz = fn.instruction_output(k)
            if s in const:
                out_const[(i, nz)] = const[s]
            else:
                steps.append(("out", i, nz, s))
        elif op == _OP_CONST:
            (o,) = fn.instruction_output(k)[:1]
            const[o] = float(fn.instruction_constant(k))
        elif op in _OPS:
            arity, template, _ = _OPS[op]
            args = list(fn.instruction_input(k))[:arity]
            (o,) = fn.instruction_output(k)[:1]
            if len(args) < arity:
                raise NotImplementedError(
                    f"unexpected operand count for {_OP_NAMES.get(op, op)}: {args}"
                )
            if all(a in const for a in args):
                # constant folding, evaluated in float64 like CasADi
                env = {f"x{j}": np.float64(const[a]) for j, a in enumerate(args)}
                expr = template.format(*[f"x{j}" for j in range(arity)])
                with np.errstate(all="ignore"):
                    const[o] = float(eval(expr, fold_ns, env))  # noqa: S307 - our own template
                continue
            operands = tuple(const[a] if a in const else int(a) for a in args)
            const.pop(o, None)
            steps.append(("op", o, op, operands))
        else:
            name = _OP_NAMES.get(op, f"<op code {op}>")
            extra = ""
            if name == "OP_CALL":
                extra = (
                    " (the function calls another Function; inline it, e.g. create the "
                    "called Function without 'never_inline', or use an expandable one)"
                )
            raise NotImplementedError(
                f"lower(): CasADi operation {name} (instruction {k} of "
                f"{fn.name()!r}) has no numpy/torch/C mapping{extra}"
            )
    return _Program(tuple(steps), out_const, n_instr)


def _generate(
    fn: casadi.Function, ins: Sequence[_IOSpec], outs: Sequence[_IOSpec], prog: _Program
) -> _Generated:
    """Translate the folded instruction list ``prog`` of an SX function into Python source."""
    n_instr = prog.n_instructions
    lines: list[str] = []
    typed: dict[str, str] = {}  # literal source -> name of typed constant
    # output (i, nz) -> variable name holding it, or its constant value
    out_val: dict[tuple[int, int], str | float] = dict(prog.out_const)

    def operand(a: int | float, kind: str) -> str:
        if isinstance(a, float):
            lit = _literal(a)
            if kind == "call":
                if lit not in typed:
                    typed[lit] = f"_k{len(typed)}"
                return typed[lit]
            return lit
        return f"w{a}"

    for step in prog.steps:
        if step[0] == "in":
            _, o, i, nz = step
            lines.append(f"w{o} = a{i}[{ins[i].flat[nz]}]")
        elif step[0] == "out":
            _, i, nz, s = step
            var = f"o{i}_{nz}"
            lines.append(f"{var} = w{s}")
            out_val[(i, nz)] = var
        else:
            _, o, op, operands = step
            _, template, kind = _OPS[op]
            lines.append(f"w{o} = " + template.format(*[operand(a, kind) for a in operands]))

    uses_zero = False
    uses_full = False
    rets: list[str] = []
    for i, spec in enumerate(outs):
        if spec.numel == 0:
            rets.append("None")
            continue
        elems = ["_Z"] * spec.numel
        for nz, f in enumerate(spec.flat):
            v = out_val.get((i, nz), 0.0)
            if isinstance(v, str):
                elems[f] = v
            else:
                elems[f] = f"_full({_literal(v)})"
                uses_full = True
        if len(spec.flat) < spec.numel:
            uses_zero = True
        rets.append("_stack([" + ", ".join(elems) + "])")

    fname = "_lowered_" + _sanitize(fn.name())
    n_in = len(ins)
    params = ", ".join([f"a{i}" for i in range(n_in)] + ["_dt", "_T", "_full", "_Z", "_stack"])
    header = [
        f"# generated by octoolbox.lowering from CasADi Function {fn.name()!r}",
        f"# {n_instr} instructions; a<i>[j]: row j (dense row-major index) of input i",
        f"def {fname}({params}):",
    ]
    prologue = [f"{name} = _T({lit})" for lit, name in typed.items()]
    body = prologue + lines + ["return (" + "".join(r + ", " for r in rets) + ")"]
    source = "\n".join(header + ["    " + ln for ln in body]) + "\n"
    return _Generated(source, n_instr, uses_zero, uses_full, len(typed))


# ----------------------------------------------------------------------------
# Runtime wrapper
# ----------------------------------------------------------------------------
def _shape_str(shape: Sequence[Any]) -> str:
    items = [str(s) for s in shape]
    return "(" + ", ".join(items) + ("," if len(items) == 1 else "") + ")"


class BatchedFunction:
    """A CasADi function lowered to a batched numpy or torch callable.

    Created by :func:`lower`; do not instantiate directly.

    Call as ``bf(*args)`` with one array per CasADi input.  For input ``i`` of
    dense shape ``(n, m)``:

    * column vector (``m == 1``): batched ``(B, n)`` or unbatched ``(n,)``;
      scalars (``1x1``) may be ``(B,)``, ``(B, 1)`` (batched) or a float /
      0-d array (unbatched);
    * matrix (``m != 1``): batched ``(B, n, m)`` or unbatched ``(n, m)``.

    Unbatched arguments are broadcast over the batch.  All batched arguments
    must have the same ``B``; if none is batched, ``B = 1``.  Sparse inputs are
    given densely; entries outside the sparsity pattern are ignored.  Inputs of
    size zero may be passed as ``None``.

    Returns a tuple with one array per output: ``(B, n)`` for column vectors
    (``1x1`` gives ``(B, 1)``), ``(B, n, m)`` for matrices; sparse outputs are
    densified (structural zeros are 0).

    Attributes
    ----------
    name : str
        Name of the CasADi function.
    n_in, n_out : int
        Number of inputs / outputs.
    backend : str
        ``"numpy"`` or ``"torch"``.
    source : str
        The generated Python source code (for debugging).
    names_in, names_out : tuple of str
        Input / output names (``fn.name_in()`` / ``fn.name_out()``).
    n_instructions : int
        Number of SX instructions of the lowered function.
    """

    def __init__(
        self,
        fn: casadi.Function,
        backend: str,
        ins: Sequence[_IOSpec],
        outs: Sequence[_IOSpec],
        gen: _Generated,
    ) -> None:
        self.name: str = fn.name()
        self.backend: str = backend
        self.n_in: int = len(ins)
        self.n_out: int = len(outs)
        self.names_in: tuple[str, ...] = tuple(s.name for s in ins)
        self.names_out: tuple[str, ...] = tuple(s.name for s in outs)
        self.source: str = gen.source
        self.n_instructions: int = gen.n_instructions
        self._ins = tuple(ins)
        self._outs = tuple(outs)
        self._gen = gen
        ns = dict(_torch_namespace() if backend == "torch" else _numpy_namespace())
        code = compile(gen.source, f"<octoolbox.lowering:{self.name}:{backend}>", "exec")
        exec(code, ns)  # noqa: S102 - source generated by _generate
        self._kernel: Callable[..., tuple[Any, ...]] = ns["_lowered_" + _sanitize(self.name)]

    # ------------------------------------------------------------------
    @property
    def shapes_in(self) -> tuple[tuple[int, ...], ...]:
        """Per-sample shape of each input (``(n,)`` or ``(n, m)``)."""
        return tuple(s.dense_shape for s in self._ins)

    @property
    def shapes_out(self) -> tuple[tuple[int, ...], ...]:
        """Per-sample shape of each output (``(n,)`` or ``(n, m)``)."""
        return tuple(s.dense_shape for s in self._outs)

    def __repr__(self) -> str:
        ins = ", ".join(f"{s.name}{_shape_str(s.dense_shape)}" for s in self._ins)
        outs = ", ".join(f"{s.name}{_shape_str(s.dense_shape)}" for s in self._outs)
        return (
            f"BatchedFunction(name={self.name!r}, backend={self.backend!r}, "
            f"n_in={self.n_in}, n_out={self.n_out}, n_instructions={self.n_instructions}, "
            f"inputs=[{ins}], outputs=[{outs}])"
        )

    # ------------------------------------------------------------------
    def _classify(self, i: int, shape: tuple[int, ...]) -> int | None:
        """Return the batch size of argument ``i`` (None if unbatched).

        Raises ValueError for a shape that fits neither convention.
        """
        s = self._ins[i]
        n, m = s.nrow, s.ncol
        if s.is_column:
            if n == 1:
                if shape == ():
                    return None
                if len(shape) == 1 or (len(shape) == 2 and shape[1] == 1):
                    return shape[0]
            else:
                if shape == (n,):
                    return None
                if len(shape) == 2 and shape[1] == n:
                    return shape[0]
            expected = "(B,), (B, 1) or a scalar" if n == 1 else f"(B, {n}) or ({n},)"
        else:
            if shape == (n, m):
                return None
            if len(shape) == 3 and shape[1:] == (n, m):
                return shape[0]
            expected = f"(B, {n}, {m}) or ({n}, {m})"
        raise ValueError(
            f"{self.name}: input {i} {s.name!r} (CasADi size {n}x{m}) expects shape "
            f"{expected}, got {_shape_str(shape)}"
        )

    def _batch(self, shapes: Sequence[tuple[int, ...]]) -> tuple[int, bool, list[int]]:
        """Batch size, whether every argument is batched (or B == 1), and the
        leading dimension (B or 1) of each argument."""
        batch: int | None = None
        first = -1
        all_batched = True
        rows: list[int] = []
        for i, shp in enumerate(shapes):
            b = self._classify(i, shp)
            if b is None:
                all_batched = False
                rows.append(1)
                continue
            rows.append(b)
            if batch is None:
                batch, first = b, i
            elif b != batch:
                raise ValueError(
                    f"{self.name}: inconsistent batch sizes: input {first} "
                    f"{self._ins[first].name!r} has B={batch}, input {i} "
                    f"{self._ins[i].name!r} has B={b}"
                )
        B = 1 if batch is None else batch
        return B, all_batched or B == 1, rows

    def __call__(self, *args: Any) -> tuple[Any, ...]:
        """Evaluate the function on a batch.

        Parameters
        ----------
        *args : array_like or torch.Tensor
            One argument per CasADi input, shapes as described in the class
            docstring: ``(B, n)`` / ``(n,)`` for column vectors, ``(B, n, m)``
            / ``(n, m)`` for matrices, ``(B,)`` / ``(B, 1)`` / float for scalars.

        Returns
        -------
        tuple
            One array (numpy backend) or tensor (torch backend) per output,
            shape ``(B, n)`` for column vectors, ``(B, n, m)`` for matrices.
        """
        if len(args) != self.n_in:
            raise TypeError(
                f"{self.name}: expected {self.n_in} arguments "
                f"({', '.join(self.names_in)}), got {len(args)}"
            )
        if self.backend == "torch":
            return self._call_torch(args)
        return self._call_numpy(args)

    # ------------------------------------------------------------------
    def _call_numpy(self, args: Sequence[Any]) -> tuple[np.ndarray, ...]:
        # An omitted (None) zero-size input takes the compute dtype of the others,
        # so it cannot promote float32 arguments to float64.
        given = [None if a is None else np.asarray(a) for a in args]
        fdt = [a.dtype for a in given if a is not None and a.dtype.kind == "f"]
        dt = np.result_type(*fdt) if fdt else np.dtype(np.float64)
        arrs: list[np.ndarray] = []
        for i, a in enumerate(given):
            if a is None and self._ins[i].numel == 0:
                a = np.zeros(self._ins[i].dense_shape, dtype=dt)
            arrs.append(np.asarray(a))
        B, fast, rows = self._batch([a.shape for a in arrs])
        cols = [
            np.ascontiguousarray(a.astype(dt, copy=False).reshape(r, s.numel).T)
            for a, r, s in zip(arrs, rows, self._ins, strict=True)
        ]

        if fast:

            def stack(lst: list[np.ndarray]) -> np.ndarray:
                return np.stack(lst, axis=-1)
        else:

            def stack(lst: list[np.ndarray]) -> np.ndarray:
                return np.stack([np.broadcast_to(e, (B,)) for e in lst], axis=-1)

        def full(c: float) -> np.ndarray:
            return np.full(B, c, dtype=dt)

        zero = np.zeros(B, dtype=dt) if self._gen.uses_zero else None
        with np.errstate(all="ignore"):
            raw = self._kernel(*cols, dt, dt.type, full, zero, stack)
        out = []
        for spec, r in zip(self._outs, raw, strict=True):
            if r is None:
                out.append(np.zeros((B, *spec.dense_shape), dtype=dt))
            elif spec.is_column:
                out.append(r)
            else:
                out.append(r.reshape(B, spec.nrow, spec.ncol))
        return tuple(out)

    def _call_torch(self, args: Sequence[Any]) -> tuple[Any, ...]:
        torch = _import_torch()
        dtype = None
        device = None
        for a in args:
            if isinstance(a, torch.Tensor):
                dtype = a.dtype if a.is_floating_point() else torch.float64
                device = a.device
                break
        if dtype is None:
            dtype = torch.float64
            device = torch.device("cpu")
        ts = []
        for i, a in enumerate(args):
            if a is None and self._ins[i].numel == 0:
                a = torch.zeros(self._ins[i].dense_shape, dtype=dtype, device=device)
            ts.append(torch.as_tensor(a, dtype=dtype, device=device))
        B, fast, rows = self._batch([tuple(t.shape) for t in ts])
        cols = [
            t.reshape(r, s.numel).T.contiguous()
            for t, r, s in zip(ts, rows, self._ins, strict=True)
        ]

        if fast:

            def stack(lst: list[Any]) -> Any:
                return torch.stack(lst, dim=-1)
        else:

            def stack(lst: list[Any]) -> Any:
                return torch.stack([e.expand(B) for e in lst], dim=-1)

        def full(c: float) -> Any:
            return torch.full((B,), c, dtype=dtype, device=device)

        def typed(c: float) -> Any:
            return torch.tensor(c, dtype=dtype, device=device)

        zero = torch.zeros(B, dtype=dtype, device=device) if self._gen.uses_zero else None
        raw = self._kernel(*cols, dtype, typed, full, zero, stack)
        out = []
        for spec, r in zip(self._outs, raw, strict=True):
            if r is None:
                out.append(torch.zeros((B, *spec.dense_shape), dtype=dtype, device=device))
            elif spec.is_column:
                out.append(r)
            else:
                out.append(r.reshape(B, spec.nrow, spec.ncol))
        return tuple(out)


# ----------------------------------------------------------------------------
# Public entry point
# ----------------------------------------------------------------------------
_CACHE: dict[tuple[str, str], BatchedFunction] = {}


def clear_cache() -> None:
    """Empty the module-level cache used by :func:`lower`."""
    _CACHE.clear()


def _as_sx_function(fn: casadi.Function) -> casadi.Function:
    if fn.class_name() == "SXFunction":
        return fn
    try:
        sx = fn.expand()
    except Exception as exc:
        raise TypeError(
            f"lower() requires an SX function or an SX-expandable Function; "
            f"{fn.name()!r} ({fn.class_name()}) could not be expanded: {exc}"
        ) from exc
    if sx.class_name() != "SXFunction":  # pragma: no cover - defensive
        raise TypeError(
            f"lower() requires an SX-expandable Function; expanding {fn.name()!r} "
            f"gave a {sx.class_name()}"
        )
    return sx


def _available_backend(backend: str) -> str:
    """``backend``, or ``"numpy"`` for ``"auto"`` without a C compiler (with a one-line
    notice); ``"c"`` without one raises ``CompilerNotFoundError``."""
    if backend not in ("c", "auto"):
        return backend
    import octoolbox.lowering.compile as _compile
    import octoolbox.lowering.native as native

    if native.available():
        return backend
    if backend == "c":
        raise _compile.CompilerNotFoundError(
            "lower(fn, 'c') needs a C compiler (gcc, cc or clang) on the PATH; none "
            "found. Use backend 'auto', 'numpy' or 'torch'."
        )
    native.notice("no C compiler found (gcc, cc, clang): lowered functions run numpy code")
    return "numpy"


def lower(fn: casadi.Function, backend: str = "numpy") -> BatchedFunction:
    """Lower a CasADi SX function to a batched numpy or torch callable.

    Parameters
    ----------
    fn : casadi.Function
        The function to lower.  SX functions are used directly; other
        functions (e.g. MX) are converted with ``fn.expand()``.
    backend : {"numpy", "torch", "c", "auto"}
        Array library of the generated code.  ``"torch"`` results follow the
        dtype/device of the first tensor argument (float64 on CPU if there is
        none) and support autograd.  ``"c"`` compiles SIMD C for float32 /
        float64 numpy arrays (:class:`octoolbox.lowering.native.NativeFunction`, built
        on the first call of each dtype).  ``"auto"`` is ``"c"`` where a C
        compiler is found and ``"numpy"`` otherwise; in ``"auto"`` mode a
        missing compiler or failed build prints a one-line notice and runs
        the numpy code.

    Returns
    -------
    BatchedFunction
        Callable ``bf(*args) -> tuple``; input ``i`` of size ``n x m`` takes
        shape ``(B, n)`` (``m == 1``) or ``(B, n, m)``, or the unbatched
        ``(n,)`` / ``(n, m)`` broadcast over the batch; outputs are ``(B, n)``
        or ``(B, n, m)``, densified.  The result is cached: lowering the same
        function (same serialization) with the same backend twice returns the
        same object.

    Raises
    ------
    ValueError
        If ``backend`` is not one of :data:`BACKENDS`.
    octoolbox.lowering.compile.CompilerNotFoundError
        For ``"c"`` without a C compiler.
    TypeError
        If ``fn`` is not a casadi.Function or cannot be expanded to SX.
    NotImplementedError
        If the function contains an operation without numpy/torch mapping
        (e.g. ``OP_CALL`` from a ``never_inline`` call).
    """
    if backend not in BACKENDS:
        raise ValueError(
            f"unknown backend {backend!r}; allowed backends are "
            + ", ".join(repr(b) for b in BACKENDS)
        )
    if not isinstance(fn, casadi.Function):
        raise TypeError(f"lower() expects a casadi.Function, got {type(fn).__name__}")
    backend = _available_backend(backend)
    try:
        key: tuple[str, str] | None = (
            hashlib.sha256(fn.serialize().encode()).hexdigest(),
            backend,
        )
    except Exception:  # not serializable (e.g. contains a Callback): no caching
        key = None
    if key is not None and key in _CACHE:
        return _CACHE[key]

    sx = _as_sx_function(fn)
    ins = [_io_spec(sx.name_in(i), sx.sparsity_in(i)) for i in range(sx.n_in())]
    outs = [_io_spec(sx.name_out(i), sx.sparsity_out(i)) for i in range(sx.n_out())]
    prog = _program(sx)
    gen = _generate(sx, ins, outs, prog)
    bf: Any
    if backend in ("c", "auto"):
        from octoolbox.lowering.native import NativeFunction

        numpy_fn = BatchedFunction(sx, "numpy", ins, outs, gen)
        bf = NativeFunction(sx, numpy_fn, prog, strict=backend == "c")
    else:
        bf = BatchedFunction(sx, backend, ins, outs, gen)
    if key is not None:
        _CACHE[key] = bf
    return bf
