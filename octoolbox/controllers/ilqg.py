r"""Control-limited iterative LQG / DDP with exact CasADi derivatives.

Problem
-------
Over a horizon of ``H`` steps, from the state ``x_0 (nx,)``, ::

    minimize_U   J = sum_{k=0}^{H-1} l(x_k, u_k, r_k) + lf(x_H, r_H)
    subject to   x_{k+1} = F(x_k, u_k, p),   u_min <= u_k <= u_max,

with the discrete model ``F`` of a :class:`~octoolbox.model.plant.DiscreteModel`,
the running and terminal costs of a :class:`~octoolbox.model.costs.Cost` and a
reference sequence ``r (H+1, nr)``.

Algorithm
---------
One iteration (Tassa, Erez & Todorov 2012; Tassa, Mansard & Todorov 2014):

1. Roll the nominal controls ``U`` out from ``x_0``: ``X (H+1, nx)``.
2. Backward pass from ``V_x = lf_x``, ``V_xx = lf_xx`` at ``x_H``: with the
   exact first derivatives ``f_x, f_u`` of ``F`` and second derivatives of
   ``l``, ::

       Q_x  = l_x + f_x' V_x'           Q_u  = l_u + f_u' V_x'
       Q_xx = l_xx + f_x' V_xx' f_x     Q_ux = l_ux + f_u' V_xx' f_x
       Q_uu = l_uu + f_u' V_xx' f_u

   (plus ``V_x' . F_xx`` etc. when ``second_order``: full DDP). The
   feed-forward ``k`` solves the box QP
   ``min_d  d' Q_u + d' (Q_uu + mu I) d / 2`` with
   ``u_min - u_k <= d <= u_max - u_k`` exactly, by enumerating its active
   sets (up to 4 bounded inputs, 81 sets), or by a fixed number of
   projected-Newton iterations (Tassa et al. 2014, Alg. 3; ``qp_method``).
   The gain is ``K = -(Q_uu + mu I)_ff^{-1} Q_ux,f`` on the free rows and
   zero on the clamped ones. The value function is propagated with the
   improved formulas ``V_x = Q_x + K' Q_uu k + K' Q_u + Q_ux' k`` and
   ``V_xx = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K`` (only its lower triangle
   is computed), and the expected reduction is
   ``dJ(a) = a sum k' Q_u + a^2 sum k' Q_uu k / 2``.
3. Forward pass for every line-search step ``a`` at once:
   ``u_k = clip(u_k + a k_k + K_k (x̂_k - x_k))``, ``x̂_{k+1} = F(x̂_k, u_k)``.
   The largest ``a`` whose actual-to-expected reduction ratio lies in
   ``acceptance_ratio`` is accepted.

``mu`` follows the Levenberg-Marquardt schedule of Tassa et al. (2012): it
grows (and the backward pass is repeated) when ``Q_uu + mu I`` is not
positive definite or no step is accepted, and shrinks after a success. The
schedule state carries over from one :meth:`ILQG.plan` call to the next (a
warm start for MPC); :meth:`ILQG.reset` restores it.

Implementation
--------------
Steps 1-3 form one CasADi function (:func:`iteration_function`), so one
iteration is one call: the
rollout is a ``mapaccum`` of ``F``, the backward pass a ``mapaccum`` over the
reversed horizon of one SX function that computes the stage derivatives, the
Riccati step and the box QP (straight-line code, no branches), and the
forward pass a ``mapaccum`` mapped over all line-search steps. The function
is compiled to native code with :func:`octoolbox.lowering.compile.compile_function`
(cached on disk) when a C compiler is present, and called through a CasADi
buffer that reads and writes preallocated numpy arrays in place (timings:
docs/benchmarks.md, "MPC expert").
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import casadi as ca
import numpy as np

from octoolbox.checks import as_matrix, as_vector, check_choice, check_int, check_positive
from octoolbox.controllers.base import Plan, Planner, PlanStatus
from octoolbox.controllers.boxqp import (
    QP_METHODS,
    Box,
    box_qp,
    cholesky,
    cholesky_solve,
    symmetric,
)
from octoolbox.lowering.compile import MODES, compile_function
from octoolbox.model.costs import Cost
from octoolbox.model.plant import DiscreteModel


@dataclasses.dataclass(frozen=True)
class ILQGConfig:
    """Settings of :class:`ILQG`."""

    max_iterations: int = 10
    """Iterations (backward + forward pass) per :meth:`ILQG.plan` call, >= 1."""
    tolerance: float = 1e-7
    """Converged when the predicted or the achieved cost reduction of an iteration
    is below ``tolerance * (1 + |J|)``; >= 0."""
    regularization_init: float = 0.0
    """Initial Levenberg-Marquardt term ``mu`` added to ``Q_uu`` (0: pure Newton step); >= 0."""
    regularization_min: float = 1e-6
    """Smallest non-zero ``mu``: below it ``mu`` drops to 0; > 0."""
    regularization_max: float = 1e10
    """Largest ``mu``: beyond it the iteration stops and keeps the last good plan; > min."""
    regularization_factor: float = 1.6
    """Growth factor of the schedule's multiplier (Tassa et al. 2012); > 1."""
    line_search_steps: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125)
    """Forward-pass step sizes ``a`` in (0, 1], all evaluated in one CasADi call; the
    largest accepted one wins."""
    acceptance_ratio: tuple[float, float] = (0.0, math.inf)
    """Bounds ``(low, high)`` on actual / expected cost reduction: a step is accepted
    when ``low < ratio <= high``; ``0 <= low < high``."""
    qp_method: str = "auto"
    """Box-QP solver of the backward pass: ``"enumerate"`` (exact, every active set;
    code grows as 3^nu), ``"newton"`` (``qp_iterations`` projected-Newton steps) or
    ``"auto"`` (enumerate up to 4 bounded inputs)."""
    qp_iterations: int = 6
    """Projected-Newton iterations of each box QP (a fixed number, unrolled); >= 1."""
    second_order: bool = False
    """Include the second derivatives of the dynamics (full DDP) instead of iLQG's
    Gauss-Newton approximation."""
    compile: str = "auto"
    """``"auto"``: native code when a C compiler is present, else the CasADi VM;
    ``"jit"``: native code or an error; ``"none"``: the CasADi VM."""

    def __post_init__(self) -> None:
        check_int(self.max_iterations, "max_iterations", 1)
        check_int(self.qp_iterations, "qp_iterations", 1)
        check_positive(self.tolerance, "tolerance", allow_zero=True)
        check_positive(self.regularization_init, "regularization_init", allow_zero=True)
        check_positive(self.regularization_min, "regularization_min")
        check_positive(self.regularization_max, "regularization_max")
        if self.regularization_max <= self.regularization_min:
            raise ValueError(
                "regularization_max must exceed regularization_min; got "
                f"{self.regularization_max!r} <= {self.regularization_min!r}"
            )
        if check_positive(self.regularization_factor, "regularization_factor") <= 1:
            raise ValueError(
                f"regularization_factor must be > 1; got {self.regularization_factor!r}"
            )
        steps = tuple(float(a) for a in np.atleast_1d(np.asarray(self.line_search_steps, float)))
        if not steps or any(not (0 < a <= 1) for a in steps):
            raise ValueError(
                "line_search_steps must be a non-empty sequence of numbers in (0, 1]; got "
                f"{self.line_search_steps!r}"
            )
        object.__setattr__(self, "line_search_steps", tuple(sorted(steps, reverse=True)))
        bounds = tuple(float(b) for b in self.acceptance_ratio)
        if len(bounds) != 2 or not (0 <= bounds[0] < bounds[1]) or math.isnan(bounds[1]):
            raise ValueError(
                "acceptance_ratio must be (low, high) with 0 <= low < high; got "
                f"{self.acceptance_ratio!r}"
            )
        object.__setattr__(self, "acceptance_ratio", bounds)
        if not isinstance(self.second_order, bool):
            raise ValueError(f"second_order must be True or False; got {self.second_order!r}")
        check_choice(self.compile, "compile mode", MODES)
        check_choice(self.qp_method, "qp_method", QP_METHODS)


