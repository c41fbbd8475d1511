"""Recurrent policies: ``mpc-rnn`` (over the horizon) and ``rnn`` (over the episode)."""

from __future__ import annotations

import torch
from torch import nn

from octoolbox_learn.policies.base import Policy, PolicyConfig, PolicySpec
from octoolbox_learn.policies.fnn import sequence_examples, sequence_loss


class MPCRNNPolicy(Policy):
    """Elman RNN over the ``H`` steps of the input sequence.

    At step ``j`` its input is ``[x_t, u_j]`` (normalized); a linear layer maps
    the hidden state ``h_j`` to the ``j``-th output control. The hidden state
    starts at zero.
    """

    kind = "sequence"

    def __init__(self, spec: PolicySpec, config: PolicyConfig) -> None:
        super().__init__(spec, config)
        self.rnn = nn.RNN(
            spec.n_features + spec.nu, config.hidden, nonlinearity="tanh", batch_first=True
        )
        self.out = nn.Linear(config.hidden, spec.nu)

    def forward(self, x: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
        """Sequences ``(B, H, nu)`` from states ``(B, nx)`` and input sequences ``(B, H, nu)``."""
        xn = self.normalizer.state(x)[:, None, :].expand(-1, U.shape[1], -1)
        hidden, _ = self.rnn(torch.cat([xn, self.normalizer.control(U)], dim=2))
        return self.normalizer.uncontrol(self.out(hidden))

    def examples(self, data) -> dict[str, torch.Tensor]:
        return sequence_examples(data)

    def loss(self, batch: dict[str, torch.Tensor],
             step_weights: torch.Tensor | None = None) -> torch.Tensor:
        return sequence_loss(self, batch, step_weights)


class RNNPolicy(Policy):
    """Elman RNN stepped once per control step over the episode (vanilla DAgger).

    Its hidden state is carried along the episode, so the control at step ``t``
    depends on the states ``x_0 .. x_t`` visited so far. Trained on whole
    episodes with a per-step loss (every prefix at once, backpropagation
    through time); steps after a divergence are masked out.
    """

    kind = "recurrent"
    batch_size = 16  # episodes

    def __init__(self, spec: PolicySpec, config: PolicyConfig) -> None:
        super().__init__(spec, config)
        self.rnn = nn.RNN(spec.n_features, config.hidden, nonlinearity="tanh", batch_first=True)
        self.out = nn.Linear(config.hidden, spec.nu)

    def forward(
        self, X: torch.Tensor, h0: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Controls ``(B, T, nu)`` of state sequences ``X (B, T, nx)``, and ``h_T (1, B, hidden)``.

        ``h0 (1, B, hidden)`` continues an episode; ``None`` starts one.
        """
        hidden, h_last = self.rnn(self.normalizer.state(X), h0)
        return self.normalizer.uncontrol(self.out(hidden)), h_last

    def examples(self, data) -> dict[str, torch.Tensor]:
        episodes = data.episodes()
        return {
            "X": episodes["states"],
            "target": episodes["expert"][:, :, 0],
            "mask": episodes["valid"].to(episodes["states"].dtype),
        }

    def loss(self, batch: dict[str, torch.Tensor],
             step_weights: torch.Tensor | None = None) -> torch.Tensor:
        self.refuse_step_weights(step_weights)
        pred, _ = self(batch["X"])
        err = self.scaled_error(pred, batch["target"]).mean(-1)
        return (err * batch["mask"]).sum() / batch["mask"].sum().clamp_min(1.0)
