"""Model Predictive Path Integral control (MPPI), batched over independent experts.

The problem
-----------
From the state ``x_0`` and a baseline control sequence ``U = (u_0 .. u_{H-1})``,
MPPI samples ``K`` perturbed sequences ``V_k = clip(U + du_k)`` with
``du_k ~ N(0, nu Sigma)`` per step, rolls them out through the discrete model
``x_{j+1} = F(x_j, v_j)``, and scores each with the control-cost adjusted path
cost (paper, eq. ``cost``)::

    S_k = sum_{j<H} l(x_j, v_j, r_j) + lf(x_H, r_H)
          + lambda sum_{j<H} [ (u_j - u_ref_j)' Sigma^-1 du_j
                               + (1 - 1/nu)/2 du_j' Sigma^-1 du_j ]

where ``u_ref_j`` is the cost's reference input at step ``j`` (the ``u`` part
of ``r_j`` for a ``[x_ref, u_ref]`` cost, :attr:`Cost.reference_input`: the
hover thrust for the quadcopter) and 0 for any other cost (the cart-pole).

The update is the cost-weighted average of the perturbations (paper, eq.
``finalcontrol``)::

    u_j <- u_j + sum_k w_k du_{j,k},   w = softmax(-S / lambda)

computed with the minimum cost subtracted (a log-sum-exp softmax), so costs of
any size give finite weights.

Mapping to the paper's notation
-------------------------------
The paper samples the Brownian increment ``eps ~ N(0, 1)`` and perturbs the
control by ``eps / sqrt(dt)``; here ``du`` *is* that control perturbation, in
input units. With ``Sigma = I / dt`` (the covariance of ``eps / sqrt(dt)``)
and a per-step running cost ``l = q dt``, ``S_k`` above equals the paper's
``S~(tau_k) = sum_j q~ dt`` term by term: ``lambda u' Sigma^-1 du =
lambda u' (eps / sqrt(dt)) dt`` and ``lambda (1 - 1/nu)/2 du' Sigma^-1 du =
lambda (1 - 1/nu)/2 (eps' eps / dt) dt``. The paper's ``1/2 u' R u`` of the
baseline control is the same for all samples and cancels in the weights.
The exploration scale ``nu >= 1`` multiplies the sampling *covariance*
(Williams et al. 2017, "Information theoretic MPC"), which is the sampling
density the ``(1 - 1/nu)`` importance-sampling term corrects for. MPPI so
estimates the mean of ``exp(-(J(V) + lambda/2 (V - U_ref)' Sigma^-1 (V - U_ref)) /
lambda)``: the noise implies the control cost ``R = lambda Sigma^-1`` on
``u - u_ref`` on top of the user's cost. Centring it on the reference input
matters: centred on zero, with ``lambda = 10`` the pull towards zero thrust
outweighed the quadcopter's tracking cost and it fell. The default warm start
(:meth:`MPPI.default_inputs`) is likewise ``u_ref`` (hover), not zero.

With ``zero_noise_samples = n > 0`` the first ``n`` of the ``K`` samples are
``U`` itself (``du = 0``, no adjustment), so a good warm start is never
replaced by a noisier sample; the project's swing-up expert uses one.

Input bounds: sampled controls are clamped to ``[u_min, u_max]`` and the noise
is *recomputed* after clamping (``du = V - U``), both in the cost adjustment
and in the update; the update is then the convex combination ``sum_k w_k V_k``
of feasible sequences, so the plan respects the bounds.

Implementation
--------------
The maths are the pure torch functions of :mod:`octoolbox.controllers.path_integral`
(sampling, cost adjustment, weights, update), which work with arbitrary torch dynamics
and costs and are differentiable (PI-Net uses them with learned networks). This module
holds the controller around them: :class:`MPPI` runs
``E`` independent controllers as one tensor program over ``(E, K, H, nu)``
samples, stored expert-major as ``(E, H, nu, K)``. Its rollout is a single
CasADi function of ``(x_0, V, references)`` that unrolls the model and cost
over the horizon (nominal parameters inlined and folded, common
subexpressions merged), lowered once by :mod:`octoolbox.lowering`: to
compiled SIMD C on the CPU (the default where a C compiler is found; one call
per expert reads its ``(K, H nu)`` samples in place and writes a preallocated
cost buffer), to numpy code (``rollout="numpy"``, and the CPU fallback
without a compiler) or to torch code (CUDA, and ``rollout="torch"``);
``compile=True`` passes the torch rollout through :func:`torch.compile`. The
sampling, the cost adjustment and the update stay torch operations. With
``nu_scale = 1`` the adjustment is linear in ``du`` and the update is the
convex combination ``sum_k w_k V_k``, so ``du`` is never formed. All
randomness comes from one ``torch.Generator`` per expert, so expert ``e`` of a
batch seeded ``s_1 .. s_E`` plans exactly like a single controller seeded ``s_e``.

Threads: :func:`torch_threads` runs a block with a given number of torch intra-op
threads; the toolbox's MPPI evaluations use one (measurements in docs/benchmarks.md).

torch is imported by this module and :mod:`~octoolbox.controllers.path_integral` only;
``import octoolbox`` does not load it. Without
torch installed, importing this module raises an ``ImportError`` that says
``pip install 'octoolbox[learn]'``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import casadi as ca
import numpy as np

try:
    import torch
except ImportError as exc:  # the core installs without torch; MPPI is in the `learn` extra
    from octoolbox.checks import missing_torch

    raise missing_torch("MPPI (octoolbox.controllers.mppi)") from exc

from octoolbox.checks import as_matrix, check_choice, check_int, check_positive
from octoolbox.controllers.base import BatchMPC, BatchPlanner, Plan, Planner, PlanStatus
from octoolbox.controllers.path_integral import (
    color_noise,
    mppi_update,
    path_cost_adjustment,
    smooth_noise,
    softmin_weights,
)
from octoolbox.lowering import lower
from octoolbox.lowering.native import NativeFunction
from octoolbox.model.costs import Cost, input_references
from octoolbox.model.plant import DiscreteModel

DTYPES = {"float32": torch.float32, "float64": torch.float64}
ROLLOUTS = ("auto", "c", "numpy", "torch")


# ============================================================================ configuration
@dataclasses.dataclass(frozen=True)
class MPPIConfig:
    """Settings of an MPPI controller (validated on construction).

    See :mod:`octoolbox.controllers.mppi` for the exact problem and the mapping of
    ``temperature`` (the paper's ``lambda``), ``nu_scale``, ``noise_std`` and ``dt`` to the
    paper.
    """

    samples: int = 1000
    """Number ``K`` of sampled control sequences per expert and iteration, >= 1."""
    horizon: int | None = None
    """Horizon ``H`` in steps; ``None`` takes the ``horizon`` given to :class:`MPPI`."""
    temperature: float = 1.0
    """Temperature ``lambda`` > 0 [cost units] of the paper: smaller averages over fewer,
    better samples."""
    nu_scale: float = 1.0
    """Exploration scale ``nu >= 1`` of the paper: the sampling covariance is ``nu Sigma``."""
    noise_std: Any = 1.0
    """``Sigma``: a scalar or ``(nu,)`` per-input standard deviation [input units], or a
    symmetric positive definite ``(nu, nu)`` covariance [input units^2]."""
    dt: float | None = None
    """``None``: ``noise_std`` is the std of the control perturbation ``du`` itself.
    A number [s]: ``noise_std`` is read in the paper's units, as the std of ``eps`` whose
    control perturbation is ``eps / sqrt(dt)`` (so ``Sigma`` is divided by ``dt``)."""
    smoothing: float = 0.0
    """Low-pass factor ``a`` in ``[0, 1)`` of the noise along the horizon,
    ``z_j = a z_{j-1} + sqrt(1 - a^2) n_j`` (marginal covariance unchanged; the cost
    adjustment then uses the marginal ``Sigma``, an approximation). 0 = white noise."""
    device: str = "cpu"
    """torch device of the samples (``"cpu"``, ``"cuda"``, ``"cuda:1"``)."""
    dtype: str = "float32"
    """Floating type of the samples and rollouts: ``"float32"`` or ``"float64"``."""
    zero_noise_samples: int = 0
    """How many of the ``K`` samples are the baseline itself (perturbation 0), so a
    good warm start is never lost to sampling noise; 0 is plain MPPI."""
    iterations: int = 1
    """Number ``U`` of sample-and-update passes per call from the same state, >= 1."""
    compile: bool = False
    """Pass the torch rollout through ``torch.compile`` (the first call compiles)."""
    rollout: str = "auto"
    """Rollout code: ``"c"`` (compiled SIMD C, CPU only), ``"numpy"`` (CPU only),
    ``"torch"``, or ``"auto"`` = C on CPU unless ``compile`` (numpy, with a one-line
    notice, where no C compiler is found), torch otherwise."""

    def __post_init__(self) -> None:
        check_int(self.samples, "samples", 1)
        if self.horizon is not None:
            check_int(self.horizon, "horizon", 1)
        object.__setattr__(self, "temperature", check_positive(self.temperature, "temperature"))
        nu = check_positive(self.nu_scale, "nu_scale")
        if nu < 1.0:
            raise ValueError(f"nu_scale must be >= 1 (the paper's nu); got {self.nu_scale!r}")
        object.__setattr__(self, "nu_scale", nu)
        object.__setattr__(self, "noise_std", _normalize_noise(self.noise_std))
        if self.dt is not None:
            object.__setattr__(self, "dt", check_positive(self.dt, "dt"))
        a = float(self.smoothing)
        if not (np.isfinite(a) and 0.0 <= a < 1.0):
            raise ValueError(f"smoothing must be in [0, 1); got {self.smoothing!r}")
        object.__setattr__(self, "smoothing", a)
        check_choice(self.dtype, "dtype", DTYPES)
        try:
            torch.device(self.device)
        except (RuntimeError, TypeError) as exc:
            raise ValueError(f"device must be a torch device string; got {self.device!r}") from exc
        check_int(self.iterations, "iterations", 1)
        check_int(self.zero_noise_samples, "zero_noise_samples", 0)
        if self.zero_noise_samples >= self.samples:
            raise ValueError(
                f"zero_noise_samples must be < samples={self.samples};"
                f" got {self.zero_noise_samples}"
            )
        if not isinstance(self.compile, bool):
            raise TypeError(f"compile must be a bool; got {self.compile!r}")
        check_choice(self.rollout, "rollout", ROLLOUTS)
        if self.rollout in ("c", "numpy") and torch.device(self.device).type != "cpu":
            raise ValueError(f"rollout={self.rollout!r} needs device 'cpu'; got {self.device!r}")
        if self.rollout in ("c", "numpy") and self.compile:
            raise ValueError("compile=True compiles the torch rollout; use rollout='torch'")

    def replace(self, **changes: Any) -> MPPIConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    @property
    def torch_dtype(self) -> torch.dtype:
        """The ``torch.dtype`` named by ``dtype``."""
        return DTYPES[self.dtype]

    @property
    def rollout_backend(self) -> str:
        """The :func:`~octoolbox.lowering.lower` backend of the rollout: ``"auto"`` (C where
        a compiler is found, else numpy), ``"c"``, ``"numpy"`` or ``"torch"``."""
        if self.rollout != "auto":
            return self.rollout
        on_cpu = torch.device(self.device).type == "cpu"
        return "auto" if on_cpu and not self.compile else "torch"

    def covariance(self, nu: int) -> np.ndarray:
        """``Sigma (nu, nu)`` [input units^2] of the control perturbation, before ``nu_scale``."""
        std = np.asarray(self.noise_std, float)
        if std.ndim == 2:
            if std.shape != (nu, nu):
                raise ValueError(f"noise_std covariance must be ({nu}, {nu}); got {std.shape}")
            cov = std
        else:
            std = np.broadcast_to(std, (nu,)) if std.ndim == 0 or std.size == 1 else std
            if std.shape != (nu,):
                raise ValueError(f"noise_std must be a scalar or ({nu},); got shape {std.shape}")
            cov = np.diag(std**2)
        return cov / self.dt if self.dt is not None else cov.copy()


def _normalize_noise(value: Any) -> float | tuple:
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"noise_std must be numeric; got {value!r}") from exc
    if arr.ndim > 2 or not np.all(np.isfinite(arr)) or arr.size == 0:
        raise ValueError(
            "noise_std must be a finite scalar, (nu,) stds or an (nu, nu) covariance;"
            f" got {value!r}"
        )
    if arr.ndim < 2:
        if np.any(arr <= 0):
            raise ValueError(f"noise_std must be > 0; got {value!r}")
        return float(arr) if arr.ndim == 0 else tuple(float(v) for v in arr)
    if arr.shape[0] != arr.shape[1] or not np.allclose(arr, arr.T):
        raise ValueError(f"a noise covariance must be square and symmetric; got {value!r}")
    if np.any(np.linalg.eigvalsh(arr) <= 0):
        raise ValueError(f"a noise covariance must be positive definite; got {value!r}")
    return tuple(tuple(float(v) for v in row) for row in arr)


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run a block with ``torch.set_num_threads(n)`` and restore the setting after.

    ``None`` leaves the setting alone. The toolbox's MPPI evaluations run with one
    thread (why: docs/benchmarks.md, "Thread setting").
    """
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


# ============================================================================ fused rollout
def horizon_cost_function(
    model: DiscreteModel, cost: Cost, horizon: int, params: Any = None
) -> ca.Function:
    """CasADi ``(x0 (nx,), V (H nu,), R ((H+1) nr,)) -> S`` of one rollout.

    ``V`` is time-major (``V[j nu + i]`` is input ``i`` at step ``j``), ``R`` the
    references likewise. The model parameters (default: the model's nominal
    ``p``) are inlined as constants so they fold, and common subexpressions are
    merged (e.g. the ``cos(theta)`` of the cost and of the next RK4 stage).
    """
    nx, nu, nr = model.nx, model.nu, cost.nr
    p = model.p if params is None else np.asarray(params, float)
    x0 = ca.SX.sym("x0", nx)
    V = ca.SX.sym("V", horizon * nu)
    R = ca.SX.sym("R", (horizon + 1) * nr)
    x = x0
    total = ca.SX(0)
    for j in range(horizon):
        v = V[j * nu : (j + 1) * nu]
        r = R[j * nr : (j + 1) * nr]
        total = total + cost.running(x, v, r)
        x = model.F(x, v, p)
    total = total + cost.terminal(x, R[horizon * nr :])
    return ca.Function("mppi_path_cost", [x0, V, R], [ca.cse(total)], ["x0", "V", "R"], ["S"])


# ============================================================================ the controller
class MPPI(Planner, BatchPlanner):
    """``E`` independent MPPI controllers stepped as one tensor computation.

    Parameters
    ----------
    model : DiscreteModel
        The controller's (nominal) model ``x_next = F(x, u, p)``; its bounds clamp samples.
    cost : Cost
        Running and terminal cost ``l(x, u, r)``, ``lf(x, r)``.
    horizon : int, optional
        ``H`` in steps; may instead come from ``config.horizon``.
    config : MPPIConfig, optional
    batch : int
        Number ``E`` of independent controllers (batch rows of :meth:`plan_batch`; the
        paper's parallel experts).
    seed : int or sequence of E ints
        Initial seeds (see :meth:`reset`).

    Attributes
    ----------
    horizon, nu, nx, batch : int
    dt : float
        The model's sampling interval [s]; simulating at another one raises ``ValueError``.
    last_status : tuple of PlanStatus
        Per expert, the status of the last call (``"max_iterations"`` or a trouble note).
    failures : int
        Number of (expert, call) pairs whose samples all had non-finite costs, since
        the last reseed.

    Notes
    -----
    :meth:`plan` (E = 1) follows the sequence-controller protocol, so
    ``MPC(MPPI(...))`` is a receding-horizon controller; :meth:`controller`
    gives the batch controller for :func:`octoolbox.simulation.simulate_batch`.
    """

    def __init__(
        self,
        model: DiscreteModel,
        cost: Cost,
        horizon: int | None = None,
        config: MPPIConfig | None = None,
        batch: int = 1,
        seed: int | Sequence[int] = 0,
    ) -> None:
        config = MPPIConfig() if config is None else config
        if not isinstance(config, MPPIConfig):
            raise TypeError(f"config must be an MPPIConfig; got {type(config).__name__}")
        if not isinstance(model, DiscreteModel):
            raise TypeError(f"model must be a DiscreteModel; got {type(model).__name__}")
        if not isinstance(cost, Cost):
            raise TypeError(f"cost must be a Cost; got {type(cost).__name__}")
        if cost.nx != model.nx or cost.nu != model.nu:
            raise ValueError(
                f"cost is for nx={cost.nx}, nu={cost.nu} but the model has nx={model.nx},"
                f" nu={model.nu}"
            )
        if horizon is None and config.horizon is None:
            raise ValueError("give horizon, or set config.horizon")
        if horizon is not None and config.horizon is not None and horizon != config.horizon:
            raise ValueError(f"horizon={horizon!r} disagrees with config.horizon={config.horizon}")
        self.horizon = check_int(horizon if horizon is not None else config.horizon, "horizon", 1)
        self.batch = check_int(batch, "batch", 1)
        self.config = config
        self.model = model
        self.cost = cost
        self.nx, self.nu, self.nr = model.nx, model.nu, cost.nr
        self.device = torch.device(config.device)
        self.dtype = config.torch_dtype
        tk = {"dtype": self.dtype, "device": self.device}
        cov = config.covariance(self.nu)
        self._sigma_inv = torch.as_tensor(np.linalg.inv(cov), **tk)
        self._chol = torch.as_tensor(np.linalg.cholesky(config.nu_scale * cov), **tk)
        self._u_min = torch.as_tensor(model.u_min, **tk)
        self._u_max = torch.as_tensor(model.u_max, **tk)
        self._bounded = bool(np.isfinite(model.u_min).any() or np.isfinite(model.u_max).any())
        self._scalar_bounds = (float(model.u_min[0]), float(model.u_max[0]))
        self._backend = config.rollout_backend
        self._cost_fn = horizon_cost_function(model, cost, self.horizon)
        self._kernel = lower(self._cost_fn, self._backend)
        # compile now (or load from the disk cache), not in the first solve
        self._native = (isinstance(self._kernel, NativeFunction)
                        and self._kernel.kernel(config.dtype) is not None)
        self._S_out = np.empty((self.batch, config.samples, 1), config.dtype)
        self._torch_rollout: Callable[..., torch.Tensor] | None = None
        if self._backend == "torch":
            kernel = self._kernel

            def rollout(X: torch.Tensor, Vt: torch.Tensor, R: Any) -> torch.Tensor:
                return kernel(X, Vt, R)[0]

            self._torch_rollout = (
                torch.compile(rollout, dynamic=False) if config.compile else rollout
            )
        self.failures = 0
        self.last_status: tuple[PlanStatus, ...] = (PlanStatus.MAX_ITERATIONS,) * self.batch
        self._generators = [torch.Generator(device=self.device) for _ in range(self.batch)]
        self.reset(seed)

    # ------------------------------------------------------------------ protocol
    def default_inputs(self) -> np.ndarray:
        """Initial sequence ``(H, nu)``: the cost's reference input
        (:attr:`Cost.reference_input`, e.g. the hover thrust), else zeros, clamped to
        the input bounds."""
        u = self.cost.reference_input
        u = np.zeros(self.nu) if u is None else u
        return np.tile(np.clip(u, self.model.u_min, self.model.u_max), (self.horizon, 1))

    def reset(self, seed: int | Sequence[int] | None = None) -> None:
        """Reseed the experts' generators.

        Parameters
        ----------
        seed : int, sequence of E ints, or None
            A sequence seeds expert ``e`` with ``seed[e]``; an int ``s`` seeds
            expert ``e`` with ``s + e``; ``None`` keeps the generators' state.
        """
        if seed is None:
            return
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + e for e in range(self.batch)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != self.batch:
                raise ValueError(f"need {self.batch} seeds (one per expert); got {len(seeds)}")
        for g, s in zip(self._generators, seeds, strict=True):
            g.manual_seed(s)
        self.failures = 0

    def plan(self, x: Any, U_init: Any = None, reference: Any = None) -> Plan:
        """One MPPI solve from ``x (nx,)`` (the E = 1 sequence-controller interface).

        Parameters
        ----------
        x : array_like, shape (nx,)
            Current state; NaN or infinite entries raise ``ValueError``.
        U_init : array_like, shape (H, nu), optional
            Baseline sequence (warm start); default :meth:`default_inputs`.
        reference : array_like, shape (H+1, nr), optional
            Cost references; default the cost's constant reference.

        Returns
        -------
        Plan
            ``inputs (H, nu)``, the model's ``states (H+1, nx)`` under them, their
            cost (without the noise terms), ``status`` ``"max_iterations"`` or, when
            every sample's cost was non-finite, the kept ``U_init`` with status
            ``"kept last good plan: all sample costs non-finite"``.
        """
        if self.batch != 1:
            raise ValueError(
                f"plan() is for batch=1; this MPPI has batch={self.batch}: use plan_batch"
            )
        start = time.perf_counter()
        x = self.model.plant.check_state(x, "x")
        U0 = None if U_init is None else as_matrix(U_init, "U_init", (self.horizon, self.nu))[None]
        ref = None if reference is None else self.cost.references(self.horizon, reference)
        if ref is None and self.nr:
            ref = self.cost.references(self.horizon)
        U = self.plan_batch(x[None], U0, ref)[0]
        X = self.model.rollout(x, U)
        R = np.zeros(0) if ref is None else ref.reshape(-1)
        J = float(self._cost_fn(x, U.reshape(-1), R)) if np.all(np.isfinite(X)) else math.inf
        return Plan(
            inputs=U,
            states=X,
            cost=float(J),
            status=self.last_status[0],
            iterations=self.config.iterations,
            solve_time=time.perf_counter() - start,
        )

    def plan_batch(self, X: Any, U_init: Any = None, reference: Any = None) -> np.ndarray:
        """One MPPI solve for every expert.

        Parameters
        ----------
        X : array_like, shape (E, nx)
            Expert states; non-finite entries raise ``ValueError``.
        U_init : array_like, shape (E, H, nu) or (H, nu), optional
            Baseline sequences; default :meth:`default_inputs` for all.
        reference : array_like, shape (E, H+1, nr) or (H+1, nr), optional
            Per-expert or shared cost references.

        Returns
        -------
        ndarray, shape (E, H, nu)
            New sequences (float64). An expert whose samples all had non-finite
            costs keeps its baseline; see ``last_status``.
        """
        E, H, nu = self.batch, self.horizon, self.nu
        X = as_matrix(X, "X", (E, self.nx))
        if U_init is None:
            U = np.tile(self.default_inputs(), (E, 1, 1))
        else:
            U = np.asarray(U_init, float)
            U = np.tile(U, (E, 1, 1)) if U.shape == (H, nu) else U
            U = as_matrix(U, "U_init", (E, H, nu))
        R = self._references(reference)
        tk = {"dtype": self.dtype, "device": self.device}
        Ut = self.plan_tensor(torch.as_tensor(X, **tk), torch.as_tensor(U, **tk), R)
        return Ut.detach().cpu().numpy().astype(float)

    def plan_tensor(
        self, X: torch.Tensor, U: torch.Tensor, R: torch.Tensor | np.ndarray | None = None
    ) -> torch.Tensor:
        """The core: ``config.iterations`` MPPI passes on tensors.

        Parameters
        ----------
        X : Tensor, shape (E, nx)
        U : Tensor, shape (E, H, nu)
            Clamped to the bounds first.
        R : Tensor or ndarray, shape (E, (H+1) nr) or ((H+1) nr,), optional
            Flattened time-major references (``None`` when ``nr = 0`` or default).

        Returns
        -------
        Tensor, shape (E, H, nu)
        """
        U = torch.clamp(U, self._u_min, self._u_max) if self._bounded else U
        U_ref = self._input_references(R)
        ok = torch.ones(self.batch, dtype=torch.bool, device=self.device)
        for _ in range(self.config.iterations):
            U, valid = self._iteration(X, U, R, U_ref)
            ok = ok & valid
        bad = (~ok).cpu().numpy()
        self.failures += int(bad.sum())
        self.last_status = tuple(
            PlanStatus.ALL_SAMPLES_NON_FINITE if b else PlanStatus.MAX_ITERATIONS for b in bad)
        return U

    @property
    def dt(self) -> float:
        """Sampling interval [s] of the model (simulations must use the same)."""
        return self.model.dt

    def controller(
        self, reference: Callable[[float, int], np.ndarray] | None = None,
        path_time: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> BatchMPC:
        """A batch controller over the ``E`` experts for ``simulate_batch``
        (:class:`~octoolbox.controllers.base.BatchMPC`; a reference only where the cost
        reads one)."""
        return BatchMPC(self, reference if self.nr > 0 else None, path_time)

    # ------------------------------------------------------------------ internals
    def _references(self, reference: Any) -> Any:
        if self.nr == 0:
            return None
        H1, nr, E = self.horizon + 1, self.nr, self.batch
        if reference is None:
            return np.tile(self.cost.default_reference, H1)
        R = np.asarray(reference, float)
        if R.shape == (H1, nr):
            return as_matrix(R, "reference", (H1, nr)).reshape(-1)
        return as_matrix(R, "reference", (E, H1, nr)).reshape(E, H1 * nr)

    def _input_references(self, R: Any) -> torch.Tensor | None:
        """``u_ref (E or 1, H, nu)`` of flattened references ``R``, or None (see module doc)."""
        if R is None or not self.nr:
            return None
        H1 = self.horizon + 1
        Rn = R.detach().cpu().numpy() if isinstance(R, torch.Tensor) else np.asarray(R)
        u_ref = input_references(self.cost, Rn.reshape(-1, H1, self.nr)[:, :-1])
        if u_ref is None:
            return None
        return torch.as_tensor(np.ascontiguousarray(u_ref), dtype=self.dtype, device=self.device)

    def _noise(self, std: float = 1.0) -> torch.Tensor:
        """Normal draws ``(E, H, nu, K)`` of standard deviation ``std``, expert ``e`` from
        its own generator (``std * torch.randn``, bit for bit)."""
        H, nu, K = self.horizon, self.nu, self.config.samples
        Z = torch.empty((self.batch, H, nu, K), dtype=self.dtype, device=self.device)
        for e, g in enumerate(self._generators):  # written in place: no stacking copy
            Z[e].normal_(0.0, std, generator=g)
        if self.config.zero_noise_samples:
            Z[..., : self.config.zero_noise_samples] = 0.0
        return Z

    def _iteration(
        self, X: torch.Tensor, U: torch.Tensor, R: Any, U_ref: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        nu = self.nu
        cfg = self.config
        # Expert-major sample layout (E, H, nu, K): every (expert, step, input) row is one
        # contiguous (K,) vector, which the compiled rollout reads in place.
        # V is built in place in the noise buffer: V = clip(U + L z).
        if nu == 1:  # L is a scalar: drawn at its scale
            V = smooth_noise(self._noise(float(self._chol[0, 0])), cfg.smoothing, 1)
        else:
            Z = smooth_noise(self._noise(), cfg.smoothing, 1)
            V = color_noise(Z, self._chol, 2, inplace=True)
        Ut = U.unsqueeze(-1)  # (E, H, nu, 1)
        V.add_(Ut)
        if self._bounded:
            if nu == 1:
                V.clamp_(*self._scalar_bounds)
            else:
                V = torch.maximum(
                    torch.minimum(V, self._u_max.view(1, 1, nu, 1)), self._u_min.view(1, 1, nu, 1)
                )
        S = self._rollout(X, V, R)
        Vk = V.permute(0, 3, 1, 2)  # (E, K, H, nu) view
        lam = cfg.temperature
        if cfg.nu_scale == 1.0:
            # The adjustment is linear in du = V - U and the update is the convex combination
            # sum_k w_k V_k (mppi_update with eps = V - U), so du is never formed.
            S = S + (
                path_cost_adjustment(U, Vk, lam, 1.0, self._sigma_inv, U_ref)
                - path_cost_adjustment(U, U.unsqueeze(-3), lam, 1.0, self._sigma_inv, U_ref)
            )
            w, valid = softmin_weights(S, lam)
            mixed = torch.einsum("...k,...khn->...hn", w, Vk)
            return torch.where(valid[:, None, None], mixed, U), valid
        eps = Vk - U.unsqueeze(-3)  # the perturbations after clamping
        S = S + path_cost_adjustment(U, eps, lam, cfg.nu_scale, self._sigma_inv, U_ref)
        return mppi_update(U, eps, S, lam), torch.isfinite(S).any(dim=-1)

    def _rollout(self, X: torch.Tensor, V: torch.Tensor, R: Any) -> torch.Tensor:
        """State path costs ``(E, K)`` of samples ``V (E, H, nu, K)`` from ``X (E, nx)``;
        NaN (a diverged rollout) becomes ``inf``."""
        E, K, HN = self.batch, self.config.samples, self.horizon * self.nu
        if R is not None:
            R = torch.as_tensor(R, dtype=self.dtype, device=self.device)
        if self._native:
            # one call per expert: its (K, H nu) samples are a transposed view of V[e],
            # its state and references are shared by the K samples (nothing is copied)
            Xn, Vn = X.cpu().numpy(), V.numpy()
            Rn = np.zeros(0, Vn.dtype) if R is None else R.cpu().numpy()
            for e in range(E):
                r = Rn if Rn.ndim == 1 else Rn[e]
                self._kernel(_shared(Xn[e]), Vn[e].reshape(HN, K).T, r, out=(self._S_out[e],))
            S = torch.from_numpy(self._S_out.reshape(E, K))
        else:
            Vrows = V.permute(0, 3, 1, 2).reshape(E * K, HN)  # (B, H nu); a view when E = 1
            X0 = _shared(X[0]) if E == 1 else X.repeat_interleave(K, dim=0)
            if R is not None and R.dim() == 2:
                R = R.repeat_interleave(K, dim=0)
            if self._torch_rollout is not None:
                S = self._torch_rollout(X0, Vrows, R)
            else:
                Rn = np.zeros(0, self._S_out.dtype) if R is None else R.cpu().numpy()
                (Sn,) = self._kernel(X0.cpu().numpy(), Vrows.numpy(), Rn)
                S = torch.from_numpy(Sn)
            S = S.reshape(E, K)
        return torch.where(torch.isnan(S), torch.full_like(S, math.inf), S)


def _shared(x: Any) -> Any:
    """One state ``(nx,)`` that all samples share, as the lowered kernels read it: a one-state
    plant's ``(1,)`` would be a batch of one state, so it goes as a scalar."""
    return x.reshape(()) if x.shape == (1,) else x




__all__ = [
    "MPPI",
    "MPPIConfig",
    "horizon_cost_function",
    "torch_threads",
]
