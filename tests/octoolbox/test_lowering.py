"""Tests for octoolbox.lowering (CasADi SX -> batched numpy / torch)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import torch  # the test environment installs the learn extra: a broken torch must fail

from octoolbox.lowering import BatchedFunction, lower

TOL = dict(rtol=1e-12, atol=1e-12)
B = 24


# ----------------------------------------------------------------------------
# Test functions
# ----------------------------------------------------------------------------
def cartpole() -> ca.Function:
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 5)
    _, th, xd, thd = x[0], x[1], x[2], x[3]
    M, m, length, g, b = p[0], p[1], p[2], p[3], p[4]
    s, c = ca.sin(th), ca.cos(th)
    xdd = (u - b * xd + m * length * thd**2 * s - m * g * s * c) / (M + m * s**2)
    thdd = (g * s - c * xdd) / length
    return ca.Function(
        "cartpole", [x, u, p], [ca.vertcat(xd, thd, xdd, thdd)], ["x", "u", "p"], ["xdot"]
    )


def rk4(f: ca.Function, dt: float = 0.05) -> ca.Function:
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 5)
    k1 = f(x, u, p)
    k2 = f(x + dt / 2 * k1, u, p)
    k3 = f(x + dt / 2 * k2, u, p)
    k4 = f(x + dt * k3, u, p)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4", [x, u, p], [xn], ["x", "u", "p"], ["xnext"])


def jacobians(F: ca.Function) -> ca.Function:
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 5)
    y = F(x, u, p)
    return ca.Function(
        "jacs", [x, u, p], [ca.jacobian(y, x), ca.jacobian(y, u)], ["x", "u", "p"], ["A", "B"]
    )


def many_ops() -> ca.Function:
    a = ca.SX.sym("a", 3)
    b = ca.SX.sym("b")  # sampled in [0.5, 2]
    a0, a1, a2 = a[0], a[1], a[2]
    exprs = [
        ca.atan2(a0, a1),
        ca.fmin(a0, a1),
        ca.fmax(a1, a2),
        ca.if_else(a0 > a1, a0 * b, a2 - b),
        b**a0,
        b**2.5,
        b**-1.5,
        a0**2,
        ca.tanh(a1),
        ca.exp(a2 / 3),
        ca.log(b),
        ca.sqrt(b),
        ca.fabs(a0),
        ca.sin(a0),
        ca.cos(a1),
        ca.tan(a2 / 4),
        ca.asin(ca.tanh(a1)),
        ca.acos(0.9 * ca.tanh(a2)),
        ca.atan(a0),
        ca.sinh(a1),
        ca.cosh(a2),
        ca.sign(a0),
        2 * a1,
        1 / b,
        -a2,
        a0 - a1,
        a0 / b,
        a0 <= a1,
        a0 < a2,
        ca.eq(ca.floor(a0), ca.floor(a1)),
        ca.ne(ca.ceil(a1), ca.ceil(a2)),
        ca.logic_not(a0 > 0),
        ca.logic_and(a0 > 0, a1 > 0),
        ca.logic_or(a0 > 0, a2 > 0),
        ca.fmod(3 * a0, b),
        ca.remainder(3 * a1, b),
        ca.erf(a0),
        ca.erfinv(0.9 * ca.tanh(a1)),
        ca.hypot(a0, a2),
        ca.log1p(b),
        ca.expm1(a0),
        ca.copysign(b, a1),
        ca.asinh(a0),
        ca.acosh(1 + b),
        ca.atanh(0.5 * ca.tanh(a2)),
        ca.fmin(a0, 0.25),  # constant operand of a "call" op
        ca.atan2(1.5, a1),  # constant first operand
        ca.if_else(a0 > 0, 3.0, -2.0),  # constant branches
    ]
    y = ca.vertcat(*exprs)
    return ca.Function("many", [a, b], [y, ca.sum1(y)], ["a", "b"], ["y", "s"])


def special_values() -> ca.Function:
    x = ca.SX.sym("x")
    y = ca.vertcat(
        ca.sqrt(x),
        ca.log(x),
        ca.sign(x),
        ca.fmin(x, 1.0),
        ca.fmax(x, 1.0),
        ca.if_else(x, 1.0, 2.0),  # NaN is "true" in C
        ca.fabs(x),
        1 / x,
        ca.erfinv(x),
        ca.erf(x),
        ca.floor(x),
    )
    return ca.Function("special", [x], [y], ["x"], ["y"])


def sparse_and_const() -> ca.Function:
    L = ca.SX.sym("L", ca.Sparsity.lower(3))
    v = ca.SX.sym("v", 3)
    y = ca.mtimes(L, v)
    D = ca.diag(v) * 2  # sparse diagonal matrix output
    S = ca.sparsify(ca.vertcat(v[0], 0, v[2] ** 2))  # sparse column output
    C = ca.DM([[1.0, -2.0], [0.5, 4.0]])  # constant matrix output
    k = ca.SX(7.5)  # constant scalar output
    return ca.Function(
        "spc", [L, v], [y, D, S, C, k, L.T], ["L", "v"], ["y", "D", "S", "C", "k", "LT"]
    )


def casadi_ref(fn: ca.Function, args: list[np.ndarray], batched: list[bool], n: int):
    """Evaluate fn sample by sample; return a list of (n, *shape) arrays."""
    outs: list[list[np.ndarray]] = [[] for _ in range(fn.n_out())]
    for k in range(n):
        a = [
            np.asarray(x[k] if bt else x, dtype=float) for x, bt in zip(args, batched, strict=True)
        ]
        res = fn.call(a)
        for i, r in enumerate(res):
            r = np.array(ca.densify(r))
            if fn.size2_out(i) == 1:
                r = r[:, 0]
            outs[i].append(r)
    return [np.stack(o) for o in outs]


@pytest.fixture(scope="module")
def F() -> ca.Function:
    return rk4(cartpole())


def cartpole_batch(n: int = B, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 4))
    u = rng.normal(size=(n,))
    p = np.array([1.0, 0.1, 0.5, 9.81, 0.05]) * rng.uniform(0.8, 1.2, size=(n, 5))
    return x, u, p


def assert_close(got, ref, **tol):
    got = got.detach().cpu().numpy() if hasattr(got, "detach") else np.asarray(got)
    assert got.shape == ref.shape, (got.shape, ref.shape)
    np.testing.assert_allclose(got, ref, **(tol or TOL))


# ----------------------------------------------------------------------------
# numpy backend
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("builder", ["cartpole", "rk4", "jac"])
def test_numpy_matches_casadi(builder):
    f = {
        "cartpole": cartpole,
        "rk4": lambda: rk4(cartpole()),
        "jac": lambda: jacobians(rk4(cartpole())),
    }[builder]()
    x, u, p = cartpole_batch()
    bf = lower(f)
    got = bf(x, u, p)
    ref = casadi_ref(f, [x, u, p], [True] * 3, B)
    assert len(got) == f.n_out()
    for g, r in zip(got, ref, strict=True):
        assert_close(g, r)
    if builder == "jac":
        assert got[0].shape == (B, 4, 4) and got[1].shape == (B, 4)


def test_matches_fn_map(F):
    x, u, p = cartpole_batch(200, seed=3)
    ref = np.array(F.map(200)(x.T, u[None, :], p.T)).T
    assert_close(lower(F)(x, u, p)[0], ref)


def test_many_ops_numpy():
    f = many_ops()
    ops = {f.instruction_id(k) for k in range(f.n_instructions())}
    for name in [
        "OP_ATAN2",
        "OP_FMIN",
        "OP_FMAX",
        "OP_IF_ELSE_ZERO",
        "OP_POW",
        "OP_CONSTPOW",
        "OP_SQ",
        "OP_TANH",
        "OP_EXP",
        "OP_LOG",
        "OP_SQRT",
        "OP_FABS",
        "OP_SIGN",
        "OP_TWICE",
        "OP_INV",
        "OP_NEG",
        "OP_LT",
        "OP_LE",
        "OP_EQ",
        "OP_NE",
        "OP_NOT",
        "OP_AND",
        "OP_OR",
        "OP_FLOOR",
        "OP_CEIL",
        "OP_FMOD",
        "OP_REMAINDER",
        "OP_ERF",
        "OP_ERFINV",
        "OP_HYPOT",
        "OP_LOG1P",
        "OP_EXPM1",
        "OP_COPYSIGN",
        "OP_ASINH",
        "OP_ACOSH",
        "OP_ATANH",
        "OP_ASIN",
        "OP_ACOS",
        "OP_ATAN",
        "OP_SINH",
        "OP_COSH",
        "OP_TAN",
        "OP_SIN",
        "OP_COS",
        "OP_CONST",
    ]:
        assert getattr(ca, name) in ops, name
    rng = np.random.default_rng(1)
    a = rng.normal(size=(B, 3))
    b = rng.uniform(0.5, 2.0, size=(B, 1))
    got = lower(f)(a, b)
    ref = casadi_ref(f, [a, b], [True, True], B)
    assert_close(got[0], ref[0])
    assert_close(got[1], ref[1])


def test_special_values_numpy_and_torch():
    f = special_values()
    x = np.array([-1.0, 0.0, -0.0, 0.3, 0.95, -0.8, 1.0, 2.0, np.inf, -np.inf, np.nan])
    ref = casadi_ref(f, [x], [True], len(x))[0]
    np.testing.assert_allclose(lower(f)(x)[0], ref, equal_nan=True, **TOL)
    got = lower(f, "torch")(torch.tensor(x))[0].numpy()
    np.testing.assert_allclose(got, ref, equal_nan=True, **TOL)


def test_sparse_and_constant_outputs():
    f = sparse_and_const()
    rng = np.random.default_rng(2)
    Ld = rng.normal(size=(B, 3, 3))  # upper part must be ignored
    v = rng.normal(size=(B, 3))
    got = lower(f)(Ld, v)
    Lt = np.tril(Ld)
    assert_close(got[0], np.einsum("bij,bj->bi", Lt, v))
    assert_close(got[1], 2 * np.einsum("bi,ij->bij", v, np.eye(3)))
    assert_close(got[2], np.stack([v[:, 0], 0 * v[:, 0], v[:, 2] ** 2], axis=1))
    assert_close(got[3], np.broadcast_to([[1.0, -2.0], [0.5, 4.0]], (B, 2, 2)))
    assert_close(got[4], np.full((B, 1), 7.5))
    assert_close(got[5], np.transpose(Lt, (0, 2, 1)))
    # reference through casadi with properly sparse inputs
    sp = ca.Sparsity.lower(3)
    rows, cols = sp.get_triplet()
    for k in range(3):
        Lk = ca.DM(sp, Ld[k][rows, cols])
        ref = f(Lk, v[k])
        for g, r in zip(got, ref, strict=True):
            np.testing.assert_allclose(g[k].reshape(r.shape), np.array(ca.densify(r)), **TOL)


def test_zero_size_and_no_input():
    z = ca.SX.sym("z", 0, 1)
    x = ca.SX.sym("x", 2)
    f = ca.Function("zs", [x, z], [x * 2, ca.SX(0, 1), ca.SX(2, 0)], ["x", "z"], ["y", "e", "e2"])
    bf = lower(f)
    for zarg in (None, np.zeros((5, 0)), np.zeros(0)):
        y, e, e2 = bf(np.ones((5, 2)), zarg)
        assert y.shape == (5, 2) and e.shape == (5, 0) and e2.shape == (5, 2, 0)
        np.testing.assert_array_equal(y, 2.0)
    c = ca.Function("c", [], [ca.DM([1.0, 2.0])])
    (out,) = lower(c)()
    np.testing.assert_array_equal(out, [[1.0, 2.0]])


def test_none_zero_size_input_keeps_dtype_and_device():
    # None for a zero-size input must not promote float32 arguments to float64
    z = ca.SX.sym("z", 0, 1)
    x = ca.SX.sym("x", 2)
    f = ca.Function("zs32", [z, x], [x * 2, ca.SX(0, 1)], ["z", "x"], ["y", "e"])
    x32 = np.ones((5, 2), np.float32)
    y, e = lower(f)(None, x32)
    assert y.dtype == np.float32 and e.dtype == np.float32
    np.testing.assert_array_equal(y, 2.0)
    (y64, _) = lower(f)(None, x32.astype(np.float64))
    assert y64.dtype == np.float64
    bt = lower(f, "torch")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        xt = torch.ones((5, 2), dtype=torch.float32, device=device)
        yt, et = bt(None, xt)
        assert yt.dtype == torch.float32 and et.dtype == torch.float32
        assert yt.device == xt.device and et.device == xt.device
        assert torch.equal(yt.cpu(), torch.full((5, 2), 2.0))


def test_broadcast_unbatched_params(F):
    x, u, p = cartpole_batch()
    p0 = p[0]
    got = lower(F)(x, u, p0)[0]
    ref = casadi_ref(F, [x, u, p0], [True, True, False], B)[0]
    assert_close(got, ref)
    # scalar given as float / (B, 1); everything unbatched -> B = 1
    assert_close(lower(F)(x, 0.3, p0)[0], casadi_ref(F, [x, 0.3, p0], [True, False, False], B)[0])
    assert_close(lower(F)(x, u[:, None], p0)[0], ref)
    one = lower(F)(x[0], u[0], p0)[0]
    assert one.shape == (1, 4)
    assert_close(one, ref[:1])
    # broadcasting also for matrix outputs and with the jacobian function
    J = jacobians(F)
    gotJ = lower(J)(x, u, p0)
    refJ = casadi_ref(J, [x, u, p0], [True, True, False], B)
    for g, r in zip(gotJ, refJ, strict=True):
        assert_close(g, r)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_output_depending_only_on_unbatched_input(backend):
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 3)
    A = ca.SX.sym("A", 2, 2)
    f = ca.Function(
        "f",
        [x, p, A],
        [x * p[0], 2 * p, ca.mtimes(A, x), A * p[1]],
        ["x", "p", "A"],
        ["y", "q", "Ax", "Ap"],
    )
    rng = np.random.default_rng(7)
    xs, ps, As = rng.normal(size=(B, 2)), rng.normal(size=3), rng.normal(size=(2, 2))
    got = lower(f, backend)(xs, ps, As)
    ref = casadi_ref(f, [xs, ps, As], [True, False, False], B)
    for g, r in zip(got, ref, strict=True):
        assert_close(g, r)


def test_float32_numpy(F):
    x, u, p = cartpole_batch()
    got = lower(F)(x.astype(np.float32), u.astype(np.float32), p.astype(np.float32))[0]
    assert got.dtype == np.float32
    ref = casadi_ref(F, [x, u, p], [True] * 3, B)[0]
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)


def test_integer_inputs_become_float64():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [x / 3])
    got = lower(f)(np.array([[1, 2], [3, 4]]))[0]
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, np.array([[1, 2], [3, 4]]) / 3, **TOL)


def test_mx_function_is_expanded(F):
    x = ca.MX.sym("x", 4)
    u = ca.MX.sym("u")
    p = ca.MX.sym("p", 5)
    fm = ca.Function("rk4_mx", [x, u, p], [F(x, u, p)], ["x", "u", "p"], ["xnext"])
    xs, us, ps = cartpole_batch()
    assert_close(lower(fm)(xs, us, ps)[0], casadi_ref(F, [xs, us, ps], [True] * 3, B)[0])


# ----------------------------------------------------------------------------
# errors, caching, repr
# ----------------------------------------------------------------------------
def test_wrong_shape_raises(F):
    bf = lower(F)
    x, u, p = cartpole_batch(10)
    with pytest.raises(ValueError, match=r"'x'.*\(B, 4\).*\(10, 3\)"):
        bf(x[:, :3], u, p)
    with pytest.raises(ValueError, match=r"'p'"):
        bf(x, u, p[:, :4])
    with pytest.raises(ValueError, match=r"'u'"):
        bf(x, np.zeros((10, 2)), p)
    with pytest.raises(ValueError, match=r"batch sizes.*'x'.*'u'"):
        bf(x, u[:5], p)
    with pytest.raises(ValueError, match=r"'A'.*\(B, 2, 2\)"):
        A = ca.SX.sym("A", 2, 2)
        lower(ca.Function("g", [A], [A * 2], ["A"], ["y"]))(np.zeros((3, 4)))
    with pytest.raises(TypeError, match="expected 3 arguments"):
        bf(x, u)


def test_unknown_backend_and_bad_fn(F):
    with pytest.raises(ValueError, match=r"'jax'.*'numpy'.*'torch'"):
        lower(F, "jax")
    with pytest.raises(TypeError, match="casadi.Function"):
        lower(lambda x: x)  # type: ignore[arg-type]


def test_unsupported_op_raises():
    x = ca.SX.sym("x")
    g = ca.Function("g", [x], [ca.sin(x)], {"never_inline": True})
    f = ca.Function("f", [x], [g(x) * x])
    with pytest.raises(NotImplementedError, match="OP_CALL"):
        lower(f)


def test_non_expandable_raises_typeerror():
    A = ca.MX.sym("A", 2, 2)
    b = ca.MX.sym("b", 2)
    f = ca.Function("f", [A, b], [ca.solve(A, b, "lapackqr")])  # no SX evaluation
    with pytest.raises(TypeError, match="SX"):
        lower(f)


def test_embedded_call_after_expand_raises():
    x = ca.MX.sym("x")
    lut = ca.interpolant("lut", "linear", [[0.0, 1.0, 2.0]], [0.0, 1.0, 4.0])
    with pytest.raises(NotImplementedError, match="OP_CALL"):
        lower(ca.Function("f", [x], [lut(x)]))


def test_cache_returns_same_object(F):
    a = lower(F)
    assert lower(F) is a
    assert lower(rk4(cartpole())) is a  # identical serialization
    t = lower(F, "torch") if _has_torch() else None
    assert t is not a
    assert isinstance(a, BatchedFunction)
    assert a.name == "rk4" and a.n_in == 3 and a.n_out == 1 and a.backend == "numpy"
    assert "def _lowered_rk4" in a.source
    assert "rk4" in repr(a) and "numpy" in repr(a)
    assert a.shapes_in == ((4,), (1,), (5,))


def _has_torch() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


# ----------------------------------------------------------------------------
# torch backend
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("builder", ["rk4", "jac", "many", "spc"])
def test_torch_matches_casadi(builder):
    rng = np.random.default_rng(4)
    if builder == "many":
        f = many_ops()
        args = [rng.normal(size=(B, 3)), rng.uniform(0.5, 2.0, size=(B,))]
    elif builder == "spc":
        f = sparse_and_const()
        args = [np.tril(rng.normal(size=(B, 3, 3))), rng.normal(size=(B, 3))]
    else:
        f = rk4(cartpole()) if builder == "rk4" else jacobians(rk4(cartpole()))
        args = list(cartpole_batch(seed=5))
    if builder == "spc":
        ref = [np.asarray(o) for o in lower(f)(*args)]  # validated against casadi above
    else:
        ref = casadi_ref(f, args, [True] * len(args), B)
    got = lower(f, "torch")(*[torch.tensor(a) for a in args])
    for g, r in zip(got, ref, strict=True):
        assert isinstance(g, torch.Tensor) and g.dtype == torch.float64
        assert_close(g, r)


def test_torch_autograd_matches_casadi_jacobian(F):
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 5)
    xn = F(x, u, p)
    cost = ca.sumsqr(xn) + ca.sin(u) * xn[1]
    c = ca.Function("cost", [x, u, p], [cost], ["x", "u", "p"], ["c"])
    dc = ca.Function(
        "dcost", [x, u, p], [ca.jacobian(cost, x), ca.jacobian(cost, u), ca.jacobian(cost, p)]
    )
    xs, us, ps = cartpole_batch()
    p0 = ps[0]
    xt = torch.tensor(xs, requires_grad=True)
    ut = torch.tensor(us, requires_grad=True)
    pt = torch.tensor(p0, requires_grad=True)  # shared, unbatched
    (val,) = lower(c, "torch")(xt, ut, pt)
    assert val.shape == (B, 1)
    val.sum().backward()
    gx, gu, gp = casadi_ref(dc, [xs, us, p0], [True, True, False], B)
    assert_close(val, casadi_ref(c, [xs, us, p0], [True, True, False], B)[0])
    assert_close(xt.grad, gx[:, 0, :])
    assert_close(ut.grad, gu[:, 0])
    assert_close(pt.grad, gp[:, 0, :].sum(axis=0), rtol=1e-11, atol=1e-11)


def test_torch_float32_and_mixed_inputs(F):
    x, u, p = cartpole_batch()
    bt = lower(F, "torch")
    got = bt(torch.tensor(x, dtype=torch.float32), u, p[0].tolist())[0]
    assert got.dtype == torch.float32
    ref = casadi_ref(F, [x, u, p[0]], [True, True, False], B)[0]
    np.testing.assert_allclose(got.numpy(), ref, rtol=1e-4, atol=1e-5)
    # no tensor argument at all -> float64
    got64 = bt(x, u, p)[0]
    assert got64.dtype == torch.float64
    # jacobian (matrix outputs) in float32
    gJ = lower(jacobians(F), "torch")(torch.tensor(x, dtype=torch.float32), u, p)
    rJ = casadi_ref(jacobians(F), [x, u, p], [True] * 3, B)
    for g, r in zip(gJ, rJ, strict=True):
        assert g.dtype == torch.float32
        np.testing.assert_allclose(g.numpy(), r, rtol=1e-4, atol=1e-4)


def test_torch_wrong_shape(F):
    with pytest.raises(ValueError, match=r"'x'.*\(7, 4, 1\)"):
        lower(F, "torch")(torch.zeros(7, 4, 1), torch.zeros(7), torch.zeros(5))


def test_torch_autograd_all_ops_match_casadi_jacobian():
    f = many_ops()
    a = ca.SX.sym("a", 3)
    b = ca.SX.sym("b")
    y = f(a, b)[0]
    J = ca.Function("J", [a, b], [ca.jacobian(y, a), ca.jacobian(y, b)])
    rng = np.random.default_rng(11)
    A = rng.normal(size=(B, 3))
    Bv = rng.uniform(0.5, 2.0, size=B)
    At = torch.tensor(A, requires_grad=True)
    Bt = torch.tensor(Bv, requires_grad=True)
    yt = lower(f, "torch")(At, Bt)[0]
    ref_a, ref_b = casadi_ref(J, [A, Bv], [True, True], B)  # (B, ny, 3), (B, ny)
    for i in range(yt.shape[1]):  # samples are independent: grad of the sum = per-sample grad
        ga, gb = torch.autograd.grad(yt[:, i].sum(), [At, Bt], retain_graph=True)
        assert_close(ga, ref_a[:, i, :], rtol=1e-10, atol=1e-10)
        assert_close(gb, ref_b[:, i], rtol=1e-10, atol=1e-10)


# ----------------------------------------------------------------------------
# comparisons at equality (random inputs never hit it)
# ----------------------------------------------------------------------------
def comparisons() -> ca.Function:
    """Every comparison operator on ``(a, b)`` and against a constant, bare and as the
    condition of an ``if_else``."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    tests = [a <= b, a < b, a >= b, a > b, ca.eq(a, b), ca.ne(a, b),
             a <= 1.5, a < 1.5, a >= 1.5, a > 1.5, ca.eq(a, 1.5), ca.ne(a, 1.5)]
    chosen = [ca.if_else(c, a + 10.0, b - 10.0) for c in tests]
    return ca.Function("cmp", [a, b], [ca.vertcat(*tests), ca.vertcat(*chosen)],
                       ["a", "b"], ["c", "chosen"])


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_comparisons_at_equal_inputs_match_casadi(backend):
    f = comparisons()
    ops = {f.instruction_id(k) for k in range(f.n_instructions())}
    assert {ca.OP_LE, ca.OP_LT, ca.OP_EQ, ca.OP_NE} <= ops
    # equal pairs (signed zeros, the constant 1.5, large and negative values), then unequal ones
    a = np.array([1.5, 0.0, -0.0, 0.0, -2.0, 1e300, 1.5, 1.0, 2.0, 1.5])
    b = np.array([1.5, 0.0, 0.0, -0.0, -2.0, 1e300, 1.0, 2.0, 1.0, 3.0])
    ref = casadi_ref(f, [a, b], [True, True], len(a))
    # CasADi's own truth at the equal pairs: <=, >=, == hold; <, >, != do not
    np.testing.assert_array_equal(ref[0][:6, :6], np.tile([1, 0, 1, 0, 1, 0], (6, 1)))
    np.testing.assert_array_equal(ref[0][0, 6:], [1, 0, 1, 0, 1, 0])
    args = [a, b] if backend == "numpy" else [torch.tensor(a), torch.tensor(b)]
    got = lower(f, backend)(*args)
    for g, r in zip(got, ref, strict=True):
        assert_close(g, r, rtol=0, atol=0)
