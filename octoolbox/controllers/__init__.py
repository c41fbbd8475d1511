"""Controllers: LQR, iLQG, MPPI and the receding-horizon MPC shell.

One job per module: ``base`` (the ``Plan`` result and the MPC shell, with its offset-free
input-disturbance estimate), ``lqr`` (with optional integral action), ``ilqg``
(its box QP's symbolic linear algebra in ``boxqp``), ``mppi`` (the controller and its batch
shell; its pure sampling and update maths in ``path_integral``). The protocol's expert
settings are in :mod:`octoolbox.protocol.experts`, the MPPI evaluation driver in
:mod:`octoolbox.protocol.evaluation`.

This package holds the torch-free controllers. MPPI needs torch (the ``learn`` extra) and is
imported from its module, ``from octoolbox.controllers.mppi import MPPI, MPPIConfig``, so
``import octoolbox.controllers`` never imports torch.
"""

from __future__ import annotations

from octoolbox.controllers.base import (
    MPC,
    Plan,
    PlanStatus,
    RecedingHorizon,
    SequenceController,
    shift_and_pad,
)
from octoolbox.controllers.ilqg import ILQG, ILQGConfig
from octoolbox.controllers.lqr import LQR

__all__ = [
    "ILQG",
    "LQR",
    "MPC",
    "ILQGConfig",
    "Plan",
    "PlanStatus",
    "RecedingHorizon",
    "SequenceController",
    "shift_and_pad",
]
