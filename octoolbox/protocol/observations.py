"""Observations of a tracking task: the state, then its previewed reference.

One pure function serves the environments (:mod:`octoolbox.envs`) and the learned
policies' optional reference inputs (``learn``'s ``PolicyConfig.reference_preview``),
so both see the same numbers for the same state and time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from octoolbox.model.plant import wrap_angle


def reference_observation(
    X: np.ndarray,
    times: np.ndarray,
    reference_fn: Callable[[np.ndarray], np.ndarray],
    preview: int,
    dt: float,
    relative: bool = True,
    periodic_states: Sequence[int] = (),
) -> np.ndarray:
    """``[x, r(t), r(t + dt), ..., r(t + (preview - 1) dt)]`` for each state.

    Parameters
    ----------
    X : ndarray, shape (..., nx)
        States in physical units.
    times : ndarray, shape (...)
        Each state's reference time [s] (the episode's ``t0`` plus its elapsed time).
    reference_fn : callable
        ``times (m,) [s] -> (m, nr)``, the cost's reference.
    preview : int
        Reference rows (>= 0); 0 returns a copy of ``X``.
    dt : float
        Time between the rows [s].
    relative : bool
        Give the first ``nx`` entries of each row as ``r[:nx] - x`` (``nr >= nx``: those
        entries are a state), the angles of ``periodic_states`` wrapped to
        ``[-pi, pi)``; the rest (e.g. feed-forward inputs) as they are.

    Returns
    -------
    ndarray, shape (..., nx + preview * nr), float64
    """
    X = np.asarray(X, float)
    times = np.asarray(times, float)
    if times.shape != X.shape[:-1]:
        raise ValueError(f"times must have shape {X.shape[:-1]} (one per state); got "
                         f"{times.shape}")
    if not isinstance(preview, (int, np.integer)) or preview < 0:
        raise ValueError(f"preview must be an integer >= 0; got {preview!r}")
    if preview == 0:
        return X.copy()
    nx = X.shape[-1]
    rows = times[..., None] + dt * np.arange(preview)
    R = np.asarray(reference_fn(rows.reshape(-1)), float)
    R = R.reshape(*rows.shape, -1)
    if relative:
        if R.shape[-1] < nx:
            raise ValueError(f"a relative reference needs nr >= nx = {nx}; got nr = "
                             f"{R.shape[-1]}")
        R[..., :nx] -= X[..., None, :]
        for i in periodic_states:
            R[..., i] = wrap_angle(R[..., i])
    return np.concatenate([X, R.reshape(*X.shape[:-1], -1)], axis=-1)
