"""The protocol's perturbations and parameter sweeps, parsed from short specs.

Perturbations change only the simulated plant (the controller keeps the
nominal model). Specs (``docs/protocol.md``):

=============  ===========  ==============================================
spec           plant        meaning
=============  ===========  ==============================================
``baseline``   both         nothing changed
``sigma+S``    both         Gaussian noise of std ``S`` on every applied control
``x0+R``       quadcopter   initial position offset uniform on a sphere of radius ``R`` [m]
``x0xy+R``     quadcopter   diagnostic: the same offset, horizontal only (a circle of radius ``R``)
``x0z+R``      quadcopter   diagnostic: the same offset, vertical only (``+-R`` along z)
``l/2``        quadcopter   arm length halved (``l*F`` scales by ``F``)
``m+D``        quadcopter   mass + ``D`` kg
``M+D``        cart-pole    cart mass + ``D`` kg
``l+D``        cart-pole    pole length + ``D`` m
``NAME=V``     both         parameter ``NAME`` set to ``V`` (e.g. ``mass=1.3``)
=============  ===========  ==============================================

Sweeps are ``NAME=START:STOP:STEP`` with ``STOP`` included (``mass=1.0:1.5:0.05``).

The symbols, which states the ``x0`` offsets move and the protocol's list are the task's
(:attr:`Task.perturbation_symbols <octoolbox.protocol.tasks.Task>`, ``position_indices``,
``protocol_perturbations``). Given a plant instead of a task, the parsers use the plant's
default registered task (a plant without one takes ``baseline``, ``sigma+S`` and
``NAME=V`` only).
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import numpy as np

from octoolbox.model.plant import Plant
from octoolbox.protocol.tasks import Task, canonical_plant, make_task, task_plant_names

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"

#: Named sets of position axes an initial-position offset moves along: the protocol's
#: sphere, the horizontal disc, the vertical segment.
OFFSET_AXES: dict[str, tuple[int, ...]] = {"xyz": (0, 1, 2), "xy": (0, 1), "z": (2,)}


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """What a perturbation does to the simulated plant and the trials.

    Attributes
    ----------
    label : str
        The spec it was parsed from.
    params : dict
        Parameter values of the simulated plant (absolute, not offsets).
    noise_std : float
        Std of the additive control noise [input units].
    x0_offset : float
        Radius [m] of the random initial-position offset (0 for none).
    x0_axes : tuple of int
        Position axes the offset moves along (``(0, 1, 2)``: the protocol's sphere;
        ``(0, 1)``: horizontal; ``(2,)``: vertical).
    positions : tuple of int
        The state indices of the position ``(x, y, z)`` the offset moves (the task's
        ``position_indices``); needed when ``x0_offset > 0``.
    """

    label: str
    params: dict = dataclasses.field(default_factory=dict)
    noise_std: float = 0.0
    x0_offset: float = 0.0
    x0_axes: tuple = (0, 1, 2)
    positions: tuple = ()

    def __post_init__(self) -> None:
        if self.x0_offset > 0 and len(self.positions) != 3:
            raise ValueError(f"perturbation {self.label!r} offsets the initial position, so it "
                             f"needs the 3 state indices of the position; got positions="
                             f"{self.positions!r}")

    def apply(self, plant: Plant) -> Plant:
        """The simulated plant: ``plant`` with this perturbation's parameters."""
        return plant.with_params(**self.params) if self.params else plant


def task_of(target: Task | Plant) -> Task | None:
    """The task whose perturbation knowledge applies: ``target`` itself, or a plant's default
    registered task with that plant, or ``None`` for a plant without a task."""
    if isinstance(target, Task):
        return target
    if not isinstance(target, Plant):
        raise TypeError(f"expected a Task or a Plant; got {type(target).__name__}")
    name = canonical_plant(target.name)
    if name not in task_plant_names():
        return None
    return dataclasses.replace(make_task(name), plant=target)


def _allowed(target: Task | Plant) -> str:
    task = task_of(target)
    plant = target if task is None else task.plant
    shorts = ", ".join(("baseline", "sigma+S") if task is None else task.protocol_perturbations)
    names = ", ".join(plant.params.field_names())
    return f"{shorts}, NAME=VALUE with NAME in ({names})"