# ------------------------------------------------------------------ the CasADi program
def input_box(model: DiscreteModel, u: ca.SX | None = None) -> Box:
    """The model's input bounds as a :class:`Box`, shifted to ``[u_min - u, u_max - u]``
    (the box of the step ``d = u_new - u``) when ``u`` is given."""
    has_lo = tuple(bool(v) for v in np.isfinite(model.u_min))
    has_hi = tuple(bool(v) for v in np.isfinite(model.u_max))
    lo = ca.SX(ca.DM(np.where(has_lo, model.u_min, 0.0)))
    hi = ca.SX(ca.DM(np.where(has_hi, model.u_max, 0.0)))
    if u is not None:
        lo, hi = lo - u, hi - u
    return Box(lo, hi, has_lo, has_hi)


def backward_step_function(model: DiscreteModel, cost: Cost, config: ILQGConfig) -> ca.Function:
    """One step of the control-limited backward pass as an SX function.

    ``(Vx (nx,), Vxx (nx, nx), acc (4,), x (nx,), u (nu,), r (nr,), p (np,), mu)
    -> (Vx, Vxx, acc, k (nu,), K (nu, nx))`` where ``Vx, Vxx`` are the value
    derivatives at step ``k+1`` in and step ``k`` out, and ``acc`` accumulates
    ``[nominal cost, sum k'Q_u, sum k'Q_uu k / 2, non-positive-definite count]``.
    """
    nx, nu = model.nx, model.nu
    Vx = ca.SX.sym("Vx", nx)
    Vxx = ca.SX.sym("Vxx", nx, nx)
    acc = ca.SX.sym("acc", 4)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    r = ca.SX.sym("r", cost.nr)
    p = ca.SX.sym("p", model.np)
    mu = ca.SX.sym("mu")

    x_next = model.F(x, u, p)
    fx = ca.jacobian(x_next, x)
    fu = ca.jacobian(x_next, u)
    l, lx, lu, lxx, lux, luu = cost.running_derivatives()(x, u, r)
    Qx = lx + fx.T @ Vx
    Qu = lu + fu.T @ Vx
    Vxx_fx = Vxx @ fx
    Qxx = symmetric(nx, lambda i, j: lxx[i, j] + ca.dot(fx[:, i], Vxx_fx[:, j]))
    Qux = lux + fu.T @ Vxx_fx
    Quu = luu + fu.T @ Vxx @ fu
    if config.second_order:
        z = ca.vertcat(x, u)
        Hz, _ = ca.hessian(ca.dot(Vx, model.F(z[:nx], z[nx:], p)), z)
        Qxx += Hz[:nx, :nx]
        Qux += Hz[nx:, :nx]
        Quu += Hz[nx:, nx:]
    Quu = 0.5 * (Quu + Quu.T)
    Quu_reg = Quu + mu * ca.SX.eye(nu)
    L, bad = cholesky(Quu_reg)
    box = input_box(model, u)
    if any(box.has_lo) or any(box.has_hi):
        k, free, L_free = box_qp(Quu_reg, Qu, box, config.qp_method, config.qp_iterations)
        K = -cholesky_solve(L_free, ca.repmat(free, 1, nx) * Qux)
    else:
        k = -cholesky_solve(L, Qu)
        K = -cholesky_solve(L, Qux)
    Quu_k = Quu @ k
    Vx_new = Qx + K.T @ (Quu_k + Qu) + Qux.T @ k
    # V_xx = Q_xx + K'Q_uu K + K'Q_ux + Q_ux'K = Q_xx + K'(Q_uu K + Q_ux) + Q_ux'K, symmetric:
    # only its lower triangle is computed
    M = Quu @ K + Qux
    Vxx_new = symmetric(
        nx, lambda i, j: Qxx[i, j] + ca.dot(K[:, i], M[:, j]) + ca.dot(Qux[:, i], K[:, j])
    )
    acc_new = acc + ca.vertcat(l, ca.dot(k, Qu), 0.5 * ca.dot(k, Quu_k), bad)
    return ca.Function(
        "ilqg_backward_step",
        [Vx, Vxx, acc, x, u, r, p, mu],
        [Vx_new, Vxx_new, acc_new, k, K],
        ["Vx", "Vxx", "acc", "x", "u", "r", "p", "mu"],
        ["Vx_out", "Vxx_out", "acc_out", "k", "K"],
    )


