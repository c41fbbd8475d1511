"""PI-Net training-step time and peak memory versus planning iterations ``U``.

Usage::

    python bench/pinet.py [--batch 64] [--samples 100] [--horizon 20] [--iterations 1 10 50]
                          [--dtypes float32 bfloat16] [--naive] [--steps 15]
                          [--threads 1 2] [--busy] [--quick] [--plant cartpole|quad]

For each ``U`` a fresh subprocess builds the cart-pole PI-Net (64 + 64
units; ``--plant quad``: the quadcopter's, four inputs and the paper's cost inputs, as its
Table 1 runs) with the given ``rollout_dtype``, runs two warm-up steps, then times
``--steps`` training steps (forward, backward, Adam) one by one at
``torch.set_num_threads(1)`` and reports the median (and the fastest). The
naive eager reference (an ``nn.RNNCell`` and an ``nn.Sequential``
called per horizon step in the same dtype, autograd through everything) is timed the
same way at U = 1 (``--naive``: at every U). ``--threads 1 2`` also times U = 1 with two
intra-op threads; ``--busy`` runs a one-thread matrix-product loop in another process
meanwhile (what a second training job on a 2-core machine does). ``--quick``: U = 1 only,
3 timed steps.

Per dtype, at U = 1 and one thread, the step also runs on the current path
(``OCTOOLBOX_PINET_ROLLOUT=torch``: the autograd rollout ``_Rollout``) beside the default one
(``new``: the training kernel of ``octoolbox_learn.policies.pinet_kernel`` where it runs), and a
subprocess measures the core's matrix-product rate at the step's shapes (``torch.mm`` of the
forward ``X_j Waug``, the backward ``G W^T`` and ``X_j^T G``). The last line is one JSON
object ``{"float32": {...}, "bfloat16": {...}}`` with ``current_ms``, ``new_ms``,
``naive_ms`` (median ms per step), ``gflop`` (the step's matrix-product GFLOP) and
``gemm_gflops``.

Memory: the peak resident set size of the subprocess (``ru_maxrss``) minus
the resident size just before the first (warm-up) step, i.e. the extra
memory a training step needs (activations kept for backward, gradients,
temporaries), as the operating system sees it. ``tracemalloc`` cannot see
torch's allocations; on CUDA, ``torch.cuda.max_memory_allocated`` is used.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


HIDDEN = 64
# (nx, nu, u_min, u_max, the cost's inputs) of the cart-pole's and the quadcopter's PI-Net; the
# quadcopter's cost reads eps_j and j / (H - 1) too (its Table 1 runs' cost_inputs="paper")
PLANTS = {"cartpole": (4, 1, -20.0, 20.0, "control"), "quad": (12, 4, 0.0, 4.905, "paper")}


def step_products(batch: int, samples: int, horizon: int,
                  plant: str = "cartpole") -> list[tuple[int, int, int]]:
    """``(rows, inner, cols)`` of one training step's matrix products per horizon step
    (U = 1): forward ``X_j Waug``, backward ``G W^T`` and ``X_j^T G``."""
    _, nu, _, _, inputs = PLANTS[plant]
    N, cols = batch * samples, 2 * HIDDEN
    inner = HIDDEN + (3 * nu + 2 if inputs == "paper" else 2 * nu + 1)
    return [(N, inner, cols), (N, cols, HIDDEN), (inner, N, cols)]


def gemm(batch: int, samples: int, horizon: int, dtype: str, seconds: float = 0.5,
         plant: str = "cartpole") -> dict:
    """The measured ``torch.mm`` rate of :func:`step_products` in ``dtype``, one thread."""
    import torch

    torch.set_num_threads(1)
    dt = getattr(torch, dtype)
    shapes = step_products(batch, samples, horizon, plant)
    operands = [(torch.randn(r, k).to(dt), torch.randn(k, c).to(dt)) for r, k, c in shapes]
    for a, b in operands:
        a @ b
    flop, calls, start = sum(2 * r * k * c for r, k, c in shapes), 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a, b in operands:
            a @ b
        calls += 1
    return {"gemm_gflops": flop * calls / (time.perf_counter() - start) / 1e9,
            "gflop": horizon * flop / 1e9}


def measure(batch: int, samples: int, horizon: int, iterations: int, steps: int,
            naive: bool, device: str, dtype: str = "float32", threads: int = 1,
            path: str = "auto", plant: str = "cartpole") -> dict:
    import torch

    from octoolbox_learn.policies import PlannerConfig, PolicyConfig, PolicySpec, build_policy
    from octoolbox_learn.policies.pinet import ROLLOUT_ENV

    os.environ[ROLLOUT_ENV] = path
    torch.set_num_threads(threads)
    nx, nu, lo, hi, inputs = PLANTS[plant]
    spec = PolicySpec(nx, nu, horizon, (lo,) * nu, (hi,) * nu)
    planner = PlannerConfig(samples=samples, iterations=iterations, dtype=dtype,
                            cost_inputs=inputs)
    net = build_policy(spec, PolicyConfig("pinet", planner=planner), seed=0).to(device)
    x = torch.randn(batch, nx, device=device)
    U = torch.randn(batch, horizon, nu, device=device)
    T = torch.randn(batch, horizon, nu, device=device)
    if naive:
        from octoolbox.controllers.path_integral import mppi_update

        dt = getattr(torch, dtype)
        paper = inputs == "paper"
        cell = torch.nn.RNNCell(nu, HIDDEN).to(device, dt)
        cost = torch.nn.Sequential(
            torch.nn.Linear(HIDDEN + (2 * nu + 1 if paper else nu), HIDDEN), torch.nn.Tanh(),
            torch.nn.Linear(HIDDEN, 1)).to(device, dt)
        params = [*cell.parameters(), *cost.parameters()]

        def loss_fn():
            Un = U
            for _ in range(iterations):
                eps = torch.randn(batch, samples, horizon, nu, device=device) * 0.5
                V = (Un[:, None] + eps).reshape(batch * samples, horizon, nu).to(dt)
                E = eps.reshape(batch * samples, horizon, nu).to(dt)
                h = torch.nn.functional.pad(x, (0, HIDDEN - nx))
                h = h.repeat_interleave(samples, 0).to(dt)
                S = 0
                for j in range(horizon):
                    h = cell(V[:, j], h)
                    extra = [E[:, j], torch.full_like(h[:, :1], j / max(horizon - 1, 1))]
                    S = S + cost(torch.cat([h, V[:, j], *(extra if paper else [])], 1)).float()
                Un = mppi_update(Un, eps, S.view(batch, samples), 1.0)
            return ((Un - T) ** 2).mean()
    else:
        params = list(net.parameters())

        def loss_fn():
            return net.loss({"x": x, "U": U, "target": T})

    opt = torch.optim.Adam(params, lr=1e-3)

    def step():
        opt.zero_grad(set_to_none=True)
        loss_fn().backward()
        opt.step()

    cuda = device.startswith("cuda")
    # The baseline is taken before the first step: ru_maxrss is a lifetime high-water mark,
    # so a baseline after warm-up would hide the step's own memory.
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    else:
        base = _rss_mb()
    step()
    step()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        if cuda:
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    ms = statistics.median(times) * 1e3
    if cuda:
        peak = (torch.cuda.max_memory_allocated() - base) / 2**20
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base
    return {"U": iterations, "naive": naive, "rollout_dtype": dtype, "path": path,
            "threads": threads, "batch": batch, "K": samples, "H": horizon,
            "ms_per_step": round(ms, 1), "ms_min": round(min(times) * 1e3, 1),
            "peak_extra_MB": round(peak, 1), "device": device}


_BUSY = ("import torch\ntorch.set_num_threads(1)\na = torch.randn(512, 512)\n"
         "while True:\n    a @ a\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 10, 50])
    ap.add_argument("--steps", type=int, default=15, help="timed steps (median reported)")
    ap.add_argument("--dtypes", nargs="+", default=["float32", "bfloat16"],
                    choices=["float32", "bfloat16"], help="PI-Net rollout_dtype values")
    ap.add_argument("--naive", action="store_true",
                    help="time the naive reference at every U (default: U=1 only)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1],
                    help="torch intra-op thread counts to time (U=1 only for counts > 1)")
    ap.add_argument("--busy", action="store_true",
                    help="run a competing one-thread matrix-product loop in another process")
    ap.add_argument("--quick", action="store_true", help="U=1 only, 3 timed steps")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--plant", choices=sorted(PLANTS), default="cartpole",
                    help="the PI-Net's sizes: the cart-pole's (nu = 1) or the quadcopter's "
                         "(nu = 4, the paper's cost inputs)")
    ap.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        spec = json.loads(args.child)
        print(json.dumps(gemm(**spec) if spec.pop("gemm", False) else measure(**spec)))
        return
    if args.quick:
        args.iterations, args.steps = [1], 3
    runs = [(u, False, dt, 1, "auto") for dt in args.dtypes for u in args.iterations]
    runs += [(1, False, dt, 1, "torch") for dt in args.dtypes]
    runs += [(1, False, dt, t, "auto") for dt in args.dtypes for t in args.threads if t != 1]
    runs += [(u, True, dt, 1, "auto") for dt in args.dtypes
             for u in (args.iterations if args.naive else [1])]
    busy = subprocess.Popen([sys.executable, "-c", _BUSY]) if args.busy else None
    size = dict(batch=args.batch, samples=args.samples, horizon=args.horizon, plant=args.plant)
    results, summary = [], {}

    def child(spec: dict) -> dict:
        out = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)],
                             capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    try:
        for u, naive, dtype, threads, path in runs:
            results.append(child(dict(size, iterations=u, steps=max(1, args.steps if u < 10
                                                                   else 2),
                                      naive=naive, device=args.device, dtype=dtype,
                                      threads=threads, path=path)))
            print(json.dumps(results[-1]), flush=True)
        for dtype in args.dtypes:
            summary[dtype] = child(dict(size, dtype=dtype, gemm=True))
    finally:
        if busy is not None:
            busy.terminate()
    for dtype in args.dtypes:
        one = [r for r in results if r["rollout_dtype"] == dtype and r["U"] == 1
               and r["threads"] == 1]
        for key, naive, path in (("current_ms", False, "torch"), ("new_ms", False, "auto"),
                                 ("naive_ms", True, "auto")):
            summary[dtype][key] = next(r["ms_per_step"] for r in one
                                       if r["naive"] == naive and r["path"] == path)
        r = summary[dtype]
        rate = r["gflop"] / r["new_ms"] * 1e3
        print(f"U=1 {dtype}: current {r['current_ms']} ms, new {r['new_ms']} ms, naive "
              f"{r['naive_ms']} ms per step; new {r['current_ms'] / r['new_ms']:.2f}x current, "
              f"{r['naive_ms'] / r['new_ms']:.2f}x naive; {r['gflop']:.2f} GFLOP: "
              f"{rate:.1f} GFLOP/s, {100 * rate / r['gemm_gflops']:.0f} % of torch.mm's "
              f"{r['gemm_gflops']:.1f} GFLOP/s")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
