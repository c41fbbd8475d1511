"""The protocol's episode metrics and success test (pure functions).

- Quadcopter: the sum, over every simulated position after the initial one,
  of the distance to the nearest point of the target curve [m].
- Cart-pole: over the second half of the episode, the sum over steps of the
  distance of ``(x, wrap(theta))`` to ``(0, 0)``.

An episode whose cost exceeds ``FAILURE_THRESHOLD`` (or that diverged) fails.

The ``*_step_cost`` functions give the same metrics one step at a time (the
gymnasium environments' rewards): summed over the states ``k = 1 .. T`` of an
episode they equal the episode functions.
"""

from __future__ import annotations

import numpy as np

from octoolbox.model.plant import wrap_angle
from octoolbox.protocol.curves import Curve

FAILURE_THRESHOLD = 100.0


def tracking_cost(states, curve: Curve) -> float:
    """Protocol cost of a quadcopter episode with ``states (T+1, 12)``.

    Non-finite states (a diverged episode) give ``inf``.
    """
    X = np.asarray(states, float)
    if not np.all(np.isfinite(X)):
        return float("inf")
    return float(np.sum(curve.distance(X[1:, :3])))


def swingup_cost(states) -> float:
    """Protocol cost of a cart-pole episode with ``states (T+1, 4)``.

    Uses the last ``T // 2`` states (the second half of the episode).
    """
    X = np.asarray(states, float)
    if not np.all(np.isfinite(X)):
        return float("inf")
    T = X.shape[0] - 1
    tail = X[T - T // 2 + 1 :] if T > 1 else X[-1:]
    return float(np.sum(np.hypot(tail[:, 0], wrap_angle(tail[:, 1]))))


def tracking_step_cost(states, curve: Curve) -> np.ndarray:
    """Per-step tracking cost [m] of states ``(B, 12)``: distance of each position to ``curve``."""
    return curve.distance(np.asarray(states, float)[:, :3])


def swingup_step_cost(states, k, steps: int) -> np.ndarray:
    """Per-step swing-up cost of states ``(B, 4)`` that are the ``k (B,)``-th of episodes of
    ``steps`` steps: ``hypot(x, wrap(theta))`` in the scored second half, 0 before it."""
    X = np.asarray(states, float)
    first = min(steps - steps // 2 + 1, steps)  # the first state swingup_cost scores
    scored = np.asarray(k) >= first
    return np.where(scored, np.hypot(X[:, 0], wrap_angle(X[:, 1])), 0.0)


def is_success(cost, threshold: float = FAILURE_THRESHOLD):
    """The protocol's one success rule: the episode cost is finite and at most ``threshold``
    (a cost exactly at the threshold succeeds; NaN and ``inf`` fail).

    ``cost`` a number gives a ``bool``; an array of costs gives a bool array, one per
    episode (:func:`octoolbox.protocol.evaluation.summarize` counts the successes of a cell with it,
    and :meth:`octoolbox.protocol.tasks.Task.success` is this rule at the task's threshold).
    """
    costs = np.asarray(cost, float)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(costs) & (costs <= threshold)
    return bool(ok) if ok.ndim == 0 else ok
