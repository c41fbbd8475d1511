"""Sequence experts: the one interface the DAgger loop talks to.

A :class:`SequenceExpert` plans for a batch of states at once::

    U (B, H, nu) = expert.plan_batch(X (B, nx), U_init (B, H, nu), t (B,))

``t`` is each trial's absolute time [s] (the reference of a tracking cost is
``task.reference(t, H)``). :class:`PlannerExpert` wraps any of the toolbox's batch
planners (:class:`~octoolbox.controllers.base.BatchPlanner`: ``E`` MPPI experts stepped at
once, or iLQG looped over the batch by
:class:`~octoolbox.controllers.base.PlannerLoop`). :class:`FeedbackExpert`
is a cheap stand-in for tests: the nominal model rolled out under a linear
state feedback.

The experts' settings have one source, the task (:class:`octoolbox.protocol.tasks.ExpertSettings`,
read through :func:`octoolbox.protocol.experts.expert_defaults`, as ``octool expert`` does): which
expert a task uses (``Task.expert``) and how many solver iterations label a state
(``ExpertSettings.label_iterations``; ``None``, every built-in task: iLQG's own
``ILQGConfig()`` default of up to 10, as in the committed runs). Labelling solves further
than the receding-horizon expert's one iteration per step on purpose: a label is the plan
the learner copies, not a real-time step. The horizon is the run's (``ExpertConfig.horizon``,
shared with the MPC-type policies).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np

from octoolbox.controllers.base import BatchPlanner, PlannerLoop, preview_references
from octoolbox.protocol.experts import REFERENCE_TIMINGS, path_time_for

EXPERT_NAMES = ("mppi", "ilqg", "lqr")


@runtime_checkable
class SequenceExpert(Protocol):
    """A planner of control sequences for a batch of trials (see module docstring)."""

    horizon: int
    nu: int

    def initial_sequence(self, batch: int) -> np.ndarray:
        """The first warm start ``(batch, H, nu)``."""
        ...

    def reset(self, seed: int) -> None:
        """Reseed (a stochastic expert) and forget any solver state."""
        ...

    def plan_batch(self, X: np.ndarray, U_init: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Plans ``(B, H, nu)`` from ``X (B, nx)``, warm starts ``(B, H, nu)``, times ``(B,)``."""
        ...


class PlannerExpert:
    """A :class:`~octoolbox.controllers.base.BatchPlanner` (MPPI's ``E`` experts, or
    :class:`~octoolbox.controllers.base.PlannerLoop` around iLQG) as a
    :class:`SequenceExpert`: the task's references at each trial's time
    (``reference_timing``: :attr:`ExpertConfig.reference_timing`), then ``plan_batch``."""

    def __init__(self, planner: BatchPlanner, task: Any, reference_timing: str = "clock") -> None:
        self.planner = planner
        self.task = task
        self.horizon = int(planner.horizon)
        self.nu = int(task.plant.nu)
        self.path_time = path_time_for(task, reference_timing)

    def references(self, X: np.ndarray, t: np.ndarray) -> np.ndarray | None:
        """``(B, H+1, nr)`` references of the task's cost for states ``X (B, nx)`` at times
        ``t (B,)`` (re-timed to ``task.path_time(X)`` when timed by the path); ``None`` if
        the cost has no reference."""
        if self.task.cost.nr == 0:
            return None
        return preview_references(self.task.reference, self.horizon, X, t, self.path_time)

    def initial_sequence(self, batch: int) -> np.ndarray:
        """The planner's default inputs, one ``(H, nu)`` copy per episode."""
        return np.tile(np.asarray(self.planner.default_inputs(), float), (batch, 1, 1))

    def reset(self, seed: int) -> None:
        """Reseed row ``b`` of the planner with ``1009 seed + b``."""
        self.planner.reset([int(seed) * 1009 + b for b in range(self.planner.batch or 1)])

    def plan_batch(self, X: np.ndarray, U_init: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.planner.plan_batch(X, U_init, self.references(X, t)), float)


