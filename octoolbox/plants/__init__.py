"""Registered plants: name -> factory (used by the CLI and tasks)."""

from __future__ import annotations

from collections.abc import Callable

from octoolbox.errors import check_choice
from octoolbox.plant import Plant
from octoolbox.plants.cartpole import CartPole, CartPoleParams
from octoolbox.plants.quadcopter import Quadcopter, QuadcopterParams

REGISTRY: dict[str, Callable[..., Plant]] = {
    "cartpole": CartPole,
    "quad": Quadcopter,
    "quadcopter": Quadcopter,
}


def plant_names() -> tuple[str, ...]:
    """Names accepted by :func:`make_plant`."""
    return tuple(REGISTRY)


def make_plant(name: str, **params: float) -> Plant:
    """Build a registered plant by name, optionally with changed parameters."""
    check_choice(name, "plant", REGISTRY)
    return REGISTRY[name](**params)


def register_plant(name: str, factory: Callable[..., Plant]) -> None:
    """Add a user-defined plant factory under ``name``.

    ``factory(**params) -> Plant`` builds the plant (keyword arguments change its
    parameters). To run experts on it from :func:`octoolbox.tasks.make_task`
    and ``octool expert --plant NAME``, register a task for it with
    :func:`octoolbox.tasks.register_task`.
    """
    if not name or not isinstance(name, str):
        raise ValueError(f"plant name must be a non-empty string; got {name!r}")
    REGISTRY[name] = factory


__all__ = [
    "CartPole",
    "CartPoleParams",
    "Quadcopter",
    "QuadcopterParams",
    "REGISTRY",
    "make_plant",
    "plant_names",
    "register_plant",
]
