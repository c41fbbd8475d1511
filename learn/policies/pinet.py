"""PI-Net: MPPI planning on a learned abstract dynamics RNN and a learned cost FNN.

Architecture (paper, section 4; protocol "PI-Net")
--------------------------------------------------
From the normalized state ``x`` and input sequence ``U (H, nu)``, one planning
iteration draws ``K`` perturbations ``eps_k ~ N(0, sigma^2)`` and rolls
``v_kj = u_j + eps_kj`` out in an abstract state::

    h_0 = [x, 0]                                   (the state padded with zeros)
    h_{j+1} = tanh(W h_j + W_u v_j + b)            dynamics RNN, j = 0 .. H-1
    q_j = w . tanh(C h_{j+1} + C_u v_j + c) + c_0  cost FNN
    S_k = sum_j q_j

and applies the toolbox's MPPI update ``U <- U + sum_k softmax(-S / lambda)_k eps_k``
(:func:`octoolbox.controllers.path_integral.mppi_update`, the paper's eq. ``finalcontrol``),
``U`` times. The result is denormalized to input units.

Options of the planner (``PlannerConfig``, all off by default, on in the circle's presets):
``antithetic`` draws ``eps`` in pairs ``(eps, -eps)``; ``noise_knots`` draws it at a few
steps and interpolates linearly in between; ``cost_init = "zero"`` starts the cost's output
weights at 0 (the untrained planner does nothing); ``cost_inputs = "paper"`` lets the cost
read ``eps_j`` and ``j / (H - 1)`` too, as the paper's ``q(x_j, u_j, eps_j, j)``:
``q_j = w . tanh(C h_{j+1} + C_u v_j + C_e eps_j + C_t j / (H - 1) + c) + c_0``.

``sigma`` is ``PlannerConfig.noise_std``, in the plant's input units, as in the
paper's update ``u + sum_k w_k eps_k / sqrt(dt)`` (a step in physical units);
in normalized units it is ``sigma / u_scale`` per input. (It was once in
multiples of the fitted control scale; docs/reproduction.md, *PI-Net's reach*,
says why it changed.)

Implementation
--------------
The rollout is the hot path (``H`` steps over ``B K`` rows). It uses the
identity ``tanh(a) = 2 sigmoid(2 a) - 1``: with ``s_j = sigmoid(2 a_j)`` the
affine ``2 s - 1`` is folded into the next layer's weights and bias. Each row
of the step's input ``X_j = [s_{j+1}, v_j, v_{j+1}, 1]`` carries the inputs and
a constant, so one matrix product ``X_j Waug`` gives the next recurrent
pre-activation and the current cost pre-activation at once (biases and input
terms included), followed by two sigmoids written straight into the next
step's buffers. :class:`_Rollout` is a ``torch.autograd.Function`` with a
hand-written backward pass (one product per step for the recurrent gradient,
one small product per step for the weight gradient), checked against autograd
by ``torch.autograd.gradcheck`` in the tests. Buffers are per step (a few MB)
rather than one ``(H, N, .)`` block: blocks above glibc's 32 MB mmap threshold
are returned to the system when freed and page-faulted in again on every
training step (docs/benchmarks.md, *PI-Net training step*). The function is mathematically
the tanh network above, exactly.

Planning without a gradient (test time, and DAgger's rollouts) takes the fast path where it
runs: the compiled kernel of :mod:`octoolbox_learn.policies.pinet_kernel`, which carries a
few rows at a time through all ``H`` steps with the sigmoids fused into the products
(:func:`rollout_path` says where: float32 CPU tensors, and for bfloat16 a CPU without native
bfloat16 products; a C compiler that builds it). It reads the sequences where they are (the
baseline ``U`` and the perturbations ``eps`` of :meth:`PINet.sample_costs`, or ``V``), forms
each step's input row and the first pre-activation itself and returns the path costs: no
``V``, ``a1``, ``Vc`` (:func:`rollout_inputs`) or ``(N, m)`` costs are formed. Its costs
equal :func:`rollout_costs`'s within float32 rounding, in bfloat16 within bfloat16
precision; the noise is drawn as on the torch path, so the same seeds draw the same noise.
Elsewhere, and with the environment variable ``OCTOOLBOX_PINET_ROLLOUT=torch``, the torch
rollout runs, unchanged. Training (a gradient) takes the same choice between the training
kernel of that module (:class:`_KernelRollout`: the forward sums without keeping
activations, the backward rolls each block of rows out again and carries it back through the
horizon in cache-sized buffers) and :class:`_Rollout`; both give the same gradients to
float32 rounding. The paths taken are recorded in each evaluation cell's machine description
and in each training iteration's metrics row (``pinet_rollout``, ``pinet_train``,
:func:`pop_rollout_paths`).

``PlannerConfig.dtype = "bfloat16"`` runs the rollout's matrix products
and stored activations in bfloat16 (mixed precision: parameters, the summed
costs, the weight gradient's sum over steps and everything outside the
rollout stay float32). Its torch path is faster only on CPUs with AMX or AVX512-BF16, where
it runs; elsewhere torch emulates bfloat16, over 10x slower than float32, and the compiled
kernels (planning and training) emulate it at about float32's speed (docs/benchmarks.md). The tests
bound the difference where it matters: the softmin weights stay within 5 % of
float32's and the parameter gradients keep a cosine similarity above 0.99.
"""

