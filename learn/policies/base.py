"""What every learned policy shares: its signature, input/output scaling and checkpoints.

A policy is a ``torch.nn.Module`` in physical units (states and controls as
the plant defines them); inputs and outputs are scaled internally by a
:class:`Normalizer` whose statistics are fitted once, in the first DAgger
iteration, and stored as buffers (so they travel in the state dict).

The networks do not see the raw state: :meth:`Normalizer.state` maps it to
``spec.n_features`` normalized *features*, the non-periodic states followed by
``sin`` and ``cos`` of each periodic one (the plant's ``periodic_states``,
e.g. the cart-pole's angle), so that ``theta`` and ``theta + 2 pi`` are the
same input.

Three kinds of policy exist (``Policy.kind``):

``"sequence"``  ``forward(x (B, nx), U (B, H, nu)) -> (B, H, nu)`` (MPC-type)
``"reactive"``  ``forward(x (B, nx)) -> (B, nu)``
``"recurrent"`` ``forward(X (B, T, nx), h0) -> (U (B, T, nu), h_T)``, carried over an episode

Each policy turns the aggregated dataset into training tensors
(:meth:`Policy.examples`) and scores a minibatch of them (:meth:`Policy.loss`),
so the DAgger loop and the trainer never branch on the policy.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from octoolbox_learn.names import PLANNING_POLICIES, POLICY_NAMES, nest_planner

POLICY_KINDS = ("sequence", "reactive", "recurrent")


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """What a policy must know about the plant and the task.

    Attributes
    ----------
    nx, nu : int
        State and input dimensions.
    horizon : int
        Length ``H`` of the control sequences (experts' and MPC-type policies').
    u_min, u_max : tuple of float, length nu
        Input bounds; the policy controllers clamp to them.
    periodic_states : tuple of int
        Indices of angle-like states (period ``2 pi``), fed to the networks as
        ``(sin, cos)`` pairs (the plant's ``periodic_states``).
    n_reference : int
        Inputs after the state: the previewed reference
        (:attr:`PolicyConfig.reference_preview` rows of the task's ``nr``), 0 for the
        protocol's state-only policies. The policies' input ``x`` is then the observation
        ``(B, nx + n_reference)`` of :func:`octoolbox.protocol.observations.reference_observation`.
    """

    nx: int
    nu: int
    horizon: int
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    periodic_states: tuple[int, ...] = ()
    n_reference: int = 0

    def __post_init__(self) -> None:
        for name in ("nx", "nu", "horizon"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"PolicySpec.{name} must be a positive integer; got {value!r}")
        for name in ("u_min", "u_max"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != self.nu:
                raise ValueError(f"PolicySpec.{name} must have {self.nu} entries; got {value}")
            object.__setattr__(self, name, value)
        periodic = tuple(int(i) for i in self.periodic_states)
        if len(set(periodic)) != len(periodic) or any(i < 0 or i >= self.nx for i in periodic):
            raise ValueError(
                f"PolicySpec.periodic_states must be distinct indices in [0, {self.nx}); "
                f"got {self.periodic_states!r}"
            )
        object.__setattr__(self, "periodic_states", tuple(sorted(periodic)))
        if not isinstance(self.n_reference, (int, np.integer)) or self.n_reference < 0:
            raise ValueError(f"PolicySpec.n_reference must be an integer >= 0; got "
                             f"{self.n_reference!r}")

    @property
    def n_inputs(self) -> int:
        """Width of the policies' input ``x``: the state, then the previewed reference."""
        return self.nx + self.n_reference

    @property
    def n_features(self) -> int:
        """Width of the networks' state input: ``n_inputs`` plus one per periodic state."""
        return self.n_inputs + len(self.periodic_states)

    @classmethod
    def from_task(cls, task: Any, horizon: int, reference_preview: int = 0) -> PolicySpec:
        """The spec of ``task``'s nominal plant with sequences of length ``horizon``, and
        ``reference_preview`` rows of its reference in the inputs (``ValueError`` for a
        task without a reference)."""
        plant = task.plant
        nr = 0 if task.cost is None else int(task.cost.nr)
        if reference_preview and nr < plant.nx:
            raise ValueError(
                f"reference_preview={reference_preview} needs a task whose reference is a "
                f"state (nr >= nx = {plant.nx}); task {task.name!r} has nr = {nr}"
            )
        return cls(
            nx=int(plant.nx),
            nu=int(plant.nu),
            horizon=int(horizon),
            u_min=tuple(np.asarray(plant.u_min, float).reshape(-1)),
            u_max=tuple(np.asarray(plant.u_max, float).reshape(-1)),
            periodic_states=tuple(int(i) for i in getattr(plant, "periodic_states", ())),
            n_reference=int(reference_preview) * nr,
        )


ROLLOUT_DTYPES = ("float32", "bfloat16")
COST_INITS = ("uniform", "zero")
COST_INPUTS = ("control", "paper")
CONTROL_SCALINGS = ("diagonal", "whitened")
# 2: PolicyConfig.noise_std in input units (format 1, no "format" key: in control scales);
# 3: the planner's settings nested as PolicyConfig.planner (a PlannerConfig), rollout_dtype
# named dtype (2 and 1 held them flat in PolicyConfig; PolicyConfig.from_dict reads both)
CHECKPOINT_FORMAT = 3

@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """A planning policy's sampling planner (PI-Net's), named as
    :class:`octoolbox.controllers.mppi.MPPIConfig` names its fields.

    Attributes
    ----------
    samples : int
        Perturbed sequences ``K`` rolled out per planning iteration.
    iterations : int
        Planning iterations ``U`` per call.
    temperature : float
        MPPI temperature ``lambda`` (> 0).
    noise_std : float or None
        Standard deviation of the planner's control perturbations, in the plant's input
        units, the same for every input; None takes ``noise_fraction`` of each input's
        range ``u_max - u_min``. (Checkpoints of format 1 held it in multiples of the fitted
        control scale; :func:`octoolbox_learn.policies.load_policy` converts them.)
    noise_fraction : float
        Where ``noise_std`` is None: the perturbations' std as this fraction (> 0) of each
        input's range. 0.05 by default (the files written before the field existed);
        a task of the user's gets 0.2 (:meth:`octoolbox_learn.policies.pinet.PINet.task_defaults`).
    dtype : str
        ``"float32"`` or ``"bfloat16"``, the dtype of the planner rollout's matrix products
        and stored activations (bfloat16 is mixed precision: parameters, cost sums and
        weight gradients stay float32; fast only on CPUs with AMX or AVX512-BF16, see
        :mod:`octoolbox_learn.policies.pinet`).
    antithetic : bool
        Draw the perturbations in antithetic pairs ``(eps, -eps)`` (``samples`` must then
        be even). The MPPI estimate stays unbiased; a cost that does not tell a perturbation
        from its mirror image moves the sequence by exactly 0, so a flat learned cost no
        longer turns the self-warm-started sequence into a random walk of step
        ``noise_std / sqrt(ESS)``.
    cost_init : str
        ``"uniform"`` (``nn.Linear``'s default for every weight) or ``"zero"``: the cost
        FNN's output weights and bias start at 0, so the untrained planner weighs its
        samples uniformly and, with ``antithetic``, returns its input sequence exactly.
    noise_knots : tuple of int
        Empty (white perturbations, one draw per step and input, the paper's) or the steps
        ``0 = k_0 < k_1 < ... = H - 1`` at which perturbations are drawn, linearly
        interpolated in between; ``noise_std`` is each knot's std.
    cost_inputs : str
        What the cost FNN reads at step ``j`` besides the abstract state: ``"control"`` the
        perturbed control ``v_j`` only, or ``"paper"`` also the perturbation ``eps_j`` and
        the step ``j / (H - 1)``, as the paper's cost ``q(x_j, u_j, eps_j, j)`` does.
    """

    samples: int = 100
    iterations: int = 1
    temperature: float = 1.0
    noise_std: float | None = None
    noise_fraction: float = 0.05
    dtype: str = "float32"
    antithetic: bool = False
    cost_init: str = "uniform"
    noise_knots: tuple[int, ...] = ()
    cost_inputs: str = "control"

    def __post_init__(self) -> None:
        for field in ("samples", "iterations"):
            value = getattr(self, field)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"policy.planner.{field} must be a positive integer; got "
                                 f"{value!r}")
        for field in ("temperature", "noise_std", "noise_fraction"):
            value = getattr(self, field)
            if value is None and field == "noise_std":
                continue
            if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value)
                    and value > 0):
                raise ValueError(f"policy.planner.{field} must be a finite number > 0; got "
                                 f"{value!r}")
        for field, allowed in (("dtype", ROLLOUT_DTYPES), ("cost_inputs", COST_INPUTS),
                               ("cost_init", COST_INITS)):
            if getattr(self, field) not in allowed:
                raise ValueError(f"policy.planner.{field} must be one of "
                                 f"{', '.join(map(repr, allowed))}; got {getattr(self, field)!r}")
        if not isinstance(self.antithetic, (bool, np.bool_)):
            raise ValueError(f"policy.planner.antithetic must be True or False; got "
                             f"{self.antithetic!r}")
        knots = tuple(int(k) for k in self.noise_knots)
        if knots and (knots[0] != 0 or any(b <= a for a, b in zip(knots, knots[1:], strict=False))
                      or len(knots) < 2):
            raise ValueError(f"policy.planner.noise_knots must be empty or at least two "
                             f"increasing steps starting at 0; got {self.noise_knots!r}")
        object.__setattr__(self, "noise_knots", knots)
        check_antithetic_samples(self.antithetic, self.samples)


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Architecture of a learned policy (one hidden layer of ``hidden`` tanh units).

    Attributes
    ----------
    name : str
        ``"pinet"``, ``"mpc-rnn"``, ``"mpc-fnn"``, ``"rnn"`` or ``"fnn"``.
    hidden : int
        Hidden units (PI-Net: of the dynamics RNN and of the cost FNN each);
        PI-Net needs ``hidden >= nx``, its abstract state starts as ``[x, 0]``.
    reference_preview : int
        Rows of the task's reference, at the current time and the next
        ``reference_preview - 1`` steps, that the policy reads after the state (each row
        ``r[:nx] - x`` then the reference's feed-forward inputs, as the environments'
        observation). 0, the default and the protocol's, gives the state alone; more is
        an extension of the paper (docs/reproduction.md, *Reference in the inputs*).
    control_scaling : str
        How controls are scaled for the network and the loss. ``"diagonal"`` (the
        default): each input by its own standard deviation; ``"whitened"``: by the square
        root of the controls' covariance, so that the loss is the Mahalanobis distance and
        the coordinates the data hardly vary in count as much as the others (on the
        quadcopter the four rotors move mostly together; docs/reproduction.md, *Whitened
        controls*). A planner still draws its noise independently per input.
    planner : PlannerConfig or None
        The planner of a policy in :data:`PLANNING_POLICIES` (``None`` there becomes
        ``PlannerConfig()``; a mapping is converted); must be ``None`` for the others.
    """

    name: str
    hidden: int = 64
    reference_preview: int = 0
    control_scaling: str = "diagonal"
    planner: PlannerConfig | None = None

    def __post_init__(self) -> None:
        if self.name not in POLICY_NAMES:
            raise ValueError(
                f"unknown policy {self.name!r}; allowed: {', '.join(map(repr, POLICY_NAMES))}"
            )
        if not isinstance(self.hidden, (int, np.integer)) or self.hidden < 1:
            raise ValueError(f"policy.hidden must be a positive integer; got {self.hidden!r}")
        if self.control_scaling not in CONTROL_SCALINGS:
            raise ValueError(f"policy.control_scaling must be one of "
                             f"{', '.join(map(repr, CONTROL_SCALINGS))}; got "
                             f"{self.control_scaling!r}")
        if not isinstance(self.reference_preview, (int, np.integer)) or self.reference_preview < 0:
            raise ValueError(f"policy.reference_preview must be an integer >= 0; got "
                             f"{self.reference_preview!r}")
        planner = self.planner
        if isinstance(planner, dict):
            planner = PlannerConfig(**planner)
        if self.name in PLANNING_POLICIES:
            planner = planner or PlannerConfig()
        elif planner is not None:
            planning = ", ".join(sorted(PLANNING_POLICIES))
            raise ValueError(f"policy {self.name!r} does not plan: policy.planner applies to "
                             f"{planning} only; got {planner!r}")
        if planner is not None and not isinstance(planner, PlannerConfig):
            raise TypeError(f"policy.planner must be a PlannerConfig or a mapping; got "
                            f"{type(planner).__name__}")
        object.__setattr__(self, "planner", planner)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicyConfig:
        """The configuration of a ``config.json`` or checkpoint, of any format.

        Formats 1 and 2 held the planner's fields flat (``rollout_dtype`` for ``dtype``);
        a policy that does not plan ignores them (they were unused defaults).
        """
        return cls(**nest_planner(d))


def check_antithetic_samples(antithetic: bool, samples: int) -> None:
    """``ValueError`` unless ``samples`` is even where perturbations come in pairs."""
    if antithetic and samples % 2:
        raise ValueError(f"antithetic PI-Net needs an even number of samples; got {samples} "
                         f"(pairs eps, -eps)")


def check_noise_knots(knots: tuple[int, ...], horizon: int) -> None:
    """``ValueError`` unless ``knots`` is empty or ends at the last step ``horizon - 1``."""
    if knots and knots[-1] != horizon - 1:
        raise ValueError(f"noise_knots must end at the last step H - 1 = {horizon - 1}; "
                         f"got {tuple(knots)}")


class Normalizer(nn.Module):
    """State features and affine scaling of states and controls.

    States become features (:meth:`features`: the non-periodic states, then
    ``sin`` and ``cos`` of the periodic ones), scaled as
    ``z = (f - mean) / scale``. Controls are scaled as ``(u - mean) / scale``, or,
    ``whiten=True``, as ``W (u - mean)`` with ``W = C^(-1/2)`` the inverse symmetric
    square root of their covariance ``C``. Buffers ``x_mean, x_scale (n_features,)``,
    ``u_mean, u_scale (nu,)`` (and, whitened, ``u_whiten, u_color (nu, nu)``, ``C^(-1/2)``
    and ``C^(1/2)``) start as the identity and are set by :meth:`fit`; ``fitted``
    records whether it was.
    """

    def __init__(self, nx: int, nu: int, periodic_states: tuple[int, ...] = (),
                 whiten: bool = False) -> None:
        super().__init__()
        self.nx = int(nx)
        self.periodic = tuple(int(i) for i in periodic_states)
        self.plain = tuple(i for i in range(self.nx) if i not in self.periodic)
        self.whiten = bool(whiten)
        n_features = self.nx + len(self.periodic)
        self.register_buffer("x_mean", torch.zeros(n_features))
        self.register_buffer("x_scale", torch.ones(n_features))
        self.register_buffer("u_mean", torch.zeros(nu))
        self.register_buffer("u_scale", torch.ones(nu))
        if self.whiten:
            self.register_buffer("u_whiten", torch.eye(nu))
            self.register_buffer("u_color", torch.eye(nu))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Unscaled features ``(..., n_features)`` of states ``(..., nx)``."""
        if not self.periodic:
            return x
        angles = x[..., list(self.periodic)]
        return torch.cat([x[..., list(self.plain)], torch.sin(angles), torch.cos(angles)], -1)

    @torch.no_grad()
    def fit(
        self,
        states: np.ndarray,
        controls: np.ndarray,
        floor: float = 1e-3,
        relative_floor: float = 0.0,
    ) -> None:
        """Fit feature / control means and standard deviations.

        Each scale is at least ``floor`` and at least ``relative_floor`` times the
        largest scale of its group (state features, controls): a coordinate the
        data hardly varies in (the quadcopter's altitude on a flat circle) is
        then not blown up into huge network inputs when a trial leaves it.
        Whitened controls floor the square roots of the covariance's eigenvalues
        the same way.

        Parameters
        ----------
        states : ndarray, shape (N, nx)
        controls : ndarray, shape (M, nu)
        """
        for prefix, data, width in (("x", states, self.nx), ("u", controls, self.u_mean.numel())):
            data = np.asarray(data, np.float64)
            if data.ndim != 2 or data.shape[1] != width or data.shape[0] == 0:
                raise ValueError(
                    f"Normalizer.fit: {prefix} data must have shape (N, {width}) with "
                    f"N >= 1; got {data.shape}"
                )
            if prefix == "x":
                data = self.features(torch.as_tensor(data)).numpy()
            getattr(self, f"{prefix}_mean").copy_(torch.as_tensor(data.mean(0)))
            getattr(self, f"{prefix}_scale").copy_(
                torch.as_tensor(_floored(data.std(0), floor, relative_floor)))
        if self.whiten:
            eigval, eigvec = np.linalg.eigh(np.atleast_2d(np.cov(np.asarray(controls, np.float64).T,
                                                                 bias=True)))
            root = _floored(np.sqrt(np.clip(eigval, 0.0, None)), floor, relative_floor)
            self.u_color.copy_(torch.as_tensor((eigvec * root) @ eigvec.T))
            self.u_whiten.copy_(torch.as_tensor((eigvec / root) @ eigvec.T))
        self.fitted.fill_(True)

    def state(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized features ``(..., n_features)`` of states ``(..., nx)``."""
        return (self.features(x) - self.x_mean) / self.x_scale

    def scaled(self, du: torch.Tensor) -> torch.Tensor:
        """Control differences ``(..., nu)`` in normalized units (no mean removed)."""
        return du @ self.u_whiten if self.whiten else du / self.u_scale

    def control(self, u: torch.Tensor) -> torch.Tensor:
        """Normalized controls, any shape ``(..., nu)``."""
        return self.scaled(u - self.u_mean)

    def uncontrol(self, z: torch.Tensor) -> torch.Tensor:
        """Physical controls from normalized ones, any shape ``(..., nu)``."""
        return (z @ self.u_color if self.whiten else z * self.u_scale) + self.u_mean


def _floored(scale: np.ndarray, floor: float, relative_floor: float) -> np.ndarray:
    """``scale`` raised to at least ``floor`` and ``relative_floor * scale.max()``."""
    return np.maximum(scale, max(floor, relative_floor * scale.max()))


class Policy(nn.Module):
    """Base class: a :class:`PolicySpec`, a :class:`PolicyConfig` and a :class:`Normalizer`.

    Subclasses set ``kind`` and implement ``forward``, ``examples`` and ``loss``.
    """

    kind: ClassVar[str] = ""
    batch_size: ClassVar[int] = 512
    """Default minibatch size (``TrainConfig.batch_size``): samples, episodes for a recurrent
    policy, or (PI-Net) states whose ``K`` rollouts each are rows."""

    @classmethod
    def task_defaults(cls, horizon: int) -> dict[str, Any]:
        """This policy's own defaults for a task whose expert plans ``horizon`` steps,
        ``{"SECTION.FIELD": value}`` (:func:`octoolbox_learn.config.task_defaults` adds them to
        what every policy derives from the task); none here."""
        return {}

    def __init__(self, spec: PolicySpec, config: PolicyConfig) -> None:
        super().__init__()
        self.spec = spec
        self.config = config
        self.normalizer = Normalizer(spec.n_inputs, spec.nu, spec.periodic_states,
                                     whiten=config.control_scaling == "whitened")

    @property
    def parameter_count(self) -> int:
        """Number of trainable weights and biases."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    # -- training interface ---------------------------------------------------------
    def examples(self, data: Any) -> dict[str, torch.Tensor]:
        """Training tensors from a :class:`octoolbox_learn.datasets.Dataset`, equal leading dims."""
        raise NotImplementedError

    def loss(
        self, batch: dict[str, torch.Tensor], step_weights: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Mean squared error in normalized control units over a minibatch of examples.

        ``step_weights (H,)``, mean 1, weigh each step of a sequence policy's horizon
        (None: the plain mean); reactive policies, which predict one control, refuse them
        (``ValueError``).
        """
        raise NotImplementedError

    def refuse_step_weights(self, step_weights: torch.Tensor | None) -> None:
        """``ValueError`` unless ``step_weights`` is None (for policies without a horizon)."""
        if step_weights is not None:
            raise ValueError(f"step weights apply to sequence policies; {self.config.name!r} "
                             f"predicts one control per step")

    def scaled_error(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """``pred - target`` in normalized units (:meth:`Normalizer.scaled`) squared,
        elementwise (controls on the last axis)."""
        return self.normalizer.scaled(pred - target).square()

    def initial_sequence(self, batch: int) -> torch.Tensor:
        """The first warm start ``(batch, H, nu)``: the fitted mean control, repeated."""
        mean = self.normalizer.u_mean
        return mean.expand(batch, self.spec.horizon, self.spec.nu).clone()

    # -- checkpoints ------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        """Everything needed to rebuild the policy, as tensors and plain types only."""
        return {
            "format": CHECKPOINT_FORMAT,
            "spec": dataclasses.asdict(self.spec),
            "config": dataclasses.asdict(self.config),
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.state_dict().items()},
        }
