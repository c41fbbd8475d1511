"""The learned policies of the protocol: build one by name, load one from a checkpoint.

================  ==========  =============================================
name              kind        input -> output
================  ==========  =============================================
``pinet``         sequence    state, sequence (H) -> sequence (H)
``mpc-rnn``       sequence    state, sequence (H) -> sequence (H)
``mpc-fnn``       sequence    state ++ sequence -> sequence (H)
``rnn``           recurrent   states visited so far -> control
``fnn``           reactive    state -> control
================  ==========  =============================================
"""

from __future__ import annotations

from typing import Any

try:
    import torch
except ImportError as exc:  # the learned policies are the `learn` extra
    from octoolbox.checks import missing_torch

    raise missing_torch("octoolbox_learn.policies (PI-Net, MPC-RNN, MPC-FNN, RNN, FNN)") from exc

from octoolbox_learn.names import PLANNING_POLICIES, POLICY_NAMES
from octoolbox_learn.policies.base import (
    CHECKPOINT_FORMAT,
    POLICY_KINDS,
    Normalizer,
    PlannerConfig,
    Policy,
    PolicyConfig,
    PolicySpec,
)


def policy_class(name: str) -> type[Policy]:
    """The class implementing policy ``name``."""
    from octoolbox_learn.policies.fnn import FNNPolicy, MPCFNNPolicy
    from octoolbox_learn.policies.pinet import PINet
    from octoolbox_learn.policies.rnn import MPCRNNPolicy, RNNPolicy

    classes = {"pinet": PINet, "mpc-rnn": MPCRNNPolicy, "mpc-fnn": MPCFNNPolicy,
               "rnn": RNNPolicy, "fnn": FNNPolicy}
    if name not in classes:
        raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(map(repr, POLICY_NAMES))}")
    return classes[name]


def policy_kind(name: str) -> str:
    """``"sequence"``, ``"reactive"`` or ``"recurrent"`` for policy ``name``."""
    return policy_class(name).kind


def build_policy(spec: PolicySpec, config: PolicyConfig, seed: int | None = None) -> Policy:
    """A freshly initialized policy; ``seed`` fixes its initial weights."""
    if seed is None:
        return policy_class(config.name)(spec, config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return policy_class(config.name)(spec, config)


def load_policy(source: Any, map_location: str | torch.device = "cpu") -> Policy:
    """Rebuild a policy from :meth:`Policy.checkpoint` output or a file holding it.

    Files are read with ``torch.load(..., weights_only=True)``. Checkpoints of the
    first format (before :data:`octoolbox_learn.policies.base.CHECKPOINT_FORMAT` 2) held
    PI-Net's ``noise_std`` in control scales; it is converted to input units.
    """
    from octoolbox_learn.runfiles import RunFileError, first_line, read_torch

    ckpt, where = source, "not a policy checkpoint"
    if not isinstance(source, dict):
        ckpt = read_torch(source, map_location)
        where = f"{str(source)!r} is not a policy checkpoint"
    if not isinstance(ckpt, dict):
        raise RunFileError(f"{where}: it holds a {type(ckpt).__name__}")
    for key in ("spec", "config", "state_dict"):
        if key not in ckpt:
            raise RunFileError(f"{where}: missing {key!r} (has {sorted(ckpt)})")
    spec = PolicySpec(**{k: tuple(v) if isinstance(v, list) else v
                         for k, v in ckpt["spec"].items()})
    config = dict(ckpt["config"])
    if ckpt.get("format", 1) < 2 and config.get("noise_std") is not None:
        # format 1 held PI-Net's noise in control scales: the same noise in input units
        # (exact for one input; the mean scale for several, where the scales differ little)
        u_scale = ckpt["state_dict"]["normalizer.u_scale"]
        config["noise_std"] = float(config["noise_std"] * u_scale.double().mean())
    try:
        policy = policy_class(config["name"])(spec, PolicyConfig.from_dict(config))
        policy.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise RunFileError(f"{where}: its contents do not fit together ({first_line(exc)})"
                           ) from None
    return policy.to(map_location)


__all__ = [
    "CHECKPOINT_FORMAT", "PLANNING_POLICIES", "POLICY_KINDS", "POLICY_NAMES", "Normalizer",
    "PlannerConfig", "Policy", "PolicyConfig",
    "PolicySpec",
    "build_policy", "load_policy", "policy_class", "policy_kind",
]
