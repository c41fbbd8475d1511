"""Plant models against independent truths: finite differences, physics, RK4 order."""

import math

import casadi as ca
import numpy as np
import pytest

from octoolbox import CartPole, Plant, Quadcopter, make_plant
from octoolbox.plants import plant_names
from octoolbox.plants.cartpole import cartpole_energy

RNG = np.random.default_rng(0)


def _random_point(plant):
    x = RNG.normal(size=plant.nx) * 0.5
    lo = np.where(np.isfinite(plant.u_min), plant.u_min, -1)
    hi = np.where(np.isfinite(plant.u_max), plant.u_max, 1)
    u = RNG.uniform(lo, hi)
    return x, u


def _fd_jacobian(fun, z, eps=1e-6):
    base = fun(z)
    J = np.zeros((base.size, z.size))
    for i in range(z.size):
        dz = np.zeros_like(z)
        dz[i] = eps
        J[:, i] = (fun(z + dz) - fun(z - dz)) / (2 * eps)
    return J


def _rel_err(A, B):
    return np.max(np.abs(A - B)) / max(1.0, np.max(np.abs(B)))


@pytest.mark.parametrize("name", ["cartpole", "quadcopter"])
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_discrete_jacobians_match_finite_differences(name, method):
    plant = make_plant(name)
    model = plant.discretize(0.02, method, substeps=2)
    for _ in range(3):
        x, u = _random_point(plant)
        A, B = model.jacobians(x, u)
        A_fd = _fd_jacobian(lambda z, u=u: model.step(z, u), x)
        B_fd = _fd_jacobian(lambda z, x=x: model.step(x, z), u)
        assert _rel_err(A, A_fd) < 1e-6
        assert _rel_err(B, B_fd) < 1e-6


@pytest.mark.parametrize("name", ["cartpole", "quadcopter"])
def test_continuous_linearization_matches_finite_differences(name):
    plant = make_plant(name)
    x, u = _random_point(plant)
    sys = plant.linearize(x, u)
    A_fd = _fd_jacobian(lambda z: plant.dynamics(z, u), x)
    B_fd = _fd_jacobian(lambda z: plant.dynamics(x, z), u)
    assert _rel_err(sys.A, A_fd) < 1e-6
    assert _rel_err(sys.B, B_fd) < 1e-6
    assert sys.dt == 0
    assert list(sys.state_labels) == list(plant.state_names)


def test_horizon_jacobians_equal_stepwise():
    model = Quadcopter().discretize(0.02)
    H = 6
    X = RNG.normal(size=(H, 12)) * 0.3
    U = RNG.uniform(0, 4.9, size=(H, 4))
    A, B = model.horizon_jacobians(X, U)
    for k in range(H):
        Ak, Bk = model.jacobians(X[k], U[k])
        np.testing.assert_allclose(A[k], Ak, atol=1e-12)
        np.testing.assert_allclose(B[k], Bk, atol=1e-12)


def test_rollout_equals_repeated_steps():
    model = CartPole().discretize(0.05)
    U = RNG.uniform(-5, 5, size=(10, 1))
    x0 = np.array([0.1, 2.0, 0.0, 0.3])
    X = model.rollout(x0, U)
    x = x0
    for k in range(10):
        x = model.step(x, U[k])
        np.testing.assert_allclose(X[k + 1], x, atol=1e-13)


def test_rk4_is_fourth_order():
    plant = CartPole()
    x0 = np.array([0.0, 2.5, 0.3, -1.0])
    u = np.array([1.5])
    T = 1.0

    def endpoint(dt, method="rk4"):
        model = plant.discretize(dt, method)
        x = x0
        for _ in range(round(T / dt)):
            x = model.step(x, u)
        return x

    truth = endpoint(T / 4096)
    errors = [np.linalg.norm(endpoint(T / n) - truth) for n in (20, 40, 80)]
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(14 < r < 18 for r in ratios), ratios
    euler_errors = [np.linalg.norm(endpoint(T / n, "euler") - truth) for n in (200, 400)]
    assert 1.8 < euler_errors[0] / euler_errors[1] < 2.2


