"""Linear-quadratic regulator about an equilibrium of a plant.

The plant is linearized at ``(x_eq, u_eq)`` (exact CasADi Jacobians) and the
infinite-horizon problem ::

    minimize  sum_k (x_k - x_eq)' Q (x_k - x_eq) + (u_k - u_eq)' R (u_k - u_eq)

is solved for the sampled model (``dt`` given: ``control.dlqr`` on the RK4
map) or for the continuous one (``dt=None``: ``control.lqr``). The control
law is ``u = clip(u_eq - K (x - x_eq), u_min, u_max)``; entries of
``x - x_eq`` listed in ``angle_states`` are wrapped to ``[-pi, pi)``.

Before solving, the problem is checked, each with a message that says what to
change: ``(x_eq, u_eq)`` must be an equilibrium of the continuous plant
(``max_i |f_i(x_eq, u_eq)| <= equilibrium_tol``; the message gives the input
that would hold ``x_eq`` still, e.g. the hover thrust ``m g / 4`` per rotor of
a quadrotor), the linearization must be stabilizable (PBH test: ``[A - s I, B]``
has full rank at every eigenvalue ``s`` of ``A`` that is not stable), ``Q``
must be positive semidefinite and ``R`` positive definite.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from octoolbox.costs import weight_matrix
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
        State weight (a diagonal when one-dimensional), symmetric positive semidefinite.
    R : array_like, shape (nu, nu) or (nu,)
        Input weight, symmetric positive definite.
    x_eq : array_like, shape (nx,)
        Equilibrium state.
    u_eq : array_like, shape (nu,)
        Equilibrium input (e.g. the hover thrust): ``f(x_eq, u_eq) = 0``.
    dt : float, optional
        Sampling interval [s]: discrete LQR of the ``method`` map. ``None``:
        continuous LQR.
    method : str
        Integration rule of the sampled model (``"rk4"`` or ``"euler"``).
    angle_states : sequence of int
        Indices of states whose error is wrapped to ``[-pi, pi)``.
    equilibrium_tol : float
        Largest accepted ``|xdot_i|`` [state units / s] of the continuous plant at
        ``(x_eq, u_eq)`` (default 1e-6).

    Raises
    ------
    ValueError
        Shapes; ``Q`` not positive semidefinite or ``R`` not positive definite
        (naming the smallest eigenvalue); ``(x_eq, u_eq)`` not an equilibrium
        (with ``xdot`` and the input that would make it one, if any); a mode that
        is unstable and uncontrollable (not stabilizable); or no finite Riccati
        solution for another reason (an unstable mode that ``Q`` does not see).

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
        equilibrium_tol: float = 1e-6,
    ) -> None:
        import control

        if not isinstance(plant, Plant):
            raise TypeError(f"plant must be a Plant; got {type(plant).__name__}")
        self.plant = plant
        self.x_eq = as_vector(x_eq, "x_eq", plant.nx)
        self.u_eq = as_vector(u_eq, "u_eq", plant.nu)
        Q = weight_matrix(Q, "Q")
        R = weight_matrix(R, "R", definite=True)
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
        check_equilibrium(plant, self.x_eq, self.u_eq, check_positive(equilibrium_tol,
                                                                      "equilibrium_tol"))
        self.system = plant.linearize(self.x_eq, self.u_eq, dt=self.dt, method=method)
        A, B = np.asarray(self.system.A), np.asarray(self.system.B)
        check_stabilizable(A, B, self.dt is not None, plant.state_names)
        solve = control.lqr if self.dt is None else control.dlqr
        try:
            K, P, poles = solve(A, B, Q, R)
        except np.linalg.LinAlgError as exc:
            raise ValueError(
                f"the Riccati equation of this LQR has no finite solution ({exc}); the pair "
                "is stabilizable, so an unstable (or marginal) mode is probably not seen by "
                "Q: give every state a positive weight"
            ) from None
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


def check_equilibrium(plant: Plant, x_eq: np.ndarray, u_eq: np.ndarray, tol: float) -> None:
    """Raise ``ValueError`` unless ``max |f(x_eq, u_eq)| <= tol`` for the continuous plant.

    The message gives ``xdot`` and, when Newton steps on ``u`` find one, the input
    that holds ``x_eq`` still (the hover thrust for a quadrotor).
    """
    xdot = plant.dynamics(x_eq, u_eq)
    if np.max(np.abs(xdot), initial=0.0) <= tol:
        return
    worst = int(np.argmax(np.abs(xdot)))
    hint = _holding_input(plant, x_eq, u_eq, tol)
    advice = (
        f"u_eq = {np.array2string(hint, precision=6)} holds x_eq still"
        if hint is not None
        else "no input holds x_eq still, so choose an equilibrium state x_eq"
    )
    raise ValueError(
        f"u_eq={np.array2string(u_eq, precision=6)} is not an equilibrium at x_eq of plant "
        f"{plant.name!r}: xdot = f(x_eq, u_eq) = {np.array2string(xdot, precision=4)} "
        f"(|{plant.state_names[worst]}dot| = {abs(xdot[worst]):.4g} > equilibrium_tol = "
        f"{tol:g}); {advice} (for a quadrotor hover, u_eq = m g / 4 per rotor)"
    )


def _holding_input(plant: Plant, x_eq: np.ndarray, u: np.ndarray, tol: float):
    """An input within bounds with ``|f(x_eq, u)| <= tol`` by Gauss-Newton on ``u``, or None."""
    jac = plant.jacobian_function()
    u = u.copy()
    for _ in range(20):
        xdot = plant.dynamics(x_eq, u)
        if np.max(np.abs(xdot), initial=0.0) <= tol:
            inside = np.all(u >= plant.u_min - tol) and np.all(u <= plant.u_max + tol)
            return u if inside else None
        _, B = jac(x_eq, u, plant.p)
        u = u - np.linalg.lstsq(np.asarray(B), xdot, rcond=None)[0]
    return None


def check_stabilizable(
    A: np.ndarray, B: np.ndarray, discrete: bool, state_names: Sequence[str] = ()
) -> None:
    """PBH test: raise ``ValueError`` if a mode of ``A`` that is not stable is uncontrollable.

    For each eigenvalue ``s`` with ``Re s >= 0`` (continuous) or ``|s| >= 1``
    (discrete), ``[A - s I, B]`` must have full row rank: its smallest singular
    value above ``1e-9`` times its largest.
    """
    n = A.shape[0]
    for s, vec in zip(*np.linalg.eig(A), strict=True):
        unstable = abs(s) >= 1 - 1e-12 if discrete else s.real >= -1e-12
        if not unstable:
            continue
        sv = np.linalg.svd(np.hstack([A - s * np.eye(n), B]), compute_uv=False)
        if sv[-1] <= 1e-9 * max(sv[0], 1.0):
            main = int(np.argmax(np.abs(vec)))
            name = state_names[main] if len(state_names) == n else f"x{main}"
            kind = "|s| >= 1" if discrete else "Re s >= 0"
            raise ValueError(
                f"the linearization is not stabilizable: the mode with eigenvalue s = "
                f"{complex(s):.4g} ({kind}), mostly in state {name!r}, cannot be moved by the "
                "inputs (rank [A - s I, B] < nx); linearize at another equilibrium or add an "
                "input that acts on it"
            )


__all__ = ["LQR", "check_equilibrium", "check_stabilizable"]
