"""Controllers: LQR, iLQG, MPPI and the receding-horizon MPC shell.

Submodules are imported on first use, so ``import octoolbox.controllers``
stays light and never imports torch.
"""

from __future__ import annotations

import importlib
from typing import Any

from octoolbox.controllers.base import MPC, Plan, SequenceController, shift_and_pad

_LAZY = {
    "LQR": "octoolbox.controllers.lqr",
    "ILQG": "octoolbox.controllers.ilqg",
    "ILQGConfig": "octoolbox.controllers.ilqg",
    "MPPI": "octoolbox.controllers.mppi",
    "MPPIConfig": "octoolbox.controllers.mppi",
    "MPPIBatchController": "octoolbox.controllers.mppi",
    "mppi_expert": "octoolbox.controllers.mppi",
    "mppi_update": "octoolbox.controllers.mppi",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'octoolbox.controllers' has no attribute {name!r}")


__all__ = ["MPC", "Plan", "SequenceController", "shift_and_pad", *_LAZY]
