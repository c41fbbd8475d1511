"""PI-Net test-time planning: one control step for B trials at K samples and U iterations.

For each dtype (float32, bfloat16), in one run and one thread: the planner call
``policy(x, U)`` of the quadcopter PI-Net (hidden 64) on the current path (the torch rollout
in blocks, forced with ``OCTOOLBOX_PINET_ROLLOUT=torch``) and on the new path (the default:
the compiled kernel of ``octoolbox_learn.policies.pinet_kernel`` where it runs), a naive
reference (an ``nn.RNNCell`` and an ``nn.Sequential`` cost called per horizon step in that
dtype, the same noise and MPPI update), and the core's matrix-product rate at the planner's
shapes (``torch.mm`` of a block of rows by the folded weights). The last line is one JSON
object ``{"float32": {...}, "bfloat16": {...}}`` with ``current_ms``, ``new_ms``, ``naive_ms``
(median ms per planner call), ``gflop`` (the call's matrix-product GFLOP), ``gemm_gflops``
and ``new_path``.

    python bench/pinet_plan.py --trials 128 --samples 2000 --iterations 2
    python bench/pinet_plan.py --quick     # 4 trials, one timed repeat

``--profile`` also prints where one call of each path spends its time (``torch.profiler``:
the self time of its costliest torch ops, and the rest: the kernel and Python).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

import octoolbox_learn.policies.pinet as pinet
from octoolbox_learn.policies import PlannerConfig, PolicyConfig, PolicySpec, build_policy

SPEC = PolicySpec(nx=12, nu=4, horizon=20, u_min=(0.0,) * 4, u_max=(4.905,) * 4)
HIDDEN = 64


def median_ms(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn`` after one warm-up call [ms]."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def gemm_gflops(rows: int, inner: int, cols: int, dtype: torch.dtype,
                seconds: float = 0.3) -> float:
    """Measured ``torch.mm`` rate of ``(rows, inner) x (inner, cols)`` in ``dtype`` [GFLOP/s]."""
    a, b = torch.randn(rows, inner).to(dtype), torch.randn(inner, cols).to(dtype)
    out = torch.empty(rows, cols, dtype=dtype)
    torch.mm(a, b, out=out)
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        torch.mm(a, b, out=out)
        calls += 1
    return 2 * rows * inner * cols * calls / (time.perf_counter() - start) / 1e9


def breakdown(call, top: int = 6) -> str:
    """Where one ``call()`` spends its time: its wall time, the self time of its ``top``
    costliest torch ops and the rest (outside torch's ops: the kernel, Python) [ms]."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        start = time.perf_counter()
        call()
        wall = 1e3 * (time.perf_counter() - start)
    ops = sorted(((e.self_cpu_time_total / 1e3, e.key) for e in prof.key_averages()),
                 reverse=True)
    parts = ", ".join(f"{name.removeprefix('aten::')} {ms:.1f}" for ms, name in ops[:top])
    return (f"{wall:.0f} ms: {parts}, outside torch ops {wall - sum(ms for ms, _ in ops):.1f}"
            " (profiled)")


def naive_planner(policy, dtype: torch.dtype):
    """``plan(x, U)``: the planner written plainly, an ``nn.RNNCell`` and an ``nn.Sequential``
    cost in ``dtype`` over the policy's shapes, noise and MPPI update."""
    from octoolbox.controllers.path_integral import mppi_update

    nu, cfg = SPEC.nu, policy.config.planner
    cell = torch.nn.RNNCell(nu, HIDDEN).to(dtype)
    cost = torch.nn.Sequential(torch.nn.Linear(HIDDEN + nu, HIDDEN), torch.nn.Tanh(),
                               torch.nn.Linear(HIDDEN, 1)).to(dtype)
    scale = policy.noise_scale()

    def plan(x, U, gen):
        B, H, _ = U.shape
        K = cfg.samples
        h0 = torch.nn.functional.pad(x, (0, HIDDEN - x.shape[1])).repeat_interleave(K, 0)
        for _ in range(cfg.iterations):
            eps = torch.randn(B, K, H, nu, generator=gen) * scale
            V = (U[:, None] + eps).reshape(B * K, H, nu).to(dtype)
            h, S = h0.to(dtype), 0
            for j in range(H):
                h = cell(V[:, j], h)
                S = S + cost(torch.cat([h, V[:, j]], 1)).float()
            U = mppi_update(U, eps, S.view(B, K), cfg.temperature)
        return U

    return plan


def measure(dtype_name: str, trials: int, samples: int, iterations: int, repeats: int,
            profile: bool = False) -> dict:
    """One dtype's line of the result (see the module docstring); with ``profile`` it prints
    each path's :func:`breakdown`."""
    dtype = getattr(torch, dtype_name)
    config = PolicyConfig("pinet", hidden=HIDDEN, planner=PlannerConfig(
        samples=samples, iterations=iterations, noise_std=0.25, dtype=dtype_name))
    policy = build_policy(SPEC, config, seed=0).eval()
    x, U = torch.randn(trials, SPEC.nx), torch.full((trials, SPEC.horizon, SPEC.nu), 2.45)
    inner = HIDDEN + 2 * SPEC.nu + 1  # the rows [s, v_j, v_{j+1}, 1] of a step's input
    result = {}
    with torch.no_grad():
        for key, choice in (("current_ms", "torch"), ("new_ms", "auto")):
            os.environ[pinet.ROLLOUT_ENV] = choice
            gen = torch.Generator().manual_seed(0)
            result[key] = median_ms(lambda g=gen: policy(x, U, generator=g), repeats)
            if profile:
                print(f"{dtype_name:>9} {key[:-3]} ({pinet.ROLLOUT_ENV}={choice}): "
                      + breakdown(lambda g=gen: policy(x, U, generator=g)), flush=True)
        probe = torch.empty(1, dtype=torch.float32)
        result["new_path"] = pinet.rollout_path(dtype, probe)
        plan, gen = naive_planner(policy, dtype), torch.Generator().manual_seed(0)
        result["naive_ms"] = median_ms(lambda: plan(x, U, gen), repeats)
    result["gflop"] = (2 * iterations * trials * samples * SPEC.horizon * inner * 2 * HIDDEN
                       / 1e9)
    result["gemm_gflops"] = gemm_gflops(pinet.ROLLOUT_BLOCK, inner, 2 * HIDDEN, dtype)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--trials", type=int, default=128)
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="timed calls (median reported)")
    ap.add_argument("--dtypes", nargs="+", default=["float32", "bfloat16"],
                    choices=["float32", "bfloat16"])
    ap.add_argument("--quick", action="store_true", help="4 trials, one timed repeat")
    ap.add_argument("--profile", action="store_true",
                    help="print where one call of each path spends its time")
    args = ap.parse_args()
    if args.quick:
        args.trials, args.repeats = 4, 1
    torch.set_num_threads(1)
    saved = os.environ.get(pinet.ROLLOUT_ENV)
    print(f"PI-Net quadcopter planner, B={args.trials} trials, K={args.samples}, "
          f"U={args.iterations}, H={SPEC.horizon}, hidden {HIDDEN}, one thread")
    results = {}
    try:
        for name in args.dtypes:
            r = results[name] = measure(name, args.trials, args.samples, args.iterations,
                                        args.repeats, args.profile)
            rate = r["gflop"] / r["new_ms"] * 1e3
            print(f"{name:>9}: current {r['current_ms']:8.0f} ms   new ({r['new_path']}) "
                  f"{r['new_ms']:8.0f} ms   naive {r['naive_ms']:8.0f} ms   "
                  f"{r['gflop']:.1f} GFLOP: new {rate:5.1f} GFLOP/s, torch.mm "
                  f"{r['gemm_gflops']:5.1f} GFLOP/s")
            print(f"{'':>9}  new: {r['current_ms'] / r['new_ms']:.2f}x current, "
                  f"{r['naive_ms'] / r['new_ms']:.2f}x naive, "
                  f"{100 * rate / r['gemm_gflops']:.0f} % of torch.mm's rate; "
                  f"a 750-step cell of {args.trials} trials: {r['new_ms'] * 750 / 6e4:.1f} min")
    finally:
        if saved is None:
            os.environ.pop(pinet.ROLLOUT_ENV, None)
        else:
            os.environ[pinet.ROLLOUT_ENV] = saved
    print(json.dumps(results))


if __name__ == "__main__":
    main()
