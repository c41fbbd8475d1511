"""Symbolic linear algebra of a box-constrained quadratic program, as CasADi SX.

The problem
-----------
::

    minimize_z   g' z + z' H z / 2     subject to   lo <= z <= hi

for a positive definite ``H (n, n)`` whose entries are CasADi SX expressions, with the
open sides of the box known when the expression is built. :func:`box_qp` returns the
minimizer as straight-line SX code (no branches), so it can sit inside a larger CasADi
function and be compiled with it: iLQG's backward pass (:mod:`octoolbox.controllers.ilqg`)
solves one such QP per step for the feed-forward of its control-limited Riccati step.

Two solvers: ``"enumerate"`` solves every active set (free / at lower / at upper per
coordinate, ``3^n`` of them) and selects the one that meets the KKT conditions, exactly;
``"newton"`` runs a fixed number of projected-Newton steps (Tassa, Mansard & Todorov
2014, Alg. 3). The building blocks are a symbolic Cholesky factorization with a count of
non-positive pivots (:func:`cholesky`, :func:`cholesky_solve`), a symmetric matrix built
from its lower triangle (:func:`symmetric`) and the :class:`Box` itself.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import casadi as ca
import numpy as np

from octoolbox.checks import check_choice

_TINY = 1e-300  # floor under Cholesky pivots; a non-positive pivot is flagged, never rooted
_QP_ARMIJO = 0.1  # sufficient-decrease constant of the box-QP line search
_QP_STEPS = tuple(0.5**j for j in range(8))  # box-QP line-search steps, tried largest first
_KKT_TOLERANCE = 1e-10  # relative feasibility / multiplier-sign tolerance of the enumeration
_ENUMERATE_MAX = 81  # "auto" enumerates box QPs with at most this many active sets (nu <= 4)
QP_METHODS = ("auto", "enumerate", "newton")


def cholesky(A: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Symbolic Cholesky factor of a symmetric ``A (n, n)``.

    Returns
    -------
    L : casadi.SX, shape (n, n)
        Lower-triangular factor, ``A = L L'`` when ``A`` is positive definite.
    bad : casadi.SX, scalar
        Number of pivots that are not positive (NaN counts as bad); ``L`` is
        meaningless unless ``bad == 0``.
    """
    n = A.shape[0]
    L = ca.SX.zeros(n, n)
    bad = ca.SX(0)
    for j in range(n):
        d = A[j, j] - sum((L[j, i] ** 2 for i in range(j)), ca.SX(0))
        bad += ca.if_else(d > 0, 0, 1)
        L[j, j] = ca.sqrt(ca.fmax(d, _TINY))
        for i in range(j + 1, n):
            s = A[i, j] - sum((L[i, m] * L[j, m] for m in range(j)), ca.SX(0))
            L[i, j] = s / L[j, j]
    return L, bad


def cholesky_solve(L: ca.SX, B: ca.SX) -> ca.SX:
    """Solve ``L L' Z = B`` for ``Z (n, m)`` by forward and back substitution."""
    n = L.shape[0]
    Y = ca.SX.zeros(B.shape)
    for i in range(n):
        head = sum((L[i, m] * Y[m, :] for m in range(i)), ca.SX.zeros(1, B.shape[1]))
        Y[i, :] = (B[i, :] - head) / L[i, i]
    Z = ca.SX.zeros(B.shape)
    for i in reversed(range(n)):
        tail = sum((L[m, i] * Z[m, :] for m in range(i + 1, n)), ca.SX.zeros(1, B.shape[1]))
        Z[i, :] = (Y[i, :] - tail) / L[i, i]
    return Z


