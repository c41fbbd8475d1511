"""The compiled backend of :mod:`octoolbox.lowering`: batched SX functions as SIMD C.

``lower(fn, "c")`` takes the same folded instruction list as the numpy and
torch backends (``octoolbox.lowering.program._program``, handed over by
:func:`~octoolbox.lowering.lower`: this module imports nothing from the
lowering) and emits one C function per floating type::

    int octo_kernel(const T *const *a, const long *sb, const long *sj,
                    T *const *o, long n, int threads)

Input ``i`` holds element ``(b, j)`` (sample ``b``, dense row-major index ``j``)
at ``a[i][b * sb[i] + j * sj[i]]``, so batch-first ``(B, n)`` arrays
(``sb = n, sj = 1``), their transposes (``sb = 1, sj = B``) and inputs shared
by the batch (``sb = 0``) are all read in place; output ``i`` is a
C-contiguous ``(B, numel)`` array. Samples are processed in blocks: a block's
inputs are gathered into small column buffers on the stack, the whole
straight-line program runs as one ``#pragma omp simd`` loop over the block's
samples (every work-vector slot is one SIMD register of samples, so gcc
vectorizes the batch loop, the innermost one), and the results are scattered
to the outputs. Math functions with a vector variant in glibc's libmvec are
declared ``simd`` so those calls vectorize too; the library is linked with
``-z defs``, so a missing variant is a build error, never a crash at run time.
The kernel allocates nothing; blocks are shared among ``threads`` OpenMP
threads when the compiler supports OpenMP.

Builds use :func:`octoolbox.lowering.compile.source_library` (the iLQG expert's
compiler lookup and on-disk cache) with ``-O3 -march=native -fno-math-errno``
(no fast-math: ``-fno-math-errno`` only stops calls from setting ``errno``, it
changes no value); each floating type is compiled on its first call.
Differences to the numpy backend come from fused multiply-adds and libmvec's
math functions (within 4 ulp).

``lower(fn, "auto")`` gives this backend where a C compiler is found and the
numpy backend otherwise; any build failure in ``"auto"`` mode falls back to
the numpy code, in both cases with a one-line notice on stderr.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import functools
import math
import sys
from collections.abc import Sequence
from typing import Any

import casadi
import numpy as np

import octoolbox.lowering.compile as _compile

__all__ = ["NativeFunction", "available", "notice"]

# gcc fuses sin(x) and cos(x) into sincos, which has no simd declaration and so
# stops the loop from vectorizing: sin and cos stay plain calls.
FLAGS: tuple[str, ...] = (
    "-O3", "-march=native", "-fno-math-errno", "-mprefer-vector-width=512",
    "-fno-builtin-sin", "-fno-builtin-cos", "-fno-builtin-sinf", "-fno-builtin-cosf",
)  # fmt: skip
_OPENMP_FLAGS: tuple[tuple[str, ...], ...] = (("-fopenmp",), ("-fopenmp-simd",))
_LIBS: tuple[str, ...] = ("-lm", "-Wl,-z,defs")
_C_TYPES = {np.dtype(np.float32): "float", np.dtype(np.float64): "double"}
_STACK_BYTES = 64 * 1024  # block buffers per thread
_MAX_BLOCK = 64
_MIN_BLOCK = 16

# op name -> C expression over the operands {0}, {1}; "@" marks a libm call whose name
# takes the float suffix "f" in single precision. Semantics follow the numpy backend
# (comparisons give 0/1, NaN counts as true, sign(NaN) = NaN).
_C_SPECS: dict[str, str] = {
    "OP_ASSIGN": "{0}",
    "OP_ADD": "{0} + {1}",
    "OP_SUB": "{0} - {1}",
    "OP_MUL": "{0} * {1}",
    "OP_DIV": "{0} / {1}",
    "OP_NEG": "-{0}",
    "OP_TWICE": "{0} + {0}",
    "OP_SQ": "{0} * {0}",
    "OP_INV": "(T)1 / {0}",
    "OP_POW": "pow@({0}, {1})",
    "OP_CONSTPOW": "pow@({0}, {1})",
    "OP_SQRT": "sqrt@({0})",
    "OP_EXP": "exp@({0})",
    "OP_LOG": "log@({0})",
    "OP_SIN": "sin@({0})",
    "OP_COS": "cos@({0})",
    "OP_TAN": "tan@({0})",
    "OP_ASIN": "asin@({0})",
    "OP_ACOS": "acos@({0})",
    "OP_ATAN": "atan@({0})",
    "OP_SINH": "sinh@({0})",
    "OP_COSH": "cosh@({0})",
    "OP_TANH": "tanh@({0})",
    "OP_ASINH": "asinh@({0})",
    "OP_ACOSH": "acosh@({0})",
    "OP_ATANH": "atanh@({0})",
    "OP_ATAN2": "atan2@({0}, {1})",
    "OP_HYPOT": "hypot@({0}, {1})",
    "OP_LOG1P": "log1p@({0})",
    "OP_EXPM1": "expm1@({0})",
    "OP_ERF": "erf@({0})",
    "OP_ERFINV": "octo_erfinv({0})",
    "OP_FABS": "fabs@({0})",
    "OP_SIGN": "({0} > 0 ? (T)1 : ({0} < 0 ? (T)-1 : {0}))",
    "OP_COPYSIGN": "copysign@({0}, {1})",
    "OP_FLOOR": "floor@({0})",
    "OP_CEIL": "ceil@({0})",
    "OP_FMOD": "fmod@({0}, {1})",
    "OP_REMAINDER": "remainder@({0}, {1})",
    "OP_FMIN": "fmin@({0}, {1})",
    "OP_FMAX": "fmax@({0}, {1})",
    "OP_LT": "(T)({0} < {1})",
    "OP_LE": "(T)({0} <= {1})",
    "OP_EQ": "(T)({0} == {1})",
    "OP_NE": "(T)({0} != {1})",
    "OP_NOT": "(T)({0} == 0)",
    "OP_AND": "(T)({0} != 0 && {1} != 0)",
    "OP_OR": "(T)({0} != 0 || {1} != 0)",
    "OP_IF_ELSE_ZERO": "({0} != 0 ? {1} : (T)0)",
    "OP_PRINTME": "{0}",
    "OP_LIFT": "{0}",
}
_C_OPS: dict[int, str] = {getattr(casadi, n): t for n, t in _C_SPECS.items() if hasattr(casadi, n)}
_OP_NAMES: dict[int, str] = {getattr(casadi, n): n for n in dir(casadi) if n.startswith("OP_")}
# libm functions with vector variants in glibc's libmvec (probed before declaring them)
_VECTOR_MATH = (
    "sin", "cos", "tan", "exp", "log", "pow", "asin", "acos", "atan", "sinh", "cosh",
    "tanh", "asinh", "acosh", "atanh", "atan2", "hypot", "log1p", "expm1", "erf",
)  # fmt: skip
_BINARY = {"pow", "atan2", "hypot"}

# CasADi's erfinv (casadi/core/calculus.hpp), as in octoolbox.lowering.program._casadi_erfinv:
# a rational approximation, polished by two Newton steps except below -0.7.
_ERFINV_C = """static inline T octo_erfinv(T x) {
  if (x <= (T)-1) return x == (T)-1 ? (T)-INFINITY : (T)NAN;
  if (x >= (T)1) return x == (T)1 ? (T)INFINITY : (T)NAN;
  if (x < (T)-0.7) {
    T z = sqrt@(-log@(((T)1 + x) / (T)2));
    return -((((T)1.641345311 * z + (T)3.429567803) * z - (T)1.624906493) * z
             - (T)1.970840454) / (((T)1.6370678 * z + (T)3.5438892) * z + (T)1);
  }
  T y;
  if (x < (T)0.7) {
    T z = x * x;
    y = x * ((((T)-0.140543331 * z + (T)0.914624893) * z - (T)1.645349621) * z
             + (T)0.886226899)
        / (((((T)-0.329097515 * z + (T)0.012229801) * z + (T)1.442710462) * z
            - (T)2.118377725) * z + (T)1);
  } else {
    T z = sqrt@(-log@(((T)1 - x) / (T)2));
    y = ((((T)1.641345311 * z + (T)3.429567803) * z - (T)1.624906493) * z
         - (T)1.970840454) / (((T)1.6370678 * z + (T)3.5438892) * z + (T)1);
  }
  for (int i = 0; i < 2; ++i)
    y = y - (erf@(y) - x) / ((T)1.1283791670955126 * exp@(-y * y));
  return y;
}
"""

_NOTICES: set[str] = set()


def notice(message: str) -> None:
    """Print ``octoolbox: message`` to stderr, once per process and message."""
    if message not in _NOTICES:
        _NOTICES.add(message)
        print(f"octoolbox: {message}", file=sys.stderr)


def available() -> bool:
    """Whether a C compiler is found (:func:`octoolbox.lowering.compile.find_compiler`)."""
    return _compile.find_compiler() is not None


@functools.lru_cache(maxsize=1)
def _libmvec() -> Any:
    name = ctypes.util.find_library("mvec")
    try:
        return ctypes.CDLL(name or "libmvec.so.1")
    except OSError:
        return None


def _has_vector_variant(fn: str, ctype: str) -> bool:
    """glibc exports ``fn`` for every x86 vector ISA (SSE, AVX, AVX2, AVX-512)."""
    lib = _libmvec()
    if lib is None:
        return False
    lanes = {"float": (4, 8, 8, 16), "double": (2, 4, 4, 8)}[ctype]
    name = fn + ("f" if ctype == "float" else "")
    args = "vv" if fn in _BINARY else "v"
    return all(
        hasattr(lib, f"_ZGV{isa}N{n}{args}_{name}")
        for isa, n in zip("bcde", lanes, strict=True)
    )


def _c_literal(v: float) -> str:
    if math.isnan(v):
        return "((T)NAN)"
    if math.isinf(v):
        return "((T)INFINITY)" if v > 0 else "((T)-INFINITY)"
    return f"((T){float(v)!r})"


def _block_size(n_rows: int, itemsize: int) -> int:
    """Samples per block: a power of two whose buffers fit :data:`_STACK_BYTES`."""
    block = _MAX_BLOCK
    while block > _MIN_BLOCK and n_rows * block * itemsize > _STACK_BYTES:
        block //= 2
    return block


def generate_c(
    fn: casadi.Function, prog: Any, ins: Sequence[Any], outs: Sequence[Any], dtype: np.dtype
) -> str:
    """C source of ``octo_kernel`` for an SX function in ``dtype`` (float32 or float64).

    ``prog`` is the function's folded instruction list and ``ins`` / ``outs`` the
    shapes of its inputs and outputs (``octoolbox.lowering.program._program`` / ``_IOSpec``).

    Raises
    ------
    NotImplementedError
        For an operation without a C translation (e.g. ``OP_ERFINV``, ``OP_CALL``) or
        more inputs and outputs than fit the stack buffers.
    """
    ctype = _C_TYPES[np.dtype(dtype)]
    suffix = "f" if ctype == "float" else ""
    code = _instructions(fn, prog, len(ins), len(outs), suffix)
    n_rows = sum(code.n_loads) + sum(code.n_stores)
    block = _block_size(n_rows, np.dtype(dtype).itemsize)
    if n_rows * block * np.dtype(dtype).itemsize > 16 * _STACK_BYTES:
        raise NotImplementedError(
            f"lower(): {fn.name()!r} has {n_rows} input and output entries, more than the C "
            "backend's stack buffers hold; use the numpy or torch backend"
        )
    head = _c_head(fn, prog, ctype, suffix, code)
    c = [
        "int octo_kernel(const T *const *a, const long *sb, const long *sj, T *const *o,",
        "                long n, int threads) {",
        f"  const long nblocks = (n + {block} - 1) / {block};",
        "  (void)a; (void)sb; (void)sj; (void)o; (void)threads;",
        "#ifdef _OPENMP",
        "#pragma omp parallel for num_threads(threads) schedule(dynamic, 8) if (threads > 1)",
        "#endif",
        "  for (long blk = 0; blk < nblocks; ++blk) {",
        f"    const long b0 = blk * {block};",
        f"    const long m = n - b0 < {block} ? n - b0 : {block};",
    ]
    for i, cnt in enumerate(code.n_loads):
        if cnt:
            c.append(f"    T x{i}[{cnt}][{block}];")
    for i, cnt in enumerate(code.n_stores):
        if cnt:
            c.append(f"    T r{i}[{cnt}][{block}];")
    c += _c_gathers(ins, code.loads)
    c.append("#pragma omp simd")
    c.append("    for (long k = 0; k < m; ++k) {")
    if code.slots:
        c.append("      T " + ", ".join(f"w{s}" for s in sorted(code.slots)) + ";")
    c.extend("      " + line for line in code.body)
    c.append("    }")
    c += _c_scatters(prog, outs, code.stores)
    c += ["  }", "  return 0;", "}", ""]
    return "\n".join(head + c)


@dataclasses.dataclass
class _Instructions:
    """The translated instruction list of one function (see :func:`_instructions`)."""

    body: list[str]
    loads: dict[tuple[int, int], int]  # (input, nonzero) -> buffer row of x<input>
    stores: dict[tuple[int, int], int]  # (output, nonzero) -> buffer row of r<output>
    n_loads: list[int]
    n_stores: list[int]
    used_math: set[str]
    slots: set[int]


def _instructions(fn: casadi.Function, prog: Any, n_in: int, n_out: int,
                  suffix: str) -> _Instructions:
    """One C statement per instruction of ``prog``, and the buffers and work slots they use."""
    code = _Instructions([], {}, {}, [0] * n_in, [0] * n_out, set(), set())

    def operand(a: int | float) -> str:
        return _c_literal(a) if isinstance(a, float) else f"w{a}"

    for step in prog.steps:
        if step[0] == "in":
            _, o, i, nz = step
            if (i, nz) not in code.loads:
                code.loads[(i, nz)], code.n_loads[i] = code.n_loads[i], code.n_loads[i] + 1
            code.slots.add(o)
            code.body.append(f"w{o} = x{i}[{code.loads[(i, nz)]}][k];")
        elif step[0] == "out":
            _, i, nz, s = step
            if (i, nz) not in code.stores:
                code.stores[(i, nz)], code.n_stores[i] = code.n_stores[i], code.n_stores[i] + 1
            code.body.append(f"r{i}[{code.stores[(i, nz)]}][k] = w{s};")
        else:
            _, o, op, operands = step
            if op not in _C_OPS:
                raise NotImplementedError(
                    f"lower(): CasADi operation {_OP_NAMES.get(op, op)} of {fn.name()!r} "
                    "has no C mapping; use the numpy or torch backend"
                )
            template = _C_OPS[op]
            if "@" in template:
                code.used_math.add(template.split("@")[0].split("(")[-1])
            code.slots.add(o)
            expr = template.replace("@", suffix).format(*[operand(a) for a in operands])
            code.body.append(f"w{o} = {expr};")
    return code


def _c_head(fn: casadi.Function, prog: Any, ctype: str, suffix: str,
            code: _Instructions) -> list[str]:
    """The source's header: the scalar type, libmvec declarations, the erfinv helper."""
    head = [
        f"/* generated by octoolbox.lowering.native from CasADi Function {fn.name()!r}: "
        f"{prog.n_instructions} instructions, {ctype} */",
        "#include <math.h>",
        f"typedef {ctype} T;",
        "#if defined(__GNUC__) && !defined(__clang__)",
    ]
    for name in sorted(code.used_math):
        if name in _VECTOR_MATH and _has_vector_variant(name, ctype):
            params = f"{ctype}, {ctype}" if name in _BINARY else ctype
            head.append(
                f"extern {ctype} {name}{suffix}({params}) __attribute__((simd(\"notinbranch\")));"
            )
    head.append("#endif")
    if "octo_erfinv" in "".join(code.body):
        head.append(_ERFINV_C.replace("@", suffix))
    return head


