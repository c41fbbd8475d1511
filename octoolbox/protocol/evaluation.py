"""Protocol evaluation: many seeded trials of a controller under a perturbation.

Every trial has its own seed (derived from the evaluation seed), its own
initial state from the task's distribution and, under ``x0+R``, its own
offset, so the same call gives the same numbers. Trials run as one batch:
a batch controller is stepped once per time step for all trials; otherwise
one controller per trial is built by a factory. :func:`evaluate_mppi` runs the MPPI
expert's trials as one batch of experts (it imports torch; the rest of the module does not).

The splits (``docs/protocol.md``): Table 1's test trials are those of evaluation seed
:data:`TEST_SEED`; the evaluation seeds :data:`VALIDATION_SEEDS` (and DAgger's validation
episodes, ``octoolbox_learn.dagger.validation_seed``) are the validation split, whose trials share
no
trial seed and no initial-state stream with the test trials (``tests/octoolbox/test_evaluation.py``
enumerates them). ``evaluation.json`` files (:data:`EVALUATION_FORMAT`) hold success rates
as fractions; :func:`read_evaluation` also reads the older files, which held them in percent.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from octoolbox.checks import check_int
from octoolbox.controllers.base import BatchController
from octoolbox.protocol.metrics import is_success
from octoolbox.protocol.perturbations import Perturbation
from octoolbox.protocol.tasks import Task, canonical_plant
from octoolbox.simulation import TrajectoryBatch, simulate_batch

# Table 1's test trials: `octool evaluate --seed 0` (128 trials a cell).
TEST_SEED = 0
# The validation split: `octool evaluate --seed N` for N in this range (128 trials a seed).
# Recipe decisions cite these (and DAgger's validation episodes), never TEST_SEED's.
VALIDATION_SEEDS = range(1, 100)

# evaluation.json's layout: 2 = success rates as fractions, the plant's canonical name;
# files without a "format" key (1) hold them in percent and may name the plant "quadcopter".
EVALUATION_FORMAT = 2


@dataclasses.dataclass(frozen=True)
class CellResult:
    """One cell of a results table.

    ``success_rate`` is the fraction of successful trials in [0, 1] (:attr:`success_percent`
    for printing); ``cost_mean``/``cost_std`` are over the successful trials only (NaN when
    none succeeded); ``costs`` per trial (``inf`` for a diverged one). The JSON form
    (:meth:`as_dict`, ``evaluation.json`` of :data:`EVALUATION_FORMAT` 2) keeps the fraction
    too; :meth:`from_dict` reads it back (from ``successes / trials``, so a file of the older
    format, in percent, reads back the same).
    """

    label: str
    trials: int
    successes: int
    success_rate: float
    cost_mean: float
    cost_std: float
    costs: tuple[float, ...]

    @property
    def success_percent(self) -> float:
        """``success_rate`` in percent (for printing)."""
        return 100.0 * self.success_rate

    def as_dict(self) -> dict[str, Any]:
        """Plain types (JSON): non-finite numbers as None, ``success_rate`` a fraction."""
        d = dataclasses.asdict(self)
        d["costs"] = [c if np.isfinite(c) else None for c in self.costs]
        for k in ("cost_mean", "cost_std"):
            d[k] = None if not np.isfinite(d[k]) else d[k]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CellResult:
        """The inverse of :meth:`as_dict` (None: ``inf`` for a cost, NaN for a statistic).

        The fraction is ``successes / trials`` (exactly what :func:`summarize` computes, so a
        cell read back writes the same fraction again, whichever format it was read from).
        """
        trials, successes = int(d["trials"]), int(d["successes"])
        return cls(
            label=d["label"], trials=trials, successes=successes,
            success_rate=successes / trials,
            cost_mean=np.nan if d["cost_mean"] is None else float(d["cost_mean"]),
            cost_std=np.nan if d["cost_std"] is None else float(d["cost_std"]),
            costs=tuple(np.inf if c is None else float(c) for c in d["costs"]),
        )


def trial_seeds(seed: int, trials: int) -> np.ndarray:
    """Per-trial seeds ``(trials,)`` derived from one evaluation seed."""
    state = np.random.SeedSequence(int(seed)).generate_state(trials, dtype=np.uint32)
    return state.astype(np.int64)


def trial_initial_states(
    task: Task, trials: int, seed: int, perturbation: Perturbation | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Initial states ``(trials, nx)`` and start times ``(trials,)`` for an evaluation.

    Under ``x0+R`` each position is moved by a vector drawn uniformly on the
    sphere of radius ``R`` (the reference is unchanged); ``x0xy+R`` and
    ``x0z+R`` keep the same draws' horizontal or vertical part, rescaled to ``R``.
    """
    X0, t0 = task.sample_initial_states(trials, rng=np.random.default_rng([int(seed), 0]))
    if perturbation is not None:
        X0 = offset_initial_states(X0, perturbation, np.random.default_rng([int(seed), 1]))
    return X0, t0


