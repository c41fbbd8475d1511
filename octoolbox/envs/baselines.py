"""Baselines on an environment: any policy's episode return, and the task's MPC expert's.

The expert is :func:`octoolbox.experts.build_expert` of the environment's task (the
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
) -> float:
    """The return (sum of rewards) of one episode of ``env`` under ``policy``.

    Parameters
    ----------
    env : gymnasium.Env
        A single environment (``gym.make``), wrapped or not.
    policy : callable
        ``obs -> action`` in the environment's action space (e.g.
        ``lambda obs: model.predict(obs, deterministic=True)[0]`` of stable-baselines3).
    seed : int, optional
        Seed of the reset (the same seed gives the same initial state).
    options : dict, optional
        Reset options (``params``, ``noise_std``, ``perturbation``, ``x0``, ``t0``).

    Returns
    -------
    float
        The return; for a registered id minus the protocol metric of the episode.

    Raises
    ------
    TypeError
        ``env`` is a vector environment or ``policy`` is not callable.
    """
    if isinstance(env, gym.vector.VectorEnv) or not isinstance(env, gym.Env):
        raise TypeError(f"env must be a single gymnasium environment (gym.make), not "
                        f"{type(env).__name__}")
    if not callable(policy):
        raise TypeError(f"policy must be a callable obs -> action; got {type(policy).__name__}")
    obs, _ = env.reset(seed=seed, options=options)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    return total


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

    Parameters
    ----------
    env : gymnasium.Env
        An environment of a task (``gym.make`` of a registered id, or
        ``PlantEnv(task=...)``), wrapped or not; any ``dtype`` and ``normalize_actions``.
    seed : int, optional
        Seed of the reset.
    options : dict, optional
        Reset options; a perturbation changes only the simulated plant (the expert plans
        with the nominal one, as in the protocol).
    controller : {"ilqg", "mppi"}, optional
        Default: the task's expert (:attr:`Task.expert <octoolbox.tasks.Task>`).
    horizon : int, optional
        Default: the task's (:meth:`Task.settings_of <octoolbox.tasks.Task.settings_of>`).
    expert_seed : int
        Seed of the planner's sampling (MPPI).

    Returns
    -------
    float
        The episode's return (minus the protocol metric for a registered id).

    Raises
    ------
    TypeError
        ``env`` is not (a wrapper of) a :class:`~octoolbox.envs.PlantEnv`.
    ValueError
        The environment was built from a plant and a cost (no task, so no expert), or the
        expert cannot be built (``"mppi"`` without torch).
    """
    base = getattr(env, "unwrapped", None)
    if not isinstance(base, PlantEnv):
        raise TypeError(f"env must be an octoolbox environment (PlantEnv, or gym.make of one "
                        f"of octoolbox.envs.ENV_IDS); got {type(env).__name__}")
    task = base.episodes.task
    if task is None:
        raise ValueError(f"environment {base.episodes.name!r} was built from a plant and a cost, "
                         f"so it has no task and no expert; build it with PlantEnv(task=...)")
    from octoolbox.experts import build_expert

    expert = build_expert(task, controller, horizon=horizon, seed=expert_seed)

    def policy(obs: np.ndarray) -> np.ndarray:
        return base.interface.actions(expert(base.state, base.time))

    return episode_return(env, policy, seed=seed, options=options)


__all__ = ["episode_return", "expert_return"]
