"""Compile CasADi functions to native code, cached on disk.

:func:`compiled` turns a ``casadi.Function`` into an equivalent one backed by
C code that CasADi generates and a C compiler (``gcc``, else ``cc`` or
``clang``) builds into a shared library, loaded back with
``casadi.external``. Without a compiler (``mode="auto"``) the function is
returned unchanged and runs in CasADi's virtual machine.

The shared library is cached under ``$OCTOOLBOX_CACHE`` (default
``$XDG_CACHE_HOME/octoolbox`` or ``~/.cache/octoolbox``), keyed by a SHA-256
hash of the function's serialization, the compiler, its flags and the CasADi
version, so the same function built again, in this process or another one,
is loaded in milliseconds instead of being recompiled. Libraries are written
to a temporary name and renamed into place, so concurrent processes never
load a half-written file.

The default flags are ``-O3 -march=native`` (their measured gain over ``-O1``:
docs/benchmarks.md, "MPC expert"). Code built
for the native CPU is cached under a key that includes a fingerprint of the
CPU, so a shared cache directory never hands it to another machine; if the
compiler rejects the flags, the build is retried once with the portable
:data:`PORTABLE_FLAGS`. Fast-math flags are never used, so compiled results
match the virtual machine to rounding (fused multiply-adds aside).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

from octoolbox.checks import check_choice
from octoolbox.files import atomic_write

MODES = ("auto", "jit", "none")
DEFAULT_FLAGS: tuple[str, ...] = ("-O3", "-march=native")
PORTABLE_FLAGS: tuple[str, ...] = ("-O1",)
_COMPILERS = ("gcc", "cc", "clang")
_COMPILE_TIMEOUT_S = 600
_LIBRARY_SUFFIX = ".dll" if sys.platform == "win32" else ".so"


class CompilerNotFoundError(RuntimeError):
    """``mode="jit"`` was requested but no C compiler is on the ``PATH``."""


class CompilerTimeoutError(RuntimeError):
    """The C compiler ran past ``_COMPILE_TIMEOUT_S``; other flags are not tried."""


@dataclasses.dataclass(frozen=True)
class CompileResult:
    """The outcome of :func:`compile_function`.

    Attributes
    ----------
    function : casadi.Function
        The function to call: native code, or the original function.
    native : bool
        ``True`` when ``function`` runs compiled C code.
    seconds : float
        Wall time spent generating and compiling C code [s]; 0 when the
        library came from the cache or nothing was compiled.
    cached : bool
        The shared library was already in the cache.
    path : pathlib.Path or None
        The shared library, when ``native``.
    """

    function: ca.Function
    native: bool
    seconds: float = 0.0
    cached: bool = False
    path: Path | None = None


def cache_dir() -> Path:
    """Directory of compiled libraries: ``$OCTOOLBOX_CACHE``, else the user cache."""
    env = os.environ.get("OCTOOLBOX_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "octoolbox"


def _writable_cache_dir() -> Path:
    """:func:`cache_dir`, or a per-user temporary directory when it cannot be written."""
    directory = cache_dir()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if os.access(directory, os.W_OK):
            return directory
    except OSError:
        pass
    user = os.getuid() if hasattr(os, "getuid") else "user"
    fallback = Path(tempfile.gettempdir()) / f"octoolbox-cache-{user}"
    fallback.mkdir(parents=True, exist_ok=True)
    return fallback


def find_compiler() -> str | None:
    """Absolute path of the first C compiler found (``gcc``, ``cc``, ``clang``), or ``None``."""
    for name in _COMPILERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def cpu_info() -> dict[str, str]:
    """The first processor's ``model name``, ``flags``/``Features`` and ``CPU part``.

    Read from Linux ``/proc/cpuinfo``; keys absent there (or the whole file on
    other systems) are left out.
    """
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "flags", "Features", "CPU part"):
                    info[key.strip()] = value.strip()
                if line.strip() == "":  # the first processor block is enough
                    break
    except OSError:
        pass
    return info


def _cpu_fingerprint() -> str:
    """Architecture, CPU model and feature flags (:func:`cpu_info`)."""
    parts = [platform.machine(), platform.processor()]
    return "\n".join(parts + [f"{key}: {value}" for key, value in cpu_info().items()])


def function_key(fn: ca.Function, compiler: str, flags: tuple[str, ...]) -> str:
    """Hex digest identifying the compiled form of ``fn``: its serialization, the
    compiler, the flags, CasADi's version and, for ``-march=native``, the CPU."""
    return _digest(ca.__version__, compiler, " ".join(flags), _cpu_part(flags), fn.name(),
                   fn.serialize())


def _cpu_part(flags: tuple[str, ...]) -> str:
    """The CPU's fingerprint when ``flags`` build for this CPU (``-march=native``), else ''."""
    return _cpu_fingerprint() if any(f.endswith("=native") for f in flags) else ""


