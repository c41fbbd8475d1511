"""Success rate and cost of a controller over protocol trials, all run as one batch."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from octoolbox.simulation import simulate_batch


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Outcome of ``n`` trials.

    Attributes
    ----------
    costs : ndarray, shape (n,)
        Protocol cost per trial (``inf`` when the simulation diverged).
    success : ndarray of bool, shape (n,)
    """

    costs: np.ndarray
    success: np.ndarray

    @property
    def success_rate(self) -> float:
        """Fraction of successful trials."""
        return float(self.success.mean())

    @property
    def cost_mean(self) -> float:
        """Mean cost over successful trials (NaN if none)."""
        good = self.costs[self.success]
        return float(good.mean()) if good.size else math.nan

    @property
    def cost_std(self) -> float:
        good = self.costs[self.success]
        return float(good.std()) if good.size else math.nan

    def summary(self) -> dict[str, float]:
        return {"success_rate": self.success_rate, "cost_mean": self.cost_mean,
                "cost_std": self.cost_std, "trials": int(self.costs.size)}


def trial_conditions(task: Any, trials: int, seed: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Initial states ``(n, nx)``, start times ``(n,)`` and per-trial noise seeds of ``seed``."""
    x_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)
    X0, t0 = task.sample_initial_states(trials, np.random.default_rng(x_seq))
    return X0, t0, [int(s) for s in noise_seq.generate_state(trials)]


def evaluate(
    task: Any,
    controller: Any,
    trials: int = 128,
    seed: int = 0,
    steps: int | None = None,
    params: dict[str, float] | None = None,
    noise_std: Any = 0.0,
) -> Evaluation:
    """Run ``trials`` protocol trials of a batch controller and score them.

    Parameters
    ----------
    task : Task
    controller : batch controller
        ``reset(seeds)`` is called with the trials' seeds first.
    trials : int
    seed : int
        Seeds the initial states and the control noise.
    steps : int, optional
        Episode length (default: the task's test length).
    params : dict, optional
        Parameter changes of the simulated plant only.
    noise_std : float or array_like (nu,)
        Std of the noise added to every applied control.
    """
    X0, t0, seeds = trial_conditions(task, trials, seed)
    plant = task.plant if not params else task.plant.with_params(**params)
    controller.reset(seeds)
    batch = simulate_batch(
        plant, controller, X0, steps or task.steps, task.dt, t0=t0, noise_std=noise_std,
        seeds=seeds,
    )
    return score(task, batch.states, batch.diverged)


def score(task: Any, states: np.ndarray, diverged: np.ndarray) -> Evaluation:
    """Protocol costs of episodes ``states (n, T+1, nx)``; diverged ones cost ``inf``."""
    costs = np.array([
        math.inf if d else float(task.metric(s)) for s, d in zip(states, diverged, strict=True)
    ])
    costs = np.where(np.isfinite(costs), costs, math.inf)
    return Evaluation(costs, np.array([task.success(c) for c in costs], bool))