@dataclasses.dataclass(frozen=True)
class Box:
    """Symbolic box ``lo <= z <= hi`` whose open sides are known when building.

    ``has_lo[i]`` / ``has_hi[i]`` say whether coordinate ``i`` has a finite
    lower / upper bound; entries of ``lo``/``hi`` on open sides are ignored.
    """

    lo: ca.SX
    hi: ca.SX
    has_lo: tuple[bool, ...]
    has_hi: tuple[bool, ...]

    @property
    def size(self) -> int:
        return len(self.has_lo)

    def clip(self, v: ca.SX) -> ca.SX:
        """Project ``v (n,)`` onto the box (exactly: ``fmax``/``fmin``)."""
        out = []
        for i in range(self.size):
            vi = v[i]
            if self.has_lo[i]:
                vi = ca.fmax(vi, self.lo[i])
            if self.has_hi[i]:
                vi = ca.fmin(vi, self.hi[i])
            out.append(vi)
        return ca.vertcat(*out)

    def free_mask(self, z: ca.SX, grad: ca.SX) -> ca.SX:
        """1 per free coordinate, 0 where ``z`` sits on a bound the gradient pushes into."""
        free = []
        for i in range(self.size):
            clamped = ca.SX(0)
            if self.has_lo[i]:
                clamped = ca.logic_or(clamped, ca.logic_and(z[i] <= self.lo[i], grad[i] > 0))
            if self.has_hi[i]:
                clamped = ca.logic_or(clamped, ca.logic_and(z[i] >= self.hi[i], grad[i] < 0))
            free.append(1 - clamped)
        return ca.vertcat(*free)

    def active_sets(self) -> int:
        """Number of (free / at lower / at upper) assignments of the coordinates."""
        return int(np.prod([1 + lo + hi for lo, hi in zip(self.has_lo, self.has_hi, strict=True)]))


def symmetric(n: int, entry: Callable[[int, int], ca.SX]) -> ca.SX:
    """Symmetric ``(n, n)`` SX matrix from ``entry(i, j)``, evaluated for ``i >= j`` only."""
    M = ca.SX(n, n)
    for j in range(n):
        for i in range(j, n):
            value = entry(i, j)
            M[i, j] = value
            if i != j:
                M[j, i] = value
    return M


def _masked(Hq: ca.SX, free: ca.SX) -> ca.SX:
    """``D H D + (I - D)`` with ``D = diag(free)``: the free block, identity elsewhere."""
    n = Hq.shape[0]
    return (free @ free.T) * Hq + ca.diag(1 - free) * ca.SX.eye(n)


