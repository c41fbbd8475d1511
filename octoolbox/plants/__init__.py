"""Registered plants: name -> factory (used by the CLI and tasks).

The built-in plants are :func:`CartPole` (``"cartpole"``) and :func:`Quadcopter` (``"quad"``,
``"quadcopter"``); :func:`register_plant` adds one of the user's, :func:`make_plant` builds
one by name.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence

from octoolbox.checks import check_choice
from octoolbox.model.plant import Plant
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

    To run experts on it from :func:`octoolbox.protocol.tasks.make_task`
    and ``octool expert --plant NAME``, register a task for it with
    :func:`octoolbox.protocol.tasks.register_task`; ``octool --module MODULE`` imports a module that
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


def import_user_modules(names: Sequence[str], directory: str) -> None:
    """Import the modules ``names`` (e.g. ones that call :func:`register_plant`), looking in
    ``directory`` after everything else.

    A module or package of ``directory`` is found only when no installed module has its
    name: a ``learn.py`` or ``cli/`` there never replaces the toolbox's own packages, now or
    when they are imported later. A finder at the end of ``sys.meta_path`` does this
    (appending the directory to ``sys.path`` would not: the finder of an editable install
    runs after every ``sys.path`` entry). ``octool --module`` and Ray Tune's trials use it.

    Raises
    ------
    ImportError
        Naming the module that cannot be imported and why.
    """
    if names:
        _search_last(directory)
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ImportError(f"cannot import {name!r}: {exc}") from None


class _LastFinder:
    """A meta path finder for the top-level modules of one directory, consulted last."""

    def __init__(self, directory: str):
        self.directory = directory

    def find_spec(self, fullname, path=None, target=None):
        if path is not None:  # a submodule: its package's __path__ finds it
            return None
        from importlib.machinery import PathFinder

        return PathFinder.find_spec(fullname, [self.directory])


def _search_last(directory: str) -> None:
    """Let ``import`` find the modules of ``directory`` when nothing else has their name."""
    directory = os.path.abspath(directory)
    if directory in map(os.path.abspath, sys.path):
        # python -m octoolbox_cli.main from there, or PYTHONPATH: already searched, as before
        return
    if not any(isinstance(f, _LastFinder) and f.directory == directory for f in sys.meta_path):
        sys.meta_path.append(_LastFinder(directory))


__all__ = [
    "CartPole",
    "CartPoleParams",
    "Quadcopter",
    "QuadcopterParams",
    "REGISTRY",
    "import_user_modules",
    "make_plant",
    "plant_names",
    "register_plant",
]