def forward_step_function(model: DiscreteModel, cost: Cost) -> ca.Function:
    """One forward-pass step: ``(s = [x̂; J] (nx+1,), x, u, k, K, r, p, a) -> (s', u_new)``."""
    nx, nu = model.nx, model.nu
    s = ca.SX.sym("s", nx + 1)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    k = ca.SX.sym("k", nu)
    K = ca.SX.sym("K", nu, nx)
    r = ca.SX.sym("r", cost.nr)
    p = ca.SX.sym("p", model.np)
    a = ca.SX.sym("a")
    x_hat = s[:nx]
    u_new = input_box(model).clip(u + a * k + K @ (x_hat - x))
    s_next = ca.vertcat(model.F(x_hat, u_new, p), s[nx] + cost.running(x_hat, u_new, r))
    return ca.Function(
        "ilqg_forward_step",
        [s, x, u, k, K, r, p, a],
        [s_next, u_new],
        ["s", "x", "u", "k", "K", "r", "p", "a"],
        ["s_next", "u_new"],
    )


def iteration_function(
    model: DiscreteModel, cost: Cost, horizon: int, config: ILQGConfig
) -> ca.Function:
    """One whole iLQG iteration as a single CasADi function.

    ``(x0 (nx,), U (nu, H), R (nr, H+1), p (np,), mu) ->`` ::

        X    (nx, H+1)        nominal rollout of U from x0
        info (4,)             [nominal cost, dV1, dV2, non-positive-definite pivots]
        K    (nu, nx H)       feedback gains, step-major
        Xa   (nx, H na)       candidate states 1..H per line-search step
        Ua   (nu, H na)       candidate controls per line-search step
        Ja   (1, na)          candidate costs

    (CasADi's column layout; ``na = len(config.line_search_steps)``). All
    outputs are dense.
    """
    nx, nu, nr, H = model.nx, model.nu, cost.nr, horizon
    alphas = config.line_search_steps
    x0 = ca.MX.sym("x0", nx)
    U = ca.MX.sym("U", nu, H)
    R = ca.MX.sym("R", nr, H + 1)
    p = ca.MX.sym("p", model.np)
    mu = ca.MX.sym("mu")

    X = ca.horzcat(x0, model.F.mapaccum("ilqg_rollout", H, [0], [0])(x0, U, p))
    lf, lfx, lfxx = cost.terminal_derivatives()(X[:, H], R[:, H])
    rev = list(range(H - 1, -1, -1))
    backward = backward_step_function(model, cost, config).mapaccum(
        "ilqg_backward", H, [0, 1, 2], [0, 1, 2]
    )
    acc0 = ca.vertcat(lf, ca.MX.zeros(3))
    _, _, acc, k_rev, K_rev = backward(lfx, lfxx, acc0, X[:, rev], U[:, rev], R[:, rev], p, mu)
    k = k_rev[:, rev]
    K = K_rev[:, [t * nx + i for t in rev for i in range(nx)]]

    s0 = ca.MX.sym("s0", nx + 1)
    Xn = ca.MX.sym("Xn", nx, H)
    Un = ca.MX.sym("Un", nu, H)
    kn = ca.MX.sym("kn", nu, H)
    Kn = ca.MX.sym("Kn", nu, nx * H)
    Rn = ca.MX.sym("Rn", nr, H + 1)
    pn = ca.MX.sym("pn", model.np)
    a = ca.MX.sym("a")
    rollout = forward_step_function(model, cost).mapaccum("ilqg_forward", H, [0], [0])
    S, U_new = rollout(s0, Xn, Un, kn, Kn, Rn[:, :H], pn, a)
    J = S[nx, H - 1] + cost.terminal(S[:nx, H - 1], Rn[:, H])
    single = ca.Function(
        "ilqg_line_search", [s0, Xn, Un, kn, Kn, Rn, pn, a], [S[:nx, :], U_new, J]
    )
    search = single.map("ilqg_line_search_all", "serial", len(alphas), list(range(7)), [])
    Xa, Ua, Ja = search(
        ca.vertcat(x0, 0), X[:, :H], U, k, K, R, p, ca.DM(np.asarray(alphas)).T
    )
    info = ca.vertcat(acc[0, H - 1], acc[1, H - 1], acc[2, H - 1], acc[3, H - 1])
    outputs = [X, info, K, Xa, Ua, Ja]
    return ca.Function(
        "ilqg_iteration",
        [x0, U, R, p, mu],
        [ca.densify(o) for o in outputs],
        ["x0", "U", "R", "p", "mu"],
        ["X", "info", "K", "Xa", "Ua", "Ja"],
    )


