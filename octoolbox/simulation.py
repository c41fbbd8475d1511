"""Closed-loop simulation of plants under controllers, one trial or a batch.

The simulated ("true") plant may differ from the controller's model: pass a
perturbed plant, or per-trial parameter vectors to :func:`simulate_batch`.
Applied controls get additive Gaussian noise and are then clamped to the
plant's bounds. A trial whose state becomes non-finite, exceeds
``DIVERGENCE_LIMIT`` in magnitude or leaves the plant's domain
(``|x_i| <= plant.state_bound[i]``) is stopped and flagged ``diverged``, with
the reason in ``diverged_reason``; its remaining states are NaN, and the rest
of the batch goes on.

Controllers follow the protocol ``reset(seed=None)`` and ``__call__(x, t) -> u``
with ``x (nx,)``, absolute time ``t`` [s] and ``u (nu,)``. A batch controller
(a :class:`~octoolbox.controllers.base.BatchController`) maps
``X (B, nx), t (B,) -> U (B, nu)``. A
controller built on a sampled model has a ``dt`` attribute [s] (``MPC``,
``ILQG``, ``MPPI``, a discrete ``LQR``); simulating it at another ``dt``
raises ``ValueError`` naming both.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from octoolbox.checks import as_matrix, check_positive
from octoolbox.controllers.base import BatchController
from octoolbox.files import atomic_write
from octoolbox.model.plant import Plant

DIVERGENCE_LIMIT = 1e6


@runtime_checkable
class Controller(Protocol):
    """One control per call: ``u (nu,) = controller(x (nx,), t)``."""

    def reset(self, seed: int | None = None) -> None: ...

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One simulated episode.

    Attributes
    ----------
    times : ndarray, shape (T+1,)
        Absolute times [s].
    states : ndarray, shape (T+1, nx)
    inputs : ndarray, shape (T, nu)
        Controls as applied to the plant (after noise and clamping).
    solve_time : ndarray, shape (T,)
        Wall time of each controller call [s].
    diverged : bool
        The state became non-finite, exceeded the divergence limit or left the
        plant's domain (``plant.state_bound``), or the controller returned a
        non-finite input.
    diverged_reason : str
        Why the run was stopped (which signal, its value, the bound, the time);
        ``""`` when it was not.
    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    solve_time: np.ndarray
    diverged: bool = False
    diverged_reason: str = ""

    def __post_init__(self) -> None:
        T = self.inputs.shape[0]
        if self.times.shape != (T + 1,) or self.states.shape[0] != T + 1:
            raise ValueError(
                f"inconsistent trajectory: times {self.times.shape}, states {self.states.shape},"
                f" inputs {self.inputs.shape}"
            )
        if self.solve_time.shape != (T,):
            raise ValueError(f"solve_time must have shape ({T},); got {self.solve_time.shape}")

    @property
    def steps(self) -> int:
        return int(self.inputs.shape[0])

    def save(self, path: str | os.PathLike) -> Path:
        """Write the arrays to ``path`` (``.npz``) atomically; returns the path."""
        return save_npz(path, **dataclasses.asdict(self))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Trajectory:
        """Read a trajectory saved by :meth:`save`."""
        data = load_npz(path, _REQUIRED, optional=("diverged_reason",))
        data["diverged"] = bool(data["diverged"])
        if "diverged_reason" in data:
            data["diverged_reason"] = str(data["diverged_reason"])
        return cls(**data)


@dataclasses.dataclass(frozen=True)
class TrajectoryBatch:
    """``B`` episodes of equal length: arrays with a leading batch axis.

    ``times (B, T+1)``, ``states (B, T+1, nx)``, ``inputs (B, T, nu)``,
    ``solve_time (B, T)`` (a batch controller's step time is shared by its
    trials), ``diverged (B,)``, ``diverged_reason (B,)`` (str, ``""`` when
    not diverged).
    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    solve_time: np.ndarray
    diverged: np.ndarray
    diverged_reason: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.diverged_reason is None:
            object.__setattr__(self, "diverged_reason", np.full(len(self), "", dtype=str))

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def __getitem__(self, i: int) -> Trajectory:
        return Trajectory(
            self.times[i], self.states[i], self.inputs[i], self.solve_time[i],
            bool(self.diverged[i]), str(self.diverged_reason[i]),
        )

    def save(self, path: str | os.PathLike) -> Path:
        """Write the arrays to ``path`` (``.npz``) atomically."""
        return save_npz(path, **dataclasses.asdict(self))

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrajectoryBatch:
        return cls(**load_npz(path, _REQUIRED, optional=("diverged_reason",)))


