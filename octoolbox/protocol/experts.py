"""The experts of the protocol: which one a task uses, its settings, and its builders.

:func:`build_expert` returns an :class:`~octoolbox.controllers.base.MPC`
around an iLQG or MPPI planner built on the task's *nominal* model (RK4 at
``task.dt``) and cost; simulate it on any (perturbed) plant. Which expert a task uses
(:attr:`Task.expert <octoolbox.protocol.tasks.Task>`) and how it is run
(:class:`~octoolbox.protocol.tasks.ExpertSettings`, :meth:`Task.settings_of
<octoolbox.protocol.tasks.Task.settings_of>`) are the task's; this module and the imitation
learner's experts (``octoolbox_learn.experts``) both read them there, so there is one source:

- quadcopter, iLQG: ``H = 20`` (the learners' horizon), one iteration per
  MPC step, warm-started by shifting (protocol);
- cart-pole, iLQG: ``H = 40`` (2 s; a longer horizon than the protocol's 20
  is allowed and reported as such), two iterations per step. The first
  warm start is a constant push of :data:`~octoolbox.protocol.tasks.SWINGUP_PUSH` N
  (``ExpertSettings.warm_start_offset``): at the hanging equilibrium every derivative of
  the swing-up cost vanishes, so a plan of zeros would stay there;
- MPPI (the cart-pole expert of the paper): ``H = 20``, one iteration,
  :func:`mppi_expert` with the tuned :func:`swingup_config` (how it was chosen:
  docs/reproduction.md, "The experts' tuning").

- imitation labels (``octoolbox_learn.experts``): the same planners, iLQG solved to convergence (up
  to 10 iterations) per labelled state, see ``ExpertSettings.label_iterations``.

This module imports neither torch nor the MPPI module until an MPPI expert is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from octoolbox.checks import check_choice
from octoolbox.controllers.base import MPC
from octoolbox.protocol.tasks import EXPERT_CONTROLLERS, ExpertSettings, Task

if TYPE_CHECKING:
    from octoolbox.controllers.mppi import MPPI, MPPIConfig

REFERENCE_TIMINGS = ("clock", "path")
"""How an expert times its reference: at the trial's clock, or from the path point nearest
the state (``Task.path_time``)."""
SWINGUP_SAMPLES = 4000
"""``K`` of the MPPI swing-up expert."""
SWINGUP_SETTINGS: dict[str, Any] = {
    "samples": SWINGUP_SAMPLES, "temperature": 1.0, "nu_scale": 1.0, "noise_std": 3.0,
    "zero_noise_samples": 1,
}
"""The :class:`~octoolbox.controllers.mppi.MPPIConfig` fields of the MPPI swing-up expert
(:func:`swingup_config` builds the config; it needs torch). The noise implies the control cost
``lambda / sigma^2 = 0.11 u^2`` per step."""


def swingup_config() -> MPPIConfig:
    """The MPPI swing-up expert's settings, :data:`SWINGUP_SETTINGS` as an ``MPPIConfig``."""
    from octoolbox.controllers.mppi import MPPIConfig

    return MPPIConfig(**SWINGUP_SETTINGS)


def default_controller(task: Task) -> str:
    """The task's expert controller (:attr:`Task.expert`): ``"ilqg"`` or ``"mppi"``."""
    return task.expert


def expert_defaults(task: Task, controller: str) -> ExpertSettings:
    """The settings (horizon, iterations, ...) of ``controller`` on ``task``
    (:meth:`Task.settings_of <octoolbox.protocol.tasks.Task.settings_of>`)."""
    check_choice(controller, "controller", EXPERT_CONTROLLERS)
    return task.settings_of(controller)


