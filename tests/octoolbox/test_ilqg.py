"""iLQG against independent truths: the Riccati solution, brute-force QPs, determinism."""

from __future__ import annotations

import itertools

import casadi as ca
import control
import numpy as np
import pytest

from octoolbox.controllers.base import MPC, PlanStatus
from octoolbox.controllers.boxqp import Box, box_qp
from octoolbox.controllers.ilqg import ILQG, ILQGConfig
from octoolbox.lowering.compile import find_compiler
from octoolbox.model.costs import Cost, QuadraticCost
from octoolbox.model.plant import Plant
from octoolbox.protocol.tasks import make_task
from octoolbox.simulation import simulate

EXACT = dict(max_iterations=1, regularization_init=0.0, compile="none")


def linear_plant(A, B, u_min=None, u_max=None) -> Plant:
    """``xdot = A x + B u`` as a CasADi plant."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    x = ca.SX.sym("x", A.shape[0])
    u = ca.SX.sym("u", B.shape[1])
    return Plant.from_expressions(
        x=x, u=u, xdot=ca.DM(A) @ x + ca.DM(B) @ u, u_min=u_min, u_max=u_max, name="linear"
    )


def random_system(seed: int, nx: int, nu: int):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nx, nx))
    B = rng.normal(size=(nx, nu))
    Q = np.diag(rng.uniform(0.5, 2.0, nx))
    R = np.diag(rng.uniform(0.1, 1.0, nu))
    return A, B, Q, R, rng.normal(size=nx)


def brute_force_box_qp(Hq, g, lo, hi):
    """Exact minimizer of ``g'z + z'Hz/2`` on a box by enumerating the active sets."""
    n = g.size
    best, best_value = None, np.inf
    for assign in itertools.product((0, 1, 2), repeat=n):
        assign = np.array(assign)
        z = np.zeros(n)
        if np.any(~np.isfinite(np.where(assign == 1, lo, 0))) or np.any(
            ~np.isfinite(np.where(assign == 2, hi, 0))
        ):
            continue
        z[assign == 1] = lo[assign == 1]
        z[assign == 2] = hi[assign == 2]
        free, fixed = assign == 0, assign != 0
        if free.any():
            rhs = g[free] + Hq[np.ix_(free, fixed)] @ z[fixed]
            z[free] = np.linalg.solve(Hq[np.ix_(free, free)], -rhs)
        if np.all(z >= lo - 1e-12) and np.all(z <= hi + 1e-12):
            value = g @ z + 0.5 * z @ Hq @ z
            if value < best_value:
                best, best_value = z, value
    return best


def condensed_qp(Ad, Bd, Q, R, Qf, x0, H):
    """Hessian and gradient of the horizon cost in the stacked controls ``U (H nu,)``."""
    nx, nu = Bd.shape
    Sx = np.zeros(((H + 1) * nx, nx))
    Su = np.zeros(((H + 1) * nx, H * nu))
    Sx[:nx] = np.eye(nx)
    for k in range(H):
        Sx[(k + 1) * nx : (k + 2) * nx] = Ad @ Sx[k * nx : (k + 1) * nx]
        Su[(k + 1) * nx : (k + 2) * nx] = Ad @ Su[k * nx : (k + 1) * nx]
        Su[(k + 1) * nx : (k + 2) * nx, k * nu : (k + 1) * nu] = Bd
    Qbar = np.kron(np.eye(H + 1), Q)
    Qbar[-nx:, -nx:] = Qf
    Hq = Su.T @ Qbar @ Su + np.kron(np.eye(H), R)
    g = Su.T @ Qbar @ Sx @ x0
    return Hq, g


@pytest.mark.parametrize("seed,nx,nu", [(0, 2, 1), (1, 3, 1), (2, 4, 2), (3, 5, 3)])
def test_first_control_equals_dlqr(seed, nx, nu):
    A, B, Q, R, x0 = random_system(seed, nx, nu)
    model = linear_plant(A, B).discretize(0.1)
    Ad, Bd = model.jacobians(np.zeros(nx), np.zeros(nu))
    K, P, _ = control.dlqr(Ad, Bd, Q, R)
    planner = ILQG(model, QuadraticCost(Q, R, Qf=P), 12, ILQGConfig(**EXACT))
    plan = planner.plan(x0)
    np.testing.assert_allclose(plan.inputs[0], -K @ x0, rtol=0, atol=1e-8)
    # with the DARE terminal cost the optimal policy is stationary along the whole horizon
    np.testing.assert_allclose(plan.inputs, -plan.states[:-1] @ K.T, rtol=0, atol=1e-8)
    np.testing.assert_allclose(plan.gains, np.broadcast_to(-K, plan.gains.shape), atol=1e-8)
    assert plan.iterations == 1 and np.isfinite(plan.cost)


@pytest.mark.parametrize("seed,nx,nu", [(4, 3, 1), (5, 4, 2)])
def test_cross_weighted_cost_gives_dlqr_with_its_cross_term(seed, nx, nu):
    """``l = (x'Qx + u'Ru + 2 x'N u) / 2``: python-control's ``dlqr(A, B, Q, R, N)`` gain,
    so iLQG's ``Q_ux`` must carry ``l_ux = N'``."""
    A, B, Q, R, x0 = random_system(seed, nx, nu)
    N = 0.1 * np.random.default_rng(seed + 100).normal(size=(nx, nu))
    assert np.linalg.eigvalsh(np.block([[Q, N], [N.T, R]])).min() > 0
    model = linear_plant(A, B).discretize(0.1)
    Ad, Bd = model.jacobians(np.zeros(nx), np.zeros(nu))
    K, P, _ = control.dlqr(Ad, Bd, Q, R, N)
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    cost = Cost.from_expressions(
        x=x, u=u, terminal=0.5 * ca.bilin(ca.DM(P), x, x),
        running=0.5 * ca.bilin(ca.DM(Q), x, x) + 0.5 * ca.bilin(ca.DM(R), u, u)
        + ca.dot(x, ca.DM(N) @ u),
    )
    plan = ILQG(model, cost, 12, ILQGConfig(**EXACT)).plan(x0)
    np.testing.assert_allclose(plan.inputs[0], -K @ x0, rtol=0, atol=1e-8)
    np.testing.assert_allclose(plan.gains, np.broadcast_to(-K, plan.gains.shape), atol=1e-8)


def test_line_search_ratio_uses_the_quadratic_term_of_the_expected_reduction():
    """On a quadratic problem the Newton step's actual reduction is exactly the expected
    ``-(a dV1 + a^2 dV2)`` for every ``a`` (ratio 1), so ``acceptance_ratio = (0.9, 1.1)``
    accepts the full step, which is the optimum (the dlqr control). Without the ``a^2``
    term the ratio would be ``1 - a / 2`` (``dV2 = -dV1 / 2``), rejecting a = 1, 0.5 and
    0.25 and taking an eighth of the step."""
    A, B, Q, R, x0 = random_system(1, 3, 1)
    model = linear_plant(A, B).discretize(0.1)
    K, P, _ = control.dlqr(*model.jacobians(np.zeros(3), np.zeros(1)), Q, R)
    config = ILQGConfig(**EXACT, acceptance_ratio=(0.9, 1.1))
    U0 = np.full((12, 1), 0.7)
    plan = ILQG(model, QuadraticCost(Q, R, Qf=P), 12, config).plan(x0, U0)
    assert plan.success
    np.testing.assert_allclose(plan.inputs[0], -K @ x0, rtol=0, atol=1e-8)


@pytest.mark.parametrize("method", ["enumerate", "newton"])
@pytest.mark.parametrize("seed", range(12))
def test_box_qp_matches_enumeration(seed, method):
    rng = np.random.default_rng(seed)
    n = 4
    M = rng.normal(size=(n, n))
    Hq = M @ M.T + 0.1 * np.eye(n)
    g = rng.normal(scale=3.0, size=n)
    lo = -rng.uniform(0.0, 1.0, n)
    hi = rng.uniform(0.0, 1.0, n)
    lo[0] = -np.inf  # one side open
    Hs, gs, los, his = (ca.SX.sym(s, *shape) for s, shape in
                        (("H", (n, n)), ("g", (n,)), ("lo", (n,)), ("hi", (n,))))
    box = Box(los, his, (False, True, True, True), (True,) * n)
    z, free, _ = box_qp(Hs, gs, box, method, iterations=6)
    fn = ca.Function("qp", [Hs, gs, los, his], [z, free])
    z_num, free_num = (np.asarray(v).ravel() for v in fn(Hq, g, np.nan_to_num(lo), hi))
    expected = brute_force_box_qp(Hq, g, lo, hi)
    np.testing.assert_allclose(z_num, expected, atol=1e-10)
    assert np.all(z_num >= lo) and np.all(z_num <= hi)
    on_bound = (z_num == lo) | (z_num == hi)
    assert np.all(free_num[~on_bound] == 1)


@pytest.mark.parametrize("nu,H", [(1, 6), (2, 4)])
def test_constrained_plan_matches_brute_force_qp(nu, H):
    nx = 2
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.3]])[:, :nu]
    Q, R, x0 = np.diag([1.0, 0.1]), 0.01 * np.eye(nu), np.array([3.0, -1.0])
    u_max = np.array([0.8, 0.5])[:nu]
    model = linear_plant(A, B, -u_max, u_max).discretize(0.2)
    Ad, Bd = model.jacobians(np.zeros(nx), np.zeros(nu))
    Qf = 5 * Q
    Hq, g = condensed_qp(Ad, Bd, Q, R, Qf, x0, H)
    unconstrained = np.linalg.solve(Hq, -g)
    box = np.tile(u_max, H)
    assert np.any(np.abs(unconstrained) > box)  # the bounds matter
    expected = brute_force_box_qp(Hq, g, -box, box).reshape(H, nu)
    config = ILQGConfig(max_iterations=100, tolerance=0.0, compile="none")
    plan = ILQG(model, QuadraticCost(Q, R, Qf=Qf), H, config).plan(x0)
    assert np.all(np.abs(plan.inputs) <= u_max)
    np.testing.assert_allclose(plan.inputs, expected, atol=1e-8)


def test_quad_bounds_hold_when_the_optimum_is_outside():
    task = make_task("quad", "circle")
    H = 10
    planner = ILQG(task.model(), task.cost, H, ILQGConfig(max_iterations=5, compile="none"))
    ref = task.reference(0.0, H)
    ref[:, 2] += 20.0  # far above: wants full thrust
    x0 = task.nominal_x0.copy()
    x0[3] = 0.3  # rolled: wants a strong differential thrust too
    plan = planner.plan(x0, reference=ref)
    lo, hi = task.plant.u_min, task.plant.u_max
    assert np.all(plan.inputs >= lo) and np.all(plan.inputs <= hi)
    assert np.any(plan.inputs == hi) and np.all(np.isfinite(plan.states))
    U0 = planner.default_inputs()
    assert plan.cost < task.cost.total(task.model().rollout(x0, U0), U0, ref)


@pytest.mark.parametrize("second_order", [False, True])
def test_regularization_copes_with_indefinite_hessian(second_order):
    # x+ = x + dt u with a concave input cost: Q_uu < 0, so mu must grow.
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=u, u_min=[-1.0], u_max=[1.0], name="lin1")
    from octoolbox.model.costs import Cost

    cost = Cost.from_expressions(
        x=x, u=u, running=0.5 * x[0] ** 2 - 0.5 * u[0] ** 2, terminal=0.5 * x[0] ** 2
    )
    config = ILQGConfig(max_iterations=20, second_order=second_order, compile="none")
    planner = ILQG(plant.discretize(0.1), cost, 8, config)
    U0 = np.full((8, 1), 0.1)
    plan = planner.plan(np.array([0.2]), U0)
    J0 = cost.total(planner.model.rollout(np.array([0.2]), U0), U0)
    assert np.all(np.isfinite(plan.inputs)) and np.all(np.isfinite(plan.states))
    assert np.all(np.abs(plan.inputs) <= 1.0)
    assert plan.cost < J0 - 0.01
    assert np.allclose(np.abs(plan.inputs), 1.0)  # a concave input cost pushes to the bounds
    assert plan.success and plan.status in (PlanStatus.CONVERGED, PlanStatus.MAX_ITERATIONS)


def test_identical_inputs_give_identical_plans():
    task = make_task("cartpole")
    config = ILQGConfig(max_iterations=3, compile="none")
    a = ILQG(task.model(), task.cost, 15, config)
    b = ILQG(task.model(), task.cost, 15, config)
    x0 = np.array([0.3, 2.5, 0.0, 0.1])
    U0 = np.full((15, 1), 0.5)
    p1, p2 = a.plan(x0, U0), b.plan(x0, U0)
    a.reset()
    p3 = a.plan(x0, U0)
    for p in (p2, p3):
        np.testing.assert_array_equal(p1.inputs, p.inputs)
        np.testing.assert_array_equal(p1.states, p.states)
        np.testing.assert_array_equal(p1.gains, p.gains)
        assert p1.cost == p.cost and p1.status == p.status


def test_bad_state_and_inputs_rejected():
    task = make_task("cartpole")
    planner = ILQG(task.model(), task.cost, 5, ILQGConfig(compile="none"))
    with pytest.raises(ValueError, match=r"x must be finite; entry 1 is nan"):
        planner.plan(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"x must have shape \(4,\); got shape \(3,\)"):
        planner.plan(np.zeros(3))
    with pytest.raises(ValueError, match=r"U_init must have shape \(5, 1\)"):
        planner.plan(np.zeros(4), np.zeros((4, 1)))


def test_non_finite_rollouts_keep_a_finite_plan():
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=ca.sqrt(x) / u, name="singular")
    cost = QuadraticCost([1.0], [1.0], x_ref=[1.0], u_ref=[1.0])
    planner = ILQG(plant.discretize(0.1), cost, 4, ILQGConfig(compile="none"))
    plan = planner.plan(np.array([1.0]), np.zeros((4, 1)))  # u = 0: division by zero
    assert plan.status is PlanStatus.NON_FINITE_WARM_START and not plan.success
    assert np.all(np.isfinite(plan.states))
    np.testing.assert_array_equal(plan.inputs, planner.default_inputs())
    plan = planner.plan(np.array([-1.0]))  # sqrt of a negative state: every rollout is NaN
    assert plan.status is PlanStatus.NON_FINITE_ROLLOUT and not plan.success
    assert np.all(np.isfinite(plan.inputs)) and np.all(np.isfinite(plan.states))


def test_default_inputs():
    quad = make_task("quad", "circle")
    planner = ILQG(quad.model(), quad.cost, 3, ILQGConfig(compile="none"))
    np.testing.assert_allclose(planner.default_inputs(), np.full((3, 4), 9.81 / 4))
    cart = make_task("cartpole")
    planner = ILQG(cart.model(), cart.cost, 3, ILQGConfig(compile="none"))
    np.testing.assert_array_equal(planner.default_inputs(), np.zeros((3, 1)))


def test_default_inputs_of_open_bounds_are_computed_without_inf_minus_inf():
    """No cost reference input: the midpoint of finite bounds, 0 on a side left open, and no
    ``inf + -inf`` warning on the way (it was computed and masked)."""
    import warnings

    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 3)
    cost = Cost.from_expressions(x=x, u=u, running=ca.sumsqr(x) + ca.sumsqr(u),
                                 terminal=ca.sumsqr(x))
    model = linear_plant(np.eye(3), np.eye(3), u_min=[0.0, -np.inf, -1.0],
                         u_max=[2.0, np.inf, np.inf]).discretize(0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        U = ILQG(model, cost, 2, ILQGConfig(compile="none")).default_inputs()
    np.testing.assert_array_equal(U, [[1.0, 0.0, 0.0]] * 2)


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("max_iterations", 0, "max_iterations must be an integer >= 1"),
        ("tolerance", -1.0, "tolerance must be a finite number >= 0"),
        ("regularization_factor", 1.0, "regularization_factor must be > 1"),
        ("regularization_max", 1e-7, "regularization_max must exceed regularization_min"),
        ("line_search_steps", (1.0, 2.0), r"line_search_steps must be .* in \(0, 1\]"),
        ("acceptance_ratio", (0.5, 0.1), "acceptance_ratio must be"),
        ("compile", "fast", "unknown compile mode 'fast'; allowed: 'auto', 'jit', 'none'"),
    ],
)
def test_config_validation(field, value, message):
    with pytest.raises(ValueError, match=message):
        ILQGConfig(**{field: value})


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
def test_compiled_plan_equals_vm(tmp_path, monkeypatch):
    monkeypatch.setenv("OCTOOLBOX_CACHE", str(tmp_path))
    task = make_task("cartpole")
    x0 = np.array([0.5, 2.8, 0.0, 0.0])
    U0 = np.full((12, 1), 15.0)  # starts on the bound region: clamped rows
    plans = {}
    for mode in ("none", "jit"):
        planner = ILQG(task.model(), task.cost, 12, ILQGConfig(max_iterations=4, compile=mode))
        assert planner.native == (mode == "jit")
        plans[mode] = planner.plan(x0, U0)
    assert planner.compile_seconds > 0
    for field in ("inputs", "states", "gains"):
        np.testing.assert_allclose(
            getattr(plans["jit"], field), getattr(plans["none"], field), rtol=0, atol=1e-10
        )
    assert plans["jit"].status == plans["none"].status
    import octoolbox.controllers.ilqg as ilqg_module

    ilqg_module._BUILT.clear()  # forget the in-process memo: the disk cache must serve it
    again = ILQG(task.model(), task.cost, 12, ILQGConfig(max_iterations=4, compile="jit"))
    assert again.compile_seconds == 0.0  # loaded from the disk cache


def test_mpc_tracks_the_quad_circle(recorded):
    task = make_task("quad", "circle")
    planner = ILQG(task.model(), task.cost, 20, ILQGConfig(max_iterations=1, compile="none"))
    mpc = MPC(planner, reference=task.reference, keep_plans=True)
    controller = recorded(mpc)
    traj = simulate(task.plant, controller, task.nominal_x0, 100, task.dt)
    assert not traj.diverged
    assert task.metric(traj.states) < 1.0  # 2 s of flight, mean distance below 1 cm
    # the planner's own sequences (before simulate's clamp) stay in the rotor range
    plans = np.array([plan.inputs for plan in mpc.plans])
    assert np.all(plans >= 0) and np.all(plans <= task.plant.u_max)
    np.testing.assert_array_equal(np.array(controller.outputs), plans[:, 0])


def test_cartpole_expert_swings_up_from_hanging(recorded):
    from octoolbox.protocol.experts import build_expert

    task = make_task("cartpole")
    mpc = build_expert(task, "ilqg", compile="none")
    assert mpc.horizon == 40 and mpc.planner.config.max_iterations == 2
    controller = recorded(mpc)
    traj = simulate(task.plant, controller, task.nominal_x0, task.steps, task.dt)
    assert task.success(task.metric(traj.states))
    outputs = np.array(controller.outputs)  # the expert's own, before simulate's clamp
    assert np.all(np.abs(outputs) <= 20.0)
    assert np.abs(outputs).max() > 19.0  # a swing-up pushes at the bound


@pytest.mark.slow
@pytest.mark.parametrize("kind,mass,limit", [("circle", 1.0, 10.0), ("fig8", 1.0, 10.0),
                                             ("circle", 1.3, 100.0)])
def test_quad_expert_flies_a_lap(kind, mass, limit):
    from octoolbox.protocol.experts import build_expert

    task = make_task("quad", kind)
    mpc = build_expert(task, "ilqg", compile="none")
    traj = simulate(task.plant.with_params(mass=mass), mpc, task.nominal_x0, task.steps, task.dt)
    assert task.metric(traj.states) <= limit


def test_compile_modes_without_a_compiler(monkeypatch):
    import octoolbox.lowering.compile as oc

    x = ca.SX.sym("x", 2)
    fn = ca.Function("twice", [x], [2 * x])
    assert oc.compile_function(fn, "none").function is fn
    monkeypatch.setattr(oc, "find_compiler", lambda: None)
    result = oc.compile_function(fn, "auto")
    assert result.function is fn and not result.native
    with pytest.raises(oc.CompilerNotFoundError, match="needs a C compiler"):
        oc.compile_function(fn, "jit")
    with pytest.raises(ValueError, match="unknown compile mode 'fast'"):
        oc.compile_function(fn, "fast")


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
def test_compiled_functions_are_cached_on_disk(tmp_path, monkeypatch):
    import octoolbox.lowering.compile as oc

    monkeypatch.setenv("OCTOOLBOX_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fn = ca.Function("twice", [x], [2 * ca.sin(x)])
    first = oc.compile_function(fn, "jit")
    assert first.native and not first.cached and first.seconds > 0
    assert first.path is not None and first.path.parent == tmp_path
    second = oc.compile_function(fn, "jit")
    assert second.cached and second.seconds == 0.0 and second.path == first.path
    np.testing.assert_allclose(np.asarray(second.function([1.0, 2.0])).ravel(), 2 * np.sin([1, 2]))
    # flags the compiler rejects fall back to the portable ones
    third = oc.compile_function(fn, "jit", flags=("-fno-such-flag-octoolbox",))
    assert third.native and third.path != first.path


def test_ilqg_mpc_at_another_dt_is_refused():
    from octoolbox.controllers.base import MPC
    from octoolbox.protocol.tasks import make_task
    from octoolbox.simulation import simulate

    task = make_task("quad")
    mpc = MPC(ILQG(task.plant.discretize(0.1), task.cost, 5), reference=task.reference)
    assert mpc.dt == 0.1
    with pytest.raises(ValueError, match="built for dt = 0.1 s but is simulated at dt = 0.02"):
        simulate(task.plant, mpc, task.nominal_x0, 3, 0.02)
