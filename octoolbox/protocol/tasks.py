"""Tasks: a plant, its reference, the controller cost, timing and the metric.

A :class:`Task` bundles everything an experiment needs: the nominal plant,
the sampling interval ``dt`` [s], episode lengths, the controller's cost
(with its time-varying reference), the initial-state distribution and the
protocol's metric and success test (``docs/protocol.md``).

Each trial starts at an initial state ``x0`` and a reference time ``t0`` (the
phase at which a quadcopter starts on its curve); the reference at step
``k`` is that of time ``t0 + k dt``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from octoolbox.checks import as_vector, check_choice, check_int, check_positive
from octoolbox.model.costs import Cost
from octoolbox.model.plant import Plant
from octoolbox.plants import CartPole, Quadcopter
from octoolbox.protocol.curves import Curve
from octoolbox.protocol.metrics import (
    FAILURE_THRESHOLD,
    is_success,
    swingup_cost,
    swingup_step_cost,
    tracking_cost,
    tracking_step_cost,
    wrap_angle,
)

EXPERT_CONTROLLERS = ("ilqg", "mppi")
"""The expert controllers a task can name (:mod:`octoolbox.protocol.experts` builds them)."""


@dataclasses.dataclass(frozen=True)
class ExpertSettings:
    """How a task's expert of one controller kind is run (validated on construction).

    One source for both users of an expert: the receding-horizon controller of
    :func:`octoolbox.protocol.experts.build_expert` (``iterations`` per MPC step) and the labelling
    expert of imitation learning (``octoolbox_learn.experts.make_expert``: ``label_iterations`` per
    labelled state).
    """

    horizon: int = 20
    """Planning horizon ``H`` [steps] of the receding-horizon expert, >= 1."""
    iterations: int = 1
    """Solver iterations per MPC step, >= 1 (one, warm-started by shifting: the protocol)."""
    label_iterations: int | None = None
    """Solver iterations per state an imitation learner is taught; ``None``: the planner's
    own default (iLQG: ``ILQGConfig().max_iterations``, up to 10, stopping early when
    converged; MPPI: the swing-up settings' one). This is intended, and what the committed
    runs used: a label is a plan the learner copies, solved from its warm start to
    convergence, while the receding-horizon expert takes ``iterations`` (one) per step, in
    real time, and converges over the steps (real-time iteration)."""
    warm_start_offset: float = 0.0
    """Constant [input units] added to the receding-horizon iLQG expert's first warm start
    (clipped to the input bounds); 0 keeps the planner's default inputs."""

    def __post_init__(self) -> None:
        check_int(self.horizon, "horizon", 1)
        check_int(self.iterations, "iterations", 1)
        if self.label_iterations is not None:
            check_int(self.label_iterations, "label_iterations", 1)
        if not np.isfinite(self.warm_start_offset):
            raise ValueError(f"warm_start_offset must be finite; got {self.warm_start_offset!r}")


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """An experiment definition (see :mod:`octoolbox.protocol.tasks`).

    Attributes
    ----------
    name : str
        ``"circle"``, ``"fig8"`` or ``"swingup"``.
    plant : Plant
        The nominal plant (the controller's model).
    cost : Cost
        The controller's cost; its reference comes from :meth:`reference`.
    dt : float
        Sampling interval [s].
    steps : int
        Test-episode length in steps.
    train_steps : int
        Training-episode length in steps.
    reference_fn : callable
        ``times (T,) -> (T, nr)`` cost references.
    sampler : callable
        ``(rng, n) -> (x0 (n, nx), t0 (n,))`` protocol initial states.
    metric_fn : callable
        ``states (T+1, nx) -> cost`` (the protocol metric).
    nominal_x0 : ndarray, shape (nx,)
        The single initial state used by demos (e.g. hanging cart-pole).
    curve : Curve or None
        The quadcopter's target curve.
    failure_threshold : float
        Episodes costing more than this fail.
    step_cost_fn : callable or None
        ``(states (B, nx), k (B,), steps) -> (B,)``: the metric's term for each state
        that is the ``k``-th (1..steps) of an episode of ``steps`` steps; over an episode
        the terms sum to :meth:`metric` (the environments' rewards, :mod:`octoolbox.envs`).
    expert : str
        The protocol's expert controller, one of :data:`EXPERT_CONTROLLERS`.
    expert_settings : mapping
        Controller name -> :class:`ExpertSettings` where this task differs from
        ``ExpertSettings()`` (see :meth:`settings_of`).
    perturbation_symbols : mapping
        The protocol's one-letter symbols of plant parameters (``{"m": "mass"}``: the spec
        ``m+0.3`` adds 0.3 to ``mass``); see :mod:`octoolbox.protocol.perturbations`.
    protocol_perturbations : tuple of str
        The perturbation specs of the protocol's table for this task.
    position_indices : tuple of int
        The state indices of the position ``(x, y, z)`` [m], or ``()`` when the state has
        none: ``x0+R`` offsets move them and :meth:`tracking_errors` measures them.
    path_time_fn : callable or None
        ``states (B, nx) -> times (B,)`` [s]: the time whose reference best matches each
        state (:meth:`path_time`), or ``None`` for a task whose reference is not a path.
    """

    name: str
    plant: Plant
    cost: Cost
    dt: float
    steps: int
    train_steps: int
    reference_fn: Callable[[np.ndarray], np.ndarray]
    sampler: Callable[[np.random.Generator, int], tuple[np.ndarray, np.ndarray]]
    metric_fn: Callable[[np.ndarray], float]
    nominal_x0: np.ndarray
    curve: Curve | None = None
    failure_threshold: float = FAILURE_THRESHOLD
    step_cost_fn: Callable[[np.ndarray, np.ndarray, int], np.ndarray] | None = None
    expert: str = "ilqg"
    expert_settings: Mapping[str, ExpertSettings] = dataclasses.field(default_factory=dict)
    perturbation_symbols: Mapping[str, str] = dataclasses.field(default_factory=dict)
    protocol_perturbations: tuple[str, ...] = ("baseline", "sigma+0.9")
    position_indices: tuple[int, ...] = ()
    path_time_fn: Callable[[np.ndarray], np.ndarray] | None = None

    def __post_init__(self) -> None:
        check_choice(self.expert, "expert", EXPERT_CONTROLLERS)
        for name, settings in self.expert_settings.items():
            check_choice(name, "expert_settings key", EXPERT_CONTROLLERS)
            if not isinstance(settings, ExpertSettings):
                raise TypeError(f"expert_settings[{name!r}] must be an ExpertSettings; got "
                                f"{type(settings).__name__}")
        names = self.plant.params.field_names()
        for symbol, name in self.perturbation_symbols.items():
            if name not in names:
                raise ValueError(f"perturbation symbol {symbol!r} names {name!r}, not a "
                                 f"parameter of {self.plant.name}; allowed: {', '.join(names)}")
        positions = tuple(int(i) for i in self.position_indices)
        if len(positions) not in (0, 3) or any(not 0 <= i < self.plant.nx for i in positions):
            raise ValueError(f"position_indices must be () or 3 state indices in [0, "
                             f"{self.plant.nx}); got {self.position_indices!r}")
        object.__setattr__(self, "position_indices", positions)

    def settings_of(self, controller: str) -> ExpertSettings:
        """The settings of this task's ``controller`` expert (``ExpertSettings()`` unless
        ``expert_settings`` names them)."""
        check_choice(controller, "controller", EXPERT_CONTROLLERS)
        return self.expert_settings.get(controller, ExpertSettings())

    @property
    def duration(self) -> float:
        """Test-episode length [s]."""
        return self.steps * self.dt

    def model(self):
        """The controller's discrete model (RK4 at ``dt``) of the nominal plant."""
        return self.plant.discretize(self.dt)

    def reference(self, t0: float, horizon: int) -> np.ndarray:
        """Cost references ``(horizon+1, nr)`` at times ``t0 + k dt``, k = 0..horizon."""
        return self.reference_fn(t0 + self.dt * np.arange(horizon + 1))

    def path_time(self, states: Any) -> np.ndarray:
        """Times ``(B,)`` [s] whose reference best matches each of ``states (B, nx)``: the
        reference re-timed to follow the path from where the states are, instead of the
        clock (an expert that tracks it is a path follower; the quadcopter's: the nearest
        point of the curve in position and velocity, :data:`PATH_VELOCITY_SCALE`).

        Raises
        ------
        ValueError
            The task has no ``path_time_fn``, or ``states`` is not ``(B, nx)``.
        """
        if self.path_time_fn is None:
            raise ValueError(f"task {self.name!r} has no path to re-time its reference to "
                             f"(path_time_fn is None); only the clock's reference")
        X = np.asarray(states, float)
        if X.ndim != 2 or X.shape[1] != self.plant.nx:
            raise ValueError(f"states must have shape (B, {self.plant.nx}); got {X.shape}")
        return np.asarray(self.path_time_fn(X), float)

    def sample_initial_states(
        self, n: int, rng: np.random.Generator | int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``n`` protocol initial states ``(n, nx)`` and reference start times ``(n,)``."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer; got {n!r}")
        return self.sampler(np.random.default_rng(rng), int(n))

    def metric(self, states) -> float:
        """The protocol cost of one episode's states ``(T+1, nx)``."""
        return self.metric_fn(states)

    def success(self, cost: float) -> bool:
        """Finite cost at most the failure threshold (100)."""
        return bool(is_success(cost, self.failure_threshold))

    def tracking_errors(self, states: Any, t0: float = 0.0) -> np.ndarray:
        """Distances ``(T+1,)`` [m] from the positions of ``states (T+1, nx)`` to the
        reference positions of the same times (an episode starting at ``t0`` [s]).

        Raises
        ------
        ValueError
            The task has no ``position_indices`` (its state has no position).
        """
        if not self.position_indices:
            raise ValueError(f"task {self.name!r} has no position_indices: no tracking error")
        X = np.asarray(states, float)
        pos = list(self.position_indices)
        ref = self.reference(float(t0), X.shape[0] - 1)[:, pos]
        return np.linalg.norm(X[:, pos] - ref, axis=1)

    def tracking_rms(self, states: Any, t0: float = 0.0) -> float | None:
        """RMS of :meth:`tracking_errors` [m]; ``None`` when a state is not finite."""
        X = np.asarray(states, float)
        if not np.all(np.isfinite(X)):
            return None
        return float(np.sqrt(np.mean(self.tracking_errors(X, t0) ** 2)))


SWINGUP_PUSH = 0.1  # N, the cart-pole iLQG expert's first warm start

# --------------------------------------------------------------------- quadcopter
QUAD_DT = 0.02
QUAD_TEST_STEPS = 750  # 15 s, one lap
QUAD_TRAIN_STEPS = 150  # 3 s

# Tracking weights (position, attitude, velocity, body rates) and thrust weight, tuned for
# the MPC-iLQG expert (H = 20, one iteration per step; docs/reproduction.md, "The experts'
# tuning").
QUAD_STATE_WEIGHTS = np.array([50, 50, 50, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1], float)
QUAD_INPUT_WEIGHT = 0.01
QUAD_TERMINAL_FACTOR = 5.0
PATH_VELOCITY_SCALE = 0.5
"""[s] Weight of the velocity in the quadcopter's :meth:`Task.path_time`: the
figure-of-8's branches cross at the origin with velocities 0.84 m/s apart, which this
scale makes 0.42 m of distance."""


def quad_reference_states(curve: Curve, times, mass: float, gravity: float) -> np.ndarray:
    """Reference ``(T, 16)`` = state (12) and per-rotor feed-forward thrust (4)."""
    t = np.atleast_1d(np.asarray(times, float))
    att, thrust = curve.feedforward(t, mass, gravity)
    ref = np.zeros((t.size, 16))
    ref[:, 0:3] = curve.position(t)
    ref[:, 3:6] = att
    ref[:, 6:9] = curve.velocity(t)
    ref[:, 12:16] = thrust[:, None]
    return ref


def quad_tracking_cost(
    state_weights=QUAD_STATE_WEIGHTS,
    input_weight: float = QUAD_INPUT_WEIGHT,
    terminal_factor: float = QUAD_TERMINAL_FACTOR,
) -> Cost:
    """Quadratic tracking cost on ``r = [x_ref (12), u_ref (4)]``; yaw error wrapped."""
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 4)
    r = ca.SX.sym("r", 16)
    dx = x - r[:12]
    dx[5] = ca.sin(dx[5])  # yaw error, smooth and wrap-free
    du = u - r[12:]
    Q = ca.DM(np.diag(state_weights))
    stage = 0.5 * ca.bilin(Q, dx, dx) + 0.5 * input_weight * ca.dot(du, du)
    return Cost.from_expressions(
        x=x,
        u=u,
        r=r,
        running=stage,
        terminal=terminal_factor * 0.5 * ca.bilin(Q, dx, dx),
        default_reference=np.r_[np.zeros(12), np.full(4, 9.81 / 4)],
    )


