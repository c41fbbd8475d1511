"""Fixed-step integrators as CasADi Function builders.

Each builder takes the continuous dynamics ``f(x, u, p) -> xdot`` (a CasADi
``Function``) and returns the discrete step ``F(x, u, p) -> x_next`` over one
sampling interval ``dt`` [s], split into ``substeps`` equal sub-intervals with
the input held constant (zero-order hold). The step is built on SX symbols,
so it can be differentiated exactly, mapped over a horizon and lowered to
batched numpy/torch code.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca

from octoolbox.checks import check_choice, check_positive

StepRule = Callable[[ca.Function, ca.SX, ca.SX, ca.SX, float], ca.SX]


def euler_increment(f: ca.Function, x: ca.SX, u: ca.SX, p: ca.SX, h: float) -> ca.SX:
    """Explicit Euler: ``x + h f(x, u, p)``."""
    return x + h * f(x, u, p)


def rk4_increment(f: ca.Function, x: ca.SX, u: ca.SX, p: ca.SX, h: float) -> ca.SX:
    """Classical fourth-order Runge-Kutta step of length ``h``."""
    k1 = f(x, u, p)
    k2 = f(x + h / 2 * k1, u, p)
    k3 = f(x + h / 2 * k2, u, p)
    k4 = f(x + h * k3, u, p)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


METHODS: dict[str, StepRule] = {"euler": euler_increment, "rk4": rk4_increment}


def discrete_step(
    f: ca.Function, dt: float, method: str = "rk4", substeps: int = 1
) -> ca.Function:
    """Build ``F(x, u, p) -> x_next`` integrating ``f`` over ``dt`` seconds.

    Parameters
    ----------
    f : casadi.Function
        Continuous dynamics with inputs ``(x (nx,), u (nu,), p (np,))`` and
        output ``xdot (nx,)``.
    dt : float
        Sampling interval [s], > 0.
    method : {"rk4", "euler"}
        Integration rule applied on each substep.
    substeps : int
        Number of equal substeps, >= 1.

    Returns
    -------
    casadi.Function
        ``F`` with named inputs ``x, u, p`` and output ``x_next``; SX-based.
    """
    dt = check_positive(dt, "dt")
    check_choice(method, "integration method", METHODS)
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1; got {substeps!r}")
    nx, nu, npar = (f.size1_in(i) for i in range(3))
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    p = ca.SX.sym("p", npar)
    h = dt / substeps
    rule = METHODS[method]
    xk = x
    for _ in range(substeps):
        xk = rule(f, xk, u, p, h)
    return ca.Function(
        f"{f.name()}_{method}", [x, u, p], [xk], ["x", "u", "p"], ["x_next"]
    )


def rk4(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """RK4 discretization of ``f``; see :func:`discrete_step`."""
    return discrete_step(f, dt, "rk4", substeps)


def euler(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """Explicit-Euler discretization of ``f``; see :func:`discrete_step`."""
    return discrete_step(f, dt, "euler", substeps)
