"""Quadcopter in "+" configuration with rotor thrusts as inputs.

State (12): position ``[x, y, z]`` [m] (world frame, z up), ZYX Euler angles
``[roll, pitch, yaw]`` [rad], linear velocity ``[vx, vy, vz]`` [m/s] in the
world frame, body angular rates ``[p, q, r]`` [rad/s]. Inputs: rotor thrusts
``f1..f4`` [N], each in ``[0, 4.905]`` (twice the nominal hover thrust; the
bound stays fixed when the mass is perturbed). Rotor 1 sits at ``+l`` on the
body x axis, rotor 2 at ``+l`` on y, rotor 3 at ``-l`` on x, rotor 4 at ``-l``
on y. The domain (:attr:`Plant.state_bound <octoolbox.Plant.state_bound>`) is
``|x|, |y|, |z| <= 100`` m and ``|vx|, |vy|, |vz| <= 100`` m/s: a simulation that
leaves it (a fall, a fly-away) is stopped as diverged.

Equations, with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (body to world),
``F = f1 + f2 + f3 + f4``, ``J = diag(inertia) (l / 0.25)^2``::

    d/dt position = v
    d/dt [roll, pitch, yaw] = W(roll, pitch) [p, q, r]
    m d/dt v = R [0, 0, F] - [0, 0, m g]
    J d/dt [p, q, r] = tau - omega x (J omega)
    tau = [l (f2 - f4), l (f3 - f1), k (f1 - f2 + f3 - f4)]

with ``W = [[1, sin(roll) tan(pitch), cos(roll) tan(pitch)], [0, cos(roll),
-sin(roll)], [0, sin(roll)/cos(pitch), cos(roll)/cos(pitch)]]``. Positive yaw
torque (counter-clockwise seen from above) comes from ``f1 + f3 > f2 + f4``.
The inertia scales with the square of the arm length because the rotor masses
at the arm tips dominate it.
"""

from __future__ import annotations

import dataclasses

import casadi as ca

from octoolbox.model.params import PlantParams
from octoolbox.model.plant import Plant

NOMINAL_ARM = 0.25  # m, the arm length at which `inertia` is given
THRUST_LIMIT = 4.905  # N per rotor, twice the nominal hover thrust
POSITION_RANGE = 100.0  # m, the domain |x|, |y|, |z| <= 100 m (the curves lie within 3 m)
SPEED_RANGE = 100.0  # m/s, the domain |vx|, |vy|, |vz| <= 100 m/s


