"""The gymnasium environment of one plant: a thin shell around an ``EpisodeBatch`` of one."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from octoolbox.envs.episodes import (
    EpisodeBatch,
    EpisodeSpec,
    check_actions,
    cost_spec,
    episode_options,
    task_spec,
)
from octoolbox.model.costs import Cost
from octoolbox.model.plant import Plant
from octoolbox.protocol.tasks import Task
from octoolbox.simulation import DIVERGENCE_LIMIT, divergence_reason

#: What an environment of a task takes besides the task (the task fixes the rest).
TASK_ARGUMENTS = ("steps", "preview", "divergence_cost", "params", "noise_std", "dtype",
                  "normalize_actions", "render_mode")
#: Observation and action dtypes an environment offers.
DTYPES = ("float64", "float32")


def make_spec(
    plant: Plant | None,
    cost: Cost | None,
    *,
    task: Task | str | None,
    dt: float | None,
    steps: int | None,
    x0: Any,
    reference: Any,
    preview: int | None,
    divergence_cost: float | None,
) -> EpisodeSpec:
    """The episodes of ``task``, or of ``plant`` under ``cost`` (see :class:`PlantEnv`).

    Raises
    ------
    ValueError
        ``task`` together with ``plant`` or ``cost``, or with what the task fixes (``dt``,
        ``x0``, ``reference``): the message names them and what a task takes; without a
        task, one of ``plant``, ``cost``, ``dt``, ``steps``, ``x0`` missing.
    """
    if task is not None:
        both = [n for n, v in (("plant", plant), ("cost", cost)) if v is not None]
        if both:
            raise ValueError(f"give either task or plant and cost, not both: task with "
                             f"{', '.join(both)}")
        spec = task_spec(task, steps=steps, preview=preview, divergence_cost=divergence_cost)
        fixed = [n for n, v in (("dt", dt), ("x0", x0), ("reference", reference))
                 if v is not None]
        if fixed:
            raise ValueError(
                f"{', '.join(fixed)} cannot be given with task {spec.name!r}, which fixes them "
                f"(dt = {spec.dt:g} s, its initial states and reference); with a task an "
                f"environment takes {', '.join(TASK_ARGUMENTS)}, and reset(options=...) takes "
                f"x0 and t0 for one episode. For another dt, build it from the task's plant "
                f"and a cost: PlantEnv(plant, cost, dt=..., steps=..., x0=...)"
            )
        return spec
    missing = [n for n, v in (("plant", plant), ("cost", cost), ("dt", dt), ("steps", steps),
                              ("x0", x0)) if v is None]
    if missing:
        raise ValueError(f"without a task, an environment needs plant, cost, dt, steps and x0; "
                         f"missing: {', '.join(missing)}")
    return cost_spec(plant, cost, dt=dt, steps=steps, x0=x0, reference=reference,
                     preview=preview, divergence_cost=divergence_cost)


def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if it is ``None`` or ``"rgb_array"``, else ``ValueError``."""
    if render_mode == "human":
        raise ValueError(
            "render_mode 'human' (a window) is not supported: these environments draw "
            "images; use render_mode='rgb_array' and show env.render()'s frames, or wrap the "
            "environment in gymnasium.wrappers.HumanRendering (needs pygame)"
        )
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
    return render_mode