from __future__ import annotations

import functools
import math
import os
from typing import Any

import torch
from torch import nn

from octoolbox_learn.policies.base import (
    Policy,
    PolicyConfig,
    PolicySpec,
    check_antithetic_samples,
    check_noise_knots,
)
from octoolbox_learn.policies.fnn import sequence_examples, sequence_loss

_sigmoid_backward = torch.ops.aten.sigmoid_backward


def _mppi_update():
    from octoolbox.controllers.path_integral import mppi_update

    return mppi_update


PLANNER_NOISE_FRACTION = 0.2
"""PI-Net's default planner noise, the std as a fraction of each input's range, for tasks of
the user's (the paper's tasks set theirs in :data:`octoolbox_learn.config.PRESET_ENTRIES`;
docs/own-plant.md says why: decided on the pendulum's validation trials)."""

PLANNER_ITERATIONS = 2
"""PI-Net's default planning iterations ``U`` per control step, for tasks of the user's."""


def noise_knots(horizon: int) -> tuple[int, ...]:
    """The steps PI-Net's planner draws its noise at (linear in between): ``2^k - 1`` below
    ``H / 2``, then ``H - 1``; ``(0, 1, 3, 7, 19)`` at ``H = 20``, the quadcopter's knots.
    Dense near the first steps, which the policy applies, sparse (smooth) later."""
    early = [2**k - 1 for k in range(horizon.bit_length()) if 2**k - 1 < horizon / 2]
    return tuple(sorted({*early, horizon - 1}))


ROLLOUT_BLOCK = 4096  # rows per block of the gradient-free rollout (docs/benchmarks.md)


def rollout_costs(a1: torch.Tensor, Vc: torch.Tensor, Waug: torch.Tensor, dtype: torch.dtype,
                  block: int = ROLLOUT_BLOCK) -> torch.Tensor:
    """:class:`_Rollout`'s output without its saved activations (no gradient).

    The same operations row by row, over blocks of ``block`` rows with two step buffers
    that are reused: the ``(H, N, .)`` activations a gradient needs are never allocated,
    so a test-time planner at ``K = 2000`` over 128 trials stays in cache-sized buffers.
    """
    H, N, c = Vc.shape
    n = a1.shape[1]
    m = Waug.shape[1] - n
    W = Waug.to(dtype)
    Vd = Vc.to(dtype)
    rows = max(1, min(int(block), N))
    new = {"dtype": dtype, "device": a1.device}
    buffers = (torch.empty(rows, n + c, **new), torch.empty(rows, n + c, **new))
    pre, cost = torch.empty(rows, n + m, **new), torch.empty(rows, m, **new)
    acc = torch.zeros(N, m, dtype=a1.dtype, device=a1.device)
    for start in range(0, N, rows):
        r = min(rows, N - start)
        X, X_next = buffers[0][:r], buffers[1][:r]
        p, q = pre[:r], cost[:r]
        torch.sigmoid(a1[start:start + r], out=X[:, :n])
        for j in range(H):
            X[:, n:] = Vd[j, start:start + r]
            if j + 1 < H:
                torch.mm(X, W, out=p)
                torch.sigmoid(p[:, :n], out=X_next[:, :n])
                torch.sigmoid(p[:, n:], out=q)
                X, X_next = X_next, X
            else:
                torch.mm(X, W[:, n:], out=q).sigmoid_()
            acc[start:start + r].add_(q)
    return acc