_REQUIRED = ("times", "states", "inputs", "solve_time", "diverged")


def save_npz(path: str | os.PathLike, **arrays: Any) -> Path:
    """``numpy.savez`` to a temporary file, then rename: never a half-written file."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz")
    return atomic_write(path, lambda tmp: np.savez(tmp, **{k: np.asarray(v)
                                                         for k, v in arrays.items()}),
                        suffix=".tmp.npz")


def load_npz(
    path: str | os.PathLike, keys: Sequence[str], optional: Sequence[str] = ()
) -> dict[str, np.ndarray]:
    """Load ``keys`` (and those of ``optional`` that are present) from an ``.npz`` file,
    with clear errors for missing files or keys."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"trajectory file {str(path)!r} does not exist")
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in keys if k not in data.files]
        if missing:
            raise ValueError(f"{str(path)!r} is not a trajectory file: missing {missing}")
        return {k: data[k] for k in (*keys, *optional) if k in data.files}


def _noise_std(noise_std: Any, plant: Plant) -> np.ndarray:
    """The control-noise std ``(nu,)`` [input units] from a scalar or one value per input."""
    nu = plant.nu
    try:
        std = np.asarray(noise_std, float)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"noise_std must be a number or {nu} numbers (one per input); got {noise_std!r}"
        ) from exc
    if std.ndim > 1 or (std.ndim == 1 and std.shape != (nu,)):
        raise ValueError(
            f"noise_std must be a scalar or have {nu} entries, one per input of the plant "
            f"{plant.name!r} (nu = {nu}: {', '.join(plant.input_names)}); got shape "
            f"{std.shape}: {noise_std!r}"
        )
    std = np.broadcast_to(std, (nu,)).copy()
    if np.any(~np.isfinite(std)) or np.any(std < 0):
        raise ValueError(f"noise_std must be >= 0 (scalar or ({nu},)); got {noise_std!r}")
    return std


def _check_plant(plant: Any) -> Plant:
    """``plant`` if it is one :class:`Plant`; a list of plants or a sampled model is refused
    with the way to say what was meant."""
    if isinstance(plant, Plant):
        return plant
    if isinstance(plant, (list, tuple)) and plant and all(isinstance(q, Plant) for q in plant):
        raise TypeError(
            f"plant must be one Plant, the true plant of every trial; got a {type(plant).__name__}"
            f" of {len(plant)} plants. For several parameter sets of one model pass "
            "simulate_batch(plants[0], ..., params=np.stack([q.p for q in plants])): params "
            "has shape (B, np), one parameter vector per trial"
        )
    hint = "; pass its .plant" if hasattr(plant, "plant") and hasattr(plant, "F") else ""
    raise TypeError(f"plant must be a Plant; got {type(plant).__name__}{hint}")


def _check_controller_call(controller: Any, label: str = "controller",
                          call: str = "controller(x, t)") -> None:
    """Raise ``TypeError`` if ``controller`` cannot be called as ``call`` (two arguments).

    Controllers are called as ``controller(x (nx,), t)``, ``t`` the absolute time [s]
    (a batch controller as ``controller(X (B, nx), t (B,))``). A callable whose signature
    cannot be read (some builtins) is accepted.
    """
    if not callable(controller):
        raise TypeError(
            f"{label} must be callable as {call}, x the state and t the time [s]; got "
            f"{type(controller).__name__}"
        )
    try:
        signature = inspect.signature(controller)
    except (TypeError, ValueError):
        return
    try:
        signature.bind(np.zeros(1), 0.0)
    except TypeError as exc:
        title = getattr(controller, "__name__", type(controller).__name__)
        raise TypeError(
            f"{label} is called as {call}, x the state and t the time [s], but {title}"
            f"{signature} does not take these two arguments ({exc}); a controller that does "
            "not use the time still takes it, e.g. lambda x, t: -K @ x"
        ) from None


def _as_control(u: Any, nu: int, label: str) -> np.ndarray:
    """A controller's return value as a float vector ``(nu,)``; another shape is refused."""
    given = np.asarray(u, float)
    if given.size != nu:
        raise ValueError(f"{label} returned shape {given.shape}; expected ({nu},)")
    return given.reshape(nu)


def _check_steps(steps: Any) -> int:
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps!r}")
    return int(steps)


