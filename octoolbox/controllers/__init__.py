"""Controllers: LQR, iLQG, MPPI and the receding-horizon MPC shell.

One job per module: ``base`` (the planner protocol -- ``Planner``, ``BatchPlanner``,
``PlannerLoop`` -- the ``Plan`` result, ``BatchController`` and the receding-horizon shells
``MPC``, with its offset-free input-disturbance estimate, and ``BatchMPC``), ``lqr`` (with
optional integral action), ``ilqg`` (its box QP's symbolic linear algebra in ``boxqp``),
``mppi`` (a planner and a batch planner; its pure sampling and update maths in
``path_integral``). The protocol's expert
settings are in :mod:`octoolbox.protocol.experts`, the MPPI evaluation driver in
:mod:`octoolbox.protocol.evaluation`.

This package holds the torch-free controllers. MPPI needs torch (the ``learn`` extra) and is
imported from its module, ``from octoolbox.controllers.mppi import MPPI, MPPIConfig``, so
``import octoolbox.controllers`` never imports torch.
"""

from __future__ import annotations

from octoolbox.controllers.base import (
    MPC,
    BatchController,
    BatchMPC,
    BatchPlanner,
    Plan,
    Planner,
    PlannerLoop,
    PlanStatus,
    RecedingHorizon,
    shift_and_pad,
)
from octoolbox.controllers.ilqg import ILQG, ILQGConfig
from octoolbox.controllers.lqr import LQR

__all__ = [
    "ILQG",
    "LQR",
    "MPC",
    "BatchController",
    "BatchMPC",
    "BatchPlanner",
    "ILQGConfig",
    "Plan",
    "Planner",
    "PlannerLoop",
    "PlanStatus",
    "RecedingHorizon",
    "shift_and_pad",
]
