"""Minibatch training of a policy on its examples (Adam, shuffled, whole tensors).

The examples are a dict of tensors with a common leading dimension (from
:meth:`octoolbox_learn.policies.Policy.examples`); a minibatch is one index tensor
applied to all of them, so there is no Python loop over samples.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import torch

from octoolbox_learn.policies import Policy


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Optimizer settings.

    Attributes
    ----------
    epochs : int
        Passes over the aggregated dataset per DAgger iteration (protocol: 500,
        PI-Net 100).
    batch_size : int
        Minibatch size (examples; episodes for the ``rnn`` policy).
    lr : float
        Adam learning rate (the peak one when ``lr_min`` is set).
    lr_min : float, optional
        If set, the learning rate follows a cosine from ``lr`` down to
        ``lr_min`` over the epochs of each DAgger iteration, restarting at
        ``lr`` every iteration (warm restarts on the grown dataset). ``None``:
        constant ``lr``.
    max_steps : int, optional
        Cap on the minibatch updates per DAgger iteration: the epochs of an
        iteration are reduced to ``max(1, max_steps // batches_per_epoch)``
        once the aggregated dataset is large enough (keeps the cost of late
        iterations constant instead of growing with the dataset). ``None``:
        always ``epochs``.
    sequence_noise_std : float
        MPC-type policies: standard deviation [input units] of a perturbation
        added to every minibatch's input sequence ``U`` (not to the targets):
        half of its variance a constant per example and input, half white over
        the horizon. The expert's plan does not depend on the learner's sequence,
        so the perturbed example keeps its label, and the policy learns to
        return to the plan from a sequence that has drifted. 0 (the protocol):
        the recorded sequences as they are.
    first_control_weight : float
        MPC-type policies: weight of the first control's squared error against each later
        step's, the weights scaled to mean 1 over the horizon. The first control is the one
        applied, and it carries the expert's feedback to what the state did; the later
        steps mostly repeat the warm start. 1 (the protocol): the plain mean.
    """

    epochs: int = 500
    batch_size: int = 512
    lr: float = 1e-3
    lr_min: float | None = None
    max_steps: int | None = None
    sequence_noise_std: float = 0.0
    first_control_weight: float = 1.0

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be a positive integer; got {v!r}")
        if not (np.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"TrainConfig.lr must be a finite number > 0; got {self.lr!r}")
        if self.max_steps is not None and (
            not isinstance(self.max_steps, (int, np.integer)) or self.max_steps < 1
        ):
            raise ValueError(
                f"TrainConfig.max_steps must be None or a positive integer; "
                f"got {self.max_steps!r}"
            )
        noise = self.sequence_noise_std
        if not (isinstance(noise, (int, float, np.floating)) and np.isfinite(noise)
                and noise >= 0):
            raise ValueError(f"TrainConfig.sequence_noise_std must be a finite number >= 0; "
                             f"got {noise!r}")
        w = self.first_control_weight
        if not (isinstance(w, (int, float, np.floating)) and np.isfinite(w) and w > 0):
            raise ValueError(f"TrainConfig.first_control_weight must be a finite number > 0; "
                             f"got {w!r}")
        lr_min = self.lr_min
        if lr_min is not None and not (np.isfinite(lr_min) and 0 < lr_min <= self.lr):
            raise ValueError(
                f"TrainConfig.lr_min must be None or a number in (0, lr={self.lr}]; "
                f"got {self.lr_min!r}"
            )

    def step_weights(self, horizon: int) -> torch.Tensor | None:
        """The loss weights ``(horizon,)`` of a sequence's steps, mean 1 (None: uniform)."""
        if self.first_control_weight == 1:
            return None
        w = torch.ones(horizon)
        w[0] = self.first_control_weight
        return w * (horizon / w.sum())

    def epochs_for(self, examples: int) -> int:
        """Epochs of an iteration over ``examples`` examples (``max_steps`` applied)."""
        if self.max_steps is None:
            return self.epochs
        batches = -(-int(examples) // self.batch_size)
        return max(1, min(self.epochs, self.max_steps // batches))

    def learning_rate(self, epoch: int, epochs: int | None = None) -> float:
        """The learning rate of epoch ``epoch`` (0-based) of an iteration of ``epochs``."""
        epochs = self.epochs if epochs is None else epochs
        if self.lr_min is None or epochs == 1:
            return self.lr
        frac = epoch / (epochs - 1)
        return self.lr_min + 0.5 * (self.lr - self.lr_min) * (1.0 + math.cos(math.pi * frac))


def make_optimizer(policy: Policy, config: TrainConfig) -> torch.optim.Optimizer:
    """Adam over the policy's trainable parameters."""
    return torch.optim.Adam(policy.parameters(), lr=config.lr)


def train(
    policy: Policy,
    examples: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    generator: torch.Generator,
    progress: Callable[[int], None] | None = None,
) -> list[float]:
    """Train for ``config.epochs_for(N)`` epochs; returns the mean minibatch loss of each epoch.

    Parameters
    ----------
    policy : Policy
    examples : dict of Tensor, each with leading dimension N
    optimizer : torch.optim.Optimizer
    config : TrainConfig
    generator : torch.Generator
        Shuffling (CPU generator, so runs are reproducible across devices).
    progress : callable, optional
        Called with 1 after every epoch (e.g. ``tqdm.update``).
    """
    sizes = {k: v.shape[0] for k, v in examples.items()}
    N = next(iter(sizes.values()))
    if len(set(sizes.values())) != 1 or N == 0:
        raise ValueError(f"examples must share a non-zero leading dimension; got {sizes}")
    device = next(iter(examples.values())).device
    weights = config.step_weights(policy.spec.horizon)  # reactive policies refuse weights
    weights = None if weights is None else weights.to(device)
    policy.train()
    losses = []
    epochs = config.epochs_for(N)
    for epoch in range(epochs):
        for group in optimizer.param_groups:
            group["lr"] = config.learning_rate(epoch, epochs)
        order = torch.randperm(N, generator=generator).to(device)
        total = torch.zeros((), device=device)
        batches = 0
        for start in range(0, N, config.batch_size):
            idx = order[start : start + config.batch_size]
            batch = {k: v[idx] for k, v in examples.items()}
            if config.sequence_noise_std > 0 and "U" in batch:
                batch["U"] = perturbed_sequences(batch["U"], config.sequence_noise_std, generator)
            loss = policy.loss(batch, weights)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += loss.detach()
            batches += 1
        losses.append(float(total) / batches)
        if progress is not None:
            progress(1)
    policy.eval()
    return losses


def perturbed_sequences(U: torch.Tensor, std: float, generator: torch.Generator) -> torch.Tensor:
    """``U (B, H, nu)`` plus a constant ``(B, 1, nu)`` and a white ``(B, H, nu)`` Gaussian
    perturbation of std ``std / sqrt(2)`` each [input units], drawn on the CPU ``generator``."""
    B, H, nu = U.shape
    part = std / math.sqrt(2.0)
    constant = torch.randn((B, 1, nu), generator=generator) * part
    white = torch.randn((B, H, nu), generator=generator) * part
    return U + (constant + white).to(U.device, U.dtype)


@torch.no_grad()
def evaluate_loss(policy: Policy, examples: dict[str, torch.Tensor], batch_size: int) -> float:
    """Mean loss over all examples (minibatches weighted by size), no gradient."""
    N = next(iter(examples.values())).shape[0]
    total = 0.0
    for start in range(0, N, batch_size):
        batch = {k: v[start : start + batch_size] for k, v in examples.items()}
        total += float(policy.loss(batch)) * next(iter(batch.values())).shape[0]
    return total / N
