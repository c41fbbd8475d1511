"""Frozen, self-validating physical-parameter records.

A plant's parameters are a frozen dataclass whose fields are SI quantities
(each documented with its unit). They flatten to the numeric vector ``p``
that is the third, symbolic input of every CasADi function the plant builds,
so a perturbed plant (``with_params``) is only a new vector, never a rebuild.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from octoolbox.errors import check_positive


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """Base class of plant parameters; subclasses add fields and checks.

    Fields are floats or tuples of floats. ``positive`` names the fields that
    must be strictly positive, ``nonnegative`` those that may also be zero.
    """

    positive: ClassVar[tuple[str, ...]] = ()
    nonnegative: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (tuple, list, np.ndarray)):
                values = tuple(float(v) for v in value)
                object.__setattr__(self, f.name, values)
                entries = [(f"{f.name}[{i}]", v) for i, v in enumerate(values)]
            else:
                try:
                    object.__setattr__(self, f.name, float(value))
                except (TypeError, ValueError) as exc:
                    raise ValueError(
                        f"parameter {f.name!r} must be a number; got {value!r}"
                    ) from exc
                entries = [(f.name, getattr(self, f.name))]
            for label, v in entries:
                if f.name in self.positive:
                    check_positive(v, f"parameter {label!r}")
                elif f.name in self.nonnegative:
                    check_positive(v, f"parameter {label!r}", allow_zero=True)
                elif not np.isfinite(v):
                    raise ValueError(f"parameter {label!r} must be finite; got {v!r}")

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


def params_from_mapping(values: Mapping[str, float], class_name: str = "Params") -> PlantParams:
    """Build a frozen ``PlantParams`` subclass with one float field per entry.

    Used by ``Plant.from_expressions`` when the user gives parameters as a dict.
    """
    names = list(values)
    for n in names:
        if not n.isidentifier():
            raise ValueError(f"parameter name {n!r} must be a Python identifier")
    cls = dataclasses.make_dataclass(
        class_name, [(n, float) for n in names], bases=(PlantParams,), frozen=True
    )
    return cls(**{n: values[n] for n in names})
