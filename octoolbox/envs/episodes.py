"""Environment episodes as batched numpy maths (the gymnasium shells are thin).

An :class:`EpisodeSpec` says what an environment's episodes are: the plant,
``dt`` [s], the episode length, the initial-state distribution, the reference,
the observation layout and the reward. :class:`EpisodeBatch` holds ``B`` copies
of an episode and steps them together; the single environment is a batch of one
stepped through the CasADi functions, the vector environment a batch of ``B``
stepped through their lowered numpy code (one call per step for all copies).
Both share every other line, so their trajectories agree.

Observation, ``(nx + preview * nr,)``
    The state ``x`` in physical units, then ``preview`` rows of the cost's
    reference ``r (nr,)`` at times ``t, t + dt, ...``. When ``relative`` (the
    default when ``nr >= nx``: the first ``nx`` entries of the reference are a
    state, as in :func:`~octoolbox.model.costs.QuadraticCost` and the tracking tasks)
    those entries are given as ``r[:nx] - x`` (angle differences of the plant's
    ``periodic_states`` wrapped to ``[-pi, pi)``); the rest (e.g. feed-forward
    inputs) as they are.
Reward
    Minus the protocol's per-step cost (``Task.step_cost_fn`` of the state
    reached) for a task, so an episode's return is minus the protocol metric;
    minus ``l(x_k, u_k, r_k)`` (plus ``lf(x_T, r_T)`` at the last step) for a
    plain cost, so the return is minus the cost's total ``J``.
Termination
    ``terminated`` when the state reached diverged as the simulation defines it:
    non-finite, beyond :data:`octoolbox.simulation.DIVERGENCE_LIMIT`, or outside
    the plant's domain ``|x_i| <= plant.state_bound[i]``; the reward of that step
    is ``-divergence_cost`` and the observation stays the last one inside.
    ``truncated`` after ``steps`` steps.
Actions
    Inputs in physical units; control noise (``noise_std``) is added, then the
    input is clamped to the plant's bounds, as in :func:`octoolbox.simulation.simulate`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from octoolbox.checks import as_matrix, as_vector, check_positive
from octoolbox.model.costs import Cost
from octoolbox.model.plant import Plant
from octoolbox.protocol.curves import Curve
from octoolbox.protocol.evaluation import offset_initial_states
from octoolbox.protocol.observations import reference_observation
from octoolbox.protocol.perturbations import Perturbation, parse_perturbation
from octoolbox.protocol.tasks import Task, make_task
from octoolbox.simulation import _diverged, _noise_std

#: Keys of ``reset(options=...)``.
OPTION_KEYS = ("params", "noise_std", "perturbation", "x0", "t0")
#: Reference rows previewed by tracking tasks and time-varying references.
DEFAULT_PREVIEW = 10
#: Reward lost on divergence when the episodes have no failure threshold.
DEFAULT_DIVERGENCE_COST = 1000.0

Sampler = Callable[[np.random.Generator, int], tuple[np.ndarray, np.ndarray]]


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeSpec:
    """What an environment's episodes are (see the module docstring).

    Attributes
    ----------
    name : str
    plant : Plant
        The nominal plant; reset options change its parameters per episode.
    dt : float
        Step [s]; the plant is integrated with RK4 at ``dt``.
    steps : int
        Episode length [steps] (``truncated`` after it).
    sampler : callable
        ``(rng, n) -> (x0 (n, nx), t0 (n,))`` initial states and reference start times [s].
    reference_fn : callable
        ``times (m,) -> (m, nr)`` the cost's reference.
    nr : int
        Reference size.
    preview : int
        Reference rows in the observation.
    relative : bool
        Give the first ``nx`` reference entries relative to the state.
    step_cost_fn : callable or None
        The protocol's per-step cost (``Task.step_cost_fn``); ``None``: use ``cost``.
    cost : Cost or None
        The reward's cost when there is no ``step_cost_fn``.
    divergence_cost : float
        Reward lost on the step that diverges (>= 0).
    curve : Curve or None
        Drawn by ``render`` (the quadcopter's target).
    task : Task or None
        The protocol task the episodes come from (:func:`task_spec`); ``None`` for a plant
        and a cost (:func:`cost_spec`). Its expert is the environments' MPC baseline
        (:func:`octoolbox.envs.expert_return`).
    """

    name: str
    plant: Plant
    dt: float
    steps: int
    sampler: Sampler
    reference_fn: Callable[[np.ndarray], np.ndarray]
    nr: int
    preview: int
    relative: bool
    step_cost_fn: Callable[[np.ndarray, np.ndarray, int], np.ndarray] | None
    cost: Cost | None
    divergence_cost: float
    curve: Curve | None = None
    task: Task | None = None

    def __post_init__(self) -> None:
        check_positive(self.dt, "dt")
        for name in ("steps", "preview"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < (1 if name == "steps" else 0):
                allowed = "a positive integer" if name == "steps" else "an integer >= 0"
                raise ValueError(f"{name} must be {allowed}; got {value!r}")
        check_positive(self.divergence_cost, "divergence_cost", allow_zero=True)
        if self.step_cost_fn is None and self.cost is None:
            raise ValueError("episodes need a cost or a protocol step cost for their reward")
        if self.cost is not None and (self.cost.nx, self.cost.nu) != (self.plant.nx, self.plant.nu):
            raise ValueError(
                f"cost is for nx={self.cost.nx}, nu={self.cost.nu} but plant {self.plant.name!r} "
                f"has nx={self.plant.nx}, nu={self.plant.nu}"
            )

    @property
    def obs_size(self) -> int:
        """Observation length ``nx + preview * nr``."""
        return self.plant.nx + self.preview * self.nr


def task_spec(
    task: Task | str,
    *,
    steps: int | None = None,
    preview: int | None = None,
    divergence_cost: float | None = None,
) -> EpisodeSpec:
    """Episodes of a protocol task: its plant, ``dt``, initial states, reference and metric.

    Parameters
    ----------
    task : Task or str
        A :class:`~octoolbox.protocol.tasks.Task` or ``"plant/task"`` (``"cartpole/swingup"``,
        ``"quadcopter/circle"``, ``"quadcopter/fig8"``).
    steps : int, optional
        Episode length; the task's test-episode length by default.
    preview : int, optional
        Reference rows observed; :data:`DEFAULT_PREVIEW` when the task has a reference.
    divergence_cost : float, optional
        Reward lost on divergence; the task's failure threshold by default.
    """
    if isinstance(task, str):
        plant_name, _, task_name = task.partition("/")
        task = make_task(plant_name, task_name or None)
    if not isinstance(task, Task):
        raise TypeError(f"task must be a Task or 'plant/task'; got {type(task).__name__}")
    nr = 0 if task.cost is None else task.cost.nr
    return EpisodeSpec(
        name=f"{task.plant.name}/{task.name}",
        plant=task.plant,
        dt=task.dt,
        steps=task.steps if steps is None else steps,
        sampler=task.sampler,
        reference_fn=task.reference_fn,
        nr=nr,
        preview=(DEFAULT_PREVIEW if nr else 0) if preview is None else preview,
        relative=nr >= task.plant.nx,
        step_cost_fn=task.step_cost_fn,
        cost=task.cost,
        divergence_cost=task.failure_threshold if divergence_cost is None else divergence_cost,
        curve=task.curve,
        task=task,
    )


def cost_spec(
    plant: Plant,
    cost: Cost,
    *,
    dt: float,
    steps: int,
    x0: Any,
    reference: Any = None,
    preview: int | None = None,
    relative: bool | None = None,
    divergence_cost: float | None = None,
) -> EpisodeSpec:
    """Episodes of any plant whose reward is minus a :class:`~octoolbox.model.costs.Cost`.

    Parameters
    ----------
    plant : Plant
    cost : Cost
        ``l(x, u, r)`` per step and ``lf(x, r)`` at the end.
    dt : float
        Step [s].
    steps : int
        Episode length.
    x0 : array_like (nx,) or callable
        The initial state, or ``rng -> x0 (nx,)`` drawing one from a
        ``numpy.random.Generator``.
    reference : array_like (nr,) or callable, optional
        The cost's reference: constant, or ``times (m,) [s] -> (m, nr)``; the
        cost's default reference when omitted.
    preview : int, optional
        Reference rows observed; :data:`DEFAULT_PREVIEW` for a callable reference,
        1 for a constant one, 0 when ``nr = 0``.
    relative : bool, optional
        Observe ``r[:nx] - x`` (default: when ``nr >= nx``).
    divergence_cost : float, optional
        Reward lost on divergence (:data:`DEFAULT_DIVERGENCE_COST`).
    """
    if not isinstance(plant, Plant):
        raise TypeError(f"plant must be a Plant; got {type(plant).__name__}")
    if not isinstance(cost, Cost):
        raise TypeError(f"cost must be a Cost; got {type(cost).__name__}")
    nr = cost.nr
    if callable(reference):
        reference_fn = _checked_reference(reference, nr)
    else:
        r = cost.default_reference if reference is None else as_vector(reference, "reference", nr)
        reference_fn = lambda times: np.tile(r, (np.size(times), 1))  # noqa: E731
    if preview is None:
        preview = 0 if nr == 0 else (DEFAULT_PREVIEW if callable(reference) else 1)
    return EpisodeSpec(
        name=plant.name,
        plant=plant,
        dt=dt,
        steps=steps,
        sampler=_x0_sampler(x0, plant),
        reference_fn=reference_fn,
        nr=nr,
        preview=preview,
        relative=nr >= plant.nx if relative is None else bool(relative),
        step_cost_fn=None,
        cost=cost,
        divergence_cost=DEFAULT_DIVERGENCE_COST if divergence_cost is None else divergence_cost,
    )


def _checked_reference(fn: Callable, nr: int) -> Callable[[np.ndarray], np.ndarray]:
    def reference_fn(times: np.ndarray) -> np.ndarray:
        return as_matrix(fn(times), "reference(times)", (np.size(times), nr))

    return reference_fn


def _x0_sampler(x0: Any, plant: Plant) -> Sampler:
    if callable(x0):
        def sampler(rng: np.random.Generator, n: int):
            X0 = np.stack([plant.check_state(x0(rng), "x0(rng)") for _ in range(n)])
            return X0, np.zeros(n)
    else:
        fixed = plant.check_state(x0, "x0")

        def sampler(rng: np.random.Generator, n: int):
            return np.tile(fixed, (n, 1)), np.zeros(n)

    return sampler


# --------------------------------------------------------------------- reset options
@dataclasses.dataclass(frozen=True)
class EpisodeOptions:
    """The settings of the episodes started by a reset, for ``B`` copies.

    Attributes
    ----------
    P : ndarray, shape (B, np)
        Parameter vectors of the simulated plant, per copy.
    noise_std : ndarray, shape (nu,)
        Std of the additive control noise [input units].
    perturbation : Perturbation
        Its ``x0_offset`` moves each sampled initial position.
    x0 : ndarray (B, nx) or None
        Initial states replacing the sampled ones.
    t0 : ndarray (B,) or None
        Reference start times [s] replacing the sampled ones.
    """

    P: np.ndarray
    noise_std: np.ndarray
    perturbation: Perturbation
    x0: np.ndarray | None = None
    t0: np.ndarray | None = None


def episode_options(
    spec: EpisodeSpec, options: Mapping[str, Any] | None, n: int,
    defaults: Mapping[str, Any] | None = None,
) -> EpisodeOptions:
    """Validate ``reset`` options (keys :data:`OPTION_KEYS`) for ``n`` copies.

    ``defaults`` (the environment's constructor settings) apply where ``options``
    has no entry. ``perturbation`` is a protocol spec (``"m+0.3"``, ``"sigma+0.9"``,
    ``"x0+0.5"``, see :mod:`octoolbox.protocol.perturbations`) or a ``Perturbation``;
    ``params`` (``{name: value}``, absolute values, each a number or one per copy)
    and ``noise_std`` then override what it sets.

    Raises
    ------
    ValueError
        Naming the bad key, parameter or value and what is allowed.
    """
    options = {} if options is None else options
    if not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict; got {type(options).__name__}")
    unknown = [k for k in options if k not in OPTION_KEYS]
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}; allowed: {', '.join(OPTION_KEYS)}")
    merged = {**(defaults or {}), **options}
    plant = spec.plant
    perturbation = merged.get("perturbation") or Perturbation("baseline")
    if isinstance(perturbation, str):
        perturbation = parse_perturbation(perturbation, spec.task or plant)
    if not isinstance(perturbation, Perturbation):
        raise TypeError(f"option 'perturbation' must be a spec string or a Perturbation; "
                        f"got {type(perturbation).__name__}")
    params = {**perturbation.params, **(merged.get("params") or {})}
    noise = merged.get("noise_std")
    std = _noise_std(perturbation.noise_std if noise is None else noise, plant)
    x0 = merged.get("x0")
    if x0 is not None:
        x0 = _initial_states(x0, plant, n)
    t0 = merged.get("t0")
    if t0 is not None:
        t0 = as_vector(np.broadcast_to(np.asarray(t0, float), (n,)), "t0", n)
    return EpisodeOptions(_param_vectors(plant, params, n), std, perturbation, x0, t0)


def _initial_states(x0: Any, plant: Plant, n: int) -> np.ndarray:
    """Option ``x0``, one state ``(nx,)`` or one per copy ``(n, nx)``, as ``(n, nx)``."""
    try:
        arr = np.asarray(x0, float)
    except (TypeError, ValueError):
        arr = None
    shapes = f"({plant.nx},)" + ("" if n == 1 else f" or ({n}, {plant.nx})")
    if arr is None or arr.shape not in ((plant.nx,), (n, plant.nx)):
        got = ("a non-numeric value" if arr is None else "a number" if arr.ndim == 0
               else f"length {arr.shape[0]}" if arr.ndim == 1 else f"shape {arr.shape}")
        raise ValueError(
            f"option 'x0' must have shape {shapes}, one entry per state of {plant.name!r} "
            f"(nx = {plant.nx}: {', '.join(plant.state_names)}); got {got}"
        )
    return as_matrix(np.broadcast_to(arr, (n, plant.nx)), "option 'x0'", (n, plant.nx))


def _param_vectors(plant: Plant, params: Mapping[str, Any], n: int) -> np.ndarray:
    """``(n, np)`` parameter vectors; each value is common or one per copy (``(n,)``)."""
    if not isinstance(params, Mapping):
        raise TypeError(f"option 'params' must be a dict {{name: value}}; got {params!r}")
    nominal = plant.params
    unknown = [k for k in params if k not in nominal.field_names()]
    if unknown:
        raise ValueError(
            f"unknown parameter {unknown[0]!r} in option 'params' for plant {plant.name!r}; "
            f"allowed: {', '.join(nominal.field_names())}"
        )
    common, per_copy = {}, {}
    for name, value in params.items():
        field_ndim = np.ndim(getattr(nominal, name))
        if np.ndim(value) == field_ndim + 1:
            if np.shape(value)[0] != n:
                raise ValueError(f"parameter {name!r}: {np.shape(value)[0]} values for {n} copies")
            per_copy[name] = value
        else:
            common[name] = value
    base = plant.with_params(**common) if common else plant
    if not per_copy:
        return np.tile(base.p, (n, 1))
    return np.stack([
        base.with_params(**{k: v[i] for k, v in per_copy.items()}).p for i in range(n)
    ])


# --------------------------------------------------------------------- the batch
def _batched(fn: ca.Function, vectorized: bool) -> Callable[..., np.ndarray]:
    """``fn``'s first output for ``(B, n_i)`` inputs: lowered numpy code, or CasADi for B = 1."""
    if vectorized:
        from octoolbox.lowering import lower

        lowered = lower(fn, "numpy")
        return lambda *args: lowered(*args)[0]
    size = int(fn.size1_out(0))

    def call(*args: np.ndarray) -> np.ndarray:
        return np.asarray(fn(*(a[0] for a in args))).reshape(1, size)

    return call


class EpisodeBatch:
    """``n`` copies of an episode, stepped together (the state of an environment).

    Parameters
    ----------
    spec : EpisodeSpec
    n : int
        Number of copies.
    vectorized : bool
        Step through lowered numpy code (one call for all copies) instead of CasADi.
    record : bool
        Keep each copy's states and inputs since its episode began (for :meth:`frame`).

    Attributes
    ----------
    X : ndarray, shape (n, nx)
        Current states.
    t0 : ndarray, shape (n,)
        Reference start times [s]; copy ``i`` is at time ``t0[i] + k[i] dt``.
    k : ndarray, shape (n,)
        Steps taken in the current episodes.
    X_reached : ndarray, shape (n, nx)
        The states the last step reached, diverged ones included (``X`` keeps a
        diverged copy's last finite state).
    options : EpisodeOptions
    """

    def __init__(self, spec: EpisodeSpec, n: int, vectorized: bool, record: bool = False) -> None:
        self.spec = spec
        self.n = int(n)
        plant = spec.plant
        self._step = _batched(plant.discretize(spec.dt).F, vectorized)
        if spec.step_cost_fn is None:
            self._running = _batched(spec.cost.running, vectorized)
            self._terminal = _batched(spec.cost.terminal, vectorized)
        self.X = np.zeros((self.n, plant.nx))
        self.X_reached = self.X.copy()
        self.t0 = np.zeros(self.n)
        self.k = np.zeros(self.n, dtype=np.int64)
        self.options = episode_options(spec, None, self.n)
        self._record = record
        self._history: list[tuple[list, list]] = [([], []) for _ in range(self.n)]

    @property
    def times(self) -> np.ndarray:
        """Current times ``(n,)`` [s]."""
        return self.t0 + self.spec.dt * self.k

    def start(self, rows: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """Begin new episodes in ``rows``, drawing from each row's generator ``rngs[i]``."""
        opts = self.options
        for i in rows:
            x0, t0 = self.spec.sampler(rngs[i], 1)
            # the evaluations' offsets, drawn after the sampler's
            x0 = offset_initial_states(np.asarray(x0, float), opts.perturbation, rngs[i])
            self.X[i] = x0[0] if opts.x0 is None else opts.x0[i]
            self.t0[i] = t0[0] if opts.t0 is None else opts.t0[i]
            self.k[i] = 0
            if self._record:
                self._history[i] = ([self.X[i].copy()], [])

    def observe(self) -> np.ndarray:
        """Observations ``(n, obs_size)`` (layout in the module docstring)."""
        spec = self.spec
        preview = spec.preview if spec.nr else 0
        return reference_observation(self.X, self.times, spec.reference_fn, preview, spec.dt,
                                     spec.relative, spec.plant.periodic_states)

    def step(
        self, U: np.ndarray, rngs: Sequence[np.random.Generator], active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply inputs ``U (n, nu)`` to the ``active (n,)`` copies (the others stay).

        Returns
        -------
        reward, terminated, truncated : ndarray, shape (n,)
            Zero / ``False`` for inactive copies.
        applied : ndarray, shape (n, nu)
            The inputs after noise and clamping.
        """
        spec, plant, opts = self.spec, self.spec.plant, self.options
        U = np.array(U, float)
        if opts.noise_std.any():
            for i in np.flatnonzero(active):
                U[i] += opts.noise_std * rngs[i].standard_normal(plant.nu)
        U = plant.clip_input(U)
        X_next = self._step(self.X, U, opts.P)
        self.X_reached = X_next
        k_next = self.k + 1
        bad = _diverged(X_next, plant.state_bound) & active
        with np.errstate(all="ignore"):
            cost = self._step_cost(U, X_next, k_next)
        reward = np.where(bad, -spec.divergence_cost, -cost)
        reward[~active] = 0.0
        moved = active & ~bad
        self.X[moved] = X_next[moved]
        self.k[moved] = k_next[moved]
        truncated = moved & (k_next >= spec.steps)
        if self._record:
            for i in np.flatnonzero(moved):
                self._history[i][0].append(self.X[i].copy())
                self._history[i][1].append(U[i])
        return reward, bad, truncated, U

    def frame(self, i: int) -> np.ndarray:
        """Copy ``i``'s episode so far drawn as an RGB image ``(height, width, 3)`` uint8
        (:func:`octoolbox.plotting.render_frame`; needs ``record=True``)."""
        from octoolbox.plotting import render_frame
        from octoolbox.simulation import Trajectory

        states, inputs = self._history[i]
        X = np.array(states if states else [self.X[i]])
        U = np.array(inputs).reshape(-1, self.spec.plant.nu)
        T = U.shape[0]
        times = self.t0[i] + self.spec.dt * np.arange(T + 1)
        return render_frame(Trajectory(times, X, U, np.zeros(T)), self.spec.plant, self.spec.curve)

    def _step_cost(self, U: np.ndarray, X_next: np.ndarray, k_next: np.ndarray) -> np.ndarray:
        spec = self.spec
        if spec.step_cost_fn is not None:
            return np.asarray(spec.step_cost_fn(X_next, k_next, spec.steps), float)
        R = spec.reference_fn(self.times)
        cost = self._running(self.X, U, R)[:, 0]
        last = k_next >= spec.steps
        if last.any():
            R_next = spec.reference_fn(self.times + spec.dt)
            cost = cost + np.where(last, self._terminal(X_next, R_next)[:, 0], 0.0)
        return cost


def check_actions(action: Any, shape: tuple[int, ...], plant: Plant) -> np.ndarray:
    """``action`` as a finite float array of exactly ``shape`` (``(nu,)`` or ``(B, nu)``)."""
    try:
        arr = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        arr = None
    inputs = ", ".join(plant.input_labels)
    if arr is None or arr.shape != shape:
        got = "a non-numeric value" if arr is None else f"shape {arr.shape}"
        raise ValueError(
            f"action must have shape {shape} (inputs of {plant.name!r}: {inputs}); got {got}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite; got {arr.tolist()}")
    return arr
