"""
LQR at hover with python-control
================================

Linearize the built-in quadcopter at hover, design a discrete LQR with
python-control, fly it back from half a metre off and plot the trajectory.

Run: ``python examples/01_lqr_hover.py`` (writes PNGs to ``out/examples``).
"""

import os
from pathlib import Path

import control
import numpy as np

from octoolbox import Quadcopter
from octoolbox.controllers import LQR
from octoolbox.plotting import plot_trajectory
from octoolbox.simulation import simulate

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))
plant = Quadcopter()
dt = 0.02
x_hover = np.zeros(12)
x_hover[2] = 1.0
u_hover = np.full(4, plant.params.hover_thrust)

# %%
# The discrete linear model of the RK4 map, as a python-control ``StateSpace``,
# and the LQR designed on it.
sys = plant.linearize(x_hover, u_hover, dt=dt)
print(sys.nstates, "states,", sys.ninputs, "inputs, dt =", sys.dt)

Q = np.diag([10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1])
R = np.eye(4)
K, _, poles = control.dlqr(sys.A, sys.B, Q, R)
print("largest closed-loop pole magnitude:", np.abs(poles).max().round(4))

# %%
# The toolbox's :class:`~octoolbox.controllers.LQR` solves the same problem and
# applies ``u = u_hover - K (x - x_hover)``, clamped to the rotor bounds.
lqr = LQR(plant, Q=Q, R=R, x_eq=x_hover, u_eq=u_hover, dt=dt, angle_states=[3, 4, 5])
x0 = x_hover.copy()
x0[:3] += [0.5, -0.4, 0.3]  # half a metre off, with a yaw error
x0[5] = 0.3
traj = simulate(plant, lqr, x0, steps=500, dt=dt)
print("final position error [m]:", np.linalg.norm(traj.states[-1, :3] - x_hover[:3]).round(6))
plot_trajectory(traj, plant, out / "01_lqr_hover.png", title="LQR from a perturbed hover")