def quad_task(kind: str = "circle", plant: Plant | None = None) -> Task:
    """The quadcopter tracking task on the circle or the figure-of-8."""
    plant = plant or Quadcopter()
    curve = Curve(kind=kind)
    mass, gravity = plant.params.mass, plant.params.gravity

    def reference_fn(times):
        return quad_reference_states(curve, times, mass, gravity)

    def sampler(rng: np.random.Generator, n: int):
        t0 = rng.uniform(0.0, curve.period, size=n)
        X0 = np.zeros((n, 12))
        X0[:, 0:3] = curve.position(t0)
        X0[:, 6:9] = curve.velocity(t0)
        return X0, t0

    x0 = np.zeros(12)
    x0[0:3] = curve.position(0.0)[0]
    x0[6:9] = curve.velocity(0.0)[0]
    return Task(
        name=kind,
        plant=plant,
        cost=quad_tracking_cost(),
        dt=QUAD_DT,
        steps=QUAD_TEST_STEPS,
        train_steps=QUAD_TRAIN_STEPS,
        reference_fn=reference_fn,
        sampler=sampler,
        metric_fn=lambda states: tracking_cost(states, curve),
        nominal_x0=x0,
        curve=curve,
        step_cost_fn=lambda states, k, steps: tracking_step_cost(states, curve),
        expert="ilqg",
        perturbation_symbols={"m": "mass", "l": "arm_length"},
        protocol_perturbations=("baseline", "sigma+0.9", "x0+0.5", "l/2", "m+0.3"),
        position_indices=(0, 1, 2),
        path_time_fn=lambda X: curve.nearest_time(X[:, 0:3], X[:, 6:9], PATH_VELOCITY_SCALE),
    )


