"""Baselines on an environment: any policy's episode return, and the task's MPC expert's.

The expert is :func:`octoolbox.protocol.experts.build_expert` of the environment's task (the
cart-pole's MPPI, the quadcopter's iLQG), planning with the nominal model as in the
protocol; it reads the simulated state and the reference time from the environment (not the
observation) and its inputs are turned into the environment's actions (``[-1, 1]`` where
``normalize_actions`` is on). Its return is what a learned policy is measured against.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from octoolbox.envs.plant_env import PlantEnv


def episode_return(
    env: gym.Env,
    policy: Callable[[np.ndarray], Any],
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    states: list | None = None,
) -> float:
    """The return (sum of rewards) of one episode of ``env`` under ``policy``.

    Parameters
    ----------
    env : gymnasium.Env
        A single environment (``gym.make``), wrapped or not.
    policy : callable
        ``obs -> action`` in the environment's action space (e.g.
        ``lambda obs: model.predict(obs, deterministic=True)[0]`` of stable-baselines3, or
        :func:`expert_policy`). A policy with a ``reset()`` method is reset first.
    seed : int, optional
        Seed of the reset (the same seed gives the same initial state).
    options : dict, optional
        Reset options (``params``, ``noise_std``, ``perturbation``, ``x0``, ``t0``).
    states : list, optional
        The plant's states ``(nx,)`` [physical units] of the episode, the initial one and
        one after each step, are appended to it (an octoolbox environment only).

    Returns
    -------
    float
        The return; for a registered id minus the protocol metric of the episode.

    Raises
    ------
    TypeError
        ``env`` is a vector environment, ``policy`` is not callable, or ``states`` is given
        for an environment that is not an octoolbox one.
    """
    if isinstance(env, gym.vector.VectorEnv) or not isinstance(env, gym.Env):
        raise TypeError(f"env must be a single gymnasium environment (gym.make), not "
                        f"{type(env).__name__}")
    if not callable(policy):
        raise TypeError(f"policy must be a callable obs -> action; got {type(policy).__name__}")
    if states is not None:
        _plant_env(env)
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    obs, _ = env.reset(seed=seed, options=options)
    total, done = 0.0, False
    while not done:
        if states is not None:
            states.append(env.unwrapped.state)
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    if states is not None:
        states.append(env.unwrapped.state)
    return total


class ExpertPolicy:
    """The MPC expert of an environment's task as a policy ``obs -> action``
    (:func:`expert_policy`); ``reset()`` starts a new episode's warm start."""

    def __init__(self, env: PlantEnv, expert: Any, seed: int) -> None:
        self.env, self.expert, self.seed = env, expert, seed

    def reset(self) -> None:
        """Forget the last episode's plan (and reseed MPPI's sampling)."""
        self.expert.reset(self.seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The expert's input at the environment's state and time, as an action."""
        env = self.env
        return env.interface.actions(self.expert(env.state, env.time))


def expert_policy(
    env: gym.Env,
    controller: str | None = None,
    *,
    horizon: int | None = None,
    seed: int = 0,
) -> ExpertPolicy:
    """The task's MPC expert (:func:`octoolbox.protocol.experts.build_expert`) as a policy of
    ``env``.

    It reads the simulated state and the reference time from the environment, not the
    observation, and returns its input as the environment's action (``[-1, 1]`` with
    ``normalize_actions``, in the environment's dtype).

    Parameters
    ----------
    env : gymnasium.Env
        An environment of a task (``gym.make`` of a registered id, or
        ``PlantEnv(task=...)``), wrapped or not; any ``dtype`` and ``normalize_actions``.
    controller : {"ilqg", "mppi"}, optional
        Default: the task's expert (:attr:`Task.expert <octoolbox.protocol.tasks.Task>`).
    horizon : int, optional
        Default: the task's (:meth:`Task.settings_of <octoolbox.protocol.tasks.Task.settings_of>`).
    seed : int
        Seed of the planner's sampling (MPPI), reused at every ``reset()``.

    Returns
    -------
    ExpertPolicy

    Raises
    ------
    TypeError
        ``env`` is not (a wrapper of) a :class:`~octoolbox.envs.PlantEnv`.
    ValueError
        The environment was built from a plant and a cost (no task, so no expert), or the
        expert cannot be built (``"mppi"`` without torch).
    """
    base = _plant_env(env)
    task = base.episodes.task
    if task is None:
        raise ValueError(f"environment {base.episodes.name!r} was built from a plant and a cost, "
                         f"so it has no task and no expert; build it with PlantEnv(task=...)")
    from octoolbox.protocol.experts import build_expert

    return ExpertPolicy(base, build_expert(task, controller, horizon=horizon, seed=seed), seed)


def expert_return(
    env: gym.Env,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    controller: str | None = None,
    horizon: int | None = None,
    expert_seed: int = 0,
) -> float:
    """The return of one episode of ``env`` under its task's MPC expert.

    :func:`episode_return` of :func:`expert_policy`: ``seed`` and ``options`` are the
    reset's (a perturbation changes only the simulated plant: the expert plans with the
    nominal one, as in the protocol), ``controller``, ``horizon`` and ``expert_seed`` the
    expert's. Raises as those two do.
    """
    policy = expert_policy(env, controller, horizon=horizon, seed=expert_seed)
    return episode_return(env, policy, seed=seed, options=options)


def _plant_env(env: gym.Env) -> PlantEnv:
    base = getattr(env, "unwrapped", None)
    if not isinstance(base, PlantEnv):
        raise TypeError(f"env must be an octoolbox environment (PlantEnv, or gym.make of one "
                        f"of octoolbox.envs.ENV_IDS); got {type(env).__name__}")
    return base


__all__ = ["ExpertPolicy", "episode_return", "expert_policy", "expert_return"]