# ------------------------------------------------------------------ the controller
# In-process memo of built iteration functions: evaluations build one ILQG per trial, and
# building the SX graph (~0.2 s for the quadcopter) dominates otherwise. The key holds the
# model's F and the cost themselves (not only their ids) so they stay alive.
_BUILT: dict[tuple, tuple] = {}


def _built_iteration(model: DiscreteModel, cost: Cost, horizon: int, config: ILQGConfig):
    """``(iteration Function, CompileResult)`` for these settings, built once per process."""
    key = (id(model.F), id(cost), horizon, config)
    if key in _BUILT:
        _, _, function, result = _BUILT[key]
        return function, dataclasses.replace(result, seconds=0.0, cached=True)
    function = iteration_function(model, cost, horizon, config)
    result = compile_function(function, config.compile)
    _BUILT[key] = (model.F, cost, function, result)
    return function, result


class ILQG(Planner):
    """Control-limited iLQG / DDP planner (the problem: :mod:`octoolbox.controllers.ilqg`).

    Parameters
    ----------
    model : DiscreteModel
        The controller's model ``x_next = F(x, u, p)``; its parameters
        ``model.p`` and input bounds are used.
    cost : Cost
        Running and terminal cost; ``cost.nx, cost.nu`` must match the model.
    horizon : int
        Number of control steps ``H`` >= 1.
    config : ILQGConfig

    Attributes
    ----------
    horizon, nu, nx : int
    dt : float
        The model's sampling interval [s]; simulating at another one raises ``ValueError``.
    compile_seconds : float
        Time spent compiling native code when this planner was built [s]
        (0 when the library came from the disk cache or no compiler is used).
    native : bool
        The iteration runs compiled C code (else the CasADi VM).
    function : casadi.Function
        The iteration program :func:`iteration_function` (uncompiled).
    regularization : float
        The current Levenberg-Marquardt ``mu``.
    """

    def __init__(
        self,
        model: DiscreteModel,
        cost: Cost,
        horizon: int,
        config: ILQGConfig | None = None,
    ) -> None:
        if not isinstance(model, DiscreteModel):
            raise TypeError(f"model must be a DiscreteModel; got {type(model).__name__}")
        if not isinstance(cost, Cost):
            raise TypeError(f"cost must be a Cost; got {type(cost).__name__}")
        if (cost.nx, cost.nu) != (model.nx, model.nu):
            raise ValueError(
                f"cost is for nx={cost.nx}, nu={cost.nu} but the model has nx={model.nx}, "
                f"nu={model.nu}"
            )
        config = ILQGConfig() if config is None else config
        if not isinstance(config, ILQGConfig):
            raise TypeError(f"config must be an ILQGConfig; got {type(config).__name__}")
        self.model = model
        self.cost = cost
        self.horizon = check_int(horizon, "horizon", 1)
        self.config = config
        self.nx, self.nu = model.nx, model.nu
        self.function, result = _built_iteration(model, cost, self.horizon, config)
        self.native = result.native
        self.compile_seconds = result.seconds
        self._alpha_list = list(config.line_search_steps)
        self._setup_buffer(result.function)
        self.reset()

    # ------------------------------------------------------------------ call plumbing
    def _setup_buffer(self, fn: ca.Function) -> None:
        """Preallocate numpy arrays in CasADi's layout and bind them to a call buffer."""
        H, nx, nu, na = self.horizon, self.nx, self.nu, len(self._alpha_list)
        # numpy (rows, cols) C-order == CasADi (cols, rows) column-major
        self._in = [
            np.zeros(nx),
            np.zeros((H, nu)),
            np.zeros((H + 1, self.cost.nr)),
            np.asarray(self.model.p, float).copy(),
            np.zeros(1),
        ]
        self._out = [
            np.zeros((H + 1, nx)),
            np.zeros(4),
            np.zeros((H, nx, nu)),
            np.zeros((na, H, nx)),
            np.zeros((na, H, nu)),
            np.zeros(na),
        ]
        self._buffer, self._eval = fn.buffer()
        for i, arr in enumerate(self._in):
            if arr.size:
                self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._out):
            self._buffer.set_res(i, memoryview(arr))

    def _iterate(self, x: np.ndarray, U: np.ndarray, R: np.ndarray, mu: float) -> None:
        self._in[0][:] = x
        self._in[1][:] = U
        self._in[2][:] = R
        self._in[4][0] = mu
        self._eval()

    # ------------------------------------------------------------------ public API
    @property
    def dt(self) -> float:
        """Sampling interval [s] of the model (simulations must use the same)."""
        return self.model.dt

    def default_inputs(self) -> np.ndarray:
        """Initial guess ``(H, nu)``: the cost's reference input when it has one.

        The ``u`` part of ``cost.default_reference`` (when the reference is
        ``[x_ref, u_ref]``, ``nr = nx + nu``, e.g. the hover thrust), else the
        midpoint of finite bounds (0 on an open side), clipped to the bounds.
        """
        lo, hi = self.model.u_min, self.model.u_max
        u = self.cost.reference_input
        if u is None:
            both = np.isfinite(lo) & np.isfinite(hi)  # (no inf - inf on an open side)
            u = 0.5 * (np.where(both, lo, 0.0) + np.where(both, hi, 0.0))
        return np.tile(np.clip(u, lo, hi), (self.horizon, 1))

    def reset(self, seed: int | None = None) -> None:
        """Restore the regularization schedule (iLQG is deterministic; ``seed`` is unused)."""
        self.regularization = self.config.regularization_init
        self._mu_step = 1.0

    def plan(self, x: Any, U_init: Any = None, reference: Any = None) -> Plan:
        """Optimize the control sequence from state ``x``.

        Parameters
        ----------
        x : array_like, shape (nx,)
            Current state; must be finite.
        U_init : array_like, shape (H, nu), optional
            Initial controls (clipped to the bounds); :meth:`default_inputs`
            when omitted.
        reference : array_like, shape (H+1, nr), optional
            Cost references for steps 0..H; the cost's default otherwise.

        Returns
        -------
        Plan
            ``inputs (H, nu)`` within the bounds, ``states (H+1, nx)``,
            predicted ``cost``, ``status`` (a
            :class:`~octoolbox.controllers.base.PlanStatus`; ``success`` unless a
            "kept last good plan" status),
            ``iterations``, ``solve_time`` [s] and ``gains (H, nu, nx)``.
            Never contains NaN.
        """
        start = time.perf_counter()
        x = as_vector(x, "x", self.nx)
        if U_init is None:
            U = self.default_inputs()
        else:
            U = np.clip(as_matrix(U_init, "U_init", (self.horizon, self.nu)), *self._bounds)
        R = self.cost.references(self.horizon, reference)
        U, X, J, K, status, iterations = self._optimize(x, U, R)
        return Plan(U, X, J, status, iterations, time.perf_counter() - start, K)

    @property
    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.model.u_min, self.model.u_max

    # ------------------------------------------------------------------ the iteration
    def _optimize(self, x: np.ndarray, U: np.ndarray, R: np.ndarray):
        cfg = self.config
        out = self._out
        self._iterate(x, U, R, self.regularization)
        X = out[0].copy()
        J = float(out[1][0])
        if not (math.isfinite(J) and np.isfinite(X).all()):
            return self._nominal_trouble(x, R)
        K = None
        status = PlanStatus.MAX_ITERATIONS
        iterations = 0
        evaluated = True  # the call above already evaluated the first iteration
        while iterations < cfg.max_iterations:
            if not evaluated:
                self._iterate(x, U, R, self.regularization)
            evaluated = False
            J_nominal, dV1, dV2, bad = out[1].tolist()
            if bad != 0:  # Q_uu + mu I not positive definite: raise mu, redo the backward pass
                if not self._increase():
                    status = PlanStatus.REGULARIZATION_EXCEEDED
                    break
                continue
            iterations += 1
            K = out[2].transpose(0, 2, 1).copy()
            expected = -(dV1 + dV2)
            if not expected >= cfg.tolerance * (1 + abs(J_nominal)):  # also catches NaN
                self._decrease()
                status = PlanStatus.CONVERGED
                break
            best = self._select_step(J_nominal, dV1, dV2)
            if best is None:
                if not self._increase():
                    status = PlanStatus.NO_DESCENT
                    break
                continue
            U = out[4][best].copy()
            X = np.empty((self.horizon + 1, self.nx))
            X[0] = x
            X[1:] = out[3][best]
            J = float(out[5][best])
            self._decrease()
            if J_nominal - J < cfg.tolerance * (1 + abs(J_nominal)):
                status = PlanStatus.CONVERGED
                break
        if K is None or not np.isfinite(K).all():
            K = np.zeros((self.horizon, self.nu, self.nx))
        return U, X, J, K, status, iterations

    def _select_step(self, J: float, dV1: float, dV2: float) -> int | None:
        """Index of the largest accepted line-search step, or ``None``.

        Accepted: finite candidate whose ratio of actual to expected reduction
        ``(J - J_a) / -(a dV1 + a^2 dV2)`` lies in ``acceptance_ratio`` (the sign
        of the actual reduction when none is expected).
        """
        low, high = self.config.acceptance_ratio
        for i, (a, J_a) in enumerate(zip(self._alpha_list, self._out[5].tolist(), strict=True)):
            if not math.isfinite(J_a):
                continue
            expected = -(a * dV1 + a * a * dV2)
            actual = J - J_a
            ratio = actual / expected if expected > 0 else float(np.sign(actual))
            if low < ratio <= high and np.isfinite(self._out[3][i]).all():
                return i
        return None

    def _nominal_trouble(self, x: np.ndarray, R: np.ndarray):
        """The rollout of ``U`` is not finite: fall back to the default inputs."""
        fallback = self.default_inputs()
        self._iterate(x, fallback, R, self.regularization)
        X, J = self._out[0].copy(), float(self._out[1][0])
        K = np.zeros((self.horizon, self.nu, self.nx))
        if np.isfinite(J) and np.all(np.isfinite(X)):
            status = PlanStatus.NON_FINITE_WARM_START
            return fallback, X, J, K, status, 0
        status = PlanStatus.NON_FINITE_ROLLOUT
        return fallback, np.tile(x, (self.horizon + 1, 1)), math.inf, K, status, 0

    def _increase(self) -> bool:
        """Grow ``mu`` (Tassa et al. 2012); ``False`` when it passes the maximum."""
        cfg = self.config
        self._mu_step = max(self._mu_step * cfg.regularization_factor, cfg.regularization_factor)
        self.regularization = max(self.regularization * self._mu_step, cfg.regularization_min)
        if self.regularization > cfg.regularization_max:
            self.regularization = cfg.regularization_max
            return False
        return True

    def _decrease(self) -> None:
        cfg = self.config
        factor = cfg.regularization_factor
        self._mu_step = min(self._mu_step / factor, 1 / factor)
        keep = self.regularization > cfg.regularization_min
        self.regularization = self.regularization * self._mu_step if keep else 0.0

    def __repr__(self) -> str:
        return (
            f"ILQG(model={self.model!r}, horizon={self.horizon}, native={self.native}, "
            f"second_order={self.config.second_order})"
        )


__all__ = [
    "ILQG",
    "ILQGConfig",
    "backward_step_function",
    "forward_step_function",
    "iteration_function",
]