def test_frictionless_cartpole_conserves_energy():
    plant = CartPole(friction=0.0)
    model = plant.discretize(0.001)
    x = np.array([0.0, 2.0, 0.5, 1.0])
    E0 = cartpole_energy(x, plant.params)
    U = np.zeros((10000, 1))
    X = model.rollout(x, U)
    drift = np.max(np.abs(cartpole_energy(X, plant.params) - E0)) / abs(E0)
    assert drift < 1e-6
    # friction dissipates
    lossy = CartPole().discretize(0.001).rollout(x, U)
    assert cartpole_energy(lossy[-1], plant.params) < E0 - 1e-3


def test_cartpole_upright_and_hanging_are_equilibria():
    plant = CartPole()
    for theta in (0.0, np.pi):
        np.testing.assert_allclose(plant.dynamics([0.3, theta, 0, 0], [0.0]), 0, atol=1e-12)
    # a push to the right accelerates the cart to the right and tips the upright pole back
    xd = plant.dynamics([0, 0, 0, 0], [1.0])
    assert xd[2] > 0 and xd[3] < 0


def test_quadcopter_hover_is_equilibrium():
    plant = Quadcopter()
    hover = np.full(4, plant.params.mass * plant.params.gravity / 4)
    x = np.zeros(12)
    x[:3] = [0.3, -0.2, 1.0]
    np.testing.assert_allclose(plant.dynamics(x, hover), 0, atol=1e-12)
    heavy = plant.with_params(mass=1.3)
    np.testing.assert_allclose(heavy.dynamics(x, np.full(4, 1.3 * 9.81 / 4)), 0, atol=1e-12)


def test_quadcopter_zero_thrust_is_free_fall():
    plant = Quadcopter()
    x = np.zeros(12)
    x[3:6] = [0.2, -0.1, 0.7]  # attitude does not matter without thrust
    xd = plant.dynamics(x, np.zeros(4))
    np.testing.assert_allclose(xd[6:9], [0, 0, -9.81], atol=1e-12)
    X = plant.discretize(0.01).rollout(x, np.zeros((100, 4)))
    np.testing.assert_allclose(X[-1, 2], -0.5 * 9.81 * 1.0**2, atol=1e-10)


def test_quadcopter_yaw_torque_sign_and_magnitude():
    plant = Quadcopter()
    f = plant.params.hover_thrust
    d = 0.2
    u = np.array([f + d, f - d, f + d, f - d])  # same total thrust, yaw torque k * 4d
    xd = plant.dynamics(np.zeros(12), u)
    k, Jzz = plant.params.yaw_coefficient, plant.params.inertia[2]
    np.testing.assert_allclose(xd[11], k * 4 * d / Jzz, rtol=1e-12)
    assert xd[11] > 0  # counter-clockwise seen from above
    np.testing.assert_allclose(xd[[9, 10]], 0, atol=1e-12)
    np.testing.assert_allclose(xd[6:9], 0, atol=1e-12)


def test_quadcopter_roll_pitch_torques():
    plant = Quadcopter()
    f = plant.params.hover_thrust
    l, J = plant.params.arm_length, plant.params.inertia
    xd = plant.dynamics(np.zeros(12), [f, f + 0.1, f, f - 0.1])
    np.testing.assert_allclose(xd[9], l * 0.2 / J[0], rtol=1e-12)  # rotor 2 (+y) up: +roll
    xd = plant.dynamics(np.zeros(12), [f - 0.1, f, f + 0.1, f])
    np.testing.assert_allclose(xd[10], l * 0.2 / J[1], rtol=1e-12)  # rotor 3 (-x) up: +pitch