def _c_gathers(ins: Sequence[Any], loads: dict[tuple[int, int], int]) -> list[str]:
    """Loops that copy a block's input entries (strided) into the ``x<i>`` buffers."""
    c: list[str] = []
    for i in range(len(ins)):
        rows = sorted((row, nz) for (ii, nz), row in loads.items() if ii == i)
        if not rows:
            continue
        c.append("    for (long k = 0; k < m; ++k) {")
        c.append(f"      const T *p = a[{i}] + (b0 + k) * sb[{i}];")
        for row, nz in rows:
            c.append(f"      x{i}[{row}][k] = p[{ins[i].flat[nz]} * sj[{i}]];")
        c.append("    }")
    return c


def _c_scatters(prog: Any, outs: Sequence[Any], stores: dict[tuple[int, int], int]) -> list[str]:
    """Loops that write a block's outputs (dense, constants included) from the ``r<i>``
    buffers."""
    c: list[str] = []
    for i, spec in enumerate(outs):
        if spec.numel == 0:
            continue
        c.append("    for (long k = 0; k < m; ++k) {")
        c.append(f"      T *q = o[{i}] + (b0 + k) * {spec.numel};")
        values = ["(T)0"] * spec.numel
        for nz, flat in enumerate(spec.flat):
            if (i, nz) in stores:
                values[flat] = f"r{i}[{stores[(i, nz)]}][k]"
            else:
                values[flat] = _c_literal(prog.out_const.get((i, nz), 0.0))
        c.extend(f"      q[{j}] = {v};" for j, v in enumerate(values))
        c.append("    }")
    return c