def box_qp(
    Hq: ca.SX, g: ca.SX, box: Box, method: str = "auto", iterations: int = 6
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Solve ``min_z g'z + z'Hz/2`` s.t. ``z`` in ``box`` symbolically (``Hq`` positive definite).

    Parameters
    ----------
    Hq : casadi.SX, shape (n, n)
    g : casadi.SX, shape (n,)
    box : Box
    method : {"auto", "enumerate", "newton"}
        ``"enumerate"``: exact; every active set is solved and the one that
        satisfies the KKT conditions is selected (straight-line code growing
        as ``3^n``). ``"newton"``: ``iterations`` projected-Newton steps.
        ``"auto"``: enumerate when there are at most 81 active sets.
    iterations : int
        Projected-Newton iterations.

    Returns
    -------
    z : casadi.SX, shape (n,)
        The minimizer, within the bounds exactly.
    free : casadi.SX, shape (n,)
        1 on free coordinates at ``z``, 0 on clamped ones.
    L : casadi.SX, shape (n, n)
        Cholesky factor of the masked Hessian ``D H D + (I - D)``, ``D = diag(free)``.
    """
    check_choice(method, "box-QP method", QP_METHODS)
    if method == "enumerate" or (method == "auto" and box.active_sets() <= _ENUMERATE_MAX):
        z, free = _box_qp_enumerate(Hq, g, box)
    else:
        z = _box_qp_newton(Hq, g, box, iterations)
        free = box.free_mask(z, g + Hq @ z)
    L, _ = cholesky(_masked(Hq, free))
    return z, free, L


def _box_qp_newton(Hq: ca.SX, g: ca.SX, box: Box, iterations: int) -> ca.SX:
    """Projected Newton (Tassa, Mansard & Todorov 2014, Alg. 3), a fixed number of steps.

    From ``z = clip(0)``: the clamped set from the current point and gradient,
    a Newton step on the free coordinates with the clamped ones held, and an
    Armijo search along the projected arc with the sufficient-decrease test
    on the projected displacement (Bertsekas 1982). An iteration at the
    solution leaves it unchanged, so extra iterations are harmless.
    """

    def value(v: ca.SX) -> ca.SX:
        return ca.dot(g, v) + 0.5 * ca.bilin(Hq, v, v)

    z = box.clip(ca.SX.zeros(g.numel()))
    for _ in range(iterations):
        grad = g + Hq @ z
        free = box.free_mask(z, grad)
        L, _ = cholesky(_masked(Hq, free))
        target = -cholesky_solve(L, free * (g + Hq @ ((1 - free) * z)))
        search = free * (target - z)
        current = value(z)
        best = z
        for step in reversed(_QP_STEPS):  # the largest step that passes overrides smaller ones
            trial = box.clip(z + step * search)
            decrease = ca.dot(grad, trial - z)
            ok = ca.logic_and(value(trial) - current <= _QP_ARMIJO * decrease, decrease < 0)
            best = ca.if_else(ok, trial, best)
        z = best
    return z


def _box_qp_enumerate(Hq: ca.SX, g: ca.SX, box: Box) -> tuple[ca.SX, ca.SX]:
    """Exact box QP by active-set enumeration (fewest clamped coordinates first).

    For each assignment (free / at lower / at upper) the free coordinates
    minimize with the clamped ones held; the first candidate that is
    feasible with correctly signed multipliers (to a relative ``1e-10``) is
    the unique minimizer. Selection is arithmetic (``sum take_j z_j``),
    the result is clipped so the bounds hold exactly.
    """
    n = box.size
    tol = _KKT_TOLERANCE
    lo_ok = [box.lo[i] - tol * (1 + ca.fabs(box.lo[i])) for i in range(n)]
    hi_ok = [box.hi[i] + tol * (1 + ca.fabs(box.hi[i])) for i in range(n)]
    grad_tol = tol * (1 + ca.norm_inf(g))
    choices = [(0,) + ((1,) if box.has_lo[i] else ()) + ((2,) if box.has_hi[i] else ())
               for i in range(n)]
    assignments = sorted(itertools.product(*choices), key=lambda a: sum(c != 0 for c in a))
    factors: dict[tuple[int, ...], ca.SX] = {}
    found = ca.SX(0)
    z_sum = ca.SX.zeros(n)
    free_sum = ca.SX.zeros(n)
    fallback = None
    for assign in assignments:
        F = [i for i in range(n) if assign[i] == 0]
        C = [i for i in range(n) if assign[i] != 0]
        z = [box.lo[i] if assign[i] == 1 else box.hi[i] for i in range(n)]
        ok = ca.SX(1)
        if F:
            if tuple(F) not in factors:
                factors[tuple(F)] = cholesky(Hq[F, F])[0]
            rhs = g[F]
            if C:
                rhs = rhs + Hq[F, C] @ ca.vertcat(*[z[i] for i in C])
            zF = -cholesky_solve(factors[tuple(F)], rhs)
            for j, i in enumerate(F):
                z[i] = zF[j]
                if box.has_lo[i]:
                    ok = ca.logic_and(ok, zF[j] >= lo_ok[i])
                if box.has_hi[i]:
                    ok = ca.logic_and(ok, zF[j] <= hi_ok[i])
        zv = ca.vertcat(*z)
        for i in C:
            grad_i = g[i] + ca.dot(Hq[i, :].T, zv)
            ok = ca.logic_and(ok, grad_i >= -grad_tol if assign[i] == 1 else grad_i <= grad_tol)
        if fallback is None:  # all free: the unconstrained minimizer
            fallback = zv
        take = ok * (1 - found)
        found = found + take
        z_sum += take * zv
        free_sum += take * ca.DM([float(a == 0) for a in assign])
    # no candidate passes only through rounding trouble: take the clipped unconstrained step
    z = z_sum + (1 - found) * box.clip(fallback)
    free = free_sum + (1 - found) * box.free_mask(box.clip(fallback), g + Hq @ box.clip(fallback))
    return box.clip(z), free


__all__ = [
    "QP_METHODS",
    "Box",
    "box_qp",
    "cholesky",
    "cholesky_solve",
    "symmetric",
]