def build_expert(
    task: Task,
    controller: str | None = None,
    horizon: int | None = None,
    iterations: int | None = None,
    seed: int | None = 0,
    compile: str = "auto",
    reference_timing: str = "clock",
) -> MPC:
    """A receding-horizon expert for ``task``.

    Parameters
    ----------
    task : Task
        Supplies the nominal model, the cost and the reference.
    controller : {"ilqg", "mppi"}, optional
        Default: :func:`default_controller`.
    horizon, iterations : int, optional
        Default: the task's settings (:func:`expert_defaults`).
    seed : int, optional
        Seed of the planner's randomness (MPPI; iLQG is deterministic).
    compile : {"auto", "jit", "none"}
        Native code for iLQG (see :mod:`octoolbox.lowering.compile`).
    reference_timing : {"clock", "path"}
        ``"clock"`` (the protocol's) tracks ``task.reference`` at the trial's time;
        ``"path"`` previews it from ``task.path_time(x)``, the curve point nearest the
        state: the expert follows the path from wherever it is.

    Returns
    -------
    MPC
        ``mpc(x, t) -> u``; ``mpc.planner`` is the ILQG or MPPI planner (an
        ILQG planner has ``compile_seconds``).

    Raises
    ------
    ValueError
        Unknown controller, or ``"mppi"`` when its module cannot be imported; unknown
        ``reference_timing``, or ``"path"`` for a task without a path.
    """
    path_time = path_time_for(task, reference_timing)
    controller = default_controller(task) if controller is None else controller
    defaults = expert_defaults(task, controller)
    horizon = defaults.horizon if horizon is None else horizon
    iterations = defaults.iterations if iterations is None else iterations
    U_init = None
    if controller == "ilqg":
        from octoolbox.controllers.ilqg import ILQG, ILQGConfig

        config = ILQGConfig(max_iterations=iterations, compile=compile)
        planner = ILQG(task.model(), task.cost, horizon, config)
        if defaults.warm_start_offset:
            U_init = np.clip(planner.default_inputs() + defaults.warm_start_offset,
                             task.plant.u_min, task.plant.u_max)
    else:
        try:
            import octoolbox.controllers.mppi  # noqa: F401  (torch, or the error below)
        except ImportError as exc:
            raise ValueError(
                f"controller 'mppi' is not available ({exc}); allowed now: 'ilqg'"
            ) from exc
        seed0 = 0 if seed is None else seed
        planner = mppi_expert(task, horizon=horizon, seed=seed0, iterations=iterations)
    mpc = MPC(planner, reference=task.reference, U_init=U_init, path_time=path_time)
    mpc.reset(seed)
    return mpc


def build_trial_controllers(
    task: Task,
    controller: str | None = None,
    trials: int = 1,
    horizon: int | None = None,
    iterations: int | None = None,
    seed: int = 0,
    compile: str = "auto",
    reference_timing: str = "clock",
) -> Any:
    """Controllers for ``trials`` protocol trials, in the form ``evaluation.run_trials`` takes.

    MPPI: one batch controller stepping ``trials`` experts at once (the paper's
    64 parallel experts). iLQG: a factory ``make(i) -> MPC``, one shell per trial
    (the compiled CasADi functions are shared through the on-disk cache).
    ``reference_timing``: see :func:`build_expert`.
    """
    path_time = path_time_for(task, reference_timing)
    controller = default_controller(task) if controller is None else controller
    check_choice(controller, "controller", EXPERT_CONTROLLERS)
    if controller == "ilqg":
        return lambda i: build_expert(task, "ilqg", horizon, iterations, seed, compile,
                                      reference_timing)
    defaults = expert_defaults(task, controller)
    planner = mppi_expert(
        task,
        horizon=defaults.horizon if horizon is None else horizon,
        batch=trials,
        seed=seed,
        iterations=defaults.iterations if iterations is None else iterations,
    )
    return planner.controller(task.reference if task.cost.nr else None, path_time)


def path_time_for(task: Task, reference_timing: str) -> Any:
    """The ``path_time`` callable a receding-horizon shell previews its reference with:
    ``task.path_time`` for ``"path"``, None for ``"clock"``.

    Raises
    ------
    ValueError
        Unknown ``reference_timing``, or ``"path"`` for a task without a path.
    """
    check_choice(reference_timing, "reference_timing", REFERENCE_TIMINGS)
    if reference_timing == "clock":
        return None
    if getattr(task, "path_time_fn", None) is None:
        raise ValueError(f"reference_timing='path': task {task.name!r} has no path to re-time "
                         f"its reference to; allowed: 'clock'")
    return task.path_time


def mppi_expert(
    task: Task,
    horizon: int = 20,
    samples: int | None = None,
    batch: int = 1,
    seed: int | Sequence[int] = 0,
    device: str = "cpu",
    **overrides: Any,
) -> MPPI:
    """The project's MPPI expert for a task (tuned for the cart-pole swing-up).

    Uses the task's nominal model (RK4 at ``task.dt``) and cost with
    :func:`swingup_config`.

    Parameters
    ----------
    task : Task
    horizon : int
        ``H`` (protocol: 20).
    samples : int, optional
        ``K``; default :data:`SWINGUP_SAMPLES`.
    batch : int
        Number ``E`` of independent controllers (the paper's parallel experts).
    seed : int or sequence of E ints
    device : str
    **overrides
        Further :class:`~octoolbox.controllers.mppi.MPPIConfig` fields.

    Raises
    ------
    ImportError
        torch is not installed (the message names ``pip install 'octoolbox[learn]'``).
    """
    from octoolbox.controllers.mppi import MPPI

    changes = dict(overrides, device=device)
    if samples is not None:
        changes["samples"] = samples
    config = swingup_config().replace(**changes)
    return MPPI(task.model(), task.cost, horizon, config, batch=batch, seed=seed)


__all__ = [
    "REFERENCE_TIMINGS",
    "SWINGUP_SAMPLES",
    "SWINGUP_SETTINGS",
    "build_expert",
    "build_trial_controllers",
    "default_controller",
    "expert_defaults",
    "mppi_expert",
    "path_time_for",
    "swingup_config",
]
