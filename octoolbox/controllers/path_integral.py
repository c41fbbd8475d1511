"""The MPPI update as pure torch functions, for any torch dynamics and cost.

The maths of :mod:`octoolbox.controllers.mppi` (see its docstring for the problem and the
mapping to the paper): draw control perturbations ``du`` with covariance ``nu Sigma``
(:func:`sample_noise`), score the sampled sequences by their path cost
(:func:`rollout_path_costs`) plus the control-cost adjustment
(:func:`path_cost_adjustment`), and move the baseline by the cost-weighted average of
the perturbations (:func:`softmin_weights`, :func:`mppi_update`; the paper's eq.
``finalcontrol``). :func:`mppi_iteration` chains them into one pass.

Every function is free of state and differentiable: PI-Net (``octoolbox_learn.policies.pinet``)
runs them with learned networks, the controller :class:`~octoolbox.controllers.mppi.MPPI`
with its fused, compiled rollout, so the rule the expert uses is the rule the policy
differentiates. Arrays are batch-first and time-major, ``(..., K, H, nu)`` for samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

try:
    import torch
except ImportError as exc:  # the core installs without torch; MPPI is in the `learn` extra
    from octoolbox.checks import missing_torch

    raise missing_torch("MPPI (octoolbox.controllers.path_integral)") from exc

Dynamics = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
RunningCost = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
TerminalCost = Callable[[torch.Tensor], torch.Tensor]


def sample_noise(
    shape: Sequence[int],
    chol: torch.Tensor,
    *,
    generator: torch.Generator | None = None,
    smoothing: float = 0.0,
    time_dim: int = -2,
) -> torch.Tensor:
    """Gaussian control perturbations ``du = z L'`` with covariance ``L L'``.

    Parameters
    ----------
    shape : sequence of int
        Shape of the result, last axis ``nu`` (e.g. ``(K, H, nu)``).
    chol : Tensor, shape (nu, nu)
        Lower Cholesky factor ``L`` of the covariance (``sqrt(nu_scale) Sigma^(1/2)``);
        its dtype and device are used.
    generator : torch.Generator, optional
    smoothing : float in [0, 1)
        First-order low-pass filter along ``time_dim`` that keeps the marginal covariance.
    time_dim : int
        The time axis of ``shape`` (for ``smoothing``).

    Returns
    -------
    Tensor, shape ``shape``
    """
    z = torch.randn(tuple(shape), generator=generator, dtype=chol.dtype, device=chol.device)
    z = smooth_noise(z, smoothing, time_dim)
    return color_noise(z, chol, -1)


def smooth_noise(z: torch.Tensor, a: float, dim: int) -> torch.Tensor:
    """``z`` low-pass filtered along ``dim``: ``z_j <- a z_{j-1} + sqrt(1 - a^2) z_j``.

    Keeps the marginal variance of unit-variance draws; ``a = 0`` returns ``z`` itself.
    """
    if a == 0.0:
        return z
    steps = list(torch.unbind(z, dim))
    b = math.sqrt(1.0 - a * a)
    for j in range(1, len(steps)):
        steps[j] = a * steps[j - 1] + b * steps[j]
    return torch.stack(steps, dim)


def color_noise(
    z: torch.Tensor, chol: torch.Tensor, dim: int, inplace: bool = False
) -> torch.Tensor:
    """``z`` with its axis ``dim`` (size nu) multiplied by ``chol`` (in place if diagonal
    and ``inplace``)."""
    if chol.shape[0] == 1:
        c = float(chol[0, 0])
        return z.mul_(c) if inplace else z * c
    diag = torch.diagonal(chol)
    if torch.equal(chol, torch.diag(diag)):
        shape = [1] * z.dim()
        shape[dim] = -1
        return z.mul_(diag.reshape(shape)) if inplace else z * diag.reshape(shape)
    return torch.movedim(torch.tensordot(chol, z, dims=([1], [dim % z.dim()])), 0, dim)


def path_cost_adjustment(
    U: torch.Tensor,
    eps: torch.Tensor,
    temperature: float,
    nu_scale: float,
    sigma_inv: torch.Tensor,
    u_ref: torch.Tensor | None = None,
) -> torch.Tensor:
    """Control-cost terms of the adjusted path cost (paper, eq. ``cost``).

    ``lambda sum_j [(u_j - u_ref_j)' Sigma^-1 du_j + (1 - 1/nu)/2 du_j' Sigma^-1 du_j]``
    per sample.

    Parameters
    ----------
    U : Tensor, shape (..., H, nu)
        Baseline controls.
    eps : Tensor, shape (..., K, H, nu)
        Control perturbations ``du`` (after clamping) [input units].
    temperature : float
        Temperature.
    nu_scale : float
        Exploration scale ``nu >= 1``.
    sigma_inv : Tensor, shape (nu, nu)
        ``Sigma^-1`` of the unscaled noise.
    u_ref : Tensor, shape (..., H, nu), optional
        The input the control cost is centred on (the cost's reference input);
        ``None`` for zero.

    Returns
    -------
    Tensor, shape (..., K)
    """
    Uw = (U if u_ref is None else U - u_ref) @ sigma_inv  # (..., H, nu)
    linear = torch.einsum("...hn,...khn->...k", Uw, eps)
    if nu_scale == 1.0:
        return temperature * linear
    quad = torch.einsum("...khn,...khn->...k", eps @ sigma_inv, eps)
    return temperature * (linear + 0.5 * (1.0 - 1.0 / nu_scale) * quad)


def softmin_weights(S: torch.Tensor, temperature: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalized weights ``exp(-S_k / lambda) / sum_k exp(-S_k / lambda)`` over the last axis.

    Computed as a softmax of ``-(S - min S) / lambda``, so huge costs stay finite.
    Non-finite costs (a diverged rollout) get weight 0.

    Parameters
    ----------
    S : Tensor, shape (..., K)
    temperature : float

    Returns
    -------
    weights : Tensor, shape (..., K)
        Zero for every sample of a row whose costs are all non-finite.
    valid : Tensor of bool, shape (...)
        ``False`` where a row has no finite cost.
    """
    finite = torch.isfinite(S)
    valid = finite.any(dim=-1)
    logits = torch.where(finite, -S / temperature, torch.full_like(S, -math.inf))
    logits = torch.where(valid.unsqueeze(-1), logits, torch.zeros_like(S))
    w = torch.softmax(logits, dim=-1)
    return torch.where(valid.unsqueeze(-1), w, torch.zeros_like(w)), valid


def mppi_update(
    U: torch.Tensor, eps: torch.Tensor, S: torch.Tensor, temperature: float
) -> torch.Tensor:
    """The MPPI control update (paper, eq. ``finalcontrol``).

    ``U_new = U + sum_k w_k eps_k`` with ``w = softmax(-S / lambda)``.

    Parameters
    ----------
    U : Tensor, shape (..., H, nu)
        Baseline controls the samples were drawn around.
    eps : Tensor, shape (..., K, H, nu)
        Control perturbations ``du_k = V_k - U`` (the paper's ``eps / sqrt(dt)``).
    S : Tensor, shape (..., K)
        Adjusted path costs.
    temperature : float

    Returns
    -------
    Tensor, shape (..., H, nu)
        Where a row has no finite cost, ``U`` unchanged (never NaN).
    """
    w, _ = softmin_weights(S, temperature)
    return U + torch.einsum("...k,...khn->...hn", w, eps)


def rollout_path_costs(
    dynamics: Dynamics,
    running_cost: RunningCost,
    x0: torch.Tensor,
    V: torch.Tensor,
    terminal_cost: TerminalCost | None = None,
    *,
    return_states: bool = False,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """State cost ``sum_j l(x_j, v_j) + lf(x_H)`` of sampled sequences, any torch model.

    Parameters
    ----------
    dynamics : callable
        ``(N, n), (N, nu) -> (N, n)``: one step of a batch of (possibly abstract) states.
    running_cost : callable
        ``(N, n), (N, nu) -> (N,)`` (or ``(N, 1)``): per-step cost ``l(x_j, v_j)``.
    x0 : Tensor, shape (..., n)
        Initial state per batch row, shared by its ``K`` samples.
    V : Tensor, shape (..., K, H, nu)
        Sampled control sequences.
    terminal_cost : callable, optional
        ``(N, n) -> (N,)``: ``lf(x_H)``.
    return_states : bool
        Also return the states.

    Returns
    -------
    S : Tensor, shape (..., K)
    X : Tensor, shape (..., K, H+1, n)
        Only with ``return_states``.
    """
    *lead, K, H, nu = V.shape
    N = int(np.prod(lead, dtype=int)) * K
    x = x0.unsqueeze(-2).expand(*lead, K, x0.shape[-1]).reshape(N, x0.shape[-1])
    Vf = V.reshape(N, H, nu)
    total = torch.zeros(N, dtype=V.dtype, device=V.device)
    states = [x]
    for j in range(H):
        v = Vf[:, j]
        total = total + running_cost(x, v).reshape(N)
        x = dynamics(x, v)
        states.append(x)
    if terminal_cost is not None:
        total = total + terminal_cost(x).reshape(N)
    S = total.reshape(*lead, K)
    if return_states:
        return S, torch.stack(states, 1).reshape(*lead, K, H + 1, x.shape[-1])
    return S


def mppi_iteration(
    dynamics: Dynamics,
    running_cost: RunningCost,
    x0: torch.Tensor,
    U: torch.Tensor,
    eps: torch.Tensor,
    *,
    temperature: float,
    nu_scale: float = 1.0,
    sigma_inv: torch.Tensor | None = None,
    terminal_cost: TerminalCost | None = None,
    u_min: torch.Tensor | None = None,
    u_max: torch.Tensor | None = None,
) -> torch.Tensor:
    """One differentiable MPPI pass with arbitrary torch dynamics and cost.

    Samples ``V = clip(U + eps)``, recomputes ``eps = V - U``, scores with
    :func:`rollout_path_costs` plus :func:`path_cost_adjustment` (skipped when
    ``sigma_inv`` is ``None``, e.g. when a learned cost models it), and applies
    :func:`mppi_update`. Gradients flow through dynamics, cost and ``U``.

    Parameters
    ----------
    x0 : Tensor, shape (..., n)
    U : Tensor, shape (..., H, nu)
    eps : Tensor, shape (..., K, H, nu)
        Unclamped perturbations (e.g. from :func:`sample_noise`).
    u_min, u_max : Tensor, shape (nu,), optional
        Bounds of the sampled controls.

    Returns
    -------
    Tensor, shape (..., H, nu)
    """
    V = U.unsqueeze(-3) + eps
    if u_min is not None or u_max is not None:
        V = torch.clamp(V, u_min, u_max)
        eps = V - U.unsqueeze(-3)
    S = rollout_path_costs(dynamics, running_cost, x0, V, terminal_cost)
    if sigma_inv is not None:
        S = S + path_cost_adjustment(U, eps, temperature, nu_scale, sigma_inv)
    return mppi_update(U, eps, S, temperature)


__all__ = [
    "color_noise",
    "mppi_iteration",
    "mppi_update",
    "path_cost_adjustment",
    "rollout_path_costs",
    "sample_noise",
    "smooth_noise",
    "softmin_weights",
]