# --------------------------------------------------------------------- cart-pole
CARTPOLE_DT = 0.05
CARTPOLE_STEPS = 100  # 5 s


def swingup_cost_function(
    position_weight: float = 5.0,
    angle_weight: float = 10.0,
    velocity_weight: float = 0.5,
    input_weight: float = 0.01,
    terminal_factor: float = 20.0,
) -> Cost:
    """Smooth swing-up cost: ``w_x x^2 + w_th 2 (1 - cos theta) + w_v (xdot^2 + thetadot^2)
    + w_u u^2`` per step, and ``terminal_factor`` times the state part at the horizon's end.

    ``2 (1 - cos theta)`` equals ``theta^2`` near upright and is periodic, so
    the cost has no seam at ``theta = pi``. No reference (``nr = 0``).

    The defaults were tuned for the MPPI expert (H = 20, see
    :func:`octoolbox.protocol.experts.swingup_config`) on the protocol metric (how:
    docs/reproduction.md, "The swing-up expert").
    """
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 1)
    state_cost = (
        position_weight * x[0] ** 2
        + angle_weight * 2 * (1 - ca.cos(x[1]))
        + velocity_weight * (x[2] ** 2 + x[3] ** 2)
    )
    return Cost.from_expressions(
        x=x,
        u=u,
        running=state_cost + input_weight * u[0] ** 2,
        terminal=terminal_factor * state_cost,
    )


