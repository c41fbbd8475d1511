"""The planner protocol, the ``Plan`` result and the receding-horizon shells.

A :class:`Planner` (iLQG, MPPI, a user's own) maps the current state and an initial
control sequence to a new sequence::

    plan = planner.plan(x (nx,), U_init (H, nu), reference (H+1, nr) or None)   # a Plan

A :class:`BatchPlanner` plans for ``B`` states at once::

    U = planner.plan_batch(X (B, nx), U_init (B, H, nu), reference (B, H+1, nr) or None)

MPPI is both (its ``batch`` independent experts); :class:`PlannerLoop` makes a batch
planner of any planner (iLQG's adapter). Both kinds state ``horizon``, ``nu``, ``dt``,
``default_inputs()`` and ``reset``, so the shells need no probing.

A :class:`BatchController` maps states ``X (B, nx)`` at times ``t (B,)`` to controls
``(B, nu)`` (what :func:`~octoolbox.simulation.simulate_batch` and the protocol's trials
take). :class:`RecedingHorizon` is the receding-horizon step, written once: it applies the
first control, then warm-starts the next solve with the plan shifted by one step and
padded with its last control (Alg. 2 of the paper). :class:`MPC` is it around one
planner, :class:`BatchMPC` around a batch planner; the imitation learner's policy
controller and its expert/learner mixer are it too.

``MPC(planner, offset_free=True)`` adds offset-free MPC with a constant input
disturbance (Muske & Badgwell 2002; Pannocchia & Rawlings 2003): the model is read as
``x_{k+1} = F(x_k, u_k + d)``, ``d`` is estimated from the model's one-step prediction
error, and the planner plans the model's input ``v = u + d``; see :class:`MPC`.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from octoolbox.model.plant import DiscreteModel, Plant


class PlanStatus(str, enum.Enum):
    """How a planning call ended. A ``str`` enum: each member equals its text.

    ``CONVERGED`` and ``MAX_ITERATIONS`` are successes (:attr:`Plan.success`); every other
    status kept the last good plan (or the warm start) because of the trouble it names.
    """

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    REGULARIZATION_EXCEEDED = "kept last good plan: regularization exceeded its maximum"
    NO_DESCENT = "kept last good plan: no line-search step reduced the cost"
    NON_FINITE_WARM_START = (
        "kept last good plan: non-finite rollout of U_init, used default inputs"
    )
    NON_FINITE_ROLLOUT = (
        "kept last good plan: non-finite model rollout from x; states are x repeated"
    )
    ALL_SAMPLES_NON_FINITE = "kept last good plan: all sample costs non-finite"

    @property
    def success(self) -> bool:
        """The solve ran as intended (converged or used its iterations)."""
        return self in (PlanStatus.CONVERGED, PlanStatus.MAX_ITERATIONS)


@dataclasses.dataclass(frozen=True)
class Plan:
    """The result of one planning call.

    Attributes
    ----------
    inputs : ndarray, shape (H, nu)
        Planned controls.
    states : ndarray, shape (H+1, nx)
        Predicted states under the controller's model.
    cost : float
        Predicted cost of the plan under the controller's cost.
    status : PlanStatus
        How the call ended (a ``str`` enum; a matching string is converted, another
        raises ``ValueError`` listing the allowed ones).
    iterations : int
        Solver iterations done.
    solve_time : float
        Wall time of the call [s].
    gains : ndarray, shape (H, nu, nx), optional
        Feedback gains (iLQG), ``None`` for sampling planners.
    """

    inputs: np.ndarray
    states: np.ndarray
    cost: float
    status: PlanStatus
    iterations: int
    solve_time: float
    gains: np.ndarray | None = None

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "status", PlanStatus(self.status))
        except ValueError:
            allowed = ", ".join(repr(s.value) for s in PlanStatus)
            raise ValueError(f"Plan status must be one of {allowed}; got {self.status!r}") from None

    @property
    def success(self) -> bool:
        """``True`` unless the planner kept an old plan because of trouble (see ``status``)."""
        return self.status.success

    @property
    def horizon(self) -> int:
        return int(self.inputs.shape[0])


class _Sequences(abc.ABC):
    """What both planner kinds state: ``model`` (a
    :class:`~octoolbox.model.plant.DiscreteModel`, or ``None`` for a planner without
    one), ``horizon`` ``H`` and ``nu``; ``dt`` and ``default_inputs`` follow from them
    unless a subclass says otherwise."""

    model: Any = None
    horizon: int
    nu: int

    @property
    def dt(self) -> float | None:
        """Sampling interval [s] the plans are for (the model's; ``None``: not stated)."""
        return None if self.model is None else float(self.model.dt)

    def default_inputs(self) -> np.ndarray:
        """The first warm start ``(H, nu)`` of an episode (zeros unless overridden)."""
        return np.zeros((self.horizon, self.nu))


class Planner(_Sequences):
    """A planner of one control sequence (module docstring): subclasses set ``horizon``,
    ``nu`` (and ``model`` where they have one) and implement :meth:`plan`."""

    def reset(self, seed: int | None = None) -> None:
        """Reseed (a stochastic planner) and forget solver state; nothing by default."""

    @abc.abstractmethod
    def plan(self, x: Any, U_init: Any = None, reference: Any = None) -> Plan:
        """The plan from state ``x (nx,)``, warm start ``U_init (H, nu)`` (``None``:
        :meth:`default_inputs`) and cost reference ``(H+1, nr)`` (``None``: none)."""


class BatchPlanner(_Sequences):
    """A planner of ``B`` control sequences at once (module docstring).

    Attributes
    ----------
    batch : int or None
        The ``B`` it plans for (MPPI's ``E`` experts), ``None`` for any.
    """

    batch: int | None = None

    def reset(self, seeds: Sequence[int] | None = None) -> None:
        """Reseed row ``b`` with ``seeds[b]`` and forget solver state (``None``: keep the
        generators); nothing by default."""

    @abc.abstractmethod
    def plan_batch(self, X: Any, U_init: Any = None, reference: Any = None) -> np.ndarray:
        """Plans ``(B, H, nu)`` from states ``X (B, nx)``, warm starts ``(B, H, nu)``
        (``None``: :meth:`default_inputs` each) and references ``(B, H+1, nr)``."""


class PlannerLoop(BatchPlanner):
    """A batch planner of one :class:`Planner`: its :meth:`Planner.plan` row by row (how
    iLQG plans for a batch). ``reset(seeds)`` resets the planner with the first seed."""

    def __init__(self, planner: Planner) -> None:
        if not isinstance(planner, Planner):
            raise TypeError(f"PlannerLoop needs a Planner (e.g. ILQG); got "
                            f"{type(planner).__name__}")
        self.planner = planner
        self.model = planner.model
        self.horizon, self.nu = int(planner.horizon), int(planner.nu)

    @property
    def dt(self) -> float | None:
        return self.planner.dt

    def default_inputs(self) -> np.ndarray:
        return self.planner.default_inputs()

    def reset(self, seeds: Sequence[int] | None = None) -> None:
        self.planner.reset(None if seeds is None else int(seeds[0]))

    def plan_batch(self, X: Any, U_init: Any = None, reference: Any = None) -> np.ndarray:
        X = np.asarray(X, float)
        out = np.empty((X.shape[0], self.horizon, self.nu))
        for b in range(X.shape[0]):
            plan = self.planner.plan(X[b], None if U_init is None else U_init[b],
                                     None if reference is None else reference[b])
            out[b] = plan.inputs
        return out


class BatchController(abc.ABC):
    """Controls for a batch of trials at once: ``controller(X (B, nx), t (B,)) -> (B, nu)``
    (what :func:`~octoolbox.simulation.simulate_batch` takes as one controller).

    Attributes
    ----------
    dt : float or None
        The sampling interval [s] it was built for (``None``: any).
    """

    dt: float | None = None

    @abc.abstractmethod
    def __call__(self, X: np.ndarray, t: Any) -> np.ndarray:
        """Controls ``(B, nu)`` for states ``X (B, nx)`` at times ``t (B,)`` [s]."""

    def reset(self, seeds: Sequence[int] | None = None) -> None:  # noqa: B027 (optional hook)
        """Start an episode: trial ``b`` is seeded with ``seeds[b]``; nothing by default."""


def shift_and_pad(U: np.ndarray, steps: int = 1) -> np.ndarray:
    """Shift a sequence ``(..., H, nu)`` ``steps`` ahead along the time axis and pad
    the end with its last control (the warm start of Alg. 2)."""
    U = np.asarray(U)
    if steps <= 0:
        return U.copy()
    tail = np.repeat(U[..., -1:, :], min(steps, U.shape[-2]), axis=-2)
    return np.concatenate([U[..., steps:, :], tail], axis=-2)


def reference_times(
    path_time: Callable[[np.ndarray], np.ndarray] | None, X: np.ndarray, t: Any
) -> np.ndarray:
    """Times ``(B,)`` [s] to preview the reference from for states ``X (B, nx)`` at clock
    times ``t`` (scalar or ``(B,)``): ``t`` itself, or ``path_time(X)`` when given."""
    if path_time is None:
        return np.broadcast_to(np.asarray(t, float), (X.shape[0],))
    return np.asarray(path_time(X), float)


def preview_references(
    reference: Callable[[float, int], np.ndarray], horizon: int, X: np.ndarray, t: Any,
    path_time: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """References ``(B, H+1, nr)`` of ``reference(t, H)`` for states ``X (B, nx)``, each
    from its :func:`reference_times` time (the clock ``t``, or ``path_time(X)``)."""
    return np.stack([reference(float(ti), horizon) for ti in reference_times(path_time, X, t)])


class RecedingHorizon:
    """The receding-horizon step of Alg. 2, shared by every controller that plans sequences.

    A subclass supplies :meth:`first_warm_start` and :meth:`solve`; :meth:`step` keeps the
    warm start ``U``, asks :meth:`solve` for the plan from it, keeps that plan shifted by one
    step and padded with its last control, and returns the plan's first control. Shapes
    are a single trial's (``x (nx,)``, ``U (H, nu)``) or a batch's (``X (B, nx)``,
    ``U (B, H, nu)``).

    Attributes
    ----------
    U : ndarray, shape (..., H, nu), or None
        The next call's warm start; ``None`` (or a batch of another size) makes
        :meth:`step` start from :meth:`first_warm_start`.
    """

    U: np.ndarray | None = None

    def first_warm_start(self, X: np.ndarray) -> np.ndarray:
        """The warm start ``(..., H, nu)`` of an episode's first step from states ``X``."""
        raise NotImplementedError

    def solve(self, X: np.ndarray, U: np.ndarray, t: Any) -> np.ndarray:
        """The plan ``(..., H, nu)`` from states ``X (..., nx)`` and warm start ``U`` at
        times ``t`` [s]."""
        raise NotImplementedError

    def step(self, X: np.ndarray, t: Any) -> np.ndarray:
        """One receding-horizon step: the first controls ``(..., nu)`` of the new plan."""
        batch = tuple(X.shape[:-1]) if hasattr(X, "shape") else np.shape(X)[:-1]
        if self.U is None or tuple(self.U.shape[:-2]) != batch:
            self.U = self.first_warm_start(X)
        plan = self.solve(X, self.U, t)
        self.U = shift_and_pad(plan)
        return plan[..., 0, :].copy()


class MPC(RecedingHorizon):
    """Receding-horizon shell around a :class:`Planner`: ``controller(x, t) -> u``.

    Parameters
    ----------
    planner : Planner
        ILQG, MPPI or a user's own subclass of :class:`Planner`.
    reference : callable, optional
        ``(t, H) -> (H+1, nr)`` cost references from absolute time ``t`` [s]
        (e.g. ``task.reference``); ``None`` for a constant-target cost.
    U_init : array_like, shape (H, nu), optional
        First warm start; defaults to ``planner.default_inputs()``.
    path_time : callable, optional
        ``(B, nx) -> (B,)`` times [s] (e.g. ``task.path_time``): the reference is then
        previewed from the time this returns for the state, not from the trial's
        clock, so the controller follows the path from wherever it is. ``None`` (the
        default): the clock.
    offset_free : bool
        Estimate a constant input disturbance ``d (nu,)`` and plan with ``u + d``
        acting on the model (see Notes); needs a planner whose ``model`` is a
        :class:`~octoolbox.model.plant.DiscreteModel` (ILQG, MPPI).
    disturbance_gain : float
        Gain ``L`` in ``(0, 1]`` of the disturbance estimator (see Notes): 1 corrects
        the whole least-squares input error each step, smaller values filter noise.

    Raises
    ------
    TypeError
        ``planner`` is not a :class:`Planner`, or ``offset_free`` with a planner that
        has no model.
    ValueError
        ``disturbance_gain`` outside ``(0, 1]``.

    Notes
    -----
    Offset-free MPC (``offset_free=True``). The model is augmented with a constant
    disturbance ``d`` entering at the input, ``x_{k+1} = F(x_k, u_k + d_k)``,
    ``d_{k+1} = d_k``. With ``d_0 = 0``, at each call ``k >= 1`` the estimate is
    corrected from the one-step prediction error of the model::

        e_k = x_k - F(x_{k-1}, u_{k-1} + d_{k-1})       (periodic states wrapped)
        d_k = d_{k-1} + L B_k^+ e_k,     B_k = dF/du at (x_{k-1}, u_{k-1} + d_{k-1})

    (``B^+`` the pseudo-inverse, ``L = disturbance_gain``, ``u_{k-1}`` the control this
    controller returned). The planner then plans the model's input ``v = u + d_k``
    on its nominal model and cost from the warm start (so the cost's ``u_ref`` is the
    target of ``v``: the steady-state target shifted by ``-d_k``), and the returned
    control is ``u_k = clip(v_0 - d_k, u_min, u_max)`` (the model's bounds; the
    planner's own bounds still apply to ``v``). At a closed-loop steady state the
    correction vanishes, so where the plant-model mismatch is an input disturbance
    (a heavier quadrotor at hover, a constant force on a cart) the model predicts the
    plant exactly and the state settles where the nominal controller would: without
    offset. ``plans`` and ``last_plan`` hold sequences of ``v``.

    Attributes
    ----------
    dt : float or None
        The planner's sampling interval [s] (``planner.dt``);
        :func:`~octoolbox.simulation.simulate` refuses another one.
    last_plan : Plan or None
    plans : list of Plan
        Every plan of this episode (cleared by ``reset``) when ``keep_plans``.
    solve_times : list of float
        Wall time [s] of each ``plan`` call.
    disturbance : ndarray, shape (nu,)
        The current input-disturbance estimate ``d`` [input units] (zeros, and never
        updated, without ``offset_free``).
    disturbances : list of ndarray
        The estimate ``d_k (nu,)`` used at each call of this episode (``offset_free``).
    """

    def __init__(
        self,
        planner: Planner,
        reference: Callable[[float, int], np.ndarray] | None = None,
        U_init: Any = None,
        keep_plans: bool = False,
        path_time: Callable[[np.ndarray], np.ndarray] | None = None,
        offset_free: bool = False,
        disturbance_gain: float = 0.5,
    ) -> None:
        if not isinstance(planner, Planner):
            hint = (
                "; build a planner on it, e.g. MPC(ILQG(plant.discretize(dt), cost, horizon))"
                if isinstance(planner, (Plant, DiscreteModel)) else
                " (a planner of your own subclasses octoolbox.controllers.Planner)"
            )
            raise TypeError(
                "planner must be a Planner with a horizon and plan(x, U_init, reference) "
                f"(e.g. ILQG or MPPI); got {type(planner).__name__}{hint}"
            )
        if not isinstance(offset_free, bool):
            raise TypeError(f"offset_free must be True or False; got {offset_free!r}")
        self._model = planner.model
        if offset_free and not isinstance(self._model, DiscreteModel):
            raise TypeError(
                "offset_free=True needs a planner with a model (a DiscreteModel, as ILQG and "
                f"MPPI have) to predict the next state; got {type(planner).__name__} "
                f"with model={self._model!r}"
            )
        try:
            gain = float(disturbance_gain)
        except (TypeError, ValueError):
            gain = math.nan
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"disturbance_gain must be in (0, 1]; got {disturbance_gain!r}")
        self.offset_free = offset_free
        self.disturbance_gain = gain
        self.planner = planner
        self.reference = reference
        self.path_time = path_time
        self.horizon = int(planner.horizon)
        self._U_first = None if U_init is None else np.asarray(U_init, float)
        self.keep_plans = keep_plans
        self.reset()

    @property
    def dt(self) -> float | None:
        """Sampling interval [s] the planner was built for (``None``: not stated)."""
        return self.planner.dt

    def _initial_sequence(self) -> np.ndarray:
        if self._U_first is not None:
            return self._U_first.copy()
        return np.asarray(self.planner.default_inputs(), float)

    def reset(self, seed: int | None = None) -> None:
        """Forget the warm start and the episode's plans; reseed the planner if it can."""
        self.U = self._initial_sequence()
        self.last_plan: Plan | None = None
        self.plans: list[Plan] = []
        self.solve_times: list[float] = []
        self.disturbance = np.zeros(self._model.nu if self.offset_free else 0)
        self.disturbances: list[np.ndarray] = []
        self._applied: tuple[np.ndarray, np.ndarray] | None = None
        self.planner.reset(seed)

    def first_warm_start(self, X: np.ndarray) -> np.ndarray:
        return self._initial_sequence()

    def solve(self, X: np.ndarray, U: np.ndarray, t: Any) -> np.ndarray:
        """The planner's plan from ``x (nx,)`` at time ``t`` [s]; timed and kept."""
        ref = None
        if self.reference is not None:
            ref = preview_references(self.reference, self.horizon, X[None], t, self.path_time)[0]
        start = time.perf_counter()
        plan = self.planner.plan(X, U, ref)
        self.solve_times.append(time.perf_counter() - start)
        self.last_plan = plan
        if self.keep_plans:
            self.plans.append(plan)
        return plan.inputs

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        """Plan from state ``x (nx,)`` at time ``t`` [s] and return the first control
        (with ``offset_free``, ``clip(v_0 - d)`` after updating ``d``; see Notes)."""
        if not self.offset_free:
            return self.step(x, t)
        x = np.asarray(x, float)
        if self._applied is not None:
            self.disturbance = self._disturbance_update(x, *self._applied)
        self.disturbances.append(self.disturbance.copy())
        v = self.step(x, t)
        u = np.clip(v - self.disturbance, self._model.u_min, self._model.u_max)
        self._applied = (x.copy(), u.copy())
        return u

    def _disturbance_update(self, x: np.ndarray, x_prev: np.ndarray,
                            u_prev: np.ndarray) -> np.ndarray:
        """``d_k = d_{k-1} + L B^+ e_k`` from the one-step prediction error ``e_k (nx,)``."""
        v_prev = u_prev + self.disturbance
        error = x - np.asarray(self._model.step(x_prev, v_prev), float).reshape(-1)
        periodic = list(self._model.plant.periodic_states)
        if periodic:
            error[periodic] = (error[periodic] + np.pi) % (2 * np.pi) - np.pi
        _, B = self._model.jacobians(x_prev, v_prev)
        correction = np.linalg.lstsq(np.asarray(B, float), error, rcond=None)[0]
        return self.disturbance + self.disturbance_gain * correction


class BatchMPC(RecedingHorizon, BatchController):
    """Receding-horizon batch controller around a :class:`BatchPlanner` (MPPI's ``E``
    experts, :class:`PlannerLoop`): ``controller(X (B, nx), t (B,)) -> U (B, nu)`` applies
    each row's first planned control and warm-starts it with its plan shifted by one step
    and padded with its last control (Alg. 2 of the paper).

    Parameters
    ----------
    planner : BatchPlanner
    reference : callable, optional
        ``(t, H) -> (H+1, nr)`` cost references from time ``t`` [s] (``task.reference``).
    path_time : callable, optional
        ``(B, nx) -> (B,)`` times [s] to preview the reference from instead of the
        clock (``task.path_time``: a path follower; see :class:`MPC`).

    Attributes
    ----------
    U : ndarray, shape (B, H, nu) or None
        Current warm starts (``None`` before an episode's first step: each row starts
        from ``planner.default_inputs()``).
    last_plan : ndarray, shape (B, H, nu) or None
        The plans of the last call (before shifting).
    """

    def __init__(
        self, planner: BatchPlanner, reference: Callable[[float, int], np.ndarray] | None = None,
        path_time: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if not isinstance(planner, BatchPlanner):
            raise TypeError(f"planner must be a BatchPlanner (MPPI, or PlannerLoop(planner) "
                            f"for a Planner such as ILQG); got {type(planner).__name__}")
        self.planner = planner
        self.reference = reference
        self.path_time = path_time
        self.horizon = int(planner.horizon)
        self.reset()

    @property
    def dt(self) -> float | None:
        return self.planner.dt

    def reset(self, seeds: Sequence[int] | None = None) -> None:
        """Forget the warm starts and reseed the planner (:meth:`BatchPlanner.reset`)."""
        self.U = None
        self.last_plan: np.ndarray | None = None
        self.planner.reset(seeds)

    def first_warm_start(self, X: np.ndarray) -> np.ndarray:
        return np.tile(self.planner.default_inputs(), (np.shape(X)[0], 1, 1))

    def solve(self, X: np.ndarray, U: np.ndarray, t: Any) -> np.ndarray:
        """The plans ``(B, H, nu)`` from ``X (B, nx)`` at times ``t (B,)`` [s]."""
        ref = None
        if self.reference is not None:
            ref = preview_references(self.reference, self.horizon, np.asarray(X, float), t,
                                     self.path_time)
        self.last_plan = np.asarray(self.planner.plan_batch(X, U, ref), float)
        return self.last_plan

    def __call__(self, X: np.ndarray, t: Any) -> np.ndarray:
        """First controls ``(B, nu)`` for states ``X (B, nx)`` at times ``t (B,)`` [s]."""
        return self.step(X, t)
