"""The uniform plant interface: a symbolic model with named, bounded signals.

A :class:`Plant` is the continuous-time CasADi model ``xdot = f(x, u, p)``
with the physical parameters ``p`` as a symbolic input, plus the numbers
that make it usable: names and units of states and inputs, input bounds and
a frozen parameter record. ``discretize`` turns it into a
:class:`DiscreteModel` ``x_next = F(x, u, p)`` with exact Jacobians, horizon
rollouts in one call and batched C/numpy/torch callables lowered from the same
graph. ``with_params`` swaps the numeric parameter vector only: every CasADi
function built so far is shared between the nominal and the perturbed plant.

Array convention: time-major and batch-first, ``x (nx,)``, ``U (H, nu)``,
``X (H+1, nx)``, batches ``(B, nx)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from octoolbox.checks import as_matrix, as_vector, check_names
from octoolbox.model.integrators import discrete_step
from octoolbox.model.params import PlantParams, params_from_mapping

ParamsArg = PlantParams | Mapping[str, float] | Sequence[tuple[str, float]] | None
"""What ``Plant.from_expressions`` takes as ``params`` (see its docstring)."""



def wrap_angle(theta):
    """Angle(s) wrapped to ``[-pi, pi)`` [rad] (the error of a periodic state)."""
    return (np.asarray(theta, float) + np.pi) % (2 * np.pi) - np.pi

class Plant:
    """A continuous-time plant ``xdot = f(x, u, p)``.

    Parameters
    ----------
    f : casadi.Function
        Dynamics with inputs ``x (nx,)``, ``u (nu,)``, ``p (np,)`` and output
        ``xdot (nx,)``.
    params : PlantParams
        Nominal parameters; ``params.to_vector()`` must have ``np`` entries.
    state_names, input_names : sequence of str
        One label per state / input.
    state_units, input_units : sequence of str, optional
        SI unit of each state / input (``""`` when dimensionless).
    u_min, u_max : array_like, shape (nu,)
        Input bounds; ``-inf``/``inf`` for none.
    name : str
        Short identifier (used in file names and reports).
    periodic_states : sequence of int
        Indices of angle states that matter only modulo ``2 pi`` (the cart-pole's
        ``theta``); learned policies encode them as ``(sin, cos)``.
    state_bound : array_like, shape (nx,), optional
        The plant's domain: the largest ``|x_i|`` [state units] the model is
        meant for (``inf`` for no bound; default none). A simulation whose
        state leaves it, becomes non-finite or exceeds
        :data:`octoolbox.simulation.DIVERGENCE_LIMIT` is stopped and flagged
        ``diverged`` with the reason.
    """

    def __init__(
        self,
        f: ca.Function,
        params: PlantParams,
        *,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        state_units: Sequence[str] | None = None,
        input_units: Sequence[str] | None = None,
        u_min: Any = None,
        u_max: Any = None,
        name: str = "plant",
        periodic_states: Sequence[int] = (),
        state_bound: Any = None,
        _cache: dict | None = None,
    ) -> None:
        if not isinstance(f, ca.Function) or f.n_in() != 3 or f.n_out() != 1:
            raise TypeError("f must be a casadi.Function (x, u, p) -> xdot with 3 inputs, 1 output")
        if not isinstance(params, PlantParams):
            raise TypeError(f"params must be a PlantParams instance; got {type(params).__name__}")
        self.f = f
        self.nx = int(f.size1_in(0))
        self.nu = int(f.size1_in(1))
        self.np = int(f.size1_in(2))
        if f.size1_out(0) != self.nx:
            raise ValueError(f"f returns {f.size1_out(0)} derivatives for {self.nx} states")
        if params.to_vector().shape != (self.np,):
            raise ValueError(
                f"{type(params).__name__} gives {params.to_vector().size} values "
                f"({', '.join(params.vector_names()) or 'none'}) but f takes p with {self.np} "
                "entries; give one value per entry of p"
            )
        self.params = params
        self.name = name
        self.state_names = check_names(state_names, "state_names", self.nx, "x")
        self.input_names = check_names(input_names, "input_names", self.nu, "u")
        self.state_units = check_names(state_units or [""] * self.nx, "state_units", self.nx, "")
        self.input_units = check_names(input_units or [""] * self.nu, "input_units", self.nu, "")
        lo = np.full(self.nu, -np.inf) if u_min is None else np.asarray(u_min, float).reshape(-1)
        hi = np.full(self.nu, np.inf) if u_max is None else np.asarray(u_max, float).reshape(-1)
        if lo.shape != (self.nu,) or hi.shape != (self.nu,):
            raise ValueError(f"u_min and u_max must have shape ({self.nu},)")
        if np.any(lo > hi) or np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ValueError(f"input bounds must satisfy u_min <= u_max; got {lo} and {hi}")
        self.u_min, self.u_max = lo, hi
        periodic = tuple(int(i) for i in periodic_states)
        if any(i < 0 or i >= self.nx for i in periodic):
            raise ValueError(f"periodic_states must be indices in [0, {self.nx}); got {periodic}")
        self.periodic_states = periodic
        bound = np.full(self.nx, np.inf) if state_bound is None else state_bound
        try:
            bound = np.broadcast_to(np.asarray(bound, float), (self.nx,)).copy()
        except ValueError as exc:
            raise ValueError(
                f"state_bound must be a scalar or have shape ({self.nx},); got {state_bound!r}"
            ) from exc
        if np.any(np.isnan(bound)) or np.any(bound <= 0):
            raise ValueError(f"state_bound must be > 0 (inf for none); got {state_bound!r}")
        self.state_bound = bound
        # CasADi functions depend on p only symbolically, so perturbed copies share them.
        self._cache: dict = {} if _cache is None else _cache

    # ------------------------------------------------------------------ building
    @classmethod
    def from_expressions(
        cls,
        *,
        x: ca.SX | Sequence[ca.SX],
        u: ca.SX | Sequence[ca.SX],
        xdot: ca.SX | Sequence[Any],
        p: ca.SX | Sequence[ca.SX] | None = None,
        params: ParamsArg = None,
        param_names: Sequence[str] | None = None,
        positive: Sequence[str] = (),
        bounds: Mapping[str, tuple[float, float]] | None = None,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        state_units: Sequence[str] | None = None,
        input_units: Sequence[str] | None = None,
        u_min: Any = None,
        u_max: Any = None,
        name: str = "custom",
        periodic_states: Sequence[int] = (),
        state_bound: Any = None,
    ) -> Plant:
        """Build a plant from CasADi symbols ``x, u, p`` and the expression ``xdot``.

        Parameters
        ----------
        x, u, p : casadi.SX or MX column of symbols, or a list of scalar symbols
            State, input and parameter symbols (a list is stacked with
            ``vertcat``). Without ``p`` the plant has no parameters.
        xdot : casadi expression or list of scalar expressions
            ``nx`` time derivatives in terms of ``x, u, p`` only.
        params : PlantParams, dict or sequence of (name, value) pairs
            The nominal value of every entry of ``p``, one number each. How a
            value finds its entry depends on ``p``:

            * ``p`` built from named scalar symbols (``ca.vertcat(m, l)`` or
              ``[m, l]`` with ``m = ca.SX.sym("mass")``): by name. ``params``
              must give exactly the symbols' names (``{"l": 0.5, "m": 1.0}``
              and ``{"m": 1.0, "l": 0.5}`` are the same plant).
            * ``p`` one anonymous vector (``ca.SX.sym("p", 2)``, or its entries
              ``[p[0], p[1]]``): by an order you state, either
              ``param_names=["mass", "arm"]`` with a dict, or ``params`` as pairs
              ``[("mass", 1.0), ("arm", 0.5)]`` in the order of ``p``. A bare dict
              is refused (its order is not a statement about ``p``).
            * A :class:`PlantParams`: its fields in declaration order (a tuple
              field fills several entries); with named symbols the fields'
              ``vector_names()`` must be the symbols' names, in order.
        param_names : sequence of str, optional
            The parameter name of each entry of an anonymous vector ``p``, in
            order (see ``params``). With named symbols it may be left out; if
            given it must equal their names.
        positive : sequence of str
            Parameters (of a dict or pairs ``params``) that must be > 0, e.g.
            masses and lengths.
        bounds : dict, optional
            ``{name: (low, high)}`` closed ranges of parameters of a dict or pairs
            ``params``.
        state_bound : array_like, shape (nx,), optional
            The plant's domain (see :class:`Plant`).

        The remaining arguments are those of :class:`Plant`. ``positive`` and
        ``bounds`` are checked now and by every :meth:`with_params`.

        Raises
        ------
        TypeError
            ``x``, ``u`` or ``p`` is not a column of CasADi symbols (e.g. an
            expression such as ``2 * x``, or a numpy array), or ``xdot`` is not an
            expression.
        ValueError
            ``xdot`` has the wrong size or depends on a symbol that is not in
            ``x, u, p``; ``params`` misses a parameter or names one that ``p``
            (or ``param_names``) does not have, gives an anonymous ``p`` no
            order, or gives a value that is not one number (each message names
            the parameter and the allowed names); a parameter value is outside
            its declared range;
            ``positive``/``bounds`` are given with a ``PlantParams`` instance or
            name unknown parameters.
        """
        x = _symbols(x, "x")
        u = _symbols(u, "u", type(x))
        p = type(x).sym("p", 0) if p is None else _symbols(p, "p", type(x))
        params = _params_record(params, p, param_names, name, positive, bounds)
        f = _dynamics_function(name, x, u, p, xdot)
        return cls(
            f,
            params,
            state_names=state_names,
            input_names=input_names,
            state_units=state_units,
            input_units=input_units,
            u_min=u_min,
            u_max=u_max,
            name=name,
            periodic_states=periodic_states,
            state_bound=state_bound,
        )

    def with_params(self, **changes: Any) -> Plant:
        """A copy with some parameters changed (no CasADi rebuild).

        Raises
        ------
        ValueError
            An unknown name, or a value that the parameter record's checks reject
            (``positive``, ``nonnegative``, ``bounds``: for the built-in plants zero
            or negative masses and lengths; for a ``from_expressions`` plant what
            its ``positive`` and ``bounds`` declare). The message names the
            parameter, the value and the allowed range.
        """
        new = self.params.replace(**changes)
        return self._with_param_record(new)

    def _with_param_record(self, params: PlantParams) -> Plant:
        return type(self)(
            self.f,
            params,
            state_names=self.state_names,
            input_names=self.input_names,
            state_units=self.state_units,
            input_units=self.input_units,
            u_min=self.u_min,
            u_max=self.u_max,
            name=self.name,
            periodic_states=self.periodic_states,
            state_bound=self.state_bound,
            _cache=self._cache,
        )

    # ------------------------------------------------------------------ numbers
    @property
    def p(self) -> np.ndarray:
        """The numeric parameter vector ``(np,)``."""
        return self.params.to_vector()

    @property
    def state_labels(self) -> tuple[str, ...]:
        """``"name [unit]"`` per state, for plots and tables."""
        return tuple(_label(n, s) for n, s in zip(self.state_names, self.state_units, strict=True))

    @property
    def input_labels(self) -> tuple[str, ...]:
        """``"name [unit]"`` per input."""
        return tuple(_label(n, s) for n, s in zip(self.input_names, self.input_units, strict=True))

    def check_state(self, x: Any, name: str = "x") -> np.ndarray:
        """Validate a state: finite, shape ``(nx,)``."""
        return as_vector(x, name, self.nx)

    def check_input(self, u: Any, name: str = "u") -> np.ndarray:
        """Validate an input: finite, shape ``(nu,)``."""
        return as_vector(u, name, self.nu)

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """Clamp inputs (any leading batch/time shape, last axis ``nu``) to the bounds."""
        return np.clip(u, self.u_min, self.u_max)

    def dynamics(self, x: Any, u: Any) -> np.ndarray:
        """``xdot (nx,)`` at state ``x (nx,)`` and input ``u (nu,)`` with this plant's params."""
        x = self.check_state(x)
        u = self.check_input(u)
        return np.asarray(self.f(x, u, self.p)).reshape(self.nx)

    def jacobian_function(self) -> ca.Function:
        """``(x, u, p) -> (A (nx, nx), B (nx, nu))`` of the continuous dynamics, cached."""
        key = ("continuous_jacobian",)
        if key not in self._cache:
            self._cache[key] = jacobian_of(self.f, "A", "B")
        return self._cache[key]

    def discretize(self, dt: float, method: str = "rk4", substeps: int = 1) -> DiscreteModel:
        """The sampled model ``x_next = F(x, u, p)`` over ``dt`` [s] (cached per settings)."""
        key = ("discrete", float(dt), method, int(substeps))
        if key not in self._cache:
            self._cache[key] = discrete_step(self.f, dt, method, substeps)
        return DiscreteModel(self, self._cache[key], float(dt), method, int(substeps))

    def linearize(self, x: Any, u: Any, dt: float | None = None, method: str = "rk4"):
        """Linearize at ``(x, u)`` and return a ``control.StateSpace``.

        With ``dt=None`` the continuous model ``(A, B, I, 0)``; with ``dt`` the
        discrete model of the sampled map (RK4 by default), sampling time ``dt``.
        States are the outputs. Signal names carry over.
        """
        import control

        x = self.check_state(x)
        u = self.check_input(u)
        if dt is None:
            A, B = self.jacobian_function()(x, u, self.p)
            timebase: Any = 0
        else:
            A, B = self.discretize(dt, method).jacobians(x, u)
            timebase = float(dt)
        return control.ss(
            np.asarray(A),
            np.asarray(B),
            np.eye(self.nx),
            np.zeros((self.nx, self.nu)),
            timebase,
            states=list(self.state_names),
            inputs=list(self.input_names),
            outputs=list(self.state_names),
            name=f"{self.name}_lin",
        )

    def __repr__(self) -> str:
        kind = type(self).__name__
        return f"{kind}(name={self.name!r}, nx={self.nx}, nu={self.nu}, {self.params})"


