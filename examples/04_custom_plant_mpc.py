"""
Coursework: a planar quadrotor from LQR to MPC and MPPI
=======================================================

A student's own plant, written in a few lines of CasADi, taken through the
whole toolbox: linearize it, design an LQR, state the task as a
:func:`~octoolbox.model.costs.QuadraticCost`, control it with iLQG in a receding
horizon (:class:`~octoolbox.controllers.MPC`), then with the sampling
controller MPPI, and finally fly all three against a plant heavier than their
model. The figures compare the controllers side by side.

Run: ``python examples/04_custom_plant_mpc.py`` (writes PNGs to ``out/examples``).
"""

import importlib.util
import os
from pathlib import Path

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from octoolbox import Plant, QuadraticCost
from octoolbox.controllers import ILQG, LQR, MPC
from octoolbox.simulation import simulate

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))

# %%
# The plant
# ---------
# A quadrotor in the vertical ``y``-``z`` plane: position ``(y, z)``, roll
# angle ``phi`` (counter-clockwise), their rates, and two rotor thrusts
# ``f1`` (left) and ``f2`` (right) along the body axis::
#
#     m y''   = -(f1 + f2) sin(phi)
#     m z''   =  (f1 + f2) cos(phi) - m g
#     I phi'' =  a (f2 - f1)
#
# The physical parameters are a symbolic input ``p``, so a heavier copy of the
# plant later needs no rebuild; ``positive`` names those that must stay above
# zero. Each rotor pushes between 0 N and twice the hover thrust.
x = ca.SX.sym("x", 6)
u = ca.SX.sym("u", 2)
p = ca.SX.sym("p", 4)
mass, arm, inertia, gravity = p[0], p[1], p[2], p[3]
thrust = u[0] + u[1]
xdot = ca.vertcat(
    x[3],
    x[4],
    x[5],
    -thrust * ca.sin(x[2]) / mass,
    thrust * ca.cos(x[2]) / mass - gravity,
    arm * (u[1] - u[0]) / inertia,
)
hover_thrust = 0.5 * 1.0 * 9.81  # per rotor at the nominal mass [N]
quad2d = Plant.from_expressions(
    x=x, u=u, p=p, xdot=xdot,
    param_names=["mass", "arm", "inertia", "gravity"],
    params={"mass": 1.0, "arm": 0.2, "inertia": 0.01, "gravity": 9.81},
    state_names=["y", "z", "phi", "vy", "vz", "omega"],
    state_units=["m", "m", "rad", "m/s", "m/s", "rad/s"],
    input_names=["f1", "f2"], input_units=["N", "N"],
    u_min=[0.0, 0.0], u_max=[2 * hover_thrust, 2 * hover_thrust], name="quad2d",
    positive=["mass", "arm", "inertia", "gravity"],
)
print(quad2d)
# ``positive`` is checked here and by every ``with_params``:
try:
    quad2d.with_params(mass=-1.0)
except ValueError as error:
    print("ValueError:", error)

# %%
# Linearize at hover
# ------------------
# Hover one metre up: every state zero except the height, each rotor carrying
# half the weight. :meth:`~octoolbox.model.plant.Plant.linearize` returns a
# ``control.StateSpace`` of the sampled (RK4) map with exact CasADi Jacobians,
# ready for python-control.
dt = 0.02
x_target = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
u_hover = np.full(2, hover_thrust)
# An equilibrium: every derivative is zero there.
print("xdot at hover:", quad2d.dynamics(x_target, u_hover))
sys = quad2d.linearize(x_target, u_hover, dt=dt)
# All open-loop poles at 1: at hover the plant is a chain of integrators.
print("open-loop poles:", np.round(np.linalg.eigvals(sys.A), 4))

# %%
# LQR
# ---
# Weights on position (height most) and attitude errors and on the thrust
# deviation; the gain comes from ``control.dlqr`` on the linearization above.
Q = np.diag([10.0, 100.0, 1.0, 1.0, 1.0, 0.1])
R = np.diag([1.0, 1.0])
lqr = LQR(quad2d, Q=Q, R=R, x_eq=x_target, u_eq=u_hover, dt=dt, angle_states=[2])
print("LQR gain K:\n", np.round(lqr.K, 3))
print("largest closed-loop pole magnitude:",
      np.abs(lqr.closed_loop_poles).max().round(4))

# %%
# The task as a cost
# ------------------
# The same weights as a :func:`~octoolbox.model.costs.QuadraticCost`: the running
# cost penalizes the distance to ``(x_target, u_hover)``, the terminal cost
# (ten times heavier here) the state at the end of the horizon. Its reference
# input ``u_hover`` is also iLQG's initial guess.
cost = QuadraticCost(Q=Q, R=R, Qf=10 * Q, x_ref=x_target, u_ref=u_hover)