ROLLOUT_ENV = "OCTOOLBOX_PINET_ROLLOUT"  # "torch" forces the torch rollout; "auto" (default)
_PATHS_TAKEN: dict[str, set[str]] = {}


def rollout_path(dtype: torch.dtype, *tensors: torch.Tensor, gradient: bool = False) -> str:
    """The path a rollout of ``tensors`` (its inputs) in ``dtype`` takes: ``"c"``
    (:mod:`octoolbox_learn.policies.pinet_kernel`: its planner kernel, or with ``gradient``
    its training kernel) where ``$OCTOOLBOX_PINET_ROLLOUT`` is ``"auto"`` (or unset), the
    tensors are float32 on the CPU, ``dtype`` is float32 or bfloat16 on a CPU without native
    bfloat16 products (:func:`bfloat16_is_native` not ``True``), and the kernel builds;
    ``"torch"`` (:func:`rollout_costs`, with ``gradient`` :class:`_Rollout`) otherwise.

    Raises ``ValueError`` for another value of ``$OCTOOLBOX_PINET_ROLLOUT``."""
    choice = os.environ.get(ROLLOUT_ENV, "auto")
    if choice not in ("auto", "torch"):
        raise ValueError(f"${ROLLOUT_ENV} must be 'auto' or 'torch'; got {choice!r}")
    if (choice == "torch" or dtype not in (torch.float32, torch.bfloat16)
            or any(t.dtype != torch.float32 or t.device.type != "cpu" for t in tensors)
            or (dtype == torch.bfloat16 and bfloat16_is_native())):
        return "torch"
    import octoolbox_learn.policies.pinet_kernel as pinet_kernel

    built = pinet_kernel.train_kernel() if gradient else pinet_kernel.kernel()
    return "c" if built is not None else "torch"


def pop_rollout_paths() -> dict[str, str]:
    """The paths (:func:`rollout_path`) PI-Net's rollouts took in this process since the last
    call: ``{"pinet_rollout": ...}`` for planning without a gradient, ``{"pinet_train": ...}``
    with one, each the sorted paths joined by commas, the keys of paths taken only (an
    evaluation cell records them in its machine description, a training iteration in its
    metrics row)."""
    paths = {key: ",".join(sorted(taken)) for key, taken in _PATHS_TAKEN.items() if taken}
    _PATHS_TAKEN.clear()
    return paths