def offset_initial_states(X0: np.ndarray, perturbation: Perturbation,
                          rng: np.random.Generator) -> np.ndarray:
    """``X0 (n, nx)`` with the positions (the states ``perturbation.positions``) moved by
    ``perturbation``'s ``x0`` offsets (drawn from ``rng``; a copy), or ``X0`` itself when it
    has none."""
    if perturbation.x0_offset <= 0:
        return X0
    X0 = np.array(X0, float)
    offsets = position_offsets(len(X0), perturbation.x0_offset, rng, perturbation.x0_axes)
    X0[:, list(perturbation.positions)] += offsets
    return X0


def position_offsets(
    n: int, radius: float, rng: np.random.Generator, axes: tuple = (0, 1, 2),
    inside: bool = False,
) -> np.ndarray:
    """``(n, 3)`` offsets [m] of length ``radius`` along ``axes``, uniform in direction.

    ``inside=True`` draws them uniformly inside the ball (disc, segment) instead.
    """
    direction = rng.standard_normal((n, 3))
    mask = np.zeros(3, bool)
    mask[list(axes)] = True
    direction[:, ~mask] = 0.0
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = radius * (rng.random((n, 1)) ** (1.0 / mask.sum()) if inside else 1.0)
    return length * direction


def summarize(label: str, costs: Any, threshold: float) -> CellResult:
    """Success rate and mean/std cost over successes of per-trial ``costs``; a trial
    succeeds by :func:`octoolbox.protocol.metrics.is_success`, the protocol's one rule."""
    costs = np.asarray(costs, float).reshape(-1)
    ok = is_success(costs, threshold)
    good = costs[ok]
    return CellResult(
        label=label,
        trials=int(costs.size),
        successes=int(ok.sum()),
        success_rate=float(ok.mean()),
        cost_mean=float(good.mean()) if good.size else float("nan"),
        cost_std=float(good.std()) if good.size else float("nan"),
        costs=tuple(float(c) for c in costs),
    )


def run_trials(
    task: Task,
    controller: Any,
    perturbation: Perturbation | None = None,
    trials: int = 128,
    seed: int = 0,
    steps: int | None = None,
    progress: Any = None,
) -> TrajectoryBatch:
    """Simulate ``trials`` protocol trials of ``controller`` on the perturbed plant.

    Parameters
    ----------
    controller : batch controller or callable
        A :class:`~octoolbox.controllers.base.BatchController` (``reset(seeds)`` is
        called with the per-trial seeds), or a factory ``make(i) -> Controller`` called once
        per trial (each reset with its seed).
    steps : int, optional
        Episode length; defaults to ``task.steps``.
    progress : callable, optional
        Called with 1 after every simulated step (``tqdm.update``).
    """
    perturbation = perturbation or Perturbation("baseline")
    seeds = trial_seeds(seed, trials)
    X0, t0 = trial_initial_states(task, trials, seed, perturbation)
    if isinstance(controller, BatchController):
        controller.reset([int(s) for s in seeds])
        policy = controller
    elif callable(controller):
        policy = []
        for i in range(trials):
            c = controller(i)
            c.reset(int(seeds[i]))
            policy.append(c)
    else:
        raise TypeError("controller must be a batch controller or a factory make(i) -> Controller")
    true_plant = perturbation.apply(task.plant)
    P = np.tile(true_plant.p, (trials, 1))
    return simulate_batch(
        true_plant,
        policy,
        X0,
        steps or task.steps,
        task.dt,
        params=P,
        t0=t0,
        noise_std=perturbation.noise_std,
        seeds=[int(s) for s in seeds],
        progress=progress,
    )


