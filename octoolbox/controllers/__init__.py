"""Controllers: LQR, iLQG, MPPI and the receding-horizon MPC shell.

One job per module: ``base`` (the ``Plan`` result and the MPC shell, with its offset-free
input-disturbance estimate), ``lqr`` (with optional integral action), ``ilqg``
(its box QP's symbolic linear algebra in ``boxqp``), ``mppi`` (the controller and its batch
shell; its pure sampling and update maths in ``path_integral``). The protocol's expert
settings are in :mod:`octoolbox.experts`, the MPPI evaluation driver in
:mod:`octoolbox.evaluation`.

Submodules are imported on first use, so ``import octoolbox.controllers``
stays light and never imports torch; ``dir()``, ``help()`` and tab completion
still list every controller (MPPI's names only where torch is installed, since
looking them up imports it).
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

from octoolbox.controllers.base import (
    MPC,
    Plan,
    PlanStatus,
    RecedingHorizon,
    SequenceController,
    shift_and_pad,
)

_LAZY = {
    "LQR": "octoolbox.controllers.lqr",
    "ILQG": "octoolbox.controllers.ilqg",
    "ILQGConfig": "octoolbox.controllers.ilqg",
    "MPPI": "octoolbox.controllers.mppi",
    "MPPIConfig": "octoolbox.controllers.mppi",
    "MPPIBatchController": "octoolbox.controllers.mppi",
    "mppi_update": "octoolbox.controllers.path_integral",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'octoolbox.controllers' has no attribute {name!r}")


# Lazy submodules that need a package beyond the core install.
_REQUIRES = {"octoolbox.controllers.mppi": "torch", "octoolbox.controllers.path_integral": "torch"}


def _available(module: str) -> bool:
    needed = _REQUIRES.get(module)
    return needed is None or importlib.util.find_spec(needed) is not None


__all__ = [
    "MPC",
    "Plan",
    "PlanStatus",
    "RecedingHorizon",
    "SequenceController",
    "shift_and_pad",
    *(name for name, module in _LAZY.items() if _available(module)),
]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