class Interface:
    """The spaces of an environment and the maps between its units and the plant's.

    One object serves the single and the vector environment.

    Parameters
    ----------
    spec : EpisodeSpec
    dtype : {numpy.float64, numpy.float32} or str
        Dtype of observations and actions (the simulation runs in float64).
    normalize_actions : bool
        Actions in ``[-1, 1]``, mapped affinely onto the input bounds
        ``[plant.u_min, plant.u_max]`` (which must be finite); else inputs in physical
        units.

    Attributes
    ----------
    action_space, observation_space : gymnasium.spaces.Box
        Of one copy. States are bounded by the plant's domain and the divergence limit (a
        state beyond them ends the episode and is never observed); reference entries are
        unbounded.
    """

    def __init__(self, spec: EpisodeSpec, dtype: Any = np.float64,
                 normalize_actions: bool = False) -> None:
        try:
            self.dtype = np.dtype(dtype)
        except TypeError:
            self.dtype = None
        if self.dtype is None or self.dtype.name not in DTYPES:
            raise ValueError(f"dtype must be one of {', '.join(DTYPES)} (numpy.float32 or "
                             f"'float32'); got {dtype!r}")
        if not isinstance(normalize_actions, (bool, np.bool_)):
            raise TypeError(f"normalize_actions must be True or False; got {normalize_actions!r}")
        self.plant = plant = spec.plant
        self.normalize_actions = bool(normalize_actions)
        self.low, self.high = np.asarray(plant.u_min, float), np.asarray(plant.u_max, float)
        if self.normalize_actions and not np.all(np.isfinite(self.high - self.low)):
            raise ValueError(
                f"normalize_actions=True maps [-1, 1] onto the input bounds, which must be "
                f"finite; plant {plant.name!r} has u_min={self.low.tolist()}, "
                f"u_max={self.high.tolist()}"
            )
        def box(low: np.ndarray, high: np.ndarray) -> spaces.Box:
            return spaces.Box(low.astype(self.dtype), high.astype(self.dtype), low.shape,
                              self.dtype)

        ones = np.ones(plant.nu)
        self.action_space = (box(-ones, ones) if self.normalize_actions
                             else box(self.low, self.high))
        high = np.full(spec.obs_size, np.inf)
        high[: plant.nx] = np.minimum(plant.state_bound, DIVERGENCE_LIMIT)
        self.observation_space = box(-high, high)

    def inputs(self, actions: Any, shape: tuple[int, ...]) -> np.ndarray:
        """Plant inputs (float64, physical units) of ``actions`` of exactly ``shape``
        (``(nu,)`` or ``(B, nu)``), validated; not yet clamped."""
        U = check_actions(actions, shape, self.plant)
        if self.normalize_actions:
            U = self.low + (U + 1.0) * (0.5 * (self.high - self.low))
        return U

    def actions(self, inputs: Any) -> np.ndarray:
        """The environment's actions (its dtype) that apply plant ``inputs`` ``(..., nu)``
        [input units]: the inverse of :meth:`inputs`."""
        U = np.asarray(inputs, float)
        if self.normalize_actions:
            U = 2.0 * (U - self.low) / (self.high - self.low) - 1.0
        return U.astype(self.dtype)

    def observations(self, obs: np.ndarray) -> np.ndarray:
        """Observations in the environment's dtype."""
        return obs.astype(self.dtype, copy=False)


def make_env(**kwargs: Any) -> gym.Env:
    """The registered ids' entry point: a :class:`PlantEnv` of ``kwargs``.

    Being a function, not the class, it keeps ``gym.make`` from turning
    ``render_mode="human"`` into ``"rgb_array"`` behind a ``HumanRendering`` wrapper, so the
    environment refuses it by name; ``"rgb_array_list"`` is wrapped in
    ``gymnasium.wrappers.RenderCollection``, as ``gym.make`` does.

    Parameters
    ----------
    **kwargs
        The arguments of :class:`PlantEnv`.

    Returns
    -------
    gymnasium.Env
        The :class:`PlantEnv`, or its ``RenderCollection`` for ``"rgb_array_list"``.
    """
    if kwargs.get("render_mode") == "rgb_array_list":
        from gymnasium.wrappers import RenderCollection

        return RenderCollection(PlantEnv(**{**kwargs, "render_mode": "rgb_array"}))
    return PlantEnv(**kwargs)