def test_halving_arm_scales_inertia_by_quarter():
    plant = Quadcopter()
    half = plant.with_params(arm_length=0.125)
    f = plant.params.hover_thrust
    u = np.array([f - 0.1, f, f + 0.1, f])
    # torque halves with the arm, inertia falls to 1/4: angular acceleration doubles
    np.testing.assert_allclose(half.dynamics(np.zeros(12), u)[10],
                               2 * plant.dynamics(np.zeros(12), u)[10], rtol=1e-12)
    u = np.array([f + 0.1, f - 0.1, f + 0.1, f - 0.1])
    # yaw torque does not depend on the arm, so yaw acceleration grows 4x
    np.testing.assert_allclose(half.dynamics(np.zeros(12), u)[11],
                               4 * plant.dynamics(np.zeros(12), u)[11], rtol=1e-12)


def test_with_params_shares_casadi_functions():
    plant = CartPole()
    longer = plant.with_params(pole_length=0.7)
    assert longer.f is plant.f
    assert longer.discretize(0.05).F is plant.discretize(0.05).F
    assert longer.params.pole_length == 0.7 and plant.params.pole_length == 0.5


def test_user_defined_plant_from_expressions():
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 2)
    # damped oscillator: q'' = -k q - c q' + u
    plant = Plant.from_expressions(
        x=x, u=u, p=p, xdot=ca.vertcat(x[1], -p[0] * x[0] - p[1] * x[1] + u[0]),
        params={"stiffness": 4.0, "damping": 0.0}, param_names=["stiffness", "damping"],
        state_names=["q", "qdot"],
        input_names=["force"], name="oscillator",
    )
    assert plant.nx == 2 and plant.nu == 1 and plant.params.stiffness == 4.0
    # undamped, unforced: q(t) = cos(2 t)
    X = plant.discretize(0.001).rollout([1.0, 0.0], np.zeros((1000, 1)))
    np.testing.assert_allclose(X[-1, 0], np.cos(2.0), atol=1e-9)
    stiffer = plant.with_params(stiffness=9.0)
    X = stiffer.discretize(0.001).rollout([1.0, 0.0], np.zeros((1000, 1)))
    np.testing.assert_allclose(X[-1, 0], np.cos(3.0), atol=1e-9)
    no_params = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], u[0]))
    assert no_params.np == 0


def _hover_jacobians_by_hand(params):
    """Continuous ``A, B`` of the quadcopter at hover, from its equations linearized by hand.

    At zero attitude and rates with each rotor at ``m g / 4``: position rates are the
    velocities, Euler-angle rates the body rates, tilting the total thrust ``m g`` gives
    ``d vx / d pitch = g`` and ``d vy / d roll = -g``, each rotor adds ``1 / m`` to the vertical
    acceleration, and the torques ``l (f2 - f4)``, ``l (f3 - f1)``, ``k (f1 - f2 + f3 - f4)``
    divided by the inertia move the rates (the gyroscopic term is quadratic in the rates).
    """
    m, l, k, g = params.mass, params.arm_length, params.yaw_coefficient, params.gravity
    Jxx, Jyy, Jzz = np.asarray(params.inertia) * (l / 0.25) ** 2
    A = np.zeros((12, 12))
    A[0:3, 6:9] = np.eye(3)
    A[3:6, 9:12] = np.eye(3)
    A[6, 4] = g
    A[7, 3] = -g
    B = np.zeros((12, 4))
    B[8, :] = 1 / m
    B[9, [1, 3]] = [l / Jxx, -l / Jxx]
    B[10, [0, 2]] = [-l / Jyy, l / Jyy]
    B[11, :] = np.array([1, -1, 1, -1]) * k / Jzz
    return A, B


