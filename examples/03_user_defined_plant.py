"""
Your own plant in a few lines
=============================

Define a plant from CasADi expressions, then linearize it, design an LQR and
simulate. A damped pendulum on a motor,
``theta'' = -(g/l) sin(theta) - c theta' + u / (m l^2)``, with ``theta = 0``
hanging down; the LQR holds it upright (``theta = pi``), also when the pendulum
is 60 % heavier than the design assumed.

Run: ``python examples/03_user_defined_plant.py``.
"""

import os
from pathlib import Path

import casadi as ca
import numpy as np

from octoolbox import Plant
from octoolbox.controllers import LQR
from octoolbox.plotting import plot_trajectory
from octoolbox.simulation import simulate

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))
x = ca.SX.sym("x", 2)
u = ca.SX.sym("u", 1)
p = ca.SX.sym("p", 4)  # mass, length, damping, gravity
m, l, c, g = p[0], p[1], p[2], p[3]
pendulum = Plant.from_expressions(
    x=x, u=u, p=p,
    xdot=ca.vertcat(x[1], -(g / l) * ca.sin(x[0]) - c * x[1] + u[0] / (m * l**2)),
    param_names=["mass", "length", "damping", "gravity"],
    params={"mass": 0.5, "length": 0.4, "damping": 0.1, "gravity": 9.81},
    state_names=["theta", "omega"], state_units=["rad", "rad/s"],
    input_names=["torque"], input_units=["N m"], u_min=[-3.0], u_max=[3.0], name="pendulum",
)
print(pendulum)
upright = np.array([np.pi, 0.0])
print(pendulum.linearize(upright, [0.0]))

lqr = LQR(pendulum, Q=np.diag([10.0, 1.0]), R=np.eye(1), x_eq=upright, u_eq=np.zeros(1), dt=0.01)
traj = simulate(pendulum, lqr, [np.pi - 0.4, 0.0], steps=300, dt=0.01)
print("angle error after 3 s [rad]:", abs(traj.states[-1, 0] - np.pi).round(8))
heavier = pendulum.with_params(mass=0.8)  # same model, no rebuild
traj_heavy = simulate(heavier, lqr, [np.pi - 0.4, 0.0], steps=300, dt=0.01)
print("with 60 % more mass:", abs(traj_heavy.states[-1, 0] - np.pi).round(6))
plot_trajectory(traj, pendulum, out / "03_user_defined_plant.png", title="LQR on a custom plant")
