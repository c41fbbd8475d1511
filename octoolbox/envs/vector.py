"""The vector environment: ``num_envs`` copies stepped by one lowered numpy call per step.

``gym.make_vec(id, num_envs, vectorization_mode="vector_entry_point")`` builds it for the
registered ids. Copy ``i`` behaves exactly like a :class:`~octoolbox.envs.PlantEnv` seeded
``seed + i`` (the ``SyncVectorEnv`` convention): its own random generator for initial
states and control noise, and the next-step autoreset of gymnasium's vector
environments (the step after an episode ends returns the new episode's first
observation, reward 0, and ignores that copy's action).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from octoolbox.envs.episodes import EpisodeBatch, episode_options
from octoolbox.envs.plant_env import Interface, check_render_mode, make_spec
from octoolbox.model.costs import Cost
from octoolbox.model.plant import Plant
from octoolbox.protocol.tasks import Task


class PlantVectorEnv(VectorEnv):
    """``num_envs`` copies of a :class:`~octoolbox.envs.PlantEnv`, stepped together.

    Parameters are those of :class:`~octoolbox.envs.PlantEnv` (``dtype`` and
    ``normalize_actions`` included), and ``max_episode_steps``: ``gym.make_vec`` passes the
    registered spec's, and a copy is truncated after it as gymnasium's ``TimeLimit``
    truncates a single environment (``None`` or ``-1``: only after ``steps``).
    ``render()`` returns one image per copy. A ``reset`` with ``options`` applies
    them to every copy and to the copies' automatic resets after it; each
    ``params`` value may be a number or one value per copy (``(num_envs,)``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": 25}

    def __init__(
        self,
        num_envs: int = 1,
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
        max_episode_steps: int | None = None,
    ) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer; got {num_envs!r}")
        if max_episode_steps is not None and (
                not isinstance(max_episode_steps, (int, np.integer))
                or not (max_episode_steps == -1 or max_episode_steps >= 1)):
            raise ValueError(f"max_episode_steps must be a positive integer, -1 or None; got "
                             f"{max_episode_steps!r}")
        self.max_episode_steps = (None if max_episode_steps in (None, -1)
                                  else int(max_episode_steps))
        self.episodes = make_spec(plant, cost, task=task, dt=dt, steps=steps, x0=x0,
                                  reference=reference, preview=preview,
                                  divergence_cost=divergence_cost)
        self.num_envs = int(num_envs)
        self.defaults = {"params": params, "noise_std": noise_std}
        self.render_mode = check_render_mode(render_mode)
        self._batch = EpisodeBatch(self.episodes, self.num_envs, vectorized=True,
                                   record=render_mode is not None)
        self._batch.options = episode_options(self.episodes, self.defaults, self.num_envs)
        self.interface = Interface(self.episodes, dtype, normalize_actions)
        self.single_action_space = self.interface.action_space
        self.single_observation_space = self.interface.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": max(1, round(1 / self.episodes.dt))}
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._done = np.zeros(self.num_envs, bool)
        self._all = np.ones(self.num_envs, bool)

    @property
    def states(self) -> np.ndarray:
        """The copies' current states ``(num_envs, nx)`` in physical units."""
        return self._batch.X.copy()

    def _seeds(self, seed: int | Sequence[int] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or {self.num_envs} seeds; got {len(seeds)}")
        return seeds

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every copy; copy ``i`` is seeded ``seed + i``."""
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        for i, s in enumerate(self._seeds(seed)):
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(s)
        self._batch.options = episode_options(self.episodes, options, self.num_envs,
                                              self.defaults)
        self._batch.start(range(self.num_envs), self._rngs)
        self._done[:] = False
        return self._observe(), self._info(self._all, None, None)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply ``actions (num_envs, nu)``; copies whose episode ended last step restart."""
        if self._rngs[0] is None:
            raise RuntimeError("call reset() before step()")
        U = self.interface.inputs(actions, (self.num_envs, self.episodes.plant.nu))
        active = ~self._done
        elapsed = self._batch.k + 1  # TimeLimit counts the step that diverges too
        reward, terminated, truncated, applied = self._batch.step(U, self._rngs, active)
        if self.max_episode_steps is not None:
            truncated |= active & (elapsed >= self.max_episode_steps)
        restart = np.flatnonzero(self._done)
        if restart.size:
            self._batch.start(restart, self._rngs)
        self._done = terminated | truncated
        return (self._observe(), reward, terminated, truncated,
                self._info(active, applied, terminated))

    def _observe(self) -> np.ndarray:
        return self.interface.observations(self._batch.observe())

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each copy's episode so far as an RGB image (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() needs render_mode='rgb_array' at construction")
            return None
        return tuple(self._batch.frame(i) for i in range(self.num_envs))

    def _info(self, stepped: np.ndarray, applied: np.ndarray | None,
              diverged: np.ndarray | None) -> dict[str, Any]:
        """Gymnasium's vector info layout: ``key`` arrays with ``_key`` masks of valid rows."""
        info: dict[str, Any] = {"time": self._batch.times, "_time": self._all.copy()}
        if applied is not None:
            info.update(input=applied, _input=stepped.copy(), diverged=diverged,
                        _diverged=stepped.copy())
        return info
