"""Stage and terminal costs as CasADi functions with exact derivatives.

A :class:`Cost` is the pair ``l(x, u, r)`` (running) and ``lf(x, r)``
(terminal), where ``r (nr,)`` is a reference vector given per time step, so
time-varying targets (tracking) are previewed over the horizon by passing a
reference sequence ``Rref (H+1, nr)``. The total cost of a trajectory is::

    J = sum_{k=0}^{H-1} l(x_k, u_k, r_k) + lf(x_H, r_H)

Gradients and Hessians come from CasADi, built once per cost and cached.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import casadi as ca
import numpy as np

from octoolbox.checks import as_matrix, as_vector


@dataclasses.dataclass(frozen=True, eq=False)
class Cost:
    """Running cost ``l(x, u, r)`` and terminal cost ``lf(x, r)``.

    Attributes
    ----------
    running : casadi.Function
        ``(x (nx,), u (nu,), r (nr,)) -> l`` (scalar).
    terminal : casadi.Function
        ``(x (nx,), r (nr,)) -> lf`` (scalar).
    default_reference : ndarray, shape (nr,)
        Reference used when none is given (a constant target).
    """

    running: ca.Function
    terminal: ca.Function
    default_reference: np.ndarray
    _cache: dict = dataclasses.field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.running.n_in() != 3 or self.terminal.n_in() != 2:
            raise TypeError("running must take (x, u, r) and terminal (x, r)")
        sizes = tuple(int(self.running.size1_in(i)) for i in range(3))
        object.__setattr__(self, "_sizes", sizes)  # read on every plan call; CasADi is slow
        ref = np.asarray(self.default_reference, float).reshape(-1)
        if ref.shape != (self.nr,):
            raise ValueError(f"default_reference must have shape ({self.nr},); got {ref.shape}")
        object.__setattr__(self, "default_reference", ref)

    @property
    def nx(self) -> int:
        return self._sizes[0]

    @property
    def nu(self) -> int:
        return self._sizes[1]

    @property
    def nr(self) -> int:
        return self._sizes[2]

    @property
    def reference_input(self) -> np.ndarray | None:
        """The default reference input ``u_ref (nu,)`` of a ``[x_ref, u_ref]`` cost, else None.

        A cost whose reference has ``nr = nx + nu`` entries (:func:`QuadraticCost`,
        the quadcopter's tracking cost) is read as ``r = [x_ref, u_ref]``; its
        ``u_ref`` (the hover thrust for the quadcopter) is the input that costs
        nothing, which iLQG and MPPI use as their default warm start and MPPI as
        the centre of its control cost.
        """
        refs = input_references(self, self.default_reference[None])
        return None if refs is None else refs[0].copy()

    @property
    def _has_u_ref(self) -> bool:
        return self.nr == self.nx + self.nu and self.nu > 0

    @classmethod
    def from_expressions(
        cls,
        *,
        x: ca.SX,
        u: ca.SX,
        running: ca.SX,
        terminal: ca.SX,
        r: ca.SX | None = None,
        default_reference: Any = None,
    ) -> Cost:
        """Build a cost from CasADi symbols and scalar expressions of them."""
        if r is None:
            r = ca.SX.sym("r", 0)
        ref = np.zeros(r.numel()) if default_reference is None else default_reference
        return cls(
            ca.Function("running_cost", [x, u, r], [running], ["x", "u", "r"], ["l"]),
            ca.Function("terminal_cost", [x, r], [terminal], ["x", "r"], ["lf"]),
            np.asarray(ref, float),
        )

    def references(self, horizon: int, reference: Any = None) -> np.ndarray:
        """Reference sequence ``(horizon+1, nr)``: ``reference`` validated, or the default."""
        if reference is None:
            return np.tile(self.default_reference, (horizon + 1, 1))
        return as_matrix(reference, "reference", (horizon + 1, self.nr))

    def total(self, X: Any, U: Any, reference: Any = None) -> float:
        """``J`` of states ``X (H+1, nx)`` and inputs ``U (H, nu)``."""
        U = np.asarray(U, float)
        H = U.shape[0]
        X = as_matrix(X, "X", (H + 1, self.nx))
        Rf = self.references(H, reference)
        stage = self.running_map(H)(X[:-1].T, U.T, Rf[:-1].T)
        return float(np.sum(np.asarray(stage)) + float(self.terminal(X[-1], Rf[-1])))

    def _cached(self, key: Any, build) -> Any:
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def running_map(self, horizon: int) -> ca.Function:
        """``running`` mapped over ``horizon`` columns (one call for a horizon)."""
        return self._cached(("map", horizon), lambda: self.running.map(horizon))

    def running_derivatives(self) -> ca.Function:
        """``(x, u, r) -> (l, lx (nx,), lu (nu,), lxx (nx,nx), lux (nu,nx), luu (nu,nu))``."""

        def build() -> ca.Function:
            x = ca.SX.sym("x", self.nx)
            u = ca.SX.sym("u", self.nu)
            r = ca.SX.sym("r", self.nr)
            l = self.running(x, u, r)
            (lxx, lx) = ca.hessian(l, x)
            (luu, lu) = ca.hessian(l, u)
            lux = ca.jacobian(ca.gradient(l, u), x)
            return ca.Function(
                "running_derivatives",
                [x, u, r],
                [l, lx, lu, lxx, lux, luu],
                ["x", "u", "r"],
                ["l", "lx", "lu", "lxx", "lux", "luu"],
            )

        return self._cached("running_derivatives", build)

    def horizon_derivatives(self, X: Any, U: Any, reference: Any = None) -> dict[str, np.ndarray]:
        """All running-cost derivatives along a trajectory in one call, plus the terminal ones.

        Parameters
        ----------
        X : array_like, shape (H+1, nx)
        U : array_like, shape (H, nu)
        reference : array_like, shape (H+1, nr), optional

        Returns
        -------
        dict
            ``l (H,)``, ``lx (H, nx)``, ``lu (H, nu)``, ``lxx (H, nx, nx)``,
            ``lux (H, nu, nx)``, ``luu (H, nu, nu)``, ``lf``, ``lfx (nx,)``, ``lfxx (nx, nx)``.
        """
        U = np.asarray(U, float)
        if U.ndim != 2 or U.shape[1] != self.nu:
            raise ValueError(f"U must have shape (H, {self.nu}); got shape {U.shape}")
        H = U.shape[0]
        U = as_matrix(U, "U", U.shape)
        X = as_matrix(X, "X", (H + 1, self.nx))
        Rf = self.references(H, reference)
        fn = self._cached(("derivatives_map", H), lambda: self.running_derivatives().map(H))
        l, lx, lu, lxx, lux, luu = (np.asarray(o) for o in fn(X[:-1].T, U.T, Rf[:-1].T))

        def per_step(block: np.ndarray, rows: int) -> np.ndarray:
            # map() concatenates the per-step matrices horizontally: (rows, H * cols)
            return block.reshape(rows, H, -1).transpose(1, 0, 2)

        nx, nu = self.nx, self.nu
        result: dict[str, Any] = {
            "l": l.reshape(H), "lx": lx.T, "lu": lu.T, "lxx": per_step(lxx, nx),
            "lux": per_step(lux, nu), "luu": per_step(luu, nu),
        }
        lf, lfx, lfxx = self.terminal_derivatives()(X[-1], Rf[-1])
        result.update(lf=float(lf), lfx=np.asarray(lfx).reshape(-1), lfxx=np.asarray(lfxx))
        return result

    def terminal_derivatives(self) -> ca.Function:
        """``(x, r) -> (lf, lfx (nx,), lfxx (nx, nx))``."""

        def build() -> ca.Function:
            x = ca.SX.sym("x", self.nx)
            r = ca.SX.sym("r", self.nr)
            lf = self.terminal(x, r)
            (lfxx, lfx) = ca.hessian(lf, x)
            return ca.Function(
                "terminal_derivatives", [x, r], [lf, lfx, lfxx], ["x", "r"], ["lf", "lfx", "lfxx"]
            )

        return self._cached("terminal_derivatives", build)


def input_references(cost: Cost, references: Any) -> np.ndarray | None:
    """The ``u_ref`` parts ``(..., T, nu)`` of references ``(..., T, nr)`` of a
    ``[x_ref, u_ref]`` cost (``nr = nx + nu``); ``None`` for any other cost."""
    if not cost._has_u_ref:
        return None
    return np.asarray(references, float)[..., cost.nx :]


def QuadraticCost(
    Q: Any, R: Any, Qf: Any = None, x_ref: Any = None, u_ref: Any = None
) -> Cost:
    """Quadratic tracking cost with reference ``r = [x_ref (nx,), u_ref (nu,)]``.

    ``l = (x - x_ref)' Q (x - x_ref) / 2 + (u - u_ref)' R (u - u_ref) / 2`` and
    ``lf = (x - x_ref)' Qf (x - x_ref) / 2``. ``x_ref``/``u_ref`` are the
    default (constant) reference; a time-varying one is passed per call as a
    ``(H+1, nx+nu)`` sequence.

    Parameters
    ----------
    Q : array_like, shape (nx, nx) or (nx,)
        State weight (a diagonal when one-dimensional), symmetric positive
        semidefinite.
    R : array_like, shape (nu, nu) or (nu,)
        Input weight, symmetric positive semidefinite. ``R = 0`` (no input cost)
        is allowed: MPPI's sampling noise adds the control cost
        ``lambda Sigma^-1`` (``Sigma`` is checked positive definite) and iLQG
        regularizes a singular ``Q_uu`` (Levenberg-Marquardt);
        :class:`~octoolbox.controllers.LQR`, which takes ``R`` itself, requires
        it positive definite.
    Qf : array_like, shape (nx, nx) or (nx,), optional
        Terminal state weight, symmetric positive semidefinite; ``Q`` when
        omitted.
    x_ref : array_like, shape (nx,), optional
        Default target state; zeros when omitted.
    u_ref : array_like, shape (nu,), optional
        Default reference input (e.g. the hover thrust); zeros when omitted.
        iLQG's and MPPI's default warm starts use it.

    Returns
    -------
    Cost
        With ``nr = nx + nu`` and ``default_reference = [x_ref, u_ref]``.

    Raises
    ------
    ValueError
        A weight that is not square, symmetric or (semi)definite as stated (the
        message names the matrix and its smallest eigenvalue), a ``Qf`` of
        another shape than ``Q``, or a reference of the wrong length or with
        non-finite entries.
    """
    Q = weight_matrix(Q, "Q")
    R = weight_matrix(R, "R")
    nx, nu = Q.shape[0], R.shape[0]
    Qf = Q if Qf is None else weight_matrix(Qf, "Qf")
    if Qf.shape != Q.shape:
        raise ValueError(f"Qf must have shape {Q.shape}; got {Qf.shape}")
    xr = np.zeros(nx) if x_ref is None else as_vector(x_ref, "x_ref", nx)
    ur = np.zeros(nu) if u_ref is None else as_vector(u_ref, "u_ref", nu)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    r = ca.SX.sym("r", nx + nu)
    dx = x - r[:nx]
    du = u - r[nx:]
    return Cost.from_expressions(
        x=x,
        u=u,
        r=r,
        running=0.5 * ca.bilin(ca.DM(Q), dx, dx) + 0.5 * ca.bilin(ca.DM(R), du, du),
        terminal=0.5 * ca.bilin(ca.DM(Qf), dx, dx),
        default_reference=np.concatenate([xr, ur]),
    )


def weight_matrix(M: Any, name: str, definite: bool = False) -> np.ndarray:
    """``M`` as a symmetric positive semidefinite (``definite``: positive definite) matrix.

    A one-dimensional ``M`` is its diagonal. The test is on the smallest
    eigenvalue ``e``: ``e > 0`` for definite, ``e >= -1e-12 max|M|`` otherwise.

    Raises
    ------
    ValueError
        Not square, not symmetric, or the smallest eigenvalue is too small; the
        message names ``name`` and the eigenvalue.
    """
    M = square_matrix(M, name)
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(M).max(initial=0))):
        raise ValueError(f"{name} must be symmetric; got {name} = {M.tolist()}")
    smallest = float(np.linalg.eigvalsh(M).min()) if M.size else 0.0
    if definite and not smallest > 0:
        raise ValueError(
            f"{name} must be positive definite; its smallest eigenvalue is {smallest:g} "
            f"({name} = {M.tolist()})"
        )
    if not definite and smallest < -1e-12 * max(1.0, np.abs(M).max(initial=0)):
        raise ValueError(
            f"{name} must be positive semidefinite; its smallest eigenvalue is {smallest:g} "
            f"({name} = {M.tolist()})"
        )
    return M


def square_matrix(M: Any, name: str) -> np.ndarray:
    """``M`` as a finite square matrix; a one-dimensional ``M`` is its diagonal."""
    M = np.asarray(M, float)
    if M.ndim == 1:
        M = np.diag(M)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"{name} must be square (n, n) or a diagonal (n,); got shape {M.shape}")
    return as_matrix(M, name, M.shape)