def swingup_task(plant: Plant | None = None) -> Task:
    """The cart-pole swing-up: 5 s episodes from random cart positions and angles."""
    plant = plant or CartPole()

    def sampler(rng: np.random.Generator, n: int):
        X0 = np.zeros((n, 4))
        X0[:, 0] = rng.uniform(-5.0, 5.0, size=n)
        X0[:, 1] = rng.uniform(0.0, 2 * np.pi, size=n)
        return X0, np.zeros(n)

    return Task(
        name="swingup",
        plant=plant,
        cost=swingup_cost_function(),
        dt=CARTPOLE_DT,
        steps=CARTPOLE_STEPS,
        train_steps=CARTPOLE_STEPS,
        reference_fn=lambda times: np.zeros((np.atleast_1d(times).size, 0)),
        sampler=sampler,
        metric_fn=swingup_cost,
        nominal_x0=np.array([0.0, np.pi, 0.0, 0.0]),
        step_cost_fn=swingup_step_cost,
        expert="mppi",
        # iLQG needs a longer horizon than the protocol's 20 (2 s, reported as such) and a
        # push off the hanging equilibrium, where every derivative of the cost vanishes
        expert_settings={"ilqg": ExpertSettings(horizon=40, iterations=2,
                                                warm_start_offset=SWINGUP_PUSH)},
        perturbation_symbols={"M": "cart_mass", "l": "pole_length", "m": "pole_mass"},
        protocol_perturbations=("baseline", "sigma+0.9", "M+0.2", "l+0.2"),
    )