# %%
# iLQG in a receding horizon
# --------------------------
# :class:`~octoolbox.controllers.ILQG` plans over ``H`` steps of the nominal
# discrete model; :class:`~octoolbox.controllers.MPC` applies the first
# control of every plan and warm-starts the next solve with the plan shifted
# by one step. The start is a metre to the left and half a metre low, tilted.
horizon = 30
model = quad2d.discretize(dt)
ilqg_mpc = MPC(ILQG(model, cost, horizon))
x0 = np.array([-1.0, 0.5, 0.3, 0.0, 0.0, 0.0])
steps = 150  # 3 s

controllers = {"LQR": lqr, "iLQG-MPC": ilqg_mpc}

# %%
# MPPI
# ----
# MPPI samples ``K`` perturbed control sequences around its warm start, rolls
# them out through the model (lowered to batched numpy code) and averages
# them, weighted by ``exp(-cost / lambda)``. The sampling noise ``Sigma``
# implies a control cost ``R = lambda Sigma^-1`` on top of the task's (see
# :class:`~octoolbox.controllers.mppi.MPPI`), so ``lambda`` is kept small next to
# the task's weights. It is warm-started at hover thrust. MPPI needs torch
# (``pip install 'octoolbox[learn]'``); without it this part is left out.
if importlib.util.find_spec("torch") is not None:
    from octoolbox.controllers.mppi import MPPI, MPPIConfig

    config = MPPIConfig(
        samples=400, temperature=0.05, noise_std=0.5, zero_noise_samples=1
    )
    mppi = MPPI(model, cost, horizon, config, seed=0)
    controllers["MPPI-MPC"] = MPC(mppi, U_init=np.tile(u_hover, (horizon, 1)))
else:
    print("torch is not installed: MPPI skipped (pip install 'octoolbox[learn]')")

# %%
# Nominal and perturbed plant
# ---------------------------
# Each controller flies the nominal plant and one 30 % heavier than its model
# (``with_params`` changes the numbers only, nothing is rebuilt). Neither LQR
# nor the MPCs know about the extra mass: without integral action they settle
# a little below the target, where the extra thrust that their height error
# demands carries the extra weight.
plants = {"nominal": quad2d, "mass +30 %": quad2d.with_params(mass=1.3)}
results = {}
for case, true_plant in plants.items():
    for label, controller in controllers.items():
        controller.reset(seed=0)
        traj = simulate(true_plant, controller, x0, steps=steps, dt=dt)
        results[label, case] = traj
        error = np.linalg.norm(traj.states[-1, :2] - x_target[:2])
        solve_ms = 1e3 * np.mean(traj.solve_time)
        print(f"{case:>11} {label:>9}: final position error {error:.3f} m,"
              f" mean solve {solve_ms:.2f} ms")

# %%
# Side by side
# ------------
# Paths in the plane, then height and roll against time, for the nominal plant
# (left) and the heavier one (right).
fig, axes = plt.subplots(3, 2, figsize=(10, 9), sharex="row",
                         sharey="row")
for col, case in enumerate(plants):
    for label in controllers:
        traj = results[label, case]
        axes[0, col].plot(traj.states[:, 0], traj.states[:, 1],
                          label=label)
        axes[1, col].plot(traj.times, traj.states[:, 1], label=label)
        axes[2, col].plot(traj.times, traj.states[:, 2], label=label)
    axes[0, col].plot(*x_target[:2], "k*", ms=12, label="target")
    axes[0, col].plot(*x0[:2], "ko", ms=5, label="start")
    axes[0, col].set(title=case, xlabel="y [m]")
    axes[1, col].axhline(x_target[1], color="k", lw=0.6, ls=":")
    axes[2, col].set_xlabel("time [s]")
axes[0, 0].set_ylabel("z [m]")
axes[1, 0].set_ylabel("height z [m]")
axes[2, 0].set_ylabel("roll phi [rad]")
axes[0, 0].legend(fontsize="small")
for ax in axes.flat:
    ax.grid(alpha=0.3)
fig.tight_layout()
out.mkdir(parents=True, exist_ok=True)
fig.savefig(out / "04_custom_plant_mpc.png", dpi=110)

# %%
# The controls
# ------------
# Total thrust of each controller on the heavier plant: all three settle on
# its weight; MPPI's sampled plans are visibly noisier than the
# gradient-based ones.
fig, ax = plt.subplots(figsize=(8, 3))
for label in controllers:
    traj = results[label, "mass +30 %"]
    total = traj.inputs.sum(axis=1)
    ax.step(traj.times[:-1], total, where="post", label=label)
ax.axhline(1.3 * 9.81, color="k", lw=0.6, ls=":",
           label="weight of the heavier plant")
ax.set(xlabel="time [s]", ylabel="f1 + f2 [N]", title="mass +30 %")
ax.legend(fontsize="small")
ax.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(out / "04_custom_plant_mpc_thrust.png", dpi=110)
