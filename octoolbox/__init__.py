"""octoolbox: optimal control on symbolic CasADi plants.

Plants are continuous-time CasADi models with symbolic parameters; the
toolbox discretizes them with exact derivatives, lowers them to batched
numpy/torch code, simulates them, and controls them (LQR, iLQG, MPPI).
torch is imported only lazily, by the batched torch backend.
"""

from octoolbox.model.costs import Cost, QuadraticCost
from octoolbox.model.params import PlantParams
from octoolbox.model.plant import DiscreteModel, Plant
from octoolbox.plants import CartPole, CartPoleParams, Quadcopter, QuadcopterParams, make_plant

__version__ = "0.1.0"

__all__ = [
    "CartPole",
    "CartPoleParams",
    "Cost",
    "DiscreteModel",
    "Plant",
    "PlantParams",
    "QuadraticCost",
    "Quadcopter",
    "QuadcopterParams",
    "make_plant",
]
