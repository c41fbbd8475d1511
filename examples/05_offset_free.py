"""
Offset-free control: integral action and a disturbance estimate
===============================================================

A quadrotor 30 % heavier than the model its controllers were designed on. The
plain LQR and the plain MPC settle below their set point: at a steady state
the extra thrust that carries the extra weight can only come from a height
error. Two standard cures remove the offset:

* :class:`~octoolbox.controllers.LQR` with ``integral_action=C`` augments the
  state with the summed position error ``z_{k+1} = z_k + C (x_k - x_eq)``
  (python-control's ``integral_action``); at a steady state ``z`` is constant,
  so the error is zero.
* :class:`~octoolbox.controllers.MPC` with ``offset_free=True`` estimates a
  constant input disturbance ``d`` from the model's one-step prediction error
  and plans with ``u + d`` acting on the model.

Run: ``python examples/05_offset_free.py`` (writes PNGs to ``out/examples``).
"""

import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from octoolbox import Quadcopter, QuadraticCost
from octoolbox.controllers import ILQG, LQR, MPC, ILQGConfig
from octoolbox.plants.quadcopter import hover_state
from octoolbox.plotting import plot_trajectories
from octoolbox.simulation import simulate

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))
plant = Quadcopter()  # the model: 1 kg
heavy = plant.with_params(mass=1.3)  # the quadrotor that flies: 1.3 kg
dt = 0.02
x_set = hover_state((0.5, -0.3, 1.5))
u_hover = np.full(4, plant.params.hover_thrust)  # m g / 4 of the model

# %%
# Four controllers on the nominal model
# -------------------------------------
# The same weights throughout. The integrators of the LQR sum the three
# position errors (``C`` picks ``x, y, z``), so ``Q`` gains three entries. The
# MPC is iLQG over a 0.4 s horizon; the offset-free one corrects its
# disturbance estimate by half the least-squares input error each step
# (``disturbance_gain=0.5``).
Q = [10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1]
R = 0.1 * np.ones(4)
C = np.eye(3, 12)
cost = QuadraticCost(Q, R, x_ref=x_set, u_ref=u_hover)
planner = ILQG(plant.discretize(dt), cost, 20, ILQGConfig(max_iterations=1))
controllers = {
    "LQR": LQR(plant, Q, R, x_set, u_hover, dt),
    "LQR + integral action": LQR(plant, [*Q, 1, 1, 1], R, x_set, u_hover, dt, integral_action=C),
    "MPC": MPC(planner),
    "offset-free MPC": MPC(planner, offset_free=True, disturbance_gain=0.5),
}

# %%
# Ten seconds on the heavier quadrotor
# ------------------------------------
# Each starts 30 cm below its set point and flies 10 s.
x0 = x_set.copy()
x0[2] -= 0.3
runs = {}
for label, controller in controllers.items():
    controller.reset()
    runs[label] = simulate(heavy, controller, x0, steps=int(10 / dt), dt=dt)
    error = np.linalg.norm(runs[label].states[-1, :3] - x_set[:3])
    print(f"{label:>22}: final position error {error:.2e} m")
d = controllers["offset-free MPC"].disturbance
print("estimated input disturbance [N per rotor]:", np.round(d, 4),
      f"(the missing thrust -0.3 m g / 4 = {-0.3 * plant.params.hover_thrust:.4f})")

# %%
# Positions, thrusts and the disturbance estimate
# -----------------------------------------------
# :func:`~octoolbox.plotting.plot_trajectories` overlays the four runs, one
# panel per signal and one line per controller: the height against the set
# point (dashed) and the thrust of rotor 1 (the four are equal here, as ``x``
# and ``y`` stay on their set points). The plain controllers settle about
# 16 and 23 cm low; the LQR's integrators also sum the initial 30 cm error, so
# it overshoots (a smaller integral weight trades speed for overshoot). The
# second figure shows the offset-free MPC's estimate of the input disturbance
# converging to the thrust the model lacks.
out.mkdir(parents=True, exist_ok=True)
plot_trajectories(runs, heavy, out / "05_offset_free.png", states=("z",), inputs=("f1",),
                  reference_states=x_set, title="1.3 kg on a 1 kg model")
fig, ax_d = plt.subplots(figsize=(6, 4))
estimates = np.array(controllers["offset-free MPC"].disturbances)
ax_d.plot(runs["offset-free MPC"].times[:-1], estimates[:, 0], label="estimate d (each rotor)")
ax_d.axhline(-0.3 * plant.params.hover_thrust, color="k", lw=0.8, ls="--",
             label="-0.3 m g / 4")
ax_d.set(xlabel="time [s]", ylabel="input disturbance [N]", title="offset-free MPC")
ax_d.legend(fontsize="small")
ax_d.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(out / "05_offset_free_disturbance.png", dpi=110)
