"""Registered plants: name -> factory (used by the CLI and tasks).

The built-in plants are :func:`CartPole` (``"cartpole"``) and :func:`Quadcopter` (``"quad"``,
``"quadcopter"``); :func:`register_plant` adds one of the user's, :func:`make_plant` builds
one by name.
"""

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
    """Build a registered plant by name, optionally with changed parameters.

    Parameters
    ----------
    name : str
        One of :func:`plant_names` (built in, or added by :func:`register_plant`).
    **params : float
        Parameter changes passed to the factory, e.g. ``pole_length=0.7`` for
        :func:`CartPole`; an unknown name raises ``ValueError``.

    Raises
    ------
    ValueError
        ``name`` is not registered (the message lists the registered names).
    """
    check_choice(name, "plant", REGISTRY)
    return REGISTRY[name](**params)


def register_plant(name: str, factory: Callable[..., Plant]) -> None:
    """Add a user-defined plant factory under ``name``.

    To run experts on it from :func:`octoolbox.tasks.make_task`
    and ``octool expert --plant NAME``, register a task for it with
    :func:`octoolbox.tasks.register_task`; ``octool --module MODULE`` imports a module that
    does both.

    Parameters
    ----------
    name : str
        The name :func:`make_plant` and ``--plant`` take; registering it again replaces the
        factory.
    factory : callable
        ``factory(**params) -> Plant`` builds the plant (keyword arguments change its
        parameters), like :func:`CartPole`.

    Raises
    ------
    ValueError
        ``name`` is empty or not a string.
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