@pytest.mark.parametrize("changes", [{}, {"mass": 1.3, "arm_length": 0.2}])
def test_hover_linearization_equals_the_hand_derivation(changes):
    plant = Quadcopter(**changes)
    x = np.zeros(12)
    x[:3] = [0.4, -1.0, 2.0]  # hover anywhere: position enters nothing
    u = np.full(4, plant.params.hover_thrust)
    A, B = _hover_jacobians_by_hand(plant.params)
    sys = plant.linearize(x, u)
    np.testing.assert_allclose(sys.A, A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sys.B, B, rtol=1e-12, atol=1e-12)
    # At an equilibrium every RK4 stage is evaluated at (x, u), so the sampled map's
    # Jacobians are RK4 on the linear model: the degree-4 Taylor polynomials of expm.
    h = 0.02
    sys = plant.linearize(x, u, dt=h)
    powers = [np.linalg.matrix_power(h * A, j) for j in range(5)]
    A_rk4 = sum(P / math.factorial(j) for j, P in enumerate(powers))
    B_rk4 = h * sum(P / math.factorial(j + 1) for j, P in enumerate(powers[:4])) @ B
    np.testing.assert_allclose(sys.A, A_rk4, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sys.B, B_rk4, rtol=1e-12, atol=1e-12)
    assert sys.dt == h


@pytest.mark.parametrize("name", ["cartpole", "quadcopter"])
def test_discrete_linearization_matches_finite_differences_of_the_step(name):
    plant = make_plant(name)
    x, u = _random_point(plant)
    sys = plant.linearize(x, u, dt=0.02, method="euler")
    model = plant.discretize(0.02, "euler")
    assert _rel_err(sys.A, _fd_jacobian(lambda z: model.step(z, u), x)) < 1e-6
    assert _rel_err(sys.B, _fd_jacobian(lambda z: model.step(x, z), u)) < 1e-6
    # and Euler's map is x + dt f: its Jacobians are I + dt A_c, dt B_c of the continuous ones
    A_c = _fd_jacobian(lambda z: plant.dynamics(z, u), x)
    np.testing.assert_allclose(sys.A, np.eye(plant.nx) + 0.02 * A_c, atol=1e-8)
    assert sys.dt == 0.02


def test_registry_names():
    assert set(plant_names()) >= {"quad", "quadcopter", "cartpole"}
    assert make_plant("quad").nx == 12


# ------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: make_plant("rocket"), ["rocket", "cartpole", "quad"]),
        (lambda: CartPole(cart_mass=-1.0), ["cart_mass", "> 0", "-1.0"]),
        (lambda: CartPole(pole_length=0.0), ["pole_length", "> 0", "0.0"]),
        (lambda: Quadcopter(mass=0), ["mass", "> 0"]),
        (lambda: Quadcopter(arm_length=-0.1), ["arm_length", "-0.1"]),
        (lambda: Quadcopter(inertia=(0.01, -0.01, 0.02)), ["inertia[1]", "-0.01"]),
        (lambda: CartPole().with_params(mass=1.0), ["mass", "cart_mass", "pole_length"]),
        (lambda: CartPole(friction=-0.1), ["friction", ">= 0"]),
        (lambda: CartPole().with_params(pole_mass=[1, 2]),
         ["pole_mass", "single number", "[1, 2]"]),
        (lambda: Quadcopter().with_params(inertia=[0.1, 0.1]), ["inertia", "3 entries", "got 2"]),
        (lambda: Quadcopter().with_params(inertia=0.1), ["inertia", "sequence of numbers", "0.1"]),
        (lambda: CartPole().dynamics([0, np.nan, 0, 0], [0]), ["x", "finite", "1"]),
        (lambda: CartPole().dynamics([0, 0, 0], [0]), ["x", "(4,)", "(3,)"]),
        (lambda: Quadcopter().dynamics(np.zeros(12), [1, 2]), ["u", "(4,)", "(2,)"]),
        (lambda: CartPole().discretize(-0.1), ["dt", "> 0", "-0.1"]),
        (lambda: CartPole().discretize(0.1, "midpoint"), ["midpoint", "rk4", "euler"]),
        (lambda: CartPole().discretize(0.1).rollout(np.zeros(4), np.zeros((5, 2))),
         ["U", "(H, 1)", "(5, 2)"]),
    ],
)
def test_bad_input_names_argument_allowed_and_given(call, words):
    with pytest.raises(ValueError) as info:
        call()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