# ------------------------------------------------------------- user plants
def regulation_task(
    plant: Plant,
    cost: Cost,
    *,
    dt: float,
    steps: int,
    x0: Any,
    x_goal: Any,
    x0_spread: Any = 0.0,
    threshold: float = FAILURE_THRESHOLD,
    name: str = "regulate",
    perturbations: Sequence[str] | None = None,
    expert: str = "ilqg",
    expert_settings: Mapping[str, ExpertSettings] | None = None,
) -> Task:
    """A task that brings ``plant`` from around ``x0`` to the state ``x_goal``.

    Parameters
    ----------
    plant : Plant
    cost : Cost
        The controller's cost (e.g. :func:`~octoolbox.model.costs.QuadraticCost` with
        ``x_ref=x_goal`` and the input that holds it as ``u_ref``); its default
        reference is used at every step.
    dt : float
        Sampling interval [s].
    steps : int
        Episode length in steps (test and training).
    x0 : array_like, shape (nx,)
        Nominal initial state.
    x_goal : array_like, shape (nx,)
        Target state.
    x0_spread : float or array_like (nx,)
        Protocol initial states are ``x0 + U(-x0_spread, x0_spread)`` per entry.
    threshold : float
        Success: metric at most this (default the protocol's 100).
    name : str
    perturbations : sequence of str, optional
        The task's protocol list (``octool evaluate``'s default cells,
        :mod:`octoolbox.protocol.perturbations` specs). Default (:func:`default_perturbations`):
        ``baseline``, control noise of :data:`NOISE_FRACTION` of the mean input range, and
        each nonzero parameter of the plant 20 % above its value.
    expert : str
        The expert controller, one of :data:`EXPERT_CONTROLLERS` (default ``"ilqg"``).
    expert_settings : mapping, optional
        Controller name -> :class:`ExpertSettings` (horizon, iterations) where the task's
        expert differs from ``ExpertSettings()``; learners plan over the same horizon.

    Notes
    -----
    The metric is the mean over the episode of ``|x_k - x_goal|^2`` (state units
    squared, angles wrapped for ``plant.periodic_states``).
    """
    x0 = as_vector(x0, "x0", plant.nx)
    goal = as_vector(x_goal, "x_goal", plant.nx)
    spread = np.broadcast_to(np.asarray(x0_spread, float), (plant.nx,)).copy()
    if np.any(~np.isfinite(spread)) or np.any(spread < 0):
        raise ValueError(f"x0_spread must be >= 0 (scalar or ({plant.nx},)); got {x0_spread!r}")
    if (cost.nx, cost.nu) != (plant.nx, plant.nu):
        raise ValueError(f"cost is for nx={cost.nx}, nu={cost.nu}; the plant has nx="
                         f"{plant.nx}, nu={plant.nu}")
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps!r}")
    periodic = list(plant.periodic_states)
    reference = cost.default_reference

    def metric(states) -> float:
        err = np.asarray(states, float) - goal
        err[:, periodic] = wrap_angle(err[:, periodic])
        return float(np.mean(np.sum(err**2, axis=1)))

    def sampler(rng: np.random.Generator, n: int):
        return x0 + rng.uniform(-1.0, 1.0, size=(n, plant.nx)) * spread, np.zeros(n)

    return Task(
        name=name,
        plant=plant,
        cost=cost,
        dt=check_positive(dt, "dt"),
        steps=int(steps),
        train_steps=int(steps),
        reference_fn=lambda times: np.tile(reference, (np.atleast_1d(times).size, 1)),
        sampler=sampler,
        metric_fn=metric,
        nominal_x0=x0,
        failure_threshold=check_positive(threshold, "threshold"),
        expert=expert,
        expert_settings=dict(expert_settings or {}),
        protocol_perturbations=tuple(perturbations or default_perturbations(plant)),
    )


