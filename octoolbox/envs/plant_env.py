"""The gymnasium environment of one plant: a thin shell around an ``EpisodeBatch`` of one."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from octoolbox.costs import Cost
from octoolbox.envs.episodes import (
    EpisodeBatch,
    EpisodeSpec,
    check_actions,
    cost_spec,
    episode_options,
    task_spec,
)
from octoolbox.plant import Plant
from octoolbox.simulation import DIVERGENCE_LIMIT, divergence_reason
from octoolbox.tasks import Task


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
    """The episodes of ``task``, or of ``plant`` under ``cost`` (see :class:`PlantEnv`)."""
    if task is not None:
        given = [n for n, v in (("plant", plant), ("cost", cost), ("dt", dt), ("x0", x0),
                                ("reference", reference)) if v is not None]
        if given:
            raise ValueError(f"give either task or plant and cost, not both: task with "
                             f"{', '.join(given)}")
        return task_spec(task, steps=steps, preview=preview, divergence_cost=divergence_cost)
    missing = [n for n, v in (("plant", plant), ("cost", cost), ("dt", dt), ("steps", steps),
                              ("x0", x0)) if v is None]
    if missing:
        raise ValueError(f"without a task, an environment needs plant, cost, dt, steps and x0; "
                         f"missing: {', '.join(missing)}")
    return cost_spec(plant, cost, dt=dt, steps=steps, x0=x0, reference=reference,
                     preview=preview, divergence_cost=divergence_cost)


def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if it is ``None`` or ``"rgb_array"``, else ``ValueError``."""
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
    return render_mode


def spaces_of(spec: EpisodeSpec) -> tuple[spaces.Box, spaces.Box]:
    """Action space (the input bounds, physical units) and observation space of ``spec``.

    States are bounded by the plant's domain and the divergence limit (a state beyond
    them ends the episode and is never observed); reference entries are unbounded.
    """
    plant = spec.plant
    action = spaces.Box(plant.u_min, plant.u_max, (plant.nu,), np.float64)
    high = np.full(spec.obs_size, np.inf)
    high[: plant.nx] = np.minimum(plant.state_bound, DIVERGENCE_LIMIT)
    observation = spaces.Box(-high, high, (spec.obs_size,), np.float64)
    return action, observation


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
        A :class:`~octoolbox.tasks.Task` or ``"plant/task"`` (``"cartpole/swingup"``):
        the reward is minus the protocol's per-step cost.
    dt : float, optional
        Step [s] (a task's own by default).
    steps : int, optional
        Episode length (a task's test-episode length by default).
    x0 : array_like (nx,) or callable, optional
        Initial state, or ``rng -> x0`` (a task samples its own).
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
    render_mode : {None, "rgb_array"}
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
        render_mode: str | None = None,
    ) -> None:
        self.episodes = make_spec(plant, cost, task=task, dt=dt, steps=steps, x0=x0,
                                  reference=reference, preview=preview,
                                  divergence_cost=divergence_cost)
        self.defaults = {"params": params, "noise_std": noise_std}
        episode_options(self.episodes, self.defaults, 1)  # fail here, not at the first reset
        self.render_mode = check_render_mode(render_mode)
        self._batch = EpisodeBatch(self.episodes, 1, vectorized=False,
                                   record=render_mode is not None)
        self.action_space, self.observation_space = spaces_of(self.episodes)
        self.metadata = {**self.metadata, "render_fps": max(1, round(1 / self.episodes.dt))}
        self._reset_done = False

    @property
    def state(self) -> np.ndarray:
        """The plant's current state ``(nx,)`` in physical units."""
        return self._batch.X[0].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` keys: ``params``, ``noise_std``, ``perturbation``,
        ``x0``, ``t0`` (for this episode; the constructor's settings where absent)."""
        super().reset(seed=seed)
        self._batch.options = episode_options(self.episodes, options, 1, self.defaults)
        self._batch.start([0], [self.np_random])
        self._reset_done = True
        return self._batch.observe()[0], {"time": float(self._batch.times[0])}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action (nu,)`` [input units] for one step of ``dt``."""
        if not self._reset_done:
            raise RuntimeError("call reset() before step()")
        plant = self.episodes.plant
        U = check_actions(action, (plant.nu,), plant)[None, :]
        reward, terminated, truncated, applied = self._batch.step(
            U, [self.np_random], np.ones(1, bool)
        )
        info = {"time": float(self._batch.times[0]), "input": applied[0],
                "diverged": bool(terminated[0])}
        if terminated[0]:
            t = info["time"] + self.episodes.dt  # the diverged copy's clock stays put
            info["diverged_reason"] = divergence_reason(plant, self._batch.X_reached[0], t)
        return (self._batch.observe()[0], float(reward[0]), bool(terminated[0]),
                bool(truncated[0]), info)

    def render(self) -> np.ndarray | None:
        """The episode so far as an RGB image ``(height, width, 3)`` (``render_mode="rgb_array"``),
        drawn by :func:`octoolbox.plotting.render_frame`."""
        if self.render_mode is None:
            gym.logger.warn("render() needs render_mode='rgb_array' at construction")
            return None
        return self._batch.frame(0)