@dataclasses.dataclass(frozen=True)
class QuadcopterParams(PlantParams):
    """Quadcopter parameters (SI units); the defaults are the protocol's nominal values.

    Parameters
    ----------
    mass : float, default 1.0
        Total mass ``m`` [kg], > 0.
    arm_length : float, default 0.25
        Centre-to-rotor distance ``l`` [m], > 0.
    inertia : tuple of 3 float, default (0.0082, 0.0082, 0.0164)
        Principal moments of inertia ``diag(Jx, Jy, Jz)`` [kg m^2] at the nominal arm
        length 0.25 m, each > 0; the plant scales them by ``(l / 0.25)^2``.
    yaw_coefficient : float, default 0.01
        Rotor drag-torque coefficient ``k`` [m]: yaw torque = ``k (f1 - f2 + f3 - f4)``.
    gravity : float, default 9.81
        Gravitational acceleration ``g`` [m/s^2], > 0.

    Raises
    ------
    ValueError
        A value that is not a finite number in its range, named in the message.
    """

    mass: float = 1.0
    """Total mass ``m`` [kg], > 0."""
    arm_length: float = 0.25
    """Centre-to-rotor distance ``l`` [m], > 0."""
    inertia: tuple[float, float, float] = (0.0082, 0.0082, 0.0164)
    """Principal moments of inertia [kg m^2] at the nominal arm length 0.25 m, > 0."""
    yaw_coefficient: float = 0.01
    """Rotor drag-torque coefficient ``k`` [m]: yaw torque = k (f1 - f2 + f3 - f4)."""
    gravity: float = 9.81
    """Gravitational acceleration ``g`` [m/s^2], > 0."""

    positive = ("mass", "arm_length", "inertia", "gravity")

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.inertia) != 3:
            raise ValueError(f"parameter 'inertia' must have 3 entries; got {self.inertia}")

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust [N] that balances gravity: ``m g / 4``."""
        return self.mass * self.gravity / 4


def rotation_zyx(roll, pitch, yaw):
    """Body-to-world rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` as a CasADi 3x3."""
    cr, sr = ca.cos(roll), ca.sin(roll)
    cp, sp = ca.cos(pitch), ca.sin(pitch)
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    return ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr),
    )


def quadcopter_dynamics(x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    """``xdot (12,)``; ``p = [m, l, Jxx, Jyy, Jzz, k, g]`` (J at the nominal arm)."""
    m, l, k, g = p[0], p[1], p[5], p[6]
    scale = (l / NOMINAL_ARM) ** 2
    J = ca.vertcat(p[2], p[3], p[4]) * scale
    roll, pitch, yaw = x[3], x[4], x[5]
    v = x[6:9]
    w = x[9:12]
    f1, f2, f3, f4 = u[0], u[1], u[2], u[3]
    thrust = f1 + f2 + f3 + f4
    R = rotation_zyx(roll, pitch, yaw)
    acc = R @ ca.vertcat(0, 0, thrust) / m - ca.vertcat(0, 0, g)
    sr, cr = ca.sin(roll), ca.cos(roll)
    tp, cp = ca.tan(pitch), ca.cos(pitch)
    euler_rates = ca.vertcat(
        w[0] + sr * tp * w[1] + cr * tp * w[2],
        cr * w[1] - sr * w[2],
        (sr * w[1] + cr * w[2]) / cp,
    )
    tau = ca.vertcat(l * (f2 - f4), l * (f3 - f1), k * (f1 - f2 + f3 - f4))
    Jw = J * w
    wdot = (tau - ca.cross(w, Jw)) / J
    return ca.vertcat(v, euler_rates, acc, wdot)


def Quadcopter(params: QuadcopterParams | None = None, **changes) -> Plant:
    """The protocol's quadcopter; keyword arguments override nominal parameters.

    Parameters
    ----------
    params : QuadcopterParams, optional
        All parameters at once; default the nominal :class:`QuadcopterParams`.
    mass : float, default 1.0
        Total mass ``m`` [kg], > 0.
    arm_length : float, default 0.25
        Centre-to-rotor distance ``l`` [m], > 0.
    inertia : tuple of 3 float, default (0.0082, 0.0082, 0.0164)
        Principal moments of inertia [kg m^2] at the nominal arm length 0.25 m, each > 0;
        scaled by ``(l / 0.25)^2`` when the arm length changes (the rotors at the arm tips
        dominate the inertia).
    yaw_coefficient : float, default 0.01
        Rotor drag-torque coefficient ``k`` [m]: yaw torque = ``k (f1 - f2 + f3 - f4)``.
    gravity : float, default 9.81
        Gravitational acceleration ``g`` [m/s^2], > 0.

    Returns
    -------
    Plant
        12 states (position [m], ZYX Euler angles [rad], world-frame velocity [m/s], body
        rates [rad/s]) and 4 rotor thrusts [N] in ``[0, 4.905]``; the parameters stay
        symbolic (:meth:`~octoolbox.Plant.with_params` changes them without a rebuild).

    Examples
    --------
    >>> from octoolbox import Quadcopter
    >>> Quadcopter(mass=1.3).params.mass
    1.3
    """
    params = (params or QuadcopterParams()).replace(**changes)
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 4)
    p = ca.SX.sym("p", 7)
    return Plant.from_expressions(
        x=x,
        u=u,
        p=p,
        xdot=quadcopter_dynamics(x, u, p),
        params=params,
        state_names=("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "p", "q", "r"),
        state_units=("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3,
        input_names=("f1", "f2", "f3", "f4"),
        input_units=("N",) * 4,
        u_min=[0.0] * 4,
        u_max=[THRUST_LIMIT] * 4,
        name="quadcopter",
        state_bound=[POSITION_RANGE] * 3 + [float("inf")] * 3 + [SPEED_RANGE] * 3
        + [float("inf")] * 3,
    )


def hover_state(position=(0.0, 0.0, 1.0)):
    """State ``(12,)`` at rest, level, at ``position`` [m]."""
    import numpy as np

    x = np.zeros(12)
    x[:3] = position
    return x