NOISE_FRACTION = 0.05
"""Std of a user task's default control-noise perturbation, as a fraction of the mean input
range ``u_max - u_min`` (the paper's ``sigma+0.9`` is 18 % of a rotor's range)."""


def mean_input_range(plant: Plant) -> float | None:
    """The mean of ``u_max - u_min`` over the inputs [input units], or ``None`` when an input
    is unbounded: the scale of the noises derived from a task (its ``sigma+S``, a learner's
    collection noise)."""
    span = np.asarray(plant.u_max, float) - np.asarray(plant.u_min, float)
    return float(span.mean()) if np.all(np.isfinite(span)) else None


def default_perturbations(plant: Plant) -> tuple[str, ...]:
    """A user task's protocol list: ``baseline``, ``sigma+S`` with ``S`` =
    :data:`NOISE_FRACTION` of the mean input range (omitted for unbounded inputs), and
    ``NAME=V`` with every nonzero scalar parameter 20 % above its nominal value."""
    span = mean_input_range(plant)
    specs = ["baseline"]
    if span is not None:
        specs.append(f"sigma+{NOISE_FRACTION * span:.3g}")
    for key, value in plant.params.as_dict().items():
        if np.ndim(value) == 0 and value:
            specs.append(f"{key}={1.2 * float(value):.4g}")
    return tuple(specs)


TASKS: dict[str, dict[str, Callable[..., Task]]] = {
    "quad": {"circle": lambda plant=None: quad_task("circle", plant),
             "fig8": lambda plant=None: quad_task("fig8", plant)},
    "cartpole": {"swingup": swingup_task},
}
DEFAULT_TASK = {"quad": "circle", "cartpole": "swingup"}
PLANT_ALIASES = {"quadcopter": "quad"}
"""Other names of the built-in plants -> the one every file and command writes."""
USER_TASKS: dict[str, dict[str, Callable[[Plant], Task]]] = {}


def canonical_plant(name: str) -> str:
    """The name files and commands write for plant ``name`` (``"quadcopter"`` -> ``"quad"``)."""
    return PLANT_ALIASES.get(name, name)