def _load_kernel(name: str, source: str, flags: tuple[str, ...], libs: tuple[str, ...]) -> Any:
    """``octo_kernel`` of the library built from ``source`` (or cached); a cached file that
    does not load (truncated, or not a library) is removed and built again, once."""
    path, cached = _compile.source_library(name, source, flags, libs)
    try:
        return ctypes.CDLL(str(path)).octo_kernel
    except (OSError, AttributeError) as exc:
        if not cached:
            raise OSError(f"{path} built but does not load: {exc}") from exc
    path.unlink(missing_ok=True)
    path, _ = _compile.source_library(name, source, flags, libs)
    return ctypes.CDLL(str(path)).octo_kernel


def build(
    fn: casadi.Function, prog: Any, ins: Sequence[Any], outs: Sequence[Any], dtype: np.dtype
) -> Any:
    """Compile (or load from the cache) the ``dtype`` kernel of ``fn``; a ctypes function.

    Tries OpenMP threads first, then SIMD pragmas only, then the portable flags (not after
    a compiler timeout, which other flags would only repeat).

    Raises
    ------
    CompilerNotFoundError, RuntimeError, NotImplementedError
    """
    source = generate_c(fn, prog, ins, outs, dtype)
    name = "lowered_" + "".join(ch if ch.isalnum() else "_" for ch in fn.name())[:40]
    errors = []
    attempts = [FLAGS + omp for omp in _OPENMP_FLAGS] + [_compile.PORTABLE_FLAGS]
    for flags in attempts:
        libs = _LIBS + tuple(f for f in flags if f == "-fopenmp")
        try:
            kernel = _load_kernel(name + "_" + _C_TYPES[dtype], source, flags, libs)
        except (RuntimeError, OSError) as exc:
            if isinstance(exc, (_compile.CompilerNotFoundError, _compile.CompilerTimeoutError)):
                raise
            errors.append(f"{' '.join(flags)}: {exc}")
            continue
        kernel.restype = ctypes.c_int
        kernel.argtypes = [
            ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
            ctypes.c_long, ctypes.c_int,
        ]  # fmt: skip
        return kernel
    raise RuntimeError(f"compiling {fn.name()!r} failed: " + " | ".join(errors)[-2000:])


