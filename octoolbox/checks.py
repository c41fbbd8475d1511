"""Input validation helpers shared by every module.

Each check raises a ``ValueError`` (or ``TypeError``) whose message names the
argument, what is allowed and what was given, so that bad input never
surfaces as a traceback from deep inside CasADi or torch.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np


def as_vector(value: Any, name: str, size: int) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of shape ``(size,)``.

    Raises
    ------
    ValueError
        If the shape is not ``(size,)`` or an entry is NaN or infinite.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric with shape ({size},); got {value!r}") from exc
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},); got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def as_matrix(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as a finite float64 array of exactly ``shape``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric with shape {shape}; got {value!r}") from exc
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}; got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def check_finite(arr: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` naming ``name`` if ``arr`` has a NaN or infinite entry."""
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        idx = tuple(int(i) for i in bad)
        raise ValueError(
            f"{name} must be finite; entry {idx if len(idx) != 1 else idx[0]} is {arr[tuple(bad)]}"
        )


def check_positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as float if it is finite and positive (or zero when allowed)."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number; got {value!r}") from exc
    ok = np.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        allowed = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise ValueError(f"{name} must be {allowed}; got {value!r}")
    return v


def check_int(value: Any, name: str, minimum: int) -> int:
    """Return ``value`` as int if it is an integer (not a bool) ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def check_choice(value: str, name: str, allowed: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise naming the choices."""
    allowed = list(allowed)
    if value not in allowed:
        raise ValueError(f"unknown {name} {value!r}; allowed: {', '.join(map(repr, allowed))}")
    return value


def check_names(names: Sequence[str] | None, name: str, size: int, default: str) -> tuple[str, ...]:
    """Return ``size`` labels: ``names`` validated, or ``default0, default1, ...``."""
    if names is None:
        return tuple(f"{default}{i}" for i in range(size))
    names = tuple(str(n) for n in names)
    if len(names) != size:
        raise ValueError(f"{name} must have {size} entries; got {len(names)}: {names}")
    return names


LEARN_INSTALL = "pip install 'octoolbox[learn]'"


def missing_torch(feature: str) -> ImportError:
    """The error raised when ``feature`` needs PyTorch and it is not installed.

    Its ``name`` is ``"torch"``, as for Python's own "No module named 'torch'",
    so callers (the CLI) recognize both with :func:`is_missing_torch`.
    """
    return ImportError(f"{feature} needs PyTorch, which is not installed: {LEARN_INSTALL}",
                       name="torch")


def is_missing_torch(exc: BaseException) -> bool:
    """``True`` for an ``ImportError`` caused by PyTorch (or one of its modules) missing."""
    name = getattr(exc, "name", None) or ""
    return isinstance(exc, ImportError) and name.split(".")[0] == "torch"