# ------------------------------------------------------------- user-plant checks (issue 13)
def _pendulum_symbols():
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.vertcat(ca.SX.sym("mass"), ca.SX.sym("arm"))  # [kg], [m]
    xdot = ca.vertcat(x[1], -9.81 / p[1] * ca.sin(x[0]) + u[0] / (p[0] * p[1] ** 2))
    return x, u, p, xdot


def test_declared_parameter_checks_apply_to_construction_and_with_params():
    x, u, p, xdot = _pendulum_symbols()
    kwargs = dict(x=x, u=u, p=p, xdot=xdot, positive=["mass"], bounds={"arm": (0.1, 2.0)})
    with pytest.raises(ValueError, match=r"parameter 'mass' must be a finite number > 0; got -1"):
        Plant.from_expressions(params={"mass": -1.0, "arm": 0.5}, **kwargs)
    plant = Plant.from_expressions(params={"mass": 1.0, "arm": 0.5}, **kwargs)
    with pytest.raises(ValueError, match=r"parameter 'arm' must be in \[0.1, 2\]; got 0.0"):
        plant.with_params(arm=0.0)
    with pytest.raises(ValueError, match="'mass'.*> 0; got 0"):
        plant.with_params(mass=0.0)
    assert plant.with_params(arm=1.5).params.arm == 1.5
    with pytest.raises(ValueError, match="positive names unknown parameter 'length'"):
        Plant.from_expressions(x=x, u=u, p=p, xdot=xdot, params={"mass": 1.0, "arm": 0.5},
                               positive=["length"])
    with pytest.raises(ValueError, match=r"bounds\['arm'\] must satisfy low <= high"):
        Plant.from_expressions(x=x, u=u, p=p, xdot=xdot, params={"mass": 1.0, "arm": 0.5},
                               bounds={"arm": (2.0, 1.0)})


def test_lists_of_symbols_and_expressions_are_stacked():
    x, u, p, xdot = _pendulum_symbols()
    ref = Plant.from_expressions(x=x, u=u, p=p, xdot=xdot, params={"mass": 1.0, "arm": 0.5})
    listed = Plant.from_expressions(
        x=[x[0], x[1]], u=[u[0]], p=[p[0], p[1]], xdot=[xdot[0], xdot[1]],
        params={"mass": 1.0, "arm": 0.5},
    )
    z, v = np.array([0.3, -0.2]), np.array([0.7])
    expected = [-0.2, -9.81 / 0.5 * np.sin(0.3) + 0.7 / 0.25]  # by hand
    np.testing.assert_allclose(listed.dynamics(z, v), expected, rtol=1e-12)
    np.testing.assert_allclose(ref.dynamics(z, v), expected, rtol=1e-12)
    constant = Plant.from_expressions(x=x, u=u, xdot=[x[1], 0])  # a number in the list
    np.testing.assert_allclose(constant.dynamics(z, v), [-0.2, 0.0])


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(x=2 * ca.SX.sym("x", 2)), "x must consist of plain symbols"),
        (dict(x=np.zeros(2)), "x must be a CasADi symbol column"),
        (dict(u=[1.0]), "u must be a CasADi symbol column or a list of CasADi symbols"),
        (dict(x=ca.MX.sym("x", 2)), "u is a casadi.SX but x is a casadi.MX"),
        (dict(xdot="x'"), "xdot must be a CasADi expression"),
        (dict(xdot=[ca.SX.sym("y"), 0.0]), "xdot depends on y, which are not in x, u or p"),
        (dict(xdot=[0.0, 0.0, 0.0]), "xdot must have 2 entries"),
    ],
)
def test_from_expressions_bad_arguments_name_the_argument(change, words):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    kwargs = dict(x=x, u=u, xdot=ca.vertcat(x[1], u[0]))
    kwargs.update(change)
    with pytest.raises((TypeError, ValueError), match=words):
        Plant.from_expressions(**kwargs)


def test_state_bound_is_validated_and_kept_by_with_params():
    q = Quadcopter()
    assert q.state_bound[2] == 100.0 and np.isinf(q.state_bound[3])
    assert q.with_params(mass=1.2).state_bound[2] == 100.0
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    with pytest.raises(ValueError, match="state_bound must be > 0"):
        Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], u[0]), state_bound=[1.0, 0.0])


