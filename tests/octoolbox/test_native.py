"""Tests for the compiled C backend of the lowering (octoolbox.lowering.native).

Truth is CasADi's own evaluation (``Function.map``) in float64; the float32
kernels are compared with the numpy backend in float32 and with the float64
truth. Errors are measured relative to each output component's magnitude over
the batch (``|a - b| / (|b| + max_batch |b|)``): a component that crosses zero
has no relative error of its own at that sample.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import torch
from test_lowering import many_ops, sparse_and_const, special_values

from octoolbox.controllers.mppi import MPPI, MPPIConfig
from octoolbox.controllers.path_integral import (
    mppi_update,
    path_cost_adjustment,
    rollout_path_costs,
)
from octoolbox.lowering import BatchedFunction, clear_cache, lower, native
from octoolbox.lowering import compile as octo_compile
from octoolbox.lowering.native import NativeFunction
from octoolbox.model.plant import Plant
from octoolbox.plants import CartPole, Quadcopter
from octoolbox.protocol.tasks import make_task

needs_compiler = pytest.mark.skipif(not native.available(), reason="needs a C compiler")
B = 203  # several SIMD blocks and a partial one


def user_plant() -> Plant:
    """A plant with many kinds of operations (exp, atan2, fmin, tanh, sqrt, pow, if_else)."""
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", 2)
    xdot = ca.vertcat(
        -p[0] * x[0] + ca.tanh(u[0]) * ca.exp(-0.1 * x[1] ** 2),
        ca.atan2(x[2], 1 + x[0] ** 2) + ca.fmin(u[1], 1.0),
        ca.sqrt(1 + x[1] ** 2) * p[1] - ca.if_else(x[0] > 0, x[2], -x[2]) + x[2] ** 3,
    )
    return Plant.from_expressions(
        x=x, u=u, p=p, xdot=xdot, params={"k": 0.7, "c": 1.3},
        param_names=["k", "c"], name="toy"
    )


PLANTS = {"cartpole": CartPole, "quadcopter": Quadcopter, "user": user_plant}


def plant_batch(plant: Plant, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, plant.nx))
    lo = np.where(np.isfinite(plant.u_min), plant.u_min, -3.0)
    hi = np.where(np.isfinite(plant.u_max), plant.u_max, 3.0)
    U = rng.uniform(lo, hi, size=(n, plant.nu))
    P = plant.p * rng.uniform(0.8, 1.2, size=(n, plant.np))
    return X, U, P


def casadi_truth(F: ca.Function, X, U, P) -> np.ndarray:
    n = X.shape[0]
    return np.asarray(F.map(n)(X.T, U.T, P.T)).T


def scaled_error(got: np.ndarray, ref: np.ndarray) -> float:
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    scale = np.abs(ref) + np.abs(ref).max(axis=0, keepdims=True)
    return float(np.max(np.abs(got - ref) / np.where(scale > 0, scale, 1.0)))


@needs_compiler
@pytest.mark.parametrize("name", sorted(PLANTS))
def test_compiled_step_matches_casadi_and_numpy(name):
    model = PLANTS[name]().discretize(0.05)
    X, U, P = plant_batch(model.plant, B)
    truth = casadi_truth(model.F, X, U, P)
    c, n = model.batch("c"), model.batch("numpy")
    assert isinstance(c, NativeFunction) and c.backend == "c"
    got64 = c(X, U, P)[0]
    assert got64.dtype == np.float64 and got64.shape == (B, model.nx)
    assert scaled_error(got64, truth) < 1e-12
    assert scaled_error(got64, n(X, U, P)[0]) < 1e-12
    # shared parameters (np,) and float32
    shared = casadi_truth(model.F, X, U, np.tile(model.p, (B, 1)))
    assert scaled_error(c(X, U, model.p)[0], shared) < 1e-12
    f32 = [a.astype(np.float32) for a in (X, U, model.p)]
    got32 = c(*f32)[0]
    assert got32.dtype == np.float32
    assert scaled_error(got32, n(*f32)[0]) < 1e-5
    rounded = [a.astype(np.float64) for a in f32]  # the float32 inputs, exactly
    truth32 = casadi_truth(model.F, *rounded[:2], np.tile(rounded[2], (B, 1)))
    # float32 rounding itself is amplified by the quadcopter's RK4 (2e-4 here for both
    # backends): the compiled code must be no less accurate than numpy's
    assert scaled_error(got32, truth32) <= 2 * scaled_error(n(*f32)[0], truth32) + 1e-6


@needs_compiler
def test_every_op_matches_casadi():
    fn = many_ops()
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(B, 3)), rng.uniform(0.5, 2.0, size=B)
    y, s = lower(fn, "c")(a, b)
    ref_y = np.asarray(fn.map(B)(a.T, b[None])[0]).T
    np.testing.assert_allclose(y, ref_y, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(s[:, 0], ref_y.sum(axis=1), rtol=1e-12, atol=1e-12)


@needs_compiler
def test_special_values_match_casadi():
    fn = special_values()  # sqrt, log, sign, fmin/fmax, if_else, 1/x, erfinv, erf, floor
    xs = np.array([-1.0, -0.9, 0.0, 0.3, 0.8, 1.0, 2.5, np.inf, -np.inf, np.nan])
    got = lower(fn, "c")(xs)[0]
    ref = np.stack([np.asarray(fn(v)).ravel() for v in xs])
    np.testing.assert_allclose(got, ref, rtol=1e-15, atol=1e-15, equal_nan=True)


@needs_compiler
def test_sparse_constant_outputs_and_strided_inputs():
    fn = sparse_and_const()
    rng = np.random.default_rng(2)
    L = np.tril(rng.normal(size=(B, 3, 3)))
    v = rng.normal(size=(3, B)).T  # a transposed (non-contiguous) view, read in place
    got = lower(fn, "c")(L, v)
    ref = lower(fn, "numpy")(L, v)
    for g, r in zip(got, ref, strict=True):
        assert g.shape == r.shape
        np.testing.assert_allclose(g, r, rtol=1e-14, atol=1e-15)
    y_truth = np.einsum("bij,bj->bi", L, v)
    np.testing.assert_allclose(got[0], y_truth, rtol=1e-13, atol=1e-14)
    assert np.all(got[3] == np.array([[1.0, -2.0], [0.5, 4.0]])) and np.all(got[4] == 7.5)


@needs_compiler
def test_out_buffers_threads_and_errors():
    model = CartPole().discretize(0.05)
    X, U, _ = plant_batch(model.plant, 1000)
    c = model.batch("c")
    out = (np.empty((1000, 4)),)
    res = c(X, U, model.p, out=out)
    assert res[0] is out[0]
    np.testing.assert_array_equal(c(X, U, model.p, threads=2)[0], out[0])
    with pytest.raises(ValueError, match=r"out\[0\].*\(1000, 4\)"):
        c(X, U, model.p, out=(np.empty((1000, 3)),))
    with pytest.raises(ValueError, match="threads"):
        c(X, U, model.p, threads=0)
    with pytest.raises(ValueError, match=r"'x'.*\(B, 4\)"):
        c(X[:, :3], U, model.p)
    with pytest.raises(TypeError, match="expected 3 arguments"):
        c(X, U)
    assert c(X[:0], U[:0], model.p)[0].shape == (0, 4)


def test_fallback_without_compiler(monkeypatch, capsys):
    model = CartPole().discretize(0.05)
    X, U, _ = plant_batch(model.plant, 50)
    expected = lower(model.F, "numpy")(X, U, model.p)[0]
    monkeypatch.setattr(octo_compile, "find_compiler", lambda: None)
    native._NOTICES.clear()
    step = model.batch()
    assert type(step) is BatchedFunction and step.backend == "numpy"
    np.testing.assert_array_equal(step(X, U, model.p)[0], expected)
    model.batch("auto")  # the notice is printed once per process
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no C compiler" in err
    with pytest.raises(octo_compile.CompilerNotFoundError, match="'auto', 'numpy'"):
        lower(model.F, "c")
    task = make_task("cartpole")
    config = MPPIConfig(samples=64, noise_std=3.0, dtype="float64")
    assert not MPPI(task.model(), task.cost, 10, config)._native


@needs_compiler
def test_failed_build_falls_back(monkeypatch, capsys):
    x = ca.SX.sym("x", 2)
    fn = ca.Function("fails_to_build", [x], [ca.sin(x) * 2])
    clear_cache()

    def broken(*args):
        raise RuntimeError("compiler exploded")

    monkeypatch.setattr(native, "build", broken)
    native._NOTICES.clear()
    xs = np.random.default_rng(0).normal(size=(9, 2))
    np.testing.assert_array_equal(lower(fn, "auto")(xs)[0], 2 * np.sin(xs))
    assert "compiler exploded" in capsys.readouterr().err
    with pytest.raises(RuntimeError, match="compiler exploded"):
        lower(fn, "c")(xs)
    clear_cache()


@needs_compiler
def test_compiler_timeout_falls_back_in_auto_mode(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("OCTOOLBOX_CACHE", str(tmp_path))  # nothing cached: every call compiles
    x = ca.SX.sym("x", 2)
    fn = ca.Function("times_out", [x], [ca.sin(x) * 2])
    clear_cache()

    real_run = octo_compile.subprocess.run
    compiler = octo_compile.find_compiler()

    def hangs(cmd, **kwargs):
        """The compiler runs past its timeout; every other command runs."""
        if cmd[0] != compiler:
            return real_run(cmd, **kwargs)
        compiles.append(cmd)
        raise octo_compile.subprocess.TimeoutExpired(cmd, kwargs.get("timeout"))

    compiles = []

    monkeypatch.setattr(octo_compile.subprocess, "run", hangs)
    native._NOTICES.clear()
    xs = np.random.default_rng(1).normal(size=(7, 2))
    np.testing.assert_array_equal(lower(fn, "auto")(xs)[0], 2 * np.sin(xs))
    assert "did not finish within 600 s" in capsys.readouterr().err
    assert len(compiles) == 1  # a timeout is not retried with other flags
    with pytest.warns(RuntimeWarning, match="did not finish within 600 s"):
        result = octo_compile.compile_function(fn, "auto")
    assert result.function is fn and not result.native and len(compiles) == 2
    with pytest.raises(RuntimeError, match="did not finish within 600 s"):
        octo_compile.compile_function(fn, "jit")
    clear_cache()


@needs_compiler
def test_corrupt_cached_kernel_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("OCTOOLBOX_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fn = ca.Function("rebuilt_after_corruption", [x], [3 * ca.cos(x)])
    clear_cache()
    real = octo_compile.source_library
    paths = []

    def corrupt_first(name, source, flags, libs=("-lm",)):
        """The first call leaves a file that is not a library where the cache keeps it."""
        path, cached = real(name, source, flags, libs)
        if not paths:
            path.write_bytes(b"not a shared library")
            cached = True
        paths.append(path)
        return path, cached

    monkeypatch.setattr(octo_compile, "source_library", corrupt_first)
    xs = np.random.default_rng(2).normal(size=(9, 2))
    np.testing.assert_allclose(lower(fn, "c")(xs)[0], 3 * np.cos(xs), rtol=1e-14, atol=1e-15)
    assert len(paths) == 2 and paths[0] == paths[1]
    assert paths[1].read_bytes()[:4] == b"\x7fELF"
    clear_cache()


@needs_compiler
@pytest.mark.parametrize("experts", [1, 3])
def test_mppi_compiled_rollout_gives_the_same_update(experts):
    task = make_task("cartpole")
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.normal(size=experts), rng.uniform(-np.pi, np.pi, experts),
                         rng.normal(size=(experts, 2))])  # fmt: skip
    U0 = rng.normal(size=(experts, 20, 1))
    plans = {}
    for rollout in ("c", "numpy", "torch"):
        config = MPPIConfig(samples=500, noise_std=3.0, dtype="float64", rollout=rollout,
                            zero_noise_samples=1)  # fmt: skip
        mppi = MPPI(task.model(), task.cost, 20, config, batch=experts, seed=7)
        assert mppi._native == (rollout == "c")
        plans[rollout] = mppi.plan_batch(X, U0)
    np.testing.assert_allclose(plans["c"], plans["numpy"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(plans["c"], plans["torch"], rtol=0, atol=1e-9)
    assert np.abs(plans["c"] - U0).max() > 0.1  # the update moved the plans


@needs_compiler
def test_mppi_float32_compiled_rollout_costs_match_numpy():
    task = make_task("cartpole")
    config = MPPIConfig(samples=300, noise_std=3.0, rollout="c")
    mppi = MPPI(task.model(), task.cost, 20, config, batch=2, seed=0)
    V = torch.randn(2, 20, 1, 300, generator=torch.Generator().manual_seed(1)) * 3
    X = torch.tensor([[0.0, np.pi, 0, 0], [0.5, 0.2, 0.1, -0.3]], dtype=torch.float32)
    S = mppi._rollout(X, V, None).numpy()
    numpy_kernel = lower(mppi._cost_fn, "numpy")
    for e in range(2):
        ref = numpy_kernel(X[e].numpy(), V[e].reshape(20, 300).T.numpy(), np.zeros(0))[0][:, 0]
        np.testing.assert_allclose(S[e], ref, rtol=1e-5)


@needs_compiler
@pytest.mark.parametrize("nu_scale", [1.0, 2.0])
def test_mppi_update_equals_the_pure_functions_for_the_same_noise(nu_scale):
    """The controller (compiled rollout, float64) against the generic torch rollout, the
    control-cost adjustment and mppi_update, fed the noise the experts draw."""
    task = make_task("cartpole")
    model, cost = task.model(), task.cost
    H, K, seeds, std = 20, 400, [4, 9], 3.0
    config = MPPIConfig(samples=K, noise_std=std, dtype="float64", rollout="c",
                        nu_scale=nu_scale, zero_noise_samples=1)  # fmt: skip
    X = np.array([[0.0, np.pi, 0.0, 0.0], [0.4, 2.0, -0.5, 1.0]])
    U = np.random.default_rng(5).normal(scale=4.0, size=(2, H, 1))
    got = MPPI(model, cost, H, config, batch=2, seed=seeds).plan_batch(X, U)

    step, running = model.batch("torch"), lower(cost.running, "torch")
    terminal = lower(cost.terminal, "torch")
    p = torch.as_tensor(model.p)
    Ut = torch.as_tensor(U)
    Z = torch.stack([
        torch.randn((H, 1, K), generator=torch.Generator().manual_seed(s), dtype=torch.float64)
        for s in seeds
    ])  # fmt: skip
    Z[..., :1] = 0.0
    eps = (np.sqrt(nu_scale) * std * Z).permute(0, 3, 1, 2)  # (E, K, H, nu)
    V = torch.clamp(Ut.unsqueeze(1) + eps, -20.0, 20.0)
    eps = V - Ut.unsqueeze(1)
    S = rollout_path_costs(
        lambda x, u: step(x, u, p)[0],
        lambda x, u: running(x, u, None)[0],
        torch.as_tensor(X),
        V,
        lambda x: terminal(x, None)[0],
    )
    sigma_inv = torch.tensor([[1.0 / std**2]], dtype=torch.float64)
    S = S + path_cost_adjustment(Ut, eps, 1.0, nu_scale, sigma_inv)
    expected = mppi_update(Ut, eps, S, 1.0).numpy()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert np.abs(expected - U).max() > 0.1


@needs_compiler
def test_mppi_compiled_rollout_with_per_expert_references():
    task = make_task("quad", "circle")
    H = 4  # a short horizon keeps the first compile short
    X = np.tile(task.nominal_x0, (2, 1))
    X[1, :3] += [0.3, -0.2, 0.1]
    ref = np.stack([task.reference(t, H) for t in (0.0, 1.3)])  # (E, H+1, nr)
    plans = {}
    for rollout in ("c", "numpy"):
        config = MPPIConfig(samples=200, noise_std=0.5, dtype="float64", rollout=rollout)
        mppi = MPPI(task.model(), task.cost, H, config, batch=2, seed=[1, 2])
        plans[rollout] = mppi.plan_batch(X, None, ref)
    np.testing.assert_allclose(plans["c"], plans["numpy"], rtol=0, atol=1e-9)
    assert not np.allclose(plans["c"][0], plans["c"][1], atol=1e-3)
