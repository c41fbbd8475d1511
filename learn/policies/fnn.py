"""Feed-forward policies: the reactive ``fnn`` and the sequence policy ``mpc-fnn``."""

from __future__ import annotations

import torch

from octoolbox_learn.policies.base import Policy, PolicyConfig, PolicySpec
from octoolbox_learn.policies.layers import mlp


class FNNPolicy(Policy):
    """Reactive policy ``u = pi(x)``: state ``(B, nx)`` in, control ``(B, nu)`` out."""

    kind = "reactive"

    def __init__(self, spec: PolicySpec, config: PolicyConfig) -> None:
        super().__init__(spec, config)
        self.net = mlp(spec.n_features, config.hidden, spec.nu)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Controls ``(B, nu)`` [input units] of states ``x (B, nx)``."""
        return self.normalizer.uncontrol(self.net(self.normalizer.state(x)))

    def examples(self, data) -> dict[str, torch.Tensor]:
        steps = data.steps()
        return {"x": steps["states"], "target": steps["expert"][:, 0]}

    def loss(self, batch: dict[str, torch.Tensor],
             step_weights: torch.Tensor | None = None) -> torch.Tensor:
        self.refuse_step_weights(step_weights)
        return self.scaled_error(self(batch["x"]), batch["target"]).mean()


class MPCFNNPolicy(Policy):
    """Sequence policy on ``[x, u_1, ..., u_H]`` flattened, ``H * nu`` controls out."""

    kind = "sequence"

    def __init__(self, spec: PolicySpec, config: PolicyConfig) -> None:
        super().__init__(spec, config)
        width = spec.horizon * spec.nu
        self.net = mlp(spec.n_features + width, config.hidden, width)

    def forward(self, x: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
        """Sequences ``(B, H, nu)`` from states ``(B, nx)`` and input sequences ``(B, H, nu)``."""
        z = torch.cat([self.normalizer.state(x), self.normalizer.control(U).flatten(1)], dim=1)
        return self.normalizer.uncontrol(self.net(z).view(U.shape))

    def examples(self, data) -> dict[str, torch.Tensor]:
        return sequence_examples(data)

    def loss(self, batch: dict[str, torch.Tensor],
             step_weights: torch.Tensor | None = None) -> torch.Tensor:
        return sequence_loss(self, batch, step_weights)


def sequence_examples(data) -> dict[str, torch.Tensor]:
    """``x (N, nx)``, learner input ``U (N, H, nu)``, expert ``target (N, H, nu)``."""
    steps = data.steps()
    return {"x": steps["states"], "U": steps["learner"], "target": steps["expert"]}


def sequence_loss(policy: Policy, batch: dict[str, torch.Tensor],
                  step_weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared (scaled) error over the whole control sequence, each step weighted by
    ``step_weights (H,)`` (mean 1; None: the plain mean)."""
    err = policy.scaled_error(policy(batch["x"], batch["U"]), batch["target"])
    if step_weights is not None:
        err = err * step_weights[:, None]
    return err.mean()
