"""Cart-pole with viscous cart friction (the paper's swing-up plant).

State ``x = [x, theta, xdot, thetadot]`` in ``[m, rad, m/s, rad/s]``;
``theta = 0`` is upright, ``theta = pi`` hangs down, positive ``theta`` tilts
the pole towards ``+x``. Input ``u`` [N] is the horizontal force on the cart,
bounded to ``[-20, 20]``. The pole is massless with a point mass ``m`` at its
tip, a distance ``l`` from the pivot. The cart runs on an unbounded track (no
:attr:`Plant.state_bound <octoolbox.Plant.state_bound>`): stopping runs of a far-away
cart would change which states imitation learning collects, and such runs fail the
protocol's metric anyway.

With ``s = sin(theta)``, ``c = cos(theta)`` the Lagrangian
``L = (M + m) xdot^2 / 2 + m l c xdot thetadot + m l^2 thetadot^2 / 2 - m g l c``
and the generalized force ``u - b xdot`` on the cart give::

    xddot     = (u - b xdot + m l thetadot^2 s - m g s c) / (M + m s^2)
    thetaddot = (g s - c xddot) / l

Without friction and force the energy
``E = (M + m) xdot^2 / 2 + m l c xdot thetadot + m l^2 thetadot^2 / 2 + m g l c``
is conserved.
"""

from __future__ import annotations

import dataclasses

import casadi as ca

from octoolbox.model.params import PlantParams
from octoolbox.model.plant import Plant

FORCE_LIMIT = 20.0  # N


@dataclasses.dataclass(frozen=True)
class CartPoleParams(PlantParams):
    """Cart-pole parameters (SI units); the defaults are the protocol's nominal values.

    Parameters
    ----------
    cart_mass : float, default 1.0
        Cart mass ``M`` [kg], > 0.
    pole_mass : float, default 0.1
        Point mass ``m`` at the pole tip [kg], > 0 (the pole itself is massless).
    pole_length : float, default 0.5
        Pivot-to-tip length ``l`` [m], > 0.
    friction : float, default 0.1
        Viscous cart friction ``b`` [N s/m], >= 0.
    gravity : float, default 9.81
        Gravitational acceleration ``g`` [m/s^2], > 0.

    Raises
    ------
    ValueError
        A value that is not a finite number in its range, named in the message.
    """

    cart_mass: float = 1.0
    """Cart mass ``M`` [kg], > 0."""
    pole_mass: float = 0.1
    """Point mass ``m`` at the pole tip [kg], > 0."""
    pole_length: float = 0.5
    """Pivot-to-tip length ``l`` [m], > 0."""
    friction: float = 0.1
    """Viscous cart friction ``b`` [N s/m], >= 0."""
    gravity: float = 9.81
    """Gravitational acceleration ``g`` [m/s^2], > 0."""

    positive = ("cart_mass", "pole_mass", "pole_length", "gravity")
    nonnegative = ("friction",)


def cartpole_dynamics(x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
    """``xdot (4,)`` of the cart-pole; ``p = [M, m, l, b, g]``."""
    M, m, l, b, g = (p[i] for i in range(5))
    theta, xd, thd = x[1], x[2], x[3]
    s, c = ca.sin(theta), ca.cos(theta)
    xdd = (u[0] - b * xd + m * l * thd**2 * s - m * g * s * c) / (M + m * s**2)
    thdd = (g * s - c * xdd) / l
    return ca.vertcat(xd, thd, xdd, thdd)


def cartpole_energy(x, params: CartPoleParams):
    """Mechanical energy [J] of state(s) ``x (..., 4)`` (numpy), for conservation checks."""
    import numpy as np

    x = np.asarray(x, float)
    M, m, l, g = params.cart_mass, params.pole_mass, params.pole_length, params.gravity
    th, xd, thd = x[..., 1], x[..., 2], x[..., 3]
    return (
        0.5 * (M + m) * xd**2
        + m * l * np.cos(th) * xd * thd
        + 0.5 * m * l**2 * thd**2
        + m * g * l * np.cos(th)
    )


def CartPole(params: CartPoleParams | None = None, **changes: float) -> Plant:
    """The protocol's cart-pole; keyword arguments override nominal parameters.

    Parameters
    ----------
    params : CartPoleParams, optional
        All five parameters at once; default the nominal :class:`CartPoleParams`.
    cart_mass : float, default 1.0
        Cart mass ``M`` [kg], > 0.
    pole_mass : float, default 0.1
        Point mass ``m`` at the pole tip [kg], > 0.
    pole_length : float, default 0.5
        Pivot-to-tip length ``l`` [m], > 0.
    friction : float, default 0.1
        Viscous cart friction ``b`` [N s/m], >= 0.
    gravity : float, default 9.81
        Gravitational acceleration ``g`` [m/s^2], > 0.

    Returns
    -------
    Plant
        State ``[x, theta, xdot, thetadot]`` in ``[m, rad, m/s, rad/s]``, input the cart
        force [N] in ``[-20, 20]``; the parameters stay symbolic
        (:meth:`~octoolbox.Plant.with_params` changes them without a rebuild).

    Examples
    --------
    >>> from octoolbox import CartPole
    >>> CartPole(pole_length=0.7).params.pole_length
    0.7
    """
    params = (params or CartPoleParams()).replace(**changes)
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 5)
    return Plant.from_expressions(
        x=x,
        u=u,
        p=p,
        xdot=cartpole_dynamics(x, u, p),
        params=params,
        state_names=("x", "theta", "xdot", "thetadot"),
        state_units=("m", "rad", "m/s", "rad/s"),
        input_names=("force",),
        input_units=("N",),
        u_min=[-FORCE_LIMIT],
        u_max=[FORCE_LIMIT],
        name="cartpole",
        periodic_states=(1,),
    )
