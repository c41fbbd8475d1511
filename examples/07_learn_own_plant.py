"""
Train MPC-FNN and PI-Net on your own plant
==========================================

Define a torque-limited pendulum with named symbols, register it with a task, train two
of the paper's policies by imitation of the task's MPC expert (``octoolbox_learn.train``), load
them back as controllers (``octoolbox_learn.load``) and fly them from the task's starts.

The ``smoke`` preset used here checks that the pipeline runs (two DAgger iterations of
eight episodes, at most 20 updates per iteration and, here, one epoch: about 30 s for
both on one core); it does not learn the task, and the policies below fail it. The
``quick`` preset is the one that learns (``octoolbox_learn.train(..., preset="quick")``, or
``octool --module MODULE imitate --plant PLANT --task TASK --policy mpc-fnn``): on two test
plants (a torque-limited pendulum, a two-link arm) its MPC-FNN succeeds in 100 % of 64
baseline trials after 5 to 6 minutes of training, its PI-Net 93.8 % on the arm and 37.5 % on
the pendulum (docs/own-plant.md,
*Learning on a plant of your own*).

Run: ``python examples/07_learn_own_plant.py`` (writes run directories and PNGs to
``out/examples``).
"""

import os
import shutil
from pathlib import Path

import casadi as ca
import numpy as np

import octoolbox_learn
from octoolbox import Plant
from octoolbox.model.costs import QuadraticCost
from octoolbox.plants import register_plant
from octoolbox.plotting import plot_trajectory
from octoolbox.protocol.experts import build_expert
from octoolbox.protocol.tasks import register_task, regulation_task
from octoolbox.simulation import simulate, simulate_batch

out = Path(os.environ.get("OCTOOLBOX_OUT", "out/examples"))
TORQUE = 2.0  # [N m]: less than gravity's 4.9 N m at the horizontal

# %%
# The plant: ``theta'' = (u - c theta' - m g l sin theta) / (m l^2)`` with ``theta = 0``
# hanging. Its parameters are named symbols, so ``with_params(mass=1.3)`` and the
# protocol-style perturbations need no rebuild; the input bounds are the torque limit.


def TorquePendulum(**changes) -> Plant:
    m, length, c, g = (ca.SX.sym(n) for n in ("mass", "length", "damping", "gravity"))
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    acc = (u[0] - c * x[1] - m * g * length * ca.sin(x[0])) / (m * length**2)
    params = {"mass": 1.0, "length": 0.5, "damping": 0.05, "gravity": 9.81, **changes}
    return Plant.from_expressions(
        x=x, u=u, p=ca.vertcat(m, length, c, g), xdot=ca.vertcat(x[1], acc), params=params,
        positive=["mass", "length", "gravity"], bounds={"damping": (0.0, 10.0)},
        name="torque_pendulum", state_names=["theta", "omega"], state_units=["rad", "rad/s"],
        input_names=["torque"], input_units=["N m"], u_min=[-TORQUE], u_max=[TORQUE],
        periodic_states=[0])


# %%
# The task: bring the pendulum upright and hold it there for 80 steps of 0.05 s, from
# starts 0 to 0.6 rad past upright with up to 0.3 rad/s. The torque holds it still at most
# ``asin(2 / 4.9) = 0.42`` rad from upright, so from the farther starts it must fall
# through and swing back. :func:`~octoolbox.protocol.tasks.regulation_task` supplies the sampler,
# the metric (mean squared state error, the angle wrapped) and the success threshold (1.0);
# the expert is the toolbox's iLQG-MPC on the same cost.


def upright(plant: Plant):
    goal = np.array([np.pi, 0.0])
    cost = QuadraticCost(Q=[10.0, 0.5], R=[0.05], x_ref=goal, u_ref=[0.0])
    return regulation_task(plant, cost, dt=0.05, steps=80, x0=goal + [0.3, 0.0],
                           x_goal=goal, x0_spread=[0.3, 0.3], threshold=1.0, name="upright")


register_plant("torque_pendulum", TorquePendulum)
register_task("torque_pendulum", "upright", upright)

# %%
# Train both policies. ``overrides`` takes the same ``SECTION.FIELD`` names as
# ``octool imitate --set`` (here: one epoch for the smoke run, as its PI-Net has);
# each run directory holds ``config.json``, ``metrics.jsonl`` and ``policy.pt``.
runs = {}
for policy in ("mpc-fnn", "pinet"):
    runs[policy] = out / f"07_learn_own_plant-{policy}"
    shutil.rmtree(runs[policy], ignore_errors=True)  # a fresh run (resume=True continues one)
    result = octoolbox_learn.train("torque_pendulum/upright", policy, runs[policy], preset="smoke",
                         overrides={"train.epochs": 1}, progress=False)
    files = sorted(p.name for p in runs[policy].iterdir() if p.suffix in (".json", ".jsonl", ".pt"))
    print(f"{policy}: best DAgger iteration {result.best_iteration}, files {files}")

# %%
# Load each run as a controller and fly it: one episode from the task's nominal start
# (plotted) and 16 of the task's own sampled starts in one batch. The controller is the
# same object for both (it takes one state or a batch).
task = None
for policy, run_dir in runs.items():
    controller = octoolbox_learn.load(run_dir)
    task = controller.task
    traj = simulate(task.plant, controller, task.nominal_x0, steps=task.steps, dt=task.dt)
    controller.reset()
    x0, _ = task.sample_initial_states(16, rng=1)
    batch = simulate_batch(task.plant, controller, x0, steps=task.steps, dt=task.dt)
    costs = np.array([task.metric(states) for states in batch.states])
    print(f"{policy}: nominal cost {task.metric(traj.states):.3f}, largest |torque| "
          f"{np.abs(traj.inputs).max():.3f} N m (limit {TORQUE}), "
          f"success on 16 starts {np.mean([task.success(c) for c in costs]):.2f}")
    plot_trajectory(traj, task.plant, out / f"07_learn_own_plant_{policy}.png",
                    title=f"{policy} (smoke preset) on the torque-limited pendulum")

# %%
# For scale, on the same starts: the expert the policies imitate (the task's iLQG-MPC) and
# no torque at all (the pendulum falls away from upright).
expert = build_expert(task)


def zero_torque(x, t):
    return np.zeros(1)


for label, control in (("expert (iLQG-MPC)", expert), ("zero torque", zero_torque)):
    costs = []
    for x in x0:
        if control is expert:
            expert.reset(0)
        costs.append(task.metric(simulate(task.plant, control, x, steps=task.steps,
                                          dt=task.dt).states))
    print(f"{label}: success on 16 starts {np.mean([task.success(c) for c in costs]):.2f}, "
          f"mean cost {np.mean(costs):.3f}")