class FeedbackExpert:
    """Stand-in expert: the nominal model rolled out under ``u = clip(u0 - L (x - x_ref))``.

    Deterministic and cheap (one batched model step per horizon step); used by
    the tests. ``gain`` defaults to the discrete LQR gain about ``x_ref, u0``.
    """

    def __init__(
        self, task: Any, horizon: int, x_ref: Any = None, u0: Any = None, gain: Any = None
    ) -> None:
        plant = task.plant
        self.task = task
        self.horizon = int(horizon)
        self.nu = int(plant.nu)
        self.x_ref = np.zeros(plant.nx) if x_ref is None else np.asarray(x_ref, float)
        self.u0 = np.zeros(plant.nu) if u0 is None else np.asarray(u0, float)
        if gain is None:
            import control

            sys = plant.linearize(self.x_ref, self.u0, dt=task.dt)
            gain, _, _ = control.dlqr(sys.A, sys.B, np.eye(plant.nx), 0.1 * np.eye(plant.nu))
        self.gain = np.asarray(gain, float)
        self._step = task.model().batch("numpy")
        self._p = np.asarray(plant.p, float)
        self._lo, self._hi = np.asarray(plant.u_min, float), np.asarray(plant.u_max, float)

    def initial_sequence(self, batch: int) -> np.ndarray:
        return np.tile(self.u0, (batch, self.horizon, 1))

    def reset(self, seed: int) -> None:
        """Deterministic: nothing to reseed."""

    def plan_batch(self, X: np.ndarray, U_init: np.ndarray, t: np.ndarray) -> np.ndarray:
        x = np.asarray(X, float)
        P = np.broadcast_to(self._p, (x.shape[0], self._p.size))
        out = np.empty((x.shape[0], self.horizon, self.nu))
        for j in range(self.horizon):
            u = np.clip(self.u0 - (x - self.x_ref) @ self.gain.T, self._lo, self._hi)
            out[:, j] = u
            (x,) = self._step(x, u, P)
            x = np.asarray(x)
        return out


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    """Which expert, and its size.

    Attributes
    ----------
    name : str
        ``"mppi"`` (cart-pole, protocol), ``"ilqg"`` (quadcopter, protocol) or
        ``"lqr"`` (the :class:`FeedbackExpert` stand-in).
    horizon : int
        ``H`` (protocol: 20), shared with the MPC-type policies.
    samples : int or None
        MPPI samples ``K``; ``None`` keeps the toolbox's tuned default.
    reference_timing : {"clock", "path"}
        ``"clock"`` (protocol): the expert tracks the reference at each trial's time.
        ``"path"``: at the time whose reference best matches the state
        (:meth:`octoolbox.protocol.tasks.Task.path_time`), so the expert follows the path from
        wherever the state is, and its plans are a function of the state alone, as the
        state-only policies that copy them are.
    """

    name: str
    horizon: int = 20
    samples: int | None = None
    reference_timing: str = "clock"

    def __post_init__(self) -> None:
        if self.name not in EXPERT_NAMES:
            raise ValueError(
                f"unknown expert {self.name!r}; allowed: {', '.join(map(repr, EXPERT_NAMES))}"
            )
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ValueError(
                f"ExpertConfig.horizon must be a positive integer; got {self.horizon!r}"
            )
        if self.samples is not None and (
            not isinstance(self.samples, (int, np.integer)) or self.samples < 1
        ):
            raise ValueError(f"ExpertConfig.samples must be None or >= 1; got {self.samples!r}")
        if self.reference_timing not in REFERENCE_TIMINGS:
            raise ValueError(f"ExpertConfig.reference_timing must be one of "
                             f"{', '.join(map(repr, REFERENCE_TIMINGS))}; got "
                             f"{self.reference_timing!r}")


def make_expert(task: Any, config: ExpertConfig, batch: int, device: str = "cpu") -> SequenceExpert:
    """Build the expert named by ``config`` for ``batch`` parallel trials of ``task``.

    Solver iterations per label: the task's ``label_iterations`` (module docstring).

    Raises
    ------
    ValueError
        ``reference_timing="path"`` for the ``"lqr"`` stand-in (it tracks no reference) or
        for a task without a path (``Task.path_time_fn`` is None).
    """
    if config.reference_timing == "path" and config.name == "lqr":
        raise ValueError("reference_timing='path' needs a planner expert ('ilqg' or "
                         "'mppi'); the 'lqr' stand-in tracks no reference")
    path_time_for(task, config.reference_timing)  # a task without a path, before any build
    if config.name == "lqr":
        return FeedbackExpert(task, config.horizon)
    from octoolbox.protocol.experts import expert_defaults

    label_iterations = expert_defaults(task, config.name).label_iterations
    if config.name == "mppi":
        from octoolbox.protocol.experts import mppi_expert

        extra = {} if label_iterations is None else {"iterations": label_iterations}
        planner = mppi_expert(task, horizon=config.horizon, samples=config.samples,
                              batch=batch, device=device, **extra)
        return PlannerExpert(planner, task, config.reference_timing)
    from octoolbox.controllers.ilqg import ILQG, ILQGConfig

    ilqg = ILQGConfig() if label_iterations is None else ILQGConfig(max_iterations=label_iterations)
    return PlannerExpert(PlannerLoop(ILQG(task.model(), task.cost, config.horizon, ilqg)),
                         task, config.reference_timing)