def parse_perturbation(spec: str, task: Task | Plant) -> Perturbation:
    """Parse one perturbation spec for ``task`` (see the module table).

    Parameters
    ----------
    spec : str
    task : Task or Plant
        The task whose symbols and position indices apply (a plant: see the module
        docstring); the parameter values are its plant's.

    Raises
    ------
    ValueError
        Naming the spec and listing what is allowed for this task.
    """
    spec = spec.strip()
    known = task_of(task)
    plant = task if known is None else known.plant
    symbols: dict[str, str] = {} if known is None else dict(known.perturbation_symbols)
    positions: tuple[int, ...] = () if known is None else known.position_indices
    nominal = plant.params

    def fail(why: str) -> ValueError:
        allowed = _allowed(task)
        return ValueError(f"bad perturbation {spec!r} for {plant.name}: {why}; allowed: "
                          f"{allowed}")

    if spec == "baseline":
        return Perturbation(spec)
    if m := re.fullmatch(rf"sigma\+({_NUMBER})", spec):
        std = float(m.group(1))
        if std < 0:
            raise fail("noise std must be >= 0")
        return Perturbation(spec, noise_std=std)
    if m := re.fullmatch(rf"x0(|xy|z)\+({_NUMBER})", spec):
        if not positions:
            raise fail("x0 offsets need a task whose state has a position (position_indices)")
        axes = OFFSET_AXES[m.group(1) or "xyz"]
        return Perturbation(spec, x0_offset=float(m.group(2)), x0_axes=axes,
                            positions=positions)
    if m := re.fullmatch(rf"([A-Za-z])([+\-*/])({_NUMBER})", spec):
        sym, op, value = m.group(1), m.group(2), float(m.group(3))
        if sym not in symbols:
            raise fail(f"unknown symbol {sym!r}")
        name = symbols[sym]
        base = getattr(nominal, name)
        new = {"+": base + value, "-": base - value, "*": base * value}.get(op)
        if op == "/":
            if value == 0:
                raise fail("division by zero")
            new = base / value
        return _checked(spec, plant, {name: new}, fail)
    if "=" in spec:
        name, _, text = spec.partition("=")
        name = name.strip()
        if name not in nominal.field_names():
            raise fail(f"unknown parameter {name!r}")
        try:
            value = float(text)
        except ValueError:
            raise fail(f"value {text!r} is not a number") from None
        return _checked(spec, plant, {name: value}, fail)
    raise fail("unrecognized form")


def _checked(spec: str, plant: Plant, params: dict, fail: Any) -> Perturbation:
    try:
        plant.with_params(**params)
    except ValueError as exc:
        raise fail(str(exc)) from None
    return Perturbation(spec, params=params)


def parse_perturbations(specs: str, task: Task | Plant) -> list[Perturbation]:
    """Parse a comma-separated list of specs for ``task`` (see :func:`parse_perturbation`)."""
    known = task_of(task) or task  # looked up once for all specs
    parts = [s for s in specs.split(",") if s.strip()]
    if not parts:
        raise ValueError(f"no perturbation given; allowed: {_allowed(known)}")
    return [parse_perturbation(s, known) for s in parts]


def parse_sweep(spec: str, task: Task | Plant) -> tuple[str, np.ndarray]:
    """Parse ``NAME=START:STOP:STEP`` into the parameter name and its values (STOP included)
    for the plant of ``task`` (or the plant itself)."""
    plant = task.plant if isinstance(task, Task) else task
    names = plant.params.field_names()
    m = re.fullmatch(rf"\s*(\w+)\s*=\s*({_NUMBER}):({_NUMBER}):({_NUMBER})\s*", spec)
    if not m:
        raise ValueError(
            f"bad sweep {spec!r}: expected NAME=START:STOP:STEP with numbers, e.g. "
            f"mass=1.0:1.5:0.05; NAME in ({', '.join(names)})"
        )
    name = m.group(1)
    start, stop, step = (float(m.group(i)) for i in (2, 3, 4))
    if name not in names:
        raise ValueError(
            f"bad sweep {spec!r}: unknown parameter {name!r}; allowed: {', '.join(names)}"
        )
    if step <= 0 or stop < start:
        raise ValueError(f"bad sweep {spec!r}: need STEP > 0 and STOP >= START")
    count = int(np.floor((stop - start) / step + 1e-9)) + 1
    values = np.round(start + step * np.arange(count), 12)
    for v in values:
        try:
            plant.with_params(**{name: float(v)})
        except ValueError as exc:
            raise ValueError(f"bad sweep {spec!r}: {exc}") from None
    return name, values