def score(task: Task, batch: TrajectoryBatch, label: str = "baseline") -> CellResult:
    """Summarize a batch of episodes with the task's metric and failure threshold.

    A diverged episode costs ``inf``. Works for any batch of ``task`` episodes,
    not only those of :func:`run_trials` (e.g. training roll-outs).
    """
    costs = [
        np.inf if batch.diverged[i] else task.metric(batch.states[i])
        for i in range(batch.states.shape[0])
    ]
    return summarize(label, costs, task.failure_threshold)


def evaluate(
    task: Task,
    controller: Any,
    perturbation: Perturbation | None = None,
    trials: int = 128,
    seed: int = 0,
    steps: int | None = None,
    progress: Any = None,
) -> CellResult:
    """Run :func:`run_trials` and summarize it with the task's metric and threshold."""
    batch = run_trials(task, controller, perturbation, trials, seed, steps, progress)
    return score(task, batch, perturbation.label if perturbation else "baseline")


def evaluate_mppi(
    task: Any,
    trials: int = 128,
    seed: int = 0,
    params: dict[str, float] | None = None,
    noise_std: Any = 0.0,
    mppi: Any = None,
    threads: int | None = 1,
    **expert_kwargs: Any,
) -> dict[str, Any]:
    """Protocol trials of the MPPI expert, all run as one batch of experts.

    A thin wrapper of :func:`run_trials` and :func:`score` (needs torch): trial ``i``
    has the initial state, control noise and seed of any other controller's trial ``i``, and expert
    ``i`` is seeded with that trial seed.

    Parameters
    ----------
    task : Task
    trials : int
        Number of trials (one expert each).
    seed : int
        The evaluation seed (see :func:`octoolbox.protocol.evaluation.trial_seeds`).
    params : dict, optional
        Parameter values of the simulated plant only (e.g. ``{"cart_mass": 1.2}``);
        the expert keeps the nominal model.
    noise_std : float or array_like (nu,)
        Std of the noise added to every applied control [input units].
    mppi : MPPI, optional
        A ready expert with ``batch == trials``; default
        :func:`~octoolbox.protocol.experts.mppi_expert`.
    threads : int or None
        torch intra-op threads during the run (restored after); ``None`` leaves them.
    **expert_kwargs
        Passed to :func:`~octoolbox.protocol.experts.mppi_expert`.

    Returns
    -------
    dict
        ``success_rate`` (fraction), ``cost_mean`` and ``cost_std`` over successful
        trials (NaN if none), ``costs (trials,)`` (``inf`` if diverged),
        ``success (trials,)``, ``failures`` (expert calls with all-infinite costs),
        ``seconds``, ``batch``, and ``cell`` (the
        :class:`~octoolbox.protocol.evaluation.CellResult`).
    """
    from octoolbox.controllers.mppi import torch_threads
    from octoolbox.protocol.experts import mppi_expert

    trials = check_int(trials, "trials", 1)
    if mppi is None:
        mppi = mppi_expert(task, batch=trials, **expert_kwargs)
    elif mppi.batch != trials:
        raise ValueError(f"mppi has batch={mppi.batch}; need {trials} (one per trial)")
    parts = [f"{k}={v}" for k, v in (params or {}).items()]
    if np.any(np.asarray(noise_std) != 0):
        parts.append(f"sigma+{noise_std}")
    perturbation = Perturbation(
        ",".join(parts) or "baseline", params=dict(params or {}), noise_std=noise_std
    )
    ctrl = mppi.controller(task.reference if task.cost.nr else None)
    start = time.perf_counter()
    with torch_threads(threads):
        batch = run_trials(task, ctrl, perturbation, trials, seed)
    seconds = time.perf_counter() - start
    cell = score(task, batch, perturbation.label)
    costs = np.asarray(cell.costs)
    return {
        "success_rate": cell.success_rate,
        "cost_mean": cell.cost_mean,
        "cost_std": cell.cost_std,
        "costs": costs,
        "success": is_success(costs, task.failure_threshold),
        "failures": int(mppi.failures),
        "seconds": seconds,
        "batch": batch,
        "cell": cell,
    }