class NativeFunction:
    """A CasADi function lowered to compiled SIMD C (``lower(fn, "c")`` or ``"auto"``).

    Built by :func:`octoolbox.lowering.lower` around the numpy
    :class:`~octoolbox.lowering.BatchedFunction` of the same function, whose
    shape checks it shares and whose code runs where no kernel can be built.
    Called like it (same shapes, broadcasting and errors), with numpy arrays (or
    anything ``np.asarray`` accepts) of float32 or float64; other dtypes run the
    numpy code. Results are numpy arrays of the compute dtype. Keyword-only call
    arguments: ``out`` (see :meth:`__call__`) and ``threads``.

    Attributes
    ----------
    backend : str
        ``"c"``.
    strict : bool
        ``True`` (``lower(fn, "c")``): a failed build raises. ``False``
        (``"auto"``): it prints a notice and runs the numpy code instead.
    name, n_in, n_out, names_in, names_out, n_instructions, shapes_in, shapes_out
        As for :class:`~octoolbox.lowering.BatchedFunction`.
    """

    backend = "c"

    def __init__(self, fn: casadi.Function, numpy_fn: Any, prog: Any, strict: bool) -> None:
        self.strict = strict
        self.numpy_fn = numpy_fn
        for attr in ("name", "n_in", "n_out", "names_in", "names_out", "n_instructions",
                     "shapes_in", "shapes_out"):  # fmt: skip
            setattr(self, attr, getattr(numpy_fn, attr))
        self._ins, self._outs = numpy_fn._ins, numpy_fn._outs
        self._fn = fn
        self._prog = prog
        self._kernels: dict[np.dtype, Any] = {}
        self._ptr_in = ctypes.c_void_p * max(1, self.n_in)
        self._ptr_out = ctypes.c_void_p * max(1, self.n_out)
        self._long_in = ctypes.c_long * max(1, self.n_in)

    def __repr__(self) -> str:
        return f"NativeFunction({self.numpy_fn!r}, strict={self.strict})"

    def kernel(self, dtype: Any) -> Any:
        """The compiled ``dtype`` kernel (built on first use), or ``None`` when falling back."""
        dt = np.dtype(dtype)
        if dt not in _C_TYPES:
            return None
        if dt not in self._kernels:
            try:
                self._kernels[dt] = build(self._fn, self._prog, self._ins, self._outs, dt)
            except (RuntimeError, NotImplementedError) as exc:
                if self.strict:
                    raise
                first = str(exc).splitlines()[0][:200]
                notice(f"{first}; running {self.name!r} with the numpy backend")
                self._kernels[dt] = None
        return self._kernels[dt]

    def __call__(
        self, *args: Any, out: Sequence[np.ndarray] | None = None, threads: int = 1
    ) -> tuple[np.ndarray, ...]:
        """Evaluate on a batch (shapes as for :class:`BatchedFunction`).

        Parameters
        ----------
        *args : array_like
            One array per CasADi input.
        out : tuple of ndarray, optional
            Preallocated writeable C-contiguous outputs, one per CasADi output, shape
            ``(B, n)`` / ``(B, n, m)`` and the compute dtype; filled and returned.
        threads : int
            OpenMP threads sharing the batch's blocks (default 1).

        Returns
        -------
        tuple of ndarray
            ``out`` when given, else new arrays.

        Raises
        ------
        ValueError
            For a bad shape, ``out`` or ``threads`` (naming the argument).
        """
        if len(args) != self.n_in:
            raise TypeError(
                f"{self.name}: expected {self.n_in} arguments "
                f"({', '.join(self.names_in)}), got {len(args)}"
            )
        if not isinstance(threads, (int, np.integer)) or isinstance(threads, bool) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1; got {threads!r}")
        given = [None if a is None else np.asarray(a) for a in args]
        fdt = [a.dtype for a in given if a is not None and a.dtype.kind == "f"]
        dt = np.result_type(*fdt) if fdt else np.dtype(np.float64)
        kernel = self.kernel(dt)
        if kernel is None:
            res = self.numpy_fn(*args)
            if out is None:
                return res
            for o, r in zip(out, res, strict=True):
                o[...] = r
            return tuple(out)
        arrs = [
            np.zeros(s.dense_shape, dt) if a is None and s.numel == 0 else np.asarray(a)
            for a, s in zip(given, self._ins, strict=True)
        ]
        B, _, rows = self.numpy_fn._batch([a.shape for a in arrs])
        size = dt.itemsize
        ptrs, sb, sj, keep = self._ptr_in(), self._long_in(), self._long_in(), []
        for i, (a, r, s) in enumerate(zip(arrs, rows, self._ins, strict=True)):
            a2 = a.astype(dt, copy=False).reshape(r, s.numel)
            if any(st % size for st in a2.strides):
                a2 = np.ascontiguousarray(a2)
            keep.append(a2)
            ptrs[i] = a2.ctypes.data
            sb[i] = a2.strides[0] // size if r > 1 else 0
            sj[i] = a2.strides[1] // size if s.numel > 1 else 0
        results = self._outputs(B, dt, out)
        optrs = self._ptr_out()
        for i, res in enumerate(results):
            optrs[i] = res.ctypes.data
        kernel(ptrs, sb, sj, optrs, B, int(threads))
        return tuple(results)

    def _outputs(
        self, B: int, dt: np.dtype, out: Sequence[np.ndarray] | None
    ) -> list[np.ndarray]:
        shapes = [(B, *s.dense_shape) for s in self._outs]
        if out is None:
            return [np.empty(shp, dt) for shp in shapes]
        out = list(out)
        if len(out) != self.n_out:
            raise ValueError(f"{self.name}: out must hold {self.n_out} arrays; got {len(out)}")
        for i, (o, shp) in enumerate(zip(out, shapes, strict=True)):
            if (
                not isinstance(o, np.ndarray)
                or o.shape != shp
                or o.dtype != dt
                or not o.flags.c_contiguous
                or not o.flags.writeable
            ):
                got = (
                    f"{type(o).__name__} {getattr(o, 'shape', '')} {getattr(o, 'dtype', '')}"
                )
                raise ValueError(
                    f"{self.name}: out[{i}] ({self.names_out[i]!r}) must be a writeable "
                    f"C-contiguous {dt} array of shape {shp}; got {got}"
                )
        return out
