"""Two plants of a user's, written for the tests (``octool --module user_plants ...``).

Neither is one of the paper's and nothing in ``learn`` was tuned for them:

- ``pendulum/upright``: a damped pendulum whose motor gives at most 2 N m, less than the
  4.9 N m gravity's torque at the horizontal (``m g l`` for 1 kg at 0.5 m), brought to
  the upright from anywhere within 1.2 rad of it: from the wider starts it must swing.
- ``arm/reach``: a planar two-link arm in the vertical plane (point masses at the link
  ends, gravity, joint friction, torques of at most 6 and 3 N m) moving its tip from
  random configurations to a point, whose joint angles come from the inverse kinematics.

The metric is :func:`octoolbox.protocol.tasks.regulation_task`'s: the mean squared state error over
the episode; success is the tight threshold each task sets (the angles wrapped).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from octoolbox import Plant
from octoolbox.model.costs import QuadraticCost
from octoolbox.plants import register_plant
from octoolbox.protocol.tasks import register_task, regulation_task


def Pendulum(**changes) -> Plant:
    """``theta'' = (u - c theta' - m g l sin theta) / (m l^2)``, theta = 0 hanging."""
    m, length, c, g = (ca.SX.sym(n) for n in ("mass", "length", "damping", "gravity"))
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    acc = (u[0] - c * x[1] - m * g * length * ca.sin(x[0])) / (m * length**2)
    params = {"mass": 1.0, "length": 0.5, "damping": 0.05, "gravity": 9.81, **changes}
    return Plant.from_expressions(
        x=x, u=u, p=ca.vertcat(m, length, c, g), xdot=ca.vertcat(x[1], acc), params=params,
        positive=["mass", "length", "gravity"], bounds={"damping": (0.0, 10.0)}, name="pendulum",
        state_names=["theta", "omega"], state_units=["rad", "rad/s"],
        input_names=["torque"], input_units=["N m"], u_min=[-4.0], u_max=[4.0],
        periodic_states=[0])


def Arm(**changes) -> Plant:
    """Two links of lengths ``l1, l2`` with point masses ``m1, m2`` at their ends, joint
    angles from the downward vertical, viscous joint friction ``c``."""
    m1, m2, l1, l2, c, g = (ca.SX.sym(n) for n in ("m1", "m2", "l1", "l2", "friction",
                                                    "gravity"))
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    q1, q2, w1, w2 = x[0], x[1], x[2], x[3]
    M = ca.vertcat(
        ca.horzcat((m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * ca.cos(q2),
                   m2 * l2**2 + m2 * l1 * l2 * ca.cos(q2)),
        ca.horzcat(m2 * l2**2 + m2 * l1 * l2 * ca.cos(q2), m2 * l2**2))
    h = m2 * l1 * l2 * ca.sin(q2)
    coriolis = ca.vertcat(-h * (2 * w1 * w2 + w2**2), h * w1**2)
    gravity = ca.vertcat((m1 + m2) * g * l1 * ca.sin(q1) + m2 * g * l2 * ca.sin(q1 + q2),
                         m2 * g * l2 * ca.sin(q1 + q2))
    acc = ca.solve(M, u - coriolis - gravity - c * x[2:])
    params = {"m1": 1.0, "m2": 0.5, "l1": 0.5, "l2": 0.4, "friction": 0.1, "gravity": 9.81,
              **changes}
    return Plant.from_expressions(
        x=x, u=u, p=ca.vertcat(m1, m2, l1, l2, c, g), xdot=ca.vertcat(x[2:], acc),
        params=params, positive=["m1", "m2", "l1", "l2", "gravity"],
        bounds={"friction": (0.0, 10.0)}, name="arm",
        state_names=["q1", "q2", "w1", "w2"], state_units=["rad", "rad", "rad/s", "rad/s"],
        input_names=["tau1", "tau2"], input_units=["N m", "N m"],
        u_min=[-6.0, -3.0], u_max=[6.0, 3.0])


def tip(q: np.ndarray, l1: float = 0.5, l2: float = 0.4) -> np.ndarray:
    """The arm's tip ``(..., 2)`` [m] (x right, y up) at joint angles ``q (..., 2)``."""
    q = np.asarray(q, float)
    return np.stack([l1 * np.sin(q[..., 0]) + l2 * np.sin(q[..., 0] + q[..., 1]),
                     -l1 * np.cos(q[..., 0]) - l2 * np.cos(q[..., 0] + q[..., 1])], axis=-1)


def reach_angles(point, l1: float = 0.5, l2: float = 0.4) -> np.ndarray:
    """Joint angles ``(2,)`` putting the tip at ``point`` (the elbow-right solution)."""
    px, py = point
    c2 = (px**2 + py**2 - l1**2 - l2**2) / (2 * l1 * l2)
    q2 = np.arccos(np.clip(c2, -1.0, 1.0))
    q1 = np.arctan2(px, -py) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.array([q1, q2])


REACH_POINT = (0.45, -0.3)  # [m], below and to the right of the shoulder


def pendulum_upright(plant: Plant):
    goal = np.array([np.pi, 0.0])
    cost = QuadraticCost(Q=[10.0, 0.5], R=[0.05], x_ref=goal, u_ref=[0.0])
    return regulation_task(plant, cost, dt=0.05, steps=80, x0=goal, x_goal=goal,
                           x0_spread=[0.8, 0.3], threshold=1.0, name="upright")


def arm_reach(plant: Plant):
    q_goal = reach_angles(REACH_POINT)
    goal = np.r_[q_goal, 0.0, 0.0]
    p = plant.params
    hold = np.array([(p.m1 + p.m2) * p.gravity * p.l1 * np.sin(q_goal[0])
                     + p.m2 * p.gravity * p.l2 * np.sin(q_goal.sum()),
                     p.m2 * p.gravity * p.l2 * np.sin(q_goal.sum())])
    cost = QuadraticCost(Q=[20.0, 20.0, 0.5, 0.5], R=[0.02, 0.02], x_ref=goal, u_ref=hold)
    return regulation_task(plant, cost, dt=0.05, steps=60, x0=goal, x_goal=goal,
                           x0_spread=[0.5, 0.5, 0.0, 0.0], threshold=0.5, name="reach")


register_plant("pendulum", Pendulum)
register_plant("arm", Arm)
register_task("pendulum", "upright", pendulum_upright)
register_task("arm", "reach", arm_reach)
