"""Reach diagnostic of a sequence policy: how far one call can move its input toward the expert.

An MPC-type policy maps the learner's own warm start ``U_in (H, nu)`` and the state to a new
sequence; MPC-DAgger trains it to output the expert's plan ``E``. PI-Net's output is a
reweighting of perturbations of ``U_in`` (an MPPI update), so it can move only as far as its
sampling noise reaches. On recorded DAgger data (:class:`octoolbox_learn.datasets.Dataset`) this
module
measures, per record set:

``do_nothing``
    ``mean(((E - U_in) / s)^2)``: the loss of returning the input unchanged
``loss``
    ``mean(((pi(x, U_in) - E) / s)^2)``: the policy's loss on the same records
``move``
    ``rms(pi(x, U_in) - U_in)`` [input units]: how far the policy moved
``gap``
    ``rms(E - U_in)`` [input units]: how far the expert asked it to move
``first_move``, ``first_gap``
    the same two over the first control only (the one applied): the expert's feedback to
    the current state shows there most
``ess``
    PI-Net only: mean effective sample size ``1 / sum_k w_k^2`` of the softmin weights of
    the first planning iteration, out of ``K``

(``s`` is the policy's fitted control scale.) A policy with ``loss`` close to
``do_nothing`` and ``move`` far below ``gap`` cannot reach the expert's plans.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from octoolbox_learn.datasets import Dataset
from octoolbox_learn.policies import Policy


@dataclasses.dataclass(frozen=True)
class Reach:
    """Reach of a sequence policy on one record set (see the module docstring).

    Attributes
    ----------
    records : int
        Number of (state, learner input, expert plan) records used.
    do_nothing, loss : float
        Mean squared error in control scales of ``U_in`` and of the policy's output.
    move, gap : float
        RMS of ``out - U_in`` and of ``E - U_in`` [input units].
    first_move, first_gap : float
        RMS of ``out - U_in`` and of ``E - U_in`` over the first control [input units].
    ess : float or None
        PI-Net's mean effective sample size (None for other policies).
    samples : int or None
        PI-Net's ``K`` (None for other policies).
    """

    records: int
    do_nothing: float
    loss: float
    move: float
    gap: float
    first_move: float
    first_gap: float
    ess: float | None
    samples: int | None


def effective_sample_size(weights: torch.Tensor) -> torch.Tensor:
    """``1 / sum_k w_k^2`` over the last axis of normalized ``weights (..., K)``."""
    return 1.0 / weights.square().sum(-1)


@torch.no_grad()
def pinet_ess(policy: Policy, x: torch.Tensor, U: torch.Tensor, generator: torch.Generator,
              samples: int | None = None) -> torch.Tensor:
    """``(B,)``: effective sample size of PI-Net's first planning iteration at ``x``, ``U``."""
    from octoolbox.controllers.path_integral import softmin_weights

    nz = policy.normalizer
    _, S = policy.sample_costs(policy.abstract_state(nz.state(x)), nz.control(U),
                               samples or policy.config.planner.samples, generator)
    w, _ = softmin_weights(S, policy.config.planner.temperature)
    return effective_sample_size(w)


@torch.no_grad()
def reach(policy: Policy, data: Dataset, seed: int = 0, batch: int = 256,
          samples: int | None = None) -> Reach:
    """Measure :class:`Reach` of sequence ``policy`` on every valid record of ``data``.

    Raises
    ------
    ValueError
        If ``policy`` is not a sequence policy or ``data`` holds no valid record.
    """
    if policy.kind != "sequence":
        raise ValueError(f"reach applies to sequence policies; {policy.config.name!r} is "
                         f"{policy.kind!r}")
    steps = data.steps()
    x, U_in, E = steps["states"], steps["learner"], steps["expert"]
    if x.shape[0] == 0:
        raise ValueError("reach: the dataset holds no valid record")
    is_pinet = policy.config.planner is not None
    gen = torch.Generator().manual_seed(seed)
    scaled = policy.normalizer.scaled
    sums = np.zeros(7)
    for i in range(0, x.shape[0], batch):
        xb, ub, eb = x[i:i + batch], U_in[i:i + batch], E[i:i + batch]
        kwargs = {"generator": gen, "samples": samples} if is_pinet else {}
        out = policy(xb, ub, **kwargs)
        sums[0] += scaled(eb - ub).square().mean((1, 2)).sum().item()
        sums[1] += scaled(out - eb).square().mean((1, 2)).sum().item()
        sums[2] += (out - ub).square().mean((1, 2)).sum().item()
        sums[3] += (eb - ub).square().mean((1, 2)).sum().item()
        sums[5] += (out - ub)[:, 0].square().mean(1).sum().item()
        sums[6] += (eb - ub)[:, 0].square().mean(1).sum().item()
        if is_pinet:
            sums[4] += pinet_ess(policy, xb, ub, gen, samples).sum().item()
    n = x.shape[0]
    return Reach(records=n, do_nothing=sums[0] / n, loss=sums[1] / n,
                 move=float(np.sqrt(sums[2] / n)), gap=float(np.sqrt(sums[3] / n)),
                 first_move=float(np.sqrt(sums[5] / n)), first_gap=float(np.sqrt(sums[6] / n)),
                 ess=sums[4] / n if is_pinet else None,
                 samples=(samples or policy.config.planner.samples) if is_pinet else None)


def collect_records(run_config: Any, policy: Policy, beta: float, episodes: int,
                    seed: int = 0) -> Dataset:
    """DAgger records of ``episodes`` training episodes at mixing rate ``beta``.

    The run's task, expert and collection noise; ``policy`` is the learner (iteration 1's
    seeding, so beta = 1 gives the expert's own episodes).
    """
    from octoolbox.protocol.tasks import make_task
    from octoolbox_learn.controllers import PolicyController
    from octoolbox_learn.dagger import collect
    from octoolbox_learn.experts import make_expert

    task = make_task(run_config.plant, run_config.task)
    expert = make_expert(task, run_config.expert, episodes)
    data, _ = collect(task, expert, PolicyController(policy, task=task), beta, episodes, 1, seed,
                      noise_std=run_config.dagger.collect_noise_std)
    return data
