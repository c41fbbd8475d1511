"""Frozen, self-validating physical-parameter records.

A plant's parameters are a frozen dataclass whose fields are SI quantities
(each documented with its unit). They flatten to the numeric vector ``p``
that is the third, symbolic input of every CasADi function the plant builds,
so a perturbed plant (:meth:`Plant.with_params <octoolbox.Plant.with_params>`) is only a
new vector, never a rebuild.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

import numpy as np

from octoolbox.checks import check_positive


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """Base class of plant parameters; subclasses add fields and checks.

    Fields are floats or tuples of floats: a float field takes one number, a
    tuple field a sequence of numbers (as many as its default has), and any
    other value raises ``ValueError`` naming the parameter, so :meth:`replace` (and
    :meth:`Plant.with_params <octoolbox.Plant.with_params>`) cannot change the length of
    ``p``. ``positive``
    names the fields that must be strictly positive, ``nonnegative`` those that
    may also be zero, and ``bounds`` maps a field to its closed range
    ``(low, high)`` (``-inf``/``inf`` for an open side). Every value (each
    entry of a tuple field) is checked on construction and so by :meth:`replace`
    and :meth:`Plant.with_params <octoolbox.Plant.with_params>`; a violation raises
    ``ValueError`` naming the parameter, its value and the allowed range.
    """

    positive: ClassVar[tuple[str, ...]] = ()
    nonnegative: ClassVar[tuple[str, ...]] = ()
    bounds: ClassVar[Mapping[str, tuple[float, float]]] = {}

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if _is_tuple_field(f):
                values = _entries(f, value, type(self).__name__)
                object.__setattr__(self, f.name, values)
                entries = [(f"{f.name}[{i}]", v) for i, v in enumerate(values)]
            else:
                object.__setattr__(self, f.name, _number(value, f"parameter {f.name!r}"))
                entries = [(f.name, getattr(self, f.name))]
            for label, v in entries:
                if f.name in self.positive:
                    check_positive(v, f"parameter {label!r}")
                elif f.name in self.nonnegative:
                    check_positive(v, f"parameter {label!r}", allow_zero=True)
                elif not np.isfinite(v):
                    raise ValueError(f"parameter {label!r} must be finite; got {v!r}")
                if f.name in self.bounds:
                    low, high = self.bounds[f.name]
                    if not low <= v <= high:
                        raise ValueError(
                            f"parameter {label!r} must be in [{low:g}, {high:g}]; got {v!r}"
                        )

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of the parameter fields, in vector order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def to_vector(self) -> np.ndarray:
        """Flatten the fields, in declaration order, to a float64 vector ``(np,)``."""
        parts: list[float] = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            parts.extend(value if isinstance(value, tuple) else (value,))
        return np.asarray(parts, dtype=float)

    def vector_names(self) -> tuple[str, ...]:
        """One label per vector entry (``inertia[0]`` for tuple fields)."""
        names: list[str] = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                names.extend(f"{f.name}[{i}]" for i in range(len(value)))
            else:
                names.append(f.name)
        return tuple(names)

    def replace(self, **changes: Any) -> PlantParams:
        """Return a copy with ``changes`` applied; unknown names raise ``ValueError``."""
        allowed = self.field_names()
        unknown = [k for k in changes if k not in allowed]
        if unknown:
            raise ValueError(
                f"unknown parameter {unknown[0]!r} for {type(self).__name__}; "
                f"allowed: {', '.join(allowed)}"
            )
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain ``{name: value}`` dict (JSON-friendly)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _is_tuple_field(f: dataclasses.Field) -> bool:
    """Whether the field holds several numbers: a tuple annotation or a tuple default."""
    annotation = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
    return annotation.startswith(("tuple", "Tuple")) or isinstance(f.default, tuple)


def _number(value: Any, label: str) -> float:
    """``value`` as one float; a sequence or a non-number raises ``ValueError`` naming ``label``."""
    if np.ndim(value) != 0:
        raise ValueError(
            f"{label} is a single number (one entry of the parameter vector p); got "
            f"{value!r} of shape {np.shape(value)}"
        )
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label} must be a number; got {value!r}") from exc


def _entries(f: dataclasses.Field, value: Any, owner: str) -> tuple[float, ...]:
    """A tuple field's value as floats, as many as its default has (when it has one)."""
    if np.ndim(value) != 1:
        raise ValueError(
            f"parameter {f.name!r} of {owner} is a sequence of numbers; got {value!r}"
        )
    values = tuple(_number(v, f"parameter {f.name}[{i}]") for i, v in enumerate(value))
    if isinstance(f.default, tuple) and len(values) != len(f.default):
        raise ValueError(
            f"parameter {f.name!r} of {owner} has {len(f.default)} entries; got "
            f"{len(values)}: {value!r}"
        )
    return values


def params_from_mapping(
    values: Mapping[str, float],
    class_name: str = "Params",
    positive: Iterable[str] = (),
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> PlantParams:
    """Build a frozen :class:`PlantParams` subclass with one float field per entry.

    Used by :meth:`Plant.from_expressions <octoolbox.Plant.from_expressions>` when the user
    gives parameters as a dict.
    ``positive`` names parameters that must be > 0 and ``bounds`` gives closed
    ranges ``{name: (low, high)}``; both are checked now and on every
    :meth:`~PlantParams.replace`.

    Raises
    ------
    ValueError
        A name that is not an identifier; ``positive`` or ``bounds`` naming an
        unknown parameter; a range with ``low > high``; a value outside its range.
    """
    names = list(values)
    for n in names:
        if not n.isidentifier():
            raise ValueError(f"parameter name {n!r} must be a Python identifier")
    positive = tuple(positive)
    checked: dict[str, tuple[float, float]] = {}
    for n, bound in dict(bounds or {}).items():
        try:
            low, high = (float(b) for b in bound)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bounds[{n!r}] must be a pair (low, high); got {bound!r}") from exc
        if np.isnan(low) or np.isnan(high) or low > high:
            raise ValueError(f"bounds[{n!r}] must satisfy low <= high; got {bound!r}")
        checked[n] = (low, high)
    for label, given in (("positive", positive), ("bounds", tuple(checked))):
        unknown = [n for n in given if n not in names]
        if unknown:
            raise ValueError(
                f"{label} names unknown parameter {unknown[0]!r}; parameters: "
                f"{', '.join(names) or '(none)'}"
            )
    cls = dataclasses.make_dataclass(
        class_name,
        [(n, float) for n in names],
        bases=(PlantParams,),
        frozen=True,
        namespace={"positive": positive, "bounds": checked},
    )
    return cls(**{n: values[n] for n in names})
