"""Trained policies as controllers for ``octoolbox.simulation``.

:class:`PolicyController` is a batch controller
(:class:`~octoolbox.controllers.base.BatchController`):
``U (B, nu) = controller(X (B, nx), t (B,))``, like the toolbox's experts.
It keeps each trial's warm start (sequence policies: the last output,
shifted by one and padded with its last control, Alg. 2) or hidden state
(the ``rnn`` policy); :meth:`reset` starts new episodes. A single state
``x (nx,)`` is accepted as a batch of one, so it also works with
``simulate``. Outputs are clamped to the plant's input bounds. A policy that reads the
previewed reference (``PolicyConfig.reference_preview``) gets it from the task's reference
at each trial's time ``t`` (:func:`policy_inputs`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from octoolbox.controllers import BatchController, RecedingHorizon
from octoolbox.protocol.observations import reference_observation
from octoolbox_learn.policies import Policy


def policy_inputs(policy: Policy, task: Any, X: Any, times: Any) -> np.ndarray:
    """The input ``x (..., spec.n_inputs)`` of ``policy`` at states ``X (..., nx)``: the
    states, then (``reference_preview > 0``) ``task``'s reference previewed from each
    state's reference time ``times (...)`` [s], relative to the state."""
    preview = policy.config.reference_preview
    X = np.asarray(X, float)
    if not preview:
        return X
    if task is None or times is None:
        raise _missing(policy, "the task" if task is None else "the time t of each state")
    return reference_observation(X, np.broadcast_to(np.asarray(times, float), X.shape[:-1]),
                                 task.reference_fn, preview, task.dt, True,
                                 task.plant.periodic_states)


def _missing(policy: Policy, what: str) -> ValueError:
    return ValueError(f"this {policy.config.name} policy reads "
                      f"{policy.config.reference_preview} row(s) of the task's reference "
                      f"(reference_preview); pass {what}")


class PolicyController(RecedingHorizon, BatchController):
    """Closed-loop controller of a trained policy (see module docstring).

    Parameters
    ----------
    policy : Policy
    samples, iterations : int, optional
        PI-Net only: ``K`` and ``U`` at run time (default: the policy's config).
    device : str or torch.device, optional
        Where the policy runs; default: where its parameters are.
    seed : int
        Seeds PI-Net's sampling on :meth:`reset` without seeds.
    task : Task, optional
        Required by a policy that reads the previewed reference (its ``reference_fn``,
        ``dt`` and plant); ignored otherwise.

    Attributes
    ----------
    last_input : ndarray (B, H, nu) or None
        The sequence the policy was given at the last call (sequence policies).
    last_output : ndarray (B, H, nu) or (B, 1, nu)
        The policy's last output, clamped to the bounds.
    """

    def __init__(
        self,
        policy: Policy,
        samples: int | None = None,
        iterations: int | None = None,
        device: str | torch.device | None = None,
        seed: int = 0,
        task: Any = None,
    ) -> None:
        if policy.config.reference_preview and task is None:
            raise _missing(policy, "the task")
        self.task = task
        self.policy = policy.eval()
        self.device = torch.device(device) if device is not None else _device_of(policy)
        self.policy.to(self.device)
        self.kind = policy.kind
        self._kwargs: dict[str, Any] = {}
        if samples is not None or iterations is not None:
            if policy.config.planner is None:
                raise ValueError(
                    f"samples/iterations apply to PI-Net only; policy is {policy.config.name!r}"
                )
            self._kwargs = {"samples": samples, "iterations": iterations}
        self.seed = int(seed)
        self._lo = torch.as_tensor(policy.spec.u_min, dtype=torch.float32, device=self.device)
        self._hi = torch.as_tensor(policy.spec.u_max, dtype=torch.float32, device=self.device)
        self.reset()

    def reset(self, seeds: int | Sequence[int] | None = None) -> None:
        """Start new episodes: forget warm starts / hidden states, reseed PI-Net's noise."""
        if seeds is None:
            seed = self.seed
        elif isinstance(seeds, (int, np.integer)):
            seed = int(seeds)
        else:
            seed = int(np.random.SeedSequence([int(s) for s in seeds]).generate_state(1)[0])
        self._generator = torch.Generator(device=self.device).manual_seed(seed)
        self.U: np.ndarray | None = None  # float32, the warm start (sequence policies)
        self._h: torch.Tensor | None = None
        self.last_input: np.ndarray | None = None
        self.last_output: np.ndarray | None = None

    def warm_start(self, U: Any) -> None:
        """Use ``U (B, H, nu)`` [input units] as the next call's input sequences.

        Sequence policies only; otherwise each episode starts from
        :meth:`Policy.initial_sequence` (the fitted mean control).
        """
        if self.kind != "sequence":
            raise ValueError(f"warm_start applies to sequence policies; this one is {self.kind!r}")
        U = np.asarray(U, float)
        shape = (self.policy.spec.horizon, self.policy.spec.nu)
        if U.ndim != 3 or U.shape[1:] != shape:
            raise ValueError(
                f"warm start must have shape (B, {shape[0]}, {shape[1]}); got {U.shape}"
            )
        self.U = U.astype(np.float32)

    @torch.no_grad()
    def __call__(self, X: Any, t: Any = None) -> np.ndarray:
        """Controls ``(B, nu)`` for states ``X (B, nx)`` (or ``(nu,)`` for ``x (nx,)``)."""
        X = np.asarray(X, float)
        single = X.ndim == 1
        nx = self.policy.spec.nx
        if X.ndim not in (1, 2) or X.shape[-1] != nx:
            raise ValueError(
                f"this {self.policy.config.name} policy was built for a plant with {nx} states: "
                f"states must have shape (B, {nx}) or ({nx},); got {X.shape}"
            )
        inputs = policy_inputs(self.policy, self.task, np.atleast_2d(X), t)
        x = torch.as_tensor(inputs, dtype=torch.float32, device=self.device)
        if self.kind == "sequence":
            self.step(x, t)  # sets last_output
            u = self.last_output[:, 0]
            return u[0] if single else u
        if self.kind == "recurrent":
            seq, self._h = self.policy(x[:, None], self._h)
            out = self._clamp(seq)
        else:
            out = self._clamp(self.policy(x))[:, None]
        self.last_output = out.cpu().numpy().astype(float)
        u = self.last_output[:, 0]
        return u[0] if single else u

    def first_warm_start(self, X: torch.Tensor) -> np.ndarray:
        return self.policy.initial_sequence(X.shape[0]).cpu().numpy()

    def solve(self, X: torch.Tensor, U: np.ndarray, t: Any) -> np.ndarray:
        """The sequence policy's output ``(B, H, nu)`` from warm start ``U``, clamped."""
        self.last_input = U
        extra = dict(self._kwargs, generator=self._generator) if self._is_pinet else {}
        Ut = torch.as_tensor(U, dtype=torch.float32, device=self.device)
        out = self._clamp(self.policy(X, Ut, **extra)).cpu().numpy()
        self.last_output = out.astype(float)
        return out

    @property
    def _is_pinet(self) -> bool:
        return self.policy.config.planner is not None

    def _clamp(self, U: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(U, self._hi), self._lo)


def _device_of(policy: Policy) -> torch.device:
    for p in policy.parameters():
        return p.device
    return torch.device("cpu")