def _digest(*parts: str) -> str:
    """32 hex digits of the SHA-256 of ``parts``, each followed by a NUL byte."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def compile_function(
    fn: ca.Function, mode: str = "auto", flags: tuple[str, ...] = DEFAULT_FLAGS
) -> CompileResult:
    """Compile ``fn`` to a cached shared library according to ``mode``.

    Parameters
    ----------
    fn : casadi.Function
        Any function CasADi can generate C code for (SX or MX, with ``map``
        and ``mapaccum`` nodes).
    mode : {"auto", "jit", "none"}
        ``"none"``: return ``fn`` unchanged. ``"jit"``: compile, raising
        :class:`CompilerNotFoundError` without a compiler and
        ``RuntimeError`` if compilation fails. ``"auto"``: compile when a
        compiler is present, otherwise (or on a compiler error, with a
        warning) return ``fn``.
    flags : tuple of str
        Extra compiler flags (``-fPIC -shared`` are always added).

    Returns
    -------
    CompileResult
    """
    check_choice(mode, "compile mode", MODES)
    if not isinstance(fn, ca.Function):
        raise TypeError(f"fn must be a casadi.Function; got {type(fn).__name__}")
    if mode == "none":
        return CompileResult(fn, native=False)
    compiler = find_compiler()
    if compiler is None:
        if mode == "jit":
            raise CompilerNotFoundError(
                "compile mode 'jit' needs a C compiler (gcc, cc or clang) on the PATH; none found."
                " Use compile='auto' or 'none' to run in the CasADi virtual machine."
            )
        return CompileResult(fn, native=False)
    flags = tuple(flags)
    key = function_key(fn, compiler, flags)
    library = _writable_cache_dir() / f"{fn.name()}_{key}{_LIBRARY_SUFFIX}"
    if library.exists():
        try:
            return CompileResult(ca.external(fn.name(), str(library)), True, 0.0, True, library)
        except RuntimeError:  # a corrupt cache entry: rebuild it below
            library.unlink(missing_ok=True)
    start = time.perf_counter()
    try:
        try:
            _build_library(fn, compiler, flags, library)
        except RuntimeError as exc:
            if flags == PORTABLE_FLAGS or isinstance(exc, CompilerTimeoutError):
                raise
            return compile_function(fn, mode, PORTABLE_FLAGS)
        loaded = ca.external(fn.name(), str(library))
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        if mode == "jit":
            raise RuntimeError(f"compiling CasADi function {fn.name()!r} failed: {exc}") from exc
        warnings.warn(
            f"compiling {fn.name()!r} failed ({exc}); using the CasADi virtual machine",
            RuntimeWarning,
            stacklevel=2,
        )
        return CompileResult(fn, native=False)
    return CompileResult(loaded, True, time.perf_counter() - start, False, library)


def compiled(fn: ca.Function, mode: str = "auto") -> ca.Function:
    """``fn`` as native code when possible (see :func:`compile_function`)."""
    return compile_function(fn, mode).function


def _build_library(fn: ca.Function, compiler: str, flags: tuple[str, ...], target: Path) -> None:
    """Generate C code for ``fn`` and compile it to ``target`` (atomic rename)."""
    with tempfile.TemporaryDirectory(prefix="octoolbox_cg_") as tmp:
        source = f"{fn.name()}.c"
        generator = ca.CodeGenerator(source, {"with_header": False})
        generator.add(fn)
        generator.generate(tmp + os.sep)
        _compile_shared(compiler, flags, os.path.join(tmp, source), target, ("-lm",))


def _compile_shared(
    compiler: str, flags: tuple[str, ...], source: str, target: Path, libs: tuple[str, ...]
) -> None:
    """Compile the C file ``source`` to the shared library ``target``, written under a
    temporary name and renamed into place; ``RuntimeError`` with the compiler's message, or
    when it runs past ``_COMPILE_TIMEOUT_S``."""

    def build(partial: str) -> None:
        cmd = [compiler, *flags, "-fPIC", "-shared", source, "-o", partial, *libs]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=_COMPILE_TIMEOUT_S)
        except subprocess.TimeoutExpired as exc:
            raise CompilerTimeoutError(
                f"{compiler} did not finish within {_COMPILE_TIMEOUT_S} s"
            ) from exc
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr.strip()[-2000:] or f"exit status {proc.returncode}")

    atomic_write(target, build, suffix=".tmp.so")


def source_library(
    name: str, source: str, flags: tuple[str, ...], libs: tuple[str, ...] = ("-lm",)
) -> tuple[Path, bool]:
    """A shared library built from the C ``source`` text, cached on disk like
    :func:`compile_function`'s (key: source, compiler, flags and, for ``-march=native``,
    the CPU).

    Parameters
    ----------
    name : str
        File-name stem of the library (letters, digits, ``_``).
    source : str
        Complete C translation unit.
    flags : tuple of str
        Compiler flags (``-fPIC -shared`` are always added).
    libs : tuple of str
        Linker arguments placed after the source (``-lm``, ``-fopenmp``...).

    Returns
    -------
    path : pathlib.Path
        The library, loadable with ``ctypes.CDLL``.
    cached : bool
        It was already in the cache.

    Raises
    ------
    CompilerNotFoundError
        Without a C compiler on the ``PATH``.
    RuntimeError
        If the compiler rejects the source or flags (its message included);
        :class:`CompilerTimeoutError` if it runs past ``_COMPILE_TIMEOUT_S``.
    """
    compiler = find_compiler()
    if compiler is None:
        raise CompilerNotFoundError("no C compiler (gcc, cc or clang) on the PATH")
    key = _digest(compiler, " ".join(flags), " ".join(libs), _cpu_part(flags), source)
    library = _writable_cache_dir() / f"{name}_{key}{_LIBRARY_SUFFIX}"
    if library.exists():
        return library, True
    with tempfile.TemporaryDirectory(prefix="octoolbox_c_") as tmp:
        path = os.path.join(tmp, f"{name}.c")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(source)
        _compile_shared(compiler, tuple(flags), path, library, tuple(libs))
    return library, False


__all__ = [
    "CompileResult",
    "CompilerNotFoundError",
    "CompilerTimeoutError",
    "cache_dir",
    "compile_function",
    "compiled",
    "find_compiler",
    "source_library",
]
