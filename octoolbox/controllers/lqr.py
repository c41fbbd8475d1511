"""Linear-quadratic regulator about an equilibrium of a plant.

The plant is linearized at ``(x_eq, u_eq)`` (exact CasADi Jacobians) and the
infinite-horizon problem ::

    minimize  sum_k (x_k - x_eq)' Q (x_k - x_eq) + (u_k - u_eq)' R (u_k - u_eq)

is solved for the sampled model (``dt`` given: ``control.dlqr`` on the RK4
map) or for the continuous one (``dt=None``: ``control.lqr``). The control
law is ``u = clip(u_eq - K (x - x_eq), u_min, u_max)``; entries of
``x - x_eq`` listed in ``angle_states`` are wrapped to ``[-pi, pi)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from octoolbox.costs import square_matrix
from octoolbox.errors import as_vector, check_positive
from octoolbox.metrics import wrap_angle
from octoolbox.plant import Plant


class LQR:
    """State-feedback LQR about ``(x_eq, u_eq)`` (Controller protocol).

    Parameters
    ----------
    plant : Plant
        The plant to stabilize (its nominal parameters are used).
    Q : array_like, shape (nx, nx) or (nx,)
        State weight (a diagonal when one-dimensional), positive semidefinite.
    R : array_like, shape (nu, nu) or (nu,)
        Input weight, positive definite.
    x_eq : array_like, shape (nx,)
        Equilibrium state.
    u_eq : array_like, shape (nu,)
        Equilibrium input (e.g. the hover thrust).
    dt : float, optional
        Sampling interval [s]: discrete LQR of the ``method`` map. ``None``:
        continuous LQR.
    method : str
        Integration rule of the sampled model (``"rk4"`` or ``"euler"``).
    angle_states : sequence of int
        Indices of states whose error is wrapped to ``[-pi, pi)``.

    Attributes
    ----------
    K : ndarray, shape (nu, nx)
        Feedback gain.
    P : ndarray, shape (nx, nx)
        Solution of the algebraic Riccati equation.
    closed_loop_poles : ndarray, shape (nx,)
        Eigenvalues of ``A - B K`` (inside the unit circle when discrete, in
        the left half-plane when continuous, for a stabilizing design).
    system : control.StateSpace
        The linearization used.
    """

    def __init__(
        self,
        plant: Plant,
        Q: Any,
        R: Any,
        x_eq: Any,
        u_eq: Any,
        dt: float | None = None,
        method: str = "rk4",
        angle_states: Sequence[int] = (),
    ) -> None:
        import control

        if not isinstance(plant, Plant):
            raise TypeError(f"plant must be a Plant; got {type(plant).__name__}")
        self.plant = plant
        self.x_eq = as_vector(x_eq, "x_eq", plant.nx)
        self.u_eq = as_vector(u_eq, "u_eq", plant.nu)
        Q = square_matrix(Q, "Q")
        R = square_matrix(R, "R")
        if Q.shape != (plant.nx, plant.nx) or R.shape != (plant.nu, plant.nu):
            raise ValueError(
                f"Q must be ({plant.nx}, {plant.nx}) and R ({plant.nu}, {plant.nu}); got "
                f"{Q.shape} and {R.shape}"
            )
        self.dt = None if dt is None else check_positive(dt, "dt")
        angles = np.asarray(angle_states, dtype=int).reshape(-1)
        if np.any((angles < 0) | (angles >= plant.nx)):
            raise ValueError(f"angle_states must be indices in [0, {plant.nx}); got {angle_states}")
        self.angle_states = angles
        self.system = plant.linearize(self.x_eq, self.u_eq, dt=self.dt, method=method)
        solve = control.lqr if self.dt is None else control.dlqr
        K, P, poles = solve(self.system.A, self.system.B, Q, R)
        self.K = np.asarray(K, float).reshape(plant.nu, plant.nx)
        self.P = np.asarray(P, float)
        self.closed_loop_poles = np.asarray(poles).reshape(-1)

    @property
    def stable(self) -> bool:
        """Closed-loop poles inside the unit circle (discrete) / left half-plane."""
        if self.dt is None:
            return bool(np.all(self.closed_loop_poles.real < 0))
        return bool(np.all(np.abs(self.closed_loop_poles) < 1))

    def reset(self, seed: int | None = None) -> None:
        """LQR is stateless; present for the Controller protocol."""

    def __call__(self, x: Any, t: float = 0.0) -> np.ndarray:
        """Control ``u (nu,)`` at state ``x (nx,)`` (time ``t`` [s] is unused)."""
        error = self.plant.check_state(x) - self.x_eq
        if self.angle_states.size:
            error[self.angle_states] = wrap_angle(error[self.angle_states])
        return self.plant.clip_input(self.u_eq - self.K @ error)

    def __repr__(self) -> str:
        kind = "continuous" if self.dt is None else f"dt={self.dt}"
        return f"LQR({self.plant.name!r}, {kind}, stable={self.stable})"


__all__ = ["LQR"]
