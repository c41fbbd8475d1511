"""
A cart-pole swinging freely
===========================

Released 143 degrees from upright with no force on the cart, a frictionless
cart-pole keeps its energy (an independent check of the model and of RK4);
with cart friction it decays.

Run: ``python examples/02_cartpole_free_swing.py`` (writes a plot and a GIF).
"""

import os
from pathlib import Path

import numpy as np

from octoolbox import CartPole
from octoolbox.plants.cartpole import cartpole_energy
from octoolbox.plotting import animate, plot_trajectory
from octoolbox.simulation import simulate

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))
x0 = np.array([0.0, 2.5, 0.0, 0.0])  # released 143 degrees from upright
for friction in (0.0, 0.1):
    plant = CartPole(friction=friction)
    traj = simulate(plant, lambda x, t: np.zeros(1), x0, steps=2000, dt=0.005)
    energy = cartpole_energy(traj.states, plant.params)
    print(f"friction {friction}: energy {energy[0]:.4f} J -> {energy[-1]:.4f} J")
plot_trajectory(traj, plant, out / "02_cartpole_free_swing.png", title="free swing, b = 0.1")
animate(traj, plant, out / "02_cartpole_free_swing.gif", max_frames=80)