class DiscreteModel:
    """A plant sampled at ``dt``: ``x_next = F(x, u, p)`` with exact derivatives.

    Built by :meth:`Plant.discretize`. Horizon-level CasADi functions (rollout,
    Jacobians along a trajectory) are built once and cached on the plant, so
    all perturbed copies share them.
    """

    def __init__(
        self, plant: Plant, F: ca.Function, dt: float, method: str, substeps: int
    ) -> None:
        self.plant = plant
        self.F = F
        self.dt = dt
        self.method = method
        self.substeps = substeps
        self.nx, self.nu, self.np = plant.nx, plant.nu, plant.np

    @property
    def p(self) -> np.ndarray:
        """Numeric parameter vector ``(np,)`` of the underlying plant."""
        return self.plant.p

    @property
    def u_min(self) -> np.ndarray:
        return self.plant.u_min

    @property
    def u_max(self) -> np.ndarray:
        return self.plant.u_max

    def with_params(self, **changes: Any) -> DiscreteModel:
        """The same discretization of the plant with changed parameters."""
        return self.plant.with_params(**changes).discretize(self.dt, self.method, self.substeps)

    def _cached(self, kind: str, *extra: Any, build) -> Any:
        key = ("dm", kind, self.dt, self.method, self.substeps, *extra)
        cache = self.plant._cache
        if key not in cache:
            cache[key] = build()
        return cache[key]

    def step(self, x: Any, u: Any) -> np.ndarray:
        """One step: ``x_next (nx,)`` from ``x (nx,)`` and ``u (nu,)``."""
        x = self.plant.check_state(x)
        u = self.plant.check_input(u)
        return np.asarray(self.F(x, u, self.p)).reshape(self.nx)

    def jacobian_function(self) -> ca.Function:
        """``(x, u, p) -> (x_next, A, B)``; ``A = dF/dx (nx, nx)``, ``B = dF/du (nx, nu)``."""
        return self._cached("jac", build=lambda: jacobian_of(self.F, "A", "B", keep_value=True))

    def jacobians(self, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``A (nx, nx)`` and ``B (nx, nu)`` of ``F`` at ``(x, u)``."""
        x = self.plant.check_state(x)
        u = self.plant.check_input(u)
        _, A, B = self.jacobian_function()(x, u, self.p)
        return np.asarray(A), np.asarray(B)

    def rollout_function(self, horizon: int) -> ca.Function:
        """``(x0 (nx,), U (nu, H), p) -> X (nx, H)`` by ``mapaccum``: states 1..H, one call."""
        return self._cached(
            "rollout", horizon, build=lambda: self.F.mapaccum("rollout", horizon, [0], [0])
        )

    def rollout(self, x0: Any, U: Any) -> np.ndarray:
        """Simulate the model: ``X (H+1, nx)`` from ``x0 (nx,)`` and ``U (H, nu)``."""
        x0 = self.plant.check_state(x0, "x0")
        U = np.asarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] != self.nu:
            raise ValueError(f"U must have shape (H, {self.nu}); got shape {U.shape}")
        as_matrix(U, "U", U.shape)
        X = np.asarray(self.rollout_function(U.shape[0])(x0, U.T, self.p)).T
        return np.vstack([x0, X])

    def horizon_jacobians(self, X: Any, U: Any) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians along a trajectory in one call.

        Parameters
        ----------
        X : array_like, shape (H, nx)
            States ``x_0 .. x_{H-1}``.
        U : array_like, shape (H, nu)

        Returns
        -------
        A : ndarray, shape (H, nx, nx)
        B : ndarray, shape (H, nx, nu)
        """
        X = np.asarray(X, float)
        U = np.asarray(U, float)
        H = U.shape[0]
        fn = self._cached("jac_map", H, build=lambda: self.jacobian_function().map(H))
        _, A, B = fn(X.T, U.T, self.p)
        A = np.asarray(A).reshape(self.nx, H, self.nx).transpose(1, 0, 2)
        B = np.asarray(B).reshape(self.nx, H, self.nu).transpose(1, 0, 2)
        return A, B

    def batch(self, backend: str = "auto"):
        """Batched ``F``: ``(B, nx), (B, nu), (B, np) or (np,) -> ((B, nx),)``.

        Lowered from the same CasADi graph (:func:`octoolbox.lowering.lower`):
        ``"auto"`` (default) is compiled SIMD C where a C compiler is found and
        numpy code otherwise (with a one-line notice); ``"c"``, ``"numpy"`` and
        ``"torch"`` choose one. The C and numpy backends take numpy arrays of
        float32 or float64, torch takes tensors (autograd, any device).
        """
        from octoolbox.lowering import lower

        return lower(self.F, backend)

    def __repr__(self) -> str:
        return (
            f"DiscreteModel({self.plant.name!r}, dt={self.dt}, method={self.method!r}, "
            f"substeps={self.substeps})"
        )


def jacobian_of(fn: ca.Function, name_x: str, name_u: str, keep_value: bool = False) -> ca.Function:
    """``(x, u, p) -> ([value,] d out/dx, d out/du)`` of a 3-input, 1-output SX function."""
    x = ca.SX.sym("x", fn.size1_in(0))
    u = ca.SX.sym("u", fn.size1_in(1))
    p = ca.SX.sym("p", fn.size1_in(2))
    out = fn(x, u, p)
    outs = [ca.jacobian(out, x), ca.jacobian(out, u)]
    names = [name_x, name_u]
    if keep_value:
        outs.insert(0, out)
        names.insert(0, fn.name_out(0))
    return ca.Function(f"{fn.name()}_jac", [x, u, p], outs, ["x", "u", "p"], names)


def _params_record(
    params: ParamsArg, p: Any, param_names: Sequence[str] | None, name: str,
    positive: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None,
) -> PlantParams:
    """``from_expressions``' parameter record for the symbols ``p`` (see its docstring)."""
    symbols = _symbol_names(p)
    if isinstance(params, PlantParams):
        if positive or bounds or param_names is not None:
            raise ValueError(
                "positive, bounds and param_names apply to a dict or pairs of params; a "
                "PlantParams subclass orders its values by its fields and declares its checks "
                "as the class attributes positive and bounds"
            )
        fields = list(params.vector_names())
        if symbols is not None and symbols != fields:
            raise ValueError(
                f"p's symbols are named {_listed(symbols)} but the {type(params).__name__} "
                f"fields give {_listed(fields)}; name the symbols after the fields, in the "
                f"same order, or make p one vector: ca.SX.sym('p', {len(fields)})"
            )
        return params
    values, order = _given_values(params)
    target = _parameter_order(symbols, param_names, order, values, p)
    missing = [n for n in target if n not in values]
    unknown = [n for n in values if n not in target]
    if missing or unknown:
        wrong = [f"has no value for {_listed(missing)}"] if missing else []
        wrong += [f"names {_listed(unknown)}, which are not parameters"] if unknown else []
        source = "the names of p's symbols" if symbols is not None else "param_names"
        raise ValueError(
            f"params {' and '.join(wrong)}; allowed ({source}): "
            f"{_listed(target) or '(none: the plant has no p)'}"
        )
    numbers = {n: _scalar(values[n], n) for n in target}
    return params_from_mapping(numbers, f"{name.title()}Params", positive=positive, bounds=bounds)


def _symbol_names(p: Any) -> list[str] | None:
    """The name of each entry of the symbol column ``p``, or ``None`` when ``p`` is one
    anonymous vector (all of ``ca.SX.sym(base, n)`` or ``ca.MX.sym(base, n)``, ``n >= 2``)."""
    if isinstance(p, ca.MX):
        names = []
        for q in p.primitives():
            k = q.numel()
            names += [q.name()] if k == 1 else [f"{q.name()}_{j}" for j in range(k)]
    else:
        names = [p[i].name() for i in range(p.numel())]
    n = len(names)
    base = names[0][:-2] if n >= 2 and names[0].endswith("_0") else None
    if base is not None and names == [f"{base}_{j}" for j in range(n)]:
        return None
    repeated = sorted({v for v in names if names.count(v) > 1})
    if repeated:
        raise ValueError(
            f"p has several symbols named {_listed(repeated)}; give each parameter a symbol "
            "of its own name"
        )
    return names


def _given_values(params: Any) -> tuple[dict[str, Any], list[str] | None]:
    """``params`` (None, a dict or (name, value) pairs) as ``{name: value}`` and the order
    the pairs give (``None`` for a dict)."""
    if params is None:
        return {}, None
    if isinstance(params, Mapping):
        pairs, order = list(params.items()), None
    elif isinstance(params, Sequence) and not isinstance(params, str):
        pairs = list(params)
        if not all(isinstance(q, Sequence) and not isinstance(q, str) and len(q) == 2
                   for q in pairs):
            raise TypeError(
                "params as a sequence must hold (name, value) pairs such as "
                f"[('mass', 1.0), ('arm', 0.5)]; got {params!r}"
            )
        order = [q[0] for q in pairs]
    else:
        raise TypeError(
            "params must be a PlantParams, a dict {name: value} or a sequence of (name, value) "
            f"pairs; got {type(params).__name__}"
        )
    keys = [q[0] for q in pairs]
    if not all(isinstance(k, str) for k in keys):
        raise TypeError(f"parameter names in params must be strings; got {keys!r}")
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise ValueError(f"params gives {_listed(repeated)} more than once")
    return dict(pairs), order


def _parameter_order(
    symbols: list[str] | None, param_names: Sequence[str] | None, order: list[str] | None,
    values: Mapping[str, Any], p: Any,
) -> list[str]:
    """The parameter name of each entry of ``p``: its symbols' names, else ``param_names``,
    else the order of the pairs; an anonymous ``p`` with a bare dict is refused."""
    n = p.numel()
    if param_names is not None:
        if isinstance(param_names, str) or not all(isinstance(v, str) for v in param_names):
            raise TypeError(
                f"param_names must be a list of strings, one per entry of p; got {param_names!r}"
            )
        param_names = list(param_names)
        if symbols is not None and param_names != symbols:
            raise ValueError(
                f"param_names {_listed(param_names)} differ from the names of p's symbols "
                f"{_listed(symbols)}; p's symbols already name its entries, so leave "
                "param_names out (or make them equal)"
            )
        if len(param_names) != n or len(set(param_names)) != n:
            raise ValueError(
                f"param_names must give {n} different names, one per entry of p; got "
                f"{_listed(param_names) or '(none)'}"
            )
        return param_names
    if symbols is not None:
        return symbols
    if order is not None:
        if len(order) != n:
            raise ValueError(
                f"params gives {len(order)} (name, value) pairs but p has {n} entries; give "
                "one pair per entry, in the order of p"
            )
        return order
    if not values:
        raise ValueError(
            f"p has {n} entries, so params must give their values, e.g. "
            f"params=[{', '.join(f'({chr(97 + j % 26)!r}, 1.0)' for j in range(n))}] as (name, "
            "value) pairs in the order of p"
        )
    keys = list(values)
    pairs = ", ".join(f"({k!r}, {values.get(k, 1.0)!r})" for k in keys)
    raise ValueError(
        f"p is one anonymous vector of {n} entries ({p[0]}, ...), so a dict of params does "
        "not say which value belongs to which entry (its order is not used). State the order: "
        f"param_names={keys!r} beside the dict, params=[{pairs}] as (name, value) pairs in "
        "the order of p, or build p from named symbols, "
        f"p = ca.vertcat(ca.SX.sym({keys[0]!r}), ...), to match the dict by name"
    )


def _scalar(value: Any, label: str) -> Any:
    """``value`` if it is one number; a sequence raises ``ValueError`` naming ``label``."""
    if np.ndim(value) != 0:
        raise ValueError(
            f"params[{label!r}] must be one number (one entry of p per parameter); got "
            f"{value!r} of shape {np.shape(value)}"
        )
    return value


def _listed(names: Sequence[str]) -> str:
    return ", ".join(repr(n) for n in names)


def _dynamics_function(name: str, x: ca.SX, u: ca.SX, p: ca.SX, xdot: Any) -> ca.Function:
    """``f(x, u, p) -> xdot`` as a CasADi Function, ``xdot`` checked (size, free symbols)."""
    xdot = _expression(xdot, type(x))
    if xdot.shape != (x.numel(), 1) and xdot.shape != (1, x.numel()):
        raise ValueError(f"xdot must have {x.numel()} entries like x; got shape {xdot.shape}")
    free = _free_symbols(xdot, [x, u, p])
    if free:
        raise ValueError(
            f"xdot depends on {', '.join(free)}, which are not in x, u or p; pass every "
            "symbol of the model as a state, an input or a parameter"
        )
    try:
        return ca.Function(name, [x, u, p], [ca.vec(xdot)], ["x", "u", "p"], ["xdot"])
    except RuntimeError as exc:
        detail = str(exc).strip().splitlines()[-1]
        raise ValueError(
            f"cannot build the plant {name!r} from x, u, p, xdot: {detail}"
        ) from None


def _symbols(value: Any, label: str, kind: type | None = None) -> Any:
    """``value`` as a CasADi column of purely symbolic entries (a list is stacked)."""
    if isinstance(value, (list, tuple)):
        if not all(isinstance(v, (ca.SX, ca.MX)) for v in value):
            kinds = sorted({type(v).__name__ for v in value})
            raise TypeError(
                f"{label} must be a CasADi symbol column or a list of CasADi symbols; got a "
                f"list of {', '.join(kinds)}"
            )
        value = ca.vertcat(*value) if value else ca.SX(0, 1)
    if not isinstance(value, (ca.SX, ca.MX)):
        raise TypeError(
            f"{label} must be a CasADi symbol column such as ca.SX.sym({label!r}, n); got "
            f"{type(value).__name__}"
        )
    if kind is not None and not isinstance(value, kind):
        raise TypeError(
            f"{label} is a casadi.{type(value).__name__} but x is a casadi.{kind.__name__}; "
            "use one symbol type for x, u and p"
        )
    if not value.is_column():
        raise TypeError(f"{label} must be a column (n, 1) of symbols; got shape {value.shape}")
    if value.numel() and not value.is_valid_input():
        raise TypeError(
            f"{label} must consist of plain symbols (ca.SX.sym), not expressions of them; "
            f"got {label} = {value}"
        )
    return value


def _expression(value: Any, kind: type) -> Any:
    """``xdot`` as a CasADi expression of ``kind`` (a list of scalars is stacked)."""
    if isinstance(value, (list, tuple)):
        try:
            value = ca.vertcat(*(kind(v) if isinstance(v, (int, float)) else v for v in value))
        except (NotImplementedError, TypeError, RuntimeError) as exc:
            raise TypeError(
                "xdot as a list must hold scalar CasADi expressions or numbers; got "
                f"{', '.join(sorted({type(v).__name__ for v in value}))}"
            ) from exc
    elif isinstance(value, np.ndarray) and value.dtype == object:
        return _expression(list(value.reshape(-1)), kind)
    if not isinstance(value, (ca.SX, ca.MX, ca.DM)):
        raise TypeError(
            f"xdot must be a CasADi expression or a list of them; got {type(value).__name__}"
        )
    return kind(value) if isinstance(value, ca.DM) else value


def _free_symbols(expr: Any, inputs: Sequence[Any]) -> list[str]:
    """Names of the symbols of ``expr`` that are in none of ``inputs``."""
    if not isinstance(expr, ca.SX):
        return []  # MX: CasADi itself names free variables
    known = {str(s) for inp in inputs for s in ca.symvar(inp)}
    return sorted({str(s) for s in ca.symvar(expr)} - known)


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name