# ============================================================================ evaluation.json
def evaluation_header(plant: str, task: str, source: dict[str, Any], trials: int,
                      seed: int) -> dict[str, Any]:
    """The header of an ``evaluation.json``: ``format`` (:data:`EVALUATION_FORMAT`) first,
    the canonical plant name, the task, the source, trials and the evaluation seed."""
    return {"format": EVALUATION_FORMAT, "plant": canonical_plant(plant), "task": task,
            "source": source, "trials": trials, "seed": seed}


def _read_cell(cell: Any, fmt: int, where: str) -> dict[str, Any]:
    if not isinstance(cell, dict) or "success_rate" not in cell:
        raise ValueError(f"{where}: a cell without 'success_rate'")
    rate = float(cell["success_rate"])
    if "successes" in cell and "trials" in cell:
        fraction = int(cell["successes"]) / int(cell["trials"])
        stored = rate / 100.0 if fmt == 1 else rate
        if abs(stored - fraction) > 1e-9:
            unit = "percent (no 'format' key)" if fmt == 1 else "a fraction"
            raise ValueError(f"{where}: cell {cell.get('label')!r} has success_rate {rate} in "
                             f"{unit}, but {cell['successes']} of {cell['trials']} trials")
    else:
        fraction = rate / 100.0 if fmt == 1 else rate
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"{where}: cell {cell.get('label')!r} has success_rate {rate}, "
                         "outside [0, 1] as a fraction")
    return {**cell, "success_rate": fraction}


def read_evaluation(data: dict[str, Any], where: str = "evaluation.json") -> dict[str, Any]:
    """An ``evaluation.json``'s content in the current format, whichever it was written in.

    Format 1 (no ``"format"`` key, the files committed before format 2) holds success rates
    in percent; format 2 as fractions. The result holds fractions (``successes / trials``
    where the cell has both, so exactly what :func:`summarize` computed), ``"format": 2`` and
    the canonical plant name (``"quad"``; format 1 wrote ``"quadcopter"``). ``where`` names
    the file in the errors (a ``ValueError``: an unknown format, a cell whose rate disagrees
    with its counts).
    """
    fmt = data.get("format", 1)
    if fmt not in (1, EVALUATION_FORMAT):
        raise ValueError(f"{where}: unknown evaluation format {fmt!r}; this version reads "
                         f"1 (no 'format' key, percent) and {EVALUATION_FORMAT} (fractions)")
    out = {**data, "format": EVALUATION_FORMAT}
    if "plant" in data:
        out["plant"] = canonical_plant(data["plant"])
    if "cells" in data:
        out["cells"] = [_read_cell(c, fmt, where) for c in data["cells"]]
    if isinstance(data.get("sweep"), dict):
        sweep = data["sweep"]
        out["sweep"] = {**sweep, "cells": [_read_cell(c, fmt, where) for c in sweep["cells"]]}
    return out