def rollout_inputs(a0: torch.Tensor, Wu: torch.Tensor, V: torch.Tensor,
                   eps: torch.Tensor | None = None,
                   steps: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The rollout's inputs ``a1 (N, n)``, ``Vc (H, N, c)`` (:class:`_Rollout`) of the ``N = B
    K`` sequences ``V (B, K, H, nu)`` from the per-trial part ``a0 (B, n)`` of the first
    pre-activation: ``a1 = a0 + 2 v_0 Wu`` and ``Vc_j = [v_j, v_{j+1}, 1]`` (``v_H = 0``),
    with ``eps (B, K, H, nu)`` and ``steps (H,)`` ``Vc_j = [v_j, v_{j+1}, eps_j, steps_j, 1]``
    (the paper's cost inputs)."""
    B, K, H, nu = V.shape
    N = B * K
    Vt = V.permute(2, 0, 1, 3).reshape(H, N, nu)
    columns = [Vt, nn.functional.pad(Vt[1:], (0, 0, 0, 0, 0, 1))]
    if eps is not None:
        columns += [eps.permute(2, 0, 1, 3).reshape(H, N, nu), steps[:, None, None].expand(H, N, 1)]
    Vc = torch.cat([*columns, torch.ones_like(Vt[..., :1])], 2)
    a1 = a0.unsqueeze(1) + (2 * V[:, :, 0]) @ Wu
    return a1.reshape(N, a0.shape[1]), Vc


BFLOAT16_FLAGS = ("amx_bf16", "avx512_bf16")  # /proc/cpuinfo flags of native bfloat16 products


@functools.lru_cache(maxsize=1)
def _machine_flags() -> str | None:
    """This machine's ``/proc/cpuinfo`` flags, read once (the planner asks on every call)."""
    from octoolbox.lowering.compile import cpu_info

    return cpu_info().get("flags")


def bfloat16_is_native(flags: str | None = None) -> bool | None:
    """Whether the CPU multiplies bfloat16 in hardware (any of :data:`BFLOAT16_FLAGS` among
    ``flags``, default this machine's ``/proc/cpuinfo`` flags); ``None`` where the flags are
    unknown (another system)."""
    if flags is None:
        flags = _machine_flags()
    if not flags:
        return None
    return bool(set(BFLOAT16_FLAGS) & set(flags.split()))


def emulated_bfloat16_warning(dtype: str, flags: str | None = None,
                              compiled: bool | None = None) -> str | None:
    """A one-line warning when a planner in ``dtype`` would run in torch's emulated bfloat16:
    the CPU lacks native bfloat16 products (:func:`bfloat16_is_native` of ``flags``) and
    PI-Net's compiled kernels, which emulate it at float32's speed, do not run (``compiled``,
    default: whether :func:`rollout_path` takes them with and without a gradient); else
    ``None``."""
    if dtype != "bfloat16" or bfloat16_is_native(flags) is not False:
        return None
    if compiled is None:
        probe = torch.zeros(1)
        compiled = all(rollout_path(torch.bfloat16, probe, gradient=g) == "c"
                       for g in (False, True))
    if compiled:
        return None
    return ("warning: PI-Net's planner computes in bfloat16, which this CPU (without AMX-BF16 "
            "or AVX512-BF16) emulates, and its compiled kernels do not run here: over 10x "
            "slower than float32; --set policy.planner.dtype=float32 (octool evaluate: "
            "--planner-dtype float32) runs it in float32 (docs/benchmarks.md)")


def _knot_basis(knots: tuple[int, ...], horizon: int) -> torch.Tensor:
    """``(horizon, len(knots))``: linear interpolation of knot values to every step (the
    identity when the knots are every step; ``(horizon, 0)`` for no knots)."""
    A = torch.zeros(horizon, len(knots))
    for i, (a, b) in enumerate(zip(knots, knots[1:], strict=False)):
        f = torch.arange(b - a + 1, dtype=torch.float32) / (b - a)
        A[a:b + 1, i] = 1 - f
        A[a:b + 1, i + 1] = f
    return A


class _Rollout(torch.autograd.Function):
    """Sum over the horizon of the cost layer's sigmoid activations.

    Inputs: ``a1 (N, n)`` the first recurrent pre-activation (already doubled),
    ``Vc (H, N, c)`` the constant columns ``[v_j, v_{j+1}, 1]`` of each step's
    input ``X_j = [s_{j+1}, Vc_j]``, ``Waug (n + c, n + m)`` the folded weights
    (recurrent columns first, then cost columns), ``dtype`` the compute dtype.
    Step ``j``: ``[r, q] = X_j Waug``, ``s_{j+2} = sigmoid(r)``,
    ``c_j = sigmoid(q)``. Output: ``sum_j c_j``, shape ``(N, m)``, in ``a1``'s dtype.
    """

    @staticmethod
    def forward(ctx, a1, Vc, Waug, dtype):  # noqa: D102
        if not any(ctx.needs_input_grad):  # planning at test time: nothing to keep
            return rollout_costs(a1, Vc, Waug, dtype)
        H, N, c = Vc.shape
        n = a1.shape[1]
        m = Waug.shape[1] - n
        W = Waug.to(dtype)
        Vd = Vc.to(dtype)
        X = torch.empty(N, n + c, dtype=dtype, device=a1.device)
        torch.sigmoid(a1, out=X[:, :n])
        pre = torch.empty(N, n + m, dtype=dtype, device=a1.device)
        acc = torch.zeros(N, m, dtype=a1.dtype, device=a1.device)
        inputs, costs = [], []
        for j in range(H):
            X[:, n:] = Vd[j]
            inputs.append(X)
            cost = torch.empty(N, m, dtype=dtype, device=a1.device)
            if j + 1 < H:
                torch.mm(X, W, out=pre)
                X = torch.empty(N, n + c, dtype=dtype, device=a1.device)
                torch.sigmoid(pre[:, :n], out=X[:, :n])
                torch.sigmoid(pre[:, n:], out=cost)
            else:  # the last step needs no next state
                torch.mm(X, W[:, n:], out=cost).sigmoid_()
            acc.add_(cost)
            costs.append(cost)
        ctx.save_for_backward(W, *inputs, *costs)
        ctx.sizes = (H, n)
        return acc

    @staticmethod
    def backward(ctx, grad):  # noqa: D102
        W, *saved = ctx.saved_tensors
        H, n = ctx.sizes
        inputs, costs = saved[:H], saved[H:]
        N, m = costs[0].shape
        dtype = W.dtype
        g = grad.to(dtype)
        W_state_t = W[:n].t()
        gW = torch.zeros(W.shape, dtype=grad.dtype, device=grad.device)
        gV = [] if ctx.needs_input_grad[1] else None
        ds = torch.empty(N, n, dtype=dtype, device=grad.device)
        G = torch.empty(N, n + m, dtype=dtype, device=grad.device)
        G[:, :n].zero_()  # the last step's recurrent output is not used
        for j in range(H - 1, -1, -1):
            _sigmoid_backward.grad_input(g, costs[j], grad_input=G[:, n:])
            torch.mm(G, W_state_t, out=ds)  # gradient with respect to s_{j+1}
            gW.add_(inputs[j].t() @ G)
            if gV is not None:
                gV.append(G @ W[n:].t())
            if j > 0:
                G = torch.empty(N, n + m, dtype=dtype, device=grad.device)
                _sigmoid_backward.grad_input(ds, inputs[j][:, :n], grad_input=G[:, :n])
        ga1 = _sigmoid_backward(ds, inputs[0][:, :n]).to(grad.dtype)
        if gV is not None:
            gV = torch.stack(gV[::-1]).to(grad.dtype)
        return ga1, gV, gW, None


class _KernelRollout(torch.autograd.Function):
    """:class:`_Rollout` on the training kernel (:func:`pinet_kernel.rollout_sums
    <octoolbox_learn.policies.pinet_kernel.rollout_sums>` forward,
    :func:`~octoolbox_learn.policies.pinet_kernel.rollout_grads` backward, which rolls the
    rows out again instead of keeping their activations): the same inputs and output, with
    ``bf16`` (a bool) in place of the dtype; float32 CPU tensors only."""

    @staticmethod
    def forward(ctx, a1, Vc, Waug, bf16):  # noqa: D102
        import octoolbox_learn.policies.pinet_kernel as pinet_kernel

        ctx.save_for_backward(a1, Vc, Waug)
        ctx.bf16 = bf16
        return pinet_kernel.rollout_sums(a1, Vc, Waug, bf16)

    @staticmethod
    def backward(ctx, grad):  # noqa: D102
        import octoolbox_learn.policies.pinet_kernel as pinet_kernel

        a1, Vc, Waug = ctx.saved_tensors
        ga1, gVc, gW = pinet_kernel.rollout_grads(a1, Vc, Waug, grad, ctx.bf16,
                                                  ctx.needs_input_grad[1])
        return ga1, gVc, gW, None


class PINet(Policy):
    """PI-Net sequence policy (see the module docstring).

    ``forward(x (B, nx), U (B, H, nu)) -> (B, H, nu)``; K, U, lambda and the
    noise come from :class:`PlannerConfig` unless overridden per call.
    """

    kind = "sequence"
    batch_size = 64  # states, each with K rollouts

    @classmethod
    def task_defaults(cls, horizon: int) -> dict[str, Any]:
        """Planner noise of :data:`PLANNER_NOISE_FRACTION` of each input's range drawn at
        :func:`noise_knots` of the ``horizon``, :data:`PLANNER_ITERATIONS` planning
        iterations."""
        return {"policy.planner.noise_fraction": PLANNER_NOISE_FRACTION,
                "policy.planner.iterations": PLANNER_ITERATIONS,
                "policy.planner.noise_knots": noise_knots(horizon)}

    def __init__(self, spec: PolicySpec, config: PolicyConfig) -> None:
        super().__init__(spec, config)
        n, nu, m = config.hidden, spec.nu, config.hidden
        if n < spec.n_features:
            raise ValueError(
                f"PI-Net hidden={n} must be >= {spec.n_features} state features: the abstract "
                f"state starts as [features(x), 0]"
            )
        check_noise_knots(config.planner.noise_knots, spec.horizon)
        if config.planner.noise_std is None and not all(
            math.isfinite(hi - lo) for lo, hi in zip(spec.u_min, spec.u_max, strict=True)
        ):
            raise ValueError(
                f"PI-Net with noise_std=None takes {config.planner.noise_fraction:g} of each "
                "input's range (policy.planner.noise_fraction), but the input "
                f"bounds are not finite (u_min={spec.u_min}, u_max={spec.u_max}); set "
                "policy.planner.noise_std [input units]"
            )
        self.dyn_W = nn.Parameter(torch.empty(n, n))
        self.dyn_U = nn.Parameter(torch.empty(nu, n))
        self.dyn_b = nn.Parameter(torch.empty(n))
        self.cost_W = nn.Parameter(torch.empty(n, m))
        self.cost_U = nn.Parameter(torch.empty(nu, m))
        self.cost_b = nn.Parameter(torch.empty(m))
        self.cost_w = nn.Parameter(torch.empty(m))
        self.cost_c = nn.Parameter(torch.empty(()))
        if config.planner.cost_inputs == "paper":  # the cost also reads eps_j and j / (H - 1)
            self.cost_E = nn.Parameter(torch.empty(nu, m))
            self.cost_T = nn.Parameter(torch.empty(m))
        # not in the state dict: derived from the config, so checkpoints stay as they were
        self.register_buffer("knot_basis", _knot_basis(config.planner.noise_knots, spec.horizon),
                             persistent=False)
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """``nn.Linear``'s default: uniform in ``+-1/sqrt(fan_in)``; with
        ``config.planner.cost_init == "zero"`` the cost's output weights ``cost_w, cost_c``
        are 0."""
        n, nu, m = self.config.hidden, self.spec.nu, self.config.hidden
        cost_layer, cost_fan_in = (self.cost_W, self.cost_U, self.cost_b), n + nu
        if self.paper_cost:
            cost_layer, cost_fan_in = (*cost_layer, self.cost_E, self.cost_T), n + 2 * nu + 1
        for params, fan_in in (
            ((self.dyn_W, self.dyn_U, self.dyn_b), n + nu),
            (cost_layer, cost_fan_in),
            ((self.cost_w, self.cost_c), m),
        ):
            bound = 1.0 / math.sqrt(fan_in)
            for p in params:
                p.uniform_(-bound, bound)
        if self.config.planner.cost_init == "zero":
            self.cost_w.zero_()
            self.cost_c.zero_()

    @property
    def paper_cost(self) -> bool:
        """Whether the cost also reads the perturbation and the step (``cost_inputs``)."""
        return self.config.planner.cost_inputs == "paper"

    def step_features(self, H: int) -> torch.Tensor:
        """``(H,)``: the cost's step input ``j / (H - 1)`` (0 for ``H = 1``)."""
        return torch.arange(H, dtype=self.cost_w.dtype, device=self.cost_w.device) / max(H - 1, 1)

    # -- the network's pieces, readable reference versions (tests, toolbox MPPI) ------
    def abstract_state(self, xn: torch.Tensor) -> torch.Tensor:
        """``h_0 = [x, 0]``: ``(..., n_features)`` normalized features -> ``(..., hidden)``."""
        return nn.functional.pad(xn, (0, self.config.hidden - self.spec.n_features))

    def dynamics(self, h: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """One abstract step ``tanh(W h + W_u v + b)``: ``(N, n), (N, nu) -> (N, n)``."""
        return torch.tanh(h @ self.dyn_W.t() + v @ self.dyn_U + self.dyn_b)

    def stage_cost(self, h_next: torch.Tensor, v: torch.Tensor, eps: torch.Tensor | None = None,
                   step: float | None = None) -> torch.Tensor:
        """Cost FNN ``w . tanh(C h + C_u v [+ C_e eps + C_t step] + c) + c_0``:
        ``(N, n), (N, nu) [, (N, nu), float] -> (N,)`` (``eps`` and ``step`` with the
        paper's cost inputs only, and then required)."""
        a = h_next @ self.cost_W + v @ self.cost_U + self.cost_b
        if self.paper_cost:
            if eps is None or step is None:
                raise ValueError("this PI-Net's cost reads eps and step (cost_inputs='paper')")
            a = a + eps @ self.cost_E + step * self.cost_T
        return torch.tanh(a) @ self.cost_w + self.cost_c

    # -- the fused path costs ---------------------------------------------------------
    def path_costs(self, h0: torch.Tensor, V: torch.Tensor,
                   eps: torch.Tensor | None = None) -> torch.Tensor:
        """``S (B, K)``: summed learned cost of ``V (B, K, H, nu)`` from ``h0 (B, n)``;
        ``eps (B, K, H, nu)``, the perturbations in ``V``, is required by (and only read
        with) the paper's cost inputs."""
        return self._path_costs(h0, None, V, eps)

    def _path_costs(self, h0: torch.Tensor, U: torch.Tensor | None, D: torch.Tensor,
                    eps: torch.Tensor | None) -> torch.Tensor:
        """:meth:`path_costs` of ``V = U[:, None] + D`` (``V = D`` where ``U`` is ``None``).

        With a gradient the rollout is :class:`_Rollout`; without one the path
        :func:`rollout_path` selects (recorded for :func:`pop_rollout_paths`): the kernel
        reads ``U``, ``D`` and ``eps`` as they are, the torch rollout forms ``V`` and its
        inputs (:func:`rollout_inputs`)."""
        B, K, H, nu = D.shape
        Wd, Wc = self.dyn_W.t(), self.cost_W
        # rows [s, v_j, v_{j+1}, (eps_j, j / (H - 1),) 1] of X_j; sigmoid form: tanh outputs
        # h = 2 s - 1 are folded
        rows = [
            torch.cat([4 * Wd, 4 * Wc], 1),
            torch.cat([torch.zeros_like(self.dyn_U), 2 * self.cost_U], 1),
            torch.cat([2 * self.dyn_U, torch.zeros_like(self.cost_U)], 1),
        ]
        steps = None
        if self.paper_cost:
            if eps is None:
                raise ValueError("this PI-Net's cost reads the perturbations: pass eps")
            steps = self.step_features(H).to(D)
            rows += [torch.cat([torch.zeros_like(self.dyn_U), 2 * self.cost_E], 1),
                     torch.cat([torch.zeros_like(self.dyn_b), 2 * self.cost_T])[None]]
        else:
            eps = None
        Waug = torch.cat([
            *rows,
            torch.cat([2 * (self.dyn_b - Wd.sum(0)), 2 * (self.cost_b - Wc.sum(0))])[None],
        ])
        a0 = 2 * (h0 @ Wd + self.dyn_b)
        dtype = torch.bfloat16 if self.config.planner.dtype == "bfloat16" else a0.dtype
        tensors = [t for t in (a0, U, D, eps, Waug) if t is not None]
        grad = torch.is_grad_enabled() and any(t.requires_grad for t in tensors)
        path = rollout_path(dtype, *tensors, gradient=grad)
        _PATHS_TAKEN.setdefault("pinet_train" if grad else "pinet_rollout", set()).add(path)
        bf16 = dtype == torch.bfloat16
        if path == "c" and not grad:  # planning without a gradient on the kernel
            import octoolbox_learn.policies.pinet_kernel as pinet_kernel

            S = pinet_kernel.path_costs(a0, self.dyn_U, D, Waug, 2 * self.cost_w, bf16, U, eps,
                                        steps)
        else:
            a1, Vc = rollout_inputs(a0, self.dyn_U, D if U is None else U.unsqueeze(1) + D,
                                    eps, steps)
            if not grad:
                acc = rollout_costs(a1, Vc, Waug, dtype)
            elif path == "c":
                acc = _KernelRollout.apply(a1, Vc, Waug, bf16)
            else:
                acc = _Rollout.apply(a1, Vc, Waug, dtype)
            S = 2 * (acc @ self.cost_w)
        # last, as it always was: the order of the operations is the order in which autograd
        # sums the parameters' gradients, so it keeps them bit for bit
        return (S + H * (self.cost_c - self.cost_w.sum())).view(B, K)

    def reference_path_costs(self, h0: torch.Tensor, V: torch.Tensor,
                             eps: torch.Tensor | None = None) -> torch.Tensor:
        """Same as :meth:`path_costs`, through the toolbox's generic MPPI rollout (with the
        paper's cost inputs: a plain loop over the steps)."""
        from octoolbox.controllers.path_integral import rollout_path_costs

        if self.paper_cost:
            B, K, H, nu = V.shape
            h = h0[:, None].expand(B, K, -1).reshape(B * K, -1)
            S = torch.zeros(B * K, dtype=V.dtype, device=V.device)
            for j, step in enumerate(self.step_features(H).tolist()):
                v, e = V[:, :, j].reshape(-1, nu), eps[:, :, j].reshape(-1, nu)
                h = self.dynamics(h, v)
                S = S + self.stage_cost(h, v, e, step)
            return S.view(B, K)

        return rollout_path_costs(
            lambda h, v: self.dynamics(h, v),
            lambda h, v: self.stage_cost(self.dynamics(h, v), v),
            h0,
            V,
        )

    # -- the policy ---------------------------------------------------------------------
    def noise_std(self) -> torch.Tensor:
        """``(nu,)``: the planner's perturbation std per input [input units]."""
        if self.config.planner.noise_std is not None:
            return torch.full((self.spec.nu,), float(self.config.planner.noise_std))
        span = torch.as_tensor(self.spec.u_max) - torch.as_tensor(self.spec.u_min)
        return (self.config.planner.noise_fraction * span).float()

    def noise_scale(self) -> torch.Tensor:
        """``(nu,)``: :meth:`noise_std` in normalized control units (``/ u_scale``)."""
        scale = self.normalizer.u_scale
        return self.noise_std().to(scale.device, scale.dtype) / scale

    def plan_normalized(
        self,
        xn: torch.Tensor,
        Un: torch.Tensor,
        noise: list[torch.Tensor] | None = None,
        generator: torch.Generator | None = None,
        samples: int | None = None,
        iterations: int | None = None,
    ) -> torch.Tensor:
        """``iterations`` MPPI updates of ``Un (B, H, nu)`` in normalized units.

        ``noise`` (one ``(B, K, H, nu)`` tensor per iteration) replaces sampling.
        """
        K = samples or self.config.planner.samples
        iters = iterations or self.config.planner.iterations
        if noise is not None and len(noise) != iters:
            raise ValueError(
                f"noise must hold {iters} tensors (one per iteration); got {len(noise)}"
            )
        update = _mppi_update()
        h0 = self.abstract_state(xn)
        for i in range(iters):
            eps, S = self.sample_costs(h0, Un, K, generator, None if noise is None else noise[i])
            Un = update(Un, eps, S, self.config.planner.temperature)
        return Un

    def sample_costs(
        self,
        h0: torch.Tensor,
        Un: torch.Tensor,
        samples: int,
        generator: torch.Generator | None = None,
        eps: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One iteration's perturbations ``eps (B, K, H, nu)`` (drawn unless given) of
        ``Un (B, H, nu)`` [normalized units] and their path costs ``S (B, K)`` from ``h0``.

        With ``config.planner.antithetic`` the drawn ``eps`` are ``K / 2`` draws followed by
        their negatives (``ValueError`` for an odd ``samples``)."""
        if eps is None:
            B, H, nu = Un.shape
            antithetic = self.config.planner.antithetic
            check_antithetic_samples(antithetic, samples)
            drawn = samples // 2 if antithetic else samples
            knots = self.config.planner.noise_knots
            eps = torch.randn((B, drawn, len(knots) or H, nu), generator=generator,
                              dtype=Un.dtype, device=Un.device)
            if knots:
                eps = torch.einsum("hk,bski->bshi", self.knot_basis.to(eps), eps)
            if self.normalizer.whiten:  # iid in input units, correlated once whitened
                eps = self.normalizer.scaled(eps * self.noise_std().to(eps))
            else:  # the same map as one multiply, bit for bit the committed runs' draws
                eps.mul_(self.noise_scale().to(Un.dtype))
            if antithetic:
                eps = torch.cat([eps, -eps], 1)
        return eps, self._path_costs(h0, Un, eps, eps)

    def forward(
        self,
        x: torch.Tensor,
        U: torch.Tensor,
        generator: torch.Generator | None = None,
        samples: int | None = None,
        iterations: int | None = None,
    ) -> torch.Tensor:
        """Planned sequences ``(B, H, nu)`` [input units] from ``x (B, nx)``, ``U (B, H, nu)``."""
        nz = self.normalizer
        Un = self.plan_normalized(
            nz.state(x), nz.control(U), generator=generator, samples=samples,
            iterations=iterations,
        )
        return nz.uncontrol(Un)

    def examples(self, data) -> dict[str, torch.Tensor]:
        return sequence_examples(data)

    def loss(self, batch: dict[str, torch.Tensor],
             step_weights: torch.Tensor | None = None) -> torch.Tensor:
        return sequence_loss(self, batch, step_weights)