# ------------------------------------------------- parameters matched by name (issue 14)
def _friction_pendulum_by_hand(x, u, mass, length, friction, gravity=9.81):
    """``xdot`` of a pendulum with viscous joint friction, written independently in numpy:
    ``m l^2 theta'' = -m g l sin(theta) - c theta' + tau``."""
    theta, omega = x
    inertia = mass * length**2
    return np.array([omega, (-mass * gravity * length * np.sin(theta) - friction * omega
                             + u[0]) / inertia])


def _friction_pendulum(kind):
    """The same pendulum in CasADi: symbols ``x, u`` of ``kind`` and ``xdot(m, l, c)``."""
    x, u = kind.sym("x", 2), kind.sym("u", 1)

    def xdot(m, l, c):
        return ca.vertcat(x[1], (-m * 9.81 * l * ca.sin(x[0]) - c * x[1] + u[0]) / (m * l**2))

    return x, u, xdot


POINTS = [(np.array([0.3, -1.2]), np.array([0.5])), (np.array([2.5, 0.8]), np.array([-1.1]))]


def _assert_matches_hand_model(plant, mass, length, friction):
    for z, v in POINTS:
        np.testing.assert_allclose(plant.dynamics(z, v),
                                   _friction_pendulum_by_hand(z, v, mass, length, friction),
                                   rtol=1e-12)


@pytest.mark.parametrize("kind", [ca.SX, ca.MX])
def test_named_symbols_take_their_values_by_name_in_any_dict_order(kind):
    x, u, xdot = _friction_pendulum(kind)
    m, l, c = kind.sym("m"), kind.sym("l"), kind.sym("c")
    # p lists the symbols in an order unlike either dict's: the names decide.
    build = dict(x=x, u=u, p=ca.vertcat(l, c, m), xdot=xdot(m, l, c))
    forward = Plant.from_expressions(params={"m": 0.7, "l": 0.4, "c": 0.15}, **build)
    backward = Plant.from_expressions(params={"c": 0.15, "l": 0.4, "m": 0.7}, **build)
    listed = Plant.from_expressions(params={"c": 0.15, "m": 0.7, "l": 0.4},
                                    **dict(build, p=[l, c, m]))
    for plant in (forward, backward, listed):
        _assert_matches_hand_model(plant, 0.7, 0.4, 0.15)
        np.testing.assert_array_equal(plant.p, [0.4, 0.15, 0.7])  # in the order of p
    heavier = backward.with_params(m=1.4, c=0.0)
    _assert_matches_hand_model(heavier, 1.4, 0.4, 0.0)
    with pytest.raises(ValueError, match=r"parameter 'm' is a single number .* got \[1, 2\]"):
        forward.with_params(m=[1, 2])


def test_an_anonymous_vector_takes_the_order_it_is_told():
    x, u, xdot = _friction_pendulum(ca.SX)
    p = ca.SX.sym("p", 3)  # entries: length, mass, friction
    build = dict(x=x, u=u, p=p, xdot=xdot(p[1], p[0], p[2]))
    by_names = Plant.from_expressions(params={"m": 0.7, "c": 0.15, "l": 0.4},
                                      param_names=["l", "m", "c"], **build)
    by_pairs = Plant.from_expressions(params=[("l", 0.4), ("m", 0.7), ("c", 0.15)], **build)
    for plant in (by_names, by_pairs):
        _assert_matches_hand_model(plant, 0.7, 0.4, 0.15)
        _assert_matches_hand_model(plant.with_params(l=0.9), 0.7, 0.9, 0.15)
    # the entries of an anonymous vector are anonymous too
    listed = Plant.from_expressions(params=[("l", 0.4), ("m", 0.7), ("c", 0.15)],
                                    **dict(build, p=[p[0], p[1], p[2]]))
    _assert_matches_hand_model(listed, 0.7, 0.4, 0.15)