class PlantEnv(gym.Env):
    """A gymnasium environment of any plant: a protocol task or a plant and a cost.

    Give either ``task`` or ``plant``, ``cost``, ``dt``, ``steps`` and ``x0``.
    Observation, reward, termination and reset options are described in
    :mod:`octoolbox.envs` (``docs/environments.md``).

    Parameters
    ----------
    plant : Plant, optional
        Any plant, e.g. one from :meth:`Plant.from_expressions`.
    cost : Cost, optional
        The reward is ``-l(x_k, u_k, r_k)`` per step, ``-lf(x_T, r_T)`` added at the end.
    task : Task or str, optional
        A :class:`~octoolbox.protocol.tasks.Task` or ``"plant/task"`` (``"cartpole/swingup"``):
        the reward is minus the protocol's per-step cost.
    dt : float, optional
        Step [s] (without a task; a task has its own).
    steps : int, optional
        Episode length (a task's test-episode length by default).
    x0 : array_like (nx,) or callable, optional
        Initial state, or ``rng -> x0`` (without a task; a task samples its own).
    reference : array_like (nr,) or callable, optional
        The cost's reference, constant or ``times (m,) -> (m, nr)``.
    preview : int, optional
        Reference rows in the observation (10 for a tracking task).
    divergence_cost : float, optional
        Reward lost on the step that diverges (a task's failure threshold, else 1000).
    params : dict, optional
        Parameter values of the simulated plant for every episode (reset options override).
    noise_std : float or array_like (nu,)
        Control-noise std for every episode [input units].
    dtype : {numpy.float64, numpy.float32}
        Dtype of observations and actions (default float64; the simulation is float64).
    normalize_actions : bool
        Actions in ``[-1, 1]`` mapped affinely onto the input bounds (default ``False``:
        inputs in physical units).
    render_mode : {None, "rgb_array"}
        ``"human"`` is refused (no window); ``gym.make`` also takes ``"rgb_array_list"``.

    Raises
    ------
    ValueError
        An argument missing, given with a task that fixes it, or invalid (the message names
        it, what is allowed and what was given).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        plant: Plant | None = None,
        cost: Cost | None = None,
        *,
        task: Task | str | None = None,
        dt: float | None = None,
        steps: int | None = None,
        x0: Any = None,
        reference: Any = None,
        preview: int | None = None,
        divergence_cost: float | None = None,
        params: dict | None = None,
        noise_std: Any = None,
        dtype: Any = np.float64,
        normalize_actions: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self.episodes = make_spec(plant, cost, task=task, dt=dt, steps=steps, x0=x0,
                                  reference=reference, preview=preview,
                                  divergence_cost=divergence_cost)
        self.defaults = {"params": params, "noise_std": noise_std}
        episode_options(self.episodes, self.defaults, 1)  # fail here, not at the first reset
        self.interface = Interface(self.episodes, dtype, normalize_actions)
        self._batch = EpisodeBatch(self.episodes, 1, vectorized=False,
                                   record=render_mode is not None)
        self.action_space = self.interface.action_space
        self.observation_space = self.interface.observation_space
        self.metadata = {**self.metadata, "render_fps": max(1, round(1 / self.episodes.dt))}
        self._reset_done = False

    @property
    def state(self) -> np.ndarray:
        """The plant's current state ``(nx,)`` in physical units (float64)."""
        return self._batch.X[0].copy()

    @property
    def time(self) -> float:
        """The reference time [s] of the current state (``info["time"]``)."""
        return float(self._batch.times[0])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` keys: ``params``, ``noise_std``, ``perturbation``,
        ``x0``, ``t0`` (for this episode; the constructor's settings where absent)."""
        super().reset(seed=seed)
        self._batch.options = episode_options(self.episodes, options, 1, self.defaults)
        self._batch.start([0], [self.np_random])
        self._reset_done = True
        return self.interface.observations(self._batch.observe()[0]), {"time": self.time}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action (nu,)`` (inputs, or ``[-1, 1]`` with ``normalize_actions``) for one
        step of ``dt``."""
        if not self._reset_done:
            raise RuntimeError("call reset() before step()")
        plant = self.episodes.plant
        U = self.interface.inputs(action, (plant.nu,))[None, :]
        reward, terminated, truncated, applied = self._batch.step(
            U, [self.np_random], np.ones(1, bool)
        )
        info = {"time": self.time, "input": applied[0], "diverged": bool(terminated[0])}
        if terminated[0]:
            t = info["time"] + self.episodes.dt  # the diverged copy's clock stays put
            info["diverged_reason"] = divergence_reason(plant, self._batch.X_reached[0], t)
        return (self.interface.observations(self._batch.observe()[0]), float(reward[0]),
                bool(terminated[0]), bool(truncated[0]), info)

    def render(self) -> np.ndarray | None:
        """The episode so far as an RGB image ``(height, width, 3)`` (``render_mode="rgb_array"``),
        drawn by :func:`octoolbox.plotting.render_frame`."""
        if self.render_mode is None:
            gym.logger.warn("render() needs render_mode='rgb_array' at construction")
            return None
        return self._batch.frame(0)
