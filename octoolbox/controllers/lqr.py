"""Linear-quadratic regulator about an equilibrium of a plant.

The plant is linearized at ``(x_eq, u_eq)`` (exact CasADi Jacobians) and the
infinite-horizon problem ::

    minimize  sum_k (x_k - x_eq)' Q (x_k - x_eq) + (u_k - u_eq)' R (u_k - u_eq)

is solved for the sampled model (``dt`` given: ``control.dlqr`` on the RK4
map) or for the continuous one (``dt=None``: ``control.lqr``). The control
law is ``u = clip(u_eq - K (x - x_eq), u_min, u_max)``; entries of
``x - x_eq`` listed in ``angle_states`` are wrapped to ``[-pi, pi)``.

Integral action
---------------
``integral_action=C`` (``(ni, nx)``) has python-control's meaning
(``control.dlqr(A, B, Q, R, integral_action=C)``): the state is augmented with
``ni`` integrator states ``z`` that sum ``C (x - x_eq)`` once per sampling step, ::

    z_{k+1} = z_k + C (x_k - x_eq),     [x; z]_{k+1} = [[A, 0], [C, I]] [x; z]_k + [B; 0] u_k

``Q`` weighs the augmented state (``(nx + ni, nx + ni)``) and the law is
``u_k = clip(u_eq - K_x (x_k - x_eq) - K_z z_k)`` with ``K = [K_x, K_z]``. A
constant disturbance that would leave a steady offset in ``C x`` is so removed:
at a steady state ``z`` is constant, so ``C (x - x_eq) = 0``. The controller keeps
``z`` (each call is one sampling step ``dt``; there is no anti-windup: ``z`` keeps
summing while the input is clipped) and :meth:`LQR.reset` clears it. Integral
action needs a sampled design (``dt``).

Before solving, the problem is checked, each with a message that says what to
change: ``(x_eq, u_eq)`` must be an equilibrium of the continuous plant
(``max_i |f_i(x_eq, u_eq)| <= equilibrium_tol``; the message gives the input
that would hold ``x_eq`` still, found by Gauss-Newton steps on ``f(x_eq, u) = 0``
from ``u_eq``, or says that none exists or that it lies outside the input bounds),
the linearization must be stabilizable (PBH test: ``[A - s I, B]``
has full rank at every eigenvalue ``s`` of ``A`` that is not stable), ``Q``
must be positive semidefinite and ``R`` positive definite.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from octoolbox.checks import as_vector, check_positive
from octoolbox.model.costs import weight_matrix
from octoolbox.model.plant import Plant, wrap_angle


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
    integral_action : array_like, shape (ni, nx), optional
        ``C`` of the integrated errors ``C (x - x_eq)`` (see the module docstring);
        ``Q`` is then ``(nx + ni, nx + ni)``. Needs ``dt``.

    Raises
    ------
    ValueError
        Shapes; ``integral_action`` without ``dt``; ``Q`` not positive semidefinite
        or ``R`` not positive definite (naming the smallest eigenvalue);
        ``(x_eq, u_eq)`` not an equilibrium (with ``xdot`` and the input that would
        make it one, if any); a mode that
        is unstable and uncontrollable (not stabilizable); or no finite Riccati
        solution for another reason (an unstable mode that ``Q`` does not see).

    Attributes
    ----------
    K : ndarray, shape (nu, nx + ni)
        Feedback gain ``[K_x, K_z]`` (``ni = 0`` without integral action).
    P : ndarray, shape (nx + ni, nx + ni)
        Solution of the algebraic Riccati equation.
    closed_loop_poles : ndarray, shape (nx + ni,)
        Eigenvalues of ``A - B K`` of the (augmented) system (inside the unit circle
        when discrete, in the left half-plane when continuous, for a stabilizing design).
    system : control.StateSpace
        The linearization used (of the plant, without integrators).
    integral_action : ndarray, shape (ni, nx)
        ``C`` (``(0, nx)`` without integral action).
    integral : ndarray, shape (ni,)
        The integrator state ``z`` [units of ``C x`` times steps]; zeros after ``reset``.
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
        integral_action: Any = None,
    ) -> None:
        import control

        if not isinstance(plant, Plant):
            raise TypeError(f"plant must be a Plant; got {type(plant).__name__}")
        self.plant = plant
        self.x_eq = as_vector(x_eq, "x_eq", plant.nx)
        self.u_eq = as_vector(u_eq, "u_eq", plant.nu)
        self.dt = None if dt is None else check_positive(dt, "dt")
        self.integral_action = _integral_matrix(integral_action, plant.nx, self.dt)
        n = plant.nx + self.integral_action.shape[0]  # the (augmented) state size
        Q = weight_matrix(Q, "Q")
        R = weight_matrix(R, "R", definite=True)
        if Q.shape != (n, n) or R.shape != (plant.nu, plant.nu):
            augmented = f" (nx + rows of integral_action = {n})" if n > plant.nx else ""
            raise ValueError(
                f"Q must be ({n}, {n}){augmented} and R ({plant.nu}, {plant.nu}); got "
                f"{Q.shape} and {R.shape}"
            )
        angles = np.asarray(angle_states, dtype=int).reshape(-1)
        if np.any((angles < 0) | (angles >= plant.nx)):
            raise ValueError(f"angle_states must be indices in [0, {plant.nx}); got {angle_states}")
        self.angle_states = angles
        check_equilibrium(plant, self.x_eq, self.u_eq, check_positive(equilibrium_tol,
                                                                      "equilibrium_tol"))
        self.system = plant.linearize(self.x_eq, self.u_eq, dt=self.dt, method=method)
        A, B = augment_with_integrators(
            np.asarray(self.system.A), np.asarray(self.system.B), self.integral_action
        )
        names = (*plant.state_names,
                 *(f"integral of row {i} of integral_action" for i in range(n - plant.nx)))
        check_stabilizable(A, B, self.dt is not None, names)
        solve = control.lqr if self.dt is None else control.dlqr
        try:
            K, P, poles = solve(A, B, Q, R)
        except np.linalg.LinAlgError as exc:
            raise ValueError(
                f"the Riccati equation of this LQR has no finite solution ({exc}); the pair "
                "is stabilizable, so an unstable (or marginal) mode is probably not seen by "
                "Q: give every state a positive weight"
            ) from None
        self.K = np.asarray(K, float).reshape(plant.nu, n)
        self.P = np.asarray(P, float)
        self.closed_loop_poles = np.asarray(poles).reshape(-1)
        self.reset()

    @property
    def stable(self) -> bool:
        """Closed-loop poles inside the unit circle (discrete) / left half-plane."""
        if self.dt is None:
            return bool(np.all(self.closed_loop_poles.real < 0))
        return bool(np.all(np.abs(self.closed_loop_poles) < 1))

    def reset(self, seed: int | None = None) -> None:
        """Clear the integrator state (``seed`` is unused; LQR is deterministic)."""
        self.integral = np.zeros(self.integral_action.shape[0])

    def __call__(self, x: Any, t: float = 0.0) -> np.ndarray:
        """Control ``u (nu,)`` at state ``x (nx,)`` (time ``t`` [s] is unused).

        With integral action each call is one sampling step: it uses the integrator
        state ``z_k`` and then advances it to ``z_k + C (x - x_eq)``.
        """
        error = self.plant.check_state(x) - self.x_eq
        if self.angle_states.size:
            error[self.angle_states] = wrap_angle(error[self.angle_states])
        nx = self.plant.nx
        u = self.u_eq - self.K[:, :nx] @ error - self.K[:, nx:] @ self.integral
        self.integral = self.integral + self.integral_action @ error
        return self.plant.clip_input(u)

    def __repr__(self) -> str:
        kind = "continuous" if self.dt is None else f"dt={self.dt}"
        integrators = self.integral_action.shape[0]
        extra = f", integrators={integrators}" if integrators else ""
        return f"LQR({self.plant.name!r}, {kind}{extra}, stable={self.stable})"


def _integral_matrix(C: Any, nx: int, dt: float | None) -> np.ndarray:
    """``integral_action`` as an ``(ni, nx)`` array (``(0, nx)`` for ``None``), checked."""
    if C is None:
        return np.zeros((0, nx))
    if dt is None:
        raise ValueError(
            "integral_action needs a sampled design: give dt (the integrator sums "
            "C (x - x_eq) once per step of dt); got dt=None"
        )
    try:
        C = np.atleast_2d(np.asarray(C, dtype=float))
    except (TypeError, ValueError):
        raise ValueError(f"integral_action must be a numeric (ni, {nx}) array; got {C!r}") from None
    if C.ndim != 2 or C.shape[1] != nx or C.shape[0] < 1 or not np.all(np.isfinite(C)):
        raise ValueError(
            f"integral_action must be a finite (ni, {nx}) array (ni >= 1 rows of C in "
            f"C (x - x_eq)); got shape {C.shape}"
        )
    return C


def augment_with_integrators(
    A: np.ndarray, B: np.ndarray, C: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The discrete pair of ``[x; z]`` with ``z_{k+1} = z_k + C x_k``, python-control's
    ``integral_action``: ``([[A, 0], [C, I]] (nx+ni, nx+ni), [B; 0] (nx+ni, nu))``."""
    ni, nx = C.shape
    if ni == 0:
        return A, B
    A_aug = np.block([[A, np.zeros((nx, ni))], [C, np.eye(ni)]])
    return A_aug, np.vstack([B, np.zeros((ni, B.shape[1]))])