def register_task(
    plant: str, name: str, factory: Callable[[Plant], Task], default: bool = False
) -> None:
    """Make task ``name`` available for the plant registered as ``plant``.

    ``factory(plant) -> Task`` receives ``make_plant(plant)`` (see
    :func:`octoolbox.plants.register_plant`); :func:`regulation_task` builds a
    simple one. Afterwards ``make_task(plant, name)`` and ``octool expert
    --plant PLANT --task NAME`` use it (the CLI imports the registering module
    with ``octool --module MODULE``). The first task registered for a plant, or
    one with ``default=True``, is its default.

    Raises
    ------
    ValueError
        ``plant`` is not a registered plant, or is a built-in plant.
    """
    from octoolbox.plants import plant_names

    check_choice(plant, "registered plant",
                 [p for p in plant_names() if canonical_plant(p) not in TASKS])
    if not name or not isinstance(name, str):
        raise ValueError(f"task name must be a non-empty string; got {name!r}")
    tasks = USER_TASKS.setdefault(plant, {})
    tasks[name] = factory
    if default or plant not in DEFAULT_TASK:
        DEFAULT_TASK[plant] = name


def task_plant_names() -> tuple[str, ...]:
    """Plant names that have tasks: the built-in ones and registered ones with a task
    (canonical names; :func:`make_task` also takes :data:`PLANT_ALIASES`)."""
    return (*TASKS, *USER_TASKS)


def task_names(plant: str) -> tuple[str, ...]:
    """Task names available for a plant name (``quad``, ``quadcopter``, ``cartpole`` or a
    plant registered with a task)."""
    plant = check_task_plant(plant)
    return tuple(USER_TASKS[plant] if plant in USER_TASKS else TASKS[plant])


def check_task_plant(plant: str) -> str:
    """The canonical name of ``plant``, or ``ValueError`` listing the plants with tasks and
    how to register one."""
    plant = canonical_plant(plant)
    if plant not in task_plant_names():
        raise ValueError(
            f"unknown plant {plant!r}; plants with tasks: {', '.join(task_plant_names())}. "
            f"Register one in a module of yours with octoolbox.plants.register_plant and "
            f"octoolbox.protocol.tasks.register_task, and load it with octool --module MODULE")
    return plant


def find_task(name: str) -> tuple[str, str]:
    """``(plant, task)`` of ``"PLANT/TASK"`` or of a task name that one plant alone has
    (``"circle"`` -> ``("quad", "circle")``); ``ValueError`` listing the tasks otherwise."""
    plant, slash, task = name.rpartition("/")
    if slash:
        if task not in task_names(plant):
            raise ValueError(f"{task!r} is not a task of {plant!r}; allowed: "
                             f"{', '.join(task_names(plant))}")
        return check_task_plant(plant), task
    owners = [p for p in task_plant_names() if task in task_names(p)]
    if len(owners) != 1:
        every = ", ".join(f"{p}/{t}" for p in task_plant_names() for t in task_names(p))
        why = "no plant has it" if not owners else f"plants {', '.join(owners)} have it"
        raise ValueError(f"task {task!r}: {why}; write PLANT/TASK, one of {every}")
    return owners[0], task


def make_task(plant: str, task: str | None = None) -> Task:
    """Build a registered task; ``task=None`` picks the plant's default."""
    plant = key = check_task_plant(plant)
    task = task or DEFAULT_TASK[key]
    check_choice(task, f"task for plant {plant!r}", task_names(plant))
    if plant in USER_TASKS:
        from octoolbox.plants import make_plant

        built = USER_TASKS[plant][task](make_plant(plant))
        if not isinstance(built, Task):
            raise TypeError(f"the factory of task {task!r} returned {type(built).__name__}, "
                            "not a Task")
        return built if built.name == task else dataclasses.replace(built, name=task)
    return TASKS[key][task]()


__all__ = [
    "EXPERT_CONTROLLERS",
    "ExpertSettings",
    "PLANT_ALIASES",
    "Task",
    "canonical_plant",
    "check_task_plant",
    "default_perturbations",
    "find_task",
    "mean_input_range",
    "make_task",
    "quad_task",
    "register_task",
    "regulation_task",
    "swingup_task",
    "task_names",
    "task_plant_names",
    "wrap_angle",
]
