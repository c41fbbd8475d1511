"""The one-hidden-layer tanh network (``mlp``) that the policies are built from."""

from __future__ import annotations

from torch import nn


def mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    """One hidden layer of ``hidden`` tanh units and a linear output: ``inputs -> outputs``."""
    return nn.Sequential(nn.Linear(inputs, hidden), nn.Tanh(), nn.Linear(hidden, outputs))