def _diverged(x: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """Rows of ``x (B, nx)`` that are non-finite, beyond the divergence limit or outside
    the domain ``|x_i| <= bound[i]``."""
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(x) & (np.abs(x) < DIVERGENCE_LIMIT) & (np.abs(x) <= bound)
        return ~np.all(inside, axis=-1)


def divergence_reason(plant: Plant, x: np.ndarray, t: float) -> str:
    """Why the state ``x (nx,)`` reached at time ``t`` [s] stops a run (``""`` if it does not)."""
    with np.errstate(invalid="ignore"):
        for i, v in enumerate(np.asarray(x, float)):
            name, unit = plant.state_names[i], plant.state_units[i]
            unit = f" {unit}" if unit else ""
            if not np.isfinite(v):
                return f"state {name} became {v} at t = {t:.3f} s"
            if abs(v) >= DIVERGENCE_LIMIT:
                return (f"state {name} = {v:.4g}{unit} exceeded the divergence limit "
                        f"{DIVERGENCE_LIMIT:g} at t = {t:.3f} s")
            if abs(v) > plant.state_bound[i]:
                return (f"state {name} = {v:.4g}{unit} left the plant's domain "
                        f"|{name}| <= {plant.state_bound[i]:g}{unit} at t = {t:.3f} s")
    return ""


def _input_reason(u: np.ndarray, t: float) -> str:
    return f"the controller returned a non-finite input u = {u} at t = {t:.3f} s"


def check_controller_dt(controller: Any, dt: float) -> None:
    """Raise ``ValueError`` if ``controller`` was built for a sampling interval other than ``dt``.

    A controller states its interval [s] as ``controller.dt`` (``None`` or absent:
    any interval, e.g. a continuous-time LQR). Relative tolerance 1e-9.
    """
    built = getattr(controller, "dt", None)
    if built is None:
        return
    if not np.isclose(float(built), dt, rtol=1e-9, atol=0.0):
        raise ValueError(
            f"the controller was built for dt = {float(built):g} s but is simulated at "
            f"dt = {dt:g} s; build it on plant.discretize({dt:g}) (or simulate at "
            f"dt = {float(built):g})"
        )


def simulate(
    plant: Plant,
    controller: Controller,
    x0: Any,
    steps: int,
    dt: float,
    *,
    noise_std: Any = 0.0,
    rng: np.random.Generator | int | None = None,
    t0: float = 0.0,
    method: str = "rk4",
    substeps: int = 1,
) -> Trajectory:
    """Simulate ``plant`` in closed loop with ``controller`` for ``steps`` steps.

    Parameters
    ----------
    plant : Plant
        The true plant (may be perturbed relative to the controller's model).
    controller : Controller
        Called as ``controller(x (nx,), t) -> u (nu,)``, ``t`` the absolute time [s]
        (also when it ignores ``t``); ``reset`` is not called here.
    x0 : array_like, shape (nx,)
    steps : int
    dt : float
        Sampling interval [s]; the plant is integrated with ``method`` at ``dt``.
    noise_std : float or array_like (nu,)
        Standard deviation of the additive control noise [input units]. The
        plant is driven by ``clip(u + noise, u_min, u_max)``, which is also what
        ``Trajectory.inputs`` records.
    rng : Generator or int, optional
        Source of the control noise.
    t0 : float
        Time of the first step [s] (passed to the controller as ``t0 + k dt``).

    Returns
    -------
    Trajectory

    Raises
    ------
    TypeError
        ``plant`` is not one :class:`Plant`, or ``controller`` cannot be called
        as ``controller(x, t)``.
    ValueError
        A bad ``x0``, ``steps``, ``dt`` or ``noise_std`` (a length other than
        ``nu``), a controller built for another ``dt``, or a control of a shape
        other than ``(nu,)``; each message names the argument.
    """
    plant = _check_plant(plant)
    x0 = plant.check_state(x0, "x0")
    steps = _check_steps(steps)
    dt = check_positive(dt, "dt")
    _check_controller_call(controller)
    check_controller_dt(controller, dt)
    std = _noise_std(noise_std, plant)
    rng = np.random.default_rng(rng)
    F = plant.discretize(dt, method, substeps).F
    p = plant.p
    X = np.full((steps + 1, plant.nx), np.nan)
    U = np.full((steps, plant.nu), np.nan)
    solve = np.zeros(steps)
    times = t0 + dt * np.arange(steps + 1)
    X[0] = x0
    reason = ""
    for k in range(steps):
        start = time.perf_counter()
        u = controller(X[k].copy(), float(times[k]))
        solve[k] = time.perf_counter() - start
        u = _as_control(u, plant.nu, "controller")
        if std.any():
            u = u + std * rng.standard_normal(plant.nu)
        U[k] = plant.clip_input(u)
        x_next = np.asarray(F(X[k], U[k], p)).reshape(-1)
        if not np.isfinite(u).all():
            reason = _input_reason(u, float(times[k]))
        elif _diverged(x_next[None], plant.state_bound)[0]:
            reason = divergence_reason(plant, x_next, float(times[k + 1]))
        if reason:
            solve[k + 1 :] = np.nan
            break
        X[k + 1] = x_next
    return Trajectory(times, X, U, solve, bool(reason), reason)


def simulate_batch(
    plant: Plant,
    controller: Any,
    x0: Any,
    steps: int,
    dt: float,
    *,
    params: Any = None,
    t0: Any = 0.0,
    noise_std: Any = 0.0,
    seeds: Sequence[int] | None = None,
    method: str = "rk4",
    substeps: int = 1,
    progress: Callable[[int], Any] | None = None,
) -> TrajectoryBatch:
    """Simulate ``B`` trials at once.

    Parameters
    ----------
    plant : Plant
        One plant, the true model of every trial; its parameters apply unless
        ``params`` is given. Several parameter sets of one model are rows of
        ``params`` (``np.stack([q.p for q in plants])``), not a list of plants.
    controller : batch controller or sequence of B controllers
        A :class:`~octoolbox.controllers.base.BatchController` maps ``X (B, nx), t (B,)`` to
        ``U (B, nu)`` in one call; otherwise one controller per trial, each
        called as ``controller[i](x (nx,), t)``. Controls are noised and
        clamped to the plant's bounds as in :func:`simulate`.
    x0 : array_like, shape (B, nx)
    params : array_like, shape (B, np) or (np,), optional
        Per-trial parameter vectors of the true plant.
    t0 : float or array_like (B,)
        Per-trial start times [s].
    noise_std : float or array_like (nu,)
    seeds : sequence of B ints, optional
        Per-trial seeds of the control noise: trial ``i`` draws the same noise
        as ``simulate(..., rng=seeds[i])``.
    progress : callable, optional
        Called with 1 after every step (e.g. ``tqdm.update``).

    Returns
    -------
    TrajectoryBatch

    Raises
    ------
    TypeError
        ``plant`` is not one :class:`Plant` (a list of plants names ``params``
        instead), or a controller is not callable as ``(x, t)``.
    ValueError
        Shapes of ``x0``, ``params``, ``t0``, ``noise_std``, ``seeds`` or of
        the controls that do not fit ``B`` trials of this plant.
    """
    plant = _check_plant(plant)
    X0, P, T0, std, rngs = _batch_inputs(plant, x0, params, t0, noise_std, seeds)
    B = X0.shape[0]
    steps = _check_steps(steps)
    dt = check_positive(dt, "dt")
    controllers = _batch_controllers(controller, B, dt)
    step = plant.discretize(dt, method, substeps).batch("auto")

    X = np.full((B, steps + 1, plant.nx), np.nan)
    U = np.full((B, steps, plant.nu), np.nan)
    solve = np.full((B, steps), np.nan)
    times = T0[:, None] + dt * np.arange(steps + 1)[None, :]
    X[:, 0] = X0
    alive = np.ones(B, bool)
    reasons = np.full(B, "", dtype=object)
    for k in range(steps):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        xk = X[idx, k]
        uk = _batch_controls(controller, controllers, X, k, alive, times[:, k], solve, plant.nu)
        if std.any():
            uk = uk + std * np.stack([rngs[i].standard_normal(plant.nu) for i in idx])
        bad_u = ~np.all(np.isfinite(uk), axis=1)
        raw_u = uk
        uk = plant.clip_input(np.where(bad_u[:, None], 0.0, uk))
        U[idx, k] = uk
        (x_next,) = step(xk, uk, P[idx])
        x_next = np.asarray(x_next)
        bad = _diverged(x_next, plant.state_bound) | bad_u
        X[idx[~bad], k + 1] = x_next[~bad]
        alive[idx[bad]] = False
        for j in np.flatnonzero(bad):
            i = idx[j]
            reasons[i] = (_input_reason(raw_u[j], float(times[i, k])) if bad_u[j] else
                          divergence_reason(plant, x_next[j], float(times[i, k + 1])))
        if progress is not None:
            progress(1)
    return TrajectoryBatch(times, X, U, solve, ~alive, reasons.astype(str))


def _batch_inputs(
    plant: Plant, x0: Any, params: Any, t0: Any, noise_std: Any, seeds: Sequence[int] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[np.random.Generator]]:
    """``simulate_batch``'s checked ``X0 (B, nx)``, ``P (B, np)``, ``T0 (B,)``, noise std
    ``(nu,)`` and one noise generator per trial."""
    X0 = np.asarray(x0, float)
    if X0.ndim != 2 or X0.shape[1] != plant.nx:
        raise ValueError(f"x0 must have shape (B, {plant.nx}); got shape {X0.shape}")
    as_matrix(X0, "x0", X0.shape)
    B = X0.shape[0]
    std = _noise_std(noise_std, plant)
    P = plant.p if params is None else np.asarray(params, float)
    P = np.broadcast_to(P, (B, plant.np)) if P.ndim == 1 else P
    as_matrix(P, "params", (B, plant.np))
    T0 = np.broadcast_to(np.asarray(t0, float), (B,))
    seeds = list(range(B)) if seeds is None else list(seeds)
    if len(seeds) != B:
        raise ValueError(f"seeds must have {B} entries; got {len(seeds)}")
    return X0, P, T0, std, [np.random.default_rng(s) for s in seeds]


def _batch_controllers(controller: Any, B: int, dt: float) -> list[Any] | None:
    """The ``B`` per-trial controllers (``None`` for a batch controller), each checked:
    callable as ``(x, t)`` (a batch controller as ``(X, t)``), built for ``dt``."""
    if isinstance(controller, BatchController):
        _check_controller_call(controller, call="controller(X, t) with X (B, nx), t (B,)")
        check_controller_dt(controller, dt)
        return None
    if callable(controller) or not hasattr(controller, "__iter__"):
        raise TypeError(
            f"controller must be a batch controller (a BatchController, called as "
            f"controller(X, t) with X (B, nx), t (B,)) or a sequence of {B} controllers, one "
            f"per trial; got one "
            f"{type(controller).__name__}: pass [make() for _ in range({B})] (or [controller] * "
            f"{B} if it keeps no state between calls)"
        )
    controllers = list(controller)
    if len(controllers) != B:
        raise ValueError(f"need {B} controllers (one per trial); got {len(controllers)}")
    for i, c in enumerate(controllers):
        _check_controller_call(c, f"controller[{i}]", f"controller[{i}](x, t)")
        check_controller_dt(c, dt)
    return controllers


def _batch_controls(
    controller: Any, controllers: list[Any] | None, X: np.ndarray, k: int, alive: np.ndarray,
    t: np.ndarray, solve: np.ndarray, nu: int,
) -> np.ndarray:
    """Controls ``(alive trials, nu)`` for the states ``X[:, k]`` at times ``t (B,)`` [s];
    the wall time of each solve goes into ``solve[:, k]``."""
    idx = np.flatnonzero(alive)
    B = X.shape[0]
    start = time.perf_counter()
    if controllers is None:
        # The batch controller always sees all B trials (its experts stay aligned);
        # finished trials get their last finite state.
        full = X[:, k].copy()
        dead = ~alive
        if dead.any():
            last = _last_finite(X, k)
            full[dead] = last[dead]
        u_all = np.asarray(controller(full, t), float)
        solve[idx, k] = time.perf_counter() - start
        squeezed = np.squeeze(u_all)  # (B, nu) up to singleton axes, or flat trial-major
        if u_all.size == B * nu and (squeezed.ndim <= 1 or squeezed.shape == (B, nu)):
            u_all = u_all.reshape(B, nu)
        else:
            raise ValueError(f"the batch controller returned shape {u_all.shape}; expected "
                             f"({B}, {nu})")
        return u_all[idx]
    uk = np.empty((idx.size, nu))
    for j, i in enumerate(idx):
        t_start = time.perf_counter()
        u = controllers[i](X[i, k].copy(), float(t[i]))
        solve[i, k] = time.perf_counter() - t_start
        uk[j] = _as_control(u, nu, f"controller[{i}]")
    return uk


def _last_finite(X: np.ndarray, k: int) -> np.ndarray:
    """For each trial, its last finite state at or before step ``k`` (``X (B, T+1, nx)``)."""
    finite = np.all(np.isfinite(X[:, : k + 1]), axis=2)
    last = np.maximum(finite.shape[1] - 1 - np.argmax(finite[:, ::-1], axis=1), 0)
    return X[np.arange(X.shape[0]), last]