def _named_build():
    x, u, xdot = _friction_pendulum(ca.SX)
    m, l, c = ca.SX.sym("m"), ca.SX.sym("l"), ca.SX.sym("c")
    return dict(x=x, u=u, p=ca.vertcat(m, l, c), xdot=xdot(m, l, c))


def _anonymous_build():
    x, u, xdot = _friction_pendulum(ca.SX)
    p = ca.SX.sym("p", 3)
    return dict(x=x, u=u, p=p, xdot=xdot(p[0], p[1], p[2]))


@pytest.mark.parametrize(
    "build, change, words",
    [
        (_named_build, dict(params={"mass": 0.7, "len": 0.4, "c": 0.1}),
         ["'mass', 'len'", "not parameters", "has no value for 'm', 'l'", "'m', 'l', 'c'"]),
        (_named_build, dict(params={"m": 0.7, "l": 0.4}), ["no value for 'c'", "'m', 'l', 'c'"]),
        (_named_build, dict(params={"m": 0.7, "l": 0.4, "c": 0.1, "g": 9.8}),
         ["'g'", "not parameters", "'m', 'l', 'c'"]),
        (_named_build, dict(params={"m": [0.7, 1.0], "l": 0.4, "c": 0.1}),
         ["params['m']", "one number", "[0.7, 1.0]"]),
        (_named_build, dict(params={"m": 0.7, "l": 0.4, "c": 0.1}, param_names=["l", "m", "c"]),
         ["param_names", "'l', 'm', 'c'", "'m', 'l', 'c'"]),
        (_anonymous_build, dict(params={"m": 0.7, "l": 0.4, "c": 0.1}),
         ["anonymous vector of 3 entries", "param_names=['m', 'l', 'c']", "(name, value) pairs",
          "ca.SX.sym('m')"]),
        (_anonymous_build, dict(params={"m": 0.7, "l": 0.4, "k": 0.1},
                                param_names=["m", "l", "c"]),
         ["'k'", "no value for 'c'", "param_names", "'m', 'l', 'c'"]),
        (_anonymous_build, dict(params=[("m", 0.7), ("l", 0.4)]),
         ["2 (name, value) pairs", "3 entries"]),
        (_anonymous_build, dict(params=[("m", 0.7), ("l", 0.4), ("m", 0.1)]), ["'m'", "once"]),
        (_anonymous_build, dict(params={"m": 0.7, "l": 0.4, "c": 0.1}, param_names=["m", "l"]),
         ["param_names", "3 different names", "'m', 'l'"]),
        (_anonymous_build, dict(params=None), ["3 entries", "params must give their values"]),
    ],
)
def test_parameter_refusals_name_the_key_and_the_allowed_names(build, change, words):
    with pytest.raises(ValueError) as info:
        Plant.from_expressions(**build(), **change)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_repeated_symbol_names_and_mismatched_records_are_refused():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    a, b = ca.SX.sym("m"), ca.SX.sym("m")
    with pytest.raises(ValueError, match="several symbols named 'm'"):
        Plant.from_expressions(x=x, u=u, p=[a, b], xdot=ca.vertcat(a, b), params={"m": 1.0})
    from octoolbox.plants.cartpole import CartPoleParams

    named = [ca.SX.sym(n) for n in ("cart_mass", "pole_mass", "pole_length", "gravity",
                                    "friction")]  # the last two swapped against the fields
    with pytest.raises(ValueError, match="'gravity', 'friction' but the CartPoleParams fields"):
        Plant.from_expressions(x=x, u=u, p=named, xdot=ca.vertcat(named[0], named[1]),
                               params=CartPoleParams())
    with pytest.raises(TypeError, match=r"\(name, value\) pairs"):
        Plant.from_expressions(x=x, u=u, p=[a], xdot=ca.vertcat(a, a), params=[1.0])
    with pytest.raises(ValueError, match=r"CartPoleParams gives 5 values \(cart_mass, .*\) but f "
                                         r"takes p with 2 entries"):
        Plant(ca.Function("f", [x, u, ca.SX.sym("p", 2)], [x]), CartPoleParams())