def check_equilibrium(plant: Plant, x_eq: np.ndarray, u_eq: np.ndarray, tol: float) -> None:
    """Raise ``ValueError`` unless ``max |f(x_eq, u_eq)| <= tol`` for the continuous plant.

    The message names ``u_eq`` and ``x_eq``, gives ``xdot`` and the plant's own hint:
    the input that holds ``x_eq`` still (Gauss-Newton on ``f(x_eq, u) = 0`` from
    ``u_eq``, e.g. ``m g / 4`` per rotor for a quadrotor hover), that input and the bounds
    it violates, or that no input holds ``x_eq`` still (with the residual it leaves).
    """
    xdot = plant.dynamics(x_eq, u_eq)
    if np.max(np.abs(xdot), initial=0.0) <= tol:
        return
    worst = int(np.argmax(np.abs(xdot)))
    u, residual = _holding_input(plant, x_eq, u_eq, tol)
    if residual <= tol and np.all(u >= plant.u_min - tol) and np.all(u <= plant.u_max + tol):
        advice = f"u_eq = {_fmt(u)} holds x_eq still"
    elif residual <= tol:
        advice = (
            f"the input that holds x_eq still, u = {_fmt(u)}, is outside the bounds "
            f"[{_fmt(plant.u_min)}, {_fmt(plant.u_max)}], so choose another x_eq or widen them"
        )
    else:
        advice = (
            "no input holds x_eq still (the least-squares input leaves max |xdot_i| = "
            f"{residual:.4g}), so choose an equilibrium state x_eq"
        )
    raise ValueError(
        f"u_eq={_fmt(u_eq)} is not an equilibrium at x_eq of plant "
        f"{plant.name!r}: xdot = f(x_eq, u_eq) = {np.array2string(xdot, precision=4)} "
        f"(|{plant.state_names[worst]}dot| = {abs(xdot[worst]):.4g} > equilibrium_tol = "
        f"{tol:g}); {advice}"
    )


def _fmt(v: np.ndarray) -> str:
    return np.array2string(v, precision=6)


def _holding_input(
    plant: Plant, x_eq: np.ndarray, u: np.ndarray, tol: float
) -> tuple[np.ndarray, float]:
    """Gauss-Newton on ``u`` for ``f(x_eq, u) = 0``: ``(u (nu,), max_i |f_i(x_eq, u)|)``,
    the input with the smallest residual seen (bounds are not imposed)."""
    jac = plant.jacobian_function()
    best, best_residual = u.copy(), np.inf
    for _ in range(20):
        xdot = np.asarray(plant.f(x_eq, u, plant.p)).reshape(plant.nx)
        residual = float(np.max(np.abs(xdot), initial=0.0))
        if not np.isfinite(residual):
            break
        if residual < best_residual:
            best, best_residual = u.copy(), residual
        if residual <= tol:
            break
        _, B = jac(x_eq, u, plant.p)
        u = u - np.linalg.lstsq(np.asarray(B), xdot, rcond=None)[0]
    return best, best_residual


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


__all__ = ["LQR", "augment_with_integrators", "check_equilibrium", "check_stabilizable"]
